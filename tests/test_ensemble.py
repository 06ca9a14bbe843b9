"""emcee at a fixed count: against a linear-Gaussian closed form, label alignment,
credible ellipses and seeding."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from bayestrack.geometry import Area, Rig
from bayestrack.inference.ensemble import (MOVES, EnsembleConfig, align_samples,
                                           credible_ellipse, initial_walkers, sample_ensemble,
                                           sample_positions)
from bayestrack.models import ObservationModel, PersonShape, SceneModel, ScenePrior
from bayestrack.render import render_depth

from conftest import assert_in_the_issues_bands, command_line_coverage, make_camera


def linear_gaussian(seed):
    """Two people, x ~ N(m0, S0) a priori, y = A x + e with e ~ N(0, R): the
    posterior is Gaussian with precision S0^-1 + A^T R^-1 A."""
    rng = np.random.default_rng(seed)
    m0 = np.array([1.0, 1.0, 3.0, 2.0])
    S0 = np.diag([0.3, 0.3, 0.3, 0.3]) ** 2
    A = np.eye(4) + 0.4 * rng.standard_normal((4, 4))
    R = np.eye(4) * 0.2 ** 2
    y = A @ (m0 + rng.normal(0, 0.3, 4)) + rng.normal(0, 0.2, 4)
    P = np.linalg.inv(S0) + A.T @ np.linalg.inv(R) @ A
    cov = np.linalg.inv(P)
    mean = cov @ (np.linalg.inv(S0) @ m0 + A.T @ np.linalg.inv(R) @ y)

    def log_prob(X):
        x = X.ravel()
        return float(-0.5 * (x - m0) @ np.linalg.solve(S0, x - m0)
                     - 0.5 * (y - A @ x) @ np.linalg.solve(R, y - A @ x))
    return log_prob, mean, cov


@pytest.mark.parametrize("seed, move", [(0, m) for m in MOVES] + [(1, "stretch"), (2, "de")])
def test_linear_gaussian_closed_form(seed, move):
    """Every move, stopped by the autocorrelation rule, against the closed form: the
    mean within 4 Monte-Carlo errors of the reported effective sample size."""
    log_prob, mean, cov = linear_gaussian(seed)
    cfg = EnsembleConfig(n_walkers=24, burn_in=50, n_steps=4000, min_ess=400, move=move)
    res = sample_ensemble(log_prob, mean.reshape(2, 2) + 0.1, cfg, rng=seed)
    assert res.converged and res.min_ess >= 400
    flat = res.samples.reshape(len(res.samples), 4)
    sd = np.sqrt(np.diag(cov))
    ess = res.ess.ravel()
    assert np.all(np.abs(flat.mean(axis=0) - mean) < 4 * sd / np.sqrt(ess))
    assert np.allclose(np.cov(flat.T), cov, atol=0.25 * sd[:, None] * sd[None, :])
    assert res.mean.shape == (2, 2) and res.cov.shape == (2, 2, 2)
    assert np.allclose(res.cov[1], np.cov(flat[:, 2:].T))
    assert 0.1 < res.acceptance < 0.9


def test_stopping_rule_negative_control():
    """A run cut at a fixed short length has far fewer independent samples than the
    target (so the rule, not luck, gives the ESS above)."""
    log_prob, mean, _ = linear_gaussian(0)
    res = sample_ensemble(log_prob, mean.reshape(2, 2) + 0.1,
                          EnsembleConfig(n_walkers=24, burn_in=10, n_steps=30), rng=0)
    assert not res.converged and res.steps == 40
    assert np.all(res.ess < 400)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_autocorrelation_time_of_short_ensemble_chains(seed):
    """16 walkers of an AR(1) chain of known tau (10) over 150 steps, as the stopping
    rule sees them: the estimate about the ensemble's mean is within 15 % of tau
    (median of 30 ensembles).  Negative control: emcee's estimator, each walker about
    its own mean, is more than 25 % short (the bias that made the reported ESS of a
    blocked frame 1.6 times the true one)."""
    import emcee
    from scipy.signal import lfilter

    from bayestrack.inference.ensemble import _autocorr

    rng = np.random.default_rng(seed)
    rho, steps, walkers, reps = 9.0 / 11.0, 150, 16, 30  # tau = (1 + rho) / (1 - rho)
    noise = rng.standard_normal((steps + 100, walkers * reps))
    # the first 100 steps (10 tau) dropped: the start forgotten
    x = lfilter([1.0], [1.0, -rho], noise, axis=0)[100:].reshape(steps, reps, walkers, 1)
    ours = [_autocorr(x[:, r])[0] for r in range(reps)]
    emcee_tau = [emcee.autocorr.integrated_time(x[:, r], tol=0, quiet=True)[0]
                 for r in range(reps)]
    assert abs(np.median(ours) / 10.0 - 1) < 0.15, np.median(ours)
    assert np.median(emcee_tau) < 7.5, np.median(emcee_tau)


def test_laplace_ball_has_the_covariance():
    rng = np.random.default_rng(0)
    C = np.array([[4.0, 1.0, 0.0, 0.0], [1.0, 1.0, 0.0, 0.0],
                  [0.0, 0.0, 0.25, 0.0], [0.0, 0.0, 0.0, 9.0]]) * 1e-4
    X = np.array([[1.0, 2.0], [3.0, 1.0]])
    W = initial_walkers(X, 20000, rng, C, scale=0.5)
    assert W.shape == (20000, 2, 2)
    np.testing.assert_allclose(np.cov(W.reshape(-1, 4).T), 0.25 * C, atol=0.25 * 0.05 * 9e-4)
    np.testing.assert_allclose(W.mean(axis=0), X, atol=1e-3)


def test_same_seed_same_chain():
    log_prob, mean, _ = linear_gaussian(0)
    cfg = EnsembleConfig(burn_in=10, n_steps=50)
    a = sample_ensemble(log_prob, mean.reshape(2, 2), cfg, rng=7)
    b = sample_ensemble(log_prob, mean.reshape(2, 2), cfg, rng=7)
    c = sample_ensemble(log_prob, mean.reshape(2, 2), cfg, rng=8)
    assert np.array_equal(a.samples, b.samples)
    assert not np.array_equal(a.samples, c.samples)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_alignment_undoes_label_switching(seed):
    rng = np.random.default_rng(seed)
    ref = np.array([[0.0, 0.0], [1.0, 0.2], [0.3, 1.5]])
    samples = ref + rng.normal(0, 0.1, (200, 3, 2))
    switched = np.stack([s[rng.permutation(3)] for s in samples])
    assert np.array_equal(align_samples(switched, ref), samples)


@pytest.mark.parametrize("level", [0.5, 0.9])
def test_credible_ellipse(level):
    """The drawn ellipse holds ``level`` of a Student t of the default degrees of
    freedom and the given covariance (drawn by scipy), and with ``dof=inf`` of a
    Gaussian, whose quantile is chi-square's; each fails the other's draws at 50 %."""
    from scipy.stats import multivariate_t

    from bayestrack.models.tempering import POSITION_DOF

    mean, cov = np.array([1.0, 2.0]), np.array([[0.04, 0.015], [0.015, 0.02]])
    rng = np.random.default_rng(0)
    draws = {np.inf: rng.multivariate_normal(mean, cov, 20000) - mean,
             POSITION_DOF: multivariate_t(np.zeros(2), cov * (POSITION_DOF - 2) / POSITION_DOF,
                                          df=POSITION_DOF, seed=rng).rvs(20000)}
    radius2 = {}
    for dof, x in draws.items():
        d = credible_ellipse(mean, cov, level, 50, dof=dof) - mean
        m2 = np.einsum("ij,jk,ik->i", d, np.linalg.inv(cov), d)
        assert np.allclose(m2, m2[0])
        radius2[dof] = m2[0]
        inside = np.einsum("ij,jk,ik->i", x, np.linalg.inv(cov), x) <= m2[0]
        assert abs(inside.mean() - level) < 0.015
    assert np.isclose(radius2[np.inf], chi2.ppf(level, 2))
    assert np.allclose(credible_ellipse(mean, cov, level, 50),
                       credible_ellipse(mean, cov, level, 50, dof=POSITION_DOF))
    if level == 0.5:
        for dof, other in [(np.inf, POSITION_DOF), (POSITION_DOF, np.inf)]:
            x = draws[other]
            held = np.mean(np.einsum("ij,jk,ik->i", x, np.linalg.inv(cov), x) <= radius2[dof])
            assert abs(held - level) > 0.05, (dof, held)


def test_positions_of_one_person_in_a_scene():
    area = Area(0.0, 2.0, 0.0, 1.5)
    cam = make_camera("cam0", [1.0, 0.2, 3.2], [1.0, 0.75, 0.0], 64, 48)
    rig = Rig((cam,), area, 10.0)
    truth = np.array([[0.9, 0.8]])
    person = render_depth(rig, PersonShape(), truth)[0]
    img = np.where(person > 0, np.minimum(person, cam.ground_depth()), cam.ground_depth())
    model = SceneModel(rig, observation=ObservationModel(sigma=0.3))
    obs = model.observe([img])
    res = sample_positions(model, obs, truth + 0.05, EnsembleConfig(burn_in=100, n_steps=150),
                           rng=3)
    assert np.hypot(*(res.mean[0] - truth[0])) < 0.05
    assert np.all(np.linalg.eigvalsh(res.cov[0]) > 0)
    assert len(res.ellipses(0.9)[0]) == 64


def _small_scene(seed):
    rng = np.random.default_rng(seed)
    area = Area(0.0, 2.0, 0.0, 1.5)
    cam = make_camera("cam0", [1.0, 0.2, 3.2], [1.0, 0.75, 0.0], 64, 48)
    rig = Rig((cam,), area, 10.0)
    truth = np.array([[0.6, 0.7], [1.4, 0.9]])
    person = render_depth(rig, PersonShape(), truth)[0]
    img = np.where(person > 0, np.minimum(person, cam.ground_depth()), cam.ground_depth())
    img = img + rng.normal(0, 0.01, img.shape)
    return rig, truth, img


@pytest.mark.parametrize("loss", ["gaussian", "robust"])
@pytest.mark.parametrize("seed", [0, 1])
def test_batched_log_posterior_is_the_models(seed, loss):
    """The batch kernel and the array prior give SceneModel.log_posterior walker by
    walker (with heights, and with walkers outside the height prior's support)."""
    from bayestrack.inference.ensemble import batch_log_posterior

    rig, truth, img = _small_scene(seed)
    model = SceneModel(rig, observation=ObservationModel(sigma=0.05, loss=loss))
    obs = model.observe([img])
    rng = np.random.default_rng(seed)
    states = np.concatenate([truth, [[1.7], [1.5]]], axis=1) + \
        rng.normal(0, [0.1, 0.1, 0.3], (24, 2, 3))
    got = batch_log_posterior(model, obs, 2)(states)
    want = np.array([model.log_posterior(s, obs) for s in states])
    assert np.isinf(want).any() and np.isfinite(want).any()
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-9)
    # positions only: the shape's height
    got2 = batch_log_posterior(model, obs, 2)(states[:, :, :2])
    np.testing.assert_allclose(got2, [model.log_posterior(s, obs) for s in states[:, :, :2]],
                               rtol=1e-12, atol=1e-9)


