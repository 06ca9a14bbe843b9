"""Sensor noise estimated from the recording (issue 13, part 2)."""
import dataclasses

import numpy as np
import pytest
import yaml

from bayestrack.errors import BayestrackError
from bayestrack.io import load_recording, load_rig
from bayestrack.models import ObservationModel, SceneModel
from bayestrack.models import noise_fit
from bayestrack.models.noise_fit import SensorNoise, fit_sensor_noise, nanquantile_columns
from bayestrack.render.pack import CameraPack
from bayestrack.sim import DepthNoise, SimulationConfig, make_rig, simulate


def _stack(rng, a, b, T=40, shape=(60, 80), people=0.005):
    """Frames of a static scene whose depth ramps 1.5-6 m, with sd a + b z^2, rounded
    to the millimetre, and a fraction ``people`` of readings replaced by nearer ones."""
    z = np.linspace(1.5, 6.0, shape[1])[None, :].repeat(shape[0], 0)
    noisy = z + (a + b * z ** 2) * rng.standard_normal((T,) + shape)
    person = rng.random((T,) + shape) < people
    noisy = np.where(person, z - rng.uniform(0.5, 1.5, (T,) + shape), noisy)
    return np.rint(noisy * 1000) / 1000, z


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("a, b", [(0.002, 0.0025), (0.0, 0.01), (0.01, 0.001)])
def test_fit_recovers_the_noise_curve(seed, a, b):
    rng = np.random.default_rng(seed)
    frames, z = _stack(rng, a, b)
    fit = fit_sensor_noise(frames, z)
    for depth in (2.0, 4.0, 6.0):
        true = a + b * depth ** 2
        assert abs(fit.sd(depth) - true) < 0.12 * true + 0.0005, (fit, depth)
    # Gaussian noise needs no margin beyond 3 sd
    assert fit.fg_threshold < 0.02


def test_fit_margin_grows_with_heavy_tails():
    rng = np.random.default_rng(4)
    frames, z = _stack(rng, 0.002, 0.0025, people=0.0)
    # stereo mismatches: 3 % of readings 0.2-0.5 m too near
    blunder = rng.random(frames.shape) < 0.03
    frames = np.where(blunder, z - rng.uniform(0.2, 0.5, frames.shape), frames)
    fit = fit_sensor_noise(frames, z)
    assert 0.1 < fit.fg_threshold < 0.5


def _passing_people(rng, frames, z, people=3, size=12):
    """``frames`` with ``people`` square bodies of ``size`` pixels a frame at random
    places, each a surface 0.5-1.5 m nearer than the scene, and a fifth of their rim
    pixels thrown halfway (the flying pixels of a depth edge)."""
    out = frames.copy()
    H, W = z.shape
    for t in range(len(frames)):
        for _ in range(people):
            r, c = rng.integers(0, H - size), rng.integers(0, W - size)
            lift = rng.uniform(0.5, 1.5)
            body = np.zeros((H, W), bool)
            body[r:r + size, c:c + size] = True
            rim = np.zeros((H, W), bool)
            rim[max(r - 1, 0):r + size + 1, max(c - 1, 0):c + size + 1] = True
            rim &= ~body & (rng.random((H, W)) < 0.2)
            out[t] = np.where(body, z - lift, np.where(rim, z - lift / 2, out[t]))
    return out


@pytest.mark.parametrize("seed", [5, 6, 7])
def test_fit_margin_ignores_people_passing(seed, monkeypatch):
    # 30 frames, three people a frame: nine pixels in ten see someone at least once
    # (all of them in under half of the frames, so they stay static), so a pixel's
    # 99 % quantile of its 30 readings is mostly a person's body
    rng = np.random.default_rng(seed)
    frames, z = _stack(rng, 0.002, 0.0025, T=30, people=0.0)
    frames = _passing_people(rng, frames, z)
    assert fit_sensor_noise(frames, z).fg_threshold < 0.02  # the sensor's: Gaussian
    # negative control: the same statistic over every reading takes the bodies
    monkeypatch.setattr(noise_fit, "blob_readings", np.zeros_like)
    assert fit_sensor_noise(frames, z).fg_threshold > 0.3


def test_fit_margin_keeps_a_speckled_sensors_errors_among_people():
    rng = np.random.default_rng(4)
    frames, z = _stack(rng, 0.002, 0.0025, people=0.0)
    blunder = rng.random(frames.shape) < 0.03
    frames = np.where(blunder, z - rng.uniform(0.2, 0.5, frames.shape), frames)
    alone = fit_sensor_noise(frames, z).fg_threshold
    crowded = fit_sensor_noise(_passing_people(rng, frames, z), z).fg_threshold
    # the people hide a fifth of the readings, so each pixel's quantile is of fewer
    # (0.08 against 0.11 here), far from a Gaussian sensor's < 0.02
    assert alone > 0.1 and crowded > 0.05 and abs(crowded - alone) < 0.05, (alone, crowded)


