//! The decoder trunk shared by the body and clothing decoders (seed Fig. 3: "the view-independent
//! part which outputs the mean-view texture as well as geometry UV map, and the view-dependent
//! part which outputs the per-view residual texture").
//!
//! * View-independent part: from the conditioning features `[B, c₀, G, G]`, ConvUpBlocks double
//!   the resolution up to the UV size `S` (`channels[k]` at `G·2^k`); two 3×3 heads (gain 1) give
//!   the geometry UV map (unposed, mean subtracted, × `geometry_unit_mm`, so the network works in
//!   units of `geometry_unit_mm` and its outputs are millimetres) and the view-independent texture
//!   (× `texture_unit`).
//! * View-dependent part: at `view_size` the trunk's features are concatenated with the view
//!   conditioning (ray directions → 64 channels, [`ViewConditioning`]); a ConvBlock and
//!   ConvUpBlocks (`view_channels`) reach `S`; a 3×3 head gives the residual texture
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

#[derive(Config, Debug, PartialEq)]
pub struct DecoderTrunkConfig {
    /// Conditioning grid size `G`.
    pub grid_size: usize,
    /// Output UV size `S` (geometry and textures).
    pub uv_size: usize,
    /// Widths per level: `channels[0]` at `G` (the conditioning features), `channels[k]` at
    /// `G · 2^k`; `log2(S / G) + 1` entries.
    pub channels: Vec<usize>,
    /// Resolution where the view conditioning enters (`G ≤ view_size ≤ S`).
    pub view_size: usize,
    /// View feature channels (64 in the seed).
    #[config(default = 64)]
    pub view_features: usize,
    /// View branch widths from `view_size` to `S`: `log2(S / view_size) + 1` entries.
    pub view_channels: Vec<usize>,
    pub geometry_unit_mm: f64,
    pub texture_unit: f64,
    pub residual_scale: f64,
    #[config(default = 1)]
    pub groups: usize,
    #[config(default = 0)]
    pub seed: u64,
}

/// A decoder's three UV maps (`groups = 1`: 3 channels each; grouped: `3 · groups`).
#[derive(Clone, Debug)]
pub struct DecoderOutput {
    /// Unposed, mean-subtracted geometry, mm: `[B, 3, S, S]`.
    pub geometry: Tensor<4>,
    /// View-independent (mean-view) texture: `[B, 3, S, S]`.
    pub texture: Tensor<4>,
    /// Per-view residual texture: `[B, 3, S, S]`.
    pub residual: Tensor<4>,
}

#[derive(Module, Debug)]
pub struct DecoderTrunk {
    pub ups: Vec<ConvUpBlock>,
    pub geometry_head: WnConv2d,
    pub texture_head: WnConv2d,
    pub view: ViewConditioning,
    pub view_input: ConvBlock,
    pub view_ups: Vec<ConvUpBlock>,
    pub residual_head: WnConv2d,
    /// Trunk level (index into `ups` outputs, 0 = the input) where the view enters.
    pub view_level: usize,
    pub groups: usize,
    pub geometry_unit_mm: f64,
    pub texture_unit: f64,
    pub residual_scale: f64,
}

/// `log2(n)` for a power of two.
pub(crate) fn log2(n: usize) -> usize {
    n.trailing_zeros() as usize
}

struct Parts {
    ups: Vec<ConvUpBlockConfig>,
    geometry_head: WnConv2dConfig,
    texture_head: WnConv2dConfig,
    view: ViewConditioningConfig,
    view_input: ConvBlockConfig,
    view_ups: Vec<ConvUpBlockConfig>,
    residual_head: WnConv2dConfig,
    view_level: usize,
}

impl DecoderTrunkConfig {
    fn parts(&self) -> Parts {
        let (gs, s, v, g) = (self.grid_size, self.uv_size, self.view_size, self.groups);
        assert!(s % gs == 0 && (s / gs).is_power_of_two(), "DecoderTrunk: uv_size {s} is not grid_size {gs} · 2^k");
        assert!(
            v % gs == 0 && (v / gs).is_power_of_two() && v <= s,
            "DecoderTrunk: view_size {v} not in grid·2^k ≤ {s}"
        );
        let levels = log2(s / gs);
        assert_eq!(self.channels.len(), levels + 1, "DecoderTrunk: channels needs log2({s}/{gs}) + 1 entries");
        let view_level = log2(v / gs);
        assert_eq!(
            self.view_channels.len(),
            log2(s / v) + 1,
            "DecoderTrunk: view_channels needs log2({s}/{v}) + 1 entries"
        );
        let seed = |i| derive_seed(self.seed, i);
        let c = &self.channels;
        let ups = (1..=levels)
            .map(|k| ConvUpBlockConfig::new(c[k - 1] * g, c[k] * g, gs << k).with_groups(g).with_seed(seed(k as u64)))
            .collect();
        let last = *c.last().unwrap();
        let head = |ci: usize, i: u64| {
            WnConv2dConfig::new([ci * g, 3 * g], 3, s).with_groups(g).with_gain(LINEAR_GAIN).with_seed(seed(i))
        };
        let vc = &self.view_channels;
        let view_ups = (1..vc.len())
            .map(|k| {
                ConvUpBlockConfig::new(vc[k - 1] * g, vc[k] * g, v << k).with_groups(g).with_seed(seed(200 + k as u64))
            })
            .collect();
        Parts {
            ups,
            geometry_head: head(last, 100),
            texture_head: head(last, 101),
            view: ViewConditioningConfig::new(v).with_features(self.view_features).with_groups(g).with_seed(seed(102)),
            view_input: ConvBlockConfig::new((c[view_level] + self.view_features) * g, vc[0] * g, v)
                .with_groups(g)
                .with_seed(seed(103)),
            view_ups,
            residual_head: head(*vc.last().unwrap(), 104),
            view_level,
        }
    }

