"""Coverage of map's (and batch's) reported covariances on realistic simulation
(issue 13, part 3), per covariance model and seed set.

Scene per seed: a realistic simulation (articulated people, furniture, depth noise)
of 5 people seen by 3 cameras, ``--frames`` frames tracked by ``map`` (or, with
``--batch``, the batch engine).  Each estimate is matched to the truth (Hungarian,
within 0.5 m) and its error priced by the covariance each model reports at the same
estimate:

- **views** (the default, :func:`bayestrack.models.tempering.view_covariance`): each
  camera's view of a person worth ``VIEW_PIXELS`` pixels (at a focal length of
  ``VIEW_FOCAL``, inversely proportional to it), less the less of the person it
  shows;
- **single** (``MapConfig(view_pixels=None)``): the Laplace covariance widened by
  one factor per person (:func:`~bayestrack.models.tempering.shape_bias_covariance`,
  the model before);
- **laplace** (``MapConfig(effective_pixels=None)``): the plain Laplace covariance
  (the negative control).

With ``--batch`` the views row is batch's report (map's per-frame covariances
smoothed over each track by the temporal prior), and "per frame" is map's at batch's
estimates.  Reported per seed set and model: matched people, the 50 % and 90 % ellipse coverage
(:func:`bayestrack.eval.ellipse_coverage`; the issue's bands are 0.42-0.58 and
0.85-0.95) and the mean NEES (2 when calibrated); and, per set, the ratio of the 90 %
to the median error radius (1.8 for a Gaussian).  ``--diagnose`` adds where the
single factor's normalised errors are heavy-tailed: the share of the variance of
their log between people, error and coverage by how many cameras' images hold the
person's head, and the rank correlation of the NEES with the border and unhidden
shares of :meth:`~bayestrack.inference.map_engine.MapEngine.view_information` and
the depth residual's reduced chi-square over the silhouette.

    NUMBA_NUM_THREADS=1 python benchmarks/bench_coverage.py --sets 0-5 6-11 12-17 \\
        [--frames 4] [--size 188x120] [--batch] [--diagnose]
"""
from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np
from scipy.spatial.distance import cdist

from bayestrack.eval import ellipse_coverage, matched_errors
from bayestrack.inference.batch import BatchConfig, BatchEngine
from bayestrack.inference.map_engine import MapEngine
from bayestrack.models import SceneModel
from bayestrack.models.tempering import border_outline_fractions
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
    truth = [scene.trajectories.frame(t)[1] for t in range(len(estimates))]
    return matched_errors(truth, estimates)


def run_seed(seed: int, frames: int, size, batch: bool, diagnose: bool = False):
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
        if not change:  # the engine's own report (batch's: map's at its estimates)
            covs[name] = np.array([ests[t].covariances[k] for t, k in rows]).reshape(-1, 2, 2)
            if not batch:
                continue
            name = "per frame"  # batch: also map's own at batch's estimates
        mapper.config = replace(base, **change)
        try:
            per_frame = {t: mapper.covariances(obs[t], ests[t].state)[:, :2, :2]
                         for t in {t for t, _ in rows}}
        finally:
            mapper.config = base
        covs[name] = np.array([per_frame[t][k] for t, k in rows]).reshape(-1, 2, 2)
    return errors, covs, (features(scene, mapper, obs, ests, rows, seed) if diagnose else {})


