#!/usr/bin/env python3
"""Reference SSIM for train/src/score/image_metrics.rs's `ssim_matches_scikit_image` test.

Builds the test's two deterministic 40 x 30 RGB images and prints scikit-image's SSIM.
    python3 -m venv venv && venv/bin/pip install scikit-image==0.25.2
    venv/bin/python scripts/ssim_reference.py
"""
import math

import numpy as np
from skimage.metrics import structural_similarity

w, h = 40, 30
a = np.zeros((h, w, 3), dtype=np.uint8)
b = np.zeros((h, w, 3), dtype=np.uint8)
for y in range(h):
    for x in range(w):
        for k in range(3):
            i = 3 * (y * w + x) + k
            v = 128.0 + 90.0 * (math.sin(x * 0.3 + k) * math.cos(y * 0.2))
            # Rust's f64::round rounds half away from zero; no value here is a half.
            a[y, x, k] = int(math.floor(v + 0.5))
            noise = ((i * 7919) % 41) - 20.0
            b[y, x, k] = int(math.floor(min(max(v + noise + 10.0, 0.0), 255.0) + 0.5))
s = structural_similarity(
    a, b, channel_axis=2, gaussian_weights=True, sigma=1.5, use_sample_covariance=False, data_range=255
)
print(f"{s:.12f}")
