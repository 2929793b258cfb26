//! The avatar in use: pose-driven animation rendered to files ([`animate`]), the streaming
//! pose → frames loop ([`stream`]), the animated two-layer glTF ([`export`]) and the networks'
//! weights for Python ([`export_weights`]).

pub mod animate;
pub mod export;
pub mod export_weights;
pub mod stream;
