"""Batch MAP over a sequence (the ``batch`` method)."""
import numpy as np
import pandas as pd
import pytest

from bayestrack.eval import evaluate_tracks
from bayestrack.inference.batch import BatchEngine
from bayestrack.methods import get_method
from bayestrack.models import SceneModel, ScenePrior
from bayestrack.sim import SimulationConfig, build_scene, simulate
from conftest import assert_in_the_issues_bands, command_line_coverage


def sim_scene(seed, people, frames, prior=ScenePrior(), **kw):
    cfg = SimulationConfig(people=people, frames=frames, size=(188, 120), rgb=False, **kw)
    scene = build_scene(cfg, rng=seed)
    model = SceneModel(scene.rig, prior=prior,
                       backgrounds=[scene.background_measurement(i) for i in range(len(scene.rig))])
    obs = [model.observe([d.astype(float) for d in scene.render(t).depth])
           for t in range(frames)]
    return scene, model, obs


def mot(scene, result):
    rows = [{"frame": t, **r} for t, e in enumerate(result.estimates) for r in e.track_rows()]
    return evaluate_tracks(scene.ground_truth(), pd.DataFrame(rows),
                           frames=range(len(result.estimates)))


@pytest.mark.parametrize("seed,people", [(1, 4), (2, 8), (3, 6)])
def test_batch_known_count(seed, people):
    """Issue 13's target on realistic simulations: MOTA >= 0.97, MOTP <= 4 cm."""
    scene, model, obs = sim_scene(seed, people, 12)
    result = BatchEngine(model).fit(obs, people)
    m = mot(scene, result)
    assert m["mota"] >= 0.97
    assert m["motp"] <= 0.04
    assert m["num_switches"] == 0
    assert {"temporal", "likelihood", "box", "distance"} <= set(result.terms)
    assert all(e.n == people for e in result.estimates)


def test_batch_under_model_mismatch():
    scene, model, obs = sim_scene(4, 6, 10, mismatch=True)
    assert mot(scene, BatchEngine(model).fit(obs, 6))["mota"] >= 0.95


def roughness(estimates, order=1, columns=slice(0, 2)):
    """Summed squared ``order``-th differences of each track's positions (tracks
    spanning every frame); ``columns`` of the state (default x, y)."""
    tracks = {}
    for e in estimates:
        for i, p in zip(e.ids, e.state[:, columns]):
            tracks.setdefault(int(i), []).append(p)
    return float(sum(np.sum(np.diff(np.array(P), n=order, axis=0) ** 2)
                     for P in tracks.values()))


@pytest.mark.parametrize("order", [1, 2])
def test_joint_solution_cost_and_temporal_term(order):
    """The joint solution is no worse than the per-frame initialisation under the
    sequence objective: each frame's negative log-posterior weighed by its
    shape-bias weight, plus ``gamma / (2 sigma^2)`` times the tracks' summed squared
    differences (velocities, or accelerations with ``order`` 2); the reported cost and
    temporal term are those."""
    from bayestrack.inference.batch import BatchConfig

    scene, model, obs = sim_scene(5, 3, 6)
    engine = BatchEngine(model, BatchConfig(order=order, acceleration=1.0))
    init = engine.initialise(list(enumerate(obs)), 3)
    weights = engine.data_weights(obs, init)
    assert np.all((weights > 0) & (weights < 1e-3))  # the image is worth a few pixels
    result = engine.fit(obs, 3)

    # the body the engine fitted (MapEngine.fit_girth) draws everyone
    fitted = SceneModel(scene.rig, shape=engine.map_engine.shape, prior=model.prior,
                        backgrounds=model.backgrounds)
    assert engine.map_engine.girth in engine.config.map.girths

    def objective(estimates):
        # each person's state: position and height (issue 19)
        return (sum(w * (fitted.cost(e.state, o) + model.prior_energy(e.state))
                    for w, e, o in zip(weights, estimates, obs))
                + engine.temporal_weight * roughness(estimates, order)
                + engine.stature_weight * roughness(estimates, 1, 2))

    assert objective(result.estimates) < objective(init)
    assert result.cost == pytest.approx(objective(result.estimates), rel=1e-9)
    assert result.terms["temporal"] == pytest.approx(engine.temporal_weight
                                                     * roughness(result.estimates, order))
    assert result.terms["stature"] == pytest.approx(engine.stature_weight
                                                    * roughness(result.estimates, 1, 2))
    assert engine.stature_weight == pytest.approx(0.5 / 0.01 ** 2)
    assert engine.step_sd == pytest.approx(1.0 / model.rig.fps ** order)