def test_adapter_warm_start_keeps_walkers_near_the_people(tmp_path):
    """Frame to frame the walkers are the previous ones moved (no fresh ball), and
    every frame ends with the ESS target met or the step cap reached."""
    from bayestrack.inference.ensemble import EnsembleAdapter, EnsembleTrackConfig
    from bayestrack.io import load_recording
    from bayestrack.sim import SimulationConfig, simulate

    simulate(tmp_path / "rec", SimulationConfig(people=2, frames=2, cameras=2, size=(94, 60),
                                                rgb=False, ideal=True), rng=4)
    rec = load_recording(tmp_path / "rec")
    model = SceneModel.from_recording(rec)
    cfg = EnsembleTrackConfig(sampler=EnsembleConfig(min_ess=50, n_steps=300))
    ests = list(EnsembleAdapter(model, cfg, rng=0).run(rec.frames, people=2))
    gt = rec.ground_truth()
    for e in ests:
        res = e.posterior.result
        assert res.converged or res.steps == cfg.sampler.burn_in + cfg.sampler.n_steps
        truth = gt[gt.frame == e.frame][["x", "y"]].to_numpy()
        d = np.hypot(*(truth[:, None] - e.positions[None]).transpose(2, 0, 1)).min(axis=1)
        assert d.max() < 0.15
    assert [e.posterior.diagnostics["warm"] for e in ests] == [False, True]


