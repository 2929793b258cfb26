//! Stage 4: the biharmonic deformation field and the boundary loops it moves (arc-length targets).

use super::loops::match_loops;
use super::nicp::SymPattern;
use super::*;
use geometry::mesh::TriMesh;
use glam::{DVec3, Vec3};
use std::collections::HashMap;

/// The biharmonic deformation of the module doc on a given mesh: vertex `i` of each constraint
/// `(i, p)` goes to `p`, the displacement of every other vertex minimises `dᵀ L M⁻¹ L d`. Returns
/// the deformed positions (`mesh.positions + d`). Without constraints the mesh is returned as is.
///
/// A vertex in a connected part without constraints keeps its position (a tiny Tikhonov term,
/// 1e-10 of the mean diagonal, keeps the system definite; it changes nothing measurable).
pub fn biharmonic_deform(mesh: &TriMesh, constraints: &[(u32, Vec3)]) -> Vec<Vec3> {
    let n = mesh.num_vertices();
    let mut fixed: Vec<Option<DVec3>> = vec![None; n];
    for &(i, p) in constraints {
        assert!((i as usize) < n, "biharmonic_deform: constraint on vertex {i} of {n}");
        fixed[i as usize] = Some(p.as_dvec3() - mesh.positions[i as usize].as_dvec3());
    }
    if constraints.is_empty() || n == 0 {
        return mesh.positions.clone();
    }
    let l = mesh.cotangent_laplacian();
    let mass = lumped_mass(mesh);
    // Free vertices get consecutive indices.
    let mut free = vec![u32::MAX; n];
    let mut nf = 0usize;
    for i in 0..n {
        if fixed[i].is_none() {
            free[i] = nf as u32;
            nf += 1;
        }
    }
    let mut out: Vec<Vec3> = mesh.positions.clone();
    for i in 0..n {
        if let Some(d) = fixed[i] {
            out[i] = (mesh.positions[i].as_dvec3() + d).as_vec3();
        }
    }
    if nf == 0 {
        return out;
    }
    // Q = Σ_k l_k l_kᵀ / M_k over all rows k of L; keep the free × free block and move the
    // free × fixed block to the right-hand side.
    let mut trip: Vec<(u32, u32, f64)> = Vec::new();
    let mut rhs = vec![DVec3::ZERO; nf];
    for (k, &mk) in mass.iter().enumerate() {
        let row: Vec<(usize, f64)> = l.row(k).filter(|&(_, v)| v != 0.0).collect();
        let inv_m = 1.0 / mk;
        for &(i, li) in &row {
            if free[i] == u32::MAX {
                continue;
            }
            for &(j, lj) in &row {
                let q = li * lj * inv_m;
                match fixed[j] {
                    None => trip.push((free[i], free[j], q)),
                    Some(d) => rhs[free[i] as usize] -= d * q,
                }
            }
        }
    }
    for i in 0..nf as u32 {
        trip.push((i, i, 0.0));
    }
    let q = geometry::sparse::CsrMatrix::from_triplets(nf, nf, trip);
    let mean_diag = (0..nf).map(|i| q.get(i, i)).sum::<f64>() / nf as f64;
    let reg = 1e-10 * mean_diag.max(f64::MIN_POSITIVE);
    let pattern = SymPattern::new(&q);
    let mut values = q.values.clone();
    for &d in &pattern.diag {
        values[d] += reg;
    }
    let Some(x) = pattern.solve(&values, &rhs) else {
        return out;
    };
    for i in 0..n {
        if free[i] != u32::MAX {
            out[i] = (mesh.positions[i].as_dvec3() + x[free[i] as usize]).as_vec3();
        }
    }
    out
}

