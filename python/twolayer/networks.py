"""The project's PyTorch port of twolayer's networks (Rust, models/src/networks): the decoder trunk,
the body and clothing decoders (grouped or separate), the encoder of the clothing VAE, the shadow
U-Net, the temporal CNN, and the two avatars that hold them.

Each network is built from `shapes` (the weights' tensor shapes by name) and `config`, the network
config the weights file records (`twolayer.network`, the Rust `*Config` as JSON); its `state_dict`
keys are the file's names. Outputs are what the Rust modules return: geometry UV maps in mm
(unposed, mean subtracted), textures in the dataset's z-scored units before de-normalisation and
0–255 after it, shadows in (0, 1).
"""

import torch
import torch.nn as nn

from .nn import (
    ConvBlock,
    ConvDownBlock,
    ConvDownBlock1d,
    ConvUpBlock,
    MaskedConditioning,
    ViewConditioning,
    WnConv2d,
    area,
    bilinear,
    count,
    log2,
    lrelu,
)


def _interleave(a, b, groups):
    """`[a₀, b₀, a₁, b₁, …]` along channels, group by group."""
    if groups == 1:
        return torch.cat([a, b], 1)
    pairs = zip(a.chunk(groups, 1), b.chunk(groups, 1))
    return torch.cat([t for pair in pairs for t in pair], 1)


