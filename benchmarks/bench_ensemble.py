"""Speed, convergence and calibration of ``track --method ensemble`` with the command
line's defaults (issues 21 and 14), against map and the joint sampler in the same run.

Scene: a realistic simulation (articulated people, furniture, depth noise) of 5
people seen by 3 cameras, one frame per seed, the count left to the engine (map's, as
on the command line).  Runs, each the ensemble method's settings with the ``--set``
keys shown:

- **default**: the method's defaults (map's model, the robust loss: the blocked
  sampler on the Gaussian likelihood of the pixels map's estimate explains, tempered
  by the sampled posterior's shape-bias factor, likelihood and prior);
- **gaussian** (``model.observation.loss=gaussian``): the paper's loss, sampled as it
  is (the method's default before it took map's model);
- **level 1**, **level 0** (``engine.level=1``, ``0``): sampled at half or full
  resolution instead of the automatic pyramid level;
- **max_width 100** (``engine.max_width=100``): the automatic level of cameras at most
  100 pixels wide, the default before (level 2 for 376 x 240 cameras, 1 for 188 x 120);
- **n_eff_0.1** (``engine.effective_pixels=0.1``): the shape-bias tempering with an
  ``n_eff`` calibrated on the ensemble's own coverage instead of map's 0.03;
- **untempered** (``engine.effective_pixels=None``): the coverage's negative control
  (its ellipses must not cover);
- **joint** (``engine.scheme=joint``): emcee on the whole configuration, the sampler
  before, on the same model;
- **before** (``model.observation.loss=robust model.prior.beta=1.0
  engine.scheme=joint``): what ``track --method ensemble`` ran before issue 21.

Reported per run: seconds per frame (the whole engine, map's fit included) and their
ratio to map's in the same run, the smallest effective sample size over the
coordinates, ESS per second and its ratio to "joint" of the same seed, the distance
of each reported posterior mean (as ``track`` writes it) to map's estimate (the
reference the walkers started at), and
per coordinate (x, y, height) the largest |mean - map| in centimetres and in posterior
sds; over the seeds, per coordinate, the median |mean - map|, |mode - map| (the
marginal's peak) and mean - median, in sds, and, pooled, the distance of the
reported positions (map's estimate, the posterior means) to the truth and the 50 % and
90 % ellipse coverage of the true positions (map's too, its per-view covariance; and
"as sampled", each run's draws before they are weighed by view, ``engine.views``).

    NUMBA_NUM_THREADS=1 python benchmarks/bench_ensemble.py [seeds] [WIDTHxHEIGHT] \\
        [joint seeds] [runs]

``joint seeds`` (default: all) limits the slow joint runs ("joint", "before") to the
first few seeds; ``runs`` is a comma-separated subset of the names above.
"""
from __future__ import annotations

import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.stats import gaussian_kde

from bayestrack.eval import ellipse_coverage
from bayestrack.io import load_recording
from bayestrack.methods import get_method
from bayestrack.sim import SimulationConfig, simulate

#: each run's ``--set`` keys on top of the ensemble method's defaults
RUNS = {"default": {}, "gaussian": {"model.observation.loss": "gaussian"},
        "level 1": {"engine.level": 1}, "level 0": {"engine.level": 0},
        "max_width 100": {"engine.max_width": 100},
        "n_eff_0.1": {"engine.effective_pixels": 0.1},
        "untempered": {"engine.effective_pixels": None},
        "joint": {"engine.scheme": "joint"},
        "before": {"model.observation.loss": "robust", "model.prior.beta": 1.0,
                   "engine.scheme": "joint"}}
SLOW = ("joint", "before")


def timed(method, rec, frame, settings, seed):
    """``(seconds, estimate)`` of one frame with ``settings``, the count the engine's."""
    engine = method.build(rec, settings, rng=seed)
    t = time.perf_counter()
    est = next(iter(engine.run([frame])))
    return time.perf_counter() - t, est


def truth_errors(rec, frame, positions):
    gt = rec.ground_truth()
    truth = gt[gt.frame == frame][["x", "y"]].to_numpy()
    i, j = linear_sum_assignment(np.linalg.norm(truth[:, None] - positions[None], axis=2))
    return truth[i] - positions[j], j


def marginal_modes(samples: np.ndarray) -> np.ndarray:
    """(n, d) the mode of each coordinate's marginal (the peak of a Gaussian kernel
    density, Scott's bandwidth) of (S, n, d) draws."""
    out = np.empty(samples.shape[1:])
    for k in range(samples.shape[1]):
        for c in range(samples.shape[2]):
            x = samples[:, k, c]
            if np.ptp(x) == 0:
                out[k, c] = x[0]
                continue
            grid = np.linspace(x.min(), x.max(), 512)
            out[k, c] = grid[np.argmax(gaussian_kde(x)(grid))]
    return out