def features(scene, mapper, obs, ests, rows, seed) -> dict:
    """Per matched person, what might predict its normalised error: the person's id,
    how many cameras' images hold the top of its head (truth), the largest border
    share of its outline over the views and its unhidden share
    (:meth:`MapEngine.view_information`), and the reduced chi-square of the depth
    residual over its silhouette."""
    from scipy.optimize import linear_sum_assignment as lsa

    from bayestrack.inference.map_engine import show
    from bayestrack.sim.scene import camera_coverage

    out = {k: [] for k in ("person", "head_cameras", "border", "unhidden", "chi2")}
    for t, k in rows:
        X = ests[t].state
        _, _, pixels, seen = mapper.view_information(obs[t], X)
        ids, xy, shapes = scene.trajectories.frame(t)
        i, j = lsa(cdist(xy, ests[t].positions))
        truth = i[list(j).index(k)]
        r = mapper._renderer(0, obs[t])
        show(r, X)
        mine = (r.ids == k) & (obs[t].weight > 0)
        resid = obs[t].obs[mine] - r.depth[mine]
        border = border_outline_fractions(mapper.model.pack.split(r.ids), len(X))[k]
        whole = int(np.argmin(border))
        out["person"].append(seed * 1000 + ids[truth])
        out["head_cameras"].append(camera_coverage(
            scene.rig, np.array([[*xy[truth], shapes[truth][1]]]))[0])
        out["border"].append(border.max())
        out["unhidden"].append(seen[k, whole] / max(1 - border[whole], 1e-12))
        out["chi2"].append(np.mean(obs[t].weight[mine] * resid ** 2) if mine.any() else 0.0)
    return {k: np.array(v) for k, v in out.items()}


def diagnose(errors, single, feats) -> None:
    """Where the single factor's normalised errors are heavy-tailed."""
    from scipy.stats import spearmanr

    d2 = np.einsum("ni,nij,nj->n", errors, np.linalg.inv(single), errors)
    log = np.log(d2)
    _, person = np.unique(feats["person"], return_inverse=True)
    between = (np.bincount(person, log) / np.bincount(person))[person]
    print(f"  single factor: var log NEES {log.var():.2f} (chi-square 2: 1.64), between "
          f"people {between.var():.2f}; radius median / 90 % by head cameras:")
    radius = np.hypot(*errors.T)
    for c in np.unique(feats["head_cameras"]):
        m = feats["head_cameras"] == c
        print(f"    {c}: {m.sum()} people, {100 * np.median(radius[m]):.1f} / "
              f"{100 * np.quantile(radius[m], 0.9):.1f} cm, coverage 50 % "
              f"{np.mean(d2[m] <= 1.3863):.2f} 90 % {np.mean(d2[m] <= 4.6052):.2f}")
    for name in ("border", "unhidden", "chi2", "head_cameras"):
        print(f"    Spearman(NEES, {name}) {spearmanr(feats[name], d2)[0]:+.2f}")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sets", nargs="+", default=["0-5", "6-11", "12-17"],
                        help="seed sets, each 'lo-hi' (inclusive)")
    parser.add_argument("--frames", type=int, default=4)
    parser.add_argument("--size", default="188x120", help="WIDTHxHEIGHT")
    parser.add_argument("--batch", action="store_true", help="the batch engine, not map")
    parser.add_argument("--diagnose", action="store_true",
                        help="what predicts the single factor's large normalised errors")
    args = parser.parse_args(argv)
    size = tuple(int(v) for v in args.size.split("x"))
    for text in args.sets:
        errors, covs, feats = [], {}, {}
        for seed in seed_range(text):
            e, c, f = run_seed(seed, args.frames, size, args.batch, args.diagnose)
            errors.append(e)
            for name in c:
                covs.setdefault(name, []).append(c[name])
            for name in f:
                feats.setdefault(name, []).append(f[name])
        errors = np.concatenate(errors)
        radius = np.hypot(*errors.T)
        print(f"seeds {text} ({'batch' if args.batch else 'map'}, {len(errors)} people, "
              f"90 % / median error radius {np.quantile(radius, 0.9) / np.median(radius):.1f})")
        for name in covs:
            cov = ellipse_coverage(errors, np.concatenate(covs[name]))
            print(f"  {name:>8}: 50 % {cov['ellipse_coverage_50']:.2f}  90 % "
                  f"{cov['ellipse_coverage_90']:.2f}  mean NEES {cov['mean_nees']:.3g}",
                  flush=True)
        if args.diagnose:
            diagnose(errors, np.concatenate(covs["single"]),
                     {k: np.concatenate(v) for k, v in feats.items()})


if __name__ == "__main__":
    main()
