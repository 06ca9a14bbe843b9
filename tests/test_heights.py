"""The heights the generative engines report (issue 19): the stature measured from the
top of the foreground over each person (``report_statures``), not the fitted height
of the model's shape, which the cylinder's mismatch with a real body biases low
(``benchmarks/bench_height_error.py`` runs every engine over bands and seeds)."""
import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment
from scipy.spatial.distance import cdist

from bayestrack.inference import FrameEstimate, report_statures
from bayestrack.inference.map_engine import MapEngine
from bayestrack.models import ObservationModel, SceneModel
from bayestrack.sim import SimulationConfig, build_scene


def _scene(seed, band, people=3):
    """A realistic (articulated people, furniture, noise) one-frame scene of statures
    uniform in ``band``, its model and its frame."""
    cfg = SimulationConfig(people=people, frames=1, size=(188, 120), rgb=False,
                           heights=band)
    scene = build_scene(cfg, rng=seed)
    model = SceneModel(scene.rig, backgrounds=[scene.background_measurement(i)
                                               for i in range(len(scene.rig))])
    obs = model.observe([d.astype(float) for d in scene.render(0).depth])
    return scene, model, obs


def _matched(gt, est):
    d = cdist(gt[["x", "y"]].to_numpy(), est.positions)
    r, c = linear_sum_assignment(d)
    ok = d[r, c] < 0.3
    return r[ok], c[ok]


@pytest.mark.parametrize("band", [(1.1, 1.4), (1.6, 1.9)], ids=["children", "adults"])
def test_map_reports_statures_within_2_cm(band):
    """Measured (seeds 1-3, 3 people, one frame each): the reported height's median
    error is 0.7 cm for children and 0.5 cm for adults (the issue's target: 5 cm),
    the fitted shape height's 20 cm for children (biased 20 cm low) and 7.6 cm for
    adults; with the reported sd (0.02 m) the errors' RMS is 0.3-0.4 sd, with the
    fitted height's Laplace sd, widened for the shape bias, 4.8 sd for children and
    2.8 for adults (negative control)."""
    found = total = 0
    err, fitted, z, z_fitted = [], [], [], []
    for seed in (1, 2, 3):
        scene, model, obs = _scene(seed, band)
        gt = scene.ground_truth()
        est = MapEngine(model).fit(obs, None)
        r, c = _matched(gt, est)
        found, total = found + len(r), total + len(gt)
        truth = gt["height"].to_numpy()[r]
        err += list(est.heights[c] - truth)
        z += list((est.heights[c] - truth) / est.height_sd[c])
        fitted += list(est.model_heights[c] - truth)
        # the fit's own sd: the Laplace one, from the model that reports the fit
        plain = SceneModel(model.rig, observation=ObservationModel(stature_sd=None),
                           backgrounds=model.backgrounds)
        raw = MapEngine(plain).estimate(-1, obs, est.state)
        assert np.array_equal(raw.heights, est.model_heights)
        z_fitted += list((raw.heights[c] - truth) / raw.height_sd[c])
    assert found / total >= 0.95
    assert np.median(np.abs(err)) <= 0.02
    assert 0.15 <= np.sqrt(np.mean(np.square(z))) <= 2.0
    if band[1] < 1.5:
        # the fitted height: 20 cm low for children, its sd far too narrow
        assert np.mean(fitted) < -0.1 and np.median(np.abs(fitted)) > 0.1
        assert np.sqrt(np.mean(np.square(z_fitted))) > 3.0


