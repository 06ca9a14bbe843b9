"""Every core (issue 17): the kernels that run on numba's threads give the same
figures, bit for bit, whatever the number of threads (full renders, pf's pricing of
particles, point-cloud outlier removal).

numba fixes the size of its thread pool when it starts (``NUMBA_NUM_THREADS``), so
when this process has fewer threads than the test needs, the check runs in a child
process started with enough."""
import os
import subprocess
import sys
from pathlib import Path

import numba
import numpy as np

from bayestrack.models import PersonShape
from bayestrack.pointcloud.filters import statistical_outlier_removal
from bayestrack.render import CameraPack, SceneRenderer, kernels, render_depth

from conftest import overhead_rig

THREADS = (1, 2, 3)


def _renders(rig, seed, loss):
    """Per thread count: the costs of successive full renders of hypotheses around a
    noisy frame (each render resets what the previous one drew), and the last
    render's depth and owners."""
    rng = np.random.default_rng(seed)
    pack = CameraPack(rig)
    n = int(rng.integers(3, 9))
    truth = np.column_stack([rng.uniform(1.0, 5.0, n), rng.uniform(0.8, 3.2, n)])
    empty = np.minimum(np.concatenate([c.ground_depth().ravel() for c in rig]), 10.0)
    drawn = pack.flatten(render_depth(rig, PersonShape(), truth))
    obs = np.where(drawn > 0, drawn, empty) + rng.normal(0, 0.02, empty.shape)
    weight = np.where(rng.random(obs.shape) < 0.05, 0.0, 1 / 0.05 ** 2)
    kappa = 1e-3 if loss == kernels.LOSS_ROBUST else 0.0
    hypotheses = [truth + rng.normal(0, 0.15, truth.shape) for _ in range(6)]
    hypotheses.append(truth[: n // 2])  # fewer people: rows to clean
    out = {}
    before = numba.get_num_threads()
    try:
        for t in THREADS:
            numba.set_num_threads(t)
            r = SceneRenderer(pack, PersonShape(), capacity=16)
            r.set_observation(obs, empty, weight, loss, kappa)
            costs = [r.set_people(h) for h in hypotheses]
            out[t] = costs, r.depth.copy(), r.ids.copy()
    finally:
        numba.set_num_threads(before)
    out["serial"] = _serial_renders(pack, hypotheses, (obs, empty, weight, loss, kappa))
    return out


def _serial_renders(pack, hypotheses, observation):
    """What :func:`_renders` gives, from the serial kernel other kernels call
    (``kernels.render_cost``) on a renderer's buffers."""
    r = SceneRenderer(pack, PersonShape(), capacity=16)
    r.set_observation(*observation)
    costs = []
    for h in hypotheses:
        r.positions[:] = 0.0
        r.positions[:len(h)] = h
        r.active[:] = False
        r.active[:len(h)] = True
        costs.append(kernels.render_cost(
            pack.ray_xyz, pack.basis, pack.row_planes, pack.centers, pack.proj, pack.dims,
            r.positions, r.shapes, r.active, r.bboxes, r.obs, r.empty, r.weight, r.loss,
            r.kappa, r._ecost, r.depth, r.ids, r._pcost, r._drawn_rows))
    return costs, r.depth.copy(), r.ids.copy()


def check_identical():
    """Assert that every thread count gives the one-thread figures (also run as the
    child process's body): full renders (and the serial kernel's), and point-cloud
    outlier removal."""
    check_outliers_identical()
    check_pf_pricing_identical()
    rigs = [overhead_rig(3, 96, 72), overhead_rig(1, 40, 30)]  # more, and fewer rows than blocks
    for seed in range(3):
        for rig in rigs:
            for loss in (kernels.LOSS_GAUSSIAN, kernels.LOSS_ROBUST):
                out = _renders(rig, seed, loss)
                costs, depth, ids = out[1]
                assert any(c != 0 for c in costs)
                for t in THREADS[1:] + ("serial",):
                    assert out[t][0] == costs, (seed, loss, t)
                    assert np.array_equal(out[t][1], depth)
                    assert np.array_equal(out[t][2], ids)


def _in_enough_threads(check: str):
    """Run ``check`` (a function of this module) here if numba's pool has the threads,
    else in a child process that has."""
    if numba.config.NUMBA_NUM_THREADS >= max(THREADS):
        globals()[check]()
        return
    here = Path(__file__).resolve().parent
    env = dict(os.environ, NUMBA_NUM_THREADS=str(max(THREADS)))
    env["PYTHONPATH"] = os.pathsep.join([str(here), env.get("PYTHONPATH", "")])
    done = subprocess.run([sys.executable, "-c", f"import test_threads; test_threads.{check}()"],
                          cwd=here, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]


def test_figures_are_identical_whatever_the_thread_count():
    _in_enough_threads("check_identical")


def check_outliers_identical():
    """Statistical outlier removal (its k-d tree queries run on numba's threads):
    the same mask, and it does remove the scattered points."""
    before = numba.get_num_threads()
    for seed in range(3):
        rng = np.random.default_rng(seed)
        cloud = np.vstack([rng.uniform(0, 1, (3000, 3)), rng.uniform(-4, 5, (60, 3))])
        masks = []
        try:
            for t in THREADS:
                numba.set_num_threads(t)
                masks.append(statistical_outlier_removal(cloud))
        finally:
            numba.set_num_threads(before)
        assert masks[0][3000:].mean() < 0.1 and masks[0][:3000].mean() > 0.99
        for m in masks[1:]:
            assert np.array_equal(m, masks[0])


def check_pf_pricing_identical():
    """pf's pricing of one person's particles (each on one of numba's threads): the same
    log-likelihoods and pixel counts, robust and Gaussian loss, an occluded person and
    a free slot, with each particle's height and girth; and they are not all equal."""
    from bayestrack.inference.particle_likelihood import RenderedLikelihood
    from bayestrack.models import ObservationModel, SceneModel

    rig = overhead_rig(3, 80, 60)
    people = np.array([[2.5, 2.0], [3.1, 2.1], [3.6, 1.6]])
    truth = np.array([[2.55, 1.95], [3.05, 2.2], [3.6, 1.6], [1.5, 1.0]])
    before = numba.get_num_threads()
    for loss in ("gaussian", "robust"):
        model = SceneModel(rig, observation=ObservationModel(loss=loss))
        obs = model.observe(render_depth(rig, model.shape, truth))
        L = RenderedLikelihood(model, capacity=8)
        L.begin(obs, people, np.full(3, 1.75), np.ones(3))
        for seed, slot in enumerate((0, 1, 5)):
            rng = np.random.default_rng(seed)
            base = people[slot] if slot < 3 else np.array([1.5, 1.0])
            cand = base + 0.2 * rng.standard_normal((40, 2))
            heights = rng.uniform(1.5, 1.9, 40)
            girths = rng.uniform(0.5, 1.2, 40)
            out = []
            try:
                for t in THREADS:
                    L.threads = t
                    ll, _ = L.weigh(slot, cand, heights, girths)
                    out.append((ll, L.visible.copy(), L.seeable().copy()))
                L.threads = None  # numba's count
                numba.set_num_threads(2)
                ll, _ = L.weigh(slot, cand, heights, girths)
                out.append((ll, L.visible.copy(), L.seeable().copy()))
            finally:
                numba.set_num_threads(before)
            assert numba.get_num_threads() == before
            assert len(np.unique(out[0][0])) > 20, (loss, slot)
            for o in out[1:]:
                for a, b in zip(o, out[0]):
                    assert np.array_equal(a, b), (loss, slot)


def test_thread_count_changes_the_work_split():
    """Negative control: the check above would notice a render that depends on the
    thread count, since more threads do split the rows (numba reports a thread id
    other than the caller's)."""
    _in_enough_threads("check_threads_used")


def check_threads_used():
    @numba.njit(parallel=True)
    def ids(n):
        out = np.zeros(n, dtype=np.int64)
        for i in numba.prange(n):
            out[i] = numba.get_thread_id()
        return out

    numba.set_num_threads(max(THREADS))
    assert len(set(ids(64).tolist())) > 1


def _kernels_calling_parallel(modules) -> list[str]:
    """The numba kernels of ``modules`` that call a ``parallel=True`` kernel, directly
    or through other kernels, as ``module.kernel -> callee``.  Calls are found by
    name: a global of the kernel's module, or an attribute of a module it imports."""
    from numba.core.registry import CPUDispatcher

    def callees(d):
        g = d.py_func.__globals__
        found = []
        for name in d.py_func.__code__.co_names:
            candidates = [g.get(name)] + [getattr(v, name, None) for v in g.values()
                                          if isinstance(v, type(sys)) and
                                          v.__name__.startswith(modules[0].__name__.split(".")[0])]
            found += [c for c in candidates if isinstance(c, CPUDispatcher) and c is not d]
        return found

    kernels_ = {id(v): v for m in modules for v in vars(m).values()
                if isinstance(v, CPUDispatcher)}
    bad = []
    for d in kernels_.values():
        seen, stack = set(), callees(d)
        while stack:
            c = stack.pop()
            if id(c) in seen:
                continue
            seen.add(id(c))
            if c.targetoptions.get("parallel"):
                bad.append(f"{d.py_func.__module__}.{d.__name__} -> {c.__name__}")
                break
            stack += callees(c)
    return sorted(bad)


def test_no_kernel_calls_a_parallel_kernel():
    """numba cannot cache a kernel that calls a parallel one: loaded from the cache it
    crashes the process (numba issues 4807 and 8578; a moving-rig pf run died in
    ``kernels.render_cost`` so).  Parallel kernels are called from Python only.
    Negative control: a module whose cached kernel calls a parallel one is caught."""
    import importlib
    import pkgutil
    import types

    import bayestrack

    modules = [importlib.import_module(m.name) for m in
               pkgutil.walk_packages(bayestrack.__path__, "bayestrack.")
               if not m.name.startswith(("bayestrack.cli", "bayestrack.__main__"))]
    assert any(d.targetoptions.get("parallel") for m in modules for d in vars(m).values()
               if hasattr(d, "targetoptions"))
    assert _kernels_calling_parallel(modules) == []

    control = types.ModuleType("bayestrack._control")
    exec("from numba import njit, prange\n"
         "@njit(parallel=True)\n"
         "def inner(x):\n"
         "    for i in prange(x.size):\n"
         "        x[i] = 0\n"
         "@njit\n"
         "def outer(x):\n"
         "    inner(x)\n", vars(control))
    assert _kernels_calling_parallel([control]) == ["bayestrack._control.outer -> inner"]


# -- RJMCMC's chains on threads ---------------------------------------------------------
class _ThreadSpy:
    """A move that proposes as ``inner`` does and notes the threads it ran on (the
    negative control that the chains did run on several)."""

    def __init__(self, inner, threads: set):
        self.inner, self.kinds, self.threads = inner, inner.kinds, threads

    def propose(self, ctx, state):
        import threading

        self.threads.add(threading.get_ident())
        return self.inner.propose(ctx, state)


_SCENES: dict = {}


def _rjmcmc_runs(seed: int, threads: int, scene: int = 7):
    """The rjmcmc method's sampler (its model and moves; 4 chains, short) of seed
    ``seed`` on a realistic simulated recording (3 people, 3 frames, seed ``scene``):
    the first frame cold, the next ones warm, at ``threads`` numba threads; returns
    the frames' results, the observer's draws in the order it was told of them, and
    the threads the moves ran on."""
    from bayestrack.inference.rjmcmc import RJMCMC, RJMCMCConfig, Observer

    from test_rjmcmc_sim import METHOD_SPEC, simulated

    class Draws(Observer):
        def __init__(self):
            self.calls = []

        def on_draw(self, frame, chain, draw, n, log_posterior, positions):
            self.calls.append((frame, chain, draw, n, log_posterior, positions.tobytes()))

    if scene not in _SCENES:
        _SCENES[scene] = simulated(scene, people=3, frames=3, spec=METHOD_SPEC)
    model, obs, _ = _SCENES[scene]
    cfg = RJMCMCConfig(burn_in=300, warm_burn_in=100, n_draws=20, thin=5)
    spies: set = set()
    draws = Draws()
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(threads)
        sampler = RJMCMC(model, cfg, rng=seed, observers=[draws],
                         moves=[(_ThreadSpy(m, spies), w) for m, w in cfg.moves()])
        assert sampler.threads() == threads
        results = list(sampler.run(obs))
    finally:
        numba.set_num_threads(before)
    return results, draws.calls, spies


def _same_results(a, b) -> bool:
    """Whether two frames' results are the same to the bit (all but wall time)."""
    return (np.array_equal(a.count_probs, b.count_probs)
            and len(a.samples) == len(b.samples)
            and all(np.array_equal(x, y) for x, y in zip(a.samples, b.samples))
            and np.array_equal(a.sample_chain, b.sample_chain)
            and np.array_equal(a.map_positions, b.map_positions)
            and np.array_equal(a.map_seen, b.map_seen)
            and a.map_log_posterior == b.map_log_posterior
            and a.traces.keys() == b.traces.keys()
            and all(np.array_equal(a.traces[k], b.traces[k]) for k in a.traces)
            and a.proposals == b.proposals
            and all(_same_numbers(x, y) for x, y in ((a.acceptance, b.acceptance),
                                                     (a.rhat, b.rhat), (a.ess, b.ess))))


def _same_numbers(x: dict, y: dict) -> bool:
    """Dicts of floats equal to the bit, NaN equal to NaN (a move never tried has
    acceptance NaN)."""
    return x.keys() == y.keys() and np.array_equal([x[k] for k in x], [y[k] for k in x],
                                                   equal_nan=True)


def check_rjmcmc_identical():
    """RJMCMC's 4 chains on 1, 2 and 3 threads: the same frames' results (count
    posterior, samples, MAP, traces, acceptance) and the observer told of the same
    draws in the same order (chain after chain), on a cold frame and two warm ones;
    with more threads the chains ran on more than one.  Negative control: another
    sampler seed's chains differ on every frame."""
    ref, ref_calls, ref_threads = _rjmcmc_runs(7, 1)
    assert len(ref_threads) == 1
    assert [c[1] for c in ref_calls[:len(ref_calls) // 3]] == sorted(
        c[1] for c in ref_calls[:len(ref_calls) // 3])  # chain-major, as serial chains
    assert max(r.mode for r in ref) >= 2
    for t in THREADS[1:]:
        out, calls, spies = _rjmcmc_runs(7, t)
        assert len(spies) > 1, t  # the chains did run on several threads
        assert all(_same_results(a, b) for a, b in zip(out, ref)), t
        assert calls == ref_calls, t
    other, _, _ = _rjmcmc_runs(8, 2)  # the same recording
    assert not any(_same_results(a, b) for a, b in zip(other, ref))


def test_rjmcmc_chains_identical_whatever_the_thread_count():
    _in_enough_threads("check_rjmcmc_identical")
