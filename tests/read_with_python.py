"""Reads a C3D file with two independent readers and prints what each sees.

Used by tests/c3d_roundtrip.rs to check that robcap's writer produces files other tools read.
"""
import sys

import c3d
import ezc3d
import numpy as np

path = sys.argv[1]

print("reader py-c3d")
with open(path, "rb") as h:
    r = c3d.Reader(h)
    frames = list(r.read_frames())
    print(f"frames {len(frames)} rate {int(round(r.point_rate))}")
    print("labels " + ",".join(label.strip() for label in r.point_labels))
    for _, points, _ in frames:
        for row in points:
            if row[3] < 0:
                print("missing")
            else:
                print(f"{row[0]:.4f} {row[1]:.4f} {row[2]:.4f}")

print("reader ezc3d")
e = ezc3d.c3d(path)
pts = e["data"]["points"]
res = e["data"]["meta_points"]["residuals"]
print(f"frames {pts.shape[2]} rate {int(round(e['parameters']['POINT']['RATE']['value'][0]))}")
print("labels " + ",".join(e["parameters"]["POINT"]["LABELS"]["value"]))
for f in range(pts.shape[2]):
    for p in range(pts.shape[1]):
        if res[0, p, f] < 0 or np.isnan(pts[0, p, f]):
            print("missing")
        else:
            print(f"{pts[0, p, f]:.4f} {pts[1, p, f]:.4f} {pts[2, p, f]:.4f}")
