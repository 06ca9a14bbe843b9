"""The tempering factor for correlated pixels (issue 13, part 3)."""
import numpy as np
import pytest

from bayestrack.models import ObservationModel
from bayestrack.models.tempering import (nees_tempering, residual_correlation,
                                         tempering_factor)
from bayestrack.render.pack import CameraPack
from bayestrack.sim import make_rig


def _ar_field(rng, shape, rho_u, rho_v, n=1):
    """Separable AR(1) fields with unit variance: corr = rho_u^|du| rho_v^|dv|."""
    H, W = shape
    e = rng.standard_normal((n, H, W))
    out = np.empty_like(e)
    out[:, :, 0] = e[:, :, 0]
    for u in range(1, W):  # along rows
        out[:, :, u] = rho_u * out[:, :, u - 1] + np.sqrt(1 - rho_u ** 2) * e[:, :, u]
    f = np.empty_like(out)
    f[:, 0] = out[:, 0]
    for v in range(1, H):  # along columns
        f[:, v] = rho_v * f[:, v - 1] + np.sqrt(1 - rho_v ** 2) * out[:, v]
    return f


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_correlation_is_recovered_inside_masks(seed):
    rng = np.random.default_rng(seed)
    f = _ar_field(rng, (80, 100), 0.7, 0.4, n=4)
    masks = [rng.random((80, 100)) < 0.8 for _ in range(4)]
    ru, rv = residual_correlation(list(f), masks)
    assert abs(ru - 0.7) < 0.03 and abs(rv - 0.4) < 0.03


@pytest.mark.parametrize("seed", [0, 1])
def test_tau_gives_the_variance_of_a_sum(seed):
    """The sum over N correlated pixels has variance N / tau (the derivation); the
    untempered claim, N, is the negative control and is far off."""
    rng = np.random.default_rng(seed)
    rho_u, rho_v = 0.6, 0.5
    f = _ar_field(rng, (60, 60), rho_u, rho_v, n=1500)
    N = 60 * 60
    var = f.reshape(len(f), -1).sum(axis=1).var()
    tau = tempering_factor(rho_u, rho_v)
    # edge effects of a finite 60 x 60 field shave a few per cent off the asymptote
    assert 0.8 < var / (N / tau) < 1.1
    assert var / N > 5  # independent pixels understate it


def test_tempering_scales_every_pixel_weight():
    rig = make_rig(2, size=(40, 30), focal=30.0)
    pack = CameraPack(rig)
    empty = np.full(pack.n_pixels, 4.0)
    depth = [np.full(c.shape, 3.0) for c in rig.cameras]
    full = ObservationModel().prepare(pack, depth, empty)
    tempered = ObservationModel(tempering=0.01).prepare(pack, depth, empty)
    np.testing.assert_allclose(tempered.weight, 0.01 * full.weight)
    np.testing.assert_array_equal(tempered.foreground, full.foreground)
    with pytest.raises(ValueError):
        ObservationModel(tempering=0.0)


def test_nees_tempering_calibrates():
    rng = np.random.default_rng(3)
    C = np.array([[2.0, 0.3], [0.3, 1.0]]) * 1e-4
    e = rng.multivariate_normal([0, 0], 50 * C, size=4000)
    tau = nees_tempering(e, np.repeat(C[None], len(e), 0))
    assert abs(tau - 1 / 50) < 0.002



def _matched_errors(scene, estimates, covariances):
    """Errors (truth minus estimate) of the estimates matched to the truth
    (:func:`bayestrack.eval.matched_errors`), and the matched rows of each covariance
    list in ``covariances`` (per frame arrays, as the estimates')."""
    from bayestrack.eval import matched_errors

    truth = [scene.trajectories.frame(t)[1] for t in range(len(estimates))]
    errors, rows = matched_errors(truth, estimates)
    return errors, [np.array([per_frame[t][k] for t, k in rows]).reshape(-1, 2, 2)
                    for per_frame in covariances]


