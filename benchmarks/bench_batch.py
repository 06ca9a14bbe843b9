"""Batch MAP (``batch`` method): time per frame against sequence length.

One realistic simulation (default :class:`~bayestrack.sim.SimulationConfig`:
articulated walkers, furniture, sensor noise; 4 people, 3 cameras at 188x120) of the
longest length; each run fits its first T frames with the count known.  The table
gives, per T, the time per frame of the whole fit, of its per-frame MAP
initialisation and of the joint refinement (the rest), each as a ratio to the
shortest sequence's, all measured in the same run.  The sequence objective's normal
equations are banded (the default joint dogleg factorises them by sparse LU; the
person solver sweeps the frames), so the time per frame
should not grow with T (ratio about 1, or below: the first frame's cold start, a
full pyramid from the occupancy peaks, is shared by fewer frames in a short
sequence).  Run with NUMBA_NUM_THREADS=1; the machine may be shared, so each time is
the minimum over ``--repeats``.

Measured (seed 0, 4 people, --repeats 1, a shared machine; the default joint dogleg
on the acceleration prior, the initialisation with map's girth fit): ms per frame
382, 342, 309, 221 at T = 5, 10, 20, 40 (ratios 1.00, 0.90, 0.81, 0.58); the joint
refinement alone 117, 118, 110, 49 (1.00, 1.00, 0.94, 0.42).

    python benchmarks/bench_batch.py [--lengths 5 10 20 40] [--people 4] [--repeats 2]

Accuracy (issue 14.5: batch's MOTP at least 15 % under per-frame MAP's, no more
identity switches), ``--accuracy SEED [SEED ...]``: per seed, a realistic sequence of
``--frames`` frames (20) with ``--people`` people, tracked by per-frame MAP and by
batch started from it, the count known; MOTA, MOTP and identity switches of both,
batch's MOTP as a fraction of map's, and pooled over the seeds.  The test
(``tests/test_batch_engine.py``) asserts it on seeds 0-3 with 4 people, the seeds the
acceleration prior was chosen on; held out, 5 people:

    python benchmarks/bench_batch.py --accuracy 4 5 6 7 8 9 10 11 --people 5
"""
from __future__ import annotations

import argparse
import time

import numpy as np
import pandas as pd

from bayestrack.inference.batch import BatchEngine
from bayestrack.models import SceneModel
from bayestrack.sim import SimulationConfig, build_scene


def observations(people: int, frames: int, size=(188, 120), seed: int = 0):
    scene = build_scene(SimulationConfig(people=people, frames=frames, size=size, rgb=False),
                        rng=seed)
    model = SceneModel(scene.rig, backgrounds=[scene.background_measurement(i)
                                               for i in range(len(scene.rig))])
    return model, [model.observe([d.astype(float) for d in scene.render(t).depth])
                   for t in range(frames)]


def timed_fit(model, obs, people: int) -> tuple[float, float]:
    """``(whole fit, initialisation)`` seconds of one batch fit of ``obs``."""
    engine = BatchEngine(model)
    start = time.perf_counter()
    engine.initialise(list(enumerate(obs)), people)
    init = time.perf_counter() - start
    engine = BatchEngine(model)  # a fresh engine: the fit initialises again itself
    start = time.perf_counter()
    engine.fit(obs, people)
    return time.perf_counter() - start, init


def accuracy(seeds, people: int, frames: int) -> None:
    """Print per-frame MAP's and batch's CLEAR MOT figures per seed and pooled."""
    from bayestrack.eval.mot import evaluate_tracks
    from bayestrack.inference.map_engine import MapEngine

    def mot(scene, estimates):
        rows = [{"frame": t, **r} for t, e in enumerate(estimates) for r in e.track_rows()]
        return evaluate_tracks(scene.ground_truth(), pd.DataFrame(rows), frames=range(frames))

    print(f"batch against per-frame map, {people} people, {frames} frames, 3 cameras at "
          "188x120, realistic simulation, the count known")
    print(f"{'seed':>4} {'map MOTA':>8} {'MOTP cm':>7} {'sw':>3} {'batch MOTA':>10} "
          f"{'MOTP cm':>7} {'sw':>3} {'batch/map':>9}")
    sums = np.zeros(2)
    for seed in seeds:
        scene = build_scene(SimulationConfig(people=people, frames=frames, size=(188, 120),
                                             rgb=False), rng=seed)
        model = SceneModel(scene.rig, backgrounds=[scene.background_measurement(i)
                                                   for i in range(len(scene.rig))])
        obs = [model.observe([d.astype(float) for d in scene.render(t).depth])
               for t in range(frames)]
        per_frame = list(MapEngine(model).track(obs, people))
        batch = BatchEngine(model).fit(obs, people, initial=per_frame).estimates
        a, b = mot(scene, per_frame), mot(scene, batch)
        sums += a["motp"], b["motp"]
        print(f"{seed:>4} {a['mota']:>8.3f} {100 * a['motp']:>7.2f} {a['num_switches']:>3} "
              f"{b['mota']:>10.3f} {100 * b['motp']:>7.2f} {b['num_switches']:>3} "
              f"{b['motp'] / a['motp']:>9.2f}", flush=True)
    print(f"pooled MOTP: batch {sums[1] / sums[0]:.2f} of map's (target <= 0.85)")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--lengths", type=int, nargs="+", default=[5, 10, 20, 40])
    parser.add_argument("--people", type=int, default=4)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--accuracy", type=int, nargs="+", metavar="SEED",
                        help="compare batch's accuracy with per-frame map's on these seeds")
    parser.add_argument("--frames", type=int, default=20)
    args = parser.parse_args(argv)
    if args.accuracy:
        accuracy(args.accuracy, args.people, args.frames)
        return
    lengths = sorted(args.lengths)
    model, obs = observations(args.people, lengths[-1], seed=args.seed)
    timed_fit(model, obs[:2], args.people)  # compile
    rows = []
    for T in lengths:
        runs = [timed_fit(model, obs[:T], args.people) for _ in range(args.repeats)]
        total = min(r[0] for r in runs)
        init = min(r[1] for r in runs)
        rows.append((T, total / T, init / T, max(total - init, 0.0) / T))
    base = rows[0]
    print(f"batch MAP, {args.people} people, 3 cameras at 188x120, realistic simulation "
          f"(seed {args.seed}); ms per frame, and ratio to T = {base[0]}")
    print(f"{'T':>4} {'total':>9} {'ratio':>6} {'init':>9} {'ratio':>6} {'joint':>9} "
          f"{'ratio':>6}")
    for T, tot, ini, joint in rows:
        print(f"{T:>4} {1e3 * tot:>9.1f} {tot / base[1]:>6.2f} {1e3 * ini:>9.1f} "
              f"{ini / base[2]:>6.2f} {1e3 * joint:>9.1f} "
              f"{joint / base[3] if base[3] > 0 else np.nan:>6.2f}")


if __name__ == "__main__":
    main()
