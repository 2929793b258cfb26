//! The triangle tree's queries: closest points, signed distances, pseudo-normals, ray casts,
//! refitting to moved vertices.

use super::build::{Prim, build_bvh};
use super::triangle::{Ray, closest_on_triangle};
use super::*;
use crate::mesh::TriMesh;
use glam::DVec3;
use rayon::prelude::*;
use std::collections::HashMap;

/// Axis-aligned-box tree over a triangle mesh's faces (built once; positions copied in).
#[derive(Clone)]
pub struct TriangleBvh {
    nodes: Vec<Node>,
    /// Triangle corners in tree order.
    tris: Vec<[Vec3; 3]>,
    /// Tree order → mesh face.
    tri_face: Vec<u32>,
    /// The mesh's faces (corner indices), for the vertex pseudo-normals.
    faces: Vec<[u32; 3]>,
    num_vertices: usize,
    /// Per mesh face: ids of its edges (0,1), (1,2), (2,0) ([`NONE`] for skipped faces).
    face_edges: Vec<[u32; 3]>,
    /// Per mesh face: unit normal (zero for skipped faces).
    face_normal: Vec<Vec3>,
    /// Per edge id: unit pseudo-normal.
    edge_normal: Vec<Vec3>,
    /// Per vertex: unit angle-weighted pseudo-normal (zero for vertices of no usable face).
    vertex_normal: Vec<Vec3>,
    skipped: usize,
}

/// What a closest-point search keeps, in f64 (tree-order triangle index).
#[derive(Clone, Copy)]
struct Nearest {
    tri: usize,
    point: DVec3,
    bary: [f64; 3],
    d2: f64,
}

impl TriangleBvh {
    /// Builds the tree: binned SAH splits (16 bins, three axes), leaves of at most 4 triangles.
    /// Degenerate faces are skipped (see the module notes).
    pub fn new(mesh: &TriMesh) -> Self {
        let positions = &mesh.positions;
        let faces = mesh.faces.clone();
        let nv = positions.len();

        let mut usable: Vec<u32> = Vec::with_capacity(faces.len());
        for (fi, f) in faces.iter().enumerate() {
            if f.iter().any(|&i| i as usize >= nv) {
                continue;
            }
            let [a, b, c] = f.map(|i| positions[i as usize].as_dvec3());
            let twice_area = (b - a).cross(c - a).length();
            let max_e2 = (b - a).length_squared().max((c - b).length_squared()).max((a - c).length_squared());
            // Written so that NaN and infinity fail too.
            if twice_area.is_finite() && twice_area > DEGENERATE_RATIO * max_e2 {
                usable.push(fi as u32);
            }
        }
        let skipped = faces.len() - usable.len();

        // Edge ids over the usable faces.
        let mut edge_id: HashMap<[u32; 2], u32> = HashMap::with_capacity(usable.len() * 3 / 2 + 1);
        let mut face_edges = vec![[NONE; 3]; faces.len()];
        for &fi in &usable {
            let f = faces[fi as usize];
            for k in 0..3 {
                let (i, j) = (f[k], f[(k + 1) % 3]);
                let next = edge_id.len() as u32;
                face_edges[fi as usize][k] = *edge_id.entry([i.min(j), i.max(j)]).or_insert(next);
            }
        }

        // Tree over the usable faces.
        let tri_of = |fi: u32| faces[fi as usize].map(|i| positions[i as usize]);
        let mut prims: Vec<Prim> = usable
            .iter()
            .map(|&fi| {
                let [a, b, c] = tri_of(fi);
                let bx = Aabb { lo: a.min(b).min(c), hi: a.max(b).max(c) };
                Prim { bx, centroid: (bx.lo + bx.hi) * 0.5, face: fi }
            })
            .collect();
        let nodes = build_bvh(&mut prims);
        let tri_face: Vec<u32> = prims.iter().map(|p| p.face).collect();
        let tris = tri_face.iter().map(|&fi| tri_of(fi)).collect();

        let mut bvh = Self {
            nodes,
            tris,
            tri_face,
            faces,
            num_vertices: nv,
            face_edges,
            face_normal: Vec::new(),
            edge_normal: vec![Vec3::ZERO; edge_id.len()],
            vertex_normal: Vec::new(),
            skipped,
        };
        bvh.update_normals(positions);
        bvh
    }