@pytest.mark.slow  # eleven short realistic sequences: ~20 s
def test_map_ellipses_cover_realistic_errors():
    """Issue 13: on realistic simulations (articulated bodies, furniture) the
    covariances of map's model (the robust loss, ``map_engine.MAP_MODEL``) hold
    0.85-0.95 of the matched people in their 90 % ellipses and about half in their
    50 % ones, pooled over seeds the robust calibration
    (:data:`~bayestrack.models.tempering.ROBUST_PIXEL_WORTH`) did not use (it used
    10-19 at 188 x 120).  Batch reports a share of map's covariances at its own
    estimates (``test_batch_engine.py``).  Negative controls on the
    same estimates: the plain Laplace covariance (``effective_pixels=None``) covers
    almost nobody, and the robust loss's views counted at the Gaussian loss's
    ``n_eff`` (what the covariances were before
    :func:`~bayestrack.models.tempering.loss_pixels`) cover everyone.  Measured
    (seeds 40-51, 140 matches): 50 % ellipses 0.51, 90 % 0.89, mean NEES 1.7; at the
    Gaussian's ``n_eff`` 1.00, 1.00 and 0.04; Laplace 0.00, 0.01 and 530."""
    from bayestrack.eval import ellipse_coverage
    from bayestrack.inference.map_engine import MapConfig, MapEngine
    from bayestrack.methods import get_method
    from bayestrack.models import SceneModel
    from bayestrack.models.tempering import ROBUST_PIXEL_WORTH, VIEW_PIXELS
    from bayestrack.sim import SimulationConfig, build_scene

    spec = get_method("map").default_settings().model
    assert spec.observation.loss == "robust"
    errors, default, gaussian_worth, laplace = [], [], [], []
    # Errors persist over a person's frames: many short sequences (12 seeds of 2-4
    # frames, 60 people) pin the coverage down better than a few long ones.
    for seed in range(40, 52):
        frames = 4 if seed % 10 == 0 else 2
        scene = build_scene(SimulationConfig(people=5, frames=frames, size=(188, 120),
                                             rgb=False), rng=seed)
        model = SceneModel(scene.rig, spec.shape, spec.observation, spec.prior,
                           [scene.background_measurement(i) for i in range(len(scene.rig))])
        obs = [model.observe([d.astype(float) for d in scene.render(t).depth])
               for t in range(frames)]
        mapper = MapEngine(model)
        ests = list(mapper.track(obs))
        others = []
        for config in (MapConfig(view_pixels=VIEW_PIXELS / ROBUST_PIXEL_WORTH),
                       MapConfig(effective_pixels=None)):
            other = MapEngine(model, config)
            other.set_girth(mapper.girth)
            others.append([other.covariances(o, est.state)[:, :2, :2] if est.n else
                           np.zeros((0, 2, 2)) for o, est in zip(obs, ests)])
        e, (C, C1, C0) = _matched_errors(scene, ests,
                                         [[est.covariances for est in ests], *others])
        errors.append(e)
        default.append(C)
        gaussian_worth.append(C1)
        laplace.append(C0)
    errors = np.concatenate(errors)
    cov = ellipse_coverage(errors, np.concatenate(default))
    old = ellipse_coverage(errors, np.concatenate(gaussian_worth))
    neg = ellipse_coverage(errors, np.concatenate(laplace))
    assert cov["num_calibration_pairs"] >= 100
    assert 0.85 <= cov["ellipse_coverage_90"] <= 0.95, cov
    assert 0.42 <= cov["ellipse_coverage_50"] <= 0.62, cov
    assert old["ellipse_coverage_50"] > 0.9, old
    assert neg["ellipse_coverage_90"] < 0.2 and neg["mean_nees"] > 100, neg