def main(seeds, size=(188, 120), joint_seeds=None, runs=tuple(RUNS)):
    ens, mapm = get_method("ensemble"), get_method("map")
    rows = []
    pooled = defaultdict(lambda: ([], []))
    joint_seeds = seeds if joint_seeds is None else seeds[:joint_seeds]
    with tempfile.TemporaryDirectory() as tmp:
        for seed in seeds:
            path = Path(tmp) / f"rec{seed}"
            simulate(path, SimulationConfig(people=5, frames=1, rgb=False, size=size), rng=seed)
            rec = load_recording(path)
            frame = rec.frames[0]
            if seed == seeds[0]:  # numba's compilation (or cache load) is not timed
                timed(ens, rec, frame, ens.settings(**{"engine.sampler.min_ess": None,
                                                        "engine.sampler.burn_in": 2,
                                                        "engine.sampler.n_steps": 2}), seed)
            map_secs, map_est = timed(mapm, rec, frame, mapm.default_settings(), seed)
            e, j = truth_errors(rec, frame, map_est.positions)
            pooled["map"][0].append(e)
            pooled["map"][1].append(map_est.covariances[j])
            for name in runs:
                if name in SLOW and seed not in joint_seeds:
                    continue
                secs, est = timed(ens, rec, frame, ens.settings(**RUNS[name]), seed)
                res = est.posterior.result
                sd = np.sqrt(np.einsum("nii->ni", res.cov))
                off = np.abs(res.mean - res.reference)
                # the reported mean (on the robust loss the draws are mapped about map's
                # estimate, so it is nearer than the sampled one, ``off``)
                dist = np.hypot(*(est.positions - res.reference[:, :2]).T)
                e, j = truth_errors(rec, frame, est.positions)
                pooled[name][0].append(e)
                pooled[name][1].append(est.covariances[j])
                if est.posterior.diagnostics.get("views"):  # the draws before the mapping
                    pooled[name + " as sampled"][0].append(e)
                    pooled[name + " as sampled"][1].append(res.cov[j][:, :2, :2])
                mode, median = marginal_modes(res.samples), np.median(res.samples, axis=0)
                rows.append(dict(seed=seed, name=name, secs=secs, ratio_map=secs / map_secs,
                                 ess=res.min_ess, ess_s=res.min_ess / secs,
                                 dist=dist, off=off, off_sd=off / sd, mc=sd / np.sqrt(res.ess),
                                 mode_sd=np.abs(mode - res.reference) / sd,
                                 skew_sd=(res.mean - median) / sd,
                                 n=len(res.mean), steps=res.steps))
                print(f"seed {seed} {name:>10}: n {len(res.mean)} {secs:6.2f} s "
                      f"({secs / map_secs:5.0f} x map's {map_secs:.2f} s)  steps {res.steps:5d}  "
                      f"min ESS {res.min_ess:6.1f}  ESS/s {res.min_ess / secs:7.2f}  "
                      f"|mean - map| median {100 * np.median(dist):.1f} max "
                      f"{100 * dist.max():.1f} cm; per x, y, h max "
                      f"{np.round(100 * off.max(axis=0), 1)} cm = "
                      f"{np.round((off / sd).max(axis=0), 2)} sd; MC error "
                      f"{np.round(100 * np.median(sd / np.sqrt(res.ess), axis=0), 2)} cm",
                      flush=True)
    print("\nmedian over seeds (|mean - map| over people), coverage pooled:")
    for name in pooled:
        cov = ellipse_coverage(np.concatenate(pooled[name][0]), np.concatenate(pooled[name][1]))
        sel = [r for r in rows if r["name"] == name]
        line = ""
        if sel:
            base = {r["seed"]: r["ess_s"] for r in rows if r["name"] == "joint"}
            ratio = [r["ess_s"] / base[r["seed"]] for r in sel if r["seed"] in base]
            dist = np.concatenate([r["dist"] for r in sel])
            off_sd = np.concatenate([r["off_sd"] for r in sel])
            mode_sd = np.concatenate([r["mode_sd"] for r in sel])
            skew_sd = np.concatenate([r["skew_sd"] for r in sel])
            line = (f"{np.median([r['secs'] for r in sel]):6.2f} s/frame "
                    f"({np.median([r['ratio_map'] for r in sel]):.0f} x map)  "
                    f"min ESS {min(r['ess'] for r in sel):6.1f}-{max(r['ess'] for r in sel):6.1f}  "
                    f"ESS/s x{np.median(ratio) if ratio else np.nan:.1f} joint  "
                    f"|mean - map| median {100 * np.median(dist):.1f} cm, "
                    f"mean {100 * dist.mean():.1f} cm, "
                    f"{np.mean(dist < 0.01):.2f} within 1 cm, max {100 * dist.max():.1f} cm; "
                    f"per x, y, h: median |mean - map| / sd "
                    f"{np.round(np.median(off_sd, axis=0), 2)}, |mode - map| / sd "
                    f"{np.round(np.median(mode_sd, axis=0), 2)}, (mean - median) / sd "
                    f"{np.round(np.median(skew_sd, axis=0), 2)}  ")
        err = 100 * np.linalg.norm(np.concatenate(pooled[name][0]), axis=1)
        print(f"{name:>21}: {line}error to the truth median {np.median(err):.1f} cm, "
              f"mean {err.mean():.1f} cm  coverage 50 % {cov['ellipse_coverage_50']:.2f} 90 % "
              f"{cov['ellipse_coverage_90']:.2f} ({cov['num_calibration_pairs']} people)  "
              f"NEES {cov['mean_nees']:.2f}", flush=True)


if __name__ == "__main__":
    main([int(s) for s in sys.argv[1].split(",")] if len(sys.argv) > 1 else [0, 1, 2],
         tuple(int(v) for v in sys.argv[2].split("x")) if len(sys.argv) > 2 else (188, 120),
         int(sys.argv[3]) if len(sys.argv) > 3 else None,
         tuple(sys.argv[4].split(",")) if len(sys.argv) > 4 else tuple(RUNS))
