//! The `[model]` table of `configs/*.toml`: every network's hyper-parameters, parsed from a TOML
//! string (callers read the file) and validated, with errors naming the offending key. Other
//! top-level tables (`[train]`, ...) belong to other crates and are ignored. Every key of
//! `[model]` must be present (no silent defaults) and unknown keys are errors (typos): every
//! section is serde with `deny_unknown_fields` (the TOML-facing types are plain serde, since
//! Burn's `Config` derive writes its own serde impls without that attribute).
//!
//! ```toml
//! [model]            # pose_dim, face_dim, grid_size, grouped, seed; layers (optional: "two",
//!                    # or "single" for the single-layer baseline)
//! [model.latent]     # channels, size: the spatial latent (clothing; body with use_latent)
//! [model.masks]      # weight_threshold, dilation, cell_threshold, face_joints
//! [model.body]       # uv_size, use_latent, pose_channels, face_channels, encoder_channels,
//!                    # noise_std, channels, view_size, view_features, view_channels,
//!                    # geometry_unit_mm, texture_unit, residual_scale; optional: texture_size
//!                    # (default uv_size), texture_channels (log2(texture_size / uv_size)
//!                    # entries: the texture branch's widths past the geometry) and
//!                    # encoder_head_gain (default 1)
//! [model.clothing]   # the same minus use_latent / pose_channels / face_channels (one `LayerSection`)
//! [model.shadow]     # ao_size, channels
//! [model.tcn]        # widths, kernel_size
//! [model.loss]       # lambda_geometry, lambda_laplacian, lambda_texture, lambda_kl
//! ```
//!
//! With `layers = "single"` the model is the single-layer baseline ([`SingleLayerAvatarConfig`]):
//! `[model.body]` is its one pose-conditioned VAE (`use_latent = true` is required) and
//! `[model.clothing]` is left out (an error if present).
//!
//! The structs derive Burn's `Config` (serde), so a resolved config can be saved as JSON in a
//! run directory; [`ModelConfig`]'s builder methods give each network's component config.

use crate::avatar::TwoLayerAvatarConfig;
use crate::body_decoder::BodyDecoderConfig;
use crate::body_network::BodyNetworkConfig;
use crate::clothing_decoder::ClothingDecoderConfig;
use crate::clothing_vae::ClothingVaeConfig;
use crate::decoder_trunk::DecoderTrunkConfig;
use crate::encoder::EncoderConfig;
use crate::error::ConfigError;
use crate::loss::LossConfig;
use crate::masks::MaskConfig;
use crate::rng::derive_seed;
use crate::shadow::ShadowUNetConfig;
use crate::single_layer::SingleLayerAvatarConfig;
use crate::tcn::TemporalCnnConfig;
use crate::two_layer::TwoLayerDecoderConfig;
use burn::config::Config;

/// `[model.latent]`: the spatial latent code (the clothing's; the body's too with `use_latent`).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LatentConfig {
    /// Channels `C` of the spatial latent.
    pub channels: usize,
    /// Spatial size `s` (the latent is `C × s × s`).
    pub size: usize,
}

