//! Personalised skeleton for the single-layer tracking (supplementary §1.2, "a personalised
//! body model"): the rig's bone lengths measured from the sequence's 3-D keypoints, and the
//! rest-shape template carried along with the moved joints. Lengths in mm.
//!
//! A generic rig on a subject with other proportions (wider shoulders, longer limbs) cannot
//! put its joints on the keypoints in any pose, so the pose fit trades the error into the
//! rotations of the whole chain (BENCHMARKS.md, "measurements behind the design").
//!
//! **Estimator.** For a bone from joint p to joint c, with keypoint noise `n` per frame the
//! observed vector is `b_t = a_t + n_t` and `E|b_t|² = L² + 3σ²` (σ² the per-coordinate
//! variance of `n_c − n_p`). σ² is estimated from the second differences over consecutive
//! frames, where the bone's motion nearly cancels: `E|b_{t+1} − 2 b_t + b_{t−1}|² ≈ 18 σ²`
//! (independent noise). Then `L = sqrt(max(0, mean|b_t|² − 3σ²))`, the mean taken over frames
//! whose `|b_t|` lies within [`SkeletonConfig::outlier_mads`] median absolute deviations of the
//! median (detector failures). A bone is re-measured only when both ends are observed in at
//! least [`SkeletonConfig::min_frames`] frames and its template length is at least
//! [`SkeletonConfig::min_bone_mm`] (zero-length bones, such as the hip joints at the pelvis,
//! have no direction to scale). A measured length replaces the template's only when it differs
//! by more than [`SkeletonConfig::significance`] standard errors (`max(sd(|b_t|), σ) / √frames`): on a
//! short clip every bone re-measured adds its noise, and the errors add up along the chains
//! (BENCHMARKS.md, "measurements behind the design").
//!
//! **Rig.** Parents first, each joint's rest position is its parent's new position plus its
//! template offset scaled to the measured length; unmeasured bones keep their offset (their
//! subtree still moves with the parent). **Template.** Every rest vertex moves by the
//! skinning-weighted translation of its joints, `v' = v + Σ_j w_vj (J'_j − J_j)`, so a limb
//! follows its moved joints and the surface blends across them.

use super::median;
use geometry::rig::{Rig, SkinWeights};
use glam::{DVec3, Vec3};
use serde::{Deserialize, Serialize};

/// Settings of the skeleton personalisation (the `register.tracking.skeleton` section).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct SkeletonConfig {
    /// Measure bone lengths from the keypoints (off: the template rig as it is).
    pub enabled: bool,
    /// Bones shorter than this in the template keep their length (mm).
    pub min_bone_mm: f32,
    /// Frames in which both ends of a bone must be observed.
    pub min_frames: usize,
    /// Frames whose bone length is farther than this many median absolute deviations from the
    /// median are left out of the mean.
    pub outlier_mads: f32,
    /// A measured length is used only when it differs from the template's by more than this many
    /// standard errors.
    pub significance: f32,
}

impl Default for SkeletonConfig {
    fn default() -> Self {
        SkeletonConfig { enabled: true, min_bone_mm: 20.0, min_frames: 10, outlier_mads: 5.0, significance: 3.0 }
    }
}

/// One re-measured bone (joint `joint`, from its parent).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct BoneEstimate {
    pub joint: String,
    pub parent: String,
    /// Length in the template rig, mm.
    pub template_mm: f32,
    /// Measured length, mm (noise-corrected).
    pub measured_mm: f32,
    /// Estimated per-coordinate noise of the bone vector, mm (σ above).
    pub noise_mm: f32,
    /// Standard error of the measured length, mm.
    pub stderr_mm: f32,
    /// Frames used.
    pub frames: usize,
    /// Whether the rig took the measured length (the difference is significant).
    pub applied: bool,
}