class DecoderTrunk(nn.Module):
    """models/src/networks/decoder_trunk.rs: up-sampling to the geometry's UV size, the texture
    branch on to the texture size, and the view-dependent residual branch."""

    def __init__(self, shapes, prefix, config, groups=1):
        super().__init__()
        ups = lambda name: nn.ModuleList(
            ConvUpBlock(shapes, f"{prefix}.{name}.{k}", groups) for k in range(count(shapes, f"{prefix}.{name}"))
        )
        self.ups = ups("ups")
        self.geometry_head = WnConv2d(shapes, f"{prefix}.geometry_head", 1, groups)
        self.texture_ups = ups("texture_ups")
        self.texture_head = WnConv2d(shapes, f"{prefix}.texture_head", 1, groups)
        self.view = ViewConditioning(shapes, f"{prefix}.view", config["view_size"], groups)
        self.view_input = ConvBlock(shapes, f"{prefix}.view_input", groups)
        self.view_ups = ups("view_ups")
        self.residual_head = WnConv2d(shapes, f"{prefix}.residual_head", 1, groups)
        self.view_level = log2(config["view_size"] // config["grid_size"])
        self.groups = groups
        self.geometry_unit_mm = config["geometry_unit_mm"]
        self.texture_unit = config["texture_unit"]
        self.residual_scale = config["residual_scale"]

    def forward(self, x, rays):
        h = x
        at_view = h if self.view_level == 0 else None
        for k, up in enumerate(self.ups):
            h = up(h)
            if k + 1 == self.view_level:
                at_view = h
        geometry = self.geometry_head(h) * self.geometry_unit_mm
        for up in self.texture_ups:
            h = up(h)
        texture = self.texture_head(h) * self.texture_unit
        r = self.view_input(_interleave(at_view, self.view(rays), self.groups))
        for up in self.view_ups:
            r = up(r)
        residual = self.residual_head(r) * (self.residual_scale * self.texture_unit)
        return {"geometry": geometry, "texture": texture, "residual": residual}


class BodyConditioning(nn.Module):
    """Pose and face through masked 1×1 blocks, the latent (if any) up-sampled to the grid."""

    def __init__(self, shapes, prefix, config):
        super().__init__()
        self.pose = MaskedConditioning(shapes, f"{prefix}.pose")
        self.face = MaskedConditioning(shapes, f"{prefix}.face")
        self.input = ConvBlock(shapes, f"{prefix}.input")
        self.latent_channels = config["latent_channels"]
        self.grid = config["trunk"]["grid_size"]

    def forward(self, pose, face, latent=None):
        parts = [self.pose(pose), self.face(face)]
        if (latent is not None) != (self.latent_channels > 0):
            raise ValueError(f"body decoder: latent given: {latent is not None}, latent channels: {self.latent_channels}")
        if latent is not None:
            parts.append(bilinear(latent, self.grid))
        return self.input(torch.cat(parts, 1))


class ClothingConditioning(nn.Module):
    """The clothing latent up-sampled to the grid and a 3×3 ConvBlock."""

    def __init__(self, shapes, prefix, config):
        super().__init__()
        self.input = ConvBlock(shapes, f"{prefix}.input")
        self.grid = config["trunk"]["grid_size"]

    def forward(self, latent):
        return self.input(bilinear(latent, self.grid))


class TwoLayerDecoder(nn.Module):
    """Both decoders; the trunks grouped (`groups = 2`, body first) or separate."""

    def __init__(self, shapes, prefix, config):
        super().__init__()
        self.body = BodyConditioning(shapes, f"{prefix}.body", config["body"])
        self.clothing = ClothingConditioning(shapes, f"{prefix}.clothing", config["clothing"])
        n = count(shapes, f"{prefix}.trunks")
        trunk = config["body"]["trunk"]
        if n == 1:
            self.trunks = nn.ModuleList([DecoderTrunk(shapes, f"{prefix}.trunks.0", trunk, groups=2)])
        else:
            configs = [trunk, config["clothing"]["trunk"]]
            self.trunks = nn.ModuleList(DecoderTrunk(shapes, f"{prefix}.trunks.{k}", configs[k]) for k in range(2))

    def forward(self, pose, face, body_latent, clothing_latent, body_rays, clothing_rays):
        xb = self.body(pose, face, body_latent)
        xc = self.clothing(clothing_latent)
        if len(self.trunks) == 1:
            out = self.trunks[0](torch.cat([xb, xc], 1), torch.cat([body_rays, clothing_rays], 1))
            halves = {k: v.chunk(2, 1) for k, v in out.items()}
            return {k: v[0] for k, v in halves.items()}, {k: v[1] for k, v in halves.items()}
        return self.trunks[0](xb, body_rays), self.trunks[1](xc, clothing_rays)


class Encoder(nn.Module):
    """models/src/networks/encoder.rs: geometry and mean-view texture → (μ, log σ²)."""

    def __init__(self, shapes, prefix, config):
        super().__init__()
        n = count(shapes, f"{prefix}.blocks")
        self.blocks = nn.ModuleList(ConvDownBlock(shapes, f"{prefix}.blocks.{k}") for k in range(n))
        self.mu = WnConv2d(shapes, f"{prefix}.mu")
        self.logvar = WnConv2d(shapes, f"{prefix}.logvar")
        self.geometry_unit_mm = config["geometry_unit_mm"]
        self.texture_unit = config["texture_unit"]

    def forward(self, geometry, texture):
        texture = area(texture, geometry.shape[-1])
        h = torch.cat([geometry / self.geometry_unit_mm, texture / self.texture_unit], 1)
        for b in self.blocks:
            h = b(h)
        return self.mu(h), self.logvar(h)


class ShadowUNet(nn.Module):
    """models/src/networks/shadow.rs: AO map → shadow in (0, 1) at the texture size."""

    def __init__(self, shapes, prefix, config):
        super().__init__()
        self.down = nn.ModuleList(WnConv2d(shapes, f"{prefix}.down.{i}") for i in range(count(shapes, f"{prefix}.down")))
        self.up = nn.ModuleList(WnConv2d(shapes, f"{prefix}.up.{i}") for i in range(count(shapes, f"{prefix}.up")))
        self.head = WnConv2d(shapes, f"{prefix}.head")
        self.texture_size = config["texture_size"]

    def forward(self, ao):
        skips, h = [], ao
        for i, conv in enumerate(self.down):
            if i > 0:
                h = area(h, h.shape[-1] // 2)
            h = lrelu(conv(h))
            skips.append(h)
        for i in reversed(range(len(self.up))):
            s = skips[i].shape[-1]
            h = lrelu(self.up[i](torch.cat([bilinear(h, s), skips[i]], 1)))
        return bilinear(torch.sigmoid(self.head(h) + 1.0), self.texture_size)


class TextureNormalisation(nn.Module):
    """The dataset's per-channel texture statistics (0–255): `x · std + mean`."""

    def __init__(self):
        super().__init__()
        self.register_buffer("mean", torch.zeros(3))
        self.register_buffer("std", torch.ones(3))

    def denormalise(self, x):
        return x * self.std[None, :, None, None] + self.mean[None, :, None, None]

    def normalise(self, x):
        return (x - self.mean[None, :, None, None]) / self.std[None, :, None, None]


def _finish(decoded, shadow, normalisation):
    """A layer's maps and its final texture `denorm(texture + residual) × shadow`."""
    final = normalisation.denormalise(decoded["texture"] + decoded["residual"]) * shadow
    return dict(decoded, shadow=shadow, final_texture=final)


class TwoLayerAvatar(nn.Module):
    """models/src/networks/avatar.rs: encoders, the two decoders, one shadow U-Net per layer."""

    def __init__(self, shapes, config):
        super().__init__()
        self.body_encoder = Encoder(shapes, "body_encoder", config["body_encoder"]) if config["body_encoder"] else None
        self.clothing_encoder = Encoder(shapes, "clothing_encoder", config["clothing_encoder"])
        self.decoder = TwoLayerDecoder(shapes, "decoder", config["decoder"])
        self.body_shadow = ShadowUNet(shapes, "body_shadow", config["body_shadow"])
        self.clothing_shadow = ShadowUNet(shapes, "clothing_shadow", config["clothing_shadow"])
        self.body_texture = TextureNormalisation()
        self.clothing_texture = TextureNormalisation()

    def encode(self, geometry, texture, layer="clothing"):
        """(μ, log σ²) of a layer's geometry (mm) and mean-view texture (z-scored)."""
        encoder = self.clothing_encoder if layer == "clothing" else self.body_encoder
        if encoder is None:
            raise ValueError(f"this avatar has no {layer} encoder")
        return encoder(geometry, texture)

    def decode(self, pose, face, body_latent, clothing_latent, rays, ao):
        """Both layers from their latents (`body_latent` None when the body has none); `rays` and
        `ao` are (body, clothing) pairs. Returns {"body": maps, "clothing": maps}."""
        body, clothing = self.decoder(pose, face, body_latent, clothing_latent, rays[0], rays[1])
        return {
            "body": _finish(body, self.body_shadow(ao[0]), self.body_texture),
            "clothing": _finish(clothing, self.clothing_shadow(ao[1]), self.clothing_texture),
        }

    def forward(self, pose, face, geometry, texture, rays, ao):
        """Encoder-driven decoding at z = μ; `geometry`, `texture`, `rays`, `ao` (body, clothing)."""
        body_z = self.encode(geometry[0], texture[0], "body")[0] if self.body_encoder is not None else None
        clothing_z = self.encode(geometry[1], texture[1])[0]
        return self.decode(pose, face, body_z, clothing_z, rays, ao)


class BodyDecoder(nn.Module):
    def __init__(self, shapes, prefix, config):
        super().__init__()
        self.conditioning = BodyConditioning(shapes, f"{prefix}.conditioning", config)
        self.trunk = DecoderTrunk(shapes, f"{prefix}.trunk", config["trunk"])

    def forward(self, pose, face, latent, rays):
        return self.trunk(self.conditioning(pose, face, latent), rays)


class BodyNetwork(nn.Module):
    def __init__(self, shapes, prefix, config):
        super().__init__()
        self.encoder = Encoder(shapes, f"{prefix}.encoder", config["encoder"]) if config["encoder"] else None
        self.decoder = BodyDecoder(shapes, f"{prefix}.decoder", config["decoder"])


class SingleLayerAvatar(nn.Module):
    """models/src/networks/single_layer.rs: the baseline, one mesh and one pose-conditioned VAE."""

    def __init__(self, shapes, config):
        super().__init__()
        self.network = BodyNetwork(shapes, "network", config["network"])
        self.shadow = ShadowUNet(shapes, "shadow", config["shadow"])
        self.texture = TextureNormalisation()

    def encode(self, geometry, texture):
        return self.network.encoder(geometry, texture)

    def decode(self, pose, face, latent, rays, ao):
        decoded = self.network.decoder(pose, face, latent, rays)
        return _finish(decoded, self.shadow(ao), self.texture)

    def forward(self, pose, face, geometry, texture, rays, ao):
        return self.decode(pose, face, self.encode(geometry, texture)[0], rays, ao)


class TemporalCnn(nn.Module):
    """models/src/networks/tcn.rs: a window of poses `[B, L, P]` (oldest first) → the clothing latent."""

    def __init__(self, shapes, config):
        super().__init__()
        n = count(shapes, "blocks")
        self.blocks = nn.ModuleList(ConvDownBlock1d(shapes, f"blocks.{k}") for k in range(n))
        self.length = 1 << n
        self.latent_channels = config["latent_channels"]
        self.latent_size = config["latent_size"]

    def forward(self, poses):
        b, l, p = poses.shape
        if not 1 <= l <= self.length:
            raise ValueError(f"temporal CNN: window of {l} frames, accepts 1..={self.length}")
        x = poses.transpose(1, 2)
        if l < self.length:
            x = torch.cat([x[:, :, :1].expand(b, p, self.length - l), x], 2)
        for block in self.blocks:
            x = block(x)
        return x.reshape(b, self.latent_channels, self.latent_size, self.latent_size)


KINDS = {"two-layer": TwoLayerAvatar, "single-layer": SingleLayerAvatar, "temporal-cnn": TemporalCnn}