def test_loss_pixels_scales_the_gaussian_calibration():
    """The robust loss's ``n_eff`` is the Gaussian one's times the calibrated worth;
    the Gaussian loss and None pass through, scalars stay scalars and arrays
    arrays."""
    from bayestrack.models.tempering import ROBUST_PIXEL_WORTH, loss_pixels

    assert loss_pixels(0.037, "gaussian") == 0.037
    assert loss_pixels(None, "robust") is None
    assert loss_pixels(0.037, "robust") == pytest.approx(0.037 * ROBUST_PIXEL_WORTH)
    assert np.ndim(loss_pixels(0.037, "robust")) == 0
    both = loss_pixels(np.array([0.01, 0.02]), "robust")
    assert both.shape == (2,) and np.allclose(both, [0.01 * ROBUST_PIXEL_WORTH,
                                                     0.02 * ROBUST_PIXEL_WORTH])


def test_shape_bias_factor_is_the_covariance_widening():
    """One factor, two uses: map widens covariances by it, batch divides each frame's
    data by it; at least 1 (never narrower than the Laplace covariance), ones without
    ``effective_pixels``."""
    from bayestrack.models.tempering import shape_bias_covariance, shape_bias_factor

    pixels = np.array([0.0, 0.01, 600.0, 1500.0])
    C = np.tile(np.eye(2) * 1e-8, (4, 1, 1))
    f = shape_bias_factor(pixels, 0.03, tempering=0.5)
    assert np.allclose(f, [1.0, 1.0, 1e4, 2.5e4])
    assert np.allclose(shape_bias_covariance(C, pixels, 0.03, 0.5), C * f[:, None, None])
    assert np.all(shape_bias_factor(pixels, None) == 1.0)
    with pytest.raises(ValueError):
        shape_bias_factor(pixels, 0.0)


def test_border_outline_fractions():
    """The share of a silhouette's outline on the image border: none for a person
    inside the image, the cut side's share for one the border cuts."""
    from bayestrack.models.tempering import border_outline_fractions

    ids = np.full((20, 30), -1)
    ids[5:10, 10:15] = 0  # inside: outline 16 pixels, none on the border
    ids[8:13, 0:4] = 1  # cut by the left border
    f = border_outline_fractions([ids, np.full((20, 30), -1)], 3)
    assert f.shape == (3, 2)
    assert f[0, 0] == 0.0
    mine = ids == 1
    pad = np.pad(mine, 1)
    inner = mine & pad[:-2, 1:-1] & pad[2:, 1:-1] & pad[1:-1, :-2] & pad[1:-1, 2:]
    outline = (mine & ~inner).sum()
    assert np.isclose(f[1, 0], mine[:, 0].sum() / outline)
    assert np.all(f[:, 1] == 0) and np.all(f[2] == 0)


def test_view_covariance_weighs_each_view():
    """Each view worth ``n_eff`` pixels: one full view of N pixels gives
    ``(H n_eff / (tau N) + P)^-1``; a second equal view halves the information's
    inverse; a view showing part of the person counts for less (wider), and its
    weight never exceeds the plain Laplace one (at most 1)."""
    from bayestrack.models.tempering import view_covariance, view_weights

    H = np.array([[4.0, 1.0], [1.0, 2.0]]) * 1e7
    P = np.eye(2) * 10.0
    one = view_covariance(H[None, None], P[None], [[1000.0]], [[1.0]], 0.04, 0.5,
                          exponent=6.0, damping=0.0)
    np.testing.assert_allclose(one[0], np.linalg.inv(H * 0.04 / 500 + P), rtol=1e-9)
    two = view_covariance(np.stack([H, H])[:, None], P[None], [[1000.0, 1000.0]],
                          [[1.0, 1.0]], 0.04, 0.5, damping=0.0)
    np.testing.assert_allclose(two[0], np.linalg.inv(2 * H * 0.04 / 500 + P), rtol=1e-9)
    part = view_covariance(np.stack([H, H])[:, None], P[None], [[1000.0, 1000.0]],
                           [[1.0, 0.8]], 0.04, 0.5, exponent=6.0, damping=0.0)
    assert np.all(np.linalg.eigvalsh(part[0] - two[0]) > 0)
    w = view_weights([[0.01, 1e4]], [[1.0, 1.0]], 0.04)
    assert w[0, 0] == 1.0 and np.isclose(w[0, 1], 0.04 / 1e4)
    with pytest.raises(ValueError):
        view_weights([[1.0]], [[1.0]], 0.0)