    /// Moves the mesh's vertices to `positions` (same count and faces as at build), keeping the
    /// tree's topology: boxes are refitted bottom-up and the pseudo-normals recomputed, in O(n).
    /// Meant for the small per-iteration deformations of registration; after large ones the tree
    /// is looser (queries slower, never wrong) and a rebuild pays. Faces skipped at build stay
    /// out; faces that have since collapsed stay in, are never hit by rays, and their closest
    /// points are still found (on their edges), but with no normal of their own they sign a
    /// point nearest to their interior as outside.
    pub fn refit(&mut self, positions: &[Vec3]) {
        self.refit_boxes(positions);
        self.update_normals(positions);
    }

    /// [`refit`](Self::refit) without the pseudo-normals: enough for ray queries
    /// ([`occluded`](Self::occluded), [`intersect_ray`](Self::intersect_ray)), which read only the
    /// boxes and triangles; closest points stay right too, but the signs of signed distances
    /// keep the normals of the build (or of the last full refit).
    pub fn refit_boxes(&mut self, positions: &[Vec3]) {
        assert_eq!(positions.len(), self.num_vertices, "refit with the vertex count of the build");
        for (t, &fi) in self.tris.iter_mut().zip(&self.tri_face) {
            *t = self.faces[fi as usize].map(|i| positions[i as usize]);
        }
        // Children always follow their parent in the array, so a reverse sweep sees them first.
        for ni in (0..self.nodes.len()).rev() {
            let n = self.nodes[ni];
            let mut bb = Aabb::EMPTY;
            if n.count > 0 {
                for t in &self.tris[n.index as usize..(n.index + n.count) as usize] {
                    bb = bb.union(Aabb { lo: t[0].min(t[1]).min(t[2]), hi: t[0].max(t[1]).max(t[2]) });
                }
            } else {
                for c in [n.index as usize, n.index as usize + 1] {
                    bb = bb.union(Aabb { lo: self.nodes[c].lo, hi: self.nodes[c].hi });
                }
            }
            self.nodes[ni].lo = bb.lo;
            self.nodes[ni].hi = bb.hi;
        }
    }

    /// Pseudo-normals (Bærentzen & Aanæs 2005) of the faces in the tree. Edge: the sum of the
    /// adjacent faces' unit normals (just the one face's on a boundary edge). Vertex: the incident
    /// faces' unit normals weighted by the face's angle at the vertex.
    fn update_normals(&mut self, positions: &[Vec3]) {
        let mut face_normal = vec![DVec3::ZERO; self.faces.len()];
        let mut edge_sum = vec![DVec3::ZERO; self.edge_normal.len()];
        let mut vertex_sum = vec![DVec3::ZERO; positions.len()];
        for &fi in &self.tri_face {
            let f = self.faces[fi as usize];
            let p = f.map(|i| positions[i as usize].as_dvec3());
            let n = (p[1] - p[0]).cross(p[2] - p[0]);
            let len = n.length();
            if !(len > 0.0 && len.is_finite()) {
                continue;
            }
            let n = n / len;
            face_normal[fi as usize] = n;
            for k in 0..3 {
                edge_sum[self.face_edges[fi as usize][k] as usize] += n;
                let (u, v) = (p[(k + 1) % 3] - p[k], p[(k + 2) % 3] - p[k]);
                vertex_sum[f[k] as usize] += u.cross(v).length().atan2(u.dot(v)) * n;
            }
        }
        self.face_normal = face_normal.iter().map(|n| n.as_vec3()).collect();
        self.edge_normal = edge_sum.iter().map(|n| n.normalize_or_zero().as_vec3()).collect();
        self.vertex_normal = vertex_sum.iter().map(|n| n.normalize_or_zero().as_vec3()).collect();
    }

