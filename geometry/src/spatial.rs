//! Spatial queries: a bounding-volume hierarchy over a triangle mesh's faces (closest points,
//! signed distances, ray casts), a k-d tree over points (nearest neighbour, radius queries) and
//! ambient occlusion by ray casting. All lengths are millimetres.
//!
//! Both trees are built once (the BVH can also be refitted to moved vertices) and then only read,
//! so every query takes `&self` and the batch queries run on rayon. Queries are iterative over an
//! explicit fixed-size stack, with no allocation.
//!
//! Speed: a closest-point query costs a few microseconds when the point is near the surface (the
//! registration case). It degrades toward the middle of a nearly spherical mesh, where every face
//! lies within the chord error of the nearest and no box bound can prune (about 2 ms near the
//! centre of an 82k-face icosphere).
//!
//! Precision: positions are stored in `f32`; the closest point on a triangle (and so distances and
//! the signed-distance sign) is computed in `f64` from those `f32` positions, and ray–triangle
//! tests use the watertight formulation (Woop, Benthin & Wald 2013) in `f32` with an `f64`
//! fallback on exact edge hits, so a ray through a shared edge or vertex hits at least one face.
//!
//! Degenerate faces — zero or near-zero area (height below 1e-6 of the longest edge), non-finite
//! corners, or a corner index out of range — are left out of the tree: they are never returned
//! by a query and add nothing to the pseudo-normals. [`TriangleBvh::num_skipped_faces`] counts
//! them. [`TriangleBvh::refit`] follows a deforming mesh (same faces) without a rebuild.

use crate::mesh::{NONE, TriMesh};
use glam::{DVec3, Vec3};
use rayon::prelude::*;
use std::collections::HashMap;

/// Most triangles in a leaf.
const LEAF_SIZE: usize = 4;
/// Centroid bins per axis of the binned surface-area-heuristic split.
const SAH_BINS: usize = 16;
/// Below this depth nodes split by SAH; deeper ones by the object median, which halves the count,
/// so the tree is at most `SAH_MAX_DEPTH + 32` deep and fits the traversal stack.
const SAH_MAX_DEPTH: usize = 40;
/// Traversal stack entries: a depth-first walk holds at most depth + 1.
const STACK: usize = 96;
/// A face whose height is below this fraction of its longest edge is treated as degenerate.
const DEGENERATE_RATIO: f64 = 1e-6;
/// A barycentric coordinate at most this is taken as zero when classifying the closest feature.
const FEATURE_TOL: f64 = 1e-5;
/// Slab-test far-distance inflation, 1 + 2γ₃ (Ize 2013), so rounding never culls a true hit.
const SLAB_ROBUST: f32 = 1.0 + 2.0 * (3.0 * f32::EPSILON * 0.5) / (1.0 - 3.0 * f32::EPSILON * 0.5);
/// Points per k-d tree leaf.
const KD_LEAF_SIZE: usize = 8;

/// The nearest point of a mesh to a query point.
#[derive(Clone, Copy, Debug)]
pub struct ClosestHit {
    /// Face index into the mesh the tree was built from ([`NONE`] in the placeholder that
    /// [`TriangleBvh::closest_points`] returns where there is no answer).
    pub face: u32,
    pub point: Vec3,
    /// Barycentric coordinates of `point` over the face's three corners, in corner order.
    pub bary: [f32; 3],
    /// Euclidean distance from the query point to `point` (mm).
    pub distance: f32,
}

/// The nearest intersection of a ray with a mesh.
#[derive(Clone, Copy, Debug)]
pub struct RayHit {
    pub face: u32,
    /// Ray parameter: the hit point is `origin + t * dir` (in units of `dir`'s length).
    pub t: f32,
    /// Barycentric coordinates of the hit point over the face's corners, in corner order.
    pub bary: [f32; 3],
}

// Plain compare-and-select min/max (one instruction each): the hot loops never see NaN from valid
// input, and where a NaN does come in (a refit to non-finite positions) any answer is acceptable
// as long as nothing panics.
#[inline(always)]
fn fmin(a: f32, b: f32) -> f32 {
    if a < b { a } else { b }
}
#[inline(always)]
fn fmax(a: f32, b: f32) -> f32 {
    if a > b { a } else { b }
}
#[inline(always)]
fn vmin(a: Vec3, b: Vec3) -> Vec3 {
    Vec3::new(fmin(a.x, b.x), fmin(a.y, b.y), fmin(a.z, b.z))
}
#[inline(always)]
fn vmax(a: Vec3, b: Vec3) -> Vec3 {
    Vec3::new(fmax(a.x, b.x), fmax(a.y, b.y), fmax(a.z, b.z))
}

