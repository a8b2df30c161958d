#!/usr/bin/env python3
"""PSNR and SSIM of `facemvs eval` agree with scikit-image within 1e-4 on real photos.

The shared chessboard photos (real camera images) are compared with blurred, noised and
shifted copies of themselves; scikit-image computes the reference values on the same files.
Exit 77 (skipped) when ../shared is absent.
"""
import json
import os
import subprocess
import sys
import tempfile

import numpy as np
from skimage import io
from skimage.filters import gaussian
from skimage.metrics import peak_signal_noise_ratio, structural_similarity

facemvs, shared = sys.argv[1], sys.argv[2]
photos_dir = os.path.join(shared, "calibration", "opencv_left")
if not os.path.isdir(photos_dir):
    print(f"skipped: {photos_dir} not found")
    sys.exit(77)

names = sorted(n for n in os.listdir(photos_dir) if n.endswith(".jpg"))
rng = np.random.default_rng(7)
with tempfile.TemporaryDirectory() as tmp:
    a_dir, b_dir = os.path.join(tmp, "a"), os.path.join(tmp, "b")
    os.makedirs(a_dir)
    os.makedirs(b_dir)
    expected = {}
    for i, name in enumerate(names):
        gray = io.imread(os.path.join(photos_dir, name))
        if gray.ndim == 3:
            gray = gray[..., 0]
        rgb = np.stack([gray, np.roll(gray, 3, axis=1), 255 - gray], axis=2).astype(np.uint8)
        f = rgb.astype(np.float64) / 255.0
        kind = i % 3
        if kind == 0:
            g = gaussian(f, sigma=1.5, channel_axis=2)
        elif kind == 1:
            g = f + rng.normal(0, 0.03, f.shape)
        else:
            g = gaussian(f, sigma=0.8, channel_axis=2) + rng.normal(0, 0.01, f.shape)
        distorted = (np.clip(g, 0, 1) * 255 + 0.5).astype(np.uint8)
        stem = os.path.splitext(name)[0]
        io.imsave(os.path.join(a_dir, stem + ".png"), rgb, check_contrast=False)
        io.imsave(os.path.join(b_dir, stem + ".png"), distorted, check_contrast=False)
        x = io.imread(os.path.join(a_dir, stem + ".png")).astype(np.float64) / 255
        y = io.imread(os.path.join(b_dir, stem + ".png")).astype(np.float64) / 255
        expected[stem] = (
            peak_signal_noise_ratio(x, y, data_range=1),
            structural_similarity(x, y, gaussian_weights=True, sigma=1.5,
                                  use_sample_covariance=False, data_range=1, channel_axis=2),
        )
    out = os.path.join(tmp, "report.json")
    # scikit-image compares the pixels as they are: no exposure gain fitted first.
    subprocess.run([facemvs, "-q", "eval", "--photos", a_dir, "--renders", b_dir,
                    "--no-exposure-match", "--out", out],
                   check=True, stdout=subprocess.DEVNULL)
    report = json.load(open(out))
    worst_psnr = worst_ssim = 0.0
    for view in report["images"]["per_view"]:
        p, s = expected[view["name"]]
        worst_psnr = max(worst_psnr, abs(view["psnr"] - p))
        worst_ssim = max(worst_ssim, abs(view["ssim"] - s))
        print(f'{view["name"]}: psnr {view["psnr"]:.6f} vs {p:.6f}, ssim {view["ssim"]:.6f} vs {s:.6f}')
    print(f"{len(names)} images: max |PSNR diff| {worst_psnr:.2e} dB, max |SSIM diff| {worst_ssim:.2e}")
    if len(report["images"]["per_view"]) != len(names) or worst_psnr > 1e-4 or worst_ssim > 1e-4:
        print("FAILED: disagreement above 1e-4")
        sys.exit(1)
