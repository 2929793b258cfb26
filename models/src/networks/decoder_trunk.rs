//! The decoder trunk shared by the body and clothing decoders (seed Fig. 3: "the view-independent
//! part which outputs the mean-view texture as well as geometry UV map, and the view-dependent
//! part which outputs the per-view residual texture").
//!
//! * View-independent part: from the conditioning features `[B, c₀, G, G]`, ConvUpBlocks double
//!   the resolution up to the geometry's UV size `S` (`channels[k]` at `G·2^k`); a 3×3 head
//!   (gain 1) gives the geometry UV map (unposed, mean subtracted, × `geometry_unit_mm`, so the
//!   network works in units of `geometry_unit_mm` and its outputs are millimetres). The texture
//!   branch goes on from `S` to the texture size `T ≥ S` (`texture_channels[k]` at `S·2^(k+1)`,
//!   none when `T = S`), where a 3×3 head gives the view-independent texture (× `texture_unit`):
//!   geometry is smooth at 64–128², a photo's detail needs 256² or more (the lineage decodes
//!   geometry at 256² and textures at 1024²).
//! * View-dependent part: at `view_size` the trunk's features are concatenated with the view
//!   conditioning (ray directions → 64 channels, [`ViewConditioning`]); a ConvBlock and
//!   ConvUpBlocks (`view_channels`) reach `T`; a 3×3 head gives the residual texture
//!   (× `residual_scale · texture_unit`, the lineage's small ×0.1 start for the view residual).
//!
//! `groups` runs several trunks side by side in group convolution (seed §2.1): every channel
//! count is multiplied by `groups`, inputs and outputs are concatenated along channels in group
//! order. [`DecoderTrunk::concat`] builds the grouped trunk from separate ones.

use crate::conditioning::{ViewConditioning, ViewConditioningConfig};
use crate::conv_block::{ConvBlock, ConvBlockConfig};
use crate::conv_up_block::{ConvUpBlock, ConvUpBlockConfig};
use crate::error::GroupError;
use crate::init::LINEAR_GAIN;
use crate::rng::derive_seed;
use crate::wn_conv2d::{WnConv2d, WnConv2dConfig};
use burn::config::Config;
use burn::module::Module;
use burn::tensor::{Device, Tensor};

/// Configuration of a [`DecoderTrunk`].
#[derive(Config, Debug, PartialEq)]
pub struct DecoderTrunkConfig {
    /// Conditioning grid size `G`.
    pub grid_size: usize,
    /// Geometry UV size `S` (and the textures' when `texture_size` is unset).
    pub uv_size: usize,
    /// Texture size `T` (`S · 2^k`, `k ≥ 0`); `None`: `S`.
    #[config(default = "None")]
    pub texture_size: Option<usize>,
    /// Texture branch widths from `2S` to `T`: `log2(T / S)` entries.
    #[config(default = "Vec::new()")]
    pub texture_channels: Vec<usize>,
    /// Widths per level: `channels[0]` at `G` (the conditioning features), `channels[k]` at
    /// `G · 2^k`; `log2(S / G) + 1` entries.
    pub channels: Vec<usize>,
    /// Resolution where the view conditioning enters (`G ≤ view_size ≤ S`).
    pub view_size: usize,
    /// View feature channels (64 in the seed).
    #[config(default = 64)]
    pub view_features: usize,
    /// View branch widths from `view_size` to `T`: `log2(T / view_size) + 1` entries.
    pub view_channels: Vec<usize>,
    /// Multiplier of the geometry head, mm (the network's geometry unit).
    pub geometry_unit_mm: f64,
    /// Multiplier of the texture and residual heads (the network's texture unit).
    pub texture_unit: f64,
    /// Extra multiplier of the residual head (the lineage's 0.1).
    pub residual_scale: f64,
    /// Trunks run side by side in group convolution (seed §2.1).
    #[config(default = 1)]
    pub groups: usize,
    /// Seed of the Glorot initialisation; each part derives its own from it.
    #[config(default = 0)]
    pub seed: u64,
}

/// A decoder's three UV maps (`groups = 1`: 3 channels each; grouped: `3 · groups`).
#[derive(Clone, Debug)]
pub struct DecoderOutput {
    /// Unposed, mean-subtracted geometry, mm: `[B, 3, S, S]`.
    pub geometry: Tensor<4>,
    /// View-independent (mean-view) texture: `[B, 3, T, T]`.
    pub texture: Tensor<4>,
    /// Per-view residual texture: `[B, 3, T, T]`.
    pub residual: Tensor<4>,
}