/// Measures the rig's bone lengths from per-frame keypoints (`keypoints[frame][joint]`, mm, in
/// consecutive frames) and returns the personalised rig with every bone it measured.
pub fn personalise_rig(rig: &Rig, keypoints: &[&[Option<Vec3>]], cfg: &SkeletonConfig) -> (Rig, Vec<BoneEstimate>) {
    let mut out = rig.clone();
    let mut bones = Vec::new();
    if !cfg.enabled {
        return (out, bones);
    }
    let kp = |t: usize, j: usize| keypoints[t].get(j).copied().flatten().filter(|k| k.is_finite());
    for c in 0..rig.len() {
        let Some(p) = rig.parents[c] else { continue };
        let offset = rig.rest[c] - rig.rest[p];
        let template_mm = offset.length();
        let vectors: Vec<Option<DVec3>> =
            (0..keypoints.len()).map(|t| Some((kp(t, c)? - kp(t, p)?).as_dvec3())).collect();
        let measured = if template_mm >= cfg.min_bone_mm { measure(&vectors, cfg) } else { None };
        let scale = match measured {
            Some(m) => {
                let applied = (m.length - template_mm as f64).abs() > cfg.significance as f64 * m.stderr;
                bones.push(BoneEstimate {
                    joint: rig.names[c].clone(),
                    parent: rig.names[p].clone(),
                    template_mm,
                    measured_mm: m.length as f32,
                    noise_mm: m.noise as f32,
                    stderr_mm: m.stderr as f32,
                    frames: m.frames,
                    applied,
                });
                if applied { m.length as f32 / template_mm } else { 1.0 }
            }
            None => 1.0,
        };
        if scale != 1.0 || out.rest[p] != rig.rest[p] {
            out.rest[c] = out.rest[p] + offset * scale;
        }
    }
    (out, bones)
}

struct Measured {
    length: f64,
    /// σ of the module notes.
    noise: f64,
    stderr: f64,
    frames: usize,
}

/// A bone's length from its per-frame vectors, or `None` with too few frames.
fn measure(vectors: &[Option<DVec3>], cfg: &SkeletonConfig) -> Option<Measured> {
    let lengths: Vec<f64> = vectors.iter().flatten().map(|b| b.length()).collect();
    if lengths.len() < cfg.min_frames.max(1) {
        return None;
    }
    let mid = median(lengths.clone());
    let mad = median(lengths.iter().map(|l| (l - mid).abs()).collect());
    let keep = |b: &DVec3| (b.length() - mid).abs() <= cfg.outlier_mads as f64 * mad.max(1e-9);
    let kept: Vec<f64> = vectors.iter().flatten().filter(|b| keep(b)).map(|b| b.length_squared()).collect();
    if kept.len() < cfg.min_frames.max(1) {
        return None;
    }
    let (mut sum2, mut n2) = (0.0, 0usize);
    for w in vectors.windows(3) {
        if let [Some(a), Some(b), Some(c)] = w
            && keep(a)
            && keep(b)
            && keep(c)
        {
            sum2 += (*c - 2.0 * *b + *a).length_squared();
            n2 += 1;
        }
    }
    let sigma2 = if n2 > 0 { sum2 / n2 as f64 / 18.0 } else { 0.0 };
    let k = kept.len() as f64;
    let mean2 = kept.iter().sum::<f64>() / k;
    let mean = kept.iter().map(|l2| l2.sqrt()).sum::<f64>() / k;
    let var = kept.iter().map(|l2| (l2.sqrt() - mean).powi(2)).sum::<f64>() / (k - 1.0).max(1.0);
    Some(Measured {
        length: (mean2 - 3.0 * sigma2).max(0.0).sqrt(),
        noise: sigma2.sqrt(),
        // The sample spread of a few frames can be small by chance: at least the noise's.
        stderr: (var.max(sigma2) / k).sqrt(),
        frames: kept.len(),
    })
}