    /// Triangles in the tree (the mesh's faces less the skipped degenerate ones).
    pub fn num_triangles(&self) -> usize {
        self.tris.len()
    }

    /// Faces left out as degenerate (zero area, non-finite or out-of-range corners).
    pub fn num_skipped_faces(&self) -> usize {
        self.skipped
    }

    /// Bounds (min, max) of the indexed triangles, or `None` when there are none.
    pub fn bounds(&self) -> Option<(Vec3, Vec3)> {
        self.nodes.first().map(|n| (n.lo, n.hi))
    }

    /// The closest point of the mesh to `p`. `None` only when the tree has no triangles (an
    /// empty or wholly degenerate mesh) or `p` is not finite.
    pub fn closest_point(&self, p: Vec3) -> Option<ClosestHit> {
        self.closest_point_within(p, f32::INFINITY)
    }

    /// The closest point of the mesh to `p` if it lies within `max_distance` (inclusive).
    pub fn closest_point_within(&self, p: Vec3, max_distance: f32) -> Option<ClosestHit> {
        self.nearest_impl(p, max_distance).map(|n| self.to_hit(n))
    }

    /// Signed distance: positive outside, negative inside a closed, outward-oriented mesh; sign
    /// from the angle-weighted pseudo-normal of the closest feature (face, edge or vertex) —
    /// Bærentzen & Aanæs 2005 — so that it is robust near edges and vertices. For an open mesh
    /// the sign says which side of the nearest part of the surface `p` lies on.
    pub fn signed_distance(&self, p: Vec3) -> Option<(f32, ClosestHit)> {
        let n = self.nearest_impl(p, f32::INFINITY)?;
        let hit = self.to_hit(n);
        let normal = self.pseudo_normal(self.tri_face[n.tri], n.bary).as_dvec3();
        let side = (p.as_dvec3() - n.point).dot(normal);
        Some((if side < 0.0 { -hit.distance } else { hit.distance }, hit))
    }

    /// Nearest hit of the ray `origin + t * dir`, `t_min <= t <= t_max`, on either side of a
    /// triangle. `None` for a zero or non-finite `dir`.
    pub fn intersect_ray(&self, origin: Vec3, dir: Vec3, t_min: f32, t_max: f32) -> Option<RayHit> {
        let ray = Ray::new(origin, dir)?;
        let root = self.nodes.first()?;
        let mut best_t = t_max;
        let mut best: Option<(usize, [f32; 3])> = None;
        let mut stack: Stack<(u32, f32), STACK> = Stack::new((0, 0.0));
        if let Some(t) = ray.enter(root, t_min, best_t) {
            stack.push((0, t));
        }
        while let Some((ni, t_enter)) = stack.pop() {
            if t_enter > best_t {
                continue;
            }
            let node = &self.nodes[ni as usize];
            if node.count > 0 {
                let s = node.index as usize;
                for k in s..s + node.count as usize {
                    if let Some((t, bary)) = ray.triangle(&self.tris[k], t_min, best_t) {
                        best_t = t;
                        best = Some((k, bary));
                    }
                }
            } else {
                let (l, r) = (node.index, node.index + 1);
                let tl = ray.enter(&self.nodes[l as usize], t_min, best_t);
                let tr = ray.enter(&self.nodes[r as usize], t_min, best_t);
                match (tl, tr) {
                    (Some(a), Some(b)) => {
                        // Far child first, so the near one is popped next.
                        if a <= b {
                            stack.push((r, b));
                            stack.push((l, a));
                        } else {
                            stack.push((l, a));
                            stack.push((r, b));
                        }
                    }
                    (Some(a), None) => stack.push((l, a)),
                    (None, Some(b)) => stack.push((r, b)),
                    (None, None) => {}
                }
            }
        }
        best.map(|(k, bary)| RayHit { face: self.tri_face[k], t: best_t, bary })
    }

