"""One prior-energy kernel (issue 14.4): every engine's prior energy is
:func:`~bayestrack.models.priors.person_prior_energy`'s, and that kernel is the
paper's eqs. 8-9 (box hinge, inverse-distance pairs cut at ``delta``) over
``2 sigma^2`` plus the height prior's ``-log p(h)``, on random configurations."""
import numpy as np
import pytest

from bayestrack.inference.map_engine import FrameProblem
from bayestrack.inference.particle_likelihood import RenderedLikelihood
from bayestrack.inference.rjmcmc import FastLogPrior
from bayestrack.models import ObservationModel, SceneModel, ScenePrior
from bayestrack.models.priors import HeightPrior
from bayestrack.models.priors import box_energy, distance_energy, temporal_energy
from bayestrack.render import render_depth

from conftest import overhead_rig

PRIORS = [ScenePrior(), ScenePrior(beta=1.0), ScenePrior(alpha=0.3, beta=0.05, delta=0.7)]


def reference_energy(prior: ScenePrior, X: np.ndarray, area, scale: float) -> float:
    """The paper's prior energy written out independently (numpy, all pairs), in
    log-probability units, with the height prior on a third column."""
    P = X[:, :2]
    lo, hi = np.array([area.xmin, area.ymin]), np.array([area.xmax, area.ymax])
    out = np.maximum(lo - P, 0.0) + np.maximum(P - hi, 0.0)
    box = float(np.sum(out ** 2))
    dist = 0.0
    for i in range(len(P)):
        for j in range(i + 1, len(P)):
            d = max(float(np.linalg.norm(P[i] - P[j])), 1e-3)
            dist += (1.0 / d - 1.0 / prior.delta) ** 2 if d < prior.delta else 0.0
    e = (prior.alpha * box + prior.beta * dist) / scale
    if X.shape[1] == 3:
        with np.errstate(divide="ignore"):
            e -= float(np.sum(np.log(_height_pdf(prior, X[:, 2]))))
    return e


def _height_pdf(prior, h):
    """The height mixture's density from scipy (independent of the kernel's)."""
    from scipy import stats

    hp = prior.height
    lo, hi = hp.range
    adult = stats.truncnorm((lo - hp.adult_mean) / hp.adult_sd, (hi - hp.adult_mean) / hp.adult_sd,
                            hp.adult_mean, hp.adult_sd).pdf(h)
    child = stats.uniform(hp.child_range[0], np.diff(hp.child_range)[0]).pdf(h)
    return (1 - hp.child_weight) * adult + hp.child_weight * child


def random_configuration(rng, area, n: int, heights: bool) -> np.ndarray:
    """``n`` people, some outside the area, some pairs well within ``delta``, heights
    mostly inside the prior's range."""
    xy = np.column_stack([rng.uniform(area.xmin - 1, area.xmax + 1, n),
                          rng.uniform(area.ymin - 1, area.ymax + 1, n)])
    if n >= 2:
        xy[1] = xy[0] + rng.normal(0, 0.3, 2)  # a close pair
    if not heights:
        return xy
    return np.column_stack([xy, rng.uniform(0.95, 2.05, n)])


@pytest.fixture(scope="module")
def scene():
    rig = overhead_rig(2, 40, 30)
    truth = np.array([[2.0, 1.5], [3.0, 2.0]])
    depths = render_depth(rig, SceneModel(rig).shape, truth)
    ground = [np.minimum(c.ground_depth(), 10.0) for c in rig]
    return rig, [np.where(p > 0, p, g) for p, g in zip(depths, ground)]


@pytest.mark.parametrize("prior", PRIORS)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_every_engines_prior_energy_is_the_kernels(scene, prior, seed):
    rig, depths = scene
    model = SceneModel(rig, observation=ObservationModel(sigma=0.05), prior=prior)
    scale = model.observation_model.energy_scale
    obs = model.observe(depths)
    fast = FastLogPrior(model)
    likelihood = RenderedLikelihood(model, capacity=8)
    rng = np.random.default_rng(seed)
    for n in range(6):
        for heights in (False, True):
            X = random_configuration(rng, model.area, n, heights)
            expected = reference_energy(prior, X, model.area, scale)
            # the scene model (map, batch, ensemble, the Jacobian's cost)
            assert model.prior_energy(X) == pytest.approx(expected, rel=1e-12, abs=1e-12)
            # rjmcmc's hot-loop log prior is the model's, energy included
            assert fast(X) == pytest.approx(model.log_prior(X), rel=1e-12, abs=1e-12)
            if n == 0:
                continue
            # map's one-person energy: the terms that involve person k
            problem = FrameProblem(model, model.renderer(obs), heights=heights)
            for k in range(n):
                without = np.delete(X, k, axis=0)
                e_k = expected - reference_energy(prior, without, model.area, scale)
                assert problem._person_prior(k, X[k], without[:, :2]) == \
                    pytest.approx(e_k, rel=1e-10, abs=1e-10)
            # pf's candidates for the last slot, the others held where they are
            likelihood.begin(obs, X[:-1, :2], X[:-1, 2] if heights else None)
            cand = random_configuration(rng, model.area, 5, heights)
            got = likelihood._prior_energy(n - 1, cand[:, :2], cand[:, 2] if heights else None)
            want = [reference_energy(prior, np.vstack([X[:-1], c]), model.area, scale)
                    - reference_energy(prior, X[:-1], model.area, scale) for c in cand]
            np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-10)


