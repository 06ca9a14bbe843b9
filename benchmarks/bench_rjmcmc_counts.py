"""rjmcmc's count on realistic simulations, and who it misses (issue 13's targets).

Realistic recordings (articulated people of the default height mixture, furniture,
sensor noise; 3 cameras at 188 x 120, 3.6 x 2.4 m area) of a few crowd sizes and
seeds; ``rjmcmc`` runs with its registered defaults on the recording, as ``count``
runs it (the count unknown).  Per crowd size: the exact-count rate of the posterior's
mode (``count_probs``) and of the MAP estimate's people in view, against
``gt_counts.csv``; then every person of the ground truth in view that no estimate
lies within 0.5 m of, with their height and the distance to their nearest other
person (a missed child, a person next to another, a person at the area's edge).

Measured (``--quick``: 3 and 8 people, seeds 1-2, 3 frames each, rjmcmc's defaults
with RJMCMC_MODEL's narrower short people and 0.4 m hard core; the same with 0.3 m)::

    people frames mode exact MAP exact  missed (height, nearest)
         3      6       1.00      1.00
         8      6       1.00      1.00

(about 20 minutes on one shared core; the full run adds 5 and 7 people and seed 3.)

    NUMBA_NUM_THREADS=1 python benchmarks/bench_rjmcmc_counts.py [--quick]
"""
from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np

from bayestrack.io import load_recording
from bayestrack.methods import get_method
from bayestrack.sim import SimulationConfig, simulate


def recording(folder, people: int, seed: int, frames: int):
    """A realistic simulated recording of ``people`` people, loaded."""
    cfg = SimulationConfig(people=people, frames=frames, size=(188, 120), rgb=False)
    return load_recording(simulate(folder, cfg, rng=seed))


def missed(gt_frame, positions, gate: float = 0.5) -> list[tuple[float, float]]:
    """(height, distance to the nearest other true person) of each true person with
    no estimate within ``gate`` metres."""
    xy = gt_frame[["x", "y"]].to_numpy(float)
    out = []
    for k, p in enumerate(xy):
        if len(positions) and np.min(np.linalg.norm(positions - p, axis=1)) <= gate:
            continue
        others = np.delete(xy, k, axis=0)
        near = float(np.min(np.linalg.norm(others - p, axis=1))) if len(others) else np.inf
        h = float(gt_frame["height"].iloc[k]) if "height" in gt_frame else np.nan
        out.append((h, near))
    return out


def main(quick: bool = False) -> None:
    sizes = (3, 8) if quick else (3, 5, 7, 8)
    seeds = (1, 2) if quick else (1, 2, 3)
    frames = 3
    method = get_method("rjmcmc")
    print(f"{'people':>6} {'frames':>6} {'mode exact':>10} {'MAP exact':>9}  missed (height, nearest)")
    for n in sizes:
        mode_ok, map_ok, total, lost = 0, 0, 0, []
        for seed in seeds:
            with tempfile.TemporaryDirectory() as tmp:
                rec = recording(Path(tmp) / "rec", n, seed, frames)
                counts = rec.ground_truth_counts().set_index("frame")["n"]
                gt = rec.ground_truth()
                for f, est in method.estimates(rec, rec.frames, None, rng=seed):
                    probs = est.posterior.count_probs
                    truth = int(counts[f])
                    mode_ok += int(np.argmax(probs)) == truth
                    map_ok += len(est.positions) == truth
                    total += 1
                    lost += missed(gt[gt.frame == f], np.asarray(est.positions))
        lost_s = ", ".join(f"({h:.2f}, {d:.2f})" for h, d in lost)
        print(f"{n:6d} {total:6d} {mode_ok / total:10.2f} {map_ok / total:9.2f}  {lost_s}",
              flush=True)


if __name__ == "__main__":
    main("--quick" in sys.argv)
