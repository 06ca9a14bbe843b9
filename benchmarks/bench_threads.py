"""Speed-up from 1 to 2 numba threads (issue 17) on the reference scene: full
likelihood evaluations (``SceneRenderer.set_people``, Gaussian and robust loss),
whose rows run on the threads (``kernels.render``), with the results' identity across
thread counts; RJMCMC frames (``RJMCMC.run_frame``, its 4 chains on the threads),
cold and warm, with the frames' identity; and point-cloud detection of one 640x480
frame (its outlier removal's neighbour queries run on the threads).  The thread counts alternate round by round and each figure is the
median of the rounds, because the machine may be shared: the load average is
printed with them.

    python benchmarks/bench_threads.py           # everything
    python benchmarks/bench_threads.py rjmcmc    # RJMCMC's frames only
"""
from __future__ import annotations

import os
import sys
import time

import numba
import numpy as np

from bayestrack.render import kernels

from common import reference_renderer, thread_rates


def main() -> None:
    if numba.config.NUMBA_NUM_THREADS < 2:
        print("needs NUMBA_NUM_THREADS >= 2 (the pool's size is fixed at start)")
        return
    if sys.argv[1:] == ["rjmcmc"]:
        print(f"load average {os.getloadavg()[0]:.1f} at start, {os.cpu_count()} cores")
        rjmcmc_rates()
        return
    rng = np.random.default_rng(0)
    renderer, truth, hypotheses, obs, empty, weight = reference_renderer(rng)

    def full():
        full.i = (full.i + 1) % len(hypotheses)
        return renderer.set_people(hypotheses[full.i])
    full.i = 0

    print(f"reference scene, 10 people, 3 cameras 376x240; load average "
          f"{os.getloadavg()[0]:.1f} at start, {os.cpu_count()} cores, threading layer "
          f"{numba.threading_layer() if full() is not None else ''}")
    for name, loss, kappa in (("gaussian", kernels.LOSS_GAUSSIAN, 0.0),
                              ("robust", kernels.LOSS_ROBUST, 1e-3)):
        renderer.set_observation(obs, empty, weight, loss, kappa)
        same = True
        for t in (1, 2):
            numba.set_num_threads(t)
            costs = [renderer.set_people(h) for h in hypotheses[:8]]
            depth = renderer.depth.copy()
            if t == 1:
                ref, ref_depth = costs, depth
            else:
                same = costs == ref and np.array_equal(depth, ref_depth)
        r = thread_rates(full)
        print(f"full evaluations/s ({name:8s}): 1 thread {r[1]:7.0f}   2 threads {r[2]:7.0f}"
              f"   speed-up {r[2] / r[1]:4.2f}x   (target >= 1.7x)   identical costs and "
              f"depths: {same}")
    rjmcmc_rates()
    from bench_pointcloud import _frame
    from bayestrack.pointcloud import PointCloudDetector

    name, cam, depth = _frame()
    det = PointCloudDetector()
    r = thread_rates(lambda: det.detect_cloud(cam, depth), rounds=5, min_time=1.0)
    print(f"point-cloud detection frames/s ({name}): 1 thread {r[1]:5.1f}   2 threads "
          f"{r[2]:5.1f}   speed-up {r[2] / r[1]:4.2f}x (outlier removal's k-d tree queries)")
    split = work_split(renderer, hypotheses)
    print(f"work of the render's row blocks (CPU time, one thread, robust loss) in the "
          f"halves numba gives 2 threads: {100 * split:.0f} % / {100 * (1 - split):.0f} %, "
          f"so 2 threads on idle cores can reach {1 / max(split, 1 - split):.2f}x")
    print(f"load average {os.getloadavg()[0]:.1f} at end")


def rjmcmc_rates(rounds: int = 4) -> None:
    """Frames/s of ``RJMCMC.run_frame`` with the default settings (4 chains, the
    ``count --method rjmcmc`` budget) on bench_rjmcmc's reference scene (10 people,
    robust loss), cold (each frame from the occupancy peaks) and warm (from the last
    frame's states), at 1 and 2 threads; and whether the frames' results are the same
    at both (on a shorter budget)."""
    from bench_rjmcmc import scene
    from bayestrack.inference.rjmcmc import RJMCMC, RJMCMCConfig

    model, obs, _ = scene(0)
    cfg = RJMCMCConfig()
    short = RJMCMCConfig(burn_in=500, warm_burn_in=200, n_draws=50, thin=4)
    results = {}
    for t in (1, 2):
        numba.set_num_threads(t)
        sampler = RJMCMC(model, short, rng=3)
        results[t] = [sampler.run_frame(obs) for _ in range(2)]  # cold, then warm
    same = all(_same_frame(a, b) for a, b in zip(results[1], results[2]))
    sampler = RJMCMC(model, cfg, rng=3)

    def cold():
        sampler.reset()
        return sampler.run_frame(obs)

    per_frame = {"cold": cfg.n_chains * (cfg.burn_in + cfg.n_draws * cfg.thin),
                 "warm": cfg.n_chains * (cfg.warm_burn_in + cfg.n_draws * cfg.thin)}
    for name, fn in (("cold", cold), ("warm", lambda: sampler.run_frame(obs))):
        held = gil_share(fn)
        print(f"RJMCMC {name}: the GIL is held for {100 * held:.0f} % of a frame's CPU time "
              f"(one thread), so any number of threads can reach at most "
              f"{1 / held:.2f}x")
        r = thread_rates(fn, rounds=rounds, min_time=1.0)
        print(f"RJMCMC {name} frames/s ({cfg.n_chains} chains, {per_frame[name]} proposals): "
              f"1 thread {r[1]:5.2f}   2 threads {r[2]:5.2f}   speed-up {r[2] / r[1]:4.2f}x   "
              f"(target >= 1.7x)   identical frames: {same}   load average "
              f"{os.getloadavg()[0]:.1f}")


