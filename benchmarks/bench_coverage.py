"""Coverage of map's (and batch's) reported covariances on realistic simulation
(issue 13, part 3), per covariance model and seed set.

Scene per seed: a realistic simulation (articulated people, furniture, depth noise)
of 5 people seen by 3 cameras, ``--frames`` frames tracked by ``map`` (or, with
``--batch``, the batch engine).  Each estimate is matched to the truth (Hungarian,
within 0.5 m) and its error priced by the covariance each model reports at the same
estimate:

- **views** (the default, :func:`bayestrack.models.tempering.view_covariance`): each
  camera's view of a person worth ``VIEW_PIXELS`` pixels, less the less of the
  person it shows;
- **single** (``MapConfig(view_pixels=None)``): the Laplace covariance widened by
  one factor per person (:func:`~bayestrack.models.tempering.shape_bias_covariance`,
  the model before);
- **laplace** (``MapConfig(effective_pixels=None)``): the plain Laplace covariance
  (the negative control).

Reported per seed set and model: matched people, the 50 % and 90 % ellipse coverage
(:func:`bayestrack.eval.ellipse_coverage`; the issue's bands are 0.42-0.58 and
0.85-0.95) and the mean NEES (2 when calibrated); and, per set, the ratio of the 90 %
to the median error radius (1.8 for a Gaussian).

    NUMBA_NUM_THREADS=1 python benchmarks/bench_coverage.py --sets 0-5 6-11 12-17 \\
        [--frames 4] [--size 188x120] [--batch]
"""
from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial.distance import cdist

from bayestrack.eval import ellipse_coverage
from bayestrack.inference.batch import BatchConfig, BatchEngine
from bayestrack.inference.map_engine import MapEngine
from bayestrack.models import SceneModel
from bayestrack.sim import SimulationConfig, build_scene

#: each model's changes to ``MapConfig``
MODELS = {"views": {}, "single": {"view_pixels": None}, "laplace": {"effective_pixels": None}}


def seed_range(text: str) -> list[int]:
    """``"0-5"`` -> [0, ..., 5]; ``"3"`` -> [3]."""
    lo, _, hi = text.partition("-")
    return list(range(int(lo), int(hi or lo) + 1))


def matched(scene, estimates):
    """``(errors (m, 2), [(frame, estimate row)])`` of the estimates matched to the
    truth (truth minus estimate)."""
    errors, rows = [], []
    for t, est in enumerate(estimates):
        _, xy, _ = scene.trajectories.frame(t)
        if not est.n or not len(xy):
            continue
        d = cdist(xy, est.positions)
        r, c = linear_sum_assignment(d)
        ok = d[r, c] < 0.5
        errors.append(xy[r[ok]] - est.positions[c[ok]])
        rows += [(t, k) for k in c[ok]]
    return (np.concatenate(errors) if errors else np.zeros((0, 2))), rows


def run_seed(seed: int, frames: int, size, batch: bool):
    """Errors and, per model, the matched covariances of one seed."""
    scene = build_scene(SimulationConfig(people=5, frames=frames, size=size, rgb=False),
                        rng=seed)
    model = SceneModel(scene.rig, backgrounds=[scene.background_measurement(i)
                                               for i in range(len(scene.rig))])
    obs = [model.observe([d.astype(float) for d in scene.render(t).depth])
           for t in range(frames)]
    if batch:
        engine = BatchEngine(model, BatchConfig())
        ests = list(engine.fit(obs))
        mapper = engine.map_engine
    else:
        mapper = MapEngine(model)
        ests = list(mapper.track(obs))
    errors, rows = matched(scene, ests)
    covs = {}
    base = mapper.config
    for name, change in MODELS.items():
        if not change:  # the engine's own report (batch's includes its smoothing)
            covs[name] = np.array([ests[t].covariances[k] for t, k in rows]).reshape(-1, 2, 2)
            continue
        mapper.config = replace(base, **change)
        try:
            per_frame = {t: mapper.covariances(obs[t], ests[t].state)[:, :2, :2]
                         for t in {t for t, _ in rows}}
        finally:
            mapper.config = base
        covs[name] = np.array([per_frame[t][k] for t, k in rows]).reshape(-1, 2, 2)
    return errors, covs


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sets", nargs="+", default=["0-5", "6-11", "12-17"],
                        help="seed sets, each 'lo-hi' (inclusive)")
    parser.add_argument("--frames", type=int, default=4)
    parser.add_argument("--size", default="188x120", help="WIDTHxHEIGHT")
    parser.add_argument("--batch", action="store_true", help="the batch engine, not map")
    args = parser.parse_args(argv)
    size = tuple(int(v) for v in args.size.split("x"))
    for text in args.sets:
        errors, covs = [], {name: [] for name in MODELS}
        for seed in seed_range(text):
            e, c = run_seed(seed, args.frames, size, args.batch)
            errors.append(e)
            for name in MODELS:
                covs[name].append(c[name])
        errors = np.concatenate(errors)
        radius = np.hypot(*errors.T)
        print(f"seeds {text} ({'batch' if args.batch else 'map'}, {len(errors)} people, "
              f"90 % / median error radius {np.quantile(radius, 0.9) / np.median(radius):.1f})")
        for name in MODELS:
            cov = ellipse_coverage(errors, np.concatenate(covs[name]))
            print(f"  {name:>8}: 50 % {cov['ellipse_coverage_50']:.2f}  90 % "
                  f"{cov['ellipse_coverage_90']:.2f}  mean NEES {cov['mean_nees']:.3g}",
                  flush=True)


if __name__ == "__main__":
    main()
