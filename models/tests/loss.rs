//! Each loss term of Eq. (1) and (2) against hand-computed values on tiny tensors.

mod common;

use burn::tensor::{Device, Tensor, TensorData};
use models::encoder::LatentCode;
use models::laplacian::UniformLaplacian;
use models::loss::{LossConfig, geometry_mse, kl_divergence, laplacian_mse, layer_loss, texture_l1};

fn t<const D: usize>(v: &[f32], shape: [usize; D]) -> Tensor<D> {
    Tensor::from_data(TensorData::new(v.to_vec(), shape), &Device::flex())
}

fn scalar(x: Tensor<1>) -> f32 {
    x.into_scalar()
}

fn close(a: f32, b: f32) {
    assert!((a - b).abs() <= 1e-5 * b.abs().max(1.0), "{a} vs {b}");
}

/// A path 0 – 1 – 2.
fn path() -> UniformLaplacian {
    UniformLaplacian::from_neighbours(&[vec![1], vec![0, 2], vec![1]], &Device::flex())
}

#[test]
fn geometry_term_is_the_mean_over_coordinates() {
    // Errors (0, 0, 0) and (1, 2, 3) mm: (1 + 4 + 9) / 6 = 7/3 mm².
    let pred = t(&[0.0, 0.0, 0.0, 11.0, 22.0, 33.0], [1, 2, 3]);
    let target = t(&[0.0, 0.0, 0.0, 10.0, 20.0, 30.0], [1, 2, 3]);
    close(scalar(geometry_mse(pred, target)), 7.0 / 3.0);
}

#[test]
fn laplacian_term_by_hand() {
    // Difference only at vertex 1, x = 3: L d = (3, 0, 0), (−3, 0, 0), (3, 0, 0) → 27 / 9 = 3.
    let pred = t(&[1.0, 1.0, 1.0, 4.0, 1.0, 1.0, 1.0, 1.0, 1.0], [1, 3, 3]);
    let target = t(&[1.0; 9], [1, 3, 3]);
    close(scalar(laplacian_mse(&path(), pred.clone(), target)), 3.0);
    // A rigid translation has the same Laplacian: zero loss.
    let shifted = pred.clone() + 25.0;
    close(scalar(laplacian_mse(&path(), shifted, pred)), 0.0);
}

#[test]
fn texture_term_is_normalised_by_visible_texels() {
    // B 1, C 3, 1×2 texels; texel 0 visible with errors (1, −2, 3), texel 1 hidden with (9, 9, 9).
    let pred = t(&[1.0, 9.0, -2.0, 9.0, 3.0, 9.0], [1, 3, 1, 2]);
    let target = t(&[0.0; 6], [1, 3, 1, 2]);
    let visible = t(&[1.0, 0.0], [1, 1, 1, 2]);
    close(scalar(texture_l1(pred.clone(), target.clone(), visible)), 6.0 / 3.0);
    // Both visible: (6 + 27) / 6.
    close(scalar(texture_l1(pred.clone(), target.clone(), t(&[1.0, 1.0], [1, 1, 1, 2]))), 33.0 / 6.0);
    // Nothing visible: 0, not NaN.
    close(scalar(texture_l1(pred, target, t(&[0.0, 0.0], [1, 1, 1, 2]))), 0.0);
}

#[test]
fn kl_term_by_hand() {
    // μ = (0, 1), σ² = (1, 4): ½(σ² + μ² − 1 − ln σ²) = 0 and ½(4 − ln 4) = 1.30685; mean 0.653426.
    let code = LatentCode { mu: t(&[0.0, 1.0], [1, 2, 1, 1]), logvar: t(&[0.0, 4.0f32.ln()], [1, 2, 1, 1]) };
    close(scalar(kl_divergence(&code)), 0.5 * (4.0 - 4.0f32.ln()) / 2.0);
}

#[test]
fn weighted_total_follows_eq_1_and_2() {
    let w = LossConfig { lambda_geometry: 0.5, lambda_laplacian: 50.0, lambda_texture: 5.0, lambda_kl: 1.0 };
    let pred = t(&[1.0, 1.0, 1.0, 4.0, 1.0, 1.0, 1.0, 1.0, 1.0], [1, 3, 3]);
    let target = t(&[1.0; 9], [1, 3, 3]);
    // geometry: 9 / 9 = 1; Laplacian: 3; texture: 2; KL: 0.653426.
    let tex = t(&[1.0, 9.0, -2.0, 9.0, 3.0, 9.0], [1, 3, 1, 2]);
    let tex_target = t(&[0.0; 6], [1, 3, 1, 2]);
    let vis = t(&[1.0, 0.0], [1, 1, 1, 2]);
    let code = LatentCode { mu: t(&[0.0, 1.0], [1, 2, 1, 1]), logvar: t(&[0.0, 4.0f32.ln()], [1, 2, 1, 1]) };
    let body =
        layer_loss(&w, &path(), pred.clone(), target.clone(), tex.clone(), tex_target.clone(), vis.clone(), None);
    close(scalar(body.geometry.clone()), 1.0);
    close(scalar(body.laplacian.clone()), 3.0);
    close(scalar(body.texture.clone()), 2.0);
    assert!(body.kl.is_none());
    close(scalar(body.total), 0.5 * 1.0 + 50.0 * 3.0 + 5.0 * 2.0);
    let clothing = layer_loss(&w, &path(), pred, target, tex, tex_target, vis, Some(&code));
    let kl = 0.5 * (4.0 - 4.0f32.ln()) / 2.0;
    close(scalar(clothing.kl.unwrap()), kl);
    close(scalar(clothing.total), 0.5 + 150.0 + 10.0 + kl);
}