    /// Whether the ray hits any triangle for `t_min <= t <= t_max` (stops at the first hit).
    pub fn occluded(&self, origin: Vec3, dir: Vec3, t_min: f32, t_max: f32) -> bool {
        let (Some(ray), Some(root)) = (Ray::new(origin, dir), self.nodes.first()) else { return false };
        if ray.enter(root, t_min, t_max).is_none() {
            return false;
        }
        let mut stack: Stack<u32, STACK> = Stack::new(0);
        stack.push(0);
        while let Some(ni) = stack.pop() {
            let node = &self.nodes[ni as usize];
            if node.count > 0 {
                let s = node.index as usize;
                if self.tris[s..s + node.count as usize].iter().any(|t| ray.triangle(t, t_min, t_max).is_some()) {
                    return true;
                }
            } else {
                for c in [node.index, node.index + 1] {
                    if ray.enter(&self.nodes[c as usize], t_min, t_max).is_some() {
                        stack.push(c);
                    }
                }
            }
        }
        false
    }

    /// [`closest_point`](Self::closest_point) for every point, on rayon. Where there is no answer
    /// (a tree without triangles, a non-finite point) the entry is
    /// `{ face: NONE, point: p, bary: [0; 3], distance: ∞ }`.
    pub fn closest_points(&self, points: &[Vec3]) -> Vec<ClosestHit> {
        points
            .par_iter()
            .map(|&p| {
                self.closest_point(p).unwrap_or(ClosestHit {
                    face: NONE,
                    point: p,
                    bary: [0.0; 3],
                    distance: f32::INFINITY,
                })
            })
            .collect()
    }

    /// [`signed_distance`](Self::signed_distance) for every point, on rayon (+∞ for a tree
    /// without triangles, NaN for a non-finite point).
    pub fn signed_distances(&self, points: &[Vec3]) -> Vec<f32> {
        points
            .par_iter()
            .map(|&p| match self.signed_distance(p) {
                Some((d, _)) => d,
                None if self.tris.is_empty() => f32::INFINITY,
                None => f32::NAN,
            })
            .collect()
    }

    fn to_hit(&self, n: Nearest) -> ClosestHit {
        ClosestHit {
            face: self.tri_face[n.tri],
            point: n.point.as_vec3(),
            bary: n.bary.map(|b| b as f32),
            distance: n.d2.sqrt() as f32,
        }
    }

    /// Best-first closest-point search: boxes farther than the best distance so far are pruned,
    /// and of two children the nearer is visited first.
    fn nearest_impl(&self, p: Vec3, max_distance: f32) -> Option<Nearest> {
        let root = self.nodes.first()?;
        if max_distance.is_nan() || max_distance < 0.0 || !p.is_finite() {
            return None;
        }
        let pd = p.as_dvec3();
        let mut best2 = (max_distance as f64) * (max_distance as f64);
        // Box distances are f32; compare them against a slightly inflated bound so that rounding
        // never prunes a box holding a triangle at (or just under) the best distance.
        let prune = |b2: f64| (b2 as f32) * (1.0 + 1e-6);
        let mut limit = prune(best2);
        let mut best: Option<Nearest> = None;
        let mut stack: Stack<(u32, f32), STACK> = Stack::new((0, 0.0));
        let d0 = root.dist2(p);
        if d0 <= limit {
            stack.push((0, d0));
        }
        while let Some((ni, d2)) = stack.pop() {
            if d2 > limit {
                continue;
            }
            let node = &self.nodes[ni as usize];
            if node.count > 0 {
                let s = node.index as usize;
                for k in s..s + node.count as usize {
                    let tri = &self.tris[k];
                    // The triangle's own box bounds its distance from below: a cheap f32 reject.
                    let (lo, hi) = (vmin(vmin(tri[0], tri[1]), tri[2]), vmax(vmax(tri[0], tri[1]), tri[2]));
                    if vmax(vmax(lo - p, p - hi), Vec3::ZERO).length_squared() > limit {
                        continue;
                    }
                    let [a, b, c] = tri.map(|v| v.as_dvec3());
                    let (q, bary) = closest_on_triangle(pd, a, b, c);
                    let e2 = (pd - q).length_squared();
                    if e2 < best2 || (best.is_none() && e2 <= best2) {
                        best2 = e2;
                        limit = prune(best2);
                        best = Some(Nearest { tri: k, point: q, bary, d2: e2 });
                    }
                }
            } else {
                let (l, r) = (node.index, node.index + 1);
                let dl = self.nodes[l as usize].dist2(p);
                let dr = self.nodes[r as usize].dist2(p);
                let ((near, dn), (far, df)) = if dl <= dr { ((l, dl), (r, dr)) } else { ((r, dr), (l, dl)) };
                if df <= limit {
                    stack.push((far, df));
                }
                if dn <= limit {
                    stack.push((near, dn));
                }
            }
        }
        best
    }

