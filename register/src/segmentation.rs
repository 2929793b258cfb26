//! Stage 2 of the registration (supplementary §1.3, "Mesh segmentation"): label every vertex of a
//! tracked single-layer surface as **outer** (upper-body clothing) or **inner** (skin, pants,
//! everything else).
//!
//! 1. [`vote`]: the mesh is rasterised in every camera (z-buffer, both facings), each vertex that
//!    is visible there ([`vertex_visibility`], plus a grazing-angle limit) reads the clothing part
//!    label at the pixel its projection falls in, and the views vote. Background pixels cast no
//!    vote. A vertex with fewer than [`SegmentationConfig::min_views`] votes is *undetermined*
//!    (the seed: "frequent below the armpit"); the others take the majority (a tie is
//!    undetermined too).
//! 2. [`mrf_labels`]: a binary Markov random field over the mesh graph (vertices and edges),
//!    minimised exactly by an s–t minimum cut ([`min_cut`], Dinic's algorithm). It fills the
//!    undetermined regions and removes isolated noisy votes.
//!
//! # The energy
//!
//! For labels `x_v ∈ {inner, outer}`:
//!
//! `E(x) = Σ_v D_v(x_v) + Σ_{(a,b) ∈ edges} w_ab [x_a ≠ x_b]`
//!
//! * Data term, from the vote fraction `f_v = outer_votes / views` of a vertex with at least
//!   `min_views` votes: `D_v(outer) = data_weight · (1 − f_v)`, `D_v(inner) = data_weight · f_v`.
//!   An undetermined vertex has the same cost for both labels (zero): only its neighbours decide.
//! * Pairwise Potts term: `w_ab = smoothness`, times `|a − b| / mean edge length` when
//!   `length_weighted` (so the cost of a label boundary is proportional to its length on the
//!   surface, independent of the local sampling density).
//!
//! Outer = source side of the cut. Where both labels cost the same (a connected region that holds
//! no determined vertex at all), the vertex is labelled inner.

use geometry::camera::Camera;
use geometry::mesh::TriMesh;
use geometry::raster::{rasterize, vertex_visibility};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

/// Settings of the mesh segmentation (a section of the registration config).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct SegmentationConfig {
    /// A vertex needs at least this many (non-background) votes to be determined. Seed: 3.
    pub min_views: usize,
    /// The label of upper-body clothing in the capture's part-label images.
    pub outer_label: u8,
    /// The label of background pixels: they cast no vote.
    pub background_label: u8,
    /// Potts cost per mesh edge whose endpoints get different labels (in units of the data term).
    pub smoothness: f32,
    /// Scale of the data term: the cost of labelling a unanimously voted vertex against its votes.
    pub data_weight: f32,
    /// Multiply each edge's Potts cost by its length over the mean edge length.
    pub length_weighted: bool,
    /// Depth tolerance of the visibility test (mm): a vertex up to this far behind the z-buffer
    /// still counts as visible.
    pub visibility_tolerance_mm: f32,
    /// A view votes only where the cosine between the vertex normal and the direction to the
    /// camera is at least this (labels at grazing angles sit on silhouettes and are unreliable).
    pub min_view_cos: f32,
}

impl Default for SegmentationConfig {
    fn default() -> Self {
        Self {
            min_views: 3,
            outer_label: 1,
            background_label: 0,
            smoothness: 0.5,
            data_weight: 1.0,
            length_weighted: true,
            visibility_tolerance_mm: 5.0,
            min_view_cos: 0.1,
        }
    }
}

/// One camera and its part-label image.
#[derive(Clone, Copy, Debug)]
pub struct LabelView<'a> {
    pub camera: &'a Camera,
    /// Row-major, `camera.width × camera.height`, row 0 at the top (pixel `(x, y)` at `y·W + x`).
    pub labels: &'a [u8],
}

impl LabelView<'_> {
    /// Panics, naming `caller` and the camera, when the label image's size is not the camera's.
    pub fn assert_sized(&self, caller: &str) {
        let cam = self.camera;
        assert_eq!(
            self.labels.len(),
            cam.width as usize * cam.height as usize,
            "{caller}: camera '{}' is {} × {} but its label image has {} pixels",
            cam.name,
            cam.width,
            cam.height,
            self.labels.len()
        );
    }
}

/// The per-vertex outcome of the multi-view vote.
#[derive(Clone, Debug, PartialEq)]
pub struct VoteResult {
    /// Views in which the vertex was visible and saw the outer label.
    pub outer_votes: Vec<u32>,
    /// Views in which the vertex was visible and saw a non-background label.
    pub views: Vec<u32>,
    /// `Some(outer?)` (strict majority) where `views ≥ min_views` and the vote is not tied, else
    /// `None`.
    pub labels: Vec<Option<bool>>,
}