/// Lumped (barycentric) vertex areas, mm², floored at 1e-8 of the mean so that no row blows up.
fn lumped_mass(mesh: &TriMesh) -> Vec<f64> {
    let mut m = vec![0.0f64; mesh.num_vertices()];
    for f in &mesh.faces {
        let [a, b, c] = f.map(|i| mesh.positions[i as usize].as_dvec3());
        let area = 0.5 * (b - a).cross(c - a).length();
        for &i in f {
            m[i as usize] += area / 3.0;
        }
    }
    let mean = m.iter().sum::<f64>() / m.len().max(1) as f64;
    let floor = (1e-8 * mean).max(f64::MIN_POSITIVE);
    m.iter().map(|&x| x.max(floor)).collect()
}

/// Biharmonic initialisation of a frame's clothing: `initial` (the template in the frame's pose,
/// e.g. skinned by LBS) deformed so that each template boundary loop lies on its matched target
/// boundary loop (see the module doc). `target_loops` index `target`'s vertices.
pub fn biharmonic_init(
    initial: &[Vec3],
    template: &ClothingTemplate,
    target: &TriMesh,
    target_loops: &[Vec<u32>],
) -> Vec<Vec3> {
    let n = template.mesh.num_vertices();
    assert_eq!(initial.len(), n, "biharmonic_init: {} positions for a template of {n}", initial.len());
    let mesh = TriMesh::new(initial.to_vec(), template.mesh.faces.clone());
    let targets = boundary_targets(initial, &template.boundary_loops, target, target_loops);
    let constraints: Vec<(u32, Vec3)> = template
        .boundary_loops
        .iter()
        .flatten()
        .map(|&b| (b, targets.get(&b).copied().unwrap_or(initial[b as usize])))
        .collect();
    biharmonic_deform(&mesh, &constraints)
}

/// Per template boundary vertex of a matched loop: its point on the matched target loop, by
/// arc length (see [`arc_length_targets`]).
fn boundary_targets(
    positions: &[Vec3],
    loops: &[Vec<u32>],
    target: &TriMesh,
    target_loops: &[Vec<u32>],
) -> HashMap<u32, Vec3> {
    let matches = match_loops(positions, loops, &target.positions, target_loops);
    let mut out = HashMap::new();
    for (lp, m) in loops.iter().zip(&matches) {
        let Some(m) = *m else { continue };
        let src: Vec<Vec3> = lp.iter().map(|&i| positions[i as usize]).collect();
        let poly: Vec<Vec3> = target_loops[m].iter().map(|&i| target.positions[i as usize]).collect();
        for (&b, q) in lp.iter().zip(arc_length_targets(&src, &poly)) {
            out.insert(b, q);
        }
    }
    out
}

