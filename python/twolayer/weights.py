"""Reading `model.safetensors` (train/src/run/weights.rs writes it; docs/weights.md lists its names)."""

import json

import torch
from safetensors import safe_open
from safetensors.torch import load_file

from .networks import KINDS

SUPPORTED_VERSIONS = ("1",)


def read_metadata(path):
    """The file's metadata: `twolayer.kind`, `twolayer.network` (parsed), `twolayer.weights_version`."""
    with safe_open(str(path), framework="pt") as f:
        meta = dict(f.metadata() or {})
    for key in ("twolayer.kind", "twolayer.network", "twolayer.weights_version"):
        if key not in meta:
            raise ValueError(f"{path}: not a twolayer weights file (no {key} in its metadata)")
    if meta["twolayer.weights_version"] not in SUPPORTED_VERSIONS:
        raise ValueError(f"{path}: weights version {meta['twolayer.weights_version']}, this package reads {SUPPORTED_VERSIONS}")
    if meta["twolayer.kind"] not in KINDS:
        raise ValueError(f"{path}: unknown network kind {meta['twolayer.kind']!r} (known: {', '.join(KINDS)})")
    meta["twolayer.network"] = json.loads(meta["twolayer.network"])
    return meta


def load(path, device="cpu"):
    """The network of a `model.safetensors` as a PyTorch module in eval mode, weights loaded."""
    meta = read_metadata(path)
    tensors = load_file(str(path), device=str(device))
    shapes = {k: tuple(v.shape) for k, v in tensors.items()}
    module = KINDS[meta["twolayer.kind"]](shapes, meta["twolayer.network"])
    missing, unexpected = module.load_state_dict(tensors, strict=False)
    if missing or unexpected:
        raise ValueError(f"{path}: weights do not fit the network: missing {missing[:5]}, unexpected {unexpected[:5]}")
    return module.to(device).eval()