#[derive(Clone, Copy, Debug)]
struct Aabb {
    lo: Vec3,
    hi: Vec3,
}

impl Aabb {
    const EMPTY: Aabb = Aabb { lo: Vec3::splat(f32::INFINITY), hi: Vec3::splat(f32::NEG_INFINITY) };

    fn union(self, o: Aabb) -> Aabb {
        Aabb { lo: vmin(self.lo, o.lo), hi: vmax(self.hi, o.hi) }
    }

    fn grow(&mut self, p: Vec3) {
        self.lo = vmin(self.lo, p);
        self.hi = vmax(self.hi, p);
    }

    /// Half the surface area (the SAH only compares ratios); zero for an empty box.
    fn half_area(&self) -> f32 {
        let d = (self.hi - self.lo).max(Vec3::ZERO);
        d.x * d.y + d.y * d.z + d.z * d.x
    }
}

/// 32 bytes. `count == 0`: an inner node whose children are `index` and `index + 1`; otherwise a
/// leaf over the triangles `index .. index + count` (in tree order).
#[derive(Clone, Copy, Debug)]
struct Node {
    lo: Vec3,
    count: u32,
    hi: Vec3,
    index: u32,
}

impl Node {
    const PLACEHOLDER: Node = Node { lo: Vec3::ZERO, count: 0, hi: Vec3::ZERO, index: 0 };

    /// Squared distance from `p` to the box (zero inside).
    #[inline]
    fn dist2(&self, p: Vec3) -> f32 {
        vmax(vmax(self.lo - p, p - self.hi), Vec3::ZERO).length_squared()
    }
}

/// A fixed-capacity stack for the traversals (no allocation per query).
struct Stack<T: Copy, const N: usize> {
    items: [T; N],
    len: usize,
}

impl<T: Copy, const N: usize> Stack<T, N> {
    fn new(fill: T) -> Self {
        Self { items: [fill; N], len: 0 }
    }
    #[inline]
    fn push(&mut self, v: T) {
        // The builders bound the depth, so this cannot overflow (checked there).
        self.items[self.len] = v;
        self.len += 1;
    }
    #[inline]
    fn pop(&mut self) -> Option<T> {
        if self.len == 0 {
            None
        } else {
            self.len -= 1;
            Some(self.items[self.len])
        }
    }
}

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
        self.update_normals(positions);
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

/// A triangle during the build: its box, the box's centre and its mesh face. The build permutes
/// these in place (no indirection, so the passes over a node's range read memory in order).
#[derive(Clone, Copy)]
struct Prim {
    bx: Aabb,
    centroid: Vec3,
    face: u32,
}

/// Builds the node array; reorders `prims` into leaf order.
fn build_bvh(prims: &mut [Prim]) -> Vec<Node> {
    if prims.is_empty() {
        return Vec::new();
    }
    let mut nodes = Vec::with_capacity(2 * prims.len() / LEAF_SIZE + 1);
    nodes.push(Node::PLACEHOLDER);
    // (node, start, end, depth)
    let mut work = vec![(0usize, 0usize, prims.len(), 0usize)];
    while let Some((ni, start, end, depth)) = work.pop() {
        assert!(depth + 1 < STACK, "BVH depth {depth} exceeds the traversal stack");
        let slice = &mut prims[start..end];
        let mut bb = Aabb::EMPTY;
        let mut cb = Aabb::EMPTY;
        for p in slice.iter() {
            bb = bb.union(p.bx);
            cb.grow(p.centroid);
        }
        let n = end - start;
        if n <= LEAF_SIZE {
            nodes[ni] = Node { lo: bb.lo, count: n as u32, hi: bb.hi, index: start as u32 };
            continue;
        }
        let split = if depth < SAH_MAX_DEPTH { sah_split(slice, &cb) } else { None };
        let mid = start + split.unwrap_or_else(|| median_split(slice, &cb));
        let left = nodes.len();
        nodes.push(Node::PLACEHOLDER);
        nodes.push(Node::PLACEHOLDER);
        nodes[ni] = Node { lo: bb.lo, count: 0, hi: bb.hi, index: left as u32 };
        work.push((left + 1, mid, end, depth + 1));
        work.push((left, start, mid, depth + 1));
    }
    nodes
}

