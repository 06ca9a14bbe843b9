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
"""
from __future__ import annotations

import argparse
import time

import numpy as np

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


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--lengths", type=int, nargs="+", default=[5, 10, 20, 40])
    parser.add_argument("--people", type=int, default=4)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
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
