"""The scene model's parts against closed forms: priors, the occupancy proposal, the
observation model and the least-squares form."""
import numpy as np
import pytest
from scipy import stats

from bayestrack.geometry import Area
from bayestrack.models import ObservationModel, PersonShape, SceneModel, ScenePrior
from bayestrack.models.priors import box_energy, distance_residuals
from bayestrack.render import render_depth

from conftest import make_camera, overhead_rig


def _scene(rng, n=3, loss="gaussian", rig=None):
    rig = rig or overhead_rig(3, 80, 60)
    model = SceneModel(rig, observation=ObservationModel(loss=loss))
    truth = np.column_stack([rng.uniform(1, 5, n), rng.uniform(1, 3, n)])
    people = render_depth(rig, PersonShape(), truth)
    ground = [np.minimum(c.ground_depth(), 10.0) for c in rig]
    depths = [np.where(p > 0, p + rng.normal(0, 0.01, p.shape), g) for p, g in zip(people, ground)]
    return model, truth, model.observe(depths)


def test_box_prior_is_a_normalised_density():
    """exp(log_prior) for one person integrates to P(n = 1) over the plane."""
    model = SceneModel(overhead_rig(1, 16, 12))
    a = model.area
    xs = np.linspace(a.xmin - 3, a.xmax + 3, 361)
    ys = np.linspace(a.ymin - 3, a.ymax + 3, 241)
    dens = np.array([[np.exp(model.log_prior([[x, y]])) for x in xs] for y in ys])
    total = np.trapezoid(np.trapezoid(dens, xs, axis=1), ys)
    assert total == pytest.approx(np.exp(model.prior.log_count_prior(1)), rel=1e-3)


def test_distance_prior_zero_beyond_delta_and_gradient():
    X = np.array([[0.0, 0.0], [0.6, 0.0], [3.0, 0.0]])
    r, i, j, grad = distance_residuals(X, 1.0)
    assert np.allclose(r[(i == 0) & (j == 2)], 0) and np.allclose(r[(i == 1) & (j == 2)], 0)
    k = np.flatnonzero((i == 0) & (j == 1))[0]
    assert r[k] == pytest.approx(1 / 0.6 - 1.0)
    h = 1e-6
    for axis in range(2):
        Xp, Xm = X.copy(), X.copy()
        Xp[0, axis] += h
        Xm[0, axis] -= h
        fd = (distance_residuals(Xp, 1.0)[0][k] - distance_residuals(Xm, 1.0)[0][k]) / (2 * h)
        assert grad[k, axis] == pytest.approx(fd, rel=1e-5, abs=1e-8)


def test_box_energy_is_the_squared_hinge():
    area = Area(0, 2, 0, 1)
    assert box_energy([[1, 0.5]], area) == 0
    assert box_energy([[-0.5, 1.25]], area) == pytest.approx(0.25 + 0.0625)


def test_prior_weights_keep_the_papers_ratio():
    """In log-probability units the priors are the paper's energies over 2 sigma^2."""
    model = SceneModel(overhead_rig(1, 16, 12), observation=ObservationModel(sigma=0.1),
                       prior=ScenePrior(alpha=0.1, beta=0.01))
    X = np.array([[-0.3, 1.0], [0.2, 1.0]])
    expected = (0.1 * box_energy(X, model.area)
                + 0.01 * np.sum(distance_residuals(X, 1.0)[0] ** 2)) / (2 * 0.1 ** 2)
    assert model.prior_energy(X) == pytest.approx(expected)
    r = model.prior_residuals(X)
    assert 0.5 * r @ r == pytest.approx(expected)


@pytest.mark.parametrize("loss", ["gaussian", "robust"])
@pytest.mark.parametrize("seed", [0, 1])
def test_residuals_are_the_negative_log_posterior(seed, loss):
    rng = np.random.default_rng(seed)
    model, truth, obs = _scene(rng, loss=loss)
    for X in (truth, truth + 0.1, truth[:2]):
        r = model.residuals(X, obs)
        base = model.residuals(np.zeros((0, 2)), obs)
        # 0.5 |r|^2 differs from -log likelihood - prior energy by a constant only
        lhs = 0.5 * r @ r - 0.5 * base @ base
        rhs = -(model.log_likelihood(X, obs) - model.log_likelihood(np.zeros((0, 2)), obs)) \
            + model.prior_energy(X)
        assert lhs == pytest.approx(rhs, rel=1e-8, abs=1e-6)


def test_truth_is_more_likely_than_perturbations():
    rng = np.random.default_rng(4)
    model, truth, obs = _scene(rng, n=4)
    best = model.log_posterior(truth, obs)
    for _ in range(10):
        assert model.log_posterior(truth + rng.normal(0, 0.1, truth.shape), obs) < best
    assert model.log_posterior(truth[:3], obs) < best
    assert model.log_posterior(np.vstack([truth, [[3.0, 0.2]]]), obs) < best


