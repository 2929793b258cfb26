#!/usr/bin/env python3
"""PSNR of a `twolayer render` folder's strips split at the subject's outline.

    python3 scripts/outline-psnr.py RENDER_DIR CAPTURE_DIR [SUFFIX] [BAND_PX]

For every strip `<frame>_<camera>{SUFFIX}.png` (default `_forced`; "" the avatar's: photo | render | error) it
reads the capture's segmentation of that view (capture frame = the dataset frame: a registration
of every capture frame), erodes the subject mask (any label but background) by BAND_PX pixels
(default 3, 4-neighbour steps), and prints the mean PSNR over the views in the whole mask, in the
eroded interior and in the band between them, and the band's share of the mask. Then the same
split per segmentation label (capture.json's "labels"): each label's region eroded by BAND_PX
within itself, its PSNR inside and in its band (pooled over the views), and the share of the whole mask's squared error
that each part holds (so a region's outline against another label counts as band, not only the
subject's outline against the background). Then each label's band split by the label across it
(the nearest other label within BAND_PX + 1 pixels, background included): a garment's outline
against the background (its silhouette) apart from its seams with the skin or another garment.
Last, the pixels of the photo's mask the render leaves uncovered (a rendered pixel darker than
12 of 765 summed) and those it covers outside the mask. Needs numpy and Pillow.
"""
import json
import glob
import os
import sys

import numpy as np
from PIL import Image


def erode(m, k):
    for _ in range(k):
        o = m.copy()
        o[1:, :] &= m[:-1, :]
        o[:-1, :] &= m[1:, :]
        o[:, 1:] &= m[:, :-1]
        o[:, :-1] &= m[:, 1:]
        m = o
    return m


def dilate(m):
    o = m.copy()
    o[1:, :] |= m[:-1, :]
    o[:-1, :] |= m[1:, :]
    o[:, 1:] |= m[:, :-1]
    o[:, :-1] |= m[:, 1:]
    return o


def main():
    render, capture = sys.argv[1], sys.argv[2]
    suffix = sys.argv[3] if len(sys.argv) > 3 else "_forced"
    band_px = int(sys.argv[4]) if len(sys.argv) > 4 else 3
    labels = {int(k): v for k, v in json.load(open(os.path.join(capture, "capture.json")))["labels"].items()}
    scores = {"mask": [], "interior": [], "band": []}
    share = []
    # label → part → [squared error, pixels] summed over the views; the mask's total error
    parts = {}
    # (label, label across its band) → [squared error, pixels]; the mask's uncovered / outside pixels
    across = {}
    coverage = {"uncovered": [0.0, 0], "outside": [0.0, 0]}
    total = 0.0
    for path in sorted(glob.glob(os.path.join(render, f"*{suffix}.png"))):
        frame, camera = os.path.basename(path)[: len(os.path.basename(path)) - len(suffix) - 4].split("_", 1)
        if "_" in camera:  # another row's strip (suffix "" is the avatar's)
            continue
        strip = np.asarray(Image.open(path)).astype(float)
        w = strip.shape[1] // 3
        photo, rendered = strip[:, :w], strip[:, w : 2 * w]
        seg = np.asarray(Image.open(os.path.join(capture, "segmentation", camera, f"{frame}.png")))
        mask = (seg[..., 0] if seg.ndim == 3 else seg) != 0
        interior = erode(mask, band_px)
        for name, m in [("mask", mask), ("interior", interior), ("band", mask & ~interior)]:
            mse = ((photo - rendered)[m] ** 2).mean()
            scores[name].append(10 * np.log10(255**2 / mse))
        share.append((mask & ~interior).sum() / mask.sum())
        sq = ((photo - rendered) ** 2).sum(axis=-1) / photo.shape[-1]
        total += sq[mask].sum()
        labelled = seg[..., 0] if seg.ndim == 3 else seg
        for lab in labels:
            region = labelled == lab
            if lab == 0 or not region.any():
                continue
            inner = erode(region, band_px)
            for part, m in [("interior", inner), ("band", region & ~inner)]:
                acc = parts.setdefault(labels[lab], {}).setdefault(part, [0.0, 0])
                acc[0] += sq[m].sum()
                acc[1] += int(m.sum())
            # The band's pixels by the nearest other label, one dilation step at a time.
            left = region & ~inner
            grown = {o: labelled == o for o in labels if o != lab}
            for _ in range(band_px + 1):
                grown = {o: dilate(g) for o, g in grown.items()}
                for o, g in grown.items():
                    hit = left & g
                    acc = across.setdefault((labels[lab], labels[o]), [0.0, 0])
                    acc[0] += sq[hit].sum()
                    acc[1] += int(hit.sum())
                    left &= ~hit
        drawn = rendered.sum(axis=-1) > 12
        for name, m in [("uncovered", mask & ~drawn), ("outside", drawn & ~mask)]:
            coverage[name][0] += sq[m].sum()
            coverage[name][1] += int(m.sum())
    for name, v in scores.items():
        print(f"{name}: {np.mean(v):.2f} dB over {len(v)} views")
    print(f"band of {band_px} px: {np.mean(share):.3f} of the mask")
    print("label: interior dB (share of the error) | band dB (share of the error)")
    for name, p in parts.items():
        cells = []
        for part in ["interior", "band"]:
            err, n = p.get(part, [0.0, 0])
            db = 10 * np.log10(255**2 * n / err) if err > 0 else float("inf")
            cells.append(f"{db:.2f} ({err / total:.0%})")
        print(f"{name}: " + " | ".join(cells))
    print("band by the label across it (≥ 0.5 % of the error): dB, share of the error, pixels")
    for (lab, other), (err, n) in sorted(across.items(), key=lambda kv: -kv[1][0]):
        if n and err / total >= 0.005:
            print(f"{lab} | {other}: {10 * np.log10(255**2 * n / err):.2f} dB, {err / total:.1%}, {n} px")
    for name, (err, n) in coverage.items():
        db = 10 * np.log10(255**2 * n / err) if err > 0 else float("inf")
        print(f"{name} by the render: {n} px, {db:.2f} dB, {err / total:.1%} of the error")


if __name__ == "__main__":
    main()