def nogil_kernels() -> dict[str, list[str]]:
    """The kernels that release the GIL (numba dispatchers compiled with
    ``nogil=True``), by every loaded ``bayestrack`` module whose globals hold them
    (where its Python callers look them up): derived, so a new kernel is timed
    without a hand list to keep.  Wrap them only once they have compiled: a jitted
    caller resolves the kernels it calls when it compiles, and would find a wrapper."""
    from numba.core.registry import CPUDispatcher

    out = {}
    for name, module in list(sys.modules.items()):
        if name.split(".")[0] != "bayestrack" or module is None:
            continue
        found = [k for k, v in vars(module).items()
                 if isinstance(v, CPUDispatcher) and v.targetoptions.get("nogil")]
        if found:
            out[name] = found
    return out


def gil_share(fn) -> float:
    """The share of the CPU time of ``fn()`` on one thread spent outside the kernels
    that release the GIL (:func:`nogil_kernels`, timed by wrapping them): the part
    of the chains that threads cannot overlap, whatever the machine's load (CPU time
    of this thread, not wall time; the wrappers' own Python, a few per cent, counts as
    holding it)."""
    import importlib

    numba.set_num_threads(1)
    inside = [0]
    saved = []

    def timed(kernel):
        def call(*args):
            t0 = time.thread_time_ns()
            try:
                return kernel(*args)
            finally:
                inside[0] += time.thread_time_ns() - t0
        return call

    for name, kernels_ in nogil_kernels().items():
        module = importlib.import_module(name)
        for k in kernels_:
            saved.append((module, k, getattr(module, k)))
            setattr(module, k, timed(getattr(module, k)))
    try:
        t0 = time.thread_time_ns()
        fn()
        total = time.thread_time_ns() - t0
    finally:
        for module, k, kernel in saved:
            setattr(module, k, kernel)
    return 1.0 - inside[0] / total


def _same_frame(a, b) -> bool:
    """Two FrameResults equal to the bit (all but the wall time)."""
    return (np.array_equal(a.count_probs, b.count_probs)
            and all(np.array_equal(x, y) for x, y in zip(a.samples, b.samples))
            and np.array_equal(a.map_positions, b.map_positions)
            and all(np.array_equal(a.traces[k], b.traces[k]) for k in a.traces)
            and a.acceptance.keys() == b.acceptance.keys()
            and np.array_equal(list(a.acceptance.values()), list(b.acceptance.values()),
                               equal_nan=True)  # NaN: a move never tried
            and len(a.samples) == len(b.samples))


def work_split(renderer, hypotheses) -> float:
    """The share of a full render's work in the first half of its row blocks, the
    half numba's static schedule gives the first of 2 threads: the speed-up 2 threads
    can reach on idle cores, whatever the machine's load now (CPU time per block,
    measured block by block on one thread)."""
    r, p = renderer, renderer.pack
    n_rows = int(p.dims[:, 2].sum())
    nb = min(kernels.ROW_BLOCKS, n_rows)
    seg_cost = np.empty((n_rows, r.capacity))
    seg_n = np.empty(n_rows, dtype=np.int64)
    keep = r.loss != kernels.LOSS_GAUSSIAN
    log_kappa = np.log(r.kappa) if keep else 0.0
    work = np.zeros(nb)
    for _ in range(3):
        for h in hypotheses:
            r.set_people(h)  # the boxes, and the drawn rows of a real sequence
            for b in range(nb):
                t0 = time.thread_time()
                kernels._render_block(b * n_rows // nb, (b + 1) * n_rows // nb, p.ray_xyz,
                                      p.basis, p.row_planes, p.centers, p.dims, r.positions,
                                      r.shapes, r.active, r.bboxes, r.obs, r.empty, r.weight,
                                      keep, log_kappa, r._ecost, r.depth, r.ids, r._pcost,
                                      r._drawn_rows, seg_cost, seg_n)
                work[b] += time.thread_time() - t0
    return float(work[: (nb + 1) // 2].sum() / work.sum())


if __name__ == "__main__":
    main()