impl VoteResult {
    /// Builds the labels from vote counts (the rule of [`vote`]).
    pub fn from_counts(outer_votes: Vec<u32>, views: Vec<u32>, min_views: usize) -> Self {
        assert_eq!(outer_votes.len(), views.len(), "VoteResult: outer_votes and views differ in length");
        let labels = outer_votes
            .iter()
            .zip(&views)
            .map(|(&o, &n)| {
                assert!(o <= n, "VoteResult: {o} outer votes out of {n} views");
                (n as usize >= min_views.max(1) && 2 * o != n).then_some(2 * o > n)
            })
            .collect();
        Self { outer_votes, views, labels }
    }

    /// Vertex fraction whose vote label is `Some(truth)` (undetermined counts as wrong).
    pub fn accuracy(&self, truth: &[bool]) -> f64 {
        assert_eq!(truth.len(), self.labels.len());
        let ok = self.labels.iter().zip(truth).filter(|(l, t)| **l == Some(**t)).count();
        ok as f64 / truth.len().max(1) as f64
    }
}

/// Multi-view majority vote of the part labels at each vertex's projection (see the module doc).
/// Cameras are processed in parallel (rayon).
///
/// Panics when a label image's size does not match its camera or a camera is invalid.
pub fn vote(mesh: &TriMesh, views: &[LabelView], cfg: &SegmentationConfig) -> VoteResult {
    let n = mesh.num_vertices();
    views.iter().for_each(|v| v.assert_sized("segmentation::vote"));
    let normals = mesh.vertex_normals();
    let (outer_votes, counted) = views
        .par_iter()
        .map(|view| {
            let cam = view.camera;
            let frags = rasterize(cam, &[mesh], false);
            let visible = vertex_visibility(cam, &frags, &mesh.positions, &normals, cfg.visibility_tolerance_mm);
            let centre = cam.centre();
            let w = cam.width as usize;
            let mut outer = vec![0u32; n];
            let mut seen = vec![0u32; n];
            for v in 0..n {
                if !visible[v] {
                    continue;
                }
                let p = mesh.positions[v];
                let to_cam = (centre - p).normalize_or_zero();
                if normals[v].dot(to_cam) < cfg.min_view_cos {
                    continue;
                }
                let Some((px, _)) = cam.project(p) else { continue };
                if !cam.in_image(px) {
                    continue;
                }
                let (x, y) = ((px.x.floor() as usize).min(w - 1), (px.y.floor() as usize).min(cam.height as usize - 1));
                let label = view.labels[y * w + x];
                if label == cfg.background_label {
                    continue;
                }
                seen[v] = 1;
                outer[v] = (label == cfg.outer_label) as u32;
            }
            (outer, seen)
        })
        .reduce(
            || (vec![0u32; n], vec![0u32; n]),
            |(mut o, mut s), (o2, s2)| {
                o.iter_mut().zip(o2).for_each(|(a, b)| *a += b);
                s.iter_mut().zip(s2).for_each(|(a, b)| *a += b);
                (o, s)
            },
        );
    VoteResult::from_counts(outer_votes, counted, cfg.min_views)
}

/// Refines the vote with the MRF of the module doc, solved exactly by [`min_cut`]. Returns one
/// flag per vertex, true = outer.
pub fn mrf_labels(mesh: &TriMesh, votes: &VoteResult, cfg: &SegmentationConfig) -> Vec<bool> {
    let n = mesh.num_vertices();
    assert_eq!(votes.views.len(), n, "segmentation::mrf_labels: {} votes for {n} vertices", votes.views.len());
    assert_eq!(votes.outer_votes.len(), n, "segmentation::mrf_labels: outer_votes and mesh differ in length");
    let wd = cfg.data_weight.max(0.0) as f64;
    let mut source = vec![0.0f64; n];
    let mut sink = vec![0.0f64; n];
    for v in 0..n {
        let views = votes.views[v];
        if views == 0 || (views as usize) < cfg.min_views {
            continue;
        }
        let f = votes.outer_votes[v] as f64 / views as f64;
        // Source side = outer: cutting s→v (v inner) costs D(inner), cutting v→t costs D(outer).
        // Only the difference matters; keep the non-negative part.
        let (d_outer, d_inner) = (wd * (1.0 - f), wd * f);
        let m = d_outer.min(d_inner);
        source[v] = d_inner - m;
        sink[v] = d_outer - m;
    }
    let edges = mesh.edges();
    let lens: Vec<f64> =
        edges.iter().map(|&[a, b]| (mesh.positions[a as usize] - mesh.positions[b as usize]).length() as f64).collect();
    let mean = lens.iter().sum::<f64>() / lens.len().max(1) as f64;
    let s = cfg.smoothness.max(0.0) as f64;
    let mut g = FlowGraph::new(n, &source, &sink);
    for (&[a, b], &l) in edges.iter().zip(&lens) {
        let w = if cfg.length_weighted && mean > 0.0 && l.is_finite() { s * l / mean } else { s };
        if w > 0.0 {
            g.add_arc_pair(a, b, w, w);
        }
    }
    g.max_flow();
    g.source_side()
}