def test_batch_varying_count_and_registry(tmp_path):
    rec_path = simulate(tmp_path / "rec", SimulationConfig(people=3, frames=5, size=(188, 120),
                                                           rgb=False), rng=12)
    from bayestrack.io import load_recording

    rec = load_recording(rec_path)
    out = list(get_method("batch").track(rec, rec.frames))  # count unknown
    assert [f for f, _ in out] == rec.frames
    gt = rec.ground_truth()
    rows = pd.DataFrame([{"frame": f, **r} for f, rs in out for r in rs])
    assert evaluate_tracks(gt, rows)["mota"] >= 0.85
    assert {"id", "x", "y", "sxx", "sxy", "syy", "score"} <= set(rows.columns)


def test_strong_temporal_prior_moves_tracks():
    """With a temporal weight strong enough to matter, per-track descent lowers the
    sequence objective and the tracks' roughness; the joint dogleg, whose all-or-
    nothing steps fail on quantised depth, does less on most scenes (the reason it
    is not the default; seeds 5-8 of walkers already walking on the first frame:
    per-track lower on 6, 7 and 8, the joint 0.2 % lower on 5)."""
    from bayestrack.inference.batch import BatchConfig

    joint_worse = 0
    for seed in (5, 6, 7, 8):
        # the paper's form: gamma from the prior, the likelihood as it is
        scene, model, obs = sim_scene(seed, 3, 6, prior=ScenePrior(gamma=2e4))
        paper = BatchConfig(solver="person", order=1, speed=None, shape_bias=False)
        engine = BatchEngine(model, paper)
        init = engine.initialise(list(enumerate(obs)), 3)
        result = engine.fit(obs, 3)
        joint = BatchEngine(model, BatchConfig(solver="dogleg", order=1, speed=None,
                                               shape_bias=False)).fit(obs, 3)

        def temporal(estimates):
            return engine.temporal_weight * roughness(estimates)

        def objective(estimates):
            return sum(model.cost(e.state, o) + model.prior_energy(e.state)
                       for e, o in zip(estimates, obs)) + temporal(estimates)

        gain = objective(init) - objective(result.estimates)
        assert gain > 1e-3 * temporal(init)
        assert temporal(result.estimates) < temporal(init)
        assert mot(scene, result)["mota"] >= 0.95
        joint_worse += objective(joint.estimates) >= objective(result.estimates)
    assert joint_worse >= 3


def test_batch_estimates_heights_of_children():
    """Issue 19: batch MAP carries each person's height (x, y, h rows); children are
    all found and their heights estimated to a few centimetres."""
    from bayestrack.sim import BodyVariation

    bodies = BodyVariation(mismatch=True, mismatch_height=(0.88, 1.18),
                           mismatch_head=(0.105, 0.115), mismatch_radius=(0.18, 0.22),
                           mismatch_min_offset=(0.0, 0.0))
    scene, model, obs = sim_scene(3, 3, 4, bodies=bodies)
    result = BatchEngine(model).fit(obs, None)
    from bayestrack.eval.heights import height_metrics

    for t, est in enumerate(result.estimates):  # frames given as observations: number them
        est.frame = t
    tracks = result.tracks()
    assert {"height", "sh"} <= set(tracks.columns)
    m = height_metrics(scene.ground_truth(), tracks, range(4))
    assert m["recall_height_lt_1.3"] >= 0.95 or m["num_height_lt_1.3"] == 0
    assert min(m[k] for k in m if k.startswith("recall") and m[f"num_{k[7:]}"]) >= 0.95
    assert m["height_error_median"] <= 0.05


@pytest.mark.parametrize("seed", [5, 6])
def test_stature_term_ties_each_tracks_heights(seed):
    """A person's stature barely changes: with a stiff stature term every track's
    height is one over the sequence, close to the mean of map's per-frame heights;
    without it (negative control) the heights vary as map's do."""
    from bayestrack.inference.batch import BatchConfig
    from bayestrack.inference.map_engine import MapEngine

    scene, model, obs = sim_scene(seed, 3, 6)
    per_frame = list(MapEngine(model).track(obs, 3))
    stiff = BatchEngine(model, BatchConfig(stature_sd=1e-4)).fit(obs, 3, initial=per_frame)
    free = BatchEngine(model, BatchConfig(stature_sd=None)).fit(obs, 3, initial=per_frame)
    assert "stature" not in free.terms
    spread_map = roughness(per_frame, 1, 2)
    assert roughness(free.estimates, 1, 2) > 0.1 * spread_map > 0
    assert roughness(stiff.estimates, 1, 2) < 1e-3 * spread_map
    h_map = np.array([e.state[np.argsort(e.ids), 2] for e in per_frame])
    h_stiff = np.array([e.state[np.argsort(e.ids), 2] for e in stiff.estimates])
    assert np.all(np.abs(h_stiff.mean(0) - h_map.mean(0)) < 0.03)