#[inline]
fn bin_of(c: f32, lo: f32, scale: f32) -> usize {
    // `as` saturates (negative and NaN → 0).
    (((c - lo) * scale) as usize).min(SAH_BINS - 1)
}

/// Binned SAH over the three axes. Partitions `slice` and returns the size of the left part, or
/// `None` when no bin boundary separates the centroids.
fn sah_split(slice: &mut [Prim], cb: &Aabb) -> Option<usize> {
    let ext = cb.hi - cb.lo;
    let usable = [0, 1, 2].map(|a| ext[a] > 0.0);
    // Axes of zero (or NaN) extent get scale 0: everything in bin 0, and no split is considered.
    let scale = Vec3::from_array([0, 1, 2].map(|a| if usable[a] { SAH_BINS as f32 / ext[a] } else { 0.0 }));
    // One pass bins the primitives along all three axes.
    let mut count = [[0usize; SAH_BINS]; 3];
    let mut bins = [[Aabb::EMPTY; SAH_BINS]; 3];
    for p in slice.iter() {
        for axis in 0..3 {
            let b = bin_of(p.centroid[axis], cb.lo[axis], scale[axis]);
            count[axis][b] += 1;
            bins[axis][b] = bins[axis][b].union(p.bx);
        }
    }
    let mut best: Option<(f32, usize, usize)> = None; // (cost, axis, last left bin)
    for axis in (0..3).filter(|&a| usable[a]) {
        let (count, bins) = (&count[axis], &bins[axis]);
        let mut right_area = [0f32; SAH_BINS];
        let mut right_count = [0usize; SAH_BINS];
        let (mut acc, mut c) = (Aabb::EMPTY, 0);
        for i in (1..SAH_BINS).rev() {
            acc = acc.union(bins[i]);
            c += count[i];
            right_area[i] = acc.half_area();
            right_count[i] = c;
        }
        let (mut acc, mut c) = (Aabb::EMPTY, 0);
        for i in 0..SAH_BINS - 1 {
            acc = acc.union(bins[i]);
            c += count[i];
            if c == 0 || right_count[i + 1] == 0 {
                continue;
            }
            let cost = acc.half_area() * c as f32 + right_area[i + 1] * right_count[i + 1] as f32;
            if best.is_none_or(|(b, _, _)| cost < b) {
                best = Some((cost, axis, i));
            }
        }
    }
    let (_, axis, last) = best?;
    let (mut i, mut j) = (0, slice.len());
    while i < j {
        if bin_of(slice[i].centroid[axis], cb.lo[axis], scale[axis]) <= last {
            i += 1;
        } else {
            j -= 1;
            slice.swap(i, j);
        }
    }
    Some(i)
}

/// Object-median split along the widest centroid axis; returns the size of the left half.
fn median_split(slice: &mut [Prim], cb: &Aabb) -> usize {
    let ext = (cb.hi - cb.lo).max(Vec3::ZERO);
    let axis = if ext.x >= ext.y && ext.x >= ext.z {
        0
    } else if ext.y >= ext.z {
        1
    } else {
        2
    };
    let mid = slice.len() / 2;
    slice.select_nth_unstable_by(mid, |a, b| a.centroid[axis].total_cmp(&b.centroid[axis]));
    mid
}

/// The closest point of triangle `abc` to `p` and its barycentrics, by the Voronoi regions of the
/// corners, edges and interior (Ericson, Real-Time Collision Detection, §5.1.5). Written to stay
/// finite for collapsed triangles too: a zero denominator or an interior answer outside the
/// triangle (rounding on slivers) falls back to the nearest of the three edges.
fn closest_on_triangle(p: DVec3, a: DVec3, b: DVec3, c: DVec3) -> (DVec3, [f64; 3]) {
    let ab = b - a;
    let ac = c - a;
    let ap = p - a;
    let d1 = ab.dot(ap);
    let d2 = ac.dot(ap);
    if d1 <= 0.0 && d2 <= 0.0 {
        return (a, [1.0, 0.0, 0.0]);
    }
    let bp = p - b;
    let d3 = ab.dot(bp);
    let d4 = ac.dot(bp);
    if d3 >= 0.0 && d4 <= d3 {
        return (b, [0.0, 1.0, 0.0]);
    }
    // Edge ab: p projects inside it and lies on its outer side. (d1 − d3 = |ab|².)
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 && d1 - d3 > 0.0 {
        let v = d1 / (d1 - d3);
        return (a + v * ab, [1.0 - v, v, 0.0]);
    }
    let cp = p - c;
    let d5 = ab.dot(cp);
    let d6 = ac.dot(cp);
    if d6 >= 0.0 && d5 <= d6 {
        return (c, [0.0, 0.0, 1.0]);
    }
    // Edge ac. (d2 − d6 = |ac|².)
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 && d2 - d6 > 0.0 {
        let w = d2 / (d2 - d6);
        return (a + w * ac, [1.0 - w, 0.0, w]);
    }
    // Edge bc. (e + f = |bc|².)
    let va = d3 * d6 - d5 * d4;
    let (e, f) = (d4 - d3, d5 - d6);
    if va <= 0.0 && e >= 0.0 && f >= 0.0 && e + f > 0.0 {
        let w = e / (e + f);
        return (b + w * (c - b), [0.0, 1.0 - w, w]);
    }
    // Interior: va, vb, vc are proportional to the barycentrics (their sum is |ab × ac|²).
    let sum = va + vb + vc;
    if sum > 0.0 && sum.is_finite() {
        let v = vb / sum;
        let w = vc / sum;
        if v >= 0.0 && w >= 0.0 && v + w <= 1.0 {
            return (a + v * ab + w * ac, [1.0 - v - w, v, w]);
        }
    }
    closest_on_edges(p, a, b, c)
}

