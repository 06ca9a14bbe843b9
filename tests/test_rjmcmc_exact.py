"""RJMCMC against answers known exactly.

1. A lattice toy small enough to enumerate: 4 x 3 ground points, one 40 x 30 camera,
   up to 3 people.  The sampler runs the real move classes with lattice kernels
   (uniform births over the points, steps to neighbouring points, splits two cells
   apart), and its count posterior and per-point occupancy must match the
   enumeration over all ordered tuples of ``SceneModel.log_posterior`` within
   Monte-Carlo error (z-scores from the ESS of each indicator trace).  A birth ratio
   with the set-density 1/(n+1) factor applied to the ordered-tuple density must fail.
2. Continuous split/merge with no data: the posterior is the prior, whose count
   marginal (distance prior off) is the truncated Poisson; a split Jacobian of 1
   instead of 4 must fail.
"""
from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.stats import poisson

from bayestrack.geometry import Area, Rig
from bayestrack.inference import diagnostics
from bayestrack.inference.moves import (BirthDeath, DiscSplit, GaussianStep, GridBirth,
                                        GridSplit, GridStep, Lattice, RandomWalk, Relocate,
                                        SplitMerge)
from bayestrack.inference.rjmcmc import RJMCMC, FastLogPrior, RJMCMCConfig
from bayestrack.models import ObservationModel, PersonShape, SceneModel, ScenePrior
from bayestrack.render import render_depth

from conftest import make_camera

Z_MAX = 4.5  # over ~16 comparisons: a false alarm about once in a thousand runs

LATTICE = Lattice((0.25, 0.25), 0.5, 4, 3)


def make_toy():
    area = Area(0.0, 2.0, 0.0, 1.5)
    cam = make_camera("cam0", [1.0, 0.2, 3.2], [1.0, 0.75, 0.0], 40, 30, f=22)
    rig = Rig((cam,), area, 10.0)
    truth = np.array([[0.25, 0.75], [1.25, 0.75], [1.75, 0.25]])
    person = render_depth(rig, PersonShape(), truth)[0]
    ground = cam.ground_depth()
    img = np.where(person > 0, np.minimum(person, ground), ground)
    img = img + np.random.default_rng(0).normal(0, 0.05, img.shape)
    # A wide likelihood so that the posterior spreads over counts 0..3 and positions.
    model = SceneModel(rig, observation=ObservationModel(sigma=2.4),
                       prior=ScenePrior(count_rate=2.0, max_people=3))
    obs = model.observe([img])
    pts = LATTICE.points
    probs, occupancy, occupancy2 = np.zeros(4), np.zeros(len(pts)), np.zeros(len(pts))
    logs, tuples = [], []
    for k in range(4):
        for c in itertools.product(range(len(pts)), repeat=k):
            logs.append(model.log_posterior(pts[list(c)], obs))
            tuples.append(c)
    w = np.exp(np.array(logs) - max(logs))
    w /= w.sum()
    for wi, c in zip(w, tuples):
        probs[len(c)] += wi
        cnt = np.bincount(np.array(c, dtype=int), minlength=len(pts))
        occupancy += wi * cnt
        occupancy2 += wi * cnt ** 2
    return model, obs, probs, occupancy, occupancy2 - occupancy ** 2


@pytest.fixture(scope="module")
def toy():
    return make_toy()


class WrongBirthDeath(BirthDeath):
    """The classic labelling error: the set-density factor 1/(n+1) on top of a
    density over ordered tuples."""

    def birth_log_ratio(self, n, log_q):
        return super().birth_log_ratio(n, log_q) - np.log(n + 1)


def lattice_sampler(model, seed, birth_death=None, n_draws=1500):
    moves = [(birth_death or BirthDeath(), 0.3), (RandomWalk(GridStep(0.5)), 0.3),
             (Relocate(), 0.2), (SplitMerge(GridSplit(0.5)), 0.2)]
    cfg = RJMCMCConfig(n_chains=4, burn_in=300, n_draws=n_draws, thin=4)
    return RJMCMC(model, cfg, rng=seed, moves=moves, birth=lambda obs: GridBirth(LATTICE),
                  log_prior=LATTICE.restrict(FastLogPrior(model)), capacity=3)