@pytest.mark.parametrize("loss", ["robust", "gaussian"])
def test_a_frame_with_nobody_is_an_empty_estimate(loss, tmp_path):
    """A frame where map finds nobody (the first frame of a recording people enter,
    here forced with ``people=0``) gives an estimate of no one, on either loss, and
    the next frame goes on (the reshaping of an empty sample raised before)."""
    from bayestrack.io import load_recording
    from bayestrack.methods import get_method
    from bayestrack.sim import SimulationConfig, simulate

    simulate(tmp_path / "rec", SimulationConfig(people=2, frames=2, cameras=2, size=(94, 60),
                                                rgb=False), rng=1)
    rec = load_recording(tmp_path / "rec")
    method = get_method("ensemble")
    settings = method.settings([("model.observation.loss", loss),
                                ("engine.sampler.min_ess", 20)])
    ests = list(method.build(rec, settings, 0).run(rec.frames, people=0))
    assert [e.n for e in ests] == [0, 0]
    assert ests[0].covariances.shape == (0, 2, 2) and ests[0].positions.shape == (0, 2)


# -- the blocked sampler ---------------------------------------------------------------
def _tempered_scene(seed):
    rig, truth, img = _small_scene(seed)
    model = SceneModel(rig, observation=ObservationModel(sigma=0.05))
    obs = model.observe([img])
    X = np.column_stack([truth + 0.01, [1.7, 1.6]])
    return model, obs, X


