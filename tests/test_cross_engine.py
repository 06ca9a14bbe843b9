"""Engines on one posterior (issue 14.6), on the model's own family (ideal data):

- the ensemble's mean and RJMCMC's mean at the true count agree within their posterior
  sd, and a model that differs (a broader person) moves the ensemble's answer beyond
  that (negative control);
- map's estimate and the ensemble's mean agree within 3 sd plus a pixel-scale floor,
  with the same negative control;
- at map's shape-bias tempering, map's estimate and covariance and the ensemble's
  samples describe one posterior (means within a fraction of an sd, sds alike), and
  the ensemble's default tempering differs from it by its declared factor;
- pf's filtered mean agrees with batch's within the filter's sd.
"""
import numpy as np
import pytest

from bayestrack.inference import (EnsembleAdapter, EnsembleConfig, EnsembleTrackConfig,
                                  RJMCMCAdapter, RJMCMCConfig)
from bayestrack.inference.map_engine import MapConfig
from bayestrack.inference.samples import align_samples
from bayestrack.io import load_recording
from bayestrack.models import COUNTING_MODEL, ModelSpec, PersonShape, SceneModel
from bayestrack.settings import apply_settings
from bayestrack.sim import SimulationConfig, simulate

SPEC = apply_settings(ModelSpec(), COUNTING_MODEL.items())
#: The pixel-quantised likelihood is rugged at the scale of a pixel's footprint, so
#: the mode of a posterior a few millimetres wide need not sit at its mean, and two
#: short chains may settle in neighbouring pockets of it: measured |map - ensemble
#: mean| 1-11 mm (ensemble sd 1-11 mm) over seeds 0-3, 14.5 mm on seed 0 (sd 1.3 mm)
#: since the blocked scheme's walkers start in map's covariance of the fitted height
#: (not the stature's), and rjmcmc's mean against the ensemble's up to 1.9 mm beyond
#: 3 sd (seeds 0-2; the broader person's negative control 37-98 mm beyond).  Estimates
#: must agree within 3 sd plus this floor (metres).
MODE_FLOOR = 0.015


def _moments(samples, reference):
    aligned = align_samples(np.stack(samples), reference)
    return aligned.mean(axis=0), aligned.std(axis=0)


def _ensemble(model, frames, seed):
    # the model's own posterior (no shape-bias tempering, and the model's own body:
    # no girth fit, which would also undo the broader person of the negative control),
    # the one rjmcmc samples
    cfg = EnsembleTrackConfig(sampler=EnsembleConfig(burn_in=200, n_steps=200),
                              effective_pixels=None, map=MapConfig(girths=None))
    return next(iter(EnsembleAdapter(model, cfg, rng=seed).run(frames, people=2)))


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_rjmcmc_at_the_true_count_agrees_with_the_ensemble(seed, tmp_path):
    # Engines checked against each other on one posterior, not against the truth: the
    # model's own family (ideal) keeps the count unambiguous in a one-frame recording.
    simulate(tmp_path / "rec", SimulationConfig(people=2, frames=1, cameras=3,
                                                size=(94, 60), rgb=False, ideal=True),
             rng=seed)
    rec = load_recording(tmp_path / "rec")
    model = SceneModel.from_spec(rec, SPEC)
    rj = next(iter(RJMCMCAdapter(model, RJMCMCConfig(n_chains=2, n_draws=100, thin=10),
                                 rng=seed).run(rec.frames)))
    assert rj.posterior.count_probs[2] > 0.9
    ens = _ensemble(model, rec.frames, seed)
    # States are x, y and height: the two engines must agree on all three.
    e_mean, e_sd = _moments(ens.posterior.samples, ens.state)
    r_mean, r_sd = _moments([s for s in rj.posterior.samples if len(s) == 2], e_mean)
    sd = np.hypot(e_sd, r_sd)
    assert np.all(np.abs(r_mean - e_mean) < 3 * sd + MODE_FLOOR), (r_mean - e_mean, sd)
    # negative control: the ensemble on another posterior (people 10 cm broader)
    other = SceneModel.from_spec(rec, ModelSpec(PersonShape(body_radius=0.3),
                                                SPEC.observation, SPEC.prior))
    o_mean, o_sd = _moments(_ensemble(other, rec.frames, seed).posterior.samples, e_mean)
    assert np.any(np.abs(o_mean - r_mean) > 3 * np.hypot(o_sd, r_sd) + MODE_FLOOR)


