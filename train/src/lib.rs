//! `train`: training the two-layer avatar (seed §2.1) on a UV dataset, checkpoints and exact
//! resume, evaluation, the temporal CNN and its window ablation (seed §2.2.2, §3), and
//! pose-driven animation. Builds on `data` and `models`.

pub mod backend;
pub mod checkpoint;
pub mod config;
pub mod context;
pub mod metrics;
pub mod plot;
pub mod trainer;
