"""The PyTorch port against the Rust networks, on the same inputs.

    python -m twolayer.parity weights WEIGHTS IO [--tolerance 1e-4]
    python -m twolayer.parity run RUN DECODED --frame F [--camera C] [--tolerance 1e-4]

`weights`: decodes the inputs of `IO` (`in.*`; train/tests/python_parity.rs writes it beside the
weights) with the network of `WEIGHTS` and compares with the Rust outputs in `IO` (`out.*`).
`run`: builds frame F's inputs from the run's dataset (`Dataset.sample`), decodes them with the
run's last checkpoint and compares inputs and outputs with `DECODED` (`twolayer decode`).
Prints one JSON object, each tensor's relative difference `max|torch − rust| / max|rust|`, and
exits 1 when one exceeds the tolerance.
"""

import argparse
import json
import sys

import torch
from safetensors.torch import load_file

from . import layer_inputs, to_torch
from .run import Run
from .weights import load, read_metadata


def _layer(io, prefix):
    return [io[f"in.{prefix}{k}"] for k in ("geometry", "texture", "rays", "ao")]


def decode(kind, module, io):
    """The outputs by the names the Rust side wrote them under."""
    out = {}
    if kind == "two-layer":
        (gb, tb, rb, ab), (gc, tc, rc, ac) = _layer(io, "body."), _layer(io, "clothing.")
        mu, logvar = module.encode(gc, tc)
        out["out.clothing.mu"], out["out.clothing.logvar"] = mu, logvar
        maps = module(io["in.pose"], io["in.face"], (gb, gc), (tb, tc), (rb, rc), (ab, ac))
        for layer, m in maps.items():
            out.update({f"out.{layer}.{k}": v for k, v in m.items()})
    elif kind == "single-layer":
        g, t, r, a = _layer(io, "")
        out["out.mu"], out["out.logvar"] = module.encode(g, t)
        out.update({f"out.{k}": v for k, v in module(io["in.pose"], io["in.face"], g, t, r, a).items()})
    else:
        out["out.latent"] = module(io["in.poses"])
    return out


def differences(got, io):
    """Relative differences of `got` against the same names in `io`; raises on a name or shape mismatch."""
    wanted = sorted(k for k in io if k.startswith("out."))
    if sorted(got) != wanted:
        raise ValueError(f"outputs differ: torch {sorted(got)}, rust {wanted}")
    return {k: relative(k, got[k], io[k]) for k in wanted}


def relative(name, torch_, rust):
    """`max|torch − rust| / max|rust|`."""
    if tuple(rust.shape) != tuple(torch_.shape):
        raise ValueError(f"{name}: torch {tuple(torch_.shape)}, rust {tuple(rust.shape)}")
    return (torch_ - rust).abs().max().item() / max(rust.abs().max().item(), 1e-12)


def run_decode(run, frame, camera, io):
    """The inputs (`in.*`) and maps (`out.*`) of frame `frame`, camera `camera`, decoded in PyTorch."""
    run = Run(run)
    x = to_torch(run.dataset().sample(frame, camera))
    got = {f"in.{k}": v.reshape(io[f"in.{k}"].shape) if f"in.{k}" in io else v for k, v in x.items()}  # pose, face: [1, P, 1, 1] there
    maps = run.avatar()(x["pose"], x["face"], *layer_inputs(x))
    for layer, m in maps.items():
        got.update({f"out.{layer}.{k}": v for k, v in m.items()})
    return got


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="mode", required=True)
    w = sub.add_parser("weights", help="a weights file and an io file of inputs and Rust outputs")
    w.add_argument("weights")
    w.add_argument("io")
    r = sub.add_parser("run", help="a run and the file `twolayer decode` wrote for one of its frames")
    r.add_argument("run")
    r.add_argument("io")
    r.add_argument("--frame", type=int, required=True)
    r.add_argument("--camera", type=int, default=0)
    for q in (w, r):
        q.add_argument("--tolerance", type=float, default=1e-4)
    a = p.parse_args(argv)
    torch.set_grad_enabled(False)
    io = load_file(a.io)
    try:
        if a.mode == "weights":
            got = decode(read_metadata(a.weights)["twolayer.kind"], load(a.weights), io)
            diffs = differences(got, io)
        else:
            got = run_decode(a.run, a.frame, a.camera, io)
            diffs = differences({k: v for k, v in got.items() if k.startswith("out.")}, io)
            diffs.update({k: relative(k, got[k], v) for k, v in io.items() if k.startswith("in.")})
    except ValueError as e:
        print(json.dumps({"error": str(e)}))
        return 1
    print(json.dumps(diffs))
    return 0 if all(d <= a.tolerance for d in diffs.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
