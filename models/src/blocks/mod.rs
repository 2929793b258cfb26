//! The building blocks: weight-normalised convolutions, the conv blocks, conditioning, init.

pub mod conditioning;
pub mod conv_block;
pub mod conv_down_block;
pub mod conv_down_block1d;
pub mod conv_up_block;
pub mod init;
pub mod wn_conv1d;
pub mod wn_conv2d;
pub mod wn_conv_transpose2d;