def test_map_tether_adds_the_temporal_quadratic(scene):
    rig, depths = scene
    model = SceneModel(rig)
    problem = FrameProblem(model, model.renderer(model.observe(depths)))
    X = np.array([[2.0, 1.5], [2.4, 1.7]])
    W, C = np.array([3.0, 0.0]), np.array([[2.1, 1.2], [0.0, 0.0]])
    plain = problem._person_prior(0, X[0], X[1:])
    tethered = problem._person_prior(0, X[0], X[1:], (W, C))
    assert tethered - plain == pytest.approx(3.0 * temporal_energy(C[:1], X[:1]))


def test_numpy_energies_are_the_papers():
    from bayestrack.geometry import Area

    area = Area(0, 2, 0, 1)
    assert box_energy([[1, 0.5]], area) == 0
    assert box_energy([[-0.5, 1.25], [2.5, 0.5]], area) == pytest.approx(0.25 + 0.0625 + 0.25)
    # one pair at 0.5 m: (1/0.5 - 1)^2 = 1; beyond delta nothing
    assert distance_energy([[0, 0], [0.5, 0]], 1.0) == pytest.approx(1.0)
    assert distance_energy([[0, 0], [1.5, 0]], 1.0) == 0.0
    prior = ScenePrior()
    X = np.array([[-0.5, 0.5], [0.0, 0.5]])
    assert prior.energy(X, area) == pytest.approx(0.1 * 0.25 + 0.01 * 1.0)


def test_a_height_outside_the_range_has_infinite_energy(scene):
    """Negative control for the height term: the kernel does not ignore heights."""
    rig, _ = scene
    model = SceneModel(rig)
    X = np.array([[2.0, 1.5, 1.7]])
    assert np.isfinite(model.prior_energy(X))
    assert model.prior_energy(np.array([[2.0, 1.5, 2.5]])) == np.inf
    assert model.prior_energy(X) != pytest.approx(model.prior_energy(X[:, :2]))


def test_temporal_gamma_is_a_step_sd(scene):
    """gamma's scale: the paper's 0.01 with sigma 0.05 is a random walk of 0.5 m steps
    (batch's paper form, ``order=1, speed=None``), temporal_gamma inverts
    BatchEngine.step_sd, and the step is a walking speed over the rig's fps (order 1)
    or, by default, an acceleration over its square (order 2)."""
    from bayestrack.inference.batch import BatchConfig, BatchEngine
    from bayestrack.models.priors import temporal_gamma

    rig, _ = scene
    paper = BatchConfig(order=1, speed=None)
    engine = BatchEngine(SceneModel(rig), paper)
    assert engine.step_sd == pytest.approx(0.5)
    scale = engine.model.observation_model.energy_scale
    assert temporal_gamma(engine.step_sd, scale) == pytest.approx(ScenePrior().gamma)
    walk = temporal_gamma(1.4 / 10, scale)  # 1.4 m/s at 10 fps
    fast = BatchEngine(SceneModel(rig, prior=ScenePrior(gamma=walk)), paper)
    assert fast.step_sd == pytest.approx(0.14)
    walking = BatchEngine(SceneModel(rig), BatchConfig(order=1, speed=1.4))
    assert walking.step_sd == pytest.approx(1.4 / rig.fps)
    assert walking.gamma == pytest.approx(temporal_gamma(1.4 / rig.fps, scale))
    default = BatchEngine(SceneModel(rig), BatchConfig())
    assert default.config.order == 2
    assert default.step_sd == pytest.approx(default.config.acceleration / rig.fps ** 2)
    with pytest.raises(ValueError):
        temporal_gamma(0.0, scale)


