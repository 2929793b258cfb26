//! Two-layer registration (supplementary §1.2–1.4), one module per stage. Pure geometry: the
//! capture's files are read by the `data` crate, which runs the stages in order.

pub mod body_shape;
pub mod clothing;
pub mod inner;
pub mod segmentation;
pub mod shape_prior;
pub mod skeleton_fit;
pub mod tracking;

/// Median of the values (the mean of the middle two for an even count).
///
/// # Panics
/// On no values.
pub(crate) fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) }
}