def test_border_outline_fractions_match_the_padded_images():
    """The one-pass count against the shifted-image comparison it replaced, on random
    id images (people touching each other and every border, ids beyond ``n`` left
    out)."""
    from bayestrack.models.tempering import border_outline_fractions

    def shifted(ids, n):
        pad = np.pad(ids, 1, constant_values=-2)
        H, W = ids.shape
        edge = np.zeros(ids.shape, bool)
        for dv, du in ((0, 1), (2, 1), (1, 0), (1, 2)):
            edge |= pad[dv:dv + H, du:du + W] != ids
        ring = np.zeros(ids.shape, bool)
        ring[0] = ring[-1] = ring[:, 0] = ring[:, -1] = True
        mine = edge & (ids >= 0)
        outline = np.bincount(ids[mine], minlength=n)[:n]
        border = np.bincount(ids[mine & ring], minlength=n)[:n]
        return np.where(outline > 0, border / np.maximum(outline, 1), 0.0)

    rng = np.random.default_rng(3)
    for _ in range(20):
        H, W = rng.integers(1, 30, 2)
        images = [np.repeat(np.repeat(rng.integers(-1, 6, (H, W)), 2, 0), 3, 1)
                  .astype(np.int32) for _ in range(2)]
        got = border_outline_fractions(images, 4)
        assert np.array_equal(got, np.column_stack([shifted(i, 4) for i in images]))


def test_views_count_their_pixels_at_the_likelihoods_sigma():
    """Module notes, "Reference noise": what a view says of a person's place is its
    shape bias, so its ``J^T J`` is taken with every pixel's noise at the likelihood's
    ``sigma``, whatever sensor noise the pixel's weight carries.  The same frame
    (observed depth and foreground) with and without a sensor's ``z^2`` noise in its
    weights gives the same views, pixels, seen shares and covariances; the
    renderer's own normal equations, at the noisy weights, give less (the negative
    control: what the views were before)."""
    from dataclasses import replace

    from bayestrack.inference.map_engine import MAP_MODEL
    from bayestrack.models import SceneModel
    from bayestrack.models.jacobian import camera_normal_equations
    from bayestrack.models.tempering import (camera_view_pixels, renderer_view_information,
                                             view_covariance)
    from bayestrack.sim import SimulationConfig, build_scene

    assert MAP_MODEL == {"observation.loss": "robust"}
    scene = build_scene(SimulationConfig(people=4, frames=1, size=(188, 120), rgb=False),
                        rng=7)
    backgrounds = [scene.background_measurement(i) for i in range(len(scene.rig))]
    depths = [d.astype(float) for d in scene.render(0).depth]
    X = scene.trajectories.frame(0)[1]
    results = []
    for noise_z2 in (0.0, 0.004):
        model = SceneModel(scene.rig, observation=ObservationModel(loss="robust",
                                                                   noise_z2=noise_z2),
                           backgrounds=backgrounds)
        results.append((model, model.observe(depths)))
    (plain, plain_obs), (noisy, noisy_obs) = results
    assert np.all(noisy_obs.weight <= plain_obs.weight)
    assert np.any(noisy_obs.weight < 0.5 * plain_obs.weight)
    frame = replace(plain_obs, weight=noisy_obs.weight)  # the same pixels, noisier
    infos, own = [], []
    for model, obs in ((plain, plain_obs), (noisy, frame)):
        r = model.renderer(obs, shared=False)
        r.set_people(X)
        infos.append(renderer_view_information(model, r, X))
        own.append(camera_normal_equations(r)[0])
    for a, b in zip(*infos):
        assert np.array_equal(a, b)
    n_eff = camera_view_pixels(0.037, "robust", scene.rig.cameras)
    covs = [view_covariance(*info, n_eff) for info in infos]
    assert np.array_equal(*covs)
    traces = [np.einsum("cii->c", H).reshape(-1) for H in own]
    seen = traces[0] > 0
    assert np.all(traces[1][seen] < 0.9 * traces[0][seen])
