#!/usr/bin/env python3
"""Our GICP against small_gicp and Open3D on identical cloud pairs, side by side, one thread.

    python3 bench/compare_gicp.py [--repeats 15]

Creates its own virtual environment (.venv-bench: numpy, small_gicp, and open3d where its wheel
installs; open3d needs the Debian packages libusb-1.0-0, libgl1 and libgomp1), writes the pairs with our bench binary (a 5 cm box and a cup-sized cylinder at
0.4 m, 2000 + 2000 points, 1 mm noise, 10 deg + 3 cm), and times every method on them.
Peers are configured fairly: covariances from k = 20 neighbours, max correspondence 2 cm,
stop at 0.01 deg / 0.1 mm (small_gicp's default 0.1 deg / 1 mm quits early on small objects),
all started from the centroid offset. Ours prepares the keyframe side once (our real
workload); its per-frame time is live preparation + alignment. The peers' time is their whole
preparation (both clouds) + alignment, as each frame would cost them.
"""
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
VENV = ROOT / ".venv-bench"


def ensure_venv():
    python = VENV / "bin" / "python"
    if not python.exists():
        subprocess.run([sys.executable, "-m", "venv", str(VENV)], check=True)
        subprocess.run([str(python), "-m", "pip", "install", "-q", "numpy", "small_gicp"], check=True)
        if subprocess.run([str(python), "-m", "pip", "install", "-q", "open3d"]).returncode != 0:
            print("open3d could not be installed here: it is left out", file=sys.stderr)
    if Path(sys.prefix).resolve() != VENV.resolve():
        os.environ["OMP_NUM_THREADS"] = "1"
        os.execv(str(python), [str(python), __file__, *sys.argv[1:]])


def median(values):
    values = sorted(values)
    return values[len(values) // 2]


def main():
    ensure_venv()
    import numpy as np
    import small_gicp

    try:
        import open3d as o3d
    except ImportError:
        o3d = None

    repeats = int(sys.argv[sys.argv.index("--repeats") + 1]) if "--repeats" in sys.argv else 15
    pairs = ROOT / "target" / "gicp-pairs"
    bench = ["cargo", "bench", "-q", "-p", "perception_sidecar", "--bench", "gicp_pairs", "--"]
    subprocess.run(bench + ["--write", str(pairs)], check=True, cwd=ROOT, stdout=subprocess.DEVNULL)
    ours = json.loads(subprocess.run(bench + ["--pairs", str(pairs), "--repeats", str(repeats)], check=True, cwd=ROOT, capture_output=True, text=True).stdout.strip().splitlines()[-1])

    def errors(T, truth, centre):
        c = np.append(centre, 1.0)
        dc = np.linalg.norm((T @ c)[:3] - (truth @ c)[:3]) * 1e3
        R = T[:3, :3].T @ truth[:3, :3]
        dr = np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1)))
        return dc, dr

    rows = []
    for entry in ours:
        k = entry["pair"]
        kf = np.loadtxt(pairs / f"{k}.keyframe.xyz")
        live = np.loadtxt(pairs / f"{k}.live.xyz")
        values = np.array((pairs / f"{k}.truth.txt").read_text().split(), dtype=float)
        truth, centre = values[:16].reshape(4, 4), values[16:19]
        init = np.eye(4)
        init[:3, 3] = kf.mean(axis=0) - live.mean(axis=0)

        times, T = [], None
        for _ in range(repeats):
            start = time.perf_counter()
            target, source = small_gicp.PointCloud(kf), small_gicp.PointCloud(live)
            target_tree, source_tree = small_gicp.KdTree(kf), small_gicp.KdTree(live)
            small_gicp.estimate_covariances(target, target_tree, num_neighbors=20, num_threads=1)
            small_gicp.estimate_covariances(source, source_tree, num_neighbors=20, num_threads=1)
            result = small_gicp.align(target, source, target_tree, init, registration_type="GICP", max_correspondence_distance=0.02,
                                      num_threads=1, max_iterations=40, rotation_epsilon=np.radians(0.01), translation_epsilon=1e-4)
            times.append((time.perf_counter() - start) * 1e3)
            T = np.linalg.inv(result.T_target_source)
        row = {"pair": k, "shape": "box" if k < 5 else "cylinder", "ours": entry["gicp"], "ours_ransac": entry["gicp_ransac"]}
        dc, dr = errors(T, truth, centre)
        row["small_gicp"] = {"per_frame_ms": median(times), "centre_error_mm": dc, "rotation_error_deg": dr}

        if o3d is not None:
            times = []
            for _ in range(repeats):
                start = time.perf_counter()
                s, g = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(live)), o3d.geometry.PointCloud(o3d.utility.Vector3dVector(kf))
                for cloud in (s, g):
                    cloud.estimate_covariances(o3d.geometry.KDTreeSearchParamKNN(20))
                r = o3d.pipelines.registration.registration_generalized_icp(
                    s, g, 0.02, init, o3d.pipelines.registration.TransformationEstimationForGeneralizedICP(),
                    o3d.pipelines.registration.ICPConvergenceCriteria(1e-9, 1e-9, 40))
                times.append((time.perf_counter() - start) * 1e3)
                T = np.linalg.inv(r.transformation)
            dc, dr = errors(T, truth, centre)
            row["open3d"] = {"per_frame_ms": median(times), "centre_error_mm": dc, "rotation_error_deg": dr}
        rows.append(row)

    methods = ["ours", "ours_ransac", "small_gicp"] + (["open3d"] if o3d is not None else [])
    print(f"per-frame time (ms, median of {repeats}) | centre error (mm) | rotation error (deg); one thread")
    print(f"{'pair':<14}" + "".join(f"{m:>28}" for m in methods))
    for r in rows:
        cells = "".join(f"{r[m]['per_frame_ms']:>10.2f} |{r[m]['centre_error_mm']:>6.2f} |{r[m]['rotation_error_deg']:>6.2f}" for m in methods)
        print(f"{r['pair']:>3} {r['shape']:<10}" + cells)
    for shape in ("box", "cylinder"):
        sel = [r for r in rows if r["shape"] == shape]
        summary = "  ".join(f"{m}: {median([r[m]['per_frame_ms'] for r in sel]):.2f} ms, {median([r[m]['centre_error_mm'] for r in sel]):.2f} mm, {median([r[m]['rotation_error_deg'] for r in sel]):.2f} deg" for m in methods)
        print(f"median {shape}: {summary}")
    ratio = median([r["ours"]["per_frame_ms"] / r["small_gicp"]["per_frame_ms"] for r in rows])
    print(f"ratio ours / small_gicp per frame (median over pairs): {ratio:.2f}  (cylinders: rotation about the axis is unobservable)")


if __name__ == "__main__":
    main()