# -- map against the ensemble, pf against batch ------------------------------------
# One posterior each time: the map engine's own (ModelSpec's defaults, the paper's
# Gaussian loss) or, for map, the counting methods' too; on the model's own family
# (ideal), 3 cameras at 94x60.
MAP_SPEC = ModelSpec()


def _recording(tmp_path, seed, people, frames):
    simulate(tmp_path / "rec", SimulationConfig(people=people, frames=frames, cameras=3,
                                                size=(94, 60), rgb=False, ideal=True),
             rng=seed)
    return load_recording(tmp_path / "rec")


#: (seed, spec) pairs: on the counting methods' posterior (robust loss, beta 1, 2 people)
#: map stalled 14 cm (seed 0) and 4.5 cm (seed 2) off the ensemble's mean, 2300 and 400
#: nats below it, while the robust residual's edge rows had its local slope (about 0
#: across a silhouette); with the secant (render/gradient.py) 0.3-0.6 cm, seeds 0-4.
MAP_CASES = [pytest.param(0, MAP_SPEC, id="0-map-model"),
             pytest.param(3, MAP_SPEC, id="3-map-model")] + \
    [pytest.param(seed, SPEC, id=f"{seed}-counting-model") for seed in (0, 2, 3)]


@pytest.mark.parametrize("seed, spec", MAP_CASES)
def test_map_agrees_with_the_ensemble_mean(seed, spec, tmp_path):
    from bayestrack.inference import MapAdapter

    rec = _recording(tmp_path, seed, 1 if spec is MAP_SPEC else 2, 1)
    people = len(rec.ground_truth().query(f"frame == {rec.frames[0]}"))
    model = SceneModel.from_spec(rec, spec)
    cfg = EnsembleTrackConfig(sampler=EnsembleConfig(burn_in=100, n_steps=100),
                              effective_pixels=None)  # the posterior map maximises
    ens = next(iter(EnsembleAdapter(model, cfg, rng=seed).run(rec.frames, people=people)))
    est = next(iter(MapAdapter(model).detect(rec.frames, people=people)))
    e_mean, e_sd = _moments(ens.posterior.samples, est.state)
    assert np.all(np.abs(est.state - e_mean) < 3 * e_sd + MODE_FLOOR), (est.state - e_mean, e_sd)
    # negative control: the map of another posterior (people 10 cm broader; map's
    # girth fit would find the people's own radius again, 0.7 of it)
    other = SceneModel.from_spec(rec, ModelSpec(PersonShape(body_radius=0.3),
                                                spec.observation, spec.prior))
    wrong = next(iter(MapAdapter(other, MapConfig(girths=None)).detect(rec.frames,
                                                                       people=people)))
    e_mean, e_sd = _moments(ens.posterior.samples, wrong.state)
    assert np.any(np.abs(wrong.state - e_mean) > 3 * e_sd + MODE_FLOOR)


