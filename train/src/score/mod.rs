//! Scoring a run: held-out errors ([`eval`]), the avatar rendered into the capture's cameras
//! beside the baseline and the ceiling ([`render`], [`ceiling`]), PSNR / SSIM
//! ([`image_metrics`]), runs side by side ([`compare`]), the temporal-window ablation
//! ([`ablation`], seed §3), contact sheets ([`contact`]) and plots ([`plot`]).

pub mod ablation;
pub mod ceiling;
pub mod compare;
pub mod contact;
pub mod eval;
pub mod image_metrics;
pub mod plot;
pub mod render;

pub use eval::evaluate;
pub use render::render_run;