def test_missing_camera_and_invalid_pixels_leave_the_likelihood():
    rng = np.random.default_rng(2)
    model, truth, _ = _scene(rng)
    rig = model.rig
    people = render_depth(rig, PersonShape(), truth)
    depths = [np.where(p > 0, p, np.minimum(c.ground_depth(), 10)) for p, c in zip(people, rig)]
    depths[0] = None
    depths[1] = depths[1].copy()
    depths[1][:10] = 0.0
    depths[1][10:12] = np.nan
    obs = model.observe(depths)
    w = model.pack.split(obs.weight)
    assert not w[0].any() and not w[1][:12].any() and w[2].all()
    assert np.isfinite(model.log_likelihood(truth, obs))


def test_occupancy_peaks_and_sampling():
    rng = np.random.default_rng(3)
    model, truth, obs = _scene(rng, n=3)
    occ = model.occupancy(obs)
    peaks = occ.peaks()
    assert len(peaks) == 3
    d = np.linalg.norm(peaks[:, None] - truth[None], axis=2)
    assert d.min(axis=1).max() < 0.15
    draws = occ.sample(np.random.default_rng(0), 40000)
    ix = np.floor((draws[:, 0] - occ.area.xmin) / occ.cell).astype(int)
    iy = np.floor((draws[:, 1] - occ.area.ymin) / occ.cell).astype(int)
    counts = np.bincount(iy * occ.shape[1] + ix, minlength=occ.density.size)
    expected = occ.density.ravel() * len(draws)
    big = expected > 20
    chi2 = np.sum((counts[big] - expected[big]) ** 2 / expected[big])
    assert stats.chi2.sf(chi2, big.sum() - 1) > 1e-3
    # the log density integrates to one over the area
    xs, ys = occ.cell_centers()
    grid = np.array([[x, y] for y in ys for x in xs])
    assert np.sum(np.exp(occ.log_density(grid))) * occ.cell ** 2 == pytest.approx(1.0)


def test_empty_scene_has_no_foreground():
    rig = overhead_rig(2, 40, 30)
    model = SceneModel(rig)
    rng = np.random.default_rng(0)
    depths = [np.minimum(c.ground_depth(), 10) + rng.normal(0, 0.01, c.shape) for c in rig]
    obs = model.observe(depths)
    assert obs.n_foreground == 0
    assert len(model.occupancy(obs).peaks()) == 0


def test_girth_shorter_only_narrows_short_people_and_keeps_tall_ones():
    """``girth_shorter_only``: below the base height the radius follows the height as
    with ``girth_scaling`` alone; above it, it stays the base radius (the negative
    control: without the flag a tall person is wider)."""
    from bayestrack.models.shape import height_slopes

    both = PersonShape(girth_scaling=1.0)
    short = PersonShape(girth_scaling=1.0, girth_shorter_only=True)
    h = np.array([1.1, 1.5, short.height, 2.0])
    a, b = both.for_heights(h), short.for_heights(h)
    np.testing.assert_array_equal(a[:3], b[:3])
    assert b[0, 0] < b[1, 0] < b[2, 0] == short.body_radius
    assert b[3, 0] == short.body_radius < a[3, 0]
    np.testing.assert_array_equal(a[:, 1:], b[:, 1:])  # only the radius differs
    with pytest.raises(ValueError):
        height_slopes(short)
    assert height_slopes(PersonShape(girth_shorter_only=True))[2] == 0.0


def test_person_entry_depth_is_where_the_ray_enters_the_box():
    """Against points marched along each ray: just farther than the entry depth the
    point is inside the widened area's box, just nearer it is outside (or behind the
    camera), and a ray given NaN is outside at every step."""
    from bayestrack.models.observation import person_entry_depth
    from bayestrack.render import CameraPack

    area = Area(0.0, 3.0, 0.0, 2.0)
    cams = [make_camera("top", [1.5, 1.0, 3.0], [1.5, 1.0, 0.0], 40, 30),
            make_camera("side", [-1.0, -1.0, 2.5], [3.0, 2.5, 0.0], 40, 30),
            make_camera("low", [1.5, 1.0, 1.2], [4.0, 1.0, 1.2], 40, 30)]  # inside the box
    pack = CameraPack(cams)
    entry = person_entry_depth(pack, area, margin=0.5, height=2.3)
    centers = np.repeat(pack.centers, np.diff(pack.offsets), axis=0)
    lo, hi = np.array([-0.5, -0.5, 0.0]), np.array([3.5, 2.5, 2.3])

    def inside(t):
        p = centers + t[:, None] * pack.rays
        return np.all((p >= lo - 1e-9) & (p <= hi + 1e-9), axis=1)

    hit = np.isfinite(entry)
    assert 0.3 < hit.mean() < 1
    assert inside(np.where(hit, entry + 1e-6, 0.0))[hit].all()
    outside = hit & (entry > 0)
    assert not inside(np.where(outside, entry - 1e-6, 0.0))[outside].any()
    low = slice(pack.offsets[2], pack.offsets[3])
    assert np.all(entry[low] == 0)
    for t in np.linspace(0.01, 20.0, 400):
        assert not inside(np.full(len(entry), t))[~hit].any()


