"""The engine protocol (issue 14): every engine is built from (model, config, rng) and
yields one FrameEstimate per frame, through one generic method adapter; the README's
Python example runs with every engine."""
import importlib.util
import re
from pathlib import Path

import numpy as np
import pytest

from bayestrack.inference.base import Engine, FrameEstimate, Posterior
from bayestrack.io import load_recording
from bayestrack.methods import count_row, get_method
from bayestrack.sim import SimulationConfig, simulate

# Short runs: these tests check the contract, the engines' own tests check accuracy.
FAST = {
    "map": {},
    "batch": {"engine.sweeps": 1},
    "rjmcmc": {"engine.n_chains": 2, "engine.burn_in": 300, "engine.warm_burn_in": 100,
               "engine.n_draws": 20, "engine.thin": 2},
    "ensemble": {"engine.sampler.burn_in": 20, "engine.sampler.n_steps": 20},
    "pf": {"engine.n_particles": 16},
}
README = Path(__file__).resolve().parent.parent / "README.md"


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    out = tmp_path_factory.mktemp("protocol") / "rec"
    simulate(out, SimulationConfig(people=2, frames=3, cameras=2, size=(94, 60), rgb=False),
             rng=3)
    return load_recording(out)


def _close_to_truth(rec, frame, positions, tol=0.3):
    gt = rec.ground_truth()
    truth = gt[gt.frame == frame][["x", "y"]].to_numpy()
    if not len(positions):
        return False
    d = np.hypot(*(truth[:, None] - positions[None]).transpose(2, 0, 1))
    return bool(np.all(d.min(axis=1) < tol))


@pytest.mark.parametrize("name", list(FAST))
def test_every_engine_yields_frame_estimates(name, recording):
    method = get_method(name)
    settings = method.settings(**FAST[name])
    engine = method.build(recording, settings, rng=0)
    assert isinstance(engine, Engine)
    assert type(engine) is method.engine
    estimates = list(engine.run(recording.frames))
    assert [e.frame for e in estimates] == recording.frames
    assert all(isinstance(e, FrameEstimate) for e in estimates)
    for e in estimates:
        assert e.positions.shape == (e.n, 2) and e.covariances.shape == (e.n, 2, 2)
        assert np.all(np.isfinite(e.positions))
    # the engines see the people (a contract test, not an accuracy one: 30 cm)
    assert sum(_close_to_truth(recording, e.frame, e.positions) for e in estimates) >= 2
    # the generic adapter's rows are the estimates' rows, from the same seed
    rows = list(method.track(recording, recording.frames, rng=0, settings=settings))
    assert [r for _, r in rows] == [e.track_rows() for e in estimates]


def test_samplers_fill_the_posterior(recording):
    rj = get_method("rjmcmc")
    est = next(iter(rj.build(recording, rj.settings(**FAST["rjmcmc"]), 1).run(
        recording.frames[:1])))
    post = est.posterior
    assert isinstance(post, Posterior)
    assert post.count_probs.sum() == pytest.approx(1.0)
    assert len(post.samples) == 2 * 20
    assert {"rhat", "ess", "acceptance"} <= set(post.diagnostics)
    assert count_row(est)["n"] == post.mode == int(np.argmax(post.count_probs))
    ens = get_method("ensemble")
    est = next(iter(ens.build(recording, ens.settings(**FAST["ensemble"]), 1).run(
        recording.frames[:1], people=2)))
    assert est.n == 2 and 0 < est.posterior.diagnostics["acceptance"] < 1
    assert np.array(est.posterior.samples).shape[1:] == (2, 3)  # x, y and height
    if importlib.util.find_spec("arviz") is not None:
        idata = est.posterior.to_inference_data()
        assert idata.posterior["x"].shape == (1, len(est.posterior.samples), 2)
        assert np.allclose(idata.posterior["x"].mean(("chain", "draw")), est.positions[:, 0])
    # a MAP engine has no posterior part, and its count is its number of people
    m = get_method("map").build(recording)
    est = next(iter(m.run(recording.frames[:1])))
    assert est.posterior is None and count_row(est) == {"n": est.n, "p": None}


def _readme_example() -> str:
    text = README.read_text()
    section = text.split("## From Python", 1)[1]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


def test_readme_example_has_five_lines_and_one_engine_name():
    code = _readme_example()
    assert len(code.strip().splitlines()) <= 6
    assert len(re.findall(r"\w+Adapter as Engine", code)) == 1


@pytest.mark.parametrize("adapter", ["MapAdapter", "BatchAdapter", "RJMCMCAdapter",
                                     "ParticleFilterAdapter"])
def test_readme_example_runs_with_every_engine(adapter, recording, capsys):
    """Changing the engine is changing one name: the README's code, with its
    recording replaced by a tiny one (two frames), runs with each engine."""
    code = _readme_example().replace('"office-3cams"', repr(str(recording.path)))
    code = code.replace("rec.frames", "rec.frames[:2]")
    code = re.sub(r"\w+Adapter as Engine", f"{adapter} as Engine", code)
    exec(compile(code, "README.md", "exec"), {})
    lines = capsys.readouterr().out.strip().splitlines()
    assert [int(line.split()[0]) for line in lines] == recording.frames[:2]