def test_walker_scenes_costs_stay_those_of_a_full_render():
    """After blocked sweeps each walker's running cost is a fresh render's, and its
    running prior energy, tempered per person (a pair's term by the larger factor), the
    model's prior energy with each term so divided."""
    from bayestrack.inference.ensemble_kernels import WalkerScenes

    model, obs, X = _tempered_scene(0)
    # people 0.5 m apart at most, so that the distance terms count
    model = SceneModel(model.rig, observation=model.observation_model,
                       prior=ScenePrior(beta=1.0, delta=1.0))
    rng = np.random.default_rng(0)
    factors = np.array([3.0, 40.0])
    scenes = WalkerScenes(model, obs, X + rng.normal(0, [0.03, 0.03, 0.05], (6, 2, 3)),
                          factors)
    lo, hi = X - 0.3, X + 0.3
    for _ in range(20):
        q = scenes.states[rng.permutation(6)[:3]] + rng.normal(0, 0.02, (3, 2, 3))
        scenes.sweep(np.arange(3), q, np.zeros((3, 2)), np.log(rng.random((3, 2))), lo, hi)
    assert scenes.accepted.sum() > 0
    r = model.renderer(obs, capacity=2)
    for w in range(6):
        S = scenes.states[w]
        assert scenes.cost[w] == pytest.approx(r.set_people(S), abs=1e-6)
        own = [model.prior_energy(S[k:k + 1]) for k in range(2)]
        pair = model.prior_energy(S) - sum(own)
        assert abs(pair) > 1e-3  # the distance term is in play
        want = own[0] / 3.0 + own[1] / 40.0 + pair / 40.0
        assert scenes.prior_energy[w] == pytest.approx(want, rel=1e-9, abs=1e-9)


def test_tempered_prior_keeps_the_hard_core():
    """The walkers' tempered prior is the model's with its terms divided, and the joint
    scheme's batched prior the model's: a hard core stays a hard core even with no
    soft distance term (beta 0), and pairs beyond it cost nothing then."""
    from bayestrack.inference.ensemble import batch_log_prior
    from bayestrack.inference.ensemble_kernels import (tempered_person_energy,
                                                       tempered_prior_energy)

    model, _, X = _tempered_scene(0)
    model = SceneModel(model.rig, observation=model.observation_model,
                       prior=ScenePrior(beta=0.0, hard_core=0.3))
    params = model.prior_params()
    factors = np.array([3.0, 40.0])
    close = X.copy()
    close[1, :2] = close[0, :2] + [0.2, 0.0]
    apart = X.copy()
    apart[1, :2] = apart[0, :2] + [0.5, 0.0]
    assert model.prior_energy(close) == np.inf
    assert tempered_prior_energy(close, factors, *params) == np.inf
    assert tempered_person_energy(close[1], 1, close, factors, *params) == np.inf
    # the joint scheme's batched prior too, walker by walker the model's
    got = batch_log_prior(model, np.stack([close, apart]))
    assert got[0] == -np.inf
    assert got[1] == pytest.approx(model.log_prior(apart), rel=1e-12)
    own = [model.prior_energy(apart[k:k + 1]) for k in range(2)]
    assert model.prior_energy(apart) == pytest.approx(sum(own))
    assert tempered_prior_energy(apart, factors, *params) == \
        pytest.approx(own[0] / 3.0 + own[1] / 40.0)


