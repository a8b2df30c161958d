#!/usr/bin/python3
"""Pack a 3DMM HDF5 file (Basel Face Model 2017 layout) for shipping with facemvs.

Same groups, datasets, attributes and float32 types; the large float arrays (PCA bases,
blendshape deltas) keep MANTISSA_BITS of float32's 23 mantissa bits, rounded to nearest
("bit grooming": a relative error below 2^-(bits+1), about 6e-5 at 13 bits), so that HDF5's
shuffle and deflate filters compress them; every other dataset is stored exactly. Any HDF5
reader opens the result unchanged.

    scripts/pack_model.py ../shared/models/ict_face_light.h5 models/ict_face_light.h5

Needs python3-h5py (Debian); used by developers only, never at build or run time.
"""
import os
import sys

import h5py
import numpy as np

MANTISSA_BITS = 13
GROOM_MIN_VALUES = 100000  # smaller arrays (means, variances, topology) are kept exact


def groom(a, bits):
    u = np.ascontiguousarray(a, dtype=np.float32).view(np.uint32)
    drop = 23 - bits
    half = np.uint32(1 << (drop - 1))
    keep = np.uint32((~((1 << drop) - 1)) & 0xFFFFFFFF)
    return ((u + half) & keep).view(np.float32)


def main():
    if len(sys.argv) != 3:
        sys.exit("usage: pack_model.py IN.h5 OUT.h5")
    src, dst = sys.argv[1], sys.argv[2]
    tmp = dst + ".tmp"
    with h5py.File(src, "r") as f, h5py.File(tmp, "w") as g:
        for k, v in f.attrs.items():
            g.attrs[k] = v
        g.attrs["packing"] = (
            "facemvs scripts/pack_model.py: float32 arrays of %d values or more keep %d "
            "mantissa bits; shuffle + deflate" % (GROOM_MIN_VALUES, MANTISSA_BITS))

        def copy(name, obj):
            if isinstance(obj, h5py.Group):
                out = g.require_group(name)
            else:
                a = obj[()]
                if obj.dtype == np.float32 and a.size >= GROOM_MIN_VALUES:
                    a = groom(a, MANTISSA_BITS)
                big = a.size >= 1000
                kw = dict(compression="gzip", compression_opts=9, shuffle=True) if big else {}
                out = g.create_dataset(name, data=a, dtype=obj.dtype, **kw)
            for k, v in obj.attrs.items():
                out.attrs[k] = v

        f.visititems(copy)
    os.replace(tmp, dst)
    print("%s: %.2f MB" % (dst, os.path.getsize(dst) / 1e6))


if __name__ == "__main__":
    main()
