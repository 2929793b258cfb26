//! `register`: two-layer registration (supplementary §1.2–1.4) of a capture, one module per
//! stage, and [`register()`] running them in order over a capture folder ([`pipeline`]).
//! Builds on `geometry` (meshes, skinning, spatial queries, sparse solvers, the rasteriser) and
//! `data` (the capture and registered-sequence files). Lengths in millimetres throughout.
//!
//! | stage | module |
//! |---|---|
//! | 0 body shape from the bone lengths | [`body_shape`](mod@body_shape), [`shape_prior`] |
//! | skeleton personalisation | [`skeleton_fit`] |
//! | 1 single-layer tracking (pose LM, offsets, rest shape) | [`tracking`] |
//! | 2 mesh segmentation (vote + MRF) | [`segmentation`] |
//! | 3–5 clothing template, biharmonic initialisation, boundary-aware NICP | [`clothing`] |
//! | 6–7 inner-layer template and per-frame inner layer | [`inner`] |
//! | the stages' settings (`configs/register.toml`) | [`config`] |
//! | the report (timings, accuracy against a synthetic capture's truth) | [`report`] |
//! | templates shared between parts of a capture, `merge` | [`shared`] |

pub mod body_shape;
pub mod clothing;
pub mod config;
pub mod inner;
pub mod pipeline;
pub mod report;
pub mod segmentation;
pub mod shape_prior;
pub mod shared;
pub mod skeleton_fit;
pub mod tracking;

pub use config::{RegisterConfig, WholeBody};
pub use pipeline::*;
pub use report::{RegistrationReport, Stat};
pub use shared::{SharedTemplates, merge, merge_with};

/// Median of the values (the mean of the middle two for an even count).
///
/// # Panics
/// On no values.
pub(crate) fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) }
}
