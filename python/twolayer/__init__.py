"""twolayer in Python: datasets, runs, and the avatar's networks as PyTorch modules.

    import twolayer
    run = twolayer.Run("out/demo/run")
    avatar = run.avatar()                         # the last checkpoint's model.safetensors
    x = twolayer.to_torch(run.dataset().sample(frame=120, camera=0))
    maps = avatar(x["pose"], x["face"], *twolayer.layer_inputs(x))
"""

import torch

from .dataset import Dataset
from .networks import SingleLayerAvatar, TemporalCnn, TwoLayerAvatar
from .run import Run
from .weights import load, read_metadata

__all__ = ["Dataset", "Run", "TwoLayerAvatar", "SingleLayerAvatar", "TemporalCnn", "load", "read_metadata", "to_torch", "layer_inputs"]


def to_torch(sample, device="cpu"):
    """A `Dataset.sample` as float32 torch tensors."""
    return {k: torch.from_numpy(v).to(device) for k, v in sample.items()}


def layer_inputs(x):
    """(geometry, texture, rays, ao) pairs (body, clothing) of a sample, in the order
    `TwoLayerAvatar.forward` takes them after pose and face."""
    pair = lambda k: (x[f"body.{k}"], x[f"clothing.{k}"])
    return pair("geometry"), pair("texture"), pair("rays"), pair("ao")