/// The nearest point to `p` on the three edges of `abc` (any of which may have zero length).
fn closest_on_edges(p: DVec3, a: DVec3, b: DVec3, c: DVec3) -> (DVec3, [f64; 3]) {
    let on = |s: DVec3, e: DVec3| {
        let d = e - s;
        let l2 = d.length_squared();
        let t = if l2 > 0.0 { ((p - s).dot(d) / l2).clamp(0.0, 1.0) } else { 0.0 };
        (s + t * d, t)
    };
    let (q0, t0) = on(a, b);
    let (q1, t1) = on(b, c);
    let (q2, t2) = on(c, a);
    let cands = [(q0, [1.0 - t0, t0, 0.0]), (q1, [0.0, 1.0 - t1, t1]), (q2, [t2, 0.0, 1.0 - t2])];
    let mut best = cands[0];
    for cand in &cands[1..] {
        if (p - cand.0).length_squared() < (p - best.0).length_squared() {
            best = *cand;
        }
    }
    best
}

/// A ray prepared for the slab test and the watertight triangle test.
struct Ray {
    org: Vec3,
    inv: Vec3,
    /// Axis permutation: `kz` is the dominant axis of the direction.
    k: [usize; 3],
    /// Shear: sx, sy, sz.
    s: [f32; 3],
}

impl Ray {
    fn new(org: Vec3, dir: Vec3) -> Option<Ray> {
        if !(org.is_finite() && dir.is_finite()) || dir == Vec3::ZERO {
            return None;
        }
        let a = dir.abs();
        let kz = if a.x >= a.y && a.x >= a.z {
            0
        } else if a.y >= a.z {
            1
        } else {
            2
        };
        let mut kx = (kz + 1) % 3;
        let mut ky = (kx + 1) % 3;
        // Keep the winding of the sheared triangle independent of the direction's sign.
        if dir[kz] < 0.0 {
            std::mem::swap(&mut kx, &mut ky);
        }
        let s = [dir[kx] / dir[kz], dir[ky] / dir[kz], 1.0 / dir[kz]];
        // A zero direction component would give 0 × ∞ = NaN for a slab through the origin; a huge
        // finite inverse keeps the slab test exact there.
        let inv = Vec3::from_array(dir.to_array().map(|d| {
            let i = 1.0 / d;
            if i.is_finite() { i } else { f32::MAX.copysign(d) }
        }));
        Some(Ray { org, inv, k: [kx, ky, kz], s })
    }

    /// Entry distance into the node's box clipped to `[t_min, t_max]`, or `None` when missed.
    #[inline]
    fn enter(&self, node: &Node, t_min: f32, t_max: f32) -> Option<f32> {
        let t0 = (node.lo - self.org) * self.inv;
        let t1 = (node.hi - self.org) * self.inv;
        let (lo, hi) = (vmin(t0, t1), vmax(t0, t1));
        let near = fmax(fmax(fmax(lo.x, lo.y), lo.z), t_min);
        let far = fmin(fmin(fmin(hi.x, hi.y), hi.z) * SLAB_ROBUST, t_max);
        if near <= far { Some(near) } else { None }
    }

