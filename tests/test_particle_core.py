"""The factored particle filter's core against closed forms: the Kalman filter on a
linear-Gaussian scene, the tempering exponent, the candidate-pricing kernel against
the renderer's own proposals, resampling, underflow recovery and reproducibility."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter

from bayestrack.errors import UsageError
from bayestrack.inference.particle import (FactoredParticleFilter, GaussianLikelihood,
                                           ParticleFilterConfig)
from bayestrack.inference.particle_kernels import tempering_exponent
from bayestrack.inference.particle_likelihood import FactoredLikelihood, RenderedLikelihood
from bayestrack.models import ObservationModel, SceneModel
from bayestrack.models.tempering import VIEW_FOCAL
from bayestrack.render import render_depth
from bayestrack.tracking.filter import RESAMPLERS
from bayestrack.tracking.motion import ConstantVelocityModel, PositionMeasurementModel
from conftest import overhead_rig

DT, STEPS = 0.1, 15
MOTION = ConstantVelocityModel(1.0)
R = np.eye(2) * 0.05 ** 2
M0 = np.array([[1.0, 1.0, 0.5, 0.0], [4.0, 3.0, -0.3, -0.4]])
P0 = np.diag([0.1 ** 2, 0.1 ** 2, 0.3 ** 2, 0.3 ** 2])


def simulate_measurements(seed):
    """Two independent constant-velocity walkers and their noisy positions."""
    rng = np.random.default_rng(seed)
    x = np.array([rng.multivariate_normal(m, P0) for m in M0])
    zs = []
    for _ in range(STEPS):
        x = MOTION.propagate(x, DT, rng)
        zs.append(x[:, :2] + rng.multivariate_normal(np.zeros(2), R, size=2))
    return zs


def kalman(zs):
    """filterpy's Kalman filter on the same model: means (T, 2, 4), covs (T, 2, 4, 4)."""
    means, covs = [], []
    kfs = []
    for m in M0:
        kf = KalmanFilter(dim_x=4, dim_z=2)
        kf.x, kf.P, kf.H, kf.R = m.reshape(4, 1).copy(), P0.copy(), PositionMeasurementModel.H, R
        kfs.append(kf)
    for z in zs:
        for k, kf in enumerate(kfs):
            kf.predict(F=MOTION.transition_matrix(DT), Q=MOTION.noise_covariance(DT))
            kf.update(z[k].reshape(2, 1))
        means.append([kf.x[:, 0].copy() for kf in kfs])
        covs.append([kf.P.copy() for kf in kfs])
    return np.array(means), np.array(covs)


def particle(zs, n, seed, resampler="systematic"):
    config = ParticleFilterConfig(n_particles=n, motion=MOTION, survival_rate=None,
                                  resampler=resampler, p_survival=1.0)
    pf = FactoredParticleFilter(GaussianLikelihood(R), config, rng=seed)
    for m in M0:
        pf.add_target(m, P0)
    means, covs = [], []
    for t, z in enumerate(zs):
        pf.step(z, t, DT)
        means.append([tr.filter.mean for tr in pf.tracks])
        covs.append([tr.filter.cov for tr in pf.tracks])
    return np.array(means), np.array(covs), pf


def test_particle_filter_matches_kalman_filter_and_improves_with_particles():
    errors = {}
    for n in (100, 1600):
        mean_err, cov_err = [], []
        for seed in range(6):
            zs = simulate_measurements(seed)
            km, kc = kalman(zs)
            pm, pc, pf = particle(zs, n, seed + 100)
            assert len(pf.tracks) == 2 and not pf.reinitialisations
            sd = np.sqrt(np.diagonal(kc, axis1=2, axis2=3))
            mean_err.append(np.abs(pm - km) / sd)  # in posterior standard deviations
            cov_err.append(np.abs(np.diagonal(pc, axis1=2, axis2=3) / sd ** 2 - 1))
        errors[n] = (np.sqrt(np.mean(np.square(mean_err))), np.mean(cov_err))
    print(errors)
    # Monte-Carlo error shrinks as 1 / sqrt(N): measured ~0.57 posterior sds at N=100
    # (the precise measurements leave a bootstrap filter a small ESS) and ~0.11 at 1600.
    assert errors[100][0] < 0.8
    assert errors[1600][0] < 0.2
    assert errors[1600][1] < 0.12
    # Agreement improves with particles (the rate is 4x for 16x the particles).
    assert errors[1600][0] < errors[100][0] / 2.5
    assert errors[1600][1] < errors[100][1] / 2


@pytest.mark.parametrize("resampler", sorted(RESAMPLERS))
def test_every_filterpy_resampler_tracks(resampler):
    zs = simulate_measurements(7)
    km, kc = kalman(zs)
    pm, _, pf = particle(zs, 400, 3, resampler)
    assert sum(t.filter.n_resamples for t in pf.tracks) > 0
    assert np.max(np.abs(pm - km)[..., :2]) < 0.05