/// The decoder trunk: view-independent geometry and texture, view-dependent residual texture.
#[derive(Module, Debug)]
pub struct DecoderTrunk {
    /// ConvUpBlocks from `G` to the geometry size `S`.
    pub ups: Vec<ConvUpBlock>,
    /// 3×3 head (gain 1) giving the geometry UV map at `S`.
    pub geometry_head: WnConv2d,
    /// The texture branch from `S` to `T` (empty when `T = S`).
    pub texture_ups: Vec<ConvUpBlock>,
    /// 3×3 head (gain 1) giving the view-independent texture at `T`.
    pub texture_head: WnConv2d,
    /// The view conditioning (ray directions → view features at `view_size`).
    pub view: ViewConditioning,
    /// ConvBlock at `view_size` on the trunk's features concatenated with the view features.
    pub view_input: ConvBlock,
    /// ConvUpBlocks of the view branch from `view_size` to `T`.
    pub view_ups: Vec<ConvUpBlock>,
    /// 3×3 head (gain 1) giving the residual texture at `T`.
    pub residual_head: WnConv2d,
    /// Trunk level (index into `ups` outputs, 0 = the input) where the view enters.
    pub view_level: usize,
    /// Trunks side by side in group convolution.
    pub groups: usize,
    /// Multiplier of the geometry head, mm.
    pub geometry_unit_mm: f64,
    /// Multiplier of the texture and residual heads.
    pub texture_unit: f64,
    /// Extra multiplier of the residual head.
    pub residual_scale: f64,
}

/// `log2(n)` for a power of two.
pub(crate) fn log2(n: usize) -> usize {
    n.trailing_zeros() as usize
}

struct Parts {
    ups: Vec<ConvUpBlockConfig>,
    geometry_head: WnConv2dConfig,
    texture_ups: Vec<ConvUpBlockConfig>,
    texture_head: WnConv2dConfig,
    view: ViewConditioningConfig,
    view_input: ConvBlockConfig,
    view_ups: Vec<ConvUpBlockConfig>,
    residual_head: WnConv2dConfig,
    view_level: usize,
}

impl DecoderTrunkConfig {
    /// The texture size `T`.
    pub fn texture_size(&self) -> usize {
        self.texture_size.unwrap_or(self.uv_size)
    }

    fn parts(&self) -> Parts {
        let (gs, s, v, g) = (self.grid_size, self.uv_size, self.view_size, self.groups);
        let t = self.texture_size();
        assert!(s % gs == 0 && (s / gs).is_power_of_two(), "DecoderTrunk: uv_size {s} is not grid_size {gs} · 2^k");
        assert!(
            t.is_multiple_of(s) && (t / s).is_power_of_two(),
            "DecoderTrunk: texture_size {t} is not uv_size {s} · 2^k"
        );
        assert_eq!(
            self.texture_channels.len(),
            log2(t / s),
            "DecoderTrunk: texture_channels needs log2({t}/{s}) entries"
        );
        assert!(
            v % gs == 0 && (v / gs).is_power_of_two() && v <= s,
            "DecoderTrunk: view_size {v} not in grid·2^k ≤ {s}"
        );
        let levels = log2(s / gs);
        assert_eq!(self.channels.len(), levels + 1, "DecoderTrunk: channels needs log2({s}/{gs}) + 1 entries");
        let view_level = log2(v / gs);
        assert_eq!(
            self.view_channels.len(),
            log2(t / v) + 1,
            "DecoderTrunk: view_channels needs log2({t}/{v}) + 1 entries"
        );
        let seed = |i| derive_seed(self.seed, i);
        let c = &self.channels;
        let ups = (1..=levels)
            .map(|k| ConvUpBlockConfig::new(c[k - 1] * g, c[k] * g, gs << k).with_groups(g).with_seed(seed(k as u64)))
            .collect();
        let last = *c.last().unwrap();
        let head = |ci: usize, size: usize, i: u64| {
            WnConv2dConfig::new([ci * g, 3 * g], 3, size).with_groups(g).with_gain(LINEAR_GAIN).with_seed(seed(i))
        };
        let tc = &self.texture_channels;
        let texture_ups = (0..tc.len())
            .map(|k| {
                let ci = if k == 0 { last } else { tc[k - 1] };
                ConvUpBlockConfig::new(ci * g, tc[k] * g, s << (k + 1)).with_groups(g).with_seed(seed(300 + k as u64))
            })
            .collect();
        let vc = &self.view_channels;
        let view_ups = (1..vc.len())
            .map(|k| {
                ConvUpBlockConfig::new(vc[k - 1] * g, vc[k] * g, v << k).with_groups(g).with_seed(seed(200 + k as u64))
            })
            .collect();
        Parts {
            ups,
            geometry_head: head(last, s, 100),
            texture_ups,
            texture_head: head(tc.last().copied().unwrap_or(last), t, 101),
            view: ViewConditioningConfig::new(v).with_features(self.view_features).with_groups(g).with_seed(seed(102)),
            view_input: ConvBlockConfig::new((c[view_level] + self.view_features) * g, vc[0] * g, v)
                .with_groups(g)
                .with_seed(seed(103)),
            view_ups,
            residual_head: head(*vc.last().unwrap(), t, 104),
            view_level,
        }
    }