    /// The pseudo-normal of the feature of `face` that barycentrics `bary` lie on: the face
    /// interior, one of its edges (one coordinate ≈ 0) or a corner (two ≈ 0).
    fn pseudo_normal(&self, face: u32, bary: [f64; 3]) -> Vec3 {
        let f = face as usize;
        let own = self.face_normal[f];
        let z = bary.map(|b| b <= FEATURE_TOL);
        let n = match z {
            // Edge k runs from corner k to corner k + 1; it is where the third coordinate is 0.
            [false, false, true] => self.edge_normal[self.face_edges[f][0] as usize],
            [true, false, false] => self.edge_normal[self.face_edges[f][1] as usize],
            [false, true, false] => self.edge_normal[self.face_edges[f][2] as usize],
            [false, true, true] => self.vertex_normal[self.faces[f][0] as usize],
            [true, false, true] => self.vertex_normal[self.faces[f][1] as usize],
            [true, true, false] => self.vertex_normal[self.faces[f][2] as usize],
            _ => own,
        };
        // Cancelling normals (non-manifold or inconsistently oriented neighbours): fall back.
        if n == Vec3::ZERO { own } else { n }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bvh_nodes_nest_and_every_triangle_is_in_one_leaf() {
        let mesh = TriMesh::icosphere(Vec3::new(1.0, 2.0, 3.0), 50.0, 4);
        let bvh = TriangleBvh::new(&mesh);
        assert_eq!(bvh.num_triangles(), mesh.faces.len());
        let mut seen = vec![0u32; bvh.tris.len()];
        let mut stack = vec![(0usize, 0usize)];
        let mut max_depth = 0;
        while let Some((ni, depth)) = stack.pop() {
            max_depth = max_depth.max(depth);
            let n = bvh.nodes[ni];
            if n.count > 0 {
                assert!(n.count as usize <= LEAF_SIZE);
                for k in n.index..n.index + n.count {
                    seen[k as usize] += 1;
                    for v in bvh.tris[k as usize] {
                        assert!(v.cmpge(n.lo).all() && v.cmple(n.hi).all());
                    }
                }
            } else {
                for c in [n.index as usize, n.index as usize + 1] {
                    let ch = bvh.nodes[c];
                    assert!(ch.lo.cmpge(n.lo).all() && ch.hi.cmple(n.hi).all());
                    stack.push((c, depth + 1));
                }
            }
        }
        assert!(seen.iter().all(|&s| s == 1));
        assert!(max_depth < 40, "depth {max_depth}");
    }

    #[test]
    fn pseudo_normals_of_a_closed_sphere_point_outward() {
        let c = Vec3::new(0.0, 0.0, 0.0);
        let mesh = TriMesh::icosphere(c, 10.0, 2);
        let bvh = TriangleBvh::new(&mesh);
        for (v, n) in mesh.positions.iter().zip(&bvh.vertex_normal) {
            assert!(n.dot(v.normalize()) > 0.99);
        }
        for (f, e) in mesh.faces.iter().zip(&bvh.face_edges) {
            for k in 0..3 {
                let mid = (mesh.positions[f[k] as usize] + mesh.positions[f[(k + 1) % 3] as usize]) * 0.5;
                assert!(bvh.edge_normal[e[k] as usize].dot(mid.normalize()) > 0.99);
            }
        }
    }
}
