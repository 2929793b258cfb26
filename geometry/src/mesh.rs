//! Triangle meshes and the operators later stages need: normals, edges, adjacency, uniform and
//! cotangent Laplacians, boundary loops and sub-meshes with index maps back to the parent.

use crate::sparse::CsrMatrix;
use glam::{DVec3, Vec3};
use std::collections::HashMap;

/// Marks "no counterpart" in index maps.
pub const NONE: u32 = u32::MAX;

#[derive(Clone, Debug, Default, PartialEq)]
pub struct TriMesh {
    /// Millimetres.
    pub positions: Vec<Vec3>,
    pub faces: Vec<[u32; 3]>,
}

/// A part of a parent mesh and the maps between the two index spaces.
#[derive(Clone, Debug)]
pub struct SubMesh {
    pub mesh: TriMesh,
    /// Sub vertex → parent vertex.
    pub vertex_to_parent: Vec<u32>,
    /// Parent vertex → sub vertex, or [`NONE`].
    pub parent_to_vertex: Vec<u32>,
    /// Sub face → parent face.
    pub face_to_parent: Vec<u32>,
}

impl TriMesh {
    pub fn new(positions: Vec<Vec3>, faces: Vec<[u32; 3]>) -> Self {
        Self { positions, faces }
    }

    pub fn num_vertices(&self) -> usize {
        self.positions.len()
    }

    /// Unnormalised face normals (length = 2 × area), right-hand rule over the corner order.
    pub fn face_normals(&self) -> Vec<Vec3> {
        self.faces
            .iter()
            .map(|f| {
                let [a, b, c] = f.map(|i| self.positions[i as usize]);
                (b - a).cross(c - a)
            })
            .collect()
    }

    /// Area-weighted unit vertex normals (zero for isolated vertices).
    pub fn vertex_normals(&self) -> Vec<Vec3> {
        let mut n = vec![Vec3::ZERO; self.positions.len()];
        for (f, fn_) in self.faces.iter().zip(self.face_normals()) {
            for &i in f {
                n[i as usize] += fn_;
            }
        }
        n.iter().map(|v| v.normalize_or_zero()).collect()
    }

    /// Unique undirected edges, each as `[low, high]`, sorted.
    pub fn edges(&self) -> Vec<[u32; 2]> {
        let mut e: Vec<[u32; 2]> = self
            .faces
            .iter()
            .flat_map(|f| [[f[0], f[1]], [f[1], f[2]], [f[2], f[0]]])
            .map(|[a, b]| [a.min(b), a.max(b)])
            .collect();
        e.sort_unstable();
        e.dedup();
        e
    }

    /// Sorted neighbour lists (one-ring) per vertex.
    pub fn neighbours(&self) -> Vec<Vec<u32>> {
        let mut nb = vec![Vec::new(); self.positions.len()];
        for [a, b] in self.edges() {
            nb[a as usize].push(b);
            nb[b as usize].push(a);
        }
        for l in &mut nb {
            l.sort_unstable();
        }
        nb
    }

    /// Uniform ("umbrella") Laplacian: `(L x)_i = mean_{j ∈ N(i)} x_j − x_i`.
    pub fn uniform_laplacian(&self) -> CsrMatrix {
        let nb = self.neighbours();
        let mut t = Vec::with_capacity(self.edges().len() * 2 + nb.len());
        for (i, l) in nb.iter().enumerate() {
            if l.is_empty() {
                continue;
            }
            let w = 1.0 / l.len() as f64;
            t.push((i as u32, i as u32, -1.0));
            t.extend(l.iter().map(|&j| (i as u32, j, w)));
        }
        CsrMatrix::from_triplets(nb.len(), nb.len(), t)
    }

    /// Cotangent Laplacian (not area-normalised): `L_ij = ½(cot α_ij + cot β_ij)`, `L_ii = −Σ_j L_ij`,
    /// so `L` is symmetric negative semi-definite and `L x = 0` at interior vertices of a planar mesh.
    pub fn cotangent_laplacian(&self) -> CsrMatrix {
        let n = self.positions.len();
        let mut t = Vec::with_capacity(self.faces.len() * 12);
        for f in &self.faces {
            let p = f.map(|i| self.positions[i as usize].as_dvec3());
            for k in 0..3 {
                // The angle at corner k is opposite the edge (k+1, k+2).
                let (i, j) = (f[(k + 1) % 3], f[(k + 2) % 3]);
                let (u, v) = (p[(k + 1) % 3] - p[k], p[(k + 2) % 3] - p[k]);
                let w = 0.5 * cot(u, v);
                t.extend([(i, j, w), (j, i, w), (i, i, -w), (j, j, -w)]);
            }
        }
        CsrMatrix::from_triplets(n, n, t)
    }