def test_hard_core_forbids_closer_pairs_only():
    """A pair closer than ``hard_core`` has zero prior density, in the model's and in
    rjmcmc's hot-loop prior; farther pairs keep the soft distance prior exactly (the
    negative control: without a hard core the close pair is allowed)."""
    rig = overhead_rig()
    soft = SceneModel(rig, prior=ScenePrior(beta=1.0))
    hard = SceneModel(rig, prior=ScenePrior(beta=1.0, hard_core=0.3))
    close = np.array([[0.0, 0.0, 1.6], [0.25, 0.0, 1.6]])
    apart = np.array([[0.0, 0.0, 1.6], [0.35, 0.0, 1.6]])
    assert np.isfinite(soft.log_prior(close)) and np.isfinite(FastLogPrior(soft)(close))
    assert hard.log_prior(close) == -np.inf and FastLogPrior(hard)(close) == -np.inf
    assert hard.log_prior(apart) == soft.log_prior(apart)
    assert FastLogPrior(hard)(apart[:, :2]) == pytest.approx(FastLogPrior(soft)(apart[:, :2]))
    with pytest.raises(ValueError):
        ScenePrior(hard_core=1.0)


# -- drawing heights (issue 19): the draws follow the densities the ratios use ------
def _ks_against(draws: np.ndarray, log_pdf, lo: float, hi: float) -> float:
    """Kolmogorov-Smirnov p-value of ``draws`` against the density ``exp(log_pdf)``
    integrated on a fine grid over [lo, hi] (independent of how the draws are made)."""
    from scipy import stats
    from scipy.integrate import cumulative_trapezoid

    grid = np.linspace(lo, hi, 20001)
    cdf = cumulative_trapezoid(np.exp(log_pdf(grid)), grid, initial=0.0)
    return stats.kstest(draws, lambda x: np.interp(x, grid, cdf / cdf[-1])).pvalue


# the default, and a truncation an adult draw often falls outside (rejection runs)
HEIGHT_PRIORS = [HeightPrior(), HeightPrior(adult_mean=1.75, adult_sd=0.3,
                                            child_range=(1.4, 1.5), range=(1.3, 1.9))]


@pytest.mark.parametrize("seed", [21, 22])
@pytest.mark.parametrize("prior", HEIGHT_PRIORS)
def test_height_prior_draws_follow_its_density(prior, seed):
    draws = prior.sample(np.random.default_rng(seed), 30000)
    assert np.all((draws >= prior.range[0]) & (draws <= prior.range[1]))
    assert _ks_against(draws, prior.log_pdf, *prior.range) > 1e-3
    # negative control: the same draws against a prior with its adults 2 cm taller
    other = HeightPrior(adult_mean=prior.adult_mean + 0.02, adult_sd=prior.adult_sd,
                        child_weight=prior.child_weight, child_range=prior.child_range,
                        range=prior.range)
    assert _ks_against(draws, other.log_pdf, *prior.range) < 1e-3


@pytest.mark.parametrize("seed", [23, 24])
@pytest.mark.parametrize("prior", HEIGHT_PRIORS)
def test_height_proposal_draws_follow_its_density(prior, seed):
    """Births draw a height from :class:`HeightProposal` and put its ``log_density``
    in their ratios: over a seen cell, a cell whose top is a bound (no camera sees
    above it), an unseen cell and outside the map, the draws must follow that
    density; a density with another data weight, or one that takes the bound for a
    height, must not fit."""
    from bayestrack.geometry import Area
    from bayestrack.inference.moves import HeightProposal
    from bayestrack.models.occupancy import HeightMap

    top = np.full((4, 5), np.nan)
    top[1, 2] = 1.25  # a child seen in one cell
    top[1, 3] = 1.35  # someone cut by the images' borders 1.35 m up
    cut = np.zeros(top.shape, dtype=bool)
    cut[1, 3] = True
    area = Area(0.0, 1.0, 0.0, 0.8)
    heights = HeightMap(area, 0.2, top, cut)
    rng = np.random.default_rng(seed)
    for point in ([0.5, 0.3], [0.7, 0.3], [0.1, 0.1], [3.0, 3.0]):
        xy = np.tile(point, (30000, 1))
        q = HeightProposal(heights, prior, sd=0.08, data_weight=0.6)
        draws = q.sample(rng, xy)
        lo, hi = min(draws.min(), prior.range[0]) - 0.1, max(draws.max(), prior.range[1]) + 0.1

        def density(h, proposal=q):
            return proposal.log_density(h, np.tile(point, (len(h), 1)))

        assert _ks_against(draws, density, lo, hi) > 1e-3, point
        h, log_q = q.draw(rng, xy[:50])  # a birth's draw carries its density
        np.testing.assert_allclose(log_q, q.log_density(h, xy[:50]), rtol=1e-12)
        if point == [0.5, 0.3]:
            wrong = HeightProposal(heights, prior, sd=0.08, data_weight=0.5)
            assert _ks_against(draws, lambda h: density(h, wrong), lo, hi) < 1e-3
        if point == [0.7, 0.3]:
            bound = min(1.35, prior.range[1])
            assert q.centre(np.array([point]))[0] == pytest.approx(prior.above([bound])[0][0])
            as_height = HeightProposal(HeightMap(area, 0.2, top), prior, sd=0.08,
                                       data_weight=0.6)
            assert _ks_against(draws, lambda h: density(h, as_height), lo, hi) < 1e-3