    pub fn num_params(&self) -> usize {
        let p = self.parts();
        p.ups.iter().map(|u| u.num_params()).sum::<usize>()
            + p.geometry_head.num_params()
            + p.texture_head.num_params()
            + p.view.num_params()
            + p.view_input.num_params()
            + p.view_ups.iter().map(|u| u.num_params()).sum::<usize>()
            + p.residual_head.num_params()
    }

    pub fn init(&self, device: &Device) -> DecoderTrunk {
        let p = self.parts();
        DecoderTrunk {
            ups: p.ups.iter().map(|u| u.init(device)).collect(),
            geometry_head: p.geometry_head.init(device),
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

/// Concatenates `a` and `b` group by group: `[a₀, b₀, a₁, b₁, …]` along channels.
fn interleave(a: Tensor<4>, b: Tensor<4>, groups: usize) -> Tensor<4> {
    if groups == 1 {
        return Tensor::cat(vec![a, b], 1);
    }
    let (pa, pb) = (a.chunk(groups, 1), b.chunk(groups, 1));
    Tensor::cat(pa.into_iter().zip(pb).flat_map(|(x, y)| [x, y]).collect(), 1)
}

impl DecoderTrunk {
    /// `x: [B, c₀·groups, G, G]` conditioning features, `rays: [B, 3·groups, S, S]` view ray map.
    pub fn forward(&self, x: Tensor<4>, rays: Tensor<4>) -> DecoderOutput {
        let mut h = x;
        let mut at_view = (self.view_level == 0).then(|| h.clone());
        for (k, up) in self.ups.iter().enumerate() {
            h = up.forward(h);
            if k + 1 == self.view_level {
                at_view = Some(h.clone());
            }
        }
        let geometry = self.geometry_head.forward(h.clone()) * self.geometry_unit_mm;
        let texture = self.texture_head.forward(h) * self.texture_unit;
        let view = self.view.forward(rays);
        let mut r =
            self.view_input.forward(interleave(at_view.expect("view level within the trunk"), view, self.groups));
        for up in &self.view_ups {
            r = up.forward(r);
        }
        let residual = self.residual_head.forward(r) * (self.residual_scale * self.texture_unit);
        DecoderOutput { geometry, texture, residual }
    }

    /// Separate trunks of one architecture as one grouped trunk (their weights copied).
    pub fn concat(parts: &[&DecoderTrunk]) -> Result<DecoderTrunk, GroupError> {
        let f = parts[0];
        for t in parts {
            let same = t.ups.len() == f.ups.len()
                && t.view_ups.len() == f.view_ups.len()
                && t.view_level == f.view_level
                && t.geometry_unit_mm == f.geometry_unit_mm
                && t.texture_unit == f.texture_unit
                && t.residual_scale == f.residual_scale
                && t.ups.iter().zip(&f.ups).all(|(a, b)| a.block.conv_b.v.dims() == b.block.conv_b.v.dims())
                && t.view_ups.iter().zip(&f.view_ups).all(|(a, b)| a.block.conv_b.v.dims() == b.block.conv_b.v.dims())
                && t.view_input.conv_b.v.dims() == f.view_input.conv_b.v.dims()
                && t.geometry_head.v.dims() == f.geometry_head.v.dims()
                && t.residual_head.size() == f.residual_head.size();
            if !same {
                return Err(GroupError("the decoder trunks differ in architecture or output scales".into()));
            }
        }
        let ups = (0..f.ups.len())
            .map(|k| ConvUpBlock::concat(&parts.iter().map(|t| &t.ups[k]).collect::<Vec<_>>()))
            .collect();
        let view_ups = (0..f.view_ups.len())
            .map(|k| ConvUpBlock::concat(&parts.iter().map(|t| &t.view_ups[k]).collect::<Vec<_>>()))
            .collect();
        let conv =
            |pick: fn(&DecoderTrunk) -> &WnConv2d| WnConv2d::concat(&parts.iter().map(|t| pick(t)).collect::<Vec<_>>());
        Ok(DecoderTrunk {
            ups,
            geometry_head: conv(|t| &t.geometry_head),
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
        let mut ups: Vec<Vec<ConvUpBlock>> = (0..n).map(|_| Vec::new()).collect();
        for u in &self.ups {
            for (i, p) in u.split(n).into_iter().enumerate() {
                ups[i].push(p);
            }
        }
        let mut view_ups: Vec<Vec<ConvUpBlock>> = (0..n).map(|_| Vec::new()).collect();
        for u in &self.view_ups {
            for (i, p) in u.split(n).into_iter().enumerate() {
                view_ups[i].push(p);
            }
        }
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
