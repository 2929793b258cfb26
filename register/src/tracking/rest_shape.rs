//! The personalised rest shape of stage 1 (see the parent module's notes).

use super::{LaplacianSolver, TrackingConfig};
use geometry::lbs::{inverse_lbs, skinning_transforms};
use geometry::mesh::TriMesh;
use geometry::rig::{Rig, SkinWeights};
use geometry::skeleton::{Pose, forward_kinematics};
use glam::{DVec3, Mat3, Vec3};
use rayon::prelude::*;

/// The personalised rest shape (mm) from tracked frames `(pose, posed surface)`: each surface
/// unposed by inverse LBS, a robust per-vertex mean over the frames, and the displacement from
/// the template regularised (see `rest_smoothing_mm`). The template for no frames.
pub fn personalise_rest_shape(
    rig: &Rig,
    weights: &SkinWeights,
    template_rest: &TriMesh,
    frames: &[(Pose, Vec<Vec3>)],
    cfg: &TrackingConfig,
) -> Vec<Vec3> {
    personalise_with(&LaplacianSolver::new(template_rest), rig, weights, template_rest, frames, cfg)
}

pub(super) fn personalise_with(
    solver: &LaplacianSolver,
    rig: &Rig,
    weights: &SkinWeights,
    template: &TriMesh,
    frames: &[(Pose, Vec<Vec3>)],
    cfg: &TrackingConfig,
) -> Vec<Vec3> {
    let n = template.num_vertices();
    if frames.is_empty() || n == 0 {
        return template.positions.clone();
    }
    // Per frame: unposed surface and a per-vertex confidence (the blended matrix's determinant,
    // small where LBS collapses the surface, so its inverse is unreliable).
    let unposed: Vec<(Vec<Vec3>, Vec<f64>)> = frames
        .par_iter()
        .map(|(pose, posed)| {
            assert_eq!(posed.len(), n, "tracked frame and template differ in vertex count");
            let tf = skinning_transforms(rig, &forward_kinematics(rig, pose));
            let conf = (0..n)
                .map(|v| {
                    let mut m = Mat3::ZERO;
                    for (j, w) in weights.of(v) {
                        m += (Mat3::from(tf[j].matrix3) - Mat3::IDENTITY) * w;
                    }
                    ((m + Mat3::IDENTITY).determinant() as f64).clamp(0.0, 1.0).powi(2).max(1e-6)
                })
                .collect();
            (inverse_lbs(posed, weights, &tf), conf)
        })
        .collect();
    let sigma2 = (cfg.rest_robust_scale_mm as f64).powi(2).max(1e-12);
    let f = unposed.len();
    let (mean, conf): (Vec<DVec3>, Vec<f64>) = (0..n)
        .into_par_iter()
        .map(|v| {
            let xs: Vec<DVec3> = unposed.iter().map(|u| u.0[v].as_dvec3()).collect();
            let cs: Vec<f64> = unposed.iter().map(|u| u.1[v]).collect();
            // Coordinate-wise median, then Cauchy-weighted means around it.
            let mut m = DVec3::ZERO;
            for axis in 0..3 {
                m[axis] = super::super::median(xs.iter().map(|x| x[axis]).collect());
            }
            let mut wsum = cs.iter().sum::<f64>();
            for _ in 0..cfg.rest_robust_iterations {
                let w: Vec<f64> =
                    xs.iter().zip(&cs).map(|(x, c)| c / (1.0 + (*x - m).length_squared() / sigma2)).collect();
                wsum = w.iter().sum::<f64>();
                if wsum <= 0.0 {
                    break;
                }
                m = xs.iter().zip(&w).map(|(x, w)| *x * *w).sum::<DVec3>() / wsum;
            }
            (m, (wsum / f as f64).clamp(1e-3, 1.0))
        })
        .unzip();
    let t: Vec<DVec3> = template.positions.iter().map(|p| p.as_dvec3()).collect();
    let b: Vec<DVec3> = mean.iter().zip(&t).map(|(m, t)| *m - *t).collect();
    let mut x = solver.solve(&solver.operator(&template.positions), &conf, &b, cfg.rest_smoothing_mm as f64, 1e-6);
    if cfg.rest_symmetric {
        x = symmetric(&template.positions, &x);
    }
    t.iter().zip(&x).map(|(t, x)| (*t + *x).as_vec3()).collect()
}

/// A displacement field made left-right symmetric: each vertex's averaged with its mirror
/// vertex's mirrored displacement (the template vertex nearest the mirrored position, within
/// 1 mm; others keep theirs).
fn symmetric(template: &[Vec3], x: &[DVec3]) -> Vec<DVec3> {
    let tree = geometry::spatial::PointKdTree::new(template);
    let flip = |v: DVec3| DVec3::new(-v.x, v.y, v.z);
    template
        .iter()
        .enumerate()
        .map(|(v, p)| match tree.nearest(Vec3::new(-p.x, p.y, p.z)) {
            Some((m, d)) if d < 1.0 => 0.5 * (x[v] + flip(x[m as usize])),
            _ => x[v],
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_symmetric_displacement_is_its_own_mirror() {
        // Two mirror vertices, one on the plane, one without a mirror.
        let t = [
            Vec3::new(-10.0, 0.0, 0.0),
            Vec3::new(10.0, 0.0, 0.0),
            Vec3::new(0.0, 5.0, 0.0),
            Vec3::new(30.0, 1.0, 0.0),
        ];
        let x = [
            DVec3::new(1.0, 2.0, 3.0),
            DVec3::new(3.0, 0.0, 1.0),
            DVec3::new(2.0, 1.0, 0.0),
            DVec3::new(4.0, 4.0, 4.0),
        ];
        let s = symmetric(&t, &x);
        // (1, 2, 3) and the mirror of (3, 0, 1), (−3, 0, 1), average to (−1, 1, 2); its mirror (1, 1, 2).
        assert_eq!(s[0], DVec3::new(-1.0, 1.0, 2.0));
        assert_eq!(s[1], DVec3::new(1.0, 1.0, 2.0));
        // On the plane the sideways part cancels; without a mirror nothing changes.
        assert_eq!(s[2], DVec3::new(0.0, 1.0, 0.0));
        assert_eq!(s[3], x[3]);
        // A symmetric field is unchanged.
        assert_eq!(symmetric(&t, &s), s);
    }
}
