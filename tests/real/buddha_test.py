#!/usr/bin/env python3
"""Real photos, real cameras: ../shared/real/buddha through `facemvs run`.

The AliceVision Buddha set (CC BY 4.0; third_party_notes/) with its reference cameras: every
second photo of 00007-00067, linked in place, and the whole reference model given to `run
--cameras-from import`, which leaves out the views without a photo and resizes photos and
cameras to --max-image-size 800, as sfm would. Photos 00001-00006 are the same photos as
00013, 00022, 00023, 00034, 00040 and 00063, but their publisher's cameras are about 104
degrees away from their twins': cameras of other photos (`sfm` recovers theirs within 0.22
degrees of their twins' reference cameras). Every 8th view is held out and measured over its
subject mask (GrabCut seeded by the projected sparse points, never by the mesh being
measured), the pixels the mesh misses counted. Prints the figures and asserts floors measured
on this set.

usage: buddha_test.py FACEMVS SHARED_DIR WORK_DIR
"""
import json
import os
import shutil
import subprocess
import sys
import time

SKIP = 77
# Floors from this set at these settings. Measured 2026-12-24 with the subject masks' discs of
# 1.5 point spacings (2.5 before: they handed GrabCut pale background beside the crown and the
# ear as probable subject) and renders of 2 x 2 samples per pixel: coverage 0.995, 0.999 and
# 0.995 per view, PSNR mean 25.29 dB, SSIM 0.880, 446,578 fused points (one sample per pixel:
# 25.10 dB; the wider discs: 22.56 dB, coverage 0.981-0.992). Earlier builds: 23.43 dB
# (2026-12-23, a 5 x 5 PatchMatch window for objects), 22.67 dB (2026-12-21, masks cut to the
# visual hull of the other views'), 19.43 dB (2026-12-17). The masks move with the sparse
# points and each pixel they add beyond the mesh counts as black, so the figures follow the
# sparse draw, which `import` makes reproducible (seeded FLANN trees). The issue's own floor
# (26 dB with every 8th of all 67 views held out) is measured on the whole set (README).
MIN_COVERAGE = 0.98
MIN_PSNR_MEAN = 24.6
MIN_FUSED_POINTS = 300000


def main():
    if len(sys.argv) != 4:
        raise SystemExit(__doc__)
    facemvs, shared, work = sys.argv[1:]
    root = os.path.join(shared, "real", "buddha")
    if not os.path.isdir(os.path.join(root, "images")):
        print(f"skipped: the real Buddha capture is not at {root}")
        return SKIP
    shutil.rmtree(work, ignore_errors=True)
    # The photos of the subset, linked in place; `run` leaves out the reference model's other
    # views and resizes the photos with their cameras to --max-image-size.
    photos = os.path.join(work, "photos")
    os.makedirs(photos)
    names = sorted(n for n in os.listdir(os.path.join(root, "images")) if n.endswith(".jpg"))
    names = [n for n in names if int(os.path.splitext(n)[0]) >= 7][::2]
    for n in names:
        os.symlink(os.path.join(root, "images", n), os.path.join(photos, n))
    ws = os.path.join(work, "ws")
    start = time.time()
    cmd = [facemvs, "run", photos, "--workspace", ws,
           "--cameras-from", "import", "--import", os.path.join(root, "reference_sparse"),
           "--holdout", "8", "--max-image-size", "800"]
    print(" ".join(cmd), flush=True)
    r = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    print(r.stdout[-4000:])
    if r.returncode != 0:
        print(f"FAILED: facemvs run exited with {r.returncode}")
        return 1
    seconds = time.time() - start
    with open(os.path.join(ws, "eval", "images_embree.json")) as f:
        images = json.load(f)["images"]
    with open(os.path.join(ws, "run.json")) as f:
        stages = {s["name"]: s["wall_s"] for s in json.load(f)["stages"]}
    with open(os.path.join(ws, "fused.ply"), "rb") as f:
        header = f.read(2000).split(b"end_header")[0].decode("ascii", "replace")
    points = int(next(l.split()[2] for l in header.splitlines() if l.startswith("element vertex")))
    failures = []
    with open(os.path.join(ws, "sparse", "cameras.txt")) as f:
        size = next("x".join(l.split()[2:4]) for l in f if l.strip() and not l.startswith("#"))
    print(f"buddha: {len(names)} views at {size}, {len(images['per_view'])} held out, "
          f"{points} fused points, {seconds:.0f} s "
          f"(depth {stages.get('depth', 0):.0f} s, fuse {stages.get('fuse', 0):.0f} s, "
          f"mesh {stages.get('mesh', 0):.0f} s, texture {stages.get('texture', 0):.0f} s)")
    for v in images["per_view"]:
        print(f"  {v['name']}: coverage {v['coverage']:.3f}, PSNR {v['psnr']:.2f} dB "
              f"(covered pixels only {v['psnr_covered']:.2f}, no exposure match "
              f"{v['psnr_unmatched']:.2f}), SSIM {v['ssim']:.3f}")
        if v["coverage"] < MIN_COVERAGE:
            failures.append(f"{v['name']} coverage {v['coverage']:.3f} < {MIN_COVERAGE}")
    print(f"buddha: PSNR mean {images['psnr_mean']:.2f} dB, SSIM mean {images['ssim_mean']:.3f}, "
          f"coverage mean {images['coverage_mean']:.3f}")
    if images["psnr_mean"] < MIN_PSNR_MEAN:
        failures.append(f"PSNR mean {images['psnr_mean']:.2f} < {MIN_PSNR_MEAN} dB")
    if points < MIN_FUSED_POINTS:
        failures.append(f"{points} fused points < {MIN_FUSED_POINTS}")
    for f in failures:
        print("FAILED:", f)
    if not failures:
        shutil.rmtree(work, ignore_errors=True)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