@pytest.mark.slow  # ~15-35 s each (the joint sampler's chains)
@pytest.mark.parametrize("seed, move", [(0, "de"), (1, "stretch-de")])
def test_blocked_sampler_against_the_joint_one(seed, move):
    """Person by person (Metropolis within Gibbs) and emcee on the whole configuration
    sample one posterior (likelihood and prior tempered 200 times, so that it is
    centimetres wide and smooth): means within 4 Monte-Carlo errors, sds within 25 %.  Negative
    control: untempered, the blocked sampler's sds are far narrower."""
    from bayestrack.inference.ensemble import sample_blocked

    from bayestrack.inference.ensemble import batch_log_posterior, sample_ensemble

    model, obs, X = _tempered_scene(seed)
    f = 200.0
    log_post = batch_log_posterior(model, obs, len(X))  # the whole posterior tempered
    joint = sample_ensemble(lambda S: log_post(S) / f, X,
                            EnsembleConfig(min_ess=300, n_steps=2000, move="de"), rng=seed,
                            vectorize=True)
    # centred where the mass is, as map's estimate would be: the truncation at 5 sd
    # is then in the tails
    cov = np.stack([np.diag(np.diag(c)) for c in joint.cov])
    cfg = EnsembleConfig(min_ess=300, n_steps=2000, block_move=move)
    X = joint.mean
    res = sample_blocked(model, obs, X, cov, np.full(2, f), cfg, rng=seed)
    assert res.converged and joint.converged
    sd_j, sd_b = (np.sqrt(np.einsum("nii->ni", r.cov)) for r in (joint, res))
    mc = np.hypot(sd_j / np.sqrt(joint.ess), sd_b / np.sqrt(res.ess))
    assert np.all(np.abs(res.mean - joint.mean) < 4 * mc), (res.mean - joint.mean, mc)
    assert np.all(np.abs(sd_b / sd_j - 1) < 0.25), sd_b / sd_j
    assert 0.15 < res.acceptance < 0.9
    # DE: its ensemble contracts to the untempered posterior within the 100 sweeps;
    # de-laplace's draws from the tempered covariance had not (seed 1: an sd of 0.8
    # cm where 0.6 is the bound), a short run's burn-in, not the posterior
    cold = sample_blocked(model, obs, X, cov, None,
                          EnsembleConfig(min_ess=None, n_steps=100, block_move="de"), rng=seed)
    assert np.all(np.sqrt(np.einsum("nii->ni", cold.cov))[:, :2] < 0.5 * sd_j[:, :2])


def test_person_tempering_divides_the_reachable_pixels():
    from bayestrack.inference.ensemble import person_tempering

    model, obs, X = _tempered_scene(0)
    out = person_tempering(model, obs, X, np.array([0.1, 0.1]), np.array([10.0, 40.0]))
    ratio = out.weight[obs.weight > 0] / obs.weight[obs.weight > 0]
    assert set(np.round(np.unique(ratio), 12)) <= {1.0, 0.1, 0.025}
    assert np.isclose(ratio, 0.025).any() and (ratio == 1.0).any()
    # every pixel a person covers anywhere in its reach is tempered
    r = model.renderer(obs, capacity=2)
    for dx in (-0.099, 0.099):
        r.set_people(X + [dx, -dx, 0.0])
        assert np.all(out.weight[r.ids >= 0] < obs.weight[r.ids >= 0])


@pytest.fixture(scope="module")
def ensemble_coverage_runs(tmp_path_factory):
    """The ensemble on six realistic frames (seeds 10-15, 5 people, 188 x 120), each
    sampled four ways: the pooled errors and covariances per way, and the means'
    offsets from map's estimate in sds."""
    from scipy.optimize import linear_sum_assignment

    from bayestrack.inference.ensemble import EnsembleAdapter, EnsembleTrackConfig
    from bayestrack.io import load_recording
    from bayestrack.models.tempering import SHAPE_BIAS_PIXELS
    from bayestrack.sim import SimulationConfig, simulate

    folder = tmp_path_factory.mktemp("coverage")
    runs = {"tempered": EnsembleTrackConfig(),
            "coarser": EnsembleTrackConfig(max_width=100),
            "laplace n_eff": EnsembleTrackConfig(effective_pixels=SHAPE_BIAS_PIXELS),
            "untempered": EnsembleTrackConfig(sampler=EnsembleConfig(min_ess=None,
                                                                     n_steps=150),
                                              effective_pixels=None)}
    # the coarser run is a control of the means only, not of the ellipses
    pooled = {name: ([], []) for name in ["tempered", "laplace n_eff", "untempered",
                                          "as sampled"]}
    offsets = {"tempered": [], "coarser": []}
    for seed in range(10, 16):
        simulate(folder / f"rec{seed}", SimulationConfig(people=5, frames=1, size=(188, 120),
                                                           rgb=False), rng=seed)
        rec = load_recording(folder / f"rec{seed}")
        model = SceneModel.from_recording(rec)
        gt = rec.ground_truth()
        truth = gt[gt.frame == rec.frames[0]][["x", "y"]].to_numpy()
        for name, cfg in runs.items():
            est = next(iter(EnsembleAdapter(model, cfg, rng=seed).run(rec.frames, people=5)))
            res = est.posterior.result
            i, j = linear_sum_assignment(np.linalg.norm(truth[:, None] - est.positions[None],
                                                        axis=2))
            if name in pooled:
                pooled[name][0].append(truth[i] - est.positions[j])
                pooled[name][1].append(est.covariances[j])
            if name in offsets:
                offsets[name].append(np.abs(res.mean - res.reference)
                                     / np.sqrt(np.einsum("nii->ni", res.cov)))
            if name == "tempered":
                assert est.posterior.diagnostics["views"]
                # the mapped draws keep the sampled means and are what is reported
                drawn = np.asarray(est.posterior.samples)
                assert np.allclose(drawn.mean(axis=0)[:, :2], est.positions)
                assert np.allclose(np.cov(drawn[:, 0, :2].T), est.covariances[0])
                pooled["as sampled"][0].append(truth[i] - est.positions[j])
                pooled["as sampled"][1].append(res.cov[j][:, :2, :2])
    return pooled, offsets