    /// Watertight ray–triangle test (Woop, Benthin & Wald 2013), both sides: `(t, barycentrics)`
    /// for a hit with `t_min <= t <= t_max`.
    #[inline]
    fn triangle(&self, tri: &[Vec3; 3], t_min: f32, t_max: f32) -> Option<(f32, [f32; 3])> {
        let [kx, ky, kz] = self.k;
        let [sx, sy, sz] = self.s;
        let a = tri[0] - self.org;
        let b = tri[1] - self.org;
        let c = tri[2] - self.org;
        let (ax, ay) = (a[kx] - sx * a[kz], a[ky] - sy * a[kz]);
        let (bx, by) = (b[kx] - sx * b[kz], b[ky] - sy * b[kz]);
        let (cx, cy) = (c[kx] - sx * c[kz], c[ky] - sy * c[kz]);
        // Scaled barycentrics of corners a, b, c: 2-D edge functions of the opposite edges.
        let mut u = cx * by - cy * bx;
        let mut v = ax * cy - ay * cx;
        let mut w = bx * ay - by * ax;
        if u == 0.0 || v == 0.0 || w == 0.0 {
            let (ax, ay, bx, by, cx, cy) = (ax as f64, ay as f64, bx as f64, by as f64, cx as f64, cy as f64);
            u = (cx * by - cy * bx) as f32;
            v = (ax * cy - ay * cx) as f32;
            w = (bx * ay - by * ax) as f32;
        }
        if (u < 0.0 || v < 0.0 || w < 0.0) && (u > 0.0 || v > 0.0 || w > 0.0) {
            return None;
        }
        let det = u + v + w;
        if det == 0.0 || !det.is_finite() {
            return None;
        }
        let t = (u * (sz * a[kz]) + v * (sz * b[kz]) + w * (sz * c[kz])) / det;
        if !(t >= t_min && t <= t_max) {
            return None;
        }
        Some((t, [u / det, v / det, w / det]))
    }
}

/// k-d tree over points (e.g. a scan): nearest neighbour and radius queries. Non-finite points
/// are left out (never returned); indices refer to the slice the tree was built from.
#[derive(Clone)]
pub struct PointKdTree {
    nodes: Vec<KdNode>,
    /// Points in tree order, and their indices in the input.
    points: Vec<Vec3>,
    index: Vec<u32>,
}

/// `axis == 3`: a leaf over points `a .. a + b` (tree order); otherwise an inner node splitting
/// at `split` along `axis`: child `a` holds coordinates `<= split`, child `b` `>= split`.
#[derive(Clone, Copy, Debug)]
struct KdNode {
    split: f32,
    axis: u32,
    a: u32,
    b: u32,
}

const KD_LEAF: u32 = 3;

impl PointKdTree {
    /// Builds the tree by median splits along each cell's widest axis (leaves of ≤ 8 points).
    pub fn new(points: &[Vec3]) -> Self {
        let mut index: Vec<u32> = (0..points.len() as u32).filter(|&i| points[i as usize].is_finite()).collect();
        let mut nodes = Vec::new();
        if !index.is_empty() {
            nodes.push(KdNode { split: 0.0, axis: KD_LEAF, a: 0, b: 0 });
            let mut work = vec![(0usize, 0usize, index.len())];
            while let Some((ni, start, end)) = work.pop() {
                let n = end - start;
                if n <= KD_LEAF_SIZE {
                    nodes[ni] = KdNode { split: 0.0, axis: KD_LEAF, a: start as u32, b: n as u32 };
                    continue;
                }
                let slice = &mut index[start..end];
                let mut bb = Aabb::EMPTY;
                for &i in slice.iter() {
                    bb.grow(points[i as usize]);
                }
                let ext = bb.hi - bb.lo;
                let axis = if ext.x >= ext.y && ext.x >= ext.z {
                    0
                } else if ext.y >= ext.z {
                    1
                } else {
                    2
                };
                let mid = n / 2;
                slice.select_nth_unstable_by(mid, |&i, &j| {
                    points[i as usize][axis].total_cmp(&points[j as usize][axis])
                });
                let split = points[slice[mid] as usize][axis];
                let left = nodes.len();
                nodes.push(KdNode { split: 0.0, axis: KD_LEAF, a: 0, b: 0 });
                nodes.push(KdNode { split: 0.0, axis: KD_LEAF, a: 0, b: 0 });
                nodes[ni] = KdNode { split, axis: axis as u32, a: left as u32, b: left as u32 + 1 };
                work.push((left + 1, start + mid, end));
                work.push((left, start, start + mid));
            }
        }
        let pts = index.iter().map(|&i| points[i as usize]).collect();
        Self { nodes, points: pts, index }
    }