def z_scores(result, probs, occupancy, occupancy_var):
    """|estimate - exact| / MC standard error for each count and each point."""
    n = result.traces["n"]
    z = []
    for k in range(4):
        ind = (n == k).astype(float)
        ess = diagnostics.ess(ind)
        se = np.sqrt(max(probs[k] * (1 - probs[k]), 1e-12) / ess)
        z.append(abs(ind.mean() - probs[k]) / se)
    per_draw = np.array([np.bincount(LATTICE.index(x), minlength=12) if len(x) else
                         np.zeros(12, int) for x in result.samples])
    chains, draws = n.shape
    per_draw = per_draw.reshape(chains, draws, 12)
    for g in np.flatnonzero(occupancy > 0.02):  # rarer points: too few visits for a z
        ess = diagnostics.ess(per_draw[:, :, g])
        se = np.sqrt(max(occupancy_var[g], 1e-12) / ess)
        z.append(abs(per_draw[:, :, g].mean() - occupancy[g]) / se)
    return np.array(z)


@pytest.mark.parametrize("seed", [1, 2])
def test_lattice_posterior_matches_enumeration(toy, seed):
    model, obs, probs, occ, occ_var = toy
    assert probs.min() > 0.05  # the toy really spreads over every count
    res = lattice_sampler(model, seed).run_frame(obs)
    z = z_scores(res, probs, occ, occ_var)
    assert z.max() < Z_MAX, (z.round(2), res.count_probs[:4], probs)
    # Every move family ran.  The posterior sits on the lattice points nearest the
    # people, so steps to neighbours, splits and merges are seldom accepted here;
    # the continuous test below checks them quantitatively.
    for kind in ("birth", "death", "relocate"):
        assert res.acceptance[kind] > 0.01, res.acceptance
    for kind in ("walk", "split", "merge"):
        assert res.proposals[kind] > 500, res.proposals


def test_wrong_birth_ratio_is_detected(toy):
    model, obs, probs, occ, occ_var = toy
    res = lattice_sampler(model, 1, birth_death=WrongBirthDeath()).run_frame(obs)
    assert z_scores(res, probs, occ, occ_var).max() > 2 * Z_MAX  # the same check fails


def test_fast_log_prior_is_the_model_log_prior(toy):
    model = toy[0]
    fast = FastLogPrior(model)
    rng = np.random.default_rng(3)
    for n in range(5):
        X = rng.uniform(-0.5, 2.5, (n, 2))
        assert fast(X) == pytest.approx(model.log_prior(X), rel=1e-9, abs=1e-9)


class UnitJacobianSplit(DiscSplit):
    pass


@pytest.fixture(scope="module")
def blind_model():
    area = Area(0.0, 2.0, 0.0, 1.5)
    cam = make_camera("cam0", [1.0, 0.2, 3.2], [1.0, 0.75, 0.0], 40, 30, f=22)
    return SceneModel(Rig((cam,), area, 10.0),
                      prior=ScenePrior(beta=0.0, count_rate=2.5, max_people=6))


def run_split_merge(model, seed, kernel):
    obs = model.observe([None])  # no camera frame: the posterior is the prior
    moves = [(SplitMerge(kernel), 0.5), (RandomWalk(GaussianStep(0.3)), 0.5)]
    cfg = RJMCMCConfig(n_chains=4, burn_in=500, n_draws=1500, thin=4)
    start = np.random.default_rng(seed).uniform([0, 0], [2, 1.5], (4, 4, 2))
    # splits and merges never reach n = 0: start every chain with 1..4 people
    return RJMCMC(model, cfg, rng=seed, moves=moves).run_frame(
        obs, init=[start[c, :c + 1] for c in range(4)])


