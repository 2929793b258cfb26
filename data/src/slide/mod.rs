//! Sliding correction: moves a registered clothing layer along its own surface, frame by frame,
//! until the photos unwrapped onto it agree with one texture for the whole sequence — the
//! frame-to-frame sliding that no surface distance sees and that blurs the decoded texture
//! (docs/appearance.md). The project's addition after §5.4's per-chunk fine-tuning
//! (`train::fit::align`); it knows no networks and can run on any registered sequence.
//!
//! Per round:
//! 1. every frame's photos are unwrapped onto its clothing (`unwrap::frame_texture`, all
//!    cameras, the body as occluder) at `texture_size`² texels: `T_f`;
//! 2. the reference `R` is their mean over the frames — in the first `key_rounds` rounds the
//!    middle frame's texture, sharp where the mean of disagreeing frames is a double image — or
//!    a texture given by the caller;
//! 3. per frame, a flow `d` in texture space (texels; one 2-vector per UV corner of the layout,
//!    interpolated over each triangle) with `T_f(u) ≈ R(u + d(u))` — what the frame shows at `u`
//!    the reference shows at `u + d` — is estimated by Gauss–Newton on
//!    `Σ_texels |T_f(u) − R(u + d(u))|² + smoothness · Σ_edges |d_a − d_b|² + damping · Σ |d|²`,
//!    coarse to fine over Gaussian-blurred textures (`levels`, σ in texels), both with their
//!    low frequencies (shading; `highpass_sigma`) removed, colours in 0–1;
//! 4. each vertex (UV `u_v`) moves to the frame's current surface point at `u_v − d(u_v)`, where
//!    the reference's content at `u_v` is — a move along the surface, so the surface error does
//!    not change beyond the re-triangulation of a curved surface. A target outside the layout, or
//!    in another chart of it, keeps the vertex where it is.
//!
//! What the flow cannot see stays: plain regions of the print move only as their neighbours pull
//! them (the smoothness term), and a vertex's constant offset over the sequence is invisible to
//! any photo (the reference is itself made from the frames).
//!
//! Files: `texture.rs` (the textures, their blur and sampling), `flow.rs` (the layout and the
//! flow's Gauss–Newton solve), this file (the config, a frame's correction, the sequence).

mod flow;
mod texture;

pub use flow::SlideLayout;
pub use texture::{Texture, mean_of};

use geometry::config::ConfigError;
use texture::with_fallback;

use crate::capture::Capture;
use crate::error::{DataError, Result};
use geometry::Vec3;
use geometry::mesh::TriMesh;
use geometry::uv::UvLayout;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SlideConfig {
    /// Rounds of unwrap → reference → flow → move.
    pub rounds: usize,
    /// The first `key_rounds` rounds align to the middle frame's texture (the mean where that
    /// frame saw nothing) instead of the mean: the mean of frames that disagree is a blurred
    /// double image halfway between them, one frame is sharp.
    pub key_rounds: usize,
    /// Texels per side of the compared textures (near the photos' resolution of the garment).
    pub texture_size: usize,
    /// Gaussian σ (texels) of each level, coarse to fine.
    pub levels: Vec<f32>,
    /// σ (texels) of the low-pass taken off both textures (slow shading); 0 keeps it.
    pub highpass_sigma: f32,
    /// Gauss–Newton iterations per level.
    pub iterations: usize,
    /// Weight of `Σ_edges |d_a − d_b|²` (texels²) against the colour term (0–1 colours summed
    /// over texels and channels).
    pub smoothness: f64,
    /// Weight of `Σ |d|²`: no motion where the print says nothing.
    pub damping: f64,
    /// Colour difference (0–1, per channel) beyond which a texel's weight falls off (Cauchy);
    /// 0 = plain least squares.
    pub robust_scale: f64,
    /// Largest flow per round (texels).
    pub max_step_texels: f32,
    /// A texel is seen by a camera when its surface point is within this depth of the front-most
    /// surface there (mm).
    pub visibility_tolerance_mm: f32,
}