def test_report_statures_keeps_the_fit_in_the_state():
    """The fitted heights stay the estimate's state (a warm start goes on from the
    fit); without ``stature_sd`` (or without heights) nothing changes."""
    scene, model, obs = _scene(1, (1.1, 1.4), people=2)
    gt = scene.ground_truth()
    X = gt[["x", "y", "height"]].to_numpy(float)
    fit = X[:, 2] - 0.2

    def estimate():
        return FrameEstimate(0, X[:, :2], [0, 1], np.tile(np.eye(2), (2, 1, 1)), [1, 1],
                             heights=fit.copy(), height_sd=[0.01, 0.01])

    est = report_statures(estimate(), model, obs)
    assert np.array_equal(est.state[:, 2], fit) and np.array_equal(est.model_heights, fit)
    assert np.all(np.abs(est.heights - X[:, 2]) < 0.03)
    assert np.all(est.height_sd == model.observation_model.stature_sd)
    assert [r["height"] for r in est.track_rows()] == list(est.heights)
    # a person where nothing is seen gets the prior's mode and sd
    nowhere = FrameEstimate(0, [[50.0, 50.0]], [0], np.eye(2)[None], [1], heights=[1.5])
    nowhere = report_statures(nowhere, model, obs)
    hp = model.prior.height
    assert nowhere.heights[0] == hp.mode and nowhere.height_sd[0] == pytest.approx(hp.sd)
    assert 0.1 < hp.sd < 0.3
    plain = SceneModel(model.rig, observation=ObservationModel(stature_sd=None),
                       backgrounds=model.backgrounds)
    kept = report_statures(estimate(), plain, obs)
    assert np.array_equal(kept.heights, fit) and kept.model_heights is None
    no_heights = FrameEstimate(0, X[:, :2], [0, 1], np.tile(np.eye(2), (2, 1, 1)), [1, 1])
    assert report_statures(no_heights, model, obs).heights is None
    with pytest.raises(ValueError):
        ObservationModel(stature_sd=0.0)


def test_selecting_people_keeps_every_per_person_field_aligned():
    """A moving rig reports the people in view (``FrameEstimate.select``): every
    per-person field, the fitted heights included, is subset alike, so a person's
    row keeps its own height (the world-frame map run failed on it once)."""
    n = 4
    est = FrameEstimate(3, np.arange(2 * n, dtype=float).reshape(n, 2), np.arange(10, 10 + n),
                        np.stack([np.eye(2) * (k + 1) for k in range(n)]),
                        np.linspace(0.2, 0.8, n), heights=1.5 + 0.1 * np.arange(n),
                        height_sd=0.01 * np.arange(1, n + 1),
                        model_heights=1.4 + 0.1 * np.arange(n))
    for keep in (np.array([True, False, True, False]), np.array([3, 1])):
        sub = est.select(keep)
        idx = np.arange(n)[keep]
        assert sub.n == len(idx) and sub.frame == 3
        assert np.array_equal(sub.ids, 10 + idx)
        assert np.array_equal(sub.positions, est.positions[idx])
        assert np.array_equal(sub.covariances[:, 0, 0], idx + 1.0)
        assert np.allclose(sub.heights - sub.model_heights, 0.1)
        assert np.array_equal(sub.height_sd, est.height_sd[idx])
        assert np.array_equal(sub.state[:, 2], est.model_heights[idx])
    bare = FrameEstimate(0, np.zeros((2, 2)), [0, 1], np.zeros((2, 2, 2)), [1.0, 1.0])
    assert bare.select(np.array([False, True])).heights is None


def _sorted_point_heights(pack, raw, foreground, xy, radius=0.25, rank=3, max_height=2.3):
    """point_heights as first written: every foreground point back-projected in numpy,
    and per ground point a sort of the z within reach."""
    pts = [cam.center + raw[a:b][foreground[a:b]][:, None] * pack.rays[a:b][foreground[a:b]]
           for cam, a, b in zip(pack.cameras, pack.offsets[:-1], pack.offsets[1:])]
    P = np.concatenate(pts)
    P = P[(P[:, 2] > 0.0) & (P[:, 2] <= max_height)]
    out = np.full(len(xy), np.nan)
    for k, (x, y) in enumerate(xy):
        z = np.sort(P[(P[:, 0] - x) ** 2 + (P[:, 1] - y) ** 2 <= radius ** 2, 2])
        if len(z):
            out[k] = z[max(len(z) - rank, 0)]
    return out


@pytest.mark.parametrize("seed", [0, 1])
def test_point_heights_are_the_sorted_ranks(seed):
    """The one-pass kernel's heights are exactly those of sorting the points near each
    ground point, for every rank (fewer points than the rank included: a point far
    from everyone, and one at the edge of a sparse patch); a rank off by one is not
    (negative control)."""
    from bayestrack.models.occupancy import point_heights

    scene, model, obs = _scene(10 + seed, (1.5, 1.9))
    gt = scene.ground_truth()
    xy = np.vstack([gt[["x", "y"]].to_numpy(), [[0.05, 0.05]],
                    gt[["x", "y"]].to_numpy()[:1] + 0.3])
    pack = model.pack
    for rank in (1, 3, 7):
        got = point_heights(pack, obs.raw, obs.foreground, xy, rank=rank)
        want = _sorted_point_heights(pack, obs.raw, obs.foreground, xy, rank=rank)
        assert np.array_equal(got, want, equal_nan=True), rank
    assert np.isfinite(got[:len(gt)]).all()
    off = point_heights(pack, obs.raw, obs.foreground, xy[:len(gt)], rank=4)
    assert not np.array_equal(off, _sorted_point_heights(pack, obs.raw, obs.foreground,
                                                         xy[:len(gt)], rank=3))


