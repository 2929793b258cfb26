"""The two-layer training step in PyTorch, on the project's port of the networks, for timing beside
`twolayer bench-step` (train/src/fit/bench_step.rs) on the same networks.

    twolayer bench-step --config configs/quality.toml --batch 4 --export DIR
    python -m twolayer.bench DIR --threads 2 --iters 10 [--json]

DIR holds what `--export` writes: `model.safetensors` (the networks at their initialisation; the
port is built from its shapes and network config, so the parameters are the same), `geometry.
safetensors` (each layer's `from_uv` and Laplacian gather tables and mean vertices, mm) and
`bench.json` (batch, sizes, loss weights, AdamW settings). Each timed step does what the Rust step
does: a fresh random batch of the same distributions (`models::synthetic`), both layers decoded at
z = μ, Eq. (1) + Eq. (2) (vertex MSE, Laplacian MSE, masked texture L1 in normalised units, the
clothing KL), backward, and the AdamW update.
"""

import argparse
import json
import resource
import time
from pathlib import Path

import torch
from safetensors.torch import load_file

from .weights import load

LAYERS = ("body", "clothing")


class Gather(torch.nn.Module):
    """`y[b, v, c] = Σ_k w[v, k] · x[b, idx[v, k], c]` (models/src/ops/cpu_gather.rs's table)."""

    def __init__(self, index, weight):
        super().__init__()
        self.register_buffer("index", index.reshape(-1))
        self.register_buffer("weight", weight)

    def forward(self, x):
        b, _, c = x.shape
        rows, k = self.weight.shape
        picked = torch.gather(x, 1, self.index.view(1, -1, 1).expand(b, -1, c)).view(b, rows, k, c)
        return (picked * self.weight.view(1, rows, k, 1)).sum(2)


def layer_loss(w, out, uv, lap, mean, target):
    """One layer's Eq. (1) / (2) (models/src/loss.rs), the vertices unposed."""
    g = out["geometry"]
    b, c, s, _ = g.shape
    vertices = uv(g.reshape(b, c, s * s).transpose(1, 2)) + mean
    d = vertices - target["vertices"]
    geometry = d.square().mean()
    laplacian = lap(d).square().mean()
    texture = out["normalised"]
    visible = target["visible"]
    l1 = ((texture - target["texture"]).abs() * visible).sum() / (visible.sum().clamp_min(1.0) * texture.shape[1])
    total = w["lambda_geometry"] * geometry + w["lambda_laplacian"] * laplacian + w["lambda_texture"] * l1
    if out.get("code") is not None:
        mu, logvar = out["code"]
        total = total + w["lambda_kl"] * (-0.5) * (logvar + 1.0 - mu.square() - logvar.exp()).mean()
    return total


def batch(spec, gen):
    """Inputs and targets of the distributions of models::synthetic (`layer_input`, `targets`)."""
    b = spec["batch"]
    randn = lambda *shape, std=1.0: torch.randn(*shape, generator=gen) * std  # noqa: E731
    rand = lambda *shape: torch.rand(*shape, generator=gen)  # noqa: E731
    inputs = {"pose": randn(b, spec["pose_dim"], std=0.3), "face": randn(b, spec["face_dim"])}
    targets = {}
    for layer in LAYERS:
        s, t, a = (spec[layer][k] for k in ("uv_size", "texture_size", "ao_size"))
        inputs[layer] = {
            "geometry": randn(b, 3, s, s, std=10.0),
            "texture": rand(b, 3, t, t),
            "rays": randn(b, 3, t, t, std=0.577),
            "ao": rand(b, 1, a, a),
        }
        targets[layer] = {"texture": rand(b, 3, t, t), "visible": (rand(b, 1, t, t) > 0.3).float()}
    return inputs, targets


