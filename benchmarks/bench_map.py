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

``--against DIR`` times the default warm path of the code in ``DIR`` (e.g. an export
of main: ``git archive main | tar -x -C DIR``) against this tree's, in alternating
subprocesses (``--rounds`` of each, each frame's time the minimum over its repeats),
and prints both lines and the ratio of their medians per round: on a shared machine
only such same-run ratios mean anything.  ``--clock cpu`` times frames by the
process's CPU time instead of the wall clock: on a machine whose cores are shared
with other jobs the wall clock also counts the time the process waited for a core
(with NUMBA_NUM_THREADS=1 the process's CPU time is the frame's work).  Each subprocess imports ``bayestrack`` from
its tree and this file's scenes, so both time the same frames.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np

from bayestrack.inference.map_engine import MapConfig, MapEngine
from bayestrack.models import SceneModel
from bayestrack.render import render_depth
from common import crowd, reference_rig

#: the clock frames are timed with (``--clock``)
CLOCKS = {"wall": time.perf_counter, "cpu": time.process_time}
clock = CLOCKS["wall"]


def frames(rig, model, rng, n_people=10, n_frames=30, speed=0.12):
    X = crowd(rng, n_people, rig.area)
    heading = rng.uniform(0, 2 * np.pi, n_people)
    out = []
    for _ in range(n_frames):
        heading += rng.normal(0, 0.15, n_people)
        previous = X
        X = X + speed * np.c_[np.cos(heading), np.sin(heading)]
        lo = np.array([rig.area.xmin + 0.4, rig.area.ymin + 0.4])
        hi = np.array([rig.area.xmax - 0.4, rig.area.ymax - 0.4])
        bounce = (X < lo) | (X > hi)
        heading = np.where(bounce.any(axis=1), heading + np.pi, heading)
        X = _apart(np.clip(X, lo, hi), previous, heading)
        depths = render_depth(rig, model.shape, X)
        depths = [np.where(d > 0, d, np.minimum(c.ground_depth(), 10.0))
                  + rng.normal(0, 0.02, d.shape) for d, c in zip(depths, rig.cameras)]
        out.append((X.copy(), model.observe(depths)))
    return out


def _apart(X, previous, heading, separation: float = 0.5) -> np.ndarray:
    """``X`` with anyone who would come within ``separation`` of someone kept where
    they were (``previous``, whose people are that far apart) and turned back
    (``heading``, in place).  Walking through each other, two people stood 0.24 m
    apart, inside each other's bodies, in most cold-start frames: one person then
    explained both and the count's tenth went wherever, 4-7 m off."""
    X = X.copy()
    for _ in range(len(X)):
        d = np.hypot(X[:, None, 0] - X[None, :, 0], X[:, None, 1] - X[None, :, 1])
        np.fill_diagonal(d, np.inf)
        close = d.min(axis=1) < separation
        if not close.any():
            break
        X[close] = previous[close]
        heading[close] += np.pi
    return X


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
            t0 = clock()
            est = engine.fit(obs, 10, init=init)
            times.append(clock() - t0)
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
            t0 = clock()
            est = engine.fit(obs, 10)
            times.append(clock() - t0)
            errors.append(_error(est, X))
        times = np.array(times)
        best = times if best is None else np.minimum(best, times)
    return best, np.array(errors)


DEFAULT = "warm, person steps, 1 level (default)"


def _summary(name, t, e, it=None) -> str:
    rounds = "" if it is None else f", rounds median {np.median(it):.0f}"
    return (f"  {name}: median {1000 * np.median(t):.1f} ms/frame (mean "
            f"{1000 * np.mean(t):.1f}, p90 {1000 * np.quantile(t, 0.9):.1f}){rounds}; "
            f"worst error per frame median {100 * np.median(e):.2f} cm, "
            f"frames with an error > 3 cm {100 * np.mean(e > 0.03):.1f}%")


def default_only(repeats: int, seeds) -> dict:
    """The default warm path alone: per-frame times, worst errors and rounds."""
    rig = reference_rig()
    model = SceneModel(rig)
    seqs = [frames(rig, model, np.random.default_rng(s)) for s in seeds]
    engine = MapEngine(model)
    engine.fit(seqs[0][0][1], 10)  # compile
    runs = [warm_run(engine, seq, repeats) for seq in seqs]
    return {key: np.concatenate([r[i] for r in runs]).tolist()
            for i, key in enumerate(("times", "errors", "rounds"))}


def against(base: str, rounds: int, repeats: int, seeds, clock_name: str = "wall") -> None:
    """This tree's default warm path against ``base``'s, alternating subprocesses."""
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    trees = {"base": os.path.abspath(base), "this": here}
    seed_arg = ",".join(str(s) for s in seeds)
    print(f"default warm path, this tree ({here}) against {trees['base']}: {rounds} rounds "
          f"of alternating subprocesses, seeds {seed_arg}, each frame the min over "
          f"{repeats} repeats, {clock_name} clock (NUMBA_NUM_THREADS="
          f"{os.environ.get('NUMBA_NUM_THREADS', 'unset')})")
    got = {name: [] for name in trees}
    ratios = []
    for rnd in range(rounds):
        for name in (("base", "this") if rnd % 2 == 0 else ("this", "base")):
            env = dict(os.environ, PYTHONPATH=trees[name])
            out = subprocess.run([sys.executable, os.path.abspath(__file__), "--default-only",
                                  "--repeats", str(repeats), "--seeds", seed_arg,
                                  "--clock", clock_name],
                                 env=env, check=True, capture_output=True, text=True).stdout
            got[name].append(json.loads(out.strip().splitlines()[-1]))
        med = {name: np.median(got[name][-1]["times"]) for name in trees}
        ratios.append(med["base"] / med["this"])
        print(f"  round {rnd + 1}: base {1000 * med['base']:.1f} ms, this "
              f"{1000 * med['this']:.1f} ms, base / this {ratios[-1]:.2f}x")
    for name in trees:
        t = np.min([g["times"] for g in got[name]], axis=0)  # each frame's min over rounds
        print(_summary(f"{name} ({trees[name]})", t, np.array(got[name][0]["errors"]),
                       got[name][0]["rounds"]))
    print(f"  base / this: median over rounds {np.median(ratios):.2f}x "
          f"(range {min(ratios):.2f}-{max(ratios):.2f}); load average "
          f"{os.getloadavg()[0]:.1f} at end")


def main(repeats: int = 3, seeds=(0, 1, 2)):
    rig = reference_rig()
    model = SceneModel(rig)
    seqs = [frames(rig, model, np.random.default_rng(s)) for s in seeds]
    engines = {
        DEFAULT: MapEngine(model),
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
          f"{repeats} repeats of each frame ({clock.__name__}); load average {load:.1f} at "
          "start")
    warm_med = {}
    for name, engine in engines.items():
        runs = [warm_run(engine, seq, repeats) for seq in seqs]
        t = np.concatenate([r[0] for r in runs])
        e = np.concatenate([r[1] for r in runs])
        it = np.concatenate([r[2] for r in runs])
        warm_med[name] = 1000 * np.median(t)
        print(_summary(name, t, e, it))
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
    default = warm_med[DEFAULT]
    plain = "cold start, pyramid, no girth fit (girths=None)"
    print(f"  ratio cold (no pyramid) / warm default: "
          f"{warm_med['cold start, no pyramid'] / default:.1f}x; previous default / default: "
          f"{warm_med['warm, joint dogleg, no pyramid (previous default)'] / default:.1f}x "
          f"(target warm <= 30 ms); cold with / without the girth fit: "
          f"{warm_med['cold start, pyramid'] / warm_med[plain]:.2f}x; load average "
          f"{os.getloadavg()[0]:.1f} at end")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3, help="repeats per frame (min taken)")
    ap.add_argument("--seeds", default="0,1,2", help="sequences' seeds, comma-separated")
    ap.add_argument("--against", metavar="DIR",
                    help="time the default warm path against the code in DIR")
    ap.add_argument("--rounds", type=int, default=4, help="alternating rounds of --against")
    ap.add_argument("--default-only", action="store_true",
                    help="time the default warm path alone; print its figures as JSON")
    ap.add_argument("--clock", choices=sorted(CLOCKS), default="wall",
                    help="time frames by the wall clock or the process's CPU time")
    args = ap.parse_args()
    clock = CLOCKS[args.clock]
    seeds = tuple(int(s) for s in args.seeds.split(","))
    if args.default_only:
        print(json.dumps(default_only(args.repeats, seeds)))
    elif args.against:
        against(args.against, args.rounds, args.repeats, seeds, args.clock)
    else:
        main(args.repeats, seeds)
