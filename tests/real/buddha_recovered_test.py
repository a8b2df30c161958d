#!/usr/bin/env python3
"""The whole real Buddha set, with the publisher's cameras and with cameras from the photos.

The real-photos issue's second must-show on ../shared/real/buddha (AliceVision, CC BY 4.0;
third_party_notes/): all 67 photos at 800 px, every 8th view held out and measured over its
subject mask (GrabCut seeded by the projected sparse points, cut to the visual hull of the
other views' masks; never made from the mesh being measured), the pixels the mesh misses
counted as errors.

1. `run --cameras-from import` with the publisher's cameras: every held-out view at least 90 %
   covered, held-out PSNR at least 26 dB.
2. `run` with the cameras recovered from the photos: every photo has a camera (registered, or
   the same photo again taking its twin's camera: 00001-00006 are 00013, 00022, 00023, 00034,
   00040 and 00063 again), `export` writes all 67, every held-out view at least 90 % covered
   and held-out PSNR within 1 dB of the first run's.

Prints the figures, asserts the floors. About 12 minutes on the 2-core machine.

usage: buddha_recovered_test.py FACEMVS SHARED_DIR WORK_DIR
"""
import json
import os
import shutil
import subprocess
import sys
import time

SKIP = 77
MIN_COVERAGE = 0.9
MIN_PSNR_REFERENCE = 26.0
MAX_PSNR_DROP = 1.0
PHOTOS = 67


def run(cmd):
    print(" ".join(cmd), flush=True)
    start = time.time()
    r = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    print(r.stdout[-3000:])
    return r.returncode, time.time() - start


def held_out(ws, label, failures):
    with open(os.path.join(ws, "eval", "images_embree.json")) as f:
        images = json.load(f)["images"]
    for v in images["per_view"]:
        print(f"  {label} {v['name']}: coverage {v['coverage']:.3f}, PSNR {v['psnr']:.2f} dB "
              f"(covered pixels {v['psnr_covered']:.2f}), SSIM {v['ssim']:.3f}")
        if v["coverage"] < MIN_COVERAGE:
            failures.append(f"{label}: {v['name']} coverage {v['coverage']:.3f} < {MIN_COVERAGE}")
    print(f"{label}: {len(images['per_view'])} held out, PSNR mean {images['psnr_mean']:.2f} dB, "
          f"SSIM {images['ssim_mean']:.3f}, coverage mean {images['coverage_mean']:.3f}")
    return images["psnr_mean"]


def main():
    if len(sys.argv) != 4:
        raise SystemExit(__doc__)
    facemvs, shared, work = sys.argv[1:]
    root = os.path.join(shared, "real", "buddha")
    photos = os.path.join(root, "images")
    if not os.path.isdir(photos):
        print(f"skipped: the real Buddha capture is not at {root}")
        return SKIP
    shutil.rmtree(work, ignore_errors=True)
    os.makedirs(work)
    failures = []
    common = ["--holdout", "8", "--max-image-size", "800"]

    reference = os.path.join(work, "reference")
    rc, seconds = run([facemvs, "run", photos, "--workspace", reference, "--cameras-from",
                       "import", "--import", os.path.join(root, "reference_sparse")] + common)
    if rc != 0:
        print(f"FAILED: facemvs run with the publisher's cameras exited with {rc}")
        return 1
    print(f"publisher's cameras: {seconds:.0f} s")
    psnr_reference = held_out(reference, "publisher's cameras", failures)
    if psnr_reference < MIN_PSNR_REFERENCE:
        failures.append(f"publisher's cameras: PSNR {psnr_reference:.2f} < {MIN_PSNR_REFERENCE}")

    recovered = os.path.join(work, "recovered")
    rc, seconds = run([facemvs, "run", photos, "--workspace", recovered] + common)
    if rc != 0:
        print(f"FAILED: facemvs run with recovered cameras exited with {rc}")
        return 1
    with open(os.path.join(recovered, "pose_sources.json")) as f:
        sources = json.load(f)
    registered = len(sources["views"])
    copies = sources.get("duplicates", {})
    pairs = ", ".join(f"{c} = {t}" for c, t in sorted(copies.items()))
    print(f"recovered cameras: {seconds:.0f} s; {registered} registered, {len(copies)} the same "
          f"photo as a registered one ({pairs}), unregistered {sources['unregistered']}, "
          f"left out {sources['left_out']}")
    if registered + len(copies) != PHOTOS or sources["unregistered"] or sources["left_out"]:
        failures.append(f"{registered} registered and {len(copies)} copies, not all {PHOTOS}")
    exported = os.path.join(work, "exported")
    rc, _ = run([facemvs, "export", "--workspace", recovered, "--colmap", exported])
    # A view's first line has 10 fields; its 2D points come in threes (none for a copy).
    with open(os.path.join(exported, "images.txt")) as f:
        cameras = sum(1 for l in f if not l.startswith("#") and len(l.split()) == 10)
    print(f"export: {cameras} cameras")
    if rc != 0 or cameras != PHOTOS:
        failures.append(f"export wrote {cameras} cameras (exit {rc}), not {PHOTOS}")
    psnr_recovered = held_out(recovered, "recovered cameras", failures)
    print(f"buddha, whole set: publisher's cameras {psnr_reference:.2f} dB, recovered "
          f"{psnr_recovered:.2f} dB ({psnr_recovered - psnr_reference:+.2f})")
    if psnr_recovered < psnr_reference - MAX_PSNR_DROP:
        failures.append(f"recovered cameras: PSNR {psnr_recovered:.2f} more than "
                        f"{MAX_PSNR_DROP} dB below {psnr_reference:.2f}")
    for f in failures:
        print("FAILED:", f)
    if not failures:
        shutil.rmtree(work, ignore_errors=True)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
