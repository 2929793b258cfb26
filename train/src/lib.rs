#![warn(missing_docs)]

//! `train`: training the two-layer avatar (seed §2.1) on a UV dataset, checkpoints and exact
//! resume, evaluation, the temporal CNN and its window ablation (seed §2.2.2, §3), and
//! pose-driven animation. Builds on `data` and `models`.
//!
//! Four folders, each leaning only on those above it in this list (`tests/module_graph.rs`
//! checks that no `use crate::` path closes a circle, between folders or between files):
//!
//! | folder | holds |
//! |---|---|
//! | [`run`] | a run folder: configs, errors, checkpoints, the networks' files, the batcher, the avatar's context and its views, metrics, shards |
//! | [`fit`] | the optimisation: the trainer, its loop, the single-layer baseline, inverse rendering and alignment, the temporal CNN, the step benchmark |
//! | [`score`] | what a run is worth: evaluation, rendered reports and the ceiling, image metrics, comparisons, the window ablation, plots |
//! | [`drive`] | the avatar in use: pose-driven animation, the streaming drive loop, glTF and weight export |

pub mod drive;
pub mod fit;
pub mod run;
pub mod score;