def step_loss(net, geometry, spec, inputs, targets, gen):
    body, clothing = inputs["body"], inputs["clothing"]
    body_code = net.encode(body["geometry"], body["texture"], "body") if net.body_encoder is not None else None
    clothing_code = net.encode(clothing["geometry"], clothing["texture"])
    out = net.decode(
        inputs["pose"],
        inputs["face"],
        None if body_code is None else body_code[0],
        clothing_code[0],
        (body["rays"], clothing["rays"]),
        (body["ao"], clothing["ao"]),
    )
    total = 0.0
    for layer, code, norm in zip(LAYERS, (body_code, clothing_code), (net.body_texture, net.clothing_texture)):
        o = dict(out[layer], code=code, normalised=norm.normalise(out[layer]["final_texture"]))
        uv, lap, mean = geometry[layer]
        b = spec["batch"]
        t = dict(targets[layer], vertices=mean + torch.randn(b, *mean.shape, generator=gen) * 5.0)
        total = total + layer_loss(spec["loss"], o, uv, lap, mean, t)
    return total


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("dir", type=Path, help="folder written by `twolayer bench-step --export DIR`")
    p.add_argument("--iters", type=int, default=10, help="timed steps")
    p.add_argument("--warmup", type=int, default=2, help="untimed steps before them")
    p.add_argument("--threads", type=int, default=2, help="torch.set_num_threads")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    a = p.parse_args(argv)
    torch.set_num_threads(a.threads)
    spec = json.loads((a.dir / "bench.json").read_text())
    net = load(a.dir / "model.safetensors").train()
    tables = load_file(str(a.dir / "geometry.safetensors"))
    geometry = {
        layer: (
            Gather(tables[f"{layer}.uv.index"], tables[f"{layer}.uv.weight"]),
            Gather(tables[f"{layer}.laplacian.index"], tables[f"{layer}.laplacian.weight"]),
            tables[f"{layer}.mean"],
        )
        for layer in LAYERS
    }
    o = spec["optimizer"]
    optim = torch.optim.AdamW(
        net.parameters(),
        lr=o["learning_rate"],
        betas=(o["beta_1"], o["beta_2"]),
        eps=o["epsilon"],
        weight_decay=o["weight_decay"],
    )
    gen = torch.Generator().manual_seed(7)
    steps, phases, losses = [], [], []
    for i in range(a.warmup + a.iters):
        t0 = time.perf_counter()
        inputs, targets = batch(spec, gen)
        loss = step_loss(net, geometry, spec, inputs, targets, gen)
        t1 = time.perf_counter()
        losses.append(float(loss.detach()))
        optim.zero_grad(set_to_none=True)
        loss.backward()
        t2 = time.perf_counter()
        optim.step()
        t3 = time.perf_counter()
        if i >= a.warmup:
            steps.append((t3 - t0) * 1e3)
            phases.append([(t1 - t0) * 1e3, (t2 - t1) * 1e3, (t3 - t2) * 1e3])
    median = lambda v: sorted(v)[len(v) // 2] if len(v) % 2 else 0.5 * sum(sorted(v)[len(v) // 2 - 1 : len(v) // 2 + 1])  # noqa: E731
    result = {
        "parameters": sum(p.numel() for p in net.parameters()),
        "batch": spec["batch"],
        "threads": a.threads,
        "torch": torch.__version__,
        "step_ms_median": median(steps),
        "step_ms_min": min(steps),
        "phase_ms_median": [median([p[k] for p in phases]) for k in range(3)],
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        "loss": losses[-1],
    }
    if a.json:
        print(json.dumps(result))
    else:
        f, b, u = result["phase_ms_median"]
        print(
            f"PyTorch {result['torch']}, {a.threads} threads: {result['parameters']} parameters, batch {spec['batch']}: "
            f"median {result['step_ms_median']:.1f} ms, min {result['step_ms_min']:.1f} ms "
            f"(batch + forward + loss {f:.1f}, backward {b:.1f}, AdamW {u:.1f}); peak RSS {result['peak_rss_mb']:.0f} MB"
        )


if __name__ == "__main__":
    main()