@pytest.mark.parametrize("seed", [1, 3])
def test_temporal_tether_pulls_as_its_weight_says(seed):
    """The temporal prior reaches the solver: a person's temporal terms (a tether
    ``W |x - C|^2`` to the neighbouring frames' mean ``C``) move the MAP toward ``C``
    by the Laplace prediction ``(H + 2W)^-1 2W (C - x)``, ``H`` the data's curvature
    (the inverse of the MAP covariance); without the tether nothing moves.  Measured
    (seeds 1-3, ideal): within 4 mm of the prediction for a 3 cm pull.  The weight
    that matters is that of the data: ``H`` is ~1e8 per m^2 here (sd ~0.1 mm), the
    paper's ``gamma = 0.01`` gives 2 per m^2, which is why batch MAP weighs each
    frame's data by its shape-bias weight (see the module docstring of
    ``bayestrack.inference.batch``)."""
    from bayestrack.inference.dogleg import DoglegConfig
    from bayestrack.inference.map_engine import FrameProblem, MapConfig, MapEngine

    scene, model, obs = sim_scene(seed, 1, 1, ideal=True)
    # the data's own curvature: the Laplace covariance, not the reported one widened
    # for shape bias
    est = MapEngine(model, MapConfig(effective_pixels=None)).fit(obs[0], 1)
    H = np.linalg.inv(est.covariances[0])
    W = np.array([0.25 * np.trace(H)])  # 2W: the mean curvature of the data
    pull = np.array([0.03, 0.0])
    C = est.positions + pull

    def moved(weight):
        problem = FrameProblem(model, model.renderer(obs[0]), heights=True)
        res = problem.descend(est.state.ravel(), 0.1, DoglegConfig(), 30, xtol=1e-4,
                              tether=(weight, C))
        return res.x.reshape(-1, 3)[0, :2] - est.positions[0]

    predicted = np.linalg.solve(H + 2 * W[0] * np.eye(2), 2 * W[0] * pull)
    assert np.linalg.norm(moved(W) - predicted) < 0.2 * np.linalg.norm(pull)
    assert moved(W) @ pull > 0.3 * pull @ pull
    assert np.linalg.norm(moved(np.zeros(1))) < 1e-3  # negative control: no tether


def test_batch_covariance_is_a_share_of_maps_at_its_estimates():
    """Batch reports map's covariance at its own estimates times
    ``BatchConfig.variance_share``, whatever the temporal prior: a person's error is
    mostly shape bias that persists over the track's frames, so the frames do not add
    up to a narrower ellipse as independent ones would (see the module notes).  The
    positions do depend on the prior (negative control: a stiff prior moves them)."""
    from bayestrack.inference.batch import BatchConfig
    from bayestrack.inference.map_engine import MapEngine

    scene, model, obs = sim_scene(2, 3, 5)
    per_frame = list(MapEngine(model).track(obs, 3))
    engine = MapEngine(model)
    engine.set_girth(per_frame[0].girths[0])  # the body map fitted

    def map_covariances(result):  # map's own at batch's positions
        return [engine.estimate(-1, o, e.state).covariances for o, e in zip(obs, result)]

    share = BatchConfig().variance_share
    assert 0 < share < 1
    runs = [BatchEngine(model, BatchConfig(acceleration=a)).fit(obs, 3, initial=per_frame)
            for a in (1e4, BatchConfig().acceleration)]
    for run in runs:
        for e, c in zip(run.estimates, map_covariances(run.estimates)):
            assert np.allclose(e.covariances, share * c, rtol=1e-3)
    moved = max(np.abs(a.positions - b.positions).max()
                for a, b in zip(*(r.estimates for r in runs)))
    assert moved > 1e-3