def test_the_likelihoods_noise_is_taken_where_a_person_would_be():
    """With depth-dependent noise, ``noise_depth="person"`` weighs a pixel by the
    noise at the given person depth, ``"empty"`` (the default) by the empty scene's and
    ``"none"`` by ``sigma`` alone; the foreground test keeps the empty scene's noise
    every way; a foreground pixel
    with ``noise_at_reading`` takes the depth it reads; without depth-dependent noise
    the weights do not depend on it."""
    from bayestrack.render import CameraPack

    rig = overhead_rig()
    pack = CameraPack(rig)
    empty = np.full(pack.n_pixels, 6.0)
    depths = [np.full((c.height, c.width), 5.0) for c in rig.cameras]
    depths[0][:5] = 2.0  # foreground
    person = np.full(pack.n_pixels, 3.0)
    person[-10:] = np.nan  # a ray that misses the box: the empty scene's depth
    weight = lambda z: 1 / (0.05 ** 2 + (0.01 * z ** 2) ** 2)  # noqa: E731
    at_person = ObservationModel(noise_z2=0.01, noise_depth="person").prepare(pack, depths,
                                                                               empty, person)
    at_empty = ObservationModel(noise_z2=0.01).prepare(pack, depths, empty, person)
    assert at_person.foreground.any()
    assert np.array_equal(at_person.foreground, at_empty.foreground)
    assert np.allclose(at_person.weight[:-10], weight(3.0))
    assert np.allclose(at_person.weight[-10:], weight(6.0))
    assert np.allclose(at_empty.weight, weight(6.0))
    reading = ObservationModel(noise_z2=0.01, noise_at_reading=True,
                               noise_depth="person").prepare(pack, depths, empty, person)
    fg = reading.foreground
    assert np.allclose(reading.weight[fg], weight(2.0))
    assert np.allclose(reading.weight[~fg][:-10], weight(3.0))
    # "none": the noise sets the foreground margin only, the weights are sigma's
    nowhere = ObservationModel(noise_z2=0.01, noise_depth="none").prepare(pack, depths,
                                                                          empty, person)
    assert np.array_equal(nowhere.foreground, at_empty.foreground)
    assert np.allclose(nowhere.weight, 1 / 0.05 ** 2)
    read = ObservationModel(noise_z2=0.01, noise_depth="none",
                            noise_at_reading=True).prepare(pack, depths, empty)
    assert np.allclose(read.weight[fg], weight(2.0))
    assert np.allclose(read.weight[~fg], 1 / 0.05 ** 2)
    flat = ObservationModel()
    assert np.array_equal(flat.prepare(pack, depths, empty).weight,
                          flat.prepare(pack, depths, empty, person).weight)
    with pytest.raises(ValueError, match="noise_depth"):
        ObservationModel(noise_depth="floor")


def test_inlier_weights_are_the_robust_mixtures_responsibilities():
    """On the robust loss a pixel's inlier weight is its weight times the posterior
    probability of the mixture's Gaussian component, written here from the densities
    (a normal of sd ``sigma`` against a uniform over the depth range, mixed
    ``1 - eps : eps``), and 0 where that is under one half; with the weights of a
    noisier sensor the same formula at that pixel's sd.  Negative control: the Gaussian
    loss has no outliers and keeps every weight."""
    om = ObservationModel(sigma=0.05, loss="robust", outlier_fraction=0.05, depth_range=10.0)
    r = np.linspace(-0.6, 0.6, 241)
    for sd in (om.sigma, 0.09):
        w = np.full(r.shape, 1.0 / sd ** 2)
        inlier = (1 - om.outlier_fraction) * stats.norm.pdf(r, 0.0, sd)
        # the outlier floor is set against sigma's peak density: at another sd the
        # uniform it stands for is scaled by sigma / sd
        outlier = om.outlier_fraction / om.depth_range * om.sigma / sd
        p = inlier / (inlier + outlier)
        expected = np.where(p >= 0.5, w * p, 0.0)
        got = om.inlier_weights(r, w)
        assert np.allclose(got, expected, rtol=1e-12, atol=0.0)
        assert got[len(r) // 2] == pytest.approx(w[0], rel=1e-3)  # r = 0: an inlier
        assert got[0] == got[-1] == 0.0  # 0.6 m off: an outlier
        assert 0 < np.count_nonzero(got) < len(r)
    gaussian = ObservationModel(sigma=0.05).inlier_weights(r, w)
    assert np.array_equal(gaussian, w)
