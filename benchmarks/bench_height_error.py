"""How well the generative engines estimate people's heights (issue 19).

On realistic simulations (articulated people, furniture, sensor noise; 3 people,
3 cameras at 188x120, 3 frames) of each height band and several seeds, every engine
(map, batch, rjmcmc, ensemble; their registered defaults on the recording, as
``track`` runs them; the count unknown except for the ensemble, which is given it)
runs once, and the table gives the lowest recall of a height band over the seeds,
and the median absolute error (the median over the seeds of each seed's median) and
the bias of two heights of the same run: the one reported (the stature measured
from the top of the foreground, :func:`~bayestrack.inference.base.report_statures`)
and the fitted height of the model's shape (``FrameEstimate.model_heights``, what
every engine reported before), plus the RMS of the reported height's error over its
reported sd (about 1 if the sd is right).

Measured (seeds 1-2).  rjmcmc's recall of 0 was its count's, not the heights': it
lost short people over the warm-started frames (seed 1, three children: 2, 1, 0
people found), the same with either height reported.  Diagnosis (issue 19): not the
proposals (births draw position and height from the data) but the target: at each
child's true position and
stature, the log Bayes factor of presence (the log posterior with the child alone
less the empty scene's) was negative with the adults' 0.2 m body radius at every
height, because the cylinder overhangs the narrow body and the floor pixels beside
it cost more than the body gains:

    band       seed   0.2 m radius: min  median   radius following height: min  median
    1.10-1.40     1               -2468   -2223                             +233    +480
    1.10-1.40     2               -3258    -994                             -147   +1017
    1.50-1.65     1                -915      +6                             +310   +1221
    1.50-1.65     2               -2033    +702                             -534   +1438

(the sampler then moves the person where the cylinder fits better; the best state it
found for seed 1's first frame was 4950 log units above the truth's).  Since then
``rjmcmc``'s model (:data:`~bayestrack.inference.rjmcmc.RJMCMC_MODEL`) has the radius
follow the height below the base shape only (``shape.girth_shorter_only``), a 0.3 m
hard core in the prior (``prior.hard_core``: two narrower people could otherwise stand
in one real person on the real recordings) and drops from the MAP anyone whose removal
raises the posterior: rjmcmc's recall 1.00 in every band, seeds 1-2 (and seed 3 in
the two short bands, where it had found nobody), median reported height error
0.2-0.6 cm (the rows below are before)::

    engine    band       seeds  recall  reported: median    bias  z rms    fitted: median    bias
    map       1.10-1.40       2   1.00             0.004  +0.002   0.33             0.200  -0.208
    map       1.50-1.65       2   1.00             0.005  -0.001   0.33             0.109  -0.112
    map       1.65-1.85       2   1.00             0.002  -0.002   0.19             0.063  -0.054
    map       1.85-2.00       2   1.00             0.003  -0.005   0.38             0.057  -0.050
    batch     1.10-1.40       2   1.00             0.004  +0.002   0.33             0.202  -0.206
    batch     1.50-1.65       2   1.00             0.005  -0.001   0.33             0.106  -0.110
    batch     1.65-1.85       2   1.00             0.002  -0.002   0.19             0.060  -0.053
    batch     1.85-2.00       2   1.00             0.003  -0.005   0.38             0.051  -0.048
    rjmcmc    1.10-1.40       2   0.00             0.004  +0.002   0.27             0.184  -0.188
    rjmcmc    1.50-1.65       2   0.00             0.006  -0.003   0.35             0.188  -0.191
    rjmcmc    1.65-1.85       2   1.00             0.002  -0.002   0.19             0.105  -0.123
    rjmcmc    1.85-2.00       2   1.00             0.003  -0.005   0.38             0.089  -0.088
    ensemble  1.10-1.40       2   1.00             0.005  -0.013   3.22             0.330  -0.307
    ensemble  1.50-1.65       2   1.00             0.005  -0.001   0.33             0.238  -0.212
    ensemble  1.65-1.85       2   1.00             0.002  -0.002   0.19             0.262  -0.234
    ensemble  1.85-2.00       2   1.00             0.003  -0.005   0.38             0.185  -0.180

    NUMBA_NUM_THREADS=1 python benchmarks/bench_height_error.py [--quick]
"""
from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