/// [`vote`] then [`mrf_labels`].
pub fn segment(mesh: &TriMesh, views: &[LabelView], cfg: &SegmentationConfig) -> (VoteResult, Vec<bool>) {
    let votes = vote(mesh, views, cfg);
    let labels = mrf_labels(mesh, &votes, cfg);
    (votes, labels)
}

/// Minimum s–t cut of a graph of `num_nodes` nodes plus a source and a sink, by max-flow
/// (Dinic's algorithm: BFS level graph, blocking flows by depth-first search with current-arc
/// pointers).
///
/// * `source_caps[v]`: capacity of the arc source → v (paid when v ends on the sink side);
/// * `sink_caps[v]`: capacity of the arc v → sink (paid when v ends on the source side);
/// * `edges`: directed arcs `(u, v, c)`, paid when u is on the source side and v on the sink side
///   (add both directions for an undirected edge; parallel arcs add up).
///
/// Returns the cut value (summed from the original capacities of the arcs the returned partition
/// cuts, which equals the maximum flow) and per node whether it lies on the source side (the nodes
/// the source reaches in the final residual graph: the minimal source set among minimum cuts).
///
/// Panics when a capacity is negative or not finite, or a slice length or node index is wrong.
pub fn min_cut(
    num_nodes: usize,
    source_caps: &[f64],
    sink_caps: &[f64],
    edges: &[(u32, u32, f64)],
) -> (f64, Vec<bool>) {
    assert_eq!(source_caps.len(), num_nodes, "min_cut: {} source capacities for {num_nodes} nodes", source_caps.len());
    assert_eq!(sink_caps.len(), num_nodes, "min_cut: {} sink capacities for {num_nodes} nodes", sink_caps.len());
    let mut g = FlowGraph::new(num_nodes, source_caps, sink_caps);
    for &(u, v, c) in edges {
        assert!((u as usize) < num_nodes && (v as usize) < num_nodes, "min_cut: edge ({u}, {v}) out of range");
        g.add_arc_pair(u, v, c, 0.0);
    }
    g.max_flow();
    let side = g.source_side();
    let mut cut = 0.0;
    for v in 0..num_nodes {
        cut += if side[v] { sink_caps[v] } else { source_caps[v] };
    }
    for &(u, v, c) in edges {
        if side[u as usize] && !side[v as usize] {
            cut += c;
        }
    }
    (cut, side)
}

/// A flow network: user nodes `0..n`, source `n`, sink `n + 1`. Arcs come in pairs `2k` (u → v)
/// and `2k + 1` (v → u), each holding its residual capacity.
struct FlowGraph {
    n: usize,
    head: Vec<u32>,
    cap: Vec<f64>,
    /// Residuals at or below this count as saturated.
    eps: f64,
    /// CSR adjacency (arc ids per node), built before the flow.
    adj_offsets: Vec<usize>,
    adj: Vec<u32>,
}

impl FlowGraph {
    fn new(n: usize, source_caps: &[f64], sink_caps: &[f64]) -> Self {
        let mut g = Self { n, head: Vec::new(), cap: Vec::new(), eps: 0.0, adj_offsets: Vec::new(), adj: Vec::new() };
        let (s, t) = (n as u32, n as u32 + 1);
        for v in 0..n {
            // Both terminals at once: the common part min(a, b) is a constant of every cut.
            let (a, b) = (source_caps[v], sink_caps[v]);
            check_cap(a);
            check_cap(b);
            let m = a.min(b);
            if a - m > 0.0 {
                g.push(s, v as u32, a - m, 0.0);
            }
            if b - m > 0.0 {
                g.push(v as u32, t, b - m, 0.0);
            }
        }
        g
    }

    fn add_arc_pair(&mut self, u: u32, v: u32, c_uv: f64, c_vu: f64) {
        check_cap(c_uv);
        check_cap(c_vu);
        if u != v && (c_uv > 0.0 || c_vu > 0.0) {
            self.push(u, v, c_uv, c_vu);
        }
    }

