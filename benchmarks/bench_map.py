"""Per-frame MAP (``map`` method): time per frame, warm-started, for 10 people seen by
3 cameras at 376x240, against a cold start (occupancy peaks, full resolution only, no
pyramid) and the previous default (joint dogleg at full resolution) measured in the
same run.  Run with NUMBA_NUM_THREADS=1 (one core); the machine may be shared, so each
frame's time is the minimum over repeats.

A walking crowd: each frame's people are the previous frame's moved by ~0.12 m
(1.2 m/s at 10 fps) in a smoothly turning direction; the warm start is the previous
frame's MAP state (positions and heights) moved on at its last velocity (what
tracking does; positions alone would have their heights read from the data, which
for a person mostly hidden in every view is the height range's floor).  A cold start also
fits the girth (``MapConfig.girths``), a warm one keeps it; the cold start without
that fit is timed too.
"""
from __future__ import annotations

import time

import numpy as np

from bayestrack.inference.map_engine import MapConfig, MapEngine
from bayestrack.models import SceneModel
from bayestrack.render import render_depth
from common import crowd, reference_rig


def frames(rig, model, rng, n_people=10, n_frames=30, speed=0.12):
    X = crowd(rng, n_people, rig.area)
    heading = rng.uniform(0, 2 * np.pi, n_people)
    out = []
    for _ in range(n_frames):
        heading += rng.normal(0, 0.15, n_people)
        X = X + speed * np.c_[np.cos(heading), np.sin(heading)]
        lo = np.array([rig.area.xmin + 0.4, rig.area.ymin + 0.4])
        hi = np.array([rig.area.xmax - 0.4, rig.area.ymax - 0.4])
        bounce = (X < lo) | (X > hi)
        heading = np.where(bounce.any(axis=1), heading + np.pi, heading)
        X = np.clip(X, lo, hi)
        depths = render_depth(rig, model.shape, X)
        depths = [np.where(d > 0, d, np.minimum(c.ground_depth(), 10.0))
                  + rng.normal(0, 0.02, d.shape) for d, c in zip(depths, rig.cameras)]
        out.append((X.copy(), model.observe(depths)))
    return out


def _error(est, X) -> float:
    """Worst distance (m) between the truth and the estimate, matched by assignment
    (inf when people are missing)."""
    from scipy.optimize import linear_sum_assignment
    from scipy.spatial.distance import cdist

    d = cdist(X, est.positions)
    r, c = linear_sum_assignment(d)
    return float(np.max(d[r, c])) if len(r) == len(X) else np.inf


def warm_run(engine, seq, repeats):
    """Per-frame times (min over ``repeats``), worst errors and iterations of a
    warm-started pass (the previous frame's MAP moved on at its last velocity)."""
    first = engine.fit(seq[0][1], 10)
    best = None
    for _ in range(repeats):
        times, errors, its = [], [], []
        prev, prev2 = first.state, None
        for X, obs in seq[1:]:
            init = prev.copy()
            if prev2 is not None and len(prev2) == len(prev):  # positions moved on
                init[:, :2] += prev[:, :2] - prev2[:, :2]
            t0 = time.perf_counter()
            est = engine.fit(obs, 10, init=init)
            times.append(time.perf_counter() - t0)
            errors.append(_error(est, X))
            its.append(est.iterations)
            prev2, prev = prev, est.state  # link by order: slots are kept
        times = np.array(times)
        best = times if best is None else np.minimum(best, times)
    return best, np.array(errors), np.array(its)


def cold_run(engine, seq, repeats):
    best = None
    for _ in range(repeats):
        times, errors = [], []
        for X, obs in seq:
            t0 = time.perf_counter()
            est = engine.fit(obs, 10)
            times.append(time.perf_counter() - t0)
            errors.append(_error(est, X))
        times = np.array(times)
        best = times if best is None else np.minimum(best, times)
    return best, np.array(errors)


def main(repeats: int = 3, seeds=(0, 1, 2)):
    import os

    rig = reference_rig()
    model = SceneModel(rig)
    seqs = [frames(rig, model, np.random.default_rng(s)) for s in seeds]
    engines = {
        "warm, person steps, 1 level (default)": MapEngine(model),
        "warm, person steps + 2 joint dogleg iterations (polish=2)":
            MapEngine(model, MapConfig(polish=2)),
        "warm, joint dogleg, no pyramid (previous default)":
            MapEngine(model, MapConfig(solver="dogleg", warm_levels=0)),
    }
    cold = MapEngine(model, MapConfig(levels=0))
    cold_pyr = MapEngine(model)
    cold_plain = MapEngine(model, MapConfig(girths=None))
    for e in (*engines.values(), cold, cold_pyr, cold_plain):  # compile
        e.fit(seqs[0][0][1], 10)
    load = os.getloadavg()[0]
    print("per-frame MAP, 10 people, 3 cameras at 376x240, one thread "
          f"(NUMBA_NUM_THREADS={os.environ.get('NUMBA_NUM_THREADS', 'unset')}); "
          f"{len(seeds)} sequences x {len(seqs[0])} frames; times are the min over "
          f"{repeats} repeats of each frame; load average {load:.1f} at start")
    warm_med = {}
    for name, engine in engines.items():
        runs = [warm_run(engine, seq, repeats) for seq in seqs]
        t = np.concatenate([r[0] for r in runs])
        e = np.concatenate([r[1] for r in runs])
        it = np.concatenate([r[2] for r in runs])
        warm_med[name] = 1000 * np.median(t)
        print(f"  {name}: median {1000 * np.median(t):.1f} ms/frame (mean "
              f"{1000 * np.mean(t):.1f}, p90 {1000 * np.quantile(t, 0.9):.1f}), rounds median "
              f"{np.median(it):.0f}; worst error per frame median {100 * np.median(e):.2f} cm, "
              f"frames with an error > 3 cm {100 * np.mean(e > 0.03):.1f}%")
    for name, engine in (("cold start, no pyramid", cold),
                         ("cold start, pyramid", cold_pyr),
                         ("cold start, pyramid, no girth fit (girths=None)", cold_plain)):
        runs = [cold_run(engine, seq, repeats) for seq in seqs]
        t = np.concatenate([r[0] for r in runs])
        e = np.concatenate([r[1] for r in runs])
        warm_med[name] = 1000 * np.median(t)
        print(f"  {name}: median {1000 * np.median(t):.1f} ms/frame; worst error per "
              f"frame median {100 * np.median(e):.2f} cm, frames with an error > 3 cm "
              f"{100 * np.mean(e > 0.03):.1f}%")
    default = warm_med["warm, person steps, 1 level (default)"]
    plain = "cold start, pyramid, no girth fit (girths=None)"
    print(f"  ratio cold (no pyramid) / warm default: "
          f"{warm_med['cold start, no pyramid'] / default:.1f}x; previous default / default: "
          f"{warm_med['warm, joint dogleg, no pyramid (previous default)'] / default:.1f}x "
          f"(target warm <= 30 ms); cold with / without the girth fit: "
          f"{warm_med['cold start, pyramid'] / warm_med[plain]:.2f}x; load average "
          f"{os.getloadavg()[0]:.1f} at end")


if __name__ == "__main__":
    main()
