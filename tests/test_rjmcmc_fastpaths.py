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
    # the comparison saw the commits, not only rejections (19 of 400 here)
    assert accepted >= 10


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


def test_unexplained_pass_is_the_all_pairs_one(scene):
    """``birth_kernels.unexplained_cdf`` (each person marks the cells around it) sums
    the same cells, to the bit, as testing every cell against every person: people
    inside, at and beyond the grid's edges, far away and not finite."""
    from bayestrack.inference.birth_kernels import unexplained_cdf

    model, obs, truth = scene
    q = RJMCMC(model, CONFIG, rng=0).birth(obs)
    occ = q.fixed.occupancy
    counts, x0, y0, cell = q._counts, occ.area.xmin, occ.area.ymin, occ.cell
    ny, nx = counts.shape
    cy, cx = np.meshgrid(y0 + (np.arange(ny) + 0.5) * cell, x0 + (np.arange(nx) + 0.5) * cell,
                         indexing="ij")
    rng = np.random.default_rng(11)
    lo, hi = np.array([occ.area.xmin, occ.area.ymin]), np.array([occ.area.xmax, occ.area.ymax])
    explained_any = 0
    for trial in range(60):
        n = int(rng.integers(0, 8))
        people = rng.uniform(lo - 0.5, hi + 0.5, (n, 2))
        if trial % 10 == 0:
            people = np.vstack([people, [[1e12, 0.0], [np.nan, 1.0], [-np.inf, 2.0]]])
        ref = counts.copy()
        for px, py in people:
            with np.errstate(invalid="ignore"):
                ref[(cx - px) * (cx - px) + (cy - py) * (cy - py) < q.radius ** 2] = 0.0
        want = np.cumsum(ref.ravel())
        out = np.empty(counts.size)
        total = unexplained_cdf(counts, x0, y0, cell, np.ascontiguousarray(people), q.radius, out)
        assert np.array_equal(out, want) and total == want[-1]
        explained_any += total < counts.sum()
    assert explained_any >= 30  # the people explained something, often


@pytest.mark.parametrize("heights", [False, True])
def test_kernel_death_is_the_move_s(scene, heights):
    """The chain kernel's death (``rjmcmc_kernels.death_log_ratio``: the reverse
    birth's density given everyone else, and the height's) has the ratio of
    ``BirthDeath.death_proposal`` for the same person of the same state, to the bit:
    300 states of 1-7 people about the true ones and anywhere in and around the area.
    Negative control: a death priced given everyone (the dying person explaining its
    own foreground, the bias ``test_rjmcmc_exact``'s ``DeathGivenEveryone`` shows) is
    told apart in most states."""
    from bayestrack.inference.moves import BirthDeath, MoveContext
    from bayestrack.inference.rjmcmc import _birth_forms
    from bayestrack.inference.rjmcmc_kernels import BIRTH_DEATH, death_log_ratio, move_code

    model, obs, truth = scene
    s = RJMCMC(model, RJMCMCConfig(n_chains=1, heights=heights), rng=0)
    q, hq = s.birth(obs), s.height_proposal(obs)
    birth, height = _birth_forms(q, hq, s.heights)
    move = BirthDeath(0.3)
    code, settings = move_code(move, heights, True)
    assert code == BIRTH_DEATH
    r = model.renderer(obs, capacity=8, shared=False)
    rng = np.random.default_rng(4)
    area = model.area
    lo, hi = np.array([area.xmin, area.ymin]), np.array([area.xmax, area.ymax])
    others, cdf, unit = np.empty((8, 2)), np.empty(birth[0].size), np.empty(birth[0].size)
    finite = told_apart = unexplained = 0
    for trial in range(300):
        near = truth[rng.permutation(len(truth))] + rng.normal(0, 0.1, truth.shape)
        far = rng.uniform(lo - 0.4, hi + 0.4, (4, 2))
        xy = np.vstack([near, far])[:int(rng.integers(1, 8))]
        r.set_people(np.column_stack([xy, rng.uniform(1.0, 2.0, len(xy))]) if heights else xy)
        u = rng.random()
        ctx = MoveContext(r, s.log_prior, q, _Stream([u], []), hq)
        p = move.death_proposal(ctx)
        people = np.flatnonzero(r.active)
        n = len(people)
        k = people[min(int(u * n), n - 1)]
        assert p.slots[0] == k
        ratio = death_log_ratio(r.positions, r.shapes, r.active, people, n, k, settings[1],
                                birth, height, others, cdf, unit)
        assert ratio == p.log_ratio or (ratio == -np.inf and p.log_ratio == -np.inf), trial
        if ratio > -np.inf:
            finite += 1
            g = q.given(r.positions[people[people != k]])
            unexplained += g.weight > 0
            wrong = q.given(r.positions[people]).log_density(r.positions[k:k + 1])[0]
            if heights:
                wrong += hq.log_density(r.height_of(k), r.positions[k:k + 1])[0]
            told_apart += ratio != -(move.birth_log_ratio(n - 1, wrong))
    assert finite >= 250 and unexplained >= 250
    assert told_apart >= 0.5 * finite


