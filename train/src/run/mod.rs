//! A run and what it is made of: the training config ([`config`], resolved and saved as
//! `RUN/config.json`), the error type every command returns ([`error`]), checkpoints and exact
//! resume ([`checkpoint`]), the networks' files ([`weights`]), the backend choice ([`backend`]),
//! the dataset's batches ([`batcher`]), the networks' constants from the dataset
//! ([`context`]), the trained avatar seen by cameras ([`views`]), `metrics.csv` ([`metrics`]),
//! shard folders (`shards`) and the run folder read back ([`folder`]).

pub mod backend;
pub mod batcher;
pub mod checkpoint;
pub mod config;
pub mod context;
pub mod error;
pub mod folder;
pub mod metrics;
pub(crate) mod shards;
pub mod views;
pub mod weights;

pub use config::TrainingConfig;
pub use error::TrainError;
pub use folder::{load_run, load_trained, run_config};