/// The rest shape carried with the moved joints: `v + Σ_j w_vj (new_j − old_j)`.
///
/// # Panics
/// When the rigs differ in joint count or the weights in vertex count.
pub fn follow_rig(rest: &[Vec3], weights: &SkinWeights, old: &Rig, new: &Rig) -> Vec<Vec3> {
    assert_eq!(old.len(), new.len(), "follow_rig: rigs of {} and {} joints", old.len(), new.len());
    assert_eq!(weights.num_vertices(), rest.len(), "follow_rig: weights and rest shape differ in vertex count");
    rest.iter()
        .enumerate()
        .map(|(v, p)| *p + weights.of(v).map(|(j, w)| (new.rest[j] - old.rest[j]) * w).sum::<Vec3>())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A chain root → a (100 mm along x) → b (50 mm along y) → c (zero length).
    fn chain() -> Rig {
        Rig {
            names: ["root", "a", "b", "c"].map(String::from).to_vec(),
            parents: vec![None, Some(0), Some(1), Some(2)],
            rest: vec![
                Vec3::ZERO,
                Vec3::new(100.0, 0.0, 0.0),
                Vec3::new(100.0, 50.0, 0.0),
                Vec3::new(100.0, 50.0, 0.0),
            ],
        }
    }

    /// Deterministic Gaussian-ish noise (sum of 12 uniforms − 6), σ = `s`.
    fn noise(seed: &mut u64, s: f32) -> Vec3 {
        let mut g = || {
            let mut acc = 0.0f32;
            for _ in 0..12 {
                *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                acc += (*seed >> 40) as f32 / (1u64 << 24) as f32;
            }
            (acc - 6.0) * s
        };
        Vec3::new(g(), g(), g())
    }

    #[test]
    fn recovers_lengths_from_noisy_moving_keypoints() {
        let rig = chain();
        // The subject's bones: a 110 mm (template 100), b 45 mm (template 50); the chain swings.
        let mut seed = 7u64;
        let frames: Vec<Vec<Option<Vec3>>> = (0..400)
            .map(|t| {
                let th = t as f32 * 0.05;
                let root = Vec3::new(0.0, 900.0, 0.0);
                let a = root + Vec3::new(th.cos(), 0.0, th.sin()) * 110.0;
                let b = a + Vec3::new(0.0, th.cos(), th.sin()) * 45.0;
                let mut k =
                    vec![root, a, b, b].into_iter().map(|p| Some(p + noise(&mut seed, 5.0))).collect::<Vec<_>>();
                if t % 50 == 3 {
                    k[2] = Some(k[2].unwrap() + Vec3::new(400.0, 0.0, 0.0)); // a detector failure
                }
                if t % 7 == 0 {
                    k[1] = None; // missed
                }
                k
            })
            .collect();
        let refs: Vec<&[Option<Vec3>]> = frames.iter().map(|f| f.as_slice()).collect();
        let (out, bones) = personalise_rig(&rig, &refs, &SkeletonConfig::default());
        assert_eq!(bones.len(), 2, "the zero-length bone is not re-measured");
        assert!(bones.iter().all(|b| b.applied && b.stderr_mm < 0.5), "{bones:?}");
        let a = &bones[0];
        let b = &bones[1];
        // The raw mean length would be biased up by ~3σ²/(2L) (1.7 mm for b with σ = 7 mm).
        assert!((a.measured_mm - 110.0).abs() < 1.0, "a: {a:?}");
        assert!((b.measured_mm - 45.0).abs() < 1.0, "b: {b:?}");
        // σ of n_c − n_p is √2 · 5 mm.
        assert!((a.noise_mm - 7.07).abs() < 0.7, "a noise {}", a.noise_mm);
        // Directions kept, children carried: c sits on b.
        assert!((out.rest[1] - Vec3::new(a.measured_mm, 0.0, 0.0)).length() < 1e-4);
        assert!((out.rest[2] - out.rest[1] - Vec3::new(0.0, b.measured_mm, 0.0)).length() < 1e-4);
        assert_eq!(out.rest[3], out.rest[2]);
        let off = personalise_rig(&rig, &refs, &SkeletonConfig { enabled: false, ..Default::default() });
        assert_eq!(off.0, rig);
        // Sixteen frames (13 with both ends seen): a's 10 mm still shows (standard error ≈ 2 mm);
        // b's 5 mm does not, and b keeps the template's length.
        let (short, bones) = personalise_rig(&rig, &refs[..16], &SkeletonConfig::default());
        assert!(bones[0].applied && !bones[1].applied, "{bones:?}");
        assert!(((short.rest[2] - short.rest[1]).length() - 50.0).abs() < 1e-4);
    }

    #[test]
    fn template_follows_the_joints_by_skinning_weight() {
        let old = chain();
        let mut new = old.clone();
        new.rest[1].x += 10.0;
        new.rest[2].x += 10.0;
        new.rest[3].x += 10.0;
        // Vertex 0 fully on the root, vertex 1 half root / half a, vertex 2 on b.
        let weights =
            SkinWeights { offsets: vec![0, 1, 3, 4], joints: vec![0, 0, 1, 2], weights: vec![1.0, 0.5, 0.5, 1.0] };
        let rest = vec![Vec3::new(0.0, 10.0, 0.0), Vec3::new(50.0, 10.0, 0.0), Vec3::new(100.0, 60.0, 0.0)];
        let moved = follow_rig(&rest, &weights, &old, &new);
        assert_eq!(moved[0], rest[0]);
        assert!((moved[1] - (rest[1] + Vec3::new(5.0, 0.0, 0.0))).length() < 1e-5);
        assert!((moved[2] - (rest[2] + Vec3::new(10.0, 0.0, 0.0))).length() < 1e-5);
    }
}