@pytest.mark.slow  # six realistic frames, each sampled four times: ~60 s
def test_blocked_ellipses_cover_realistic_errors(ensemble_coverage_runs):
    """Issues 21 and 13: on realistic simulations (5 people, 3 cameras, map's model)
    the ensemble's 90 % ellipses hold about 90 % of the true positions and its 50 %
    ones about half: each person's likelihood and prior tempered by the shape-bias
    factor of the sampled posterior (``n_eff`` 0.1, :mod:`bayestrack.models.tempering`),
    its draws then mapped from that one factor to map's weights of its views
    (``view_reshaping``).  Negative controls: the draws as sampled (the same runs)
    over-cover at 50 %; at map's ``n_eff`` (0.03, calibrated on its Laplace
    covariance, not on a sampled posterior) the sampled ellipses are too wide (mean
    NEES well under 1); untempered they cover almost nobody.  The tempered
    posterior's mode is map's (prior and likelihood tempered alike), so its means are
    a fraction of an sd from map's estimate (median; at most 1.6 sd here), the
    heights' too at the default level (the control: a coarser level's are not).
    Measured (one frame per seed, map's count; the module's notes), 50 % / 90 %:
    mapped 0.62-0.64 / 0.92-0.93 at 188 x 120 (seeds 0-53), 0.58-0.63 / 0.87-0.90 at
    376 x 240 (seeds 0-53); as sampled 0.77-0.86 at 50 %, with the walkers standing
    on the first frame.  Walking on it (the simulator since), seeds 0-23 at 188 x 120:
    0.64 / 0.95 (map's own 0.64 / 0.88); the 50 % ellipses are then too wide here
    (:func:`test_blocked_50_percent_ellipses_hold_half`)."""
    from bayestrack.eval import ellipse_coverage

    pooled, offsets = ensemble_coverage_runs
    # the mode is map's: the means a fraction of an sd from its estimate; sampled on
    # a coarser level (the default before), whose blur lowers the head's top, the
    # fitted heights' means fall below map's (median 0.41-0.69 sd on five seed sets,
    # 0.16-0.30 at the default level: the guide's ensemble page)
    off = np.concatenate(offsets["tempered"])
    assert np.all(np.median(off, axis=0) < [0.35, 0.35, 0.35]), off
    assert np.all(off.max(axis=0) < [2.5, 2.5, 3.0]), off
    assert np.median(np.concatenate(offsets["coarser"])[:, 2]) > 0.35
    cov, wide, neg, sampled = (ellipse_coverage(np.concatenate(e), np.concatenate(c))
                               for e, c in pooled.values())
    assert cov["num_calibration_pairs"] == 30
    assert 0.75 <= cov["ellipse_coverage_90"] <= 0.99, cov
    assert 0.35 <= cov["ellipse_coverage_50"], cov
    assert 0.6 < cov["mean_nees"] < 5, cov
    assert sampled["ellipse_coverage_50"] >= cov["ellipse_coverage_50"] + 0.1, sampled
    assert sampled["ellipse_coverage_50"] > 0.68, sampled
    assert wide["mean_nees"] < 0.6, wide
    assert neg["ellipse_coverage_90"] < 0.35 and neg["mean_nees"] > 50, neg



