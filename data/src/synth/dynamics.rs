//! Garment dynamics (synthetic, documented as such): every garment vertex follows its skinned
//! target through a damped second-order system integrated at the capture rate,
//! `ẍ = k (y − x) − c (ẋ − ẏ)`, then is pushed out to keep a minimum clearance from the body —
//! its vertices and the surface between them (faces spanning a crease such as the armpit or the
//! inside of the elbow would otherwise cut into the body between vertices that keep it).
//! The garment therefore lags and overshoots with the motion's history: its offset from the
//! skinned target answers to recent acceleration (≈ −ÿ / k for slow motion).

use super::config::DynamicsConfig;
use geometry::Vec3;
use geometry::mesh::TriMesh;
use geometry::spatial::{TriangleBvh, outward_direction, push_outside};
use rayon::prelude::*;

/// Push-out projections per frame and vertex (creases need more than one).
const PUSH_ITERATIONS: usize = 32;
/// Rounds of the surface push-out per frame (each: every face's sample points, then the vertices).
/// Where the body pinches the garment (an arm against the torso, less than twice the clearance
/// apart) no surface keeps it on both sides and the rounds end with those faces closer.
const FACE_ROUNDS: usize = 48;
/// Barycentric sample points of a face held at the clearance: the centroid and the edge midpoints.
const FACE_SAMPLES: [[f32; 3]; 4] =
    [[1.0 / 3.0, 1.0 / 3.0, 1.0 / 3.0], [0.5, 0.5, 0.0], [0.0, 0.5, 0.5], [0.5, 0.0, 0.5]];
/// Distance past the clearance a push leaves a point at, mm (so that it holds within round-off).
const PUSH_MARGIN_MM: f32 = 0.5;

#[derive(Clone, Debug)]
pub struct GarmentDynamics {
    /// The garment at the last step: the spring's state, with its surface held at the clearance.
    pub positions: Vec<Vec3>,
    /// The spring's state (its vertices held at the clearance).
    state: Vec<Vec3>,
    pub velocities: Vec<Vec3>,
    prev_target: Vec<Vec3>,
    faces: Vec<[u32; 3]>,
    cfg: DynamicsConfig,
}

impl GarmentDynamics {
    /// Starts at rest on the first frame's skinned target; `faces` are the garment's triangles.
    pub fn new(target: &[Vec3], faces: &[[u32; 3]], cfg: &DynamicsConfig) -> Self {
        GarmentDynamics {
            positions: target.to_vec(),
            state: target.to_vec(),
            velocities: vec![Vec3::ZERO; target.len()],
            prev_target: target.to_vec(),
            faces: faces.to_vec(),
            cfg: cfg.clone(),
        }
    }

    /// The damped spring's state (vertices held at the clearance, the faces not): the lag the
    /// dynamics produce, without the crease projections of the surface push.
    pub fn spring_state(&self) -> &[Vec3] {
        &self.state
    }

    /// Advances one captured frame of `dt` seconds towards the new skinned `target`, then keeps
    /// every vertex and every face's sample points at least `min_clearance_mm` outside `body`
    /// (the posed body at this frame).
    pub fn step(&mut self, target: &[Vec3], dt: f32, body: &TriMesh, body_bvh: &TriangleBvh) {
        let (k, c, n) = (self.cfg.stiffness, self.cfg.damping, self.cfg.substeps);
        let h = dt / n as f32;
        let body_normals = body.face_normals();
        let clearance = self.cfg.min_clearance_mm;
        let prev = &self.prev_target;
        let out: Vec<(Vec3, Vec3)> = (0..target.len())
            .into_par_iter()
            .map(|i| {
                let (mut x, mut v) = (self.state[i], self.velocities[i]);
                let target_velocity = (target[i] - prev[i]) / dt;
                for s in 1..=n {
                    // The target moves linearly within the frame.
                    let a = s as f32 / n as f32;
                    let y = prev[i].lerp(target[i], a);
                    let acc = k * (y - x) - c * (v - target_velocity);
                    v += acc * h; // semi-implicit Euler
                    x += v * h;
                }
                // Drop the velocity component into the body at every push.
                let x = push_outside(body_bvh, &body_normals, x, clearance, PUSH_MARGIN_MM, PUSH_ITERATIONS, |n| {
                    v -= n * v.dot(n).min(0.0)
                });
                (x, v)
            })
            .collect();
        (self.state, self.velocities) = out.into_iter().unzip();
        self.positions = self.state.clone();
        self.prev_target = target.to_vec();
        self.push_faces_out(clearance, body_bvh, &body_normals);
    }

    /// Holds every face's sample points at the clearance too: a sample closer than it moves its
    /// face's vertices by the least-norm change that puts it `PUSH_MARGIN_MM` past (vertex k by
    /// `b_k δ / Σ b²` along the sample's outward direction; a vertex shared by several pushed faces
    /// takes the largest), then the vertices are held again; repeated until nothing is closer or
    /// for [`FACE_ROUNDS`]. Measured over the default clip's 120 frames (points inside faces other
    /// than the samples): closer than ε − 1 mm 1.9 % of face points without this pass, 0.25 %
    /// with it; inside the body 9725 → 1675 of 2.5 M.
    fn push_faces_out(&mut self, clearance: f32, body_bvh: &TriangleBvh, body_normals: &[Vec3]) {
        for _ in 0..FACE_ROUNDS {
            let pushes: Vec<Vec<(u32, Vec3)>> = self
                .faces
                .par_iter()
                .map(|face| {
                    let corners = face.map(|k| self.positions[k as usize]);
                    let mut out = Vec::new();
                    for b in FACE_SAMPLES {
                        let p = corners[0] * b[0] + corners[1] * b[1] + corners[2] * b[2];
                        let Some((sd, hit)) = body_bvh.signed_distance(p) else { continue };
                        if sd >= clearance - 1e-3 {
                            continue;
                        }
                        let dir = outward_direction(p, sd, hit.point, body_normals[hit.face as usize]);
                        let scale = (clearance + PUSH_MARGIN_MM - sd) / b.iter().map(|w| w * w).sum::<f32>();
                        out.extend(face.iter().zip(b).map(|(&k, w)| (k, dir * (w * scale))));
                    }
                    out
                })
                .collect();
            let mut largest = vec![Vec3::ZERO; self.positions.len()];
            for (k, d) in pushes.into_iter().flatten() {
                if d.length_squared() > largest[k as usize].length_squared() {
                    largest[k as usize] = d;
                }
            }
            if largest.iter().all(|d| *d == Vec3::ZERO) {
                return;
            }
            let moved: Vec<(usize, Vec3)> = (0..largest.len())
                .into_par_iter()
                .filter(|&i| largest[i] != Vec3::ZERO)
                .map(|i| {
                    let x = self.positions[i] + largest[i];
                    (i, push_outside(body_bvh, body_normals, x, clearance, PUSH_MARGIN_MM, PUSH_ITERATIONS, |_| {}))
                })
                .collect();
            for (i, x) in moved {
                self.positions[i] = x;
            }
        }
    }
}