impl Default for SlideConfig {
    fn default() -> Self {
        SlideConfig {
            rounds: 3,
            key_rounds: 0,
            texture_size: 256,
            levels: vec![3.0, 1.5, 0.75],
            highpass_sigma: 6.0,
            iterations: 3,
            smoothness: 0.03,
            damping: 1e-3,
            robust_scale: 0.0,
            max_step_texels: 3.0,
            visibility_tolerance_mm: crate::dataset::build::DatasetOptions::default().visibility_tolerance_mm,
        }
    }
}

impl SlideConfig {
    /// A TOML file of these keys (the others keep their defaults); unknown keys and bad values
    /// are errors naming the file.
    pub fn from_file(path: &std::path::Path) -> Result<SlideConfig> {
        let text = geometry::io::read_text(path)?;
        let cfg: SlideConfig = toml::from_str(&text).map_err(|e| DataError::invalid(path, e.message().to_string()))?;
        cfg.validate().map_err(|e| DataError::invalid(path, e.to_string()))?;
        Ok(cfg)
    }

    pub fn validate(&self) -> std::result::Result<(), ConfigError> {
        if self.texture_size < 8 || self.texture_size > 4096 {
            return Err(ConfigError::invalid("texture_size", format!("{}: expected 8..=4096", self.texture_size)));
        }
        if self.levels.iter().any(|s| !(s.is_finite() && *s >= 0.0 && *s <= 64.0)) {
            return Err(ConfigError::invalid(
                "levels",
                format!("= {:?}: each σ must be in 0..=64 texels", self.levels),
            ));
        }
        let finite = [self.smoothness, self.damping, self.robust_scale].iter().all(|w| w.is_finite() && *w >= 0.0);
        if !finite || self.damping <= 0.0 {
            return Err(ConfigError::invalid(
                "damping",
                "smoothness and robust_scale must be ≥ 0 and damping > 0 (finite)",
            ));
        }
        if !(self.max_step_texels.is_finite() && self.max_step_texels > 0.0) {
            return Err(ConfigError::invalid("max_step_texels", format!("{}: expected > 0", self.max_step_texels)));
        }
        if !(self.highpass_sigma.is_finite() && (0.0..=256.0).contains(&self.highpass_sigma)) {
            return Err(ConfigError::invalid(
                "highpass_sigma",
                format!("{}: expected 0..=256 texels", self.highpass_sigma),
            ));
        }
        Ok(())
    }
}

/// One frame of the clothing to correct: the capture frame and its scene (posed, mm), the
/// clothing at `layer`.
pub struct SlideFrame {
    pub capture_frame: usize,
    pub meshes: Vec<TriMesh>,
}

/// Per round, the mean move of the clothing vertices (mm) and the mean colour difference to the
/// reference over the texels both hold (0–255, before the move, at the finest level's filter).
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct SlideReport {
    pub rounds: Vec<f64>,
    pub residual: Vec<f64>,
    pub seconds: f64,
}

/// Runs the correction (module doc) on `frames` in place; `reference`: a texture to align to at
/// the layout's size (else the frames' own mean, re-made every round). Returns the report and the
/// last round's reference.
pub fn correct_sliding(
    capture: &Capture,
    frames: &mut [SlideFrame],
    layer: usize,
    layout: &UvLayout,
    reference: Option<&Texture>,
    cfg: &SlideConfig,
) -> Result<(SlideReport, Option<Texture>)> {
    cfg.validate().map_err(|e| DataError::invalid(&capture.root, format!("sliding correction: {e}")))?;
    let timer = std::time::Instant::now();
    let Some(first) = frames.first() else { return Ok((SlideReport::default(), None)) };
    let mesh = &first.meshes[layer];
    let sl = SlideLayout::new(&mesh.faces, mesh.num_vertices(), layout, cfg.texture_size)?;
    let mut report = SlideReport::default();
    let mut last = None;
    for round in 0..cfg.rounds {
        let textures: Vec<Texture> = frames
            .par_iter()
            .map(|f| sl.unwrap(capture, f.capture_frame, &f.meshes, layer, cfg.visibility_tolerance_mm))
            .collect::<Result<_>>()?;
        let (mean, keyed);
        let reference = match reference {
            Some(r) => r,
            None => {
                mean = mean_of(&textures);
                if round < cfg.key_rounds {
                    keyed = with_fallback(&textures[textures.len() / 2], &mean);
                    &keyed
                } else {
                    &mean
                }
            }
        };
        let moves: Vec<(f64, f64)> = frames
            .par_iter_mut()
            .zip(&textures)
            .map(|(f, t)| {
                let residual = sl.residual(t, reference, cfg);
                let d = sl.flow(t, reference, cfg);
                let clothing = &mut f.meshes[layer];
                let moved = sl.slide(&clothing.positions, &clothing.faces, &d);
                let total: f64 = moved.iter().zip(&clothing.positions).map(|(a, b)| (*a - *b).length() as f64).sum();
                clothing.positions = moved;
                (total / clothing.positions.len().max(1) as f64, residual)
            })
            .collect();
        let n = moves.len() as f64;
        report.rounds.push(moves.iter().map(|m| m.0).sum::<f64>() / n);
        report.residual.push(moves.iter().map(|m| m.1).sum::<f64>() / n);
        last = Some(reference.clone());
    }
    report.seconds = timer.elapsed().as_secs_f64();
    Ok((report, last))
}