    /// Points in the tree (the finite input points).
    pub fn len(&self) -> usize {
        self.points.len()
    }

    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// The nearest point to `p`: (input index, distance). `None` for an empty tree or a
    /// non-finite `p`.
    pub fn nearest(&self, p: Vec3) -> Option<(u32, f32)> {
        if self.nodes.is_empty() || !p.is_finite() {
            return None;
        }
        let mut best2 = f32::INFINITY;
        let mut best: Option<usize> = None;
        let mut stack: Stack<(u32, f32), 64> = Stack::new((0, 0.0));
        stack.push((0, 0.0));
        while let Some((ni, bound2)) = stack.pop() {
            if bound2 > best2 || (best.is_some() && bound2 == best2) {
                continue;
            }
            let node = self.nodes[ni as usize];
            if node.axis == KD_LEAF {
                for k in node.a as usize..(node.a + node.b) as usize {
                    let d2 = (self.points[k] - p).length_squared();
                    if d2 < best2 || best.is_none() {
                        best2 = d2;
                        best = Some(k);
                    }
                }
            } else {
                let diff = p[node.axis as usize] - node.split;
                let (near, far) = if diff < 0.0 { (node.a, node.b) } else { (node.b, node.a) };
                // The far side lies at least |diff| away along this axis.
                stack.push((far, bound2.max(diff * diff)));
                stack.push((near, bound2));
            }
        }
        best.map(|k| (self.index[k], best2.sqrt()))
    }

    /// Input indices of all points within `radius` of `p` (inclusive), in increasing order.
    pub fn within(&self, p: Vec3, radius: f32) -> Vec<u32> {
        let mut out = Vec::new();
        if self.nodes.is_empty() || !p.is_finite() || radius.is_nan() || radius < 0.0 {
            return out;
        }
        let r2 = radius * radius;
        let mut stack: Stack<u32, 64> = Stack::new(0);
        stack.push(0);
        while let Some(ni) = stack.pop() {
            let node = self.nodes[ni as usize];
            if node.axis == KD_LEAF {
                for k in node.a as usize..(node.a + node.b) as usize {
                    if (self.points[k] - p).length_squared() <= r2 {
                        out.push(self.index[k]);
                    }
                }
            } else {
                let diff = p[node.axis as usize] - node.split;
                let (near, far) = if diff < 0.0 { (node.a, node.b) } else { (node.b, node.a) };
                if diff * diff <= r2 {
                    stack.push(far);
                }
                stack.push(near);
            }
        }
        out.sort_unstable();
        out
    }

    /// [`nearest`](Self::nearest) for every query, on rayon.
    pub fn nearest_many(&self, queries: &[Vec3]) -> Vec<Option<(u32, f32)>> {
        queries.par_iter().map(|&q| self.nearest(q)).collect()
    }
}

/// The unit direction of increasing distance from a closed surface at `p`, given its signed
/// distance `sd` and closest point `closest`: away from the closest point (towards it when
/// inside); `face_normal` (the closest face's) when `p` lies on the surface.
pub fn outward_direction(p: Vec3, sd: f32, closest: Vec3, face_normal: Vec3) -> Vec3 {
    let away = (p - closest) * sd.signum();
    if away.length() > 1e-3 { away.normalize() } else { face_normal.normalize_or_zero() }
}

/// Moves `p` to at least `clearance` outside the closed surface of `bvh` (`face_normals`: its
/// faces' unit normals): projected to `clearance + margin` along [`outward_direction`], repeated
/// (at most `max_pushes` times) because where the surface folds (an armpit, an arm against the
/// torso) one push can land too close to the other side; a push that bounced back goes along
/// the bisector of the two directions. `on_push` sees every push's direction.
pub fn push_outside(
    bvh: &TriangleBvh,
    face_normals: &[Vec3],
    mut p: Vec3,
    clearance: f32,
    margin: f32,
    max_pushes: usize,
    mut on_push: impl FnMut(Vec3),
) -> Vec3 {
    let mut previous: Option<Vec3> = None;
    for _ in 0..max_pushes {
        let Some((sd, hit)) = bvh.signed_distance(p) else { break };
        if sd >= clearance - 1e-3 {
            break;
        }
        let n = outward_direction(p, sd, hit.point, face_normals[hit.face as usize]);
        match previous {
            Some(q) if q.dot(n) < 0.5 => p += (q + n).normalize_or(n) * (clearance - sd).max(1.0),
            _ => p = hit.point + n * (clearance + margin),
        }
        on_push(n);
        previous = Some(n);
    }
    p
}