def test_too_little_data_gives_none():
    rng = np.random.default_rng(0)
    frames, z = _stack(rng, 0.002, 0.0025, T=3)
    assert fit_sensor_noise(frames, z) is None


def test_observation_model_uses_per_camera_noise():
    rig = make_rig(2, size=(40, 30), focal=30.0)
    pack = CameraPack(rig)
    empty = np.full(pack.n_pixels, 4.0)
    sensors = (SensorNoise(0.01, 0.002, 0.3), None)
    om = ObservationModel(sigma=0.05, noise_z2=0.001, sensor=sensors)
    depth = [np.full(c.shape, 4.0 - 0.39) for c in rig.cameras]
    obs = om.prepare(pack, depth, empty)
    a = slice(0, 1200)
    b = slice(1200, 2400)
    np.testing.assert_allclose(obs.weight[a], 1 / (0.05 ** 2 + (0.01 + 0.002 * 16) ** 2))
    np.testing.assert_allclose(obs.weight[b], 1 / (0.05 ** 2 + (0.001 * 16) ** 2))
    # camera 0: margin 0.3 + 3 * 0.042 > 0.39, background; camera 1: 0.1 + 0.048 < 0.39
    assert not obs.foreground[a].any() and obs.foreground[b].all()


def test_noise_at_reading_weighs_a_foreground_pixel_at_its_own_depth():
    """``noise_at_reading``: a foreground pixel's sensor noise is taken at the depth it
    reads (a person 1.5 m from the camera), not at the floor's behind it; background
    pixels and the foreground test are unchanged.  Control: by default both take the
    empty scene's depth."""
    rig = make_rig(1, size=(40, 30), focal=30.0)
    pack = CameraPack(rig)
    empty = np.full(pack.n_pixels, 4.0)
    depth = np.full(rig.cameras[0].shape, 4.0)
    depth[:15] = 1.5  # the top half reads a person
    sensors = (SensorNoise(0.0, 0.0166, 0.5),)
    on = ObservationModel(sigma=0.05, sensor=sensors, noise_at_reading=True)
    off = ObservationModel(sigma=0.05, sensor=sensors)
    a, b = (om.prepare(pack, [depth], empty) for om in (on, off))
    fg = np.zeros(pack.n_pixels, dtype=bool)
    fg[:600] = True
    np.testing.assert_array_equal(a.foreground, fg)
    np.testing.assert_array_equal(b.foreground, fg)
    np.testing.assert_allclose(a.weight[fg], 1 / (0.05 ** 2 + (0.0166 * 1.5 ** 2) ** 2))
    np.testing.assert_allclose(b.weight[fg], 1 / (0.05 ** 2 + (0.0166 * 16) ** 2))
    np.testing.assert_array_equal(a.weight[~fg], b.weight[~fg])
    np.testing.assert_allclose(a.weight[~fg], 1 / (0.05 ** 2 + (0.0166 * 16) ** 2))


def test_rig_noise_entry_fixes_the_curve(tmp_path):
    out = simulate(tmp_path / "rec", SimulationConfig(people=1, frames=12, cameras=2,
                                                      size=(94, 60), rgb=False), rng=0)
    rig_path = out / "rig.yaml"
    doc = yaml.safe_load(rig_path.read_text())
    doc["cameras"][0]["noise"] = {"a": 0.004, "b": 0.003}
    rig_path.write_text(yaml.safe_dump(doc))
    rec = load_recording(out)
    assert rec.rig[0].noise == (0.004, 0.003) and rec.rig[1].noise is None
    model = SceneModel.from_recording(rec)
    s0, s1 = model.observation_model.sensor
    assert (s0.a, s0.b) == (0.004, 0.003)
    # the other camera is fitted: the simulator's 0.002 + 0.0025 z^2
    assert abs(s1.sd(4.0) - (0.002 + 0.0025 * 16)) < 0.01
    doc["cameras"][0]["noise"] = {"a": -1, "b": 0.003}
    rig_path.write_text(yaml.safe_dump(doc))
    with pytest.raises(BayestrackError, match="noise.a"):
        load_rig(rig_path)