    /// Boundary loops: each a cycle of vertices along edges used by exactly one face, oriented as
    /// the faces run. Non-manifold boundary vertices are followed greedily.
    pub fn boundary_loops(&self) -> Vec<Vec<u32>> {
        let mut count: HashMap<[u32; 2], u32> = HashMap::new();
        for f in &self.faces {
            for k in 0..3 {
                let (a, b) = (f[k], f[(k + 1) % 3]);
                *count.entry([a.min(b), a.max(b)]).or_default() += 1;
            }
        }
        // Directed boundary half-edges a → b.
        let mut next: HashMap<u32, Vec<u32>> = HashMap::new();
        for f in &self.faces {
            for k in 0..3 {
                let (a, b) = (f[k], f[(k + 1) % 3]);
                if count[&[a.min(b), a.max(b)]] == 1 {
                    next.entry(a).or_default().push(b);
                }
            }
        }
        let mut starts: Vec<u32> = next.keys().copied().collect();
        starts.sort_unstable();
        let mut loops = Vec::new();
        for s in starts {
            while next.get(&s).is_some_and(|v| !v.is_empty()) {
                let mut lp = vec![s];
                let mut cur = s;
                while let Some(b) = next.get_mut(&cur).and_then(|v| v.pop()) {
                    if b == s {
                        break;
                    }
                    lp.push(b);
                    cur = b;
                }
                loops.push(lp);
            }
        }
        loops
    }

    /// The faces whose flag is set, with the vertices they use.
    pub fn submesh_by_faces(&self, keep_face: &[bool]) -> SubMesh {
        assert_eq!(keep_face.len(), self.faces.len());
        let mut parent_to_vertex = vec![NONE; self.positions.len()];
        let mut vertex_to_parent = Vec::new();
        let mut faces = Vec::new();
        let mut face_to_parent = Vec::new();
        // Vertices numbered in parent order so that a contiguous prefix stays a prefix.
        let mut used = vec![false; self.positions.len()];
        for (f, _) in self.faces.iter().zip(keep_face).filter(|(_, k)| **k) {
            for &i in f {
                used[i as usize] = true;
            }
        }
        for (i, _) in used.iter().enumerate().filter(|(_, u)| **u) {
            parent_to_vertex[i] = vertex_to_parent.len() as u32;
            vertex_to_parent.push(i as u32);
        }
        for (fi, f) in self.faces.iter().enumerate() {
            if keep_face[fi] {
                faces.push(f.map(|i| parent_to_vertex[i as usize]));
                face_to_parent.push(fi as u32);
            }
        }
        let positions = vertex_to_parent.iter().map(|&i| self.positions[i as usize]).collect();
        SubMesh { mesh: TriMesh { positions, faces }, vertex_to_parent, parent_to_vertex, face_to_parent }
    }

    /// The faces whose three vertices are all flagged.
    pub fn submesh_by_vertices(&self, keep_vertex: &[bool]) -> SubMesh {
        assert_eq!(keep_vertex.len(), self.positions.len());
        let keep: Vec<bool> = self.faces.iter().map(|f| f.iter().all(|&i| keep_vertex[i as usize])).collect();
        self.submesh_by_faces(&keep)
    }

    /// Axis-aligned bounds (min, max).
    pub fn bounds(&self) -> (Vec3, Vec3) {
        self.positions
            .iter()
            .fold((Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY)), |(lo, hi), p| (lo.min(*p), hi.max(*p)))
    }
}

/// Per vertex of the graph `neighbours` (one-rings, e.g. [`TriMesh::neighbours`]): the fewest
/// edges to one of `sources` (0 on them; `usize::MAX` where none is reachable).
pub fn edge_distance(neighbours: &[Vec<u32>], sources: &[u32]) -> Vec<usize> {
    let mut ring = vec![usize::MAX; neighbours.len()];
    let mut queue: std::collections::VecDeque<u32> = sources.iter().copied().collect();
    for &s in sources {
        ring[s as usize] = 0;
    }
    while let Some(v) = queue.pop_front() {
        for &u in &neighbours[v as usize] {
            if ring[u as usize] == usize::MAX {
                ring[u as usize] = ring[v as usize] + 1;
                queue.push_back(u);
            }
        }
    }
    ring
}