from bayestrack.eval.heights import height_metrics
from bayestrack.methods import get_method
from bayestrack.sim import SimulationConfig, simulate

BANDS = ((1.1, 1.4), (1.5, 1.65), (1.65, 1.85), (1.85, 2.0))
ENGINES = ("map", "batch", "rjmcmc", "ensemble")


def band_recording(folder, band, seed: int, people: int = 3, frames: int = 3):
    """A realistic simulated recording of ``people`` of statures uniform in ``band``
    (in ``folder``), loaded, and its ground truth."""
    from bayestrack.io import load_recording

    cfg = SimulationConfig(people=people, frames=frames, size=(188, 120), rgb=False,
                           heights=band)
    rec = load_recording(simulate(folder, cfg, rng=seed))
    return rec, rec.ground_truth()


def run_engine(name: str, rec, seed: int, people: int | None = None):
    """The engine's estimates of every frame, as ``track`` makes them (the method's
    registered settings, the model of the recording)."""
    return [e for _, e in get_method(name).estimates(rec, rec.frames, people, rng=seed)]


def tables(ests):
    """The reported heights' and the fitted heights' tables (``frame, x, y, height``)."""
    rows, fitted = [], []
    for e in ests:
        if e.heights is None:
            continue
        for k, p in enumerate(e.positions):
            rows.append({"frame": e.frame, "x": p[0], "y": p[1], "height": e.heights[k],
                         "sh": e.height_sd[k]})
            h = e.model_heights[k] if e.model_heights is not None else e.heights[k]
            fitted.append({"frame": e.frame, "x": p[0], "y": p[1], "height": h})
    return pd.DataFrame(rows), pd.DataFrame(fitted)


def sd_ratio(gt: pd.DataFrame, hyp: pd.DataFrame, threshold: float = 0.5) -> list[float]:
    """(reported - true height) / reported sd of the matched people."""
    from scipy.optimize import linear_sum_assignment
    from scipy.spatial.distance import cdist

    out = []
    for f, g in gt.groupby("frame"):
        h = hyp[hyp.frame == f]
        if not len(h):
            continue
        d = cdist(g[["x", "y"]].to_numpy(float), h[["x", "y"]].to_numpy(float))
        r, c = linear_sum_assignment(d)
        ok = d[r, c] <= threshold
        out += list((h["height"].to_numpy()[c[ok]] - g["height"].to_numpy()[r[ok]])
                    / h["sh"].to_numpy()[c[ok]])
    return out


def main(quick: bool = False) -> None:
    seeds = (1, 2)
    engines = ("map",) if quick else ENGINES
    print(f"{'engine':9} {'band':10} {'seeds':6} {'recall':>6} {'reported: median':>17} "
          f"{'bias':>7} {'z rms':>6}   {'fitted: median':>15} {'bias':>7}")
    for name in engines:
        for band in BANDS:
            recall, rep, fit, zs = [], [], [], []
            for seed in seeds:
                with tempfile.TemporaryDirectory() as tmp:
                    rec, gt = band_recording(Path(tmp) / "rec", band, seed)
                    ests = run_engine(name, rec, seed,
                                      people=3 if name == "ensemble" else None)
                reported, fitted = tables(ests)
                frames = rec.frames
                m = height_metrics(gt, reported, frames)
                recall.append(min(v for k, v in m.items()
                                  if k.startswith("recall") and np.isfinite(v)))
                rep.append(m)
                fit.append(height_metrics(gt, fitted, frames))
                zs += sd_ratio(gt, reported)
            med = [np.median([x["height_error_median"] for x in ms]) for ms in (rep, fit)]
            bias = [np.mean([x["height_bias"] for x in ms]) for ms in (rep, fit)]
            print(f"{name:9} {band[0]:.2f}-{band[1]:.2f}  {len(seeds):6d} {min(recall):6.2f} "
                  f"{med[0]:17.3f} {bias[0]:+7.3f} {np.sqrt(np.mean(np.square(zs))):6.2f}   "
                  f"{med[1]:15.3f} {bias[1]:+7.3f}", flush=True)


if __name__ == "__main__":
    main("--quick" in sys.argv)