@pytest.mark.parametrize("seed", [4, 5])
def test_split_merge_jacobian_gives_the_prior(blind_model, seed):
    res = run_split_merge(blind_model, seed, DiscSplit(0.4))
    # count prior truncated to 1..6 (splits and merges never reach 0)
    k = np.arange(1, 7)
    exact = poisson.pmf(k, 2.5) / poisson.pmf(k, 2.5).sum()
    n = res.traces["n"]
    z = [abs((n == kk).mean() - p) / np.sqrt(p * (1 - p) / diagnostics.ess((n == kk) * 1.0))
         for kk, p in zip(k, exact)]
    assert max(z) < Z_MAX, (np.round(z, 2), res.count_probs[1:7], exact)
    assert res.acceptance["split"] > 0.05 and res.acceptance["merge"] > 0.05
    assert res.acceptance["walk"] > 0.1
    bad = run_split_merge(blind_model, seed, DiscSplit(0.4, log_jacobian=0.0))
    assert bad.count_probs[1:7] @ k < exact @ k - 0.5  # Jacobian 1: far too few people


# -- heights in the state (issue 19) -------------------------------------------------
class ConstantTop:
    """A plan-view height map that says 1.3 m everywhere: a data-driven height
    proposal far from the prior, so a wrong proposal density in the ratios shows."""

    def at(self, xy):
        return np.full(len(np.asarray(xy).reshape(-1, 2)), 1.3)


class FixedTopSampler(RJMCMC):
    def height_proposal(self, obs):
        from bayestrack.inference.moves import HeightProposal

        return HeightProposal(ConstantTop(), self.model.prior.height, 0.05, 0.8)


class BirthIgnoringHeightDensity(BirthDeath):
    """Negative control: the height is drawn from the proposal but its density is
    left out of the birth and death ratios."""

    def get_proposal(self, ctx):
        heights = ctx.heights
        p = super().get_proposal(ctx)
        if heights is not None and p.kind == "birth" and p.new_h is not None:
            u = p.new_xy
            p.log_ratio += float(heights.log_density(p.new_h, u)[0])
        elif heights is not None and p.kind == "death" and p.log_ratio > -np.inf:
            k = p.slots[0]
            p.log_ratio -= float(heights.log_density(ctx.renderer.heights[k:k + 1],
                                                     p.new_xy)[0])
        return p


def run_heights_blind(model, seed, birth_death=None):
    """No data: the posterior of counts and heights is the prior."""
    from bayestrack.inference.moves import HeightWalk

    obs = model.observe([None])
    moves = [(birth_death or BirthDeath(), 0.3), (RandomWalk(GaussianStep(0.3)), 0.2),
             (Relocate(), 0.1), (SplitMerge(DiscSplit(0.4)), 0.2), (HeightWalk(0.1), 0.2)]
    cfg = RJMCMCConfig(n_chains=4, burn_in=500, n_draws=1500, thin=4)
    return FixedTopSampler(model, cfg, rng=seed, moves=moves).run_frame(obs)


@pytest.mark.parametrize("seed", [6, 7])
def test_height_moves_give_the_height_prior(blind_model, seed):
    """Births and relocations draw heights from a data-driven proposal centred on
    1.3 m, splits spread them and the height walk moves them: with no data the
    heights' marginal must still be the height prior (its mean and its children's
    share), and the count the Poisson prior; leaving the height density out of the
    birth ratio (negative control) drags the heights towards the proposal."""
    res = run_heights_blind(blind_model, seed)
    assert res.acceptance["height"] > 0.1 and res.acceptance["birth"] > 0.05
    hp = blind_model.prior.height
    ref = hp.sample(np.random.default_rng(0), 200000)

    def height_z(result):
        """|mean height - prior mean| over its MC error (ESS of the per-draw mean)."""
        h = np.concatenate([x[:, 2] for x in result.samples if len(x)])
        hm = np.array([x[:, 2].mean() if len(x) else ref.mean() for x in result.samples])
        ess = diagnostics.ess(hm.reshape(result.traces["n"].shape))
        return abs(h.mean() - ref.mean()) / (ref.std() / np.sqrt(ess)), h

    z, h = height_z(res)
    assert z < Z_MAX, (z, h.mean(), ref.mean())
    assert abs((h < 1.5).mean() - (ref < 1.5).mean()) < 0.1
    k = np.arange(0, 7)
    exact = poisson.pmf(k, 2.5) / poisson.pmf(k, 2.5).sum()
    # every person of the state (nobody is seen without data)
    assert abs(res.traces["n"].mean() - exact @ k) < 0.4
    z_bad, h_bad = height_z(run_heights_blind(blind_model, seed, BirthIgnoringHeightDensity()))
    assert z_bad > Z_MAX and h_bad.mean() < ref.mean()  # pulled to the proposal