class _Replay:
    """A stand-in generator replaying given uniforms and normals in the shapes asked
    for (the birth proposal's ``random(8)``, the height's ``random((3, 1))``), and
    ``integers(n)`` as the chain kernel picks (``floor(u n)``)."""

    def __init__(self, u, z):
        self.u, self.z = list(u), list(z)

    def _take(self, pool, size):
        if size is None:
            return pool.pop(0)
        k = int(np.prod(size))
        out = np.array([pool.pop(0) for _ in range(k)])
        return out.reshape(size)

    def random(self, size=None):
        return self._take(self.u, size)

    def standard_normal(self, size=None):
        return self._take(self.z, size)

    def integers(self, n):
        return min(int(self.u.pop(0) * n), n - 1)


@pytest.mark.parametrize("heights", [False, True])
def test_kernel_birth_and_relocation_are_the_moves(scene, heights):
    """The chain kernel's births and relocations (``rjmcmc_kernels.birth_draw``,
    ``relocate_draw``) propose what ``BirthDeath.birth_proposal`` and
    ``Relocate.get_proposal`` propose from the same draws (the slot, the point, the
    height) with the same ratio, to the bit: 300 states of 0-7 people about the true
    ones and anywhere around, the draws steered through every part of the proposal
    (the unexplained foreground, the box prior, the peaks, the occupancy).  Negative
    control: a relocation priced given everyone (the mover explaining its own
    foreground) is told apart in most states."""
    from bayestrack.inference.moves import BirthDeath, MoveContext, Relocate
    from bayestrack.inference.rjmcmc import _birth_forms
    from bayestrack.inference.rjmcmc_kernels import (BIRTH_DEATH, RELOCATE, birth_draw,
                                                     move_code, relocate_draw)

    model, obs, truth = scene
    s = RJMCMC(model, RJMCMCConfig(n_chains=1, heights=heights), rng=0)
    q, hq = s.birth(obs), s.height_proposal(obs)
    birth, height = _birth_forms(q, hq, s.heights)
    bd, reloc = BirthDeath(0.3), Relocate()
    code, settings = move_code(bd, heights, True)
    assert code == BIRTH_DEATH and move_code(reloc, heights, True)[0] == RELOCATE
    r = model.renderer(obs, capacity=8, shared=False)
    rng = np.random.default_rng(8)
    area = model.area
    lo, hi = np.array([area.xmin, area.ymin]), np.array([area.xmax, area.ymax])
    others, cdf, unit = np.empty((8, 2)), np.empty(birth[0].size), np.empty(birth[0].size)
    slot, xy, h = np.zeros(1, dtype=np.int64), np.empty((1, 2)), np.empty(1)
    parts = {"unexplained": 0, "prior": 0, "peak": 0, "occupancy": 0}
    finite = told_apart = 0
    for trial in range(300):
        near = truth[rng.permutation(len(truth))] + rng.normal(0, 0.1, truth.shape)
        far = rng.uniform(lo - 0.4, hi + 0.4, (4, 2))
        xy0 = np.vstack([near, far])[:int(rng.integers(0, 8))]
        r.set_people(np.column_stack([xy0, rng.uniform(1.0, 2.0, len(xy0))]) if heights
                     else xy0)
        u, z = rng.random(12), rng.standard_normal(4)
        # steer the point's part: the unexplained foreground or one of the fixed three
        part = trial % 4
        u[5] = 0.2 if part == 0 else 0.9  # the relocation's u[4] (after its pick)
        u[4] = 0.2 if part == 0 else 0.9  # the birth's
        for at in (1, 0):  # the relocation's fixed part, then the birth's
            u[at] = (0.02, 0.3, 0.8)[part - 1] if part else u[at]
        people = np.flatnonzero(r.active)
        n = len(people)
        # a birth: the kernel reads u[0:11], z[0:4], as Python's draws in order
        p = bd.birth_proposal(MoveContext(r, s.log_prior, q, _Replay(u[:11], z), hq))
        ratio, used = birth_draw(r.positions, r.active, people, n, settings[1], birth, height,
                                 u, 0, z, 0, others, cdf, unit, slot, xy, h)
        assert used == (4 if heights else 2)
        assert ratio == p.log_ratio and slot[0] == p.slots[0], trial
        assert np.array_equal(xy, p.new_xy)
        if heights:
            assert np.array_equal(h, p.new_h)
        g = q.given(r.positions[people])
        parts["unexplained" if g.weight > 0 and u[4] < g.weight else
              ("prior", "peak", "occupancy")[max(part - 1, 0)]] += 1
        if n == 0:
            continue
        # a relocation: the pick u[0], then the draws as a birth's
        p = reloc.get_proposal(MoveContext(r, s.log_prior, q, _Replay(u, z), hq))
        k = people[min(int(u[0] * n), n - 1)]
        assert p.slots[0] == k
        ratio, used = relocate_draw(r.positions, r.shapes, people, n, k, birth, height, u, 1,
                                    z, 0, others, cdf, unit, xy, h)
        assert ratio == p.log_ratio or (np.isnan(ratio) and np.isnan(p.log_ratio)), trial
        assert np.array_equal(xy, p.new_xy)
        if heights:
            assert np.array_equal(h, p.new_h)
        if ratio > -np.inf:
            finite += 1
            wrong = q.given(r.positions[people]).log_density(np.vstack([r.positions[k], xy]))
            if heights:
                wrong = wrong + np.array([hq.log_density(r.height_of(k), r.positions[k:k + 1])[0],
                                          hq.log_density(h, xy)[0]])
            told_apart += ratio != wrong[0] - wrong[1]
    assert min(parts.values()) >= 40, parts
    assert finite >= 200 and told_apart >= 0.5 * finite
