"""A twolayer UV dataset (`twolayer dataset` writes it): `manifest.json`, `constants.safetensors`
and one `frames/NNNNNN.safetensors` per frame, read as numpy arrays under the manifest's names.
Units: millimetres for geometry, 0–255 for textures (stored as uint8), as in the Rust crates."""

import json
from pathlib import Path

import numpy as np
from safetensors.numpy import load_file

LAYERS = ("body", "clothing")


class Dataset:
    def __init__(self, root):
        self.root = Path(root)
        path = self.root / "manifest.json"
        try:
            self.manifest = json.loads(path.read_text())
        except (OSError, ValueError) as e:
            raise ValueError(f"{path}: not a twolayer dataset manifest ({e})") from e
        if self.manifest.get("format") != "twolayer-uv-dataset":
            raise ValueError(f"{path}: format {self.manifest.get('format')!r}, expected 'twolayer-uv-dataset'")
        self.frames = list(self.manifest["frames"])
        self.cameras = list(self.manifest["cameras"])

    def __len__(self):
        return len(self.frames)

    def constants(self):
        """Per-layer means (`body.mean`, `[V, 3]` mm) and UV masks."""
        return load_file(str(self.root / "constants.safetensors"))

    def frame(self, frame):
        """The frame's arrays by name (`pose`, `face`, `body.geometry`, `clothing.texture`, …)."""
        if frame not in self.frames:
            raise KeyError(f"{self.root}: no frame {frame} (frames {self.frames[0]}…{self.frames[-1]})")
        return load_file(str(self.root / "frames" / f"{frame:06d}.safetensors"))

    def texture_statistics(self, layer):
        info = self.manifest["layers"][layer]
        return np.asarray(info["texture_mean"], np.float32), np.maximum(np.asarray(info["texture_std"], np.float32), 1e-3)

    def sample(self, frame, camera=0):
        """The networks' inputs for one frame seen from camera index `camera`, as the Rust batcher
        builds them (train/src/run/batcher.rs): a dict of float32 arrays with a batch axis of 1 —
        `pose`, `face`, and per layer `geometry` (mm, unposed, mean subtracted), `texture` (the
        mean-view texture z-scored with the manifest's statistics), `rays` (the camera's view
        directions), `ao`."""
        t = self.frame(frame)
        out = {"pose": t["pose"][None].astype(np.float32), "face": t["face"][None].astype(np.float32)}
        for layer in LAYERS:
            mean, std = self.texture_statistics(layer)
            texture = (t[f"{layer}.texture_mean"].astype(np.float32) - mean[:, None, None]) / std[:, None, None]
            out[f"{layer}.geometry"] = t[f"{layer}.geometry"][None].astype(np.float32)
            out[f"{layer}.texture"] = texture[None]
            out[f"{layer}.rays"] = t[f"{layer}.view_dir"][camera][None].astype(np.float32)
            out[f"{layer}.ao"] = t[f"{layer}.ao"][None].astype(np.float32)
        return out
