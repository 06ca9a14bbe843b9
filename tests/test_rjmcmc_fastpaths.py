"""The sampler's shortcuts against the plain computations they replace: the
conditioned birth proposal's cache and one-call density, the renderer copy the
chains start from, and the incremental screening of the MAP's idle people."""
from __future__ import annotations

import math

import numpy as np
import pytest

from bayestrack.inference.rjmcmc import RJMCMC, RJMCMCConfig, scene_model
from bayestrack.io import load_recording
from bayestrack.sim import SimulationConfig, simulate

CONFIG = RJMCMCConfig(n_chains=1, burn_in=10, n_draws=2, thin=1)


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    out = tmp_path_factory.mktemp("rec") / "three"
    simulate(out, SimulationConfig(people=3, frames=1, cameras=2, size=(94, 60), rgb=False),
             rng=7)
    rec = load_recording(out)
    model = scene_model(rec)
    obs = model.frame(rec.frames[0])
    gt = rec.ground_truth()
    return model, obs, gt[["x", "y"]].to_numpy()


def _reference_log_density(g, xy):
    """The unexplained proposal's density written out point by point (numpy's
    functions, as before the one-call kernel)."""
    fixed = g.parent.fixed.log_density(xy)
    out = []
    for k, (x, y) in enumerate(xy):
        ix = math.floor((x - g._xmin) / g._cell)
        iy = math.floor((y - g._ymin) / g._cell)
        mass = 0.0
        if 0 <= ix < g._nx and 0 <= iy < g.cdf.size // g._nx:
            flat = iy * g._nx + ix
            mass = g.cdf[flat] - (g.cdf[flat - 1] if flat > 0 else 0.0)
        with np.errstate(divide="ignore"):
            part = np.log(np.array([g.weight * mass / g.total])) - g.parent._log_cell_area
        out.append(np.logaddexp(np.log1p(-g.weight) + fixed[k:k + 1], part)[0])
    return np.array(out)


def test_conditioned_birth_cached_and_exact(scene):
    model, obs, truth = scene
    q = RJMCMC(model, CONFIG, rng=0).birth(obs)
    a = q.given(truth)
    assert q.given(truth.copy()) is a  # same people, same proposal
    b = q.given(truth[1:])
    assert b is not a and b.total != a.total  # one person fewer explains less
    rng = np.random.default_rng(1)
    area = model.area
    xy = np.vstack([truth, rng.uniform([area.xmin - 1, area.ymin - 1],
                                       [area.xmax + 1, area.ymax + 1], (200, 2)),
                    b.sample(rng, 50)])
    for g in (a, b):
        assert np.array_equal(g.log_density(xy), _reference_log_density(g, xy))
        # one point at a time (as the moves ask) gives the same bits as a batch
        assert np.array_equal(np.concatenate([g.log_density(p) for p in xy[:20]]),
                              g.log_density(xy[:20]))


def test_renderer_copy_is_independent(scene):
    model, obs, truth = scene
    r = model.renderer(obs, shared=False)
    r.set_people(truth)
    c = r.copy()
    assert c.cost == r.cost and np.array_equal(c.depth, r.depth)
    d = c.propose([0], truth[:1] + 0.1)
    assert d == r.propose([0], truth[:1] + 0.1)
    c.accept()
    assert not np.array_equal(c.positions, r.positions)
    assert r.set_people(truth) == c.set_people(truth)  # the original still prices alike
    assert c.obs is r.obs  # the observation is shared, not copied


def test_without_idle_matches_full_renders(scene):
    model, obs, truth = scene
    s = RJMCMC(model, CONFIG, rng=0)
    hq = s.height_proposal(obs)
    r = model.renderer(obs, capacity=s.capacity, shared=False)

    def log_post(X):
        return s.log_prior(X) - model.show(r, X) - r.empty_cost

    def reference(X, lp):  # every removal rendered from scratch
        while len(X):
            lps = [log_post(np.delete(X, k, axis=0)) for k in range(len(X))]
            k = int(np.argmax(lps))
            if not lps[k] > lp:
                break
            X, lp = np.delete(X, k, axis=0), float(lps[k])
        return X, lp

    rng = np.random.default_rng(3)
    removed = 0
    for extra in ([], [[model.area.xmax + 1.5, model.area.ymax + 1.5]],
                  rng.uniform(0, 1, (2, 2)) * 3, truth[:1] + 0.03):
        X = s._as_state(np.vstack([truth, np.reshape(extra, (-1, 2))]), hq)
        for lp in (log_post(X), log_post(X) - 20.0):
            got, want = s._without_idle(obs, X, lp), reference(X, lp)
            assert np.array_equal(got[0], want[0]) and got[1] == want[1]
            removed += len(X) - len(got[0])
    assert removed > 0  # the cases exercise removals, not only the screening


