"""``track --method pointcloud`` on simulated robot recordings (issue 16's targets):
MOTA and IDF1 in the world frame against gt.csv (the people the cameras see), per
seed and averaged, on the corridor and the loop at 30 fps with the noisy odometry.

Run:  NUMBA_NUM_THREADS=1 python benchmarks/bench_pointcloud_robot.py \\
          [--seeds 0 1 2] [--frames 300] [--dir /tmp/robots] [--ideal]
          [--plot docs/robot_trajectory.png]

Recordings are simulated into ``--dir`` (kept, so a second run only tracks) at the
simulator's default 320x240 with 5 people, realistic (articulated walkers of varied
statures, stereo noise; ``--ideal``: the model's own cylinders and the old noise, for
comparison; the folder names say which, so a recording of the other kind is never
reused); every frame is scored (``frames=``, so a late first track counts its
misses).  ``-o key=value`` passes a tracker option (``-o confirm_detections=9``) to
compare settings in the same run.  ``--plot`` draws
the corridor run of the first seed (robot path, true and odometry, and the tracks
against the truth) with :func:`bayestrack.plots.robot.plot_robot_trajectory`.
"""
from __future__ import annotations

import argparse
import os
import warnings
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from bayestrack.eval import evaluate_tracks  # noqa: E402
from bayestrack.eval.comparison import rows_to_tracks  # noqa: E402
from bayestrack.io import load_recording  # noqa: E402
from bayestrack.methods import get_method  # noqa: E402
from bayestrack.sim.robot import RobotConfig, simulate_robot  # noqa: E402

PATHS = ("corridor", "loop")


def recording(folder: Path, path: str, seed: int, frames: int, ideal: bool = False) -> Path:
    out = folder / f"{path}{seed}_{frames}_{'ideal' if ideal else 'realistic'}"
    if not (out / "gt.csv").exists():
        simulate_robot(out, RobotConfig(path=path, fps=30.0, frames=frames, ideal=ideal),
                       rng=seed, overwrite=True)
    return out


def run(folder: Path, opts: dict):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the noisy odometry's warned rows
        rec = load_recording(folder, odometry="odometry_noisy.csv")
    tracks = rows_to_tracks(get_method("pointcloud").track(rec, rec.frames, rng=0, **opts))
    return rec, tracks, evaluate_tracks(rec.ground_truth(), tracks, threshold=0.5,
                                        frames=rec.frames)


def _value(text: str):
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--dir", type=Path, default=Path("/tmp/bayestrack-robots"))
    ap.add_argument("-o", dest="options", action="append", default=[],
                    help="tracker option key=value")
    ap.add_argument("--plot", type=Path, default=None)
    ap.add_argument("--ideal", action="store_true",
                    help="the model's own cylinder people and the old noise")
    args = ap.parse_args()
    opts = dict((k, _value(v)) for k, v in (o.split("=", 1) for o in args.options))
    args.dir.mkdir(parents=True, exist_ok=True)
    for path in PATHS:
        scores = []
        for seed in args.seeds:
            rec, tracks, m = run(recording(args.dir, path, seed, args.frames, args.ideal),
                                 opts)
            scores.append((m["mota"], m["idf1"]))
            print(f"{path} seed {seed} ({args.frames} frames): MOTA {m['mota']:.3f} "
                  f"IDF1 {m['idf1']:.3f} FP {m['num_false_positives']} FN "
                  f"{m['num_misses']} IDSW {m['num_switches']} MOTP {m['motp']:.3f} m",
                  flush=True)
            if args.plot is not None and path == "corridor" and seed == args.seeds[0]:
                from bayestrack.plots.robot import plot_robot_trajectory

                frames = np.asarray(rec.frames)
                truth = load_recording(rec.path).odometry
                plot_robot_trajectory(
                    np.array([truth.pose(f) for f in frames]), rec.ground_truth(), tracks,
                    np.array([rec.odometry.pose(f) for f in frames]), rec.rig.area,
                    path=args.plot, title=f"corridor, seed {seed}, 30 fps: point-cloud "
                    f"tracks (MOTA {m['mota']:.2f}, IDF1 {m['idf1']:.2f})")
        mota, idf1 = np.mean(scores, axis=0)
        print(f"{path} mean over seeds {args.seeds}: MOTA {mota:.3f} IDF1 {idf1:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
