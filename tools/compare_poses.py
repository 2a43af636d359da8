"""Largest pose difference between two runs of the same inputs on two backends.

Reads two `eval` results.json files (a list of {scene_id, image_id, instance_id, prediction:
4x4}) or two `predict` poses.json files ({poses: [{instance_id, T_cad2cam: 4x4, refined?}]},
the refined pose where refined), pairs them by frame and instance, and prints the largest
translation difference (mm) and rotation difference (degrees, the angle of R_a^T R_b). Exits 1
when either is over its tolerance (default 0.5 mm, 0.3 degrees: f32 reductions in another
order, as tests/wgpu_cli.rs allows).

    python3 tools/compare_poses.py wgpu/results.json flex/results.json [--mm 0.5] [--deg 0.3]
    python3 tools/compare_poses.py wgpu/poses.json flex/poses.json --initial   # before refinement

A refinement (ICC's early stop, ICP's correspondences) can branch on a difference in the last
bits, so refined poses are compared with looser tolerances or only reported.
"""
import argparse, json, math, sys


def poses(path, initial=False):
    with open(path) as f:
        d = json.load(f)
    if isinstance(d, dict):  # predict: the refined pose where there is one, unless initial
        return {p["instance_id"]: (p if initial else (p.get("refined") or p))["T_cad2cam"]
                for p in d["poses"]}
    return {(r["scene_id"], r["image_id"], r["instance_id"]): r["prediction"]
            for r in d if r.get("prediction") is not None}


def gap(a, b):
    t = math.sqrt(sum((a[i][3] - b[i][3]) ** 2 for i in range(3))) * 1000.0
    # trace(R_a^T R_b) = sum of the element-wise products
    tr = sum(a[i][j] * b[i][j] for i in range(3) for j in range(3))
    r = math.degrees(math.acos(max(-1.0, min(1.0, (tr - 1.0) / 2.0))))
    return t, r


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("a"); ap.add_argument("b")
    ap.add_argument("--mm", type=float, default=0.5); ap.add_argument("--deg", type=float, default=0.3)
    ap.add_argument("--initial", action="store_true", help="predict: the network's poses, not the refined ones")
    a_ = ap.parse_args()
    pa, pb = poses(a_.a, a_.initial), poses(a_.b, a_.initial)
    if set(pa) != set(pb) or not pa:
        print(f"different instances: {len(pa)} in {a_.a}, {len(pb)} in {a_.b}")
        sys.exit(1)
    worst_t = worst_r = 0.0
    for k in pa:
        t, r = gap(pa[k], pb[k])
        worst_t, worst_r = max(worst_t, t), max(worst_r, r)
    ok = worst_t <= a_.mm and worst_r <= a_.deg
    print(f"{len(pa)} poses: within {worst_t:.4f} mm and {worst_r:.4f} degrees "
          f"({'within' if ok else 'OVER'} {a_.mm} mm / {a_.deg} degrees)")
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