def test_unknown_resampler_and_bad_settings_are_usage_errors():
    with pytest.raises(UsageError):
        ParticleFilterConfig(resampler="nope")
    with pytest.raises(UsageError):
        ParticleFilterConfig(survival_rate=0.0)
    with pytest.raises(UsageError):
        ParticleFilterConfig(delete_existence=0.6, report_existence=0.5)


def test_existence_falls_without_measurements_and_rises_with_them():
    config = ParticleFilterConfig(n_particles=200, motion=MOTION, survival_rate=None,
                                  p_survival=0.9)
    pf = FactoredParticleFilter(GaussianLikelihood(R), config, rng=0)
    track = pf.add_target(M0[0], P0, existence=0.6)
    pf.step(np.array([[1.0, 1.0]]), 0, None)
    assert track.score > 0.9 and track.reported
    for t in range(1, 40):  # no measurement: r <- 0.9 r each frame until deleted
        pf.step(np.full((1, 2), np.nan), t, DT)
    assert not pf.tracks and track.state.name == "DELETED"


class _Underflow(FactoredLikelihood):
    """Gaussian measurements, except that in frame ``bad`` every particle has zero
    likelihood (a log-likelihood of -inf), as when linear weights all underflow."""

    def __init__(self, bad):
        self.inner = GaussianLikelihood(R)
        self.bad = bad
        self.frame = 0
        self.reinit_calls = 0

    def begin(self, data, positions):
        self.frame += 1
        self.inner.begin(data, positions)

    def weigh(self, slot, xy):
        ll, null = self.inner.weigh(slot, xy)
        if self.frame == self.bad and self.reinit_calls == 0:
            ll = np.full(len(xy), -np.inf)
        return ll, null

    def commit(self, slot, xy):
        self.inner.commit(slot, xy)

    def remove(self, slot):
        self.inner.remove(slot)

    def free_slot(self):
        return self.inner.free_slot()

    def reinitialise(self, rng, n, near):
        self.reinit_calls += 1
        return self.inner.z[0] + 0.05 * rng.standard_normal((n, 2))


def test_all_weights_underflowing_reinitialises_from_the_data():
    zs = simulate_measurements(2)
    L = _Underflow(bad=5)
    config = ParticleFilterConfig(n_particles=300, motion=MOTION, survival_rate=None)
    pf = FactoredParticleFilter(L, config, rng=1)
    pf.add_target(M0[0], P0)
    pf.add_target(M0[1], P0)
    for t, z in enumerate(zs):
        pf.step(z, t, DT)
        assert all(np.all(np.isfinite(tr.filter.mean)) for tr in pf.tracks)
    assert pf.reinitialisations and pf.reinitialisations[0][0] == 4
    assert pf.diagnostics[4]["reinitialised"] == [pf.reinitialisations[0][1]]
    assert L.reinit_calls == 1
    assert len(pf.tracks) == 2
    np.testing.assert_allclose([t.filter.position for t in pf.tracks], zs[-1], atol=0.1)


def test_runs_are_reproducible_from_the_seed():
    zs = simulate_measurements(4)
    a = particle(zs, 200, 11)[0]
    b = particle(zs, 200, 11)[0]
    c = particle(zs, 200, 12)[0]
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_tempering_exponent_hits_the_target_survival_rate(seed):
    rng = np.random.default_rng(seed)
    logw = np.full(200, -np.log(200))
    logl = -0.5 * (rng.normal(0, 1, 200) / 0.01) ** 2  # very peaked
    beta = tempering_exponent(logw, logl, 0.5)
    assert 0 < beta < 1
    w = np.exp(logw + beta * logl - np.max(logw + beta * logl))
    ess = w.sum() ** 2 / np.sum(w * w)
    assert ess == pytest.approx(100, rel=0.02)
    # flat enough already: no tempering
    assert tempering_exponent(logw, 0.01 * rng.normal(size=200), 0.5) == 1.0