def test_noise_free_sensor_needs_no_estimate(tmp_path):
    out = simulate(tmp_path / "rec", SimulationConfig(people=1, frames=12, cameras=1,
                                                      size=(94, 60), rgb=False,
                                                      noise=DepthNoise.off()), rng=0)
    model = SceneModel.from_recording(load_recording(out),
                                      observation=ObservationModel(estimate_noise=False))
    assert model.observation_model.sensor is None


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_nanquantile_columns_is_numpys_to_the_last_bit(seed, dtype):
    # The noise fit and the background estimate take per-pixel quantiles of frame
    # stacks; numpy's own NaN-aware version loops over the pixels in Python.
    import warnings

    rng = np.random.default_rng(seed)
    T = (1, 2, 7, 60)[seed]
    x = (rng.normal(size=(T, 2000)) * rng.uniform(0.01, 3.0, 2000)).astype(dtype)
    x[rng.random(x.shape) < (0.0, 0.3, 0.7, 0.95)[seed]] = np.nan
    x[:, :3] = np.nan  # never measured
    for q in (0.0, 0.123, 0.5, 0.8, 0.99, 1.0):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            expected = np.nanquantile(x, q, axis=0)
        got = nanquantile_columns(x, q)
        assert got.dtype == expected.dtype
        assert np.array_equal(got, expected, equal_nan=True), q
    # negative control: another quantile is told apart
    assert not np.array_equal(nanquantile_columns(x, 0.5), nanquantile_columns(x, 0.6),
                              equal_nan=True) or T == 1


@pytest.fixture(scope="module")
def fitted_noise_errors(tmp_path_factory):
    """map's median error (m) on realistic recordings long enough for the noise to be
    fitted (5 people, 20 frames, 188 x 120, seeds 1-3): with map's model (the robust
    loss) and with the paper's Gaussian loss, the likelihood's noise taken at the
    empty scene's depth (the default) or, for the Gaussian, where a person on the ray
    would be, and each with the noise not fitted."""
    from scipy.optimize import linear_sum_assignment

    from bayestrack.inference.map_engine import MapEngine
    from bayestrack.methods import get_method

    folder = tmp_path_factory.mktemp("fitted")
    robust = get_method("map").default_settings().model.observation
    assert robust.loss == "robust"
    variants = {"default": robust,
                "default not fitted": dataclasses.replace(robust, estimate_noise=False),
                "gaussian": ObservationModel(),
                "gaussian person": ObservationModel(noise_depth="person"),
                "gaussian not fitted": ObservationModel(estimate_noise=False)}
    errors = {name: [] for name in variants}
    for seed in (1, 2, 3):
        rec = load_recording(simulate(folder / f"rec{seed}",
                                      SimulationConfig(people=5, frames=20, size=(188, 120),
                                                       rgb=False), rng=seed))
        gt = rec.ground_truth()
        for name, om in variants.items():
            model = SceneModel.from_recording(rec, observation=om)
            assert (model.observation_model.sensor is None) == name.endswith("not fitted")
            obs = [model.observe(rec.depth_frame(f)) for f in rec.frames]
            for f, est in zip(rec.frames, MapEngine(model).track(obs)):
                truth = gt[gt.frame == f][["x", "y"]].to_numpy()
                d = np.linalg.norm(truth[:, None] - est.positions[None], axis=2)
                i, j = linear_sum_assignment(d)
                errors[name] += list(d[i, j])
    return {name: float(np.median(e)) for name, e in errors.items()}


@pytest.mark.slow  # three realistic recordings of 20 frames, tracked five ways: ~100 s
def test_noise_at_a_persons_depth_costs_the_gaussian_loss_no_accuracy(fitted_noise_errors):
    """With the noise fitted and the paper's Gaussian loss, ``noise_depth="person"``
    keeps map's median error at what it is with the noise not fitted; the negative
    control, the empty scene's depth, lets the far side of a person's edge weigh less
    and the errors grow (median 2.2 against 1.3 cm; :class:`ObservationModel`)."""
    median = fitted_noise_errors
    assert median["gaussian person"] <= 1.15 * median["gaussian not fitted"], median
    assert median["gaussian"] >= 1.4 * median["gaussian person"], median


@pytest.mark.slow
def test_map_models_robust_loss_keeps_most_accuracy_with_the_fitted_noise(fitted_noise_errors):
    """The robust loss caps the far side of a person's edge whatever its noise, so
    with the noise fitted (the default) map's model keeps most of its accuracy; the
    paper's Gaussian loss, map's model before, is the negative control.  Measured
    median errors: 1.49 cm fitted against 1.27 not fitted (Gaussian: 2.29 against
    1.3)."""
    median = fitted_noise_errors
    assert median["default"] <= 1.3 * median["default not fitted"], median
    assert median["gaussian"] >= 1.4 * median["default"], median


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="issue 13, item 2: with the noise fitted from the "
                   "recording (the default) map's median error is 1.17 times what it is "
                   "without (1.7 with the Gaussian loss: the likelihood takes the noise at "
                   "the empty scene's depth)")
def test_the_default_fitted_noise_costs_map_no_accuracy(fitted_noise_errors):
    """Every engine uses the fitted noise by default (issue 13): it should cost map no
    accuracy against the noise not fitted."""
    median = fitted_noise_errors
    assert median["default"] <= 1.15 * median["default not fitted"], median