@pytest.mark.parametrize("blind", [False, True])
def test_kernel_test_of_a_proposal_is_the_move_s(scene, blind):
    """The chain kernel's Metropolis-Hastings test of a proposal Python drew
    (``rjmcmc_kernels.chain_steps`` with a pending proposal) decides, prices and
    commits as ``Move.propose`` does, to the bit: two renderers driven by the same
    draws, one through each, stay identical over every move family (the uniform
    ``Move.propose`` draws after the proposal is handed to the kernel).  Blind (no
    depth), the decisions rest on the prior and the proposal ratios alone, so a
    wrong ratio shows; with the frame, on the rendering."""
    from bayestrack.inference.moves import ChainState, MoveContext
    from bayestrack.inference.rjmcmc import _KernelLoop

    model, obs, truth = scene
    if blind:
        obs = model.observe([None] * len(model.rig.cameras))
    s = RJMCMC(model, RJMCMCConfig(n_chains=1), rng=0)
    q, hq = s.birth(obs), s.height_proposal(obs)
    start = s._as_state(truth[1:] + 0.15, hq)  # one person short, off their places
    lp0 = s.log_prior(start)
    a, b = (model.renderer(obs, capacity=s.capacity, shared=False) for _ in range(2))
    a.set_people(start)
    b.set_people(start)
    state = ChainState(lp0)
    loop = _KernelLoop(s, b, np.random.default_rng(99), 3, lp0)
    pick = np.random.default_rng(5)
    accepted = 0
    for step in range(400):
        move = s.moves[pick.integers(len(s.moves))]
        seed = int(pick.integers(2 ** 32))
        ga, gb = np.random.default_rng(seed), np.random.default_rng(seed)
        kind, ok = move.propose(MoveContext(a, s.log_prior, q, ga, hq), state)
        p = move.get_proposal(MoveContext(b, s.log_prior, q, gb, hq))
        assert p.kind == kind
        if not p.log_ratio > -np.inf:
            assert not ok
            continue
        loop.block.uniforms[0] = gb.random()
        loop.block.cursor[:] = 0
        loop.set_pending(p)
        assert loop.steps(1) == (-1, 1)
        assert bool(loop.state_i[2]) == ok, (step, kind)
        loop.pending = None
        accepted += ok
        assert loop.state_f[0] == a.cost and loop.state_f[1] == state.log_prior
        for name in ("positions", "shapes", "active", "bboxes", "depth", "ids", "_pcost"):
            assert np.array_equal(getattr(a, name), getattr(b, name)), (step, name)
    assert accepted >= 20  # the comparison saw the commits, not only rejections


class _Stream:
    """A stand-in generator replaying given uniforms and normals, ``integers(n)`` as
    the chain kernel picks (``floor(u n)``)."""

    def __init__(self, u, z):
        self.u, self.z = list(u), list(z)

    def random(self):
        return self.u.pop(0)

    def integers(self, n):
        return min(int(self.u.pop(0) * n), n - 1)

    def standard_normal(self):
        return self.z.pop(0)


@pytest.mark.parametrize("heights", [False, True])
def test_kernel_split_merge_is_the_move_s(scene, heights):
    """The chain kernel's split and merge (``rjmcmc_kernels._split_merge``) propose
    what ``SplitMerge(DiscSplit)`` proposes from the same draws, with the same ratio:
    splits and merges of 0-5 people standing close, some pairs mergeable and some
    not."""
    from bayestrack.inference.moves import DiscSplit, MoveContext, SplitMerge
    from bayestrack.inference.rjmcmc_kernels import _split_merge, move_code

    model, obs, truth = scene
    move = SplitMerge(DiscSplit(0.4), split_probability=0.4, height_sd=0.07)
    code, settings = move_code(move, heights)
    settings = np.array(settings)
    r = model.renderer(obs, capacity=6, shared=False)
    rng = np.random.default_rng(3)
    seen = {"split": 0, "merge": 0}
    for trial in range(300):
        n = int(rng.integers(0, 6))
        xy = rng.uniform(0, 1.5, (n, 2))
        r.set_people(np.column_stack([xy, rng.uniform(1.1, 1.9, n)]))
        u, z = rng.random(4), rng.standard_normal(1)
        p = move.get_proposal(MoveContext(r, None, None, _Stream(u, z),
                                          object() if heights else None))
        people = np.flatnonzero(r.active)
        slots, new_xy = np.zeros(2, dtype=np.int64), np.empty((2, 2))
        on, h = np.ones(2, dtype=np.bool_), np.empty(2)
        kind, ratio = _split_merge(r.positions, r.shapes, r.active, settings, u, 0, z[0],
                                   heights, people, n, slots, new_xy, on, h)
        assert ("split", "merge")[kind] == p.kind
        if not p.log_ratio > -np.inf:
            assert ratio == -np.inf
            continue
        seen[p.kind] += 1
        assert ratio == pytest.approx(p.log_ratio, rel=1e-12, abs=1e-12)
        assert np.array_equal(slots, p.slots) and np.array_equal(on, p.new_active)
        assert np.allclose(new_xy, p.new_xy, rtol=0, atol=1e-15)
        if heights:
            assert np.allclose(h, p.new_h, rtol=0, atol=1e-15)
    assert min(seen.values()) >= 30
