"""Effective samples per second and calibration of the ``ensemble`` engine (issue 21):
the blocked sampler against the joint one it replaced as the default, measured in the
same run, with emcee-style moves compared.

Scene: a realistic simulation (articulated people, furniture, depth noise) of 5
people seen by 3 cameras, one frame per seed; the posterior is the ``ensemble``
method's (the counting model, heights in the state) or map's (``map``: the Gaussian loss
the shape-bias factor was calibrated on), at the engine's sampling level.

- **joint** (the engine before): emcee on the whole configuration, walkers in the
  Laplace ball, batched likelihoods, the autocorrelation stop
  (``EnsembleTrackConfig(scheme="joint")``), its likelihood untempered;
- **blocked** (the default): person by person, each person's likelihood tempered by
  its shape-bias factor (:func:`~bayestrack.inference.ensemble.sample_blocked`), one
  row per ``BLOCK_MOVES`` entry;
- **blocked-untempered**: the same sampler without the tempering, the coverage's
  negative control (its ellipses must not cover).

Reported per run: seconds per frame (sampling only, map excluded), the smallest
effective sample size over the coordinates, ESS per second and its ratio to "joint"
of the same seed, the largest distance of a posterior mean to map's estimate, and,
pooled over the seeds, the 50 % and 90 % ellipse coverage of the true positions.

    NUMBA_NUM_THREADS=1 python benchmarks/bench_ensemble.py [seeds] [WIDTHxHEIGHT] \
        [joint seeds] [counting|map]

``joint seeds`` (default: all) limits the slow joint runs to the first few seeds.
"""
from __future__ import annotations

import sys
import tempfile
import time
from collections import defaultdict
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment

from bayestrack.eval import ellipse_coverage
from bayestrack.inference.ensemble import (BLOCK_MOVES, EnsembleAdapter, EnsembleConfig,
                                           EnsembleTrackConfig, laplace_covariance,
                                           sample_blocked, sample_positions)
from bayestrack.inference.map_engine import MapEngine
from bayestrack.io import load_recording
from bayestrack.models import COUNTING_MODEL, ModelSpec, SceneModel
from bayestrack.settings import apply_settings
from bayestrack.sim import SimulationConfig, simulate


#: the posteriors: the ensemble method's (counting model, robust loss) and map's
#: (ModelSpec's defaults, the Gaussian loss the shape-bias factor was calibrated on)
SPECS = {"counting": apply_settings(ModelSpec(), COUNTING_MODEL.items()), "map": ModelSpec()}


def scene(seed: int, root: Path, size=(188, 120), spec: str = "counting"):
    path = root / f"rec{seed}"
    simulate(path, SimulationConfig(people=5, frames=1, rgb=False, size=size), rng=seed)
    rec = load_recording(path)
    return rec, SceneModel.from_spec(rec, SPECS[spec])


def joint(model, frame, X, seed):
    adapter = EnsembleAdapter(model, EnsembleTrackConfig(scheme="joint"), rng=seed)
    lm, lo = adapter.level_problem(frame)
    t = time.perf_counter()
    cov = laplace_covariance(lm, lo, X)
    res = sample_positions(lm, lo, X, adapter.config.sampler, seed, cov=cov)
    return time.perf_counter() - t, res


def blocked(model, mapper, frame, est, seed, move, effective_pixels="default"):
    cfg = EnsembleTrackConfig(sampler=EnsembleConfig(block_move=move), scheme="blocked")
    if effective_pixels != "default":
        cfg = replace(cfg, effective_pixels=effective_pixels)
    adapter = EnsembleAdapter(model, cfg, rng=seed)
    lm, lo = adapter.level_problem(frame)
    t = time.perf_counter()
    cov, factors = adapter._blocked_tempering(mapper, frame, est.state, est)
    res = sample_blocked(lm, lo, est.state, cov, factors, cfg.sampler, seed, reach=cfg.reach)
    return time.perf_counter() - t, res


