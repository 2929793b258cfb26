//! The single-layer baseline's training step (Bagautdinov et al. 2021, the paper's comparison):
//! [`SingleLayerAvatar`] on a single-layer dataset (`twolayer dataset --single-layer`: the
//! registration's tracked clothed surface, body topology), trained by the same loop, sample
//! order, AdamW and checkpoints as the two-layer avatar (`twolayer train --config
//! configs/single-layer.toml`). The loss is Eq. (2)'s form on the one layer, geometry compared
//! unposed (mm).

use crate::fit::optimise::StepLoss;
use crate::run::batcher::AvatarBatch;
use crate::run::context::AvatarContext;
use burn::tensor::Tensor;
use models::loss::LossConfig;
use models::single_layer::SingleLayerAvatar;

/// The baseline's metrics columns.
pub const COLUMNS: [&str; 8] =
    ["iteration", "total", "geometry", "laplacian", "texture", "kl", "validation", "seconds"];

/// One training step's loss: encode, sample `z` with ε = `noise`, decode, Eq. (2)'s terms.
pub fn step(
    model: &SingleLayerAvatar,
    batch: &AvatarBatch,
    ctx: &AvatarContext,
    weights: &LossConfig,
    noise: Tensor<4>,
) -> StepLoss {
    let out =
        model.forward(batch.pose.clone(), batch.face.clone(), AvatarContext::layer_input(batch.body()), Some(noise));
    let loss = model.loss(&out, &ctx.geometry[0], None, &ctx.targets(batch)[0], weights);
    let scalar = |x: &Tensor<1>| x.clone().into_scalar::<f32>() as f64;
    let terms = vec![
        ("geometry", scalar(&loss.geometry)),
        ("laplacian", scalar(&loss.laplacian)),
        ("texture", scalar(&loss.texture)),
        ("kl", loss.kl.as_ref().map_or(0.0, scalar)),
    ];
    StepLoss { total: loss.total, terms }
}
