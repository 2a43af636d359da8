"""OctoMap's insertPointCloud on one generated frame, for the fusion benchmark's comparison.

Reads a frame of a generated dataset (16-bit depth PNG + meta.json), back-projects it to the
world frame and times octomap.OcTree.insertPointCloud at 1 cm (the background map's
resolution), with OctoMap's default sensor model, on the full cloud and on every second pixel
(what `infer::fusion` integrates). Needs numpy, pypng and octomap-python (not project
dependencies; a measuring aid only).

    python tools/octomap_compare.py DATASET/000000/000000
"""
import json
import sys
import time

import numpy as np
import octomap
import png


def cloud(prefix, step):
    meta = json.load(open(prefix + "-meta.json"))
    w, h, rows, _ = png.Reader(filename=prefix + "-depth.png").read()
    depth = np.vstack([np.asarray(r, dtype=np.float64) for r in rows]) / meta["depth_scale"]
    k = np.asarray(meta["K"])
    v, u = np.mgrid[0:h:step, 0:w:step]
    z = depth[::step, ::step]
    ok = z > 0
    x = (u[ok] - k[0, 2]) * z[ok] / k[0, 0]
    y = (v[ok] - k[1, 2]) * z[ok] / k[1, 1]
    pts = np.stack([x, y, z[ok], np.ones_like(x)], axis=1)
    t = np.asarray(meta["T_cam2world"])
    return (pts @ t.T)[:, :3].copy(), t[:3, 3].copy()


def main():
    prefix = sys.argv[1]
    for step in (1, 2):
        pts, origin = cloud(prefix, step)
        times = []
        for _ in range(3):
            tree = octomap.OcTree(0.01)
            t0 = time.perf_counter()
            tree.insertPointCloud(pts, origin)
            times.append(time.perf_counter() - t0)
        print(
            f"every {step} px: {len(pts)} points, insertPointCloud at 1 cm: "
            f"median {1000 * sorted(times)[1]:.0f} ms over 3"
        )


if __name__ == "__main__":
    main()
