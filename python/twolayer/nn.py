"""The project's PyTorch port of the building blocks of twolayer's networks (Rust, models/src/blocks).

Each class mirrors one Rust module and keeps its field names, so that the parameter names of a
`model.safetensors` (Burn's module paths) are this port's `state_dict` keys. Shapes are read from
the weights file (`shapes`: name → shape), the few non-tensor constants (strides, groups, sizes,
output units) from the network config recorded in its metadata.

Conventions of the Rust code that the port keeps:
- Weight normalisation `W = g · V / ‖V‖_F`: one Frobenius norm per group of output channels, one
  gain per output channel; an untied bias `[C_out, H, W]` (1-D: `[C_out, L]`) added after a
  bias-free convolution with padding `(k − 1) / 2`.
- LeakyReLU slope 0.2 after every hidden convolution.
- Resizes are half-pixel (`align_corners=False`): bilinear up, area average down by an integer
  factor (models/src/ops/resize.rs).
"""

import math

import torch
import torch.nn as nn
import torch.nn.functional as F

LRELU_SLOPE = 0.2


def lrelu(x):
    return F.leaky_relu(x, LRELU_SLOPE)


def bilinear(x, size):
    """Half-pixel bilinear resize of `[B, C, H, W]` to `[B, C, size, size]`."""
    if x.shape[-2] == size and x.shape[-1] == size:
        return x
    return F.interpolate(x, size=(size, size), mode="bilinear", align_corners=False)


def area(x, size):
    """Area average to `size` (`H` a multiple of it)."""
    h = x.shape[-2]
    if h == size:
        return x
    if h % size:
        raise ValueError(f"area resize: {h} is not a multiple of {size}")
    return F.avg_pool2d(x, h // size)


def resize(x, size):
    """Area average when shrinking by an integer factor, bilinear otherwise."""
    h = x.shape[-2]
    return area(x, size) if size < h and h % size == 0 else bilinear(x, size)


def log2(n):
    k = int(round(math.log2(n)))
    if 1 << k != n:
        raise ValueError(f"{n} is not a power of two")
    return k


def count(shapes, prefix):
    """How many entries a Rust `Vec` field has: `prefix.0…`, `prefix.1…`, …"""
    n = 0
    while any(k.startswith(f"{prefix}.{n}.") for k in shapes):
        n += 1
    return n


def _param(shapes, name):
    if name not in shapes:
        raise KeyError(f"the weights have no tensor {name}")
    return nn.Parameter(torch.zeros(shapes[name]))


class _WnConv(nn.Module):
    """Shared by the 1-D and 2-D weight-normalised convolutions."""

    def __init__(self, shapes, prefix, stride=1, groups=1):
        super().__init__()
        self.v = _param(shapes, f"{prefix}.v")
        self.g = _param(shapes, f"{prefix}.g")
        self.bias = _param(shapes, f"{prefix}.bias")
        self.stride, self.groups = stride, groups
        self.padding = (self.v.shape[-1] - 1) // 2

    def weight(self):
        v = self.v
        norm = v.reshape(self.groups, -1).square().sum(1).sqrt()
        scale = self.g.reshape(self.groups, -1) / norm[:, None]
        return v * scale.reshape(-1, *([1] * (v.dim() - 1)))


class WnConv2d(_WnConv):
    """models/src/blocks/wn_conv2d.rs."""

    def forward(self, x):
        y = F.conv2d(x, self.weight(), None, self.stride, self.padding, 1, self.groups)
        return y + self.bias


class WnConv1d(_WnConv):
    """models/src/blocks/wn_conv1d.rs."""

    def forward(self, x):
        y = F.conv1d(x, self.weight(), None, self.stride, self.padding, 1, self.groups)
        return y + self.bias


class ConvBlock(nn.Module):
    """Same-size residual block: `lrelu(conv_b(lrelu(conv_a(x)))) + skip(x)`."""

    def __init__(self, shapes, prefix, groups=1):
        super().__init__()
        self.conv_a = WnConv2d(shapes, f"{prefix}.conv_a", 1, groups)
        self.conv_b = WnConv2d(shapes, f"{prefix}.conv_b", 1, groups)
        self.skip = WnConv2d(shapes, f"{prefix}.skip", 1, groups)

    def forward(self, x):
        return lrelu(self.conv_b(lrelu(self.conv_a(x)))) + self.skip(x)


class ConvUpBlock(nn.Module):
    """Bilinear ×2, then a ConvBlock."""

    def __init__(self, shapes, prefix, groups=1):
        super().__init__()
        self.block = ConvBlock(shapes, f"{prefix}.block", groups)

    def forward(self, x):
        return self.block(bilinear(x, 2 * x.shape[-1]))


class ConvDownBlock(nn.Module):
    """`conv_a` at the input size, `conv_b` and the 1×1 `skip` with stride 2."""

    conv = WnConv2d

    def __init__(self, shapes, prefix):
        super().__init__()
        self.conv_a = self.conv(shapes, f"{prefix}.conv_a", 1)
        self.conv_b = self.conv(shapes, f"{prefix}.conv_b", 2)
        self.skip = self.conv(shapes, f"{prefix}.skip", 2)

    def forward(self, x):
        return lrelu(self.conv_b(lrelu(self.conv_a(x)))) + self.skip(x)


class ConvDownBlock1d(ConvDownBlock):
    """ConvDownBlock with Conv1d along time (the temporal CNN's)."""

    conv = WnConv1d


class MaskedConditioning(nn.Module):
    """A vector `[B, P]` tiled over the grid, masked per parameter (`mask: [P, G, G]`), 1×1 ConvBlock."""

    def __init__(self, shapes, prefix):
        super().__init__()
        self.register_buffer("mask", torch.zeros(shapes[f"{prefix}.mask"]))
        self.block = ConvBlock(shapes, f"{prefix}.block")

    def forward(self, v):
        return self.block(v[:, :, None, None] * self.mask[None])


class ViewConditioning(nn.Module):
    """Ray directions resized to `size`, a 1×1 conv and LeakyReLU."""

    def __init__(self, shapes, prefix, size, groups=1):
        super().__init__()
        self.fc = WnConv2d(shapes, f"{prefix}.fc", 1, groups)
        self.size = size

    def forward(self, rays):
        return lrelu(self.fc(resize(rays, self.size)))