/// One layer's encoder and decoder trunk: the keys `[model.body]` and `[model.clothing]` share.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LayerSection {
    /// The geometry map's size (and the textures' unless `texture_size` is set).
    pub uv_size: usize,
    /// The texture's size (`uv_size · 2^k`); absent: `uv_size`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub texture_size: Option<usize>,
    /// The texture branch's widths from `2 · uv_size` to `texture_size`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub texture_channels: Vec<usize>,
    /// The clothing's always; the body's only with `use_latent`.
    pub encoder_channels: Vec<usize>,
    /// Initial gain of the encoder's μ and log σ² heads (absent: 1, the lineage's output-head
    /// gain). A deep encoder (the paper's seven down blocks) grows its activations level by
    /// level, and a log σ² of 30 at initialisation samples latents of 10⁶: `paper.toml` sets 0.1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub encoder_head_gain: Option<f64>,
    /// Scale of the reparameterisation noise when the latent is sampled (1: samples the posterior
    /// the KL term measures).
    pub noise_std: f64,
    /// Decoder trunk widths: `channels[k]` at `grid_size · 2^k` up to `uv_size`;
    /// `log2(uv_size / grid_size) + 1` entries.
    pub channels: Vec<usize>,
    /// Resolution where the view conditioning enters the view-dependent branch
    /// (`grid_size ≤ view_size ≤ uv_size`).
    pub view_size: usize,
    /// Channels the ray direction map is mapped to (64 in the seed).
    pub view_features: usize,
    /// View branch widths from `view_size` to the texture size;
    /// `log2(texture_size / view_size) + 1` entries.
    pub view_channels: Vec<usize>,
    /// The network's geometry unit, mm: decoder geometry heads are multiplied by it, encoder
    /// geometry inputs divided by it.
    pub geometry_unit_mm: f64,
    /// The network's texture unit: texture and residual heads are multiplied by it, encoder
    /// texture inputs divided by it.
    pub texture_unit: f64,
    /// Extra multiplier of the residual texture head, on top of `texture_unit` (lineage: 0.1).
    pub residual_scale: f64,
}

/// `[model.body]`: the layer's keys (one table in the file) and the body's conditioning.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BodySection {
    /// The body decoder also takes a latent from a body encoder (Eq. (1) has none; the
    /// single-layer baseline requires it).
    pub use_latent: bool,
    /// Channels per texel of the masked pose conditioning.
    pub pose_channels: usize,
    /// Channels per texel of the masked face-keypoint conditioning.
    pub face_channels: usize,
    /// The keys the body shares with the clothing layer (in the same table).
    #[serde(flatten)]
    pub layer: LayerSection,
}

/// The keys of `[model.body]` that are the body's alone.
const BODY_KEYS: [&str; 3] = ["use_latent", "pose_channels", "face_channels"];

/// `[model.shadow]`: the shadow U-Nets (one per layer).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShadowSection {
    /// Size `A` of the ambient-occlusion UV map the U-Net takes (power of two).
    pub ao_size: usize,
    /// U-Net widths per level, level `i` at `ao_size / 2^i` (one level per entry).
    pub channels: Vec<usize>,
}

/// `[model.tcn]`: the temporal CNN (seed §2.2.2).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TcnSection {
    /// Output widths of its Conv1d ConvDownBlocks; the last equals the latent's
    /// `channels × size²`, and `n` widths take windows of up to `2^n` frames.
    pub widths: Vec<usize>,
    /// Kernel size along time (odd).
    pub kernel_size: usize,
}

/// What the model is: the two-layer avatar, or the single-layer baseline.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ModelLayers {
    /// The two-layer avatar: body and clothing, each with its own mesh and networks.
    #[default]
    Two,
    /// The single-layer baseline: one mesh, one pose-conditioned VAE.
    Single,
}

/// The `[model]` table: every network's hyper-parameters ([`ModelConfig::from_toml_str`]).
#[derive(Config, Debug, PartialEq)]
pub struct ModelConfig {
    /// Two layers, or the single-layer baseline (its one layer is `body`'s section).
    #[config(default = "ModelLayers::Two")]
    pub layers: ModelLayers,
    /// Pose vector length (3 × non-root joints: 90 for the 31-joint rig; 94 in the paper).
    pub pose_dim: usize,
    /// Face keypoint vector length.
    pub face_dim: usize,
    /// Conditioning grid `G` (32 in the seed).
    pub grid_size: usize,
    /// Body and clothing decoder trunks in group convolution (seed §2.1).
    pub grouped: bool,
    /// Seed of the initialisation; each component derives its own from it.
    pub seed: u64,
    /// The spatial latent (`[model.latent]`).
    pub latent: LatentConfig,
    /// The per-parameter UV masks of the body's conditioning (`[model.masks]`).
    pub masks: MaskConfig,
    /// The body layer (`[model.body]`).
    pub body: BodySection,
    /// The clothing layer (`[model.clothing]`; with `layers = "single"`, the body's layer keys).
    pub clothing: LayerSection,
    /// The shadow U-Nets (`[model.shadow]`).
    pub shadow: ShadowSection,
    /// The temporal CNN (`[model.tcn]`).
    pub tcn: TcnSection,
    /// The loss weights of Eq. (1) and (2) (`[model.loss]`).
    pub loss: LossConfig,
}