fn cot(u: DVec3, v: DVec3) -> f64 {
    let s = u.cross(v).length();
    if s < 1e-12 { 0.0 } else { u.dot(v) / s }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn edge_distance_counts_the_fewest_edges_and_marks_the_unreachable() {
        // A path 0–1–2–3 and a lone vertex 4.
        let nb = vec![vec![1], vec![0, 2], vec![1, 3], vec![2], vec![]];
        assert_eq!(edge_distance(&nb, &[0]), vec![0, 1, 2, 3, usize::MAX]);
        assert_eq!(edge_distance(&nb, &[0, 3]), vec![0, 1, 1, 0, usize::MAX]);
        assert_eq!(edge_distance(&nb, &[]), vec![usize::MAX; 5]);
    }

    /// An n×n grid of unit squares in z = 0, each split along the same diagonal, optionally jittered.
    pub fn grid(n: usize, jitter: f32) -> TriMesh {
        let mut p = Vec::new();
        for y in 0..=n {
            for x in 0..=n {
                let inner = x > 0 && y > 0 && x < n && y < n;
                // Deterministic jitter of interior vertices (keeps the mesh planar).
                let h = ((x * 7919 + y * 104729) % 1000) as f32 / 1000.0 - 0.5;
                let g = ((x * 104729 + y * 7919) % 997) as f32 / 997.0 - 0.5;
                let j = if inner { jitter } else { 0.0 };
                p.push(Vec3::new(x as f32 + j * h, y as f32 + j * g, 0.0));
            }
        }
        let id = |x: usize, y: usize| (y * (n + 1) + x) as u32;
        let mut f = Vec::new();
        for y in 0..n {
            for x in 0..n {
                f.push([id(x, y), id(x + 1, y), id(x + 1, y + 1)]);
                f.push([id(x, y), id(x + 1, y + 1), id(x, y + 1)]);
            }
        }
        TriMesh::new(p, f)
    }

    fn interior(n: usize) -> impl Iterator<Item = usize> {
        (1..n).flat_map(move |y| (1..n).map(move |x| y * (n + 1) + x))
    }

    fn apply(l: &CsrMatrix, m: &TriMesh) -> Vec<f64> {
        let x: Vec<f64> = m.positions.iter().flat_map(|p| [p.x as f64, p.y as f64, p.z as f64]).collect();
        l.mul_interleaved(&x, 3)
    }

    #[test]
    fn laplacians_of_a_flat_grid_vanish_inside() {
        let n = 8;
        // Uniform Laplacian on the regular grid: neighbours are symmetric about each interior vertex.
        let m = grid(n, 0.0);
        let y = apply(&m.uniform_laplacian(), &m);
        let worst = interior(n).flat_map(|i| y[3 * i..3 * i + 3].to_vec()).fold(0.0f64, |a, v| a.max(v.abs()));
        assert!(worst < 1e-6, "uniform {worst}");
        // Cotangent Laplacian has linear precision: zero inside even on a jittered planar grid.
        let m = grid(n, 0.6);
        let l = m.cotangent_laplacian();
        let y = apply(&l, &m);
        let worst = interior(n).flat_map(|i| y[3 * i..3 * i + 3].to_vec()).fold(0.0f64, |a, v| a.max(v.abs()));
        assert!(worst < 1e-5, "cotangent {worst}");
        // ...but not on the boundary, and each row sums to zero.
        assert!(y[3..6].iter().any(|v| v.abs() > 1e-3));
        for r in 0..l.rows {
            assert!(l.row(r).map(|(_, v)| v).sum::<f64>().abs() < 1e-9);
        }
        // Symmetric.
        assert!((l.get(10, 11) - l.get(11, 10)).abs() < 1e-12);
    }

    #[test]
    fn boundary_of_a_grid_is_one_loop_of_its_rim() {
        let m = grid(5, 0.0);
        let loops = m.boundary_loops();
        assert_eq!(loops.len(), 1);
        assert_eq!(loops[0].len(), 20);
        // A grid with its centre face pair removed has two loops: rim and hole.
        let keep: Vec<bool> = (0..m.faces.len()).map(|f| f / 2 != 12).collect();
        let sub = m.submesh_by_faces(&keep);
        let mut lens: Vec<usize> = sub.mesh.boundary_loops().iter().map(|l| l.len()).collect();
        lens.sort();
        assert_eq!(lens, vec![4, 20]);
        assert_eq!(m.edges().len(), 5 * 6 * 2 + 25);
    }

    #[test]
    fn submesh_maps_back_to_parent() {
        let m = grid(4, 0.0);
        let keep: Vec<bool> = m.positions.iter().map(|p| p.x <= 2.0).collect();
        let s = m.submesh_by_vertices(&keep);
        assert_eq!(s.mesh.num_vertices(), 15);
        assert_eq!(s.mesh.faces.len(), 16);
        for (si, &pi) in s.vertex_to_parent.iter().enumerate() {
            assert_eq!(s.mesh.positions[si], m.positions[pi as usize]);
            assert_eq!(s.parent_to_vertex[pi as usize], si as u32);
        }
        for (sf, &pf) in s.face_to_parent.iter().enumerate() {
            assert_eq!(s.mesh.faces[sf].map(|i| s.vertex_to_parent[i as usize]), m.faces[pf as usize]);
        }
    }
}