@pytest.mark.slow  # 8 realistic recordings of 20 frames at 376 x 240: ~4 min
def test_reported_ellipses_cover_realistic_errors(tmp_path):
    """Issue 13: batch's reported covariance covers the truth as the issue asks, read
    as a t (:func:`~bayestrack.models.tempering.credible_radius2`), through the
    command line's path (the recording written and read, the noise fitted, the
    simulator's defaults) on seeds 8-15, which
    :data:`~bayestrack.models.tempering.SMOOTHED_VARIANCE_SHARE` was not calibrated on
    (0-7).  Measured (50 % / 90 %, 800 matches): 0.51 / 0.86.  Negative control on the
    same tracks: half the share, 0.35 / 0.72 (the share the views counted at the
    pixels' own noise needed, 0.5, before :mod:`~bayestrack.models.tempering`'s
    "Reference noise", holds 0.43 / 0.81; map's covariance at batch's estimates, a share
    of 1, 0.60 / 0.93); the untempered one is map's test's
    (``test_tempering.py::test_map_ellipses_cover_realistic_errors``)."""
    reported, half = command_line_coverage("batch", tmp_path, range(8, 16),
                                           (1.0, 0.5)).values()
    print(reported, half)
    assert_in_the_issues_bands(reported, 700)
    assert half["ellipse_coverage_50"] < 0.4 and half["ellipse_coverage_90"] < 0.8, half


# -- batch against per-frame MAP on realistic simulations (issue 14.5) ------------------
REALISTIC_SEEDS = (0, 1, 2, 3)
_REALISTIC = {}


def _realistic(seed):
    """MOTP and identity switches of map and of batch started from map's estimates,
    on a realistic simulation (articulated walkers, furniture, sensor noise; 4 people,
    20 frames), computed once per seed."""
    from bayestrack.inference.map_engine import MapEngine

    if seed not in _REALISTIC:
        scene, model, obs = sim_scene(seed, 4, 20)
        per_frame = list(MapEngine(model).track(obs, 4))
        batch = BatchEngine(model).fit(obs, 4, initial=per_frame)
        _REALISTIC[seed] = [mot(scene, r) for r in (SimpleResult(per_frame), batch)]
    return _REALISTIC[seed]


class SimpleResult:
    """Per-frame estimates where :func:`mot` wants a result."""

    def __init__(self, estimates):
        self.estimates = estimates


@pytest.mark.slow  # four realistic sequences of 20 frames: ~40 s
def test_batch_beats_per_frame_map_on_realistic_simulations():
    """Issue 14.5: on noisy realistic simulations the batch MAP (the default: an
    acceleration prior of 2 m/s^2 at 10 fps, each frame's data weighed by its
    shape-bias weight) is more accurate than per-frame MAP, pooled over seeds by at
    least 15 %, on no seed more than 2 % worse, and with no more identity switches.
    Measured (seeds 0-3, 4 people, 20 frames): MOTP 0.0199 -> 0.0149 m pooled
    (0.75), per seed 0.88, 0.60, 0.71, 0.89.  Held out (seeds 4-15 with 5 people, not
    used to choose the acceleration prior; ``benchmarks/bench_batch.py --accuracy``):
    0.80 pooled, 0.47-0.96 per seed, no identity switch on either side."""
    target = 0.85
    results = [_realistic(seed) for seed in REALISTIC_SEEDS]
    motp = np.array([[m["motp"] for m in r] for r in results])
    for per_frame, batch in results:
        assert batch["num_switches"] <= per_frame["num_switches"]
        assert batch["mota"] >= per_frame["mota"]
    # measured 0.99 of map's at worst: a margin for changes in map's own estimates
    assert np.all(motp[:, 1] <= 1.02 * motp[:, 0]), motp
    assert motp[:, 1].sum() <= target * motp[:, 0].sum(), motp


def test_default_joint_dogleg_converges():
    """Issue 14.5: the default joint solver (one dogleg over the whole sequence) stops
    on its tolerance (a step or a relative cost decrease below it), not on its
    iteration cap."""
    scene, model, obs = sim_scene(5, 3, 6)
    engine = BatchEngine(model)
    result = engine.fit(obs, 3)
    assert all(e.converged for e in result.estimates)
    assert result.estimates[0].iterations < engine.config.dogleg.max_iterations


@pytest.mark.parametrize("seed", [5, 7])
def test_person_solver_converges_to_a_fixed_point(seed):
    """Issue 14: the joint solver converges.  Every sweep of block coordinate descent
    lowers the sequence objective, and given enough sweeps it stops at a fixed point:
    a further sweep moves nobody by ``xtol``, so the cost no longer changes."""
    from bayestrack.inference.batch import BatchConfig

    scene, model, obs = sim_scene(seed, 3, 6)
    costs = [BatchEngine(model, BatchConfig(solver="person", sweeps=k)).fit(obs, 3).cost
             for k in (0, 1, 2, 12)]
    assert all(b <= a + 1e-9 * abs(a) for a, b in zip(costs, costs[1:])), costs
    assert costs[-1] < costs[0]
    more = BatchEngine(model, BatchConfig(solver="person", sweeps=13)).fit(obs, 3).cost
    assert more == pytest.approx(costs[-1], rel=1e-12, abs=1e-9)