def test_price_candidates_agrees_with_renderer_proposals():
    rig = overhead_rig(3, 80, 60)
    people = np.array([[2.5, 2.0], [3.1, 2.1], [3.6, 1.6]])
    truth = np.array([[2.55, 1.95], [3.05, 2.2], [3.6, 1.6], [1.5, 1.0]])
    model = SceneModel(rig)
    obs = model.observe(render_depth(rig, model.shape, truth))
    L = RenderedLikelihood(model, capacity=8)
    L.begin(obs, people)
    rng = np.random.default_rng(0)
    r = L.renderer
    for slot in (0, 1, 5):  # two people, one of them behind the other, and a free slot
        base = people[slot] if slot < 3 else np.array([1.5, 1.0])
        cand = base + 0.2 * rng.standard_normal((16, 2))
        ll, null = L.weigh(slot, cand)
        off = r.propose([slot], r.positions[slot:slot + 1], [False]) if r.active[slot] else 0.0
        ref = np.array([r.propose([slot], c) for c in cand])
        prior = L._prior_energy(slot, cand)
        np.testing.assert_allclose(-ll - prior, ref - off, rtol=1e-9, atol=1e-6)
        assert null == 0.0


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_commit_with_a_girth_draws_what_a_full_render_draws(seed):
    """A commit moves the person to the new position and shape in one renderer move
    (``SceneRenderer.propose(new_shapes=...)``): the depth and owners are those of
    rendering everyone from scratch; negative controls: neither the frame's start
    nor the new position without the girth draws them."""
    rng = np.random.default_rng(seed)
    rig = overhead_rig(3, 80, 60)
    people = np.column_stack([rng.uniform(1.5, 4.0, 3), rng.uniform(1.0, 3.0, 3)])
    model = SceneModel(rig)
    obs = model.observe(render_depth(rig, model.shape, people))
    L = RenderedLikelihood(model, capacity=8)
    L.begin(obs, people, np.full(3, 1.75), np.ones(3))
    r = L.renderer
    old_depth = r.depth.copy()
    xy, height, girth = people[1] + rng.normal(0, 0.1, 2), 1.6, 0.6
    L.commit(1, xy, height, girth)
    depth, ids = r.depth.copy(), r.ids.copy()
    shapes = r.shapes[:3].copy()
    assert shapes[1, 0] == pytest.approx(0.6 * L.shapes([1.6])[0, 0])
    positions = people.copy()
    positions[1] = xy
    r.shapes[:3] = shapes
    r.set_people(positions)
    np.testing.assert_array_equal(depth, r.depth)
    np.testing.assert_array_equal(ids, r.ids)
    assert not np.array_equal(depth, old_depth)
    r.shapes[1] = L.shapes([1.6])[0]  # the girth left out: another image
    r.set_people(positions)
    assert not np.array_equal(depth, r.depth)


class _Informing(GaussianLikelihood):
    """Position measurements whose likelihood also hands the filter view information:
    one camera of identity Hessian blocks ``R^-1`` per person (no prior, fully seen,
    ``pixels`` chosen so that ``view_covariance`` gives back ``R`` at ``n_eff`` 1)."""

    def view_information(self, positions, heights=None, girths=None, slots=None):
        n = len(positions)
        views = np.broadcast_to(np.linalg.inv(self.R), (1, n, 2, 2)).copy()
        camera = SimpleNamespace(K=np.diag([VIEW_FOCAL, VIEW_FOCAL, 1.0]))
        return (views, np.zeros((n, 2, 2)), np.full((n, 1), 1.0), np.ones((n, 1)),
                [camera], ObservationModel())


def test_reported_covariance_is_the_kalman_filter_of_the_view_information():
    """The reported covariance (module docstring, "Reported covariance") is filterpy's
    Kalman filter with the views' covariance as the measurement noise, predicted with
    the filter's motion model; the particles' own covariance is not it (the negative
    control: with ``view_pixels=None`` it is reported)."""
    zs = simulate_measurements(3)
    config = ParticleFilterConfig(n_particles=200, motion=MOTION, survival_rate=None,
                                  view_pixels=1.0, seen_exponent=0.0)
    pf = FactoredParticleFilter(_Informing(R), config, rng=5)
    plain = FactoredParticleFilter(GaussianLikelihood(R),
                                   ParticleFilterConfig(n_particles=200, motion=MOTION,
                                                        survival_rate=None), rng=5)
    for f in (pf, plain):
        for m in M0:
            f.add_target(m, P0)
    kf = []
    for k in range(2):
        k_ = KalmanFilter(dim_x=4, dim_z=2)
        k_.P = np.diag([config.birth_std ** 2] * 2 + [config.velocity_std ** 2] * 2)
        k_.H = PositionMeasurementModel.H.copy()
        kf.append(k_)
    for t, z in enumerate(zs):
        pf.step(z, t, DT if t else None)
        plain.step(z, t, DT if t else None)
        for k, tr in enumerate(pf.tracks):
            if t:
                kf[k].predict(F=MOTION.transition_matrix(DT), Q=MOTION.noise_covariance(DT))
            kf[k].update(z[k].reshape(2, 1), R=R)
            np.testing.assert_allclose(tr.filter.position_cov, kf[k].P[:2, :2], rtol=1e-5)
            np.testing.assert_allclose(tr.filter.reported, kf[k].P, rtol=1e-5, atol=1e-12)
    for tr in plain.tracks:  # without view information: the particles'
        assert tr.filter.reported is None
        np.testing.assert_array_equal(tr.filter.position_cov, tr.filter.cov[:2, :2])


def test_view_pixels_are_checked():
    with pytest.raises(UsageError):
        ParticleFilterConfig(view_pixels=0.0)
    with pytest.raises(UsageError):
        ParticleFilterConfig(seen_exponent=-1.0)