/// What `twolayer slide` did: the correction's report and, for a synthetic capture, the clothing
/// drift of the input and of the corrected sequence.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SlideSummary {
    pub registered: std::path::PathBuf,
    pub capture: std::path::PathBuf,
    pub config: SlideConfig,
    pub report: SlideReport,
    pub before: Option<crate::drift::ClothingDrift>,
    pub after: Option<crate::drift::ClothingDrift>,
}

/// Corrects the clothing of the registered sequence `registered` of `capture` and writes the
/// result to `out` (whole or not at all; `out/slide.json` holds the [`SlideSummary`]).
pub fn slide_sequence(
    registered: &std::path::Path,
    capture: &std::path::Path,
    out: impl Into<crate::staging::OutputPath>,
    cfg: &SlideConfig,
) -> Result<SlideSummary> {
    use crate::registered::RegisteredSequence;
    let out = out.into();
    crate::staging::check_replaceable(&out, "slide", &[registered, capture])?;
    let seq = RegisteredSequence::open(registered)?;
    let cap = Capture::open(capture)?;
    let mut frames = (0..seq.num_frames())
        .into_par_iter()
        .map(|f| Ok(SlideFrame { capture_frame: seq.capture_frames[f], meshes: seq.frame_meshes(f)?.to_vec() }))
        .collect::<Result<Vec<_>>>()?;
    let reference = crate::drift::DriftReference::open(capture)?;
    let score = |frames: &[SlideFrame]| -> Result<Option<crate::drift::ClothingDrift>> {
        let Some(r) = &reference else { return Ok(None) };
        let x: Vec<(usize, Vec<Vec3>)> =
            frames.iter().map(|f| (f.capture_frame, f.meshes[1].positions.clone())).collect();
        r.score(&seq.garment_to_body, &x).map(Some)
    };
    let before = score(&frames)?;
    let (report, texture) = correct_sliding(&cap, &mut frames, 1, &seq.garment.uv, None, cfg)?;
    let summary = SlideSummary {
        registered: registered.to_path_buf(),
        capture: capture.to_path_buf(),
        config: cfg.clone(),
        report,
        before,
        after: score(&frames)?,
    };
    crate::staging::write_folder(&out, "slide", &[registered, capture], |tmp| {
        let mut header = seq.clone();
        header.root = tmp.to_path_buf();
        header.write_header(tmp)?;
        for (k, f) in frames.iter().enumerate() {
            RegisteredSequence::write_frame(tmp, k, &f.meshes[0], &f.meshes[1])?;
        }
        if let Some(t) = &texture {
            t.to_image().write(&tmp.join("reference.png"))?;
        }
        crate::capture::write_json(&tmp.join("slide.json"), &summary)
    })?;
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;
    use geometry::Vec2;

    /// A `n × n`-vertex grid over a 400 mm square (z = 0), its UVs spanning [0, 1]².
    fn grid(n: usize) -> (TriMesh, UvLayout) {
        let mut positions = Vec::new();
        let mut uvs = Vec::new();
        for j in 0..n {
            for i in 0..n {
                let (u, v) = (i as f32 / (n - 1) as f32, j as f32 / (n - 1) as f32);
                positions.push(Vec3::new(u * 400.0 - 200.0, v * 400.0 - 200.0, 0.0));
                uvs.push(Vec2::new(u, v));
            }
        }
        let mut faces = Vec::new();
        for j in 0..n - 1 {
            for i in 0..n - 1 {
                let a = (j * n + i) as u32;
                faces.push([a, a + 1, a + n as u32 + 1]);
                faces.push([a, a + n as u32 + 1, a + n as u32]);
            }
        }
        (TriMesh::new(positions, faces.clone()), UvLayout { uvs, face_uvs: faces })
    }

    /// A smooth print: three channels of crossed sinusoids (texel-centre coordinates).
    fn print(size: usize, shift: Vec2) -> Texture {
        let n = size * size;
        let mut rgb = vec![0.0; 3 * n];
        for i in 0..n {
            let (x, y) = ((i % size) as f32 + shift.x, (i / size) as f32 + shift.y);
            rgb[i] = 0.5 + 0.4 * (x / 2.5).sin() * (y / 3.5).cos();
            rgb[n + i] = 0.5 + 0.4 * (x / 3.0 + 1.0).cos();
            rgb[2 * n + i] = 0.5 + 0.4 * (y / 2.8 + 0.3).sin();
        }
        Texture { size, rgb, valid: vec![true; n] }
    }

    #[test]
    fn a_shifted_print_gives_its_shift_as_flow_and_the_vertices_slide_by_it_along_the_surface() {
        let size = 64;
        let (mesh, layout) = grid(9);
        let sl = SlideLayout::new(&mesh.faces, mesh.num_vertices(), &layout, size).unwrap();
        // The frame shows at u what the reference shows at u + (1.3, −0.7) texels.
        let shift = Vec2::new(1.3, -0.7);
        let cfg = SlideConfig { levels: vec![2.0, 1.0, 0.0], iterations: 4, damping: 1e-4, ..SlideConfig::default() };
        let d = sl.flow(&print(size, shift), &print(size, Vec2::ZERO), &cfg);
        // Every UV corner two grid cells from the border (where the reference's samples run out)
        // gets it.
        let errors: Vec<(usize, f32)> = (sl.corner_position.iter().enumerate())
            .filter(|(_, p)| p.x > 10.0 && p.y > 10.0 && p.x < 54.0 && p.y < 54.0)
            .map(|(k, _)| (k, (d[k] - shift).length()))
            .collect();
        // (Bilinear interpolation of the reference between texels costs a few hundredths.)
        let mean = errors.iter().map(|e| e.1).sum::<f32>() / errors.len() as f32;
        assert!(errors.len() >= 25 && mean < 0.05 && errors.iter().all(|e| e.1 < 0.1), "{errors:?}");
        let moved = sl.slide(&mesh.positions, &mesh.faces, &d);
        // 400 mm over 64 texels; texel y runs down, the square's y up: the vertex goes to the
        // surface point at its UV − d, i.e. Δx = −1.3 · 6.25 mm, Δy = −0.7 · 6.25 mm.
        let mm = 400.0 / size as f32;
        let mut interior = 0;
        for (v, (a, b)) in moved.iter().zip(&mesh.positions).enumerate() {
            assert!(a.z.abs() < 1e-4, "vertex {v} left the surface: {a}");
            if b.x.abs() < 150.0 && b.y.abs() < 150.0 {
                let expect = Vec3::new(-shift.x * mm, shift.y * mm, 0.0);
                assert!((*a - *b - expect).length() < 0.4, "vertex {v}: moved {} expected {expect}", *a - *b);
                interior += 1;
            }
        }
        assert!(interior >= 25, "{interior} interior vertices");
        // A print that shows nothing (flat colour) moves nothing.
        let flat = Texture { size, rgb: vec![0.5; 3 * size * size], valid: vec![true; size * size] };
        assert!(sl.flow(&flat, &flat, &cfg).iter().all(|d| d.length() < 1e-6));
    }

    #[test]
    fn a_bad_setting_is_named() {
        let bad = SlideConfig { damping: 0.0, ..SlideConfig::default() };
        assert!(bad.validate().unwrap_err().to_string().contains("damping"));
        let bad = SlideConfig { levels: vec![f32::NAN], ..SlideConfig::default() };
        assert!(bad.validate().unwrap_err().to_string().contains("levels"));
    }
}