def test_fast_log_prior_with_heights_is_the_model_log_prior(toy):
    model = toy[0]
    fast = FastLogPrior(model)
    rng = np.random.default_rng(4)
    for n in range(5):
        S = np.column_stack([rng.uniform(-0.5, 2.5, (n, 2)), rng.uniform(0.8, 2.2, n)])
        assert fast(S) == pytest.approx(model.log_prior(S), rel=1e-9, abs=1e-9)


# -- a birth proposal that depends on the state (issue 13, part 4) ---------------------
class ShyGridBirth(GridBirth):
    """Lattice stand-in of the unexplained-foreground proposal: given the people of
    the state, points nobody stands on are four times as likely."""

    def given(self, people):
        return _ShyGiven(self.lattice, np.asarray(people, float).reshape(-1, 2))


class _ShyGiven:
    def __init__(self, lattice, people):
        self.lattice = lattice
        pts = lattice.points
        taken = np.zeros(len(pts), bool)
        if len(people):
            taken = np.min(np.hypot(*(pts[:, None, :] - people[None]).transpose(2, 0, 1)),
                           axis=1) < 0.3
        w = np.where(taken, 1.0, 4.0)
        self.p = w / w.sum()

    def sample(self, rng, n=1):
        return self.lattice.points[rng.choice(len(self.p), size=n, p=self.p)]

    def log_density(self, xy):
        idx = self.lattice.index(xy)
        with np.errstate(divide="ignore"):
            return np.where(idx >= 0, np.log(self.p[np.maximum(idx, 0)]), -np.inf)


class DeathGivenEveryone(BirthDeath):
    """Negative control: the death prices the reverse birth given the whole state,
    the dying person included, instead of the people who stay."""

    def get_proposal(self, ctx):
        p = super().get_proposal(ctx)
        if p.kind == "death" and p.log_ratio > -np.inf:
            r, k = ctx.renderer, int(p.slots[0])
            stay = r.active.copy()
            stay[k] = False
            right = ctx.birth.given(r.positions[stay]).log_density(p.new_xy)[0]
            wrong = ctx.birth.given(r.positions[r.active]).log_density(p.new_xy)[0]
            p.log_ratio += float(wrong - right)
        return p


def shy_sampler(model, seed, birth_death=None):
    moves = [(birth_death or BirthDeath(), 0.4), (RandomWalk(GridStep(0.5)), 0.3),
             (Relocate(), 0.3)]
    cfg = RJMCMCConfig(n_chains=4, burn_in=300, n_draws=1500, thin=4)
    return RJMCMC(model, cfg, rng=seed, moves=moves, birth=lambda obs: ShyGridBirth(LATTICE),
                  log_prior=LATTICE.restrict(FastLogPrior(model)), capacity=3)


@pytest.mark.parametrize("seed", [1, 2])
def test_state_dependent_birth_matches_enumeration(toy, seed):
    """Births and relocations from a proposal given the state (the people who stay)
    keep the exact posterior; pricing a death's reverse birth given the state with
    the dying person still in it (negative control) does not."""
    model, obs, probs, occ, occ_var = toy
    res = shy_sampler(model, seed).run_frame(obs)
    z = z_scores(res, probs, occ, occ_var)
    assert z.max() < Z_MAX, (z.round(2), res.count_probs[:4], probs)
    assert res.acceptance["birth"] > 0.01 and res.acceptance["relocate"] > 0.01
    if seed == 1:
        bad = shy_sampler(model, seed, DeathGivenEveryone()).run_frame(obs)
        assert z_scores(bad, probs, occ, occ_var).max() > 2 * Z_MAX


