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
//!
//! Files: `triangle_bvh.rs` (the triangle tree and its queries; `geometry::bvh` is the motion
//! format), `build.rs` (its SAH build), `triangle.rs` (closest point on a triangle, the watertight
//! ray test), `kdtree.rs` (the point tree), `surface.rs` (pushing points out of a closed surface,
//! ambient occlusion).

mod build;
mod kdtree;
mod surface;
mod triangle;
mod triangle_bvh;

pub use kdtree::PointKdTree;
pub use surface::{ambient_occlusion, outward_direction, push_outside};
pub use triangle_bvh::TriangleBvh;

use crate::mesh::NONE;
use glam::Vec3;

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
