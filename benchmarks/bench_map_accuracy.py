"""Accuracy of map's warm-started tracking on the realistic simulator (articulated
people, furniture, depth noise; the project's default ``SimulationConfig``), per seed,
so that a change to the solver can be shown to lose no accuracy against another
tree's code (issue 17: "per-frame MAP, warm: <= 15 ms, with no loss of accuracy").

Per seed: ``--people`` people seen by 3 cameras at ``--size``, ``--frames`` frames
tracked by :meth:`MapEngine.track` with the count known (the first frame cold, the
rest warm).  Reported per seed and pooled: MOTA, MOTP (cm), the worst error per frame
(median, cm; the truth matched to the estimate by assignment), the share of frames
whose worst error is over 3 cm (and 5 cm), and the 50 % / 90 % ellipse coverage of
the reported covariances (:func:`bayestrack.eval.ellipse_coverage` over the matched
people).

``--against DIR`` runs the code in ``DIR`` (e.g. an export of main) on the same seeds
in a subprocess and prints both, with the per-seed paired differences (this minus
base): their mean and its standard error over the seeds is how a difference is set
against the seeds' spread.  The figures are deterministic (the MAP is), so one run
per tree suffices.  ``--set NAME=VALUE`` changes this tree's ``MapConfig`` (to try a
setting against the defaults).  A change that should not matter sets the noise: main
with ``xtol=0.0011`` for 0.001 moved the pooled 50 % coverage by -0.024 +- 0.011 on
seeds 10-24 (MOTP, MOTA and the worst errors within their standard errors).

    NUMBA_NUM_THREADS=1 python benchmarks/bench_map_accuracy.py --seeds 10-19 \\
        [--against /tmp/base] [--people 8] [--frames 20] [--size 376x240] \\
        [--set warm_levels=0 xtol=0.003]
"""
from __future__ import annotations

import argparse
import ast
import json
import os
import subprocess
import sys

import numpy as np
import pandas as pd
from scipy.optimize import linear_sum_assignment
from scipy.spatial.distance import cdist

#: the per-seed figures, in the order printed
FIGURES = ("mota", "motp_cm", "worst_median_cm", "over_3cm", "over_5cm", "cover50",
           "cover90")


def seed_list(text: str) -> list[int]:
    """``"0-3,7"`` -> [0, 1, 2, 3, 7]."""
    out = []
    for part in text.split(","):
        lo, _, hi = part.partition("-")
        out += list(range(int(lo), int(hi or lo) + 1))
    return out


def run_seed(seed: int, people: int, frames: int, size, settings=None) -> dict:
    """One seed's figures (and the raw per-frame errors, to pool); ``settings``
    changes :class:`MapConfig`'s defaults."""
    from bayestrack.eval import ellipse_coverage, evaluate_tracks, matched_errors
    from bayestrack.inference.map_engine import MapConfig, MapEngine
    from bayestrack.models import SceneModel
    from bayestrack.sim import SimulationConfig, build_scene

    scene = build_scene(SimulationConfig(people=people, frames=frames, size=size, rgb=False),
                        rng=seed)
    model = SceneModel(scene.rig, backgrounds=[scene.background_measurement(i)
                                               for i in range(len(scene.rig))])
    obs = [model.observe([d.astype(float) for d in scene.render(t).depth])
           for t in range(frames)]
    ests = list(MapEngine(model, MapConfig(**(settings or {}))).track(obs, people))
    rows = [{"frame": t, **r} for t, e in enumerate(ests) for r in e.track_rows()]
    mot = evaluate_tracks(scene.ground_truth(), pd.DataFrame(rows), frames=range(frames))
    truth = [scene.trajectories.frame(t)[1] for t in range(frames)]
    worst = []
    for xy, est in zip(truth, ests):
        d = cdist(xy, est.positions) if est.n else np.zeros((len(xy), 0))
        r, c = linear_sum_assignment(d)
        worst.append(float(np.max(d[r, c])) if len(r) == len(xy) else np.inf)
    errors, pairs = matched_errors(truth, ests)
    cov = np.array([ests[t].covariances[k] for t, k in pairs]).reshape(-1, 2, 2)
    inside = ellipse_coverage(errors, cov)
    worst = np.array(worst)
    return {"seed": seed, "mota": float(mot["mota"]), "motp_cm": 100 * float(mot["motp"]),
            "worst_median_cm": 100 * float(np.median(worst)),
            "over_3cm": float(np.mean(worst > 0.03)), "over_5cm": float(np.mean(worst > 0.05)),
            "cover50": inside["ellipse_coverage_50"], "cover90": inside["ellipse_coverage_90"],
            "worst": worst.tolist(), "pairs": len(errors),
            "in50": int(round(inside["ellipse_coverage_50"] * len(errors))),
            "in90": int(round(inside["ellipse_coverage_90"] * len(errors)))}


