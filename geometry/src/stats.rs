//! Summary statistics of error sets, one definition for every report (registration, drift,
//! evaluation, the temporal CNN): the mean and the **95th percentile by nearest rank** — the
//! ⌈0.95 n⌉-th smallest value, so that at least 95 % of the values are at or below it.

use serde::{Deserialize, Serialize};

/// Mean and 95th percentile (nearest rank) of a set of values; NaN for an empty set.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Stat {
    pub mean: f64,
    pub p95: f64,
}

impl Stat {
    pub fn of<T: Into<f64> + Copy>(values: &[T]) -> Stat {
        if values.is_empty() {
            return Stat { mean: f64::NAN, p95: f64::NAN };
        }
        let mut v: Vec<f64> = values.iter().map(|&x| x.into()).collect();
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        Stat { mean, p95: nearest_rank(&mut v, 0.95) }
    }
}

/// The `p`-quantile by nearest rank: the ⌈p·n⌉-th smallest value (the smallest for `p·n ≤ 1`).
/// Reorders `values`; panics on an empty slice.
pub fn nearest_rank(values: &mut [f64], p: f64) -> f64 {
    let n = values.len();
    let k = ((n as f64 * p).ceil() as usize).clamp(1, n) - 1;
    *values.select_nth_unstable_by(k, f64::total_cmp).1
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_95th_percentile_is_the_nearest_rank() {
        // 1..=20: ⌈19⌉ → the 19th smallest; 1..=100: the 95th; 1..=10: ⌈9.5⌉ = the 10th.
        let s = Stat::of(&(1..=20).map(|i| i as f32).rev().collect::<Vec<_>>());
        assert_eq!((s.mean, s.p95), (10.5, 19.0));
        assert_eq!(Stat::of(&(1..=100).map(f64::from).collect::<Vec<_>>()).p95, 95.0);
        assert_eq!(Stat::of(&(1..=10).map(f64::from).collect::<Vec<_>>()).p95, 10.0);
        assert_eq!(Stat::of(&[7.0f32]), Stat { mean: 7.0, p95: 7.0 });
        let e = Stat::of::<f64>(&[]);
        assert!(e.mean.is_nan() && e.p95.is_nan());
    }
}