    /// Trainable parameters of the trunk.
    pub fn num_params(&self) -> usize {
        let p = self.parts();
        p.ups.iter().map(|u| u.num_params()).sum::<usize>()
            + p.geometry_head.num_params()
            + p.texture_ups.iter().map(|u| u.num_params()).sum::<usize>()
            + p.texture_head.num_params()
            + p.view.num_params()
            + p.view_input.num_params()
            + p.view_ups.iter().map(|u| u.num_params()).sum::<usize>()
            + p.residual_head.num_params()
    }

    /// A freshly initialised trunk.
    pub fn init(&self, device: &Device) -> DecoderTrunk {
        let p = self.parts();
        DecoderTrunk {
            ups: p.ups.iter().map(|u| u.init(device)).collect(),
            geometry_head: p.geometry_head.init(device),
            texture_ups: p.texture_ups.iter().map(|u| u.init(device)).collect(),
            texture_head: p.texture_head.init(device),
            view: p.view.init(device),
            view_input: p.view_input.init(device),
            view_ups: p.view_ups.iter().map(|u| u.init(device)).collect(),
            residual_head: p.residual_head.init(device),
            view_level: p.view_level,
            groups: self.groups,
            geometry_unit_mm: self.geometry_unit_mm,
            texture_unit: self.texture_unit,
            residual_scale: self.residual_scale,
        }
    }
}

/// The view-independent part's outputs ([`DecoderTrunk::view_independent`]): what a decoder
/// computes once per frame however many views it is seen from.
#[derive(Clone, Debug)]
pub struct TrunkFeatures {
    /// The trunk's features where the view conditioning enters, `[B, c·groups, view_size²]`.
    pub at_view: Tensor<4>,
    /// Geometry (mm) and view-independent texture, as in [`DecoderOutput`].
    pub geometry: Tensor<4>,
    /// View-independent (mean-view) texture, as in [`DecoderOutput`].
    pub texture: Tensor<4>,
}

impl TrunkFeatures {
    /// Each sample repeated `n` times along the batch (a frame seen from `n` views).
    pub fn repeat(&self, n: usize) -> TrunkFeatures {
        let rep = |t: &Tensor<4>| {
            let [b, c, h, w] = t.dims();
            assert_eq!(b, 1, "TrunkFeatures::repeat: a batch of one frame");
            t.clone().expand([n, c, h, w])
        };
        TrunkFeatures { at_view: rep(&self.at_view), geometry: rep(&self.geometry), texture: rep(&self.texture) }
    }
}

/// Concatenates `a` and `b` group by group: `[a₀, b₀, a₁, b₁, …]` along channels.
fn interleave(a: Tensor<4>, b: Tensor<4>, groups: usize) -> Tensor<4> {
    if groups == 1 {
        return Tensor::cat(vec![a, b], 1);
    }
    let (pa, pb) = (a.chunk(groups, 1), b.chunk(groups, 1));
    Tensor::cat(pa.into_iter().zip(pb).flat_map(|(x, y)| [x, y]).collect(), 1)
}

impl DecoderTrunk {
    /// `x: [B, c₀·groups, G, G]` conditioning features, `rays: [B, 3·groups, R, R]` view ray map
    /// (any `R`: resized to `view_size`).
    pub fn forward(&self, x: Tensor<4>, rays: Tensor<4>) -> DecoderOutput {
        let f = self.view_independent(x);
        let residual = self.residual(f.at_view, rays);
        DecoderOutput { geometry: f.geometry, texture: f.texture, residual }
    }

    /// The view-independent part (seed Fig. 3): geometry, mean-view texture, and the features
    /// the view-dependent part starts from.
    pub fn view_independent(&self, x: Tensor<4>) -> TrunkFeatures {
        let mut h = x;
        let mut at_view = (self.view_level == 0).then(|| h.clone());
        for (k, up) in self.ups.iter().enumerate() {
            h = up.forward(h);
            if k + 1 == self.view_level {
                at_view = Some(h.clone());
            }
        }
        let geometry = self.geometry_head.forward(h.clone()) * self.geometry_unit_mm;
        for up in &self.texture_ups {
            h = up.forward(h);
        }
        let texture = self.texture_head.forward(h) * self.texture_unit;
        TrunkFeatures { at_view: at_view.expect("view level within the trunk"), geometry, texture }
    }