impl TriMesh {
    /// A closed icosphere of `radius` (mm) centred at `centre`, `subdivisions` times refined,
    /// with outward (counter-clockwise seen from outside) faces.
    pub fn icosphere(centre: Vec3, radius: f32, subdivisions: usize) -> Self {
        let t = (1.0 + 5f32.sqrt()) / 2.0;
        let mut p: Vec<Vec3> = [
            [-1.0, t, 0.0],
            [1.0, t, 0.0],
            [-1.0, -t, 0.0],
            [1.0, -t, 0.0],
            [0.0, -1.0, t],
            [0.0, 1.0, t],
            [0.0, -1.0, -t],
            [0.0, 1.0, -t],
            [t, 0.0, -1.0],
            [t, 0.0, 1.0],
            [-t, 0.0, -1.0],
            [-t, 0.0, 1.0],
        ]
        .iter()
        .map(|v| Vec3::from_array(*v).normalize())
        .collect();
        let mut f: Vec<[u32; 3]> = vec![
            [0, 11, 5],
            [0, 5, 1],
            [0, 1, 7],
            [0, 7, 10],
            [0, 10, 11],
            [1, 5, 9],
            [5, 11, 4],
            [11, 10, 2],
            [10, 7, 6],
            [7, 1, 8],
            [3, 9, 4],
            [3, 4, 2],
            [3, 2, 6],
            [3, 6, 8],
            [3, 8, 9],
            [4, 9, 5],
            [2, 4, 11],
            [6, 2, 10],
            [8, 6, 7],
            [9, 8, 1],
        ];
        for _ in 0..subdivisions {
            let mut mid: HashMap<[u32; 2], u32> = HashMap::new();
            let mut nf = Vec::with_capacity(f.len() * 4);
            for tri in &f {
                let mut m = [0u32; 3];
                for k in 0..3 {
                    let (a, b) = (tri[k], tri[(k + 1) % 3]);
                    m[k] = *mid.entry([a.min(b), a.max(b)]).or_insert_with(|| {
                        p.push(((p[a as usize] + p[b as usize]) * 0.5).normalize());
                        (p.len() - 1) as u32
                    });
                }
                nf.extend([[tri[0], m[0], m[2]], [tri[1], m[1], m[0]], [tri[2], m[2], m[1]], m]);
            }
            f = nf;
        }
        TriMesh::new(p.into_iter().map(|v| centre + v * radius).collect(), f)
    }
}

#[cfg(test)]
mod sphere_tests {
    use super::*;

    #[test]
    fn sphere_normals_point_outward_and_sphere_is_closed() {
        let c = Vec3::new(10.0, -5.0, 3.0);
        let s = TriMesh::icosphere(c, 50.0, 3);
        assert_eq!(s.num_vertices(), 642);
        assert!(s.boundary_loops().is_empty());
        let worst =
            s.positions.iter().zip(s.vertex_normals()).map(|(p, n)| n.dot((*p - c).normalize())).fold(1.0f32, f32::min);
        // Every normal within ~1.5° of the radial direction.
        assert!(worst > 0.9996, "min cos {worst}");
        let area: f32 = s.face_normals().iter().map(|n| n.length() * 0.5).sum();
        let exact = 4.0 * std::f32::consts::PI * 50.0 * 50.0;
        assert!((area / exact - 1.0).abs() < 0.01, "area {area} vs {exact}");
    }
}
