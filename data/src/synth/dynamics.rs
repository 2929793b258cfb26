//! Garment dynamics (synthetic, documented as such): every garment vertex follows its skinned
//! target through a damped second-order system integrated at the capture rate,
//! `ẍ = k (y − x) − c (ẋ − ẏ)`, then is pushed out to keep a minimum clearance from the body.
//! The garment therefore lags and overshoots with the motion's history: its offset from the
//! skinned target answers to recent acceleration (≈ −ÿ / k for slow motion).

use super::config::DynamicsConfig;
use geometry::Vec3;
use geometry::mesh::TriMesh;
use geometry::spatial::TriangleBvh;
use rayon::prelude::*;

/// Push-out projections per frame and vertex (creases need more than one).
const PUSH_ITERATIONS: usize = 32;

#[derive(Clone, Debug)]
pub struct GarmentDynamics {
    pub positions: Vec<Vec3>,
    pub velocities: Vec<Vec3>,
    prev_target: Vec<Vec3>,
    cfg: DynamicsConfig,
}

impl GarmentDynamics {
    /// Starts at rest on the first frame's skinned target.
    pub fn new(target: &[Vec3], cfg: &DynamicsConfig) -> Self {
        GarmentDynamics {
            positions: target.to_vec(),
            velocities: vec![Vec3::ZERO; target.len()],
            prev_target: target.to_vec(),
            cfg: cfg.clone(),
        }
    }

    /// Advances one captured frame of `dt` seconds towards the new skinned `target`, then keeps
    /// every vertex at least `min_clearance_mm` outside `body` (the posed body at this frame).
    pub fn step(&mut self, target: &[Vec3], dt: f32, body: &TriMesh, body_bvh: &TriangleBvh) {
        let (k, c, n) = (self.cfg.stiffness, self.cfg.damping, self.cfg.substeps);
        let h = dt / n as f32;
        let body_normals = body.face_normals();
        let clearance = self.cfg.min_clearance_mm;
        let prev = &self.prev_target;
        let out: Vec<(Vec3, Vec3)> = (0..target.len())
            .into_par_iter()
            .map(|i| {
                let (mut x, mut v) = (self.positions[i], self.velocities[i]);
                let target_velocity = (target[i] - prev[i]) / dt;
                for s in 1..=n {
                    // The target moves linearly within the frame.
                    let a = s as f32 / n as f32;
                    let y = prev[i].lerp(target[i], a);
                    let acc = k * (y - x) - c * (v - target_velocity);
                    v += acc * h; // semi-implicit Euler
                    x += v * h;
                }
                // Push-out: at least `clearance` outside the body. Where the body folds (armpits,
                // arms against the torso) one push can land too close to the other side, so
                // project repeatedly until the vertex is clear of every part.
                let mut previous: Option<Vec3> = None;
                for _ in 0..PUSH_ITERATIONS {
                    let Some((sd, hit)) = body_bvh.signed_distance(x) else { break };
                    if sd >= clearance - 1e-3 {
                        break;
                    }
                    // The direction of increasing distance: away from the closest point (towards it
                    // when inside); the face normal when the vertex lies on the surface.
                    let away = (x - hit.point) * sd.signum();
                    let nrm = if away.length() > 1e-3 {
                        away.normalize()
                    } else {
                        body_normals[hit.face as usize].normalize_or_zero()
                    };
                    match previous {
                        // Bounced between two sides of a fold: leave it along their bisector.
                        Some(p) if p.dot(nrm) < 0.5 => x += (p + nrm).normalize_or(nrm) * (clearance - sd).max(1.0),
                        _ => x = hit.point + nrm * (clearance + 0.5),
                    }
                    // Drop the velocity component into the body.
                    v -= nrm * v.dot(nrm).min(0.0);
                    previous = Some(nrm);
                }
                (x, v)
            })
            .collect();
        (self.positions, self.velocities) = out.into_iter().unzip();
        self.prev_target = target.to_vec();
    }
}