def truth_errors(rec, frame, mean):
    gt = rec.ground_truth()
    truth = gt[gt.frame == frame][["x", "y"]].to_numpy()
    i, j = linear_sum_assignment(np.linalg.norm(truth[:, None] - mean[None, :, :2], axis=2))
    return truth[i] - mean[j, :2], j


def main(seeds, size=(188, 120), joint_seeds=None, spec="counting"):
    rows = []
    pooled = defaultdict(lambda: ([], []))
    joint_seeds = seeds if joint_seeds is None else seeds[:joint_seeds]
    with tempfile.TemporaryDirectory() as tmp:
        for seed in seeds:
            rec, model = scene(seed, Path(tmp), size, spec)
            frame = rec.frames[0]
            mapper = MapEngine(model)
            est = mapper.fit(frame, people=5)
            if seed == seeds[0]:  # numba's compilation (or cache load) is not timed
                lm, lo = EnsembleAdapter(model).level_problem(frame)
                sample_blocked(lm, lo, est.state, np.tile(np.eye(3) * 1e-3, (5, 1, 1)), None,
                               EnsembleConfig(min_ess=None, burn_in=1, n_steps=1), seed)
            runs = {}
            if seed in joint_seeds:
                runs["joint"] = joint(model, frame, est.state, seed)
            for move in BLOCK_MOVES:
                runs[f"blocked {move}"] = blocked(model, mapper, frame, est, seed, move)
            runs["blocked-untempered"] = blocked(model, mapper, frame, est, seed, "de", None)
            base = runs["joint"][1].min_ess / runs["joint"][0] if "joint" in runs else np.nan
            for name, (secs, res) in runs.items():
                ess_s = res.min_ess / secs
                off = np.max(np.hypot(*(res.mean[:, :2] - est.positions).T))
                e, j = truth_errors(rec, frame, res.mean)
                pooled[name][0].append(e)
                pooled[name][1].append(res.cov[j, :2, :2])
                rows.append((seed, name, secs, res.min_ess, ess_s, ess_s / base, off))
                print(f"seed {seed} {name:>20}: {secs:6.2f} s  steps {res.steps:5d}  "
                      f"min ESS {res.min_ess:7.1f}  ESS/s {ess_s:8.2f}  x{ess_s / base:7.1f}  "
                      f"acceptance {res.acceptance:.2f}  |mean - map| <= {100 * off:.1f} cm",
                      flush=True)
    print("\nmedian over seeds, coverage pooled:")
    for name in pooled:
        sel = [r for r in rows if r[1] == name]
        cov = ellipse_coverage(np.concatenate(pooled[name][0]), np.concatenate(pooled[name][1]))
        print(f"{name:>20}: {np.median([r[2] for r in sel]):6.2f} s/frame  "
              f"min ESS {np.median([r[3] for r in sel]):7.1f}  "
              f"ESS/s {np.median([r[4] for r in sel]):8.2f}  "
              f"ratio x{np.median([r[5] for r in sel if np.isfinite(r[5])] or [np.nan]):.1f}  "
              f"|mean - map| median {100 * np.median([r[6] for r in sel]):.1f} cm  "
              f"coverage 50 % {cov['ellipse_coverage_50']:.2f} 90 % "
              f"{cov['ellipse_coverage_90']:.2f} ({cov['num_calibration_pairs']} people)"
              f"  NEES {cov['mean_nees']:.2f}")


if __name__ == "__main__":
    main([int(s) for s in sys.argv[1].split(",")] if len(sys.argv) > 1 else [0, 1, 2],
         tuple(int(v) for v in sys.argv[2].split("x")) if len(sys.argv) > 2 else (188, 120),
         int(sys.argv[3]) if len(sys.argv) > 3 else None,
         sys.argv[4] if len(sys.argv) > 4 else "counting")
