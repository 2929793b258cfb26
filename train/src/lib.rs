//! `train`: training the two-layer avatar (seed §2.1) on a UV dataset, checkpoints and exact
//! resume, evaluation, the temporal CNN and its window ablation (seed §2.2.2, §3), and
//! pose-driven animation. Builds on `data` and `models`.

pub mod align;
pub mod animate;
pub mod backend;
pub mod batcher;
pub mod bench_step;
pub mod ceiling;
pub mod checkpoint;
pub mod compare;
pub mod config;
pub mod contact;
pub mod context;
pub mod drive;
pub mod error;
pub mod eval;
pub mod export;
pub mod export_weights;
pub mod image_metrics;
pub mod inverse;
pub mod metrics;
pub mod optimise;
pub mod plot;
pub mod render;
mod shards;
pub mod single_layer;
pub mod tcn;
pub mod trainer;
pub mod views;
pub mod weights;

/// Writes JSON atomically, mapping errors into the trainer's.
pub(crate) fn write_json(path: &std::path::Path, value: &impl serde::Serialize) -> Result<(), trainer::TrainError> {
    let text = serde_json::to_string_pretty(value).map_err(|e| error::TrainError::invalid(path, e.to_string()))?;
    Ok(geometry::io::write_atomic(path, text.as_bytes())?)
}

pub(crate) use data::staging::sibling;