    /// The view-dependent part: the residual texture from the features at the view level and
    /// the view rays `[B, 3·groups, R, R]`.
    pub fn residual(&self, at_view: Tensor<4>, rays: Tensor<4>) -> Tensor<4> {
        let view = self.view.forward(rays);
        let mut r = self.view_input.forward(interleave(at_view, view, self.groups));
        for up in &self.view_ups {
            r = up.forward(r);
        }
        self.residual_head.forward(r) * (self.residual_scale * self.texture_unit)
    }

    /// Separate trunks of one architecture as one grouped trunk (their weights copied).
    pub fn concat(parts: &[&DecoderTrunk]) -> Result<DecoderTrunk, GroupError> {
        let f = parts[0];
        for t in parts {
            let same = t.ups.len() == f.ups.len()
                && t.texture_ups.len() == f.texture_ups.len()
                && t.view_ups.len() == f.view_ups.len()
                && t.view_level == f.view_level
                && t.geometry_unit_mm == f.geometry_unit_mm
                && t.texture_unit == f.texture_unit
                && t.residual_scale == f.residual_scale
                && t.ups.iter().zip(&f.ups).all(|(a, b)| a.block.conv_b.v.dims() == b.block.conv_b.v.dims())
                && t.texture_ups
                    .iter()
                    .zip(&f.texture_ups)
                    .all(|(a, b)| a.block.conv_b.v.dims() == b.block.conv_b.v.dims())
                && t.view_ups.iter().zip(&f.view_ups).all(|(a, b)| a.block.conv_b.v.dims() == b.block.conv_b.v.dims())
                && t.view_input.conv_b.v.dims() == f.view_input.conv_b.v.dims()
                && t.geometry_head.v.dims() == f.geometry_head.v.dims()
                && t.residual_head.size() == f.residual_head.size();
            if !same {
                return Err(GroupError("the decoder trunks differ in architecture or output scales".into()));
            }
        }
        let stack = |pick: fn(&DecoderTrunk) -> &Vec<ConvUpBlock>| -> Vec<ConvUpBlock> {
            (0..pick(f).len())
                .map(|k| ConvUpBlock::concat(&parts.iter().map(|t| &pick(t)[k]).collect::<Vec<_>>()))
                .collect()
        };
        let (ups, texture_ups, view_ups) = (stack(|t| &t.ups), stack(|t| &t.texture_ups), stack(|t| &t.view_ups));
        let conv =
            |pick: fn(&DecoderTrunk) -> &WnConv2d| WnConv2d::concat(&parts.iter().map(|t| pick(t)).collect::<Vec<_>>());
        Ok(DecoderTrunk {
            ups,
            geometry_head: conv(|t| &t.geometry_head),
            texture_ups,
            texture_head: conv(|t| &t.texture_head),
            view: ViewConditioning::concat(&parts.iter().map(|t| &t.view).collect::<Vec<_>>()),
            view_input: ConvBlock::concat(&parts.iter().map(|t| &t.view_input).collect::<Vec<_>>()),
            view_ups,
            residual_head: conv(|t| &t.residual_head),
            view_level: f.view_level,
            groups: parts.iter().map(|t| t.groups).sum(),
            geometry_unit_mm: f.geometry_unit_mm,
            texture_unit: f.texture_unit,
            residual_scale: f.residual_scale,
        })
    }

    /// Inverse of [`concat`](Self::concat).
    pub fn split(&self, n: usize) -> Vec<DecoderTrunk> {
        let unstack = |blocks: &[ConvUpBlock]| {
            let mut out: Vec<Vec<ConvUpBlock>> = (0..n).map(|_| Vec::new()).collect();
            for u in blocks {
                for (i, p) in u.split(n).into_iter().enumerate() {
                    out[i].push(p);
                }
            }
            out
        };
        let (ups, mut texture_ups, view_ups) =
            (unstack(&self.ups), unstack(&self.texture_ups).into_iter(), unstack(&self.view_ups));
        let mut gh = self.geometry_head.split(n).into_iter();
        let mut th = self.texture_head.split(n).into_iter();
        let mut rh = self.residual_head.split(n).into_iter();
        let mut vw = self.view.split(n).into_iter();
        let mut vi = self.view_input.split(n).into_iter();
        ups.into_iter()
            .zip(view_ups)
            .map(|(ups, view_ups)| DecoderTrunk {
                ups,
                geometry_head: gh.next().unwrap(),
                texture_ups: texture_ups.next().unwrap(),
                texture_head: th.next().unwrap(),
                view: vw.next().unwrap(),
                view_input: vi.next().unwrap(),
                view_ups,
                residual_head: rh.next().unwrap(),
                view_level: self.view_level,
                groups: self.groups / n,
                geometry_unit_mm: self.geometry_unit_mm,
                texture_unit: self.texture_unit,
                residual_scale: self.residual_scale,
            })
            .collect()
    }
}