@pytest.mark.parametrize("seed", [25, 26])
def test_height_proposal_on_the_cells_own_tops_draws_follow_its_density(seed):
    """Beside a taller person the plan-view top is theirs; with ``local_share`` the
    data part also has a component on each cell's own top within the reach
    (``HeightMap.cells``).  At a child's cell beside an adult's the draws must follow
    that mixture's density (and carry it, as a birth's); the single Gaussian on the
    top (``local_share`` 0, the proposal before) must not fit them, and puts no mass
    near the child's height."""
    from bayestrack.geometry import Area
    from bayestrack.inference.moves import HeightProposal
    from bayestrack.models.occupancy import HeightMap

    prior = HeightPrior()
    cells = np.full((4, 5), np.nan)
    cells[1, 2], cells[1, 3] = 1.75, 1.1  # an adult's head, a child's beside it
    top = np.full(cells.shape, np.nan)
    for iy, ix in zip(*np.nonzero(np.isfinite(cells))):  # the reach: one cell
        window = top[max(iy - 1, 0):iy + 2, max(ix - 1, 0):ix + 2]
        window[:] = np.fmax(window, cells[iy, ix])
    area = Area(0.0, 1.0, 0.0, 0.8)
    heights = HeightMap(area, 0.2, top, None, cells, 1)
    point = [0.7, 0.3]  # the child's cell: top 1.75, own cells 1.75 and 1.1
    xy = np.tile(point, (30000, 1))
    rng = np.random.default_rng(seed)
    q = HeightProposal(heights, prior, sd=0.05, data_weight=0.8, local_share=0.5)
    draws = q.sample(rng, xy)
    lo, hi = min(draws.min(), prior.range[0]) - 0.1, max(draws.max(), prior.range[1]) + 0.1

    def density(h, proposal):
        return proposal.log_density(h, np.tile(point, (len(h), 1)))

    assert _ks_against(draws, lambda h: density(h, q), lo, hi) > 1e-3
    h, log_q = q.draw(rng, xy[:50])
    np.testing.assert_allclose(log_q, q.log_density(h, xy[:50]), rtol=1e-12)
    # the child's component: a fifth of the draws (0.8 x 0.5 over two cells)
    near = np.mean(np.abs(draws - 1.1) < 0.1)
    assert 0.18 <= near <= 0.26, near
    single = HeightProposal(heights, prior, sd=0.05, data_weight=0.8)
    assert _ks_against(draws, lambda h: density(h, single), lo, hi) < 1e-3
    assert np.mean(np.abs(single.sample(rng, xy) - 1.1) < 0.1) < 0.05
    # a map without its cells' own tops is the single Gaussian, whatever the share
    bare = HeightProposal(HeightMap(area, 0.2, top), prior, sd=0.05, data_weight=0.8,
                          local_share=0.5)
    np.testing.assert_array_equal(bare.log_density(h, xy[:50]), single.log_density(h, xy[:50]))
    # where no camera sees above the child's own top it is a bound: that component is
    # the prior above it (a person leaving the view is not a short one wholly in it)
    cells_cut = np.zeros(cells.shape, dtype=bool)
    cells_cut[1, 3] = True
    bounded = HeightProposal(HeightMap(area, 0.2, top, None, cells, 1, cells_cut), prior,
                             sd=0.05, data_weight=0.8, local_share=0.5)
    draws = bounded.sample(rng, xy)
    assert _ks_against(draws, lambda h: density(h, bounded), lo, hi) > 1e-3
    assert np.mean(np.abs(draws - 1.1) < 0.1) < 0.05
    assert _ks_against(draws, lambda h: density(h, q), lo, hi) < 1e-3
