"""A twolayer training run (`twolayer train --out RUN`): its config, metrics, checkpoints, dataset
and trained networks."""

import csv
import json
import math
from pathlib import Path

from .dataset import Dataset
from .weights import load

WEIGHTS = "model.safetensors"


class Run:
    def __init__(self, path):
        self.path = Path(path)
        cfg = self.path / "config.json"
        try:
            self.config = json.loads(cfg.read_text())
        except (OSError, ValueError) as e:
            raise ValueError(f"{cfg}: not a twolayer run config ({e})") from e

    def metrics(self):
        """metrics.csv as a list of dicts of floats (NaN where a column has no value that row)."""
        with open(self.path / "metrics.csv", newline="") as f:
            return [{k: float(v) if v not in ("", "NaN", "nan") else math.nan for k, v in row.items()} for row in csv.DictReader(f)]

    def checkpoints(self):
        """The complete checkpoints as (iteration, folder), oldest first."""
        root = self.path / "checkpoints"
        found = []
        for d in sorted(root.iterdir()) if root.is_dir() else []:
            if d.is_dir() and d.name.isdigit() and (d / "state.json").is_file():
                found.append((int(d.name), d))
        return found

    def dataset(self):
        return Dataset((self.path / "dataset.txt").read_text().strip())

    def avatar(self, checkpoint=None, device="cpu"):
        """The avatar of a checkpoint folder (default: the last) as a PyTorch module."""
        if checkpoint is None:
            found = self.checkpoints()
            if not found:
                raise ValueError(f"{self.path}: no complete checkpoint")
            checkpoint = found[-1][1]
        path = Path(checkpoint) / WEIGHTS
        if not path.is_file():
            raise ValueError(f"{path} is missing: run `twolayer export-weights --run {self.path}` (a run from before weights were exported)")
        return load(path, device)

    def temporal_cnn(self, window, device="cpu"):
        """The temporal CNN trained for a window of `window` frames (`RUN/tcn/LNN`)."""
        path = self.path / "tcn" / f"L{window:02d}" / WEIGHTS
        if not path.is_file():
            raise ValueError(f"{path} is missing: train it with `twolayer train-tcn --run {self.path} --window {window}`, or export it with `twolayer export-weights`")
        return load(path, device)
