//! The networks of seed Fig. 2–4: encoder, decoders, VAEs, shadow U-Net, temporal CNN, the avatar, and
//! the single-layer baseline.

pub mod avatar;
pub mod body_decoder;
pub mod body_network;
pub mod clothing_decoder;
pub mod clothing_vae;
pub mod decoder_trunk;
pub mod encoder;
pub mod latent;
pub mod shadow;
pub mod single_layer;
pub mod tcn;
pub mod two_layer;
