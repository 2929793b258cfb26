//! Fitting a run: the two-layer trainer ([`trainer`], seed §2.1) and the loop it shares with
//! inverse rendering ([`optimise`]), the single-layer baseline's step ([`single_layer`]), Eq. 3
//! inverse rendering ([`inverse`]) and the alignment by it ([`align`]), the temporal CNN
//! ([`tcn`], seed §2.2.2) and the training-step benchmark ([`bench_step`]).

pub mod align;
pub mod bench_step;
pub mod inverse;
pub mod optimise;
pub mod single_layer;
pub mod tcn;
pub mod trainer;

pub use tcn::train_tcn;
pub use trainer::train;