@pytest.mark.parametrize("seed", [0, 3])
def test_map_and_the_ensemble_describe_one_posterior(seed, tmp_path):
    """Issue 14's one posterior: at map's shape-bias ``n_eff`` (map's model, each
    person's likelihood and prior tempered by map's factor) the ensemble samples the
    posterior whose mode map reports and whose Laplace approximation is map's
    covariance: on the model's own family, where the likelihood is smooth, its means
    within 0.6 sd of map's estimate, its sds within 0.6-1.6 of map's.  Measured
    (seeds 0, 3; 2 people): means 0.0-0.4 sd off, sd ratios 0.78-1.09.  The ensemble's
    default ``n_eff`` (0.1, calibrated on the sampled posterior of realistic data,
    :mod:`bayestrack.models.tempering`) is the one declared difference: the same
    posterior with every factor 0.3 times as large, so sds about ``sqrt(0.3)`` = 0.55
    of map's about the same mode (0.22-0.88 asserted; measured 0.28-0.65: at 94 x 60
    a pixel's footprint is centimetres, and the narrower posterior sees more of the
    likelihood's pixel-scale roughness).  Negative control: untempered, the
    ensemble's sds are under a quarter of map's (measured 0.01-0.11)."""
    from bayestrack.inference import MapAdapter
    from bayestrack.inference.map_engine import MapConfig
    from bayestrack.models.tempering import SAMPLED_SHAPE_BIAS_PIXELS, SHAPE_BIAS_PIXELS

    rec = _recording(tmp_path, seed, 2, 1)
    model = SceneModel.from_spec(rec, MAP_SPEC)
    # the Laplace covariance widened by the ensemble's own per-person factor (map's
    # reported one weighs each view instead)
    est = next(iter(MapAdapter(model, MapConfig(view_pixels=None)).detect(rec.frames)))
    map_sd = np.sqrt(np.einsum("nii->ni", est.covariances))
    declared = np.sqrt(SHAPE_BIAS_PIXELS / SAMPLED_SHAPE_BIAS_PIXELS)
    assert EnsembleTrackConfig().effective_pixels == SAMPLED_SHAPE_BIAS_PIXELS
    for cfg, ratio in ((EnsembleTrackConfig(effective_pixels=SHAPE_BIAS_PIXELS), (0.6, 1.6)),
                       (EnsembleTrackConfig(), (0.4 * declared, 1.6 * declared)),
                       (EnsembleTrackConfig(sampler=EnsembleConfig(min_ess=None, n_steps=100),
                                            effective_pixels=None), (0.0, 0.25))):
        ens = next(iter(EnsembleAdapter(model, cfg, rng=seed).run(rec.frames)))
        res = ens.posterior.result
        assert ens.n == est.n == 2 and np.array_equal(res.reference, est.state)
        sd = np.sqrt(np.einsum("nii->ni", res.cov))
        if cfg.effective_pixels is not None:
            assert res.converged
            assert np.all(np.abs(res.mean - est.state) < 0.6 * sd / declared), \
                (res.mean - est.state) / sd
        assert np.all((ratio[0] < sd[:, :2] / map_sd) & (sd[:, :2] / map_sd < ratio[1])), \
            (cfg.effective_pixels, sd[:, :2] / map_sd)


def _matched(a, b):
    """Rows of frame estimates ``a`` and ``b`` matched by ground distance."""
    from scipy.optimize import linear_sum_assignment

    i, j = linear_sum_assignment(np.linalg.norm(a.positions[:, None] - b.positions[None],
                                                axis=2))
    return i, j


@pytest.mark.parametrize("seed", [0, 1])
def test_pf_filtered_mean_agrees_with_batch(seed, tmp_path):
    """The pf's filtered mean and the batch MAP of the same posterior (depth likelihood
    and priors; the temporal parts differ: the filter's motion model, batch's temporal
    prior) agree within the filter's sd on every frame, heights included; measured
    (seeds 0, 1): differences 0-9 cm in position against sds of 4-12 cm."""
    from bayestrack.inference import BatchAdapter, ParticleFilterAdapter

    rec = _recording(tmp_path, seed, 2, 6)
    model = SceneModel.from_spec(rec, MAP_SPEC)
    pf = list(ParticleFilterAdapter(model, rng=seed).run(rec.frames, people=2))
    batch = list(BatchAdapter(model).run(rec.frames, people=2))
    for p, b in zip(pf, batch):
        assert p.n == b.n == 2
        i, j = _matched(p, b)
        sd = np.sqrt(np.stack([np.diag(c) for c in p.covariances]))[i]
        assert np.all(np.abs(p.positions[i] - b.positions[j]) < 3 * sd), p.frame
        assert np.all(np.abs(p.heights[i] - b.heights[j]) < 3 * p.height_sd[i]), p.frame