/// Ambient occlusion at surface points: the fraction of `rays` cosine-weighted hemisphere rays
/// around each normal that escape every occluder within `max_distance` (so 1 = fully open,
/// 0 = fully occluded). Deterministic: the directions are a Hammersley set mapped to the
/// cosine-weighted hemisphere (Malley's method), toroidally shifted per point by a hash of the
/// point's coordinates, so the same inputs give the same result on every run and thread count.
/// Rays start `bias` mm off the surface along the normal, rayon over points. Several occluder
/// meshes (e.g. body and clothing layers) are given as several BVHs.
///
/// A zero or non-finite normal, or `rays == 0`, gives 1 (no hemisphere to test).
pub fn ambient_occlusion(
    occluders: &[&TriangleBvh],
    points: &[Vec3],
    normals: &[Vec3],
    rays: usize,
    max_distance: f32,
    bias: f32,
) -> Vec<f32> {
    assert_eq!(points.len(), normals.len(), "one normal per point");
    points.par_iter().zip(normals).map(|(&p, &n)| ao_at(occluders, p, n, rays, max_distance, bias)).collect()
}

fn ao_at(occluders: &[&TriangleBvh], p: Vec3, n: Vec3, rays: usize, max_distance: f32, bias: f32) -> f32 {
    let n = n.normalize_or_zero();
    if rays == 0 || n == Vec3::ZERO {
        return 1.0;
    }
    let (t, b) = n.any_orthonormal_pair();
    let origin = p + n * bias;
    let h = splitmix64(
        (p.x.to_bits() as u64) ^ ((p.y.to_bits() as u64) << 21) ^ ((p.z.to_bits() as u64) << 42) ^ 0x5eed_a0a0,
    );
    let shift1 = (h >> 40) as f64 / (1u64 << 24) as f64;
    let shift2 = ((h >> 8) & 0xff_ffff) as f64 / (1u64 << 24) as f64;
    let mut open = 0usize;
    for i in 0..rays {
        let u1 = fract((i as f64 + 0.5) / rays as f64 + shift1);
        let u2 = fract(radical_inverse_2(i as u64) + shift2);
        let (r, z) = (u1.sqrt(), (1.0 - u1).max(0.0).sqrt());
        let phi = std::f64::consts::TAU * u2;
        let d = t * (r * phi.cos()) as f32 + b * (r * phi.sin()) as f32 + n * z as f32;
        if !occluders.iter().any(|o| o.occluded(origin, d, 0.0, max_distance)) {
            open += 1;
        }
    }
    open as f32 / rays as f32
}

fn fract(x: f64) -> f64 {
    x - x.floor()
}

/// Van der Corput radical inverse in base 2: the bits of `i` mirrored about the binary point.
fn radical_inverse_2(i: u64) -> f64 {
    i.reverse_bits() as f64 * (1.0 / 18446744073709551616.0)
}

