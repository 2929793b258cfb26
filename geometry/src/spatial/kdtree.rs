//! The k-d tree over points.

use super::*;
use rayon::prelude::*;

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

#[cfg(test)]
mod tests {
    use super::*;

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
