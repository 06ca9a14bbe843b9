"""Frames per second of the ``pf`` particle filter (track-before-detect) for 10 people
seen by 3 cameras at 376x240, on one core, against the per-frame ``map`` engine
(warm-started dogleg) measured in the same run on the same frames.

Frames are simulated and held in memory, so PNG decoding is not timed for either
engine; each engine is warmed up (numba compilation) on a separate instance first.
The particle counts are those of the accuracy figures (tests/test_particle_sim.py).
With a thread pool of 2 or more (``NUMBA_NUM_THREADS=2``) the figures above are still
on one thread, and the filter then also runs on 1 and 2 threads in turn (each
particle set priced on numba's threads, ``RenderedLikelihood(threads=2)``, issue 17):
the speed-up, and whether the tracks are identical.

    NUMBA_NUM_THREADS=1 /work/venv/bin/python benchmarks/bench_pf.py
"""
from __future__ import annotations

import os

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import time  # noqa: E402

import numba  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from bayestrack.eval import evaluate_tracks  # noqa: E402
from bayestrack.inference.particle import ParticleFilterConfig, ParticleTracker  # noqa: E402
from bayestrack.models import ObservationModel, SceneModel  # noqa: E402
from bayestrack.sim import SimulationConfig, build_scene  # noqa: E402

PEOPLE, FRAMES, CAMERAS, SIZE = 10, 40, 3, (376, 240)
PARTICLES = 64  # as in tests/test_particle_sim.py


def simulate(seed=0):
    cfg = SimulationConfig(people=PEOPLE, frames=FRAMES + 5, cameras=CAMERAS, size=SIZE,
                           rgb=False)
    scene = build_scene(cfg, rng=seed)
    frames = [scene.render(t).depth for t in range(FRAMES + 5)]
    bgs = [scene.background_measurement(i) for i in range(CAMERAS)]
    return scene, frames, bgs


def score(scene, rows):
    df = pd.DataFrame(rows, columns=["frame", "id", "x", "y", "sxx", "sxy", "syy", "score"])
    gt = scene.ground_truth()
    gt = gt[gt.frame >= 5]
    return evaluate_tracks(gt, df, frames=sorted(gt.frame.unique()))


def run_pf(scene, frames, bgs, level=None, n=PARTICLES, warm_up=True, rows_out=None,
           threads=1):
    options = {"threads": threads}
    if warm_up:
        warm = ParticleTracker(scene.rig, bgs, ParticleFilterConfig(n_particles=n),
                               level=level, rng=1, likelihood_options=options)
        for t in range(3):
            warm.step(t, frames[t])
    tracker = ParticleTracker(scene.rig, bgs, ParticleFilterConfig(n_particles=n),
                              level=level, rng=1, likelihood_options=options)
    for t in range(5):  # births happen here; the timed frames are steady tracking
        tracker.step(t, frames[t])
    rows = [] if rows_out is None else rows_out
    start = time.perf_counter()
    for t in range(5, FRAMES + 5):
        rows += [{"frame": t, **r} for r in tracker.step(t, frames[t])]
    elapsed = time.perf_counter() - start
    return FRAMES / elapsed, score(scene, rows), tracker.level


def thread_speedup(scene, frames, bgs, rounds=3):
    """Median fps of pf on 1 and 2 numba threads, alternated round by round (the
    machine may be shared), and whether every round gave the same tracks."""
    fps = {1: [], 2: []}
    tracks = []
    for _ in range(rounds):
        for t in (1, 2):
            rows = []
            fps[t].append(run_pf(scene, frames, bgs, warm_up=not tracks, rows_out=rows,
                                 threads=t)[0])
            tracks.append(rows)
    return {t: float(np.median(v)) for t, v in fps.items()}, \
        all(r == tracks[0] for r in tracks)


def run_map(scene, frames, bgs):
    from bayestrack.inference.map_engine import MapEngine

    model = SceneModel(scene.rig, backgrounds=bgs)
    warm = MapEngine(SceneModel(scene.rig, backgrounds=bgs))
    warm.fit(model.observe(frames[0]))
    engine = MapEngine(model)
    X = None
    for t in range(5):
        X = engine.fit(model.observe(frames[t]), init=X).positions
    start = time.perf_counter()
    for t in range(5, FRAMES + 5):
        X = engine.fit(model.observe(frames[t]), init=X).positions
    return FRAMES / (time.perf_counter() - start)


def main():
    numba.set_num_threads(1)  # the baseline too: pf's threads are its own option
    scene, frames, bgs = simulate()
    print(f"{PEOPLE} people, {CAMERAS} cameras at {SIZE[0]}x{SIZE[1]}, {FRAMES} timed frames, "
          f"NUMBA_NUM_THREADS={os.environ['NUMBA_NUM_THREADS']}")
    try:
        map_fps = run_map(scene, frames, bgs)
        baseline = "map (warm-started per-frame dogleg)"
    except ImportError as exc:  # the map engine not installed: full re-render baseline
        print(f"map engine unavailable ({exc}); baseline: one full render per particle")
        map_fps = None
    if map_fps is None:
        model = SceneModel(scene.rig, backgrounds=bgs,
                           observation=ObservationModel(loss="robust"))
        obs = model.observe(frames[5])
        X = scene.trajectories.positions[5]
        r = model.renderer(obs, capacity=16)
        start = time.perf_counter()
        for _ in range(PARTICLES):
            r.set_people(X)
        map_fps = 1.0 / ((time.perf_counter() - start) * PEOPLE)
        baseline = "full re-render per particle"
    print(f"baseline {baseline}: {map_fps:7.1f} fps")
    for level in (None, 1):
        fps, m, used = run_pf(scene, frames, bgs, level)
        w = -(-SIZE[0] // 2 ** used)
        print(f"pf  N={PARTICLES} per person, likelihood level {used} ({w} px wide): "
              f"{fps:7.1f} fps  ({fps / map_fps:5.2f} x baseline)  MOTA {m['mota']:.3f} "
              f"IDF1 {m['idf1']:.3f} MOTP {m['motp'] * 100:.1f} cm")
    if numba.config.NUMBA_NUM_THREADS >= 2:
        fps, same = thread_speedup(scene, frames, bgs)
        print(f"pf on numba threads (auto level; load average {os.getloadavg()[0]:.1f}): "
              f"1 thread {fps[1]:6.1f} fps, 2 threads {fps[2]:6.1f} fps, speed-up "
              f"{fps[2] / fps[1]:4.2f}x, identical tracks: {same}")


if __name__ == "__main__":
    main()
