//! The synthetic subject (ground truth): the MakeHuman body reshaped by shape targets, animated
//! facial expressions from the Face Units targets, face landmarks, and the upper garment.

use super::config::SynthConfig;
use super::garment::{Garment, build_garment};
use crate::assets::AssetPaths;
use crate::error::{DataError, Result};
use geometry::Vec3;
use geometry::body::BodyModel;
use geometry::mesh::NONE;
use geometry::targets::Target;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Face units whose most-moved vertex becomes a face landmark, in this order.
const LANDMARK_UNITS: [&str; 26] = [
    "jawOpen",
    "mouthSmileLeft",
    "mouthSmileRight",
    "mouthPucker",
    "mouthFunnel",
    "mouthRollUpper",
    "mouthRollLower",
    "browInnerUp",
    "browOuterUpLeft",
    "browOuterUpRight",
    "browDownLeft",
    "browDownRight",
    "eyeBlinkLeft",
    "eyeBlinkRight",
    "eyeWideLeft",
    "eyeWideRight",
    "cheekPuff",
    "noseSneerLeft",
    "noseSneerRight",
    "mouthLeft",
    "mouthRight",
    "mouthStretchLeft",
    "mouthStretchRight",
    "jawLeft",
    "jawRight",
    "mouthClose",
];

/// A face unit in body-vertex indices.
#[derive(Clone, Debug)]
pub struct FaceUnit {
    pub name: String,
    pub offsets: Vec<(u32, Vec3)>,
}

/// Smooth random weights of one animated face unit: a sum of two sinusoids, clamped to [0, max].
#[derive(Clone, Debug)]
struct Oscillation {
    unit: usize,
    parts: [(f32, f32, f32); 2], // (amplitude, angular frequency, phase)
}

#[derive(Clone, Debug)]
pub struct Subject {
    pub body: BodyModel,
    pub garment: Garment,
    pub face_units: Vec<FaceUnit>,
    /// Body vertices used as face landmarks.
    pub landmarks: Vec<u32>,
    oscillations: Vec<Oscillation>,
    max_weight: f32,
}

impl Subject {
    pub fn build(cfg: &SynthConfig, assets: &AssetPaths) -> Result<Subject> {
        let mut source = BodyModel::read_source(&assets.base_obj)?;
        for (name, &w) in &cfg.subject.shape {
            let path = assets.targets_dir.join(format!("{name}.target.gz"));
            let t = Target::read(&path)?;
            t.apply(&mut source.positions, w).map_err(|m| DataError::invalid(&path, m))?;
        }
        let body = BodyModel::from_source(source, &assets.base_obj, &assets.rig, &assets.weights)?;
        let garment = build_garment(&body, &cfg.garment, &assets.base_obj)?;
        // Face units restricted to the body's vertices.
        let parent_to_body = {
            let mut m = vec![NONE; body.source.positions.len()];
            body.vertex_to_source.iter().enumerate().for_each(|(b, &s)| m[s as usize] = b as u32);
            m
        };
        let load_unit = |name: &str| -> Result<FaceUnit> {
            let path = assets.faceunits_dir.join(format!("{name}.target"));
            let t = Target::read(&path)?;
            let mut offsets = Vec::new();
            for &(i, d) in &t.offsets {
                // Vertices of the source mesh's helpers are dropped; an index past it is an error.
                match parent_to_body.get(i as usize) {
                    Some(&b) if b != NONE => offsets.push((b, d)),
                    Some(_) => {}
                    None => {
                        let n = parent_to_body.len();
                        return Err(DataError::invalid(
                            &path,
                            format!("moves vertex {i}, but the mesh has {n} vertices"),
                        ));
                    }
                }
            }
            Ok(FaceUnit { name: name.to_string(), offsets })
        };
        let face_units: Vec<FaceUnit> =
            cfg.subject.expression_units.iter().map(|n| load_unit(n)).collect::<Result<_>>()?;
        let mut landmarks = Vec::new();
        for name in LANDMARK_UNITS {
            if landmarks.len() == cfg.subject.face_landmarks {
                break;
            }
            let u = load_unit(name)?;
            if let Some(&(v, _)) = u
                .offsets
                .iter()
                .filter(|(v, _)| !landmarks.contains(v))
                .max_by(|a, b| a.1.length().total_cmp(&b.1.length()))
            {
                landmarks.push(v);
            }
        }
        if landmarks.len() < cfg.subject.face_landmarks {
            return Err(DataError::invalid(
                &assets.faceunits_dir,
                format!("only {} face landmarks available, {} asked", landmarks.len(), cfg.subject.face_landmarks),
            ));
        }
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed ^ 0xFACE);
        let [pmin, pmax] = cfg.subject.expression_period_s;
        let oscillations = (0..face_units.len())
            .map(|unit| Oscillation {
                unit,
                parts: [0, 1].map(|_| {
                    let period = rng.random_range(pmin..=pmax);
                    (
                        rng.random_range(0.3..1.0f32),
                        std::f32::consts::TAU / period,
                        rng.random_range(0.0..std::f32::consts::TAU),
                    )
                }),
            })
            .collect();
        Ok(Subject {
            body,
            garment,
            face_units,
            landmarks,
            oscillations,
            max_weight: cfg.subject.expression_max_weight,
        })
    }

    /// Expression weights at time `t` (seconds), one per face unit.
    pub fn expression_weights(&self, t: f32) -> Vec<f32> {
        let mut w = vec![0.0; self.face_units.len()];
        for o in &self.oscillations {
            let s: f32 = o.parts.iter().map(|(a, f, p)| a * (f * t + p).sin()).sum::<f32>() / 2.0;
            // Half the time neutral, smoothly rising to the maximum.
            w[o.unit] = (s.max(0.0) * 1.5).min(1.0) * self.max_weight;
        }
        w
    }

    /// The rest-pose body with the given expression (mm).
    pub fn rest_body(&self, weights: &[f32]) -> Vec<Vec3> {
        let mut v = self.body.mesh.positions.clone();
        for (u, &w) in self.face_units.iter().zip(weights) {
            if w != 0.0 {
                for &(i, d) in &u.offsets {
                    v[i as usize] += d * w;
                }
            }
        }
        v
    }
}
