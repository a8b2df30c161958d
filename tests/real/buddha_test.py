#!/usr/bin/env python3
"""Real photos, real cameras: ../shared/real/buddha through `facemvs run`.

The AliceVision Buddha set (CC BY 4.0; third_party_notes/) with its reference cameras: every
second view of 00007-00067 at half size (photos 00001-00006 are the same photos as 00013, 00022,
00023, 00034, 00040 and 00063, but their publisher's cameras are about 104 degrees away from
their twins': cameras of other photos; `sfm` recovers theirs within 0.22 degrees of their twins'
reference cameras, and `import` finds and drops the wrong ones, which test sfm/triangulate
covers), imported, every 8th
held out, the dense stages at 480 px. The held-out photos are measured over their subject
masks (GrabCut seeded by the projected sparse points, never by the mesh being measured), the
pixels the mesh misses counted. Prints the figures and asserts floors measured on this set.

usage: buddha_test.py FACEMVS SHARED_DIR WORK_DIR
"""
import json
import os
import shutil
import subprocess
import sys
import time

SKIP = 77
# Floors from this set at these settings (measured 2026-12-17: coverage 0.967-0.988 per view,
# PSNR mean 20.5 dB over the subject masks with misses counted, 25.3 dB on the covered pixels;
# 2026-12-16, before colour levelling with vignetting and the splat-outline masks: 0.93-0.97
# and 17.7 dB); the issue's own floor (26 dB at full size with every view) is not met yet and
# is reported, not asserted.
MIN_COVERAGE = 0.94
MIN_PSNR_MEAN = 19.0
MIN_FUSED_POINTS = 20000


def subset_model(src_sparse, src_images, out, names, scale):
    """A COLMAP text model of `names` with photos and pinhole cameras scaled by `scale`."""
    from PIL import Image

    os.makedirs(os.path.join(out, "sparse"))
    os.makedirs(os.path.join(out, "images"))
    cameras = {}
    with open(os.path.join(src_sparse, "cameras.txt")) as f:
        for line in f:
            if line.startswith("#") or not line.strip():
                continue
            p = line.split()
            if p[1] != "PINHOLE":
                raise SystemExit(f"unexpected camera model {p[1]} in {src_sparse}")
            cameras[p[0]] = p
    kept_cameras = set()
    lines = []
    with open(os.path.join(src_sparse, "images.txt")) as f:
        rows = [l for l in f if not l.startswith("#")]
    for i in range(0, len(rows) - 1, 2):
        p = rows[i].split()
        if len(p) < 10 or p[9] not in names:
            continue
        kept_cameras.add(p[8])
        lines.append(" ".join(p[:10]) + "\n\n")
    with open(os.path.join(out, "sparse", "images.txt"), "w") as f:
        f.writelines(lines)
    with open(os.path.join(out, "sparse", "cameras.txt"), "w") as f:
        for cid in sorted(kept_cameras, key=int):
            p = cameras[cid]
            w, h = round(int(p[2]) * scale), round(int(p[3]) * scale)
            fx, fy, cx, cy = (float(v) for v in p[4:8])
            sx, sy = w / int(p[2]), h / int(p[3])
            f.write(f"{cid} PINHOLE {w} {h} {fx * sx!r} {fy * sy!r} {cx * sx!r} {cy * sy!r}\n")
    open(os.path.join(out, "sparse", "points3D.txt"), "w").close()
    for name in names:
        im = Image.open(os.path.join(src_images, name))
        w, h = round(im.width * scale), round(im.height * scale)
        im.resize((w, h), Image.LANCZOS).save(os.path.join(out, "images", name), quality=95)
    return len(lines)


def main():
    if len(sys.argv) != 4:
        raise SystemExit(__doc__)
    facemvs, shared, work = sys.argv[1:]
    root = os.path.join(shared, "real", "buddha")
    if not os.path.isdir(os.path.join(root, "images")):
        print(f"skipped: the real Buddha capture is not at {root}")
        return SKIP
    try:
        import PIL  # noqa: F401
    except ImportError:
        print("skipped: Pillow (python3-pil) is not installed")
        return SKIP
    shutil.rmtree(work, ignore_errors=True)
    capture = os.path.join(work, "capture")
    names = sorted(n for n in os.listdir(os.path.join(root, "images")) if n.endswith(".jpg"))
    names = [n for n in names if int(os.path.splitext(n)[0]) >= 7][::2]
    views = subset_model(os.path.join(root, "reference_sparse"), os.path.join(root, "images"),
                         capture, set(names), 0.5)
    if views != len(names):
        raise SystemExit(f"the reference model holds {views} of the {len(names)} photos")
    ws = os.path.join(work, "ws")
    start = time.time()
    cmd = [facemvs, "run", os.path.join(capture, "images"), "--workspace", ws,
           "--cameras-from", "import", "--import", os.path.join(capture, "sparse"),
           "--holdout", "8", "--max-image-size", "480"]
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
    print(f"buddha: {len(names)} views at 1368x770, {len(images['per_view'])} held out, "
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