/// Order-preserving correspondence of a closed polyline `src` onto a closed polyline `dst`, by
/// arc-length parameter `σ_i` on `dst` per vertex `i` of `src`:
///
/// 1. `c_i`: the parameter of the vertex's closest point on `dst`;
/// 2. a reference `σ⁰_i = s₀ ± t_i·|dst|` (`t_i` the vertex's arc-length fraction on `src`), with
///    the direction and offset `s₀` that agree best with the `c_i` (circular mean of `c_i ∓ t_i·|dst|`;
///    the direction with the more concentrated offsets wins); the `c_i` are unwrapped next to it;
/// 3. `σ` = the least-squares fit to the unwrapped `c_i` that runs in loop order with every step
///    at least half the reference step (isotonic regression, pool-adjacent-violators, after
///    subtracting the cumulative minimum steps).
///
/// So the vertices follow their closest points wherever those run in order, and are spread out in
/// order where independent closest points would bunch or cross (a loop zig-zagging against the
/// other, an offset loop whose length grows unevenly).
fn arc_length_targets(src: &[Vec3], dst: &[Vec3]) -> Vec<Vec3> {
    let (m, k) = (src.len(), dst.len());
    if m == 0 || k == 0 {
        return src.to_vec();
    }
    if k == 1 {
        return vec![dst[0]; m];
    }
    let cum = |p: &[Vec3]| {
        let mut c = vec![0.0f64; p.len() + 1];
        for i in 0..p.len() {
            c[i + 1] = c[i] + p[i].distance(p[(i + 1) % p.len()]) as f64;
        }
        c
    };
    let (cs, cd) = (cum(src), cum(dst));
    let (ls, ld) = (cs[m], cd[k]);
    if ld <= 0.0 {
        return vec![dst[0]; m];
    }
    // Arc-length parameter on dst of each src vertex's closest point.
    let closest: Vec<f64> = src
        .iter()
        .map(|&p| {
            let mut best = (f32::INFINITY, 0.0f64);
            for j in 0..k {
                let (a, b) = (dst[j], dst[(j + 1) % k]);
                let ab = b - a;
                let len2 = ab.length_squared();
                let t = if len2 > 0.0 { ((p - a).dot(ab) / len2).clamp(0.0, 1.0) } else { 0.0 };
                let d = (a + ab * t).distance_squared(p);
                if d < best.0 {
                    best = (d, cd[j] + t as f64 * (cd[j + 1] - cd[j]));
                }
            }
            best.1
        })
        .collect();
    let frac: Vec<f64> = (0..m).map(|i| if ls > 0.0 { cs[i] / ls } else { i as f64 / m as f64 }).collect();
    let tau = std::f64::consts::TAU;
    let (mut best_r, mut best) = (-1.0f64, (1.0f64, 0.0f64));
    for dir in [1.0f64, -1.0] {
        let (mut sx, mut sy) = (0.0, 0.0);
        for i in 0..m {
            let a = tau * (closest[i] - dir * frac[i] * ld) / ld;
            sx += a.cos();
            sy += a.sin();
        }
        let r = (sx * sx + sy * sy).sqrt() / m as f64;
        if r > best_r + 1e-12 {
            best_r = r;
            best = (dir, sy.atan2(sx) / tau * ld);
        }
    }
    let (dir, s0) = best;
    // In the frame where the loop runs forwards: reference, unwrapped closest points, and the
    // closest points less the cumulative minimum steps.
    let mut min_step = 0.0f64;
    let mut u: Vec<f64> = Vec::with_capacity(m);
    let mut steps: Vec<f64> = Vec::with_capacity(m);
    for i in 0..m {
        let reference = dir * s0 + frac[i] * ld;
        let c = dir * closest[i];
        let r = (c - reference + 0.5 * ld).rem_euclid(ld) - 0.5 * ld;
        steps.push(min_step);
        u.push(reference + r - min_step);
        let next = if i + 1 < m { frac[i + 1] } else { 1.0 };
        min_step += 0.5 * (next - frac[i]) * ld;
    }
    let fit = isotonic(&u);
    (0..m)
        .map(|i| {
            let s = (dir * (fit[i] + steps[i])).rem_euclid(ld);
            let j = cd.partition_point(|&c| c <= s).saturating_sub(1).min(k - 1);
            let seg = cd[j + 1] - cd[j];
            let t = if seg > 0.0 { ((s - cd[j]) / seg) as f32 } else { 0.0 };
            dst[j].lerp(dst[(j + 1) % k], t)
        })
        .collect()
}

/// Least-squares non-decreasing fit (pool adjacent violators, equal weights).
fn isotonic(y: &[f64]) -> Vec<f64> {
    // Blocks of (mean, count).
    let mut blocks: Vec<(f64, usize)> = Vec::with_capacity(y.len());
    for &v in y {
        blocks.push((v, 1));
        while blocks.len() > 1 && blocks[blocks.len() - 2].0 > blocks[blocks.len() - 1].0 {
            let (b, nb) = blocks.pop().unwrap();
            let (a, na) = blocks.pop().unwrap();
            blocks.push(((a * na as f64 + b * nb as f64) / (na + nb) as f64, na + nb));
        }
    }
    blocks.iter().flat_map(|&(v, n)| std::iter::repeat_n(v, n)).collect()
}