    fn push(&mut self, u: u32, v: u32, c_uv: f64, c_vu: f64) {
        // `head[a]` is the node arc a points to; its tail is `head[a ^ 1]`.
        self.head.extend([v, u]);
        self.cap.extend([c_uv, c_vu]);
    }

    fn build_adjacency(&mut self) {
        let nn = self.n + 2;
        let mut offsets = vec![0usize; nn + 1];
        for a in 0..self.head.len() {
            offsets[self.head[a ^ 1] as usize + 1] += 1;
        }
        for i in 0..nn {
            offsets[i + 1] += offsets[i];
        }
        let mut fill = offsets.clone();
        let mut adj = vec![0u32; self.head.len()];
        for a in 0..self.head.len() {
            let u = self.head[a ^ 1] as usize;
            adj[fill[u]] = a as u32;
            fill[u] += 1;
        }
        self.adj_offsets = offsets;
        self.adj = adj;
        let max = self.cap.iter().fold(0.0f64, |m, &c| m.max(c));
        self.eps = 1e-13 * max.max(f64::MIN_POSITIVE);
    }

    /// Breadth-first levels from the source over unsaturated arcs; false when the sink is cut off.
    fn levels(&self, level: &mut [u32], queue: &mut VecDeque<u32>) -> bool {
        level.fill(u32::MAX);
        let (s, t) = (self.n, self.n + 1);
        level[s] = 0;
        queue.clear();
        queue.push_back(s as u32);
        while let Some(u) = queue.pop_front() {
            let u = u as usize;
            for &a in &self.adj[self.adj_offsets[u]..self.adj_offsets[u + 1]] {
                let v = self.head[a as usize] as usize;
                if level[v] == u32::MAX && self.cap[a as usize] > self.eps {
                    level[v] = level[u] + 1;
                    if v == t {
                        return true;
                    }
                    queue.push_back(v as u32);
                }
            }
        }
        level[t] != u32::MAX
    }

    fn max_flow(&mut self) -> f64 {
        self.build_adjacency();
        let nn = self.n + 2;
        let (s, t) = (self.n, self.n + 1);
        let mut level = vec![u32::MAX; nn];
        let mut queue = VecDeque::new();
        let mut cur = vec![0usize; nn];
        let mut path: Vec<u32> = Vec::new();
        let mut flow = 0.0;
        while self.levels(&mut level, &mut queue) {
            let lt = level[t];
            cur.copy_from_slice(&self.adj_offsets[..nn]);
            path.clear();
            let mut u = s;
            loop {
                if u == t {
                    // Augment along the path by its bottleneck, then retreat to the first arc it
                    // saturated.
                    let b = path.iter().fold(f64::INFINITY, |m, &a| m.min(self.cap[a as usize]));
                    for &a in &path {
                        self.cap[a as usize] -= b;
                        self.cap[a as usize ^ 1] += b;
                    }
                    flow += b;
                    let k = path.iter().position(|&a| self.cap[a as usize] <= self.eps).unwrap_or(0);
                    u = self.head[path[k] as usize ^ 1] as usize;
                    path.truncate(k);
                    continue;
                }
                // Advance along the current arc of u.
                let end = self.adj_offsets[u + 1];
                let mut next = None;
                while cur[u] < end {
                    let a = self.adj[cur[u]] as usize;
                    let v = self.head[a] as usize;
                    if self.cap[a] > self.eps && level[v] == level[u] + 1 && (level[v] < lt || v == t) {
                        next = Some((a, v));
                        break;
                    }
                    cur[u] += 1;
                }
                match next {
                    Some((a, v)) => {
                        path.push(a as u32);
                        u = v;
                    }
                    None => {
                        // Dead end: drop u from this phase and retreat.
                        level[u] = u32::MAX;
                        match path.pop() {
                            None => break,
                            Some(a) => {
                                u = self.head[a as usize ^ 1] as usize;
                                cur[u] += 1;
                            }
                        }
                    }
                }
            }
        }
        flow
    }

    /// Per user node: reachable from the source over unsaturated arcs.
    fn source_side(&self) -> Vec<bool> {
        let nn = self.n + 2;
        let mut seen = vec![false; nn];
        let mut stack = vec![self.n];
        seen[self.n] = true;
        while let Some(u) = stack.pop() {
            for &a in &self.adj[self.adj_offsets[u]..self.adj_offsets[u + 1]] {
                let v = self.head[a as usize] as usize;
                if !seen[v] && self.cap[a as usize] > self.eps {
                    seen[v] = true;
                    stack.push(v);
                }
            }
        }
        seen.truncate(self.n);
        seen
    }
}

fn check_cap(c: f64) {
    assert!(c.is_finite() && c >= 0.0, "min_cut: capacity {c} is negative or not finite");
}