def pooled(runs: list[dict]) -> dict:
    """The figures over all seeds' frames and people (MOTA and MOTP: seeds' means)."""
    worst = np.concatenate([r["worst"] for r in runs])
    pairs = sum(r["pairs"] for r in runs)
    return {"mota": np.mean([r["mota"] for r in runs]),
            "motp_cm": np.mean([r["motp_cm"] for r in runs]),
            "worst_median_cm": 100 * np.median(worst), "over_3cm": np.mean(worst > 0.03),
            "over_5cm": np.mean(worst > 0.05),
            "cover50": sum(r["in50"] for r in runs) / pairs,
            "cover90": sum(r["in90"] for r in runs) / pairs}


def _line(name: str, fig: dict) -> str:
    return (f"  {name}: MOTA {fig['mota']:.3f}  MOTP {fig['motp_cm']:.2f} cm  worst/frame "
            f"median {fig['worst_median_cm']:.2f} cm  > 3 cm {100 * fig['over_3cm']:.0f}%, > 5 cm "
            f"{100 * fig['over_5cm']:.0f}%"
            f"  coverage 50 % {fig['cover50']:.3f}  90 % {fig['cover90']:.3f}")


def report(name: str, runs: list[dict]) -> None:
    print(f"{name}:")
    for r in runs:
        print(_line(f"seed {r['seed']:>3}", r))
    print(_line("pooled  ", pooled(runs)))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="10-19", help="seeds, e.g. '10-19' or '0-3,7'")
    ap.add_argument("--people", type=int, default=8)
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--size", default="376x240", help="WIDTHxHEIGHT")
    ap.add_argument("--against", metavar="DIR", help="compare with the code in DIR")
    ap.add_argument("--set", nargs="*", default=[], metavar="NAME=VALUE",
                    help="MapConfig settings of this tree's runs (Python literals)")
    ap.add_argument("--json", action="store_true", help="print this tree's runs as JSON")
    args = ap.parse_args(argv)
    settings = {k: ast.literal_eval(v) for k, v in (a.split("=", 1) for a in args.set)}
    size = tuple(int(v) for v in args.size.split("x"))
    seeds = seed_list(args.seeds)
    if args.json:
        print(json.dumps([run_seed(s, args.people, args.frames, size, settings)
                          for s in seeds]))
        return
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    trees = {"this": here} if not args.against else {"base": os.path.abspath(args.against),
                                                     "this": here}
    procs = {}
    for name, tree in trees.items():  # the trees' runs side by side: accuracy, not time
        cmd = [sys.executable, os.path.abspath(__file__), "--json", "--seeds", args.seeds,
               "--people", str(args.people), "--frames", str(args.frames), "--size", args.size]
        if name == "this" and args.set:
            cmd += ["--set", *args.set]
        procs[name] = subprocess.Popen(cmd, env=dict(os.environ, PYTHONPATH=tree),
                                       stdout=subprocess.PIPE, text=True)
    got = {}
    for name, p in procs.items():
        out, _ = p.communicate()
        if p.returncode:
            raise SystemExit(f"{name} ({trees[name]}) failed")
        got[name] = json.loads(out.strip().splitlines()[-1])
    print(f"map, warm tracking with the count known, realistic simulation: {args.people} "
          f"people, 3 cameras at {args.size}, {args.frames} frames, seeds {args.seeds}")
    for name, runs in got.items():
        report(f"{name} ({trees[name]})", runs)
    if "base" in got:
        print("this - base, per seed: mean (standard error over the seeds)")
        for f in FIGURES:
            diff = np.array([t[f] - b[f] for t, b in zip(got["this"], got["base"])])
            se = diff.std(ddof=1) / np.sqrt(len(diff)) if len(diff) > 1 else np.nan
            spread = np.std([b[f] for b in got["base"]], ddof=1)
            print(f"  {f:>16}: {diff.mean():+.4f} ({se:.4f}); base's spread over seeds "
                  f"{spread:.4f}; seeds changed {int(np.sum(diff != 0))}/{len(diff)}")


if __name__ == "__main__":
    main()