@pytest.mark.slow
def test_blocked_50_percent_ellipses_hold_half(ensemble_coverage_runs):
    """The 50 % ellipses of :func:`test_blocked_ellipses_cover_realistic_errors` hold
    about half of the true positions (0.35-0.68 for 30 people) with the covariance read
    as the Student t every engine's stands for
    (:data:`~bayestrack.models.tempering.POSITION_DOF`).  The negative control: read as
    a Gaussian's, the same ellipses hold more (0.70 here against 0.60; 0.64 on seeds 0-23 and on
    held-out seeds 24-59, against 0.51 and 0.56 as a t: the errors are heavier-tailed
    than a Gaussian of the covariance)."""
    from bayestrack.eval import ellipse_coverage

    pooled, _ = ensemble_coverage_runs
    parts = [np.concatenate(part) for part in pooled["tempered"]]
    cov = ellipse_coverage(*parts)
    gaussian = ellipse_coverage(*parts, dof=np.inf)
    assert 0.35 <= cov["ellipse_coverage_50"] <= 0.68, cov
    assert gaussian["ellipse_coverage_50"] > cov["ellipse_coverage_50"], gaussian
    assert abs(gaussian["ellipse_coverage_90"] - cov["ellipse_coverage_90"]) <= 0.04


def test_view_reshaping_turns_the_single_factor_into_views():
    """``view_reshaping``'s map takes a spread k times the single factor's covariance
    to k times the view covariance (checked against ``view_covariance`` and
    ``shape_bias_covariance`` computed apart), and is the identity where one view
    holds all the information and the two models agree."""
    from bayestrack.models.tempering import (shape_bias_covariance, view_covariance,
                                             view_reshaping)

    rng = np.random.default_rng(3)
    n, cams, d = 4, 3, 3
    J = rng.normal(size=(cams, n, 50, d))
    Hv = np.einsum("cnki,cnkj->cnij", J, J) * 1e3
    P = np.broadcast_to(np.eye(d) * 0.1, (n, d, d)).copy()
    pixels = rng.uniform(300, 900, size=(n, cams))
    seen = rng.uniform(0.6, 1.0, size=(n, cams))
    A = view_reshaping(Hv, P, pixels, seen, 0.037, 0.03, 1e-3, 6.0, 1e-9)
    Cv = view_covariance(Hv, P, pixels, seen, 0.037, 1e-3, 6.0, 1e-9)
    C1 = shape_bias_covariance(np.linalg.inv(Hv.sum(axis=0) + P), pixels.sum(axis=1),
                               0.03, 1e-3)
    for k in (0.5, 2.0):
        assert np.allclose(A @ (k * C1) @ np.swapaxes(A, 1, 2), k * Cv, rtol=1e-6)
    # the positions' marginals alone
    A2 = view_reshaping(Hv, P, pixels, seen, 0.037, 0.03, 1e-3, 6.0, 1e-9, coordinates=2)
    assert np.allclose(A2 @ C1[:, :2, :2] @ np.swapaxes(A2, 1, 2), Cv[:, :2, :2], rtol=1e-6)
    # one camera only, fully seen, the single factor's n_eff equal to the view's:
    # both models are that view's information divided by one factor
    one = Hv.copy()
    one[1:] = 0.0
    px = pixels.copy()
    px[:, 1:] = 0.0
    A1 = view_reshaping(one, P * 0, px, np.ones((n, cams)), 0.03, 0.03, 1e-3, 6.0, 1e-9)
    assert np.allclose(A1, np.eye(d), atol=1e-6)
    # negative control: different views' weights do move it
    assert not np.allclose(A, np.eye(d), atol=0.05)


@pytest.mark.parametrize("seed", [0, 2])
def test_blocked_moves_agree(seed):
    """DE mixed with independence proposals (``de-laplace``) samples what DE alone does
    (DE checked against the joint sampler above): means within 4 Monte-Carlo errors,
    sds within 20 %."""
    from bayestrack.inference.ensemble import sample_blocked

    model, obs, X = _tempered_scene(seed)
    X = X + [0.0, 0.0, 0.02]
    cov = np.tile(np.diag([0.007, 0.01, 0.025]) ** 2, (2, 1, 1))
    runs = [sample_blocked(model, obs, X, cov, np.full(2, 200.0),
                           EnsembleConfig(min_ess=300, n_steps=2000, block_move=m), rng=seed)
            for m in ("de", "de-laplace")]
    assert all(r.converged for r in runs)
    sd = [np.sqrt(np.einsum("nii->ni", r.cov)) for r in runs]
    mc = np.hypot(*(s / np.sqrt(r.ess) for s, r in zip(sd, runs)))
    assert np.all(np.abs(runs[0].mean - runs[1].mean) < 4 * mc)
    assert np.all(np.abs(sd[1] / sd[0] - 1) < 0.2), sd[1] / sd[0]


