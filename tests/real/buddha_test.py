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
# Floors from this set at these settings. Measured 2026-12-24, once `import`'s matching no
# longer depended on the thread pool (seeded FLANN trees; the sparse points were a different
# draw in every run before): coverage 0.981, 0.992 and 0.983 per view, PSNR mean 22.56 dB,
# covered pixels alone 29.18, 25.15 and 27.14 dB, 446,578 fused points. The build before the
# fix gave 23.50 dB in the same hour with covered-only figures within 0.06 dB (29.12, 25.13,
# 27.14) and coverage 0.984, 0.997, 0.985: the GrabCut masks, seeded by the projected sparse
# points, moved with the draw, and each pixel they add beyond the mesh counts as black.
# Measured 2026-12-23, since `run` gives an object
# capture a 5 x 5 PatchMatch window and a cost limit of 0.6 (11 x 11 at step 2 and 0.75 before):
# coverage 0.983, 0.997 and 0.985 per view, PSNR mean 23.43 dB (22.64 before; worst view 22.14,
# 21.52 before), SSIM 0.858, 446,805 fused points (552,900). Measured 2026-12-21 with the photos
# and cameras resized by `run` to 800x450 and scored at that size, the held-out masks GrabCut
# cut to the visual hull of the other views' masks: coverage 0.983, 0.995 and 0.982 per view,
# PSNR mean 22.67 dB over the subject masks with misses counted, 26.6 dB on the covered pixels,
# 564,282 fused points. On 2026-12-17, before the visual hull and with an earlier depth stage:
# coverage 0.938-0.987, 19.43 dB, 373,985 points. The issue's own floor (26 dB with every view)
# is not met yet and is reported, not asserted.
MIN_COVERAGE = 0.96
MIN_PSNR_MEAN = 22.3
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