/// Which layer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Layer {
    /// The body (inner) layer.
    Body,
    /// The clothing (outer) layer.
    Clothing,
}

fn pow2(n: usize) -> bool {
    n.is_power_of_two()
}

fn log2(n: usize) -> usize {
    n.trailing_zeros() as usize
}

impl ModelConfig {
    /// Parses the `[model]` table of a TOML document (other tables are ignored) and validates it.
    pub fn from_toml_str(text: &str) -> Result<ModelConfig, ConfigError> {
        let doc: toml::Table = text.parse().map_err(|e: toml::de::Error| ConfigError::Parse(e.to_string()))?;
        let model = doc.get("model").ok_or_else(|| ConfigError::invalid("model", "missing table [model]"))?;
        let model = model.as_table().ok_or_else(|| ConfigError::invalid("model", "is not a table"))?;
        let config = Self::from_table(model)?;
        config.validate()?;
        Ok(config)
    }

    fn from_table(model: &toml::Table) -> Result<ModelConfig, ConfigError> {
        fn table<'a>(t: &'a toml::Table, name: &str) -> Result<&'a toml::Table, ConfigError> {
            let key = format!("model.{name}");
            let v = t.get(name).ok_or_else(|| ConfigError::invalid(&key, "missing table"))?;
            v.as_table().ok_or_else(|| ConfigError::invalid(&key, "is not a table"))
        }
        /// A section from its table; errors name `key.field`.
        fn parse<T: serde::de::DeserializeOwned>(table: &toml::Table, key: &str) -> Result<T, ConfigError> {
            // Re-read from text so that a type error carries the span of the offending value.
            let text = toml::to_string(table).map_err(|e| ConfigError::Parse(e.to_string()))?;
            toml::from_str(&text).map_err(|e: toml::de::Error| {
                let message = e.message().to_string();
                let field = e
                    .span()
                    .filter(|s| s.start < text.len())
                    .and_then(|s| text[..s.start].rsplit('\n').next().and_then(|line| line.split('=').next()))
                    .map(|k| k.trim().to_string())
                    .filter(|k| !k.is_empty())
                    .or_else(|| message.split('`').nth(1).map(String::from));
                match field {
                    Some(f) => ConfigError::invalid(format!("{key}.{f}"), message),
                    None => ConfigError::invalid(key, message),
                }
            })
        }
        fn section<T: serde::de::DeserializeOwned>(t: &toml::Table, name: &str) -> Result<T, ConfigError> {
            parse(table(t, name)?, &format!("model.{name}"))
        }
        fn scalar<T: serde::de::DeserializeOwned>(t: &toml::Table, key: &str, name: &str) -> Result<T, ConfigError> {
            let key = format!("{key}.{name}");
            let v = t.get(name).ok_or_else(|| ConfigError::invalid(&key, "missing key"))?;
            v.clone().try_into().map_err(|e: toml::de::Error| ConfigError::invalid(&key, e.message().to_string()))
        }
        // `[model.body]`: its own keys, and the rest as the layer's section.
        let body = table(model, "body")?;
        let mut body_layer = body.clone();
        BODY_KEYS.iter().for_each(|k| drop(body_layer.remove(*k)));
        let layers: ModelLayers = match model.get("layers") {
            None => ModelLayers::Two,
            Some(_) => scalar(model, "model", "layers")?,
        };
        let clothing = match (layers, model.contains_key("clothing")) {
            (ModelLayers::Two, _) => section(model, "clothing")?,
            (ModelLayers::Single, true) => {
                return Err(ConfigError::invalid("model.clothing", "a single-layer model has no clothing layer"));
            }
            // The one layer's section stands in, so that every layer method reads a section.
            (ModelLayers::Single, false) => parse(&body_layer, "model.body")?,
        };
        let config = ModelConfig {
            layers,
            pose_dim: scalar(model, "model", "pose_dim")?,
            face_dim: scalar(model, "model", "face_dim")?,
            grid_size: scalar(model, "model", "grid_size")?,
            grouped: scalar(model, "model", "grouped")?,
            seed: scalar(model, "model", "seed")?,
            latent: section(model, "latent")?,
            masks: section(model, "masks")?,
            body: BodySection {
                use_latent: scalar(body, "model.body", "use_latent")?,
                pose_channels: scalar(body, "model.body", "pose_channels")?,
                face_channels: scalar(body, "model.body", "face_channels")?,
                layer: parse(&body_layer, "model.body")?,
            },
            clothing,
            shadow: section(model, "shadow")?,
            tcn: section(model, "tcn")?,
            loss: section(model, "loss")?,
        };
        // Every section denies unknown fields; the body's own keys are read one by one and the rest
        // as its layer section; what is left is the top level's.
        const TOP: [&str; 13] = [
            "layers",
            "pose_dim",
            "face_dim",
            "grid_size",
            "grouped",
            "seed",
            "latent",
            "masks",
            "body",
            "clothing",
            "shadow",
            "tcn",
            "loss",
        ];
        if let Some(k) = model.keys().find(|k| !TOP.contains(&k.as_str())) {
            return Err(ConfigError::invalid(format!("model.{k}"), "unknown key"));
        }
        Ok(config)
    }

    /// A layer's name and section.
    fn layer(&self, layer: Layer) -> (&'static str, &LayerSection) {
        match layer {
            Layer::Body => ("body", &self.body.layer),
            Layer::Clothing => ("clothing", &self.clothing),
        }
    }

    /// Checks every value; the error names the first offending key.
    ///
    /// One check per key, in the file's order (~155 lines), so the first bad key is the one named.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |key: &str, msg: String| Err(ConfigError::invalid(format!("model.{key}"), msg));
        let positive = |key: &str, x: usize| if x == 0 { bad(key, "must be positive".into()) } else { Ok(()) };
        let positive_f = |key: &str, x: f64| {
            if !(x.is_finite() && x > 0.0) { bad(key, format!("must be a positive number, is {x}")) } else { Ok(()) }
        };
        let widths = |key: &str, w: &[usize], n: usize, why: String| {
            if w.len() != n {
                return bad(key, format!("needs {n} entries ({why}), has {}", w.len()));
            }
            if let Some(i) = w.iter().position(|&c| c == 0) {
                return bad(key, format!("entry {i} is 0"));
            }
            Ok(())
        };
        if self.layers == ModelLayers::Single && !self.body.use_latent {
            return bad(
                "body.use_latent",
                "must be true for a single-layer model (its latent is what the temporal CNN predicts)".into(),
            );
        }
        positive("pose_dim", self.pose_dim)?;
        positive("face_dim", self.face_dim)?;
        let g = self.grid_size;
        if !pow2(g) {
            return bad("grid_size", format!("{g} is not a power of two"));
        }
        let l = &self.latent;
        positive("latent.channels", l.channels)?;
        if !pow2(l.size) {
            return bad("latent.size", format!("{} is not a power of two", l.size));
        }
        if l.size > g {
            return bad(
                "latent.size",
                format!("{} is larger than grid_size {g} (the latent is up-sampled to the grid)", l.size),
            );
        }
        let m = &self.masks;
        if !(0.0..1.0).contains(&m.weight_threshold) {
            return bad("masks.weight_threshold", format!("{} is not in [0, 1)", m.weight_threshold));
        }
        if !(0.0..=0.5).contains(&m.dilation) {
            return bad("masks.dilation", format!("{} is not a fraction of the UV square in [0, 0.5]", m.dilation));
        }
        if !(0.0..1.0).contains(&m.cell_threshold) {
            return bad("masks.cell_threshold", format!("{} is not in [0, 1)", m.cell_threshold));
        }
        if m.face_joints.is_empty() || m.face_joints.iter().any(|n| n.is_empty()) {
            return bad("masks.face_joints", "must name at least one joint".into());
        }
        positive("body.pose_channels", self.body.pose_channels)?;
        positive("body.face_channels", self.body.face_channels)?;
        for layer in [Layer::Body, Layer::Clothing] {
            let (name, s) = self.layer(layer);
            let key = |k: &str| format!("{name}.{k}");
            let uv = s.uv_size;
            if !pow2(uv) {
                return bad(&key("uv_size"), format!("{uv} is not a power of two"));
            }
            if uv < g || uv % g != 0 {
                return bad(&key("uv_size"), format!("{uv} is not a multiple of grid_size {g}"));
            }
            let encoder_used = layer == Layer::Clothing || self.body.use_latent;
            if encoder_used || !s.encoder_channels.is_empty() {
                widths(
                    &key("encoder_channels"),
                    &s.encoder_channels,
                    log2(uv / l.size),
                    format!("log2(uv_size {uv} / latent.size {})", l.size),
                )?;
            }
            if let Some(g) = s.encoder_head_gain {
                positive_f(&key("encoder_head_gain"), g)?;
            }
            if !(s.noise_std.is_finite() && s.noise_std >= 0.0) {
                return bad(&key("noise_std"), format!("must be a non-negative number, is {}", s.noise_std));
            }
            widths(&key("channels"), &s.channels, log2(uv / g) + 1, format!("log2(uv_size {uv} / grid_size {g}) + 1"))?;
            let t = s.texture_size.unwrap_or(uv);
            if !pow2(t) || t < uv {
                return bad(
                    &key("texture_size"),
                    format!(
                        "{t} is not uv_size {uv} × a power of two (the texture branch doubles from the geometry's size)"
                    ),
                );
            }
            if log2(t / uv) > 0 || !s.texture_channels.is_empty() {
                widths(
                    &key("texture_channels"),
                    &s.texture_channels,
                    log2(t / uv),
                    format!("log2(texture_size {t} / uv_size {uv})"),
                )?;
            }
            let v = s.view_size;
            if !pow2(v) || v < g || v > uv {
                return bad(
                    &key("view_size"),
                    format!("{v} is not a power of two between grid_size {g} and uv_size {uv}"),
                );
            }
            positive(&key("view_features"), s.view_features)?;
            widths(
                &key("view_channels"),
                &s.view_channels,
                log2(t / v) + 1,
                format!("log2(texture_size {t} / view_size {v}) + 1"),
            )?;
            positive_f(&key("geometry_unit_mm"), s.geometry_unit_mm)?;
            positive_f(&key("texture_unit"), s.texture_unit)?;
            positive_f(&key("residual_scale"), s.residual_scale)?;
        }
        if self.grouped {
            let (b, c) = (&self.body.layer, &self.clothing);
            let differ = [
                ("uv_size", b.uv_size != c.uv_size),
                ("texture_size", b.texture_size.unwrap_or(b.uv_size) != c.texture_size.unwrap_or(c.uv_size)),
                ("texture_channels", b.texture_channels != c.texture_channels),
                ("channels", b.channels != c.channels),
                ("view_size", b.view_size != c.view_size),
                ("view_features", b.view_features != c.view_features),
                ("view_channels", b.view_channels != c.view_channels),
                ("geometry_unit_mm", b.geometry_unit_mm != c.geometry_unit_mm),
                ("texture_unit", b.texture_unit != c.texture_unit),
                ("residual_scale", b.residual_scale != c.residual_scale),
            ];
            if let Some((k, _)) = differ.iter().find(|d| d.1) {
                return bad(
                    &format!("clothing.{k}"),
                    format!("differs from model.body.{k}; grouped = true needs equal decoder trunks"),
                );
            }
        }
        let sh = &self.shadow;
        if !pow2(sh.ao_size) {
            return bad("shadow.ao_size", format!("{} is not a power of two", sh.ao_size));
        }
        if sh.channels.is_empty() {
            return bad("shadow.channels", "is empty".into());
        }
        if let Some(i) = sh.channels.iter().position(|&c| c == 0) {
            return bad("shadow.channels", format!("entry {i} is 0"));
        }
        if sh.ao_size < 1 << (sh.channels.len() - 1) {
            return bad(
                "shadow.ao_size",
                format!("{} is too small for {} U-Net levels", sh.ao_size, sh.channels.len()),
            );
        }
        let t = &self.tcn;
        if t.widths.is_empty() {
            return bad("tcn.widths", "is empty".into());
        }
        if let Some(i) = t.widths.iter().position(|&c| c == 0) {
            return bad("tcn.widths", format!("entry {i} is 0"));
        }
        if t.widths.len() > 16 {
            return bad("tcn.widths", format!("{} blocks: the internal window 2^blocks is too long", t.widths.len()));
        }
        let latent = l.channels * l.size * l.size;
        if *t.widths.last().unwrap() != latent {
            return bad(
                "tcn.widths",
                format!(
                    "the last width {} must equal the clothing latent's size latent.channels × size² = {} × {}² = {latent}",
                    t.widths.last().unwrap(),
                    l.channels,
                    l.size
                ),
            );
        }
        if t.kernel_size.is_multiple_of(2) {
            return bad("tcn.kernel_size", format!("{} must be odd", t.kernel_size));
        }
        let w = &self.loss;
        positive_f("loss.lambda_geometry", w.lambda_geometry)?;
        positive_f("loss.lambda_laplacian", w.lambda_laplacian)?;
        positive_f("loss.lambda_texture", w.lambda_texture)?;
        positive_f("loss.lambda_kl", w.lambda_kl)?;
        Ok(())
    }

    /// Component seeds, derived from `seed`.
    fn seed_of(&self, component: u64) -> u64 {
        derive_seed(self.seed, component)
    }

    /// The layer's geometry map size.
    pub fn uv_size(&self, layer: Layer) -> usize {
        self.layer(layer).1.uv_size
    }

    /// The layer's texture size (its decoded textures, shadow and the dataset's unwrapped photos).
    pub fn texture_size(&self, layer: Layer) -> usize {
        let s = self.layer(layer).1;
        s.texture_size.unwrap_or(s.uv_size)
    }

    /// The longest pose window the temporal CNN accepts (`2^blocks`).
    pub fn max_window(&self) -> usize {
        1 << self.tcn.widths.len()
    }

    /// The layer's decoder trunk.
    pub fn trunk(&self, layer: Layer) -> DecoderTrunkConfig {
        let (_, s) = self.layer(layer);
        DecoderTrunkConfig::new(
            self.grid_size,
            s.uv_size,
            s.channels.clone(),
            s.view_size,
            s.view_channels.clone(),
            s.geometry_unit_mm,
            s.texture_unit,
            s.residual_scale,
        )
        .with_view_features(s.view_features)
        .with_texture_size(s.texture_size)
        .with_texture_channels(s.texture_channels.clone())
        .with_seed(self.seed_of(if layer == Layer::Body { 10 } else { 20 }))
    }

    /// The layer's encoder (its latent as `[model.latent]` says).
    pub fn encoder(&self, layer: Layer) -> EncoderConfig {
        let (_, s) = self.layer(layer);
        EncoderConfig::new(
            s.uv_size,
            s.encoder_channels.clone(),
            self.latent.channels,
            self.latent.size,
            s.geometry_unit_mm,
            s.texture_unit,
        )
        .with_head_gain(s.encoder_head_gain.unwrap_or(1.0))
        .with_seed(self.seed_of(if layer == Layer::Body { 11 } else { 21 }))
    }

    /// The body decoder (with a latent input iff `use_latent`).
    pub fn body_decoder(&self) -> BodyDecoderConfig {
        let b = &self.body;
        BodyDecoderConfig::new(self.pose_dim, self.face_dim, b.pose_channels, b.face_channels, self.trunk(Layer::Body))
            .with_latent_channels(if b.use_latent { self.latent.channels } else { 0 })
            .with_seed(self.seed_of(12))
    }

    /// The clothing decoder.
    pub fn clothing_decoder(&self) -> ClothingDecoderConfig {
        ClothingDecoderConfig::new(self.latent.channels, self.trunk(Layer::Clothing)).with_seed(self.seed_of(22))
    }

    /// The body network (with an encoder iff `use_latent`).
    pub fn body_network(&self) -> BodyNetworkConfig {
        BodyNetworkConfig::new(self.body_decoder())
            .with_encoder(self.body.use_latent.then(|| self.encoder(Layer::Body)))
            .with_noise_std(self.body.layer.noise_std)
    }

    /// The clothing VAE.
    pub fn clothing_vae(&self) -> ClothingVaeConfig {
        ClothingVaeConfig::new(self.encoder(Layer::Clothing), self.clothing_decoder())
            .with_noise_std(self.clothing.noise_std)
    }

    /// The layer's shadow U-Net (its output at the layer's texture size).
    pub fn shadow(&self, layer: Layer) -> ShadowUNetConfig {
        ShadowUNetConfig::new(self.shadow.ao_size, self.texture_size(layer), self.shadow.channels.clone())
            .with_seed(self.seed_of(if layer == Layer::Body { 13 } else { 23 }))
    }

    /// The temporal CNN (pose window → clothing latent).
    pub fn tcn(&self) -> TemporalCnnConfig {
        TemporalCnnConfig::new(self.pose_dim, self.tcn.widths.clone(), self.latent.channels, self.latent.size)
            .with_kernel_size(self.tcn.kernel_size)
            .with_seed(self.seed_of(30))
    }

    /// Both decoders; grouped as the config says.
    pub fn two_layer_decoder(&self) -> TwoLayerDecoderConfig {
        TwoLayerDecoderConfig::new(self.body_decoder(), self.clothing_decoder()).with_grouped(self.grouped)
    }

    /// Whether the model is the single-layer baseline (`layers = "single"`).
    pub fn is_single_layer(&self) -> bool {
        self.layers == ModelLayers::Single
    }

    /// The single-layer baseline: `[model.body]` with its encoder, and the body's shadow U-Net.
    pub fn single_layer_avatar(&self) -> SingleLayerAvatarConfig {
        SingleLayerAvatarConfig::new(self.body_network(), self.shadow(Layer::Body))
    }

    /// The two-layer avatar: its encoders, both decoders and both shadow U-Nets.
    pub fn avatar(&self) -> TwoLayerAvatarConfig {
        TwoLayerAvatarConfig::new(
            self.encoder(Layer::Clothing),
            self.two_layer_decoder(),
            self.shadow(Layer::Body),
            self.shadow(Layer::Clothing),
        )
        .with_body_encoder(self.body.use_latent.then(|| self.encoder(Layer::Body)))
        .with_body_noise_std(self.body.layer.noise_std)
        .with_clothing_noise_std(self.clothing.noise_std)
    }
}