def test_blocked_walkers_stay_in_the_height_prior_support():
    """A person fitted near the height prior's lower end (0.9 m) with a reach below it:
    the truncation is cut at the support, so no walker starts or moves where the
    prior is zero (such a walker's energy is infinite and it never moves again:
    measured ESS 31 against 1500 for the others, 376x240 seed 6)."""
    from bayestrack.inference.ensemble import sample_blocked

    model, obs, X = _tempered_scene(0)
    X[1, 2] = 0.92
    cov = np.tile(np.diag([0.01, 0.01, 0.05]) ** 2, (2, 1, 1))
    res = sample_blocked(model, obs, X, cov, np.full(2, 200.0),
                         EnsembleConfig(min_ess=None, burn_in=5, n_steps=30), rng=0)
    assert np.all(res.samples[:, 1, 2] > model.prior.height.range[0])
    assert np.all(np.isfinite(res.log_prob))
    assert np.ptp(res.samples[:, 1, 2]) > 0.01  # the height moves


@pytest.mark.slow  # four realistic frames, each sampled twice: ~30 s
def test_inliers_likelihood_keeps_maps_mode(tmp_path):
    """Issue 21's "means within 1 cm of map's": with the method's model (map's robust
    loss) the walkers sample the Gaussian likelihood of the pixels map's estimate
    explains (``MapEngine.inlier_observation``), whose mode is map's, so the means sit
    a few millimetres from map's estimate (median over 20 people, seeds 20-23, 188 x
    120; measured 0.45 cm, one person 4.6 cm off).  Negative control: on the Gaussian
    loss (the ensemble's model before) the foreground nobody explains pulls the
    people, and the means sit farther from that same estimate (measured median 1.55
    cm)."""
    from bayestrack.inference.base import link
    from bayestrack.io import load_recording
    from bayestrack.methods import get_method
    from bayestrack.sim import SimulationConfig, simulate

    method = get_method("ensemble")
    offsets = {"inliers": [], "gaussian": []}
    for seed in range(20, 24):
        simulate(tmp_path / f"r{seed}", SimulationConfig(people=5, frames=1, size=(188, 120),
                                                           rgb=False), rng=seed)
        rec = load_recording(tmp_path / f"r{seed}")
        reference = None
        for name, sets in (("inliers", []), ("gaussian", [("model.observation.loss",
                                                           "gaussian")])):
            est = next(iter(method.build(rec, method.settings(sets), seed).run(rec.frames)))
            if reference is None:  # map's estimate, the mode of the method's model
                assert est.posterior.diagnostics["scheme"] == "blocked"
                reference = est.posterior.result.reference[:, :2]
            assert est.n == len(reference)
            cols, rows = link(est.positions, reference, np.inf)
            offsets[name].append(np.linalg.norm(est.positions[cols] - reference[rows], axis=1))
    inliers, gaussian = (np.median(np.concatenate(v)) for v in offsets.values())
    assert inliers < 0.007, offsets["inliers"]
    assert gaussian > max(2 * inliers, 0.01), offsets["gaussian"]


@pytest.mark.slow  # 8 realistic recordings of 20 frames at 376 x 240: ~2 min
def test_command_line_ellipses_cover_realistic_errors(tmp_path):
    """Issues 13 and 21: the ensemble's reported covariances cover the truth as the
    issue asks through the command line's path (the method's model, map's robust loss;
    the recording written and read, the sensor noise fitted, 376 x 240, 20 frames) on
    seeds 24-31, held out (the reshaping was chosen on 0-15: 0.54 / 0.92 and 0.57 /
    0.94).  Measured (50 % / 90 %, 800 matches): 0.55 / 0.92.  Negative controls on
    the same tracks: 1.5 times as wide (about what the Gaussian loss's draws reported,
    0.67 / 0.96 on seeds 0-7) over-covers, 0.67 / 0.95; 0.6 times as wide
    under-covers, 0.40 / 0.83.  The untempered sampler's ellipses are
    ``test_blocked_ellipses_cover_realistic_errors``'s."""
    reported, wider, narrower = command_line_coverage("ensemble", tmp_path, range(24, 32),
                                                      (1.0, 1.5, 0.6)).values()
    print(reported, wider, narrower)
    assert_in_the_issues_bands(reported, 700)
    assert wider["ellipse_coverage_50"] > 0.58, wider
    assert narrower["ellipse_coverage_50"] < 0.42 and narrower["ellipse_coverage_90"] < 0.85