class MapTopSampler(RJMCMC):
    """:class:`FixedTopSampler`'s 1.3 m everywhere as a real height map, so that the
    chain kernel draws the births, deaths and relocations (their proposals have
    kernel forms)."""

    def height_proposal(self, obs):
        from bayestrack.inference.moves import HeightProposal
        from bayestrack.models.occupancy import HeightMap

        area = self.model.area
        top = np.full((int(round((area.ymax - area.ymin) / 0.1)),
                       int(round((area.xmax - area.xmin) / 0.1))), 1.3)
        return HeightProposal(HeightMap(area, 0.1, top), self.model.prior.height, 0.05, 0.8)


def run_kernel_births_blind(model, seed):
    """No data, every move of the default kind in the chain kernel: births and deaths
    (probability 0.3 of a birth, so that the log odds matter), relocations, walks,
    splits and merges, height steps."""
    from bayestrack.inference.moves import HeightWalk

    moves = [(BirthDeath(0.3), 0.3), (RandomWalk(GaussianStep(0.3)), 0.2), (Relocate(), 0.1),
             (SplitMerge(DiscSplit(0.4)), 0.2), (HeightWalk(0.1), 0.2)]
    cfg = RJMCMCConfig(n_chains=4, burn_in=500, n_draws=1500, thin=4)
    return MapTopSampler(model, cfg, rng=seed, moves=moves).run_frame(model.observe([None]))


@pytest.mark.parametrize("seed", [8, 9])
def test_kernel_births_give_the_prior(blind_model, seed, monkeypatch):
    """The chain kernel's births, deaths and relocations (``rjmcmc_kernels.birth_draw``,
    ``death_log_ratio``, ``relocate_draw``) keep the posterior: with no data, the count
    is the Poisson prior and the heights the height prior, though the height proposal
    is centred on 1.3 m.  Negative control: the kernel's births and deaths with the
    log odds of the sub-moves left out (``move_code``'s settings) count too few
    people (births at 0.3 proposed as if at 0.5)."""
    from bayestrack.inference import rjmcmc_kernels

    res = run_kernel_births_blind(blind_model, seed)
    assert res.acceptance["birth"] > 0.05 and res.acceptance["relocate"] > 0.05
    k = np.arange(0, 7)
    exact = poisson.pmf(k, 2.5) / poisson.pmf(k, 2.5).sum()
    n = res.traces["n"]
    z = [abs((n == kk).mean() - p) / np.sqrt(p * (1 - p) / diagnostics.ess((n == kk) * 1.0))
         for kk, p in zip(k, exact)]
    assert max(z) < Z_MAX, (np.round(z, 2), n.mean(), exact @ k)
    hp = blind_model.prior.height
    ref = hp.sample(np.random.default_rng(0), 200000)
    h = np.concatenate([x[:, 2] for x in res.samples if len(x)])
    hm = np.array([x[:, 2].mean() if len(x) else ref.mean() for x in res.samples])
    ess = diagnostics.ess(hm.reshape(n.shape))
    assert abs(h.mean() - ref.mean()) / (ref.std() / np.sqrt(ess)) < Z_MAX, h.mean()

    code = rjmcmc_kernels.move_code

    def without_odds(move, heights, births=False):
        c, settings = code(move, heights, births)
        return (c, (settings[0], 0.0)) if c == rjmcmc_kernels.BIRTH_DEATH else (c, settings)

    monkeypatch.setattr(rjmcmc_kernels, "move_code", without_odds)
    bad = run_kernel_births_blind(blind_model, seed)
    assert bad.traces["n"].mean() < exact @ k - 0.5, bad.traces["n"].mean()