fn splitmix64(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    x = (x ^ (x >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    x ^ (x >> 31)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn d(x: f64, y: f64, z: f64) -> DVec3 {
        DVec3::new(x, y, z)
    }

    #[test]
    fn closest_on_triangle_covers_all_seven_regions() {
        let (a, b, c) = (d(0.0, 0.0, 0.0), d(4.0, 0.0, 0.0), d(0.0, 4.0, 0.0));
        let cases = [
            (d(1.0, 1.0, 3.0), d(1.0, 1.0, 0.0), [0.5, 0.25, 0.25]), // interior
            (d(-1.0, -1.0, 2.0), a, [1.0, 0.0, 0.0]),                // corner a
            (d(6.0, -1.0, 0.0), b, [0.0, 1.0, 0.0]),                 // corner b
            (d(-1.0, 7.0, 0.0), c, [0.0, 0.0, 1.0]),                 // corner c
            (d(1.0, -2.0, 1.0), d(1.0, 0.0, 0.0), [0.75, 0.25, 0.0]), // edge ab
            (d(-3.0, 3.0, 0.0), d(0.0, 3.0, 0.0), [0.25, 0.0, 0.75]), // edge ac
            (d(3.0, 3.0, -1.0), d(2.0, 2.0, 0.0), [0.0, 0.5, 0.5]),  // edge bc
        ];
        for (p, q, bary) in cases {
            let (got, gb) = closest_on_triangle(p, a, b, c);
            assert!((got - q).length() < 1e-12, "{p}: {got} != {q}");
            for k in 0..3 {
                assert!((gb[k] - bary[k]).abs() < 1e-12, "{p}: bary {gb:?} != {bary:?}");
            }
            let back = a * gb[0] + b * gb[1] + c * gb[2];
            assert!((back - got).length() < 1e-12);
        }
    }

    #[test]
    fn closest_on_collapsed_triangles_stays_finite_and_exact() {
        let p = d(1.0, 2.0, 3.0);
        // A point, a segment with a repeated corner, and three collinear corners.
        let cases = [
            [d(0.0, 0.0, 0.0); 3],
            [d(0.0, 0.0, 0.0), d(0.0, 0.0, 0.0), d(4.0, 0.0, 0.0)],
            [d(0.0, 0.0, 0.0), d(2.0, 0.0, 0.0), d(4.0, 0.0, 0.0)],
        ];
        let expect = [d(0.0, 0.0, 0.0), d(1.0, 0.0, 0.0), d(1.0, 0.0, 0.0)];
        for ([a, b, c], e) in cases.into_iter().zip(expect) {
            let (q, bary) = closest_on_triangle(p, a, b, c);
            assert!((q - e).length() < 1e-12, "{q} != {e}");
            assert!(bary.iter().all(|x| x.is_finite()) && (bary.iter().sum::<f64>() - 1.0).abs() < 1e-12);
            assert!((a * bary[0] + b * bary[1] + c * bary[2] - q).length() < 1e-12);
        }
    }

    #[test]
    fn watertight_ray_triangle_hits_corners_and_edges_and_reports_barycentrics() {
        let tri = [Vec3::new(0.0, 0.0, 0.0), Vec3::new(1.0, 0.0, 0.0), Vec3::new(0.0, 1.0, 0.0)];
        let dir = Vec3::new(0.0, 0.0, -1.0);
        let ray = Ray::new(Vec3::new(0.25, 0.5, 2.0), dir).unwrap();
        let (t, bary) = ray.triangle(&tri, 0.0, 10.0).unwrap();
        assert!((t - 2.0).abs() < 1e-6);
        let hit = tri[0] * bary[0] + tri[1] * bary[1] + tri[2] * bary[2];
        assert!((hit - Vec3::new(0.25, 0.5, 0.0)).length() < 1e-6, "{hit}");
        // From below (the back side) too.
        let ray = Ray::new(Vec3::new(0.25, 0.5, -2.0), -dir).unwrap();
        assert!(ray.triangle(&tri, 0.0, 10.0).is_some());
        // Exactly on a corner and on an edge.
        for o in [Vec3::new(0.0, 0.0, 1.0), Vec3::new(0.5, 0.5, 1.0), Vec3::new(0.5, 0.0, 1.0)] {
            assert!(Ray::new(o, dir).unwrap().triangle(&tri, 0.0, 10.0).is_some(), "{o}");
        }
        // Outside, and outside the t range.
        assert!(Ray::new(Vec3::new(0.6, 0.6, 1.0), dir).unwrap().triangle(&tri, 0.0, 10.0).is_none());
        assert!(Ray::new(Vec3::new(0.2, 0.2, 1.0), dir).unwrap().triangle(&tri, 0.0, 0.5).is_none());
        assert!(Ray::new(Vec3::ZERO, Vec3::ZERO).is_none());
    }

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

    #[test]
    fn radical_inverse_mirrors_bits() {
        assert_eq!(radical_inverse_2(0), 0.0);
        assert_eq!(radical_inverse_2(1), 0.5);
        assert_eq!(radical_inverse_2(2), 0.25);
        assert_eq!(radical_inverse_2(3), 0.75);
        assert_eq!(radical_inverse_2(5), 0.625);
    }

    #[test]
    fn kd_tree_skips_non_finite_points_and_handles_duplicates() {
        let mut pts = vec![Vec3::splat(1.0); 40];
        pts.push(Vec3::new(f32::NAN, 0.0, 0.0));
        pts.push(Vec3::new(5.0, 0.0, 0.0));
        let t = PointKdTree::new(&pts);
        assert_eq!(t.len(), 41);
        assert_eq!(t.nearest(Vec3::new(4.0, 0.0, 0.0)), Some((41, 1.0)));
        assert_eq!(t.within(Vec3::splat(1.0), 0.0).len(), 40);
        assert!(PointKdTree::new(&[]).nearest(Vec3::ZERO).is_none());
    }
}
