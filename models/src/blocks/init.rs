//! Initialisation of the lineage (codec-avatar notes, "Building blocks"): Glorot-style uniform
//! weights with gain `sqrt(2 / (1 + 0.2²))` in front of a LeakyReLU(0.2) and gain 1 for output
//! heads and linear skips; untied biases start at zero.

use crate::rng::Rng;
use burn::tensor::Tensor;
use burn::tensor::activation::leaky_relu;

/// LeakyReLU negative slope used everywhere (the lineage's 0.2; the seed names LeakyReLU in Fig. 2
/// but gives no slope).
pub const LRELU_SLOPE: f64 = 0.2;

/// Gain for weights followed by LeakyReLU(0.2): `sqrt(2 / (1 + 0.2²))`.
pub const LRELU_GAIN: f64 = 1.386_750_490_563_072_8;

/// Gain of output heads and 1×1 skips (linear).
pub const LINEAR_GAIN: f64 = 1.0;

/// LeakyReLU(0.2).
pub fn lrelu<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    leaky_relu(x, LRELU_SLOPE)
}

/// Glorot-uniform values: `U(−a, a)`, `a = gain · sqrt(6 / (fan_in + fan_out))`.
pub fn glorot_uniform(n: usize, fan_in: usize, fan_out: usize, gain: f64, seed: u64) -> Vec<f32> {
    let bound = gain * (6.0 / (fan_in + fan_out) as f64).sqrt();
    Rng::new(seed).uniform_vec(n, bound)
}

/// Frobenius norm of each of `groups` equal consecutive slices of `v` (f64 accumulation).
pub fn group_norms(v: &[f32], groups: usize) -> Vec<f32> {
    let per = v.len() / groups;
    v.chunks(per).map(|c| c.iter().map(|&x| (x as f64) * (x as f64)).sum::<f64>().sqrt() as f32).collect()
}

/// Initial direction `V` (Glorot uniform over the `ci·co/groups·taps` weights, fans
/// `ci/groups·taps` and `co/groups·taps`) and gain per output channel (its group's norm of `V`,
/// so that `W = V` at init) of the weight-normalised convolutions; `taps` is `k` or `k²`.
///
/// Panics, naming `what`, when the channels do not split into `groups` or `k` is even.
pub fn weight_norm_init(
    what: &str,
    [ci, co]: [usize; 2],
    groups: usize,
    k: usize,
    taps: usize,
    gain: f64,
    seed: u64,
) -> (Vec<f32>, Vec<f32>) {
    let g = groups;
    assert!(g > 0 && ci % g == 0 && co % g == 0, "{what}: channels {ci}→{co} not divisible by groups {g}");
    assert!(k % 2 == 1, "{what}: kernel size {k} must be odd");
    let (fan_in, fan_out) = (ci / g * taps, co / g * taps);
    let v = glorot_uniform(co * fan_in, fan_in, fan_out, gain, seed);
    let norms = group_norms(&v, g);
    let gains = (0..co).map(|c| norms[c / (co / g)]).collect();
    (v, gains)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lrelu_gain_is_the_formula() {
        assert!((LRELU_GAIN - (2.0f64 / (1.0 + 0.04)).sqrt()).abs() < 1e-15);
    }

    #[test]
    fn glorot_bound_and_variance() {
        // fan_in 30, fan_out 70: a = sqrt(6/100) = 0.2449; variance of U(−a, a) is a²/3 = 0.02.
        let v = glorot_uniform(100_000, 30, 70, 1.0, 3);
        let a = (0.06f64).sqrt() as f32;
        assert!(v.iter().all(|&x| x.abs() <= a));
        let var = v.iter().map(|&x| (x as f64).powi(2)).sum::<f64>() / v.len() as f64;
        assert!((var - 0.02).abs() < 0.0005, "variance {var}");
    }

    #[test]
    fn group_norms_of_known_slices() {
        assert_eq!(group_norms(&[3.0, 4.0, 0.0, 5.0, 12.0, 0.0], 2), vec![5.0, 13.0]);
    }
}