def _top_view(x: float, height: float = 1.74, seed: int = 0):
    """One camera 3 m up looking straight down (as oak-topview's), a person of the
    model's shape at ground point (x, 0.2) with the given height, noisy depth; its
    model and frame."""
    from bayestrack.geometry import Area, Camera, Rig, look_at
    from bayestrack.models import PersonShape
    from bayestrack.render import render_depth

    K = np.array([[250.0, 0, 187.5], [0, 250.0, 119.5], [0, 0, 1]])
    R, t = look_at([0.0, 0.0, 3.0], [0.0, 0.0, 0.0])
    rig = Rig((Camera("top", 376, 240, K, R, t),), Area(-2.5, 2.5, -1.6, 1.6), 10.0)
    model = SceneModel(rig)
    rng = np.random.default_rng(seed)
    person = np.array([[x, 0.2, height]])
    depth = render_depth(rig, PersonShape().for_heights(person[:, 2]), person[:, :2])[0]
    ground = rig.cameras[0].ground_depth()
    depth = np.where(depth > 0, depth, ground) + rng.normal(0, 0.01, ground.shape)
    return model, model.observe([depth]), person


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_crown_outside_the_image_is_a_lower_bound(seed):
    """A person walking out of a top view: at 1.6 m from the camera's foot the image
    border cuts the body about 1.1 m up, so the measured top (the highest foreground
    over the person) is 0.6 m below the crown; read as the stature with its 2 cm sd,
    that was a 1.1 m person (30 sd off) and map's height started there.  No camera
    sees the space above that top, so the reported height is the prior above it,
    with the prior's spread: the truth within 2 sd.  Control: the same person
    wholly in view keeps the measured top and its 2 cm sd."""
    from bayestrack.models.occupancy import free_above, point_heights

    model, obs, person = _top_view(1.6, seed=seed)
    xy = person[:, :2]
    top = point_heights(model.pack, obs.raw, obs.foreground, xy)
    assert top[0] < person[0, 2] - 0.5  # the scene does cut the person
    assert np.isinf(free_above(model.pack, obs.raw, xy, top))[0]
    h, sd = model.statures(obs, xy)
    assert sd[0] > 0.05 and abs(h[0] - person[0, 2]) < 2 * sd[0], (h, sd)
    assert h[0] > top[0] + 0.4
    model, obs, person = _top_view(0.3, seed=seed)
    xy = person[:, :2]
    top = point_heights(model.pack, obs.raw, obs.foreground, xy)
    h, sd = model.statures(obs, xy)
    assert free_above(model.pack, obs.raw, xy, top)[0] == 0.03
    assert h[0] == top[0] and sd[0] == model.observation_model.stature_sd
    assert abs(h[0] - person[0, 2]) < 0.03


def test_map_height_of_a_person_cut_by_the_border():
    """map's reported height of a person the border cuts is within 2 sd of the truth,
    for a tall and a short person (before: 1.14 m with an sd of 2 cm for both)."""
    for height in (1.85, 1.3):
        model, obs, person = _top_view(1.6, height=height)
        est = MapEngine(model).fit(obs, 1)
        assert np.hypot(*(est.positions[0] - person[0, :2])) < 0.1
        assert abs(est.heights[0] - height) < 2 * est.height_sd[0], (est.heights, est.height_sd)


def test_prior_above_a_bound_matches_its_draws():
    """``HeightPrior.above``'s mean and sd against draws of the prior kept above each
    bound (200,000 draws: the mean's sampling error is below 1 mm)."""
    from bayestrack.models.priors import HeightPrior

    prior = HeightPrior()
    draws = prior.sample(np.random.default_rng(3), 200_000)
    bounds = np.array([0.9, 1.2, 1.6, 1.8, 2.0])
    mean, sd = prior.above(bounds)
    for b, m, s in zip(bounds, mean, sd):
        kept = draws[draws >= b]
        assert abs(kept.mean() - m) < 0.003 and abs(kept.std() - s) < 0.003, (b, m, s)
    assert np.all(np.diff(mean) > 0) and mean[0] == pytest.approx(draws.mean(), abs=0.003)
