//! The tree's build: binned surface-area-heuristic splits, object-median splits below
//! `SAH_MAX_DEPTH`.

use super::*;

/// A triangle during the build: its box, the box's centre and its mesh face. The build permutes
/// these in place (no indirection, so the passes over a node's range read memory in order).
#[derive(Clone, Copy)]
pub(super) struct Prim {
    pub(super) bx: Aabb,
    pub(super) centroid: Vec3,
    pub(super) face: u32,
}

/// Builds the node array; reorders `prims` into leaf order.
pub(super) fn build_bvh(prims: &mut [Prim]) -> Vec<Node> {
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
