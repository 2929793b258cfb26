//! The two-layer module in group convolution (seed §2.1) equals the separate body and clothing
//! decoders it was built from, and splits back into them.

mod common;

use burn::tensor::Device;
use common::{SMALL, TINY, avatar_input, config, masks, max_abs_diff, randn};
use models::decoder_trunk::DecoderOutput;
use models::rng::Rng;
use models::two_layer::TwoLayerDecoder;

fn worst(a: &DecoderOutput, b: &DecoderOutput) -> f32 {
    max_abs_diff(a.geometry.clone(), b.geometry.clone())
        .max(max_abs_diff(a.texture.clone(), b.texture.clone()))
        .max(max_abs_diff(a.residual.clone(), b.residual.clone()))
}

fn check(text: &str, use_latent: bool, device: &Device) -> (f32, f32) {
    let mut c = config(text);
    c.body.use_latent = use_latent;
    let m = masks(&c);
    let body = c.body_decoder().init(&m, device);
    let clothing = c.clothing_decoder().init(device);
    let input = avatar_input(&c, 2, 11, device);
    let mut rng = Rng::new(12);
    let z = randn([2, c.latent.channels, c.latent.size, c.latent.size], 1.0, &mut rng, device);
    let zb = use_latent.then(|| randn([2, c.latent.channels, c.latent.size, c.latent.size], 1.0, &mut rng, device));
    let sep_b = body.forward(input.pose.clone(), input.face.clone(), zb.clone(), input.body.rays.clone());
    let sep_c = clothing.forward(z.clone(), input.clothing.rays.clone());
    let grouped = TwoLayerDecoder::from_decoders(body, clothing, true).unwrap();
    assert!(grouped.is_grouped());
    assert_eq!(grouped.trunks[0].groups, 2);
    let out = grouped.forward(
        input.pose.clone(),
        input.face.clone(),
        zb.clone(),
        z.clone(),
        input.body.rays.clone(),
        input.clothing.rays.clone(),
    );
    let d = worst(&out.body, &sep_b).max(worst(&out.clothing, &sep_c));
    let scale = [&sep_b.geometry, &sep_b.texture, &sep_b.residual, &sep_c.geometry, &sep_c.texture, &sep_c.residual]
        .iter()
        .map(|t| common::values((*t).clone()).iter().fold(0.0f32, |m, x| m.max(x.abs())))
        .fold(0.0f32, f32::max);
    assert!(scale > 1e-2, "outputs too small for the comparison to mean anything: {scale}");
    // Split back: the same numbers as the originals (weights copied out exactly).
    let (b2, c2) = grouped.into_decoders();
    let back_b = b2.forward(input.pose, input.face, zb, input.body.rays);
    let back_c = c2.forward(z, input.clothing.rays);
    assert_eq!(worst(&back_b, &sep_b), 0.0, "split body decoder differs");
    assert_eq!(worst(&back_c, &sep_c), 0.0, "split clothing decoder differs");
    (d, scale)
}

#[test]
fn grouped_equals_separate() {
    let mut report = Vec::new();
    for (name, text) in [("tiny", TINY), ("small", SMALL)] {
        for use_latent in [false, true] {
            for (dname, device) in [("flex", Device::flex()), ("flex+autodiff", Device::flex().autodiff())] {
                let (d, scale) = check(text, use_latent, &device);
                report.push(format!("{name} use_latent={use_latent} {dname}: {d:.1e} (outputs up to {scale:.0})"));
                assert!(d <= 1e-5, "{name}, use_latent {use_latent}, {dname}: max |grouped − separate| = {d}");
            }
        }
    }
    println!("max |grouped − separate| over geometry, texture, residual: {}", report.join("; "));
}

#[test]
fn different_architectures_cannot_be_grouped() {
    let device = Device::flex();
    let mut c = config(TINY);
    c.grouped = false;
    c.clothing.channels = vec![16, 16];
    let m = masks(&c);
    let r =
        TwoLayerDecoder::from_decoders(c.body_decoder().init(&m, &device), c.clothing_decoder().init(&device), true);
    let e = r.expect_err("must refuse");
    assert!(e.to_string().contains("differ"), "{e}");
    // ... but run side by side as two trunks.
    let sep =
        TwoLayerDecoder::from_decoders(c.body_decoder().init(&m, &device), c.clothing_decoder().init(&device), false)
            .unwrap();
    assert_eq!(sep.trunks.len(), 2);
}
