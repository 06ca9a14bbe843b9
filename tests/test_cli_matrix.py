"""One command-line run per (command, method) pair, on a tiny simulated recording.

Every method runs with few steps/particles (its own settings, by --set) so that the whole matrix stays fast; what is tested
is that each command works with each method end to end (exit 0, a table of the
right kind, its sidecar, nothing left behind), not the methods' accuracy.
"""
import json
import pytest

from bayestrack.cli import main
from bayestrack.eval import read_result
from bayestrack.io.sidecar import read_sidecar
from bayestrack.sim import SimulationConfig, simulate

METHODS = ("map", "batch", "rjmcmc", "ensemble", "pf", "pointcloud")
_RJ = {"n_chains": 1, "burn_in": 60, "warm_burn_in": 30, "n_draws": 10, "thin": 1}
# Few steps and particles, by the command line's own --set, so the matrix stays fast.
_FAST = {"map": {"engine.dogleg.max_iterations": 5},
         "batch": {"engine.dogleg.max_iterations": 5},
         "rjmcmc": {f"engine.{k}": v for k, v in _RJ.items()},
         "ensemble": {"engine.sampler.burn_in": 20, "engine.sampler.n_steps": 20},
         "pf": {"engine.filter.n_particles": 16},
         # Three frames at 10 fps: a track must be confirmed within them to be reported.
         "pointcloud": {"engine.manager.confirm_time": 0.1}}


def _fast(method: str) -> list[str]:
    return [a for k, v in _FAST[method].items() for a in ("--set", f"{k}={v}")]


@pytest.fixture(scope="module")
def rec(tmp_path_factory):
    path = tmp_path_factory.mktemp("matrix") / "rec"
    simulate(path, SimulationConfig(people=2, frames=3, cameras=2, size=(64, 40)), rng=11)
    return path


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    return {"dir": tmp_path_factory.mktemp("matrix-out")}


def _run(argv, capsys) -> tuple[int, str]:
    code = main([str(a) for a in argv])
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return code, err


def _check_table(out, command, method, kind):
    found, df = read_result(out)
    assert found == kind
    assert set(df["frame"]) <= {0, 1, 2}
    meta = read_sidecar(out)
    assert meta["command"] == command and meta["method"] == method
    assert meta["frames"]["list"] == [0, 1, 2] and meta["complete"] is True
    assert not out.with_name(out.name + ".partial").exists()
    assert not out.with_name(out.name + ".lock").exists()
    return df


def test_info(rec, capsys):
    code, _ = _run(["info", rec], capsys)
    assert code == 0


def test_simulate(tmp_path, capsys):
    code, _ = _run(["simulate", tmp_path / "s", "--people", 1, "--frames", 2, "--cameras", 1,
                    "--size", "32x24", "--seed", 3], capsys)
    assert code == 0 and (tmp_path / "s" / "rig.yaml").is_file()


@pytest.mark.parametrize("method", METHODS)
def test_detect(method, rec, tmp_path, capsys):
    out = tmp_path / "det.csv"
    code, err = _run(["detect", rec, "--method", method, "--out", out, *_fast(method)], capsys)
    assert code == 0, err
    _check_table(out, "detect", method, "detections")


def _tracks(method, rec, results, capsys):
    out = results["dir"] / f"{method}.csv"
    if not out.exists():
        code, err = _run(["track", rec, "--method", method, "--out", out, *_fast(method)], capsys)
        assert code == 0, err
    return out


@pytest.mark.parametrize("method", METHODS)
def test_track(method, rec, results, capsys):
    df = _check_table(_tracks(method, rec, results, capsys), "track", method, "tracks")
    assert len(df)  # two people stand in the room: somebody is found


@pytest.mark.parametrize("method", METHODS)
def test_count(method, rec, tmp_path, capsys):
    out = tmp_path / "counts.csv"
    code, err = _run(["count", rec, "--method", method, "--out", out, *_fast(method)], capsys)
    assert code == 0, err
    df = _check_table(out, "count", method, "counts")
    assert sorted(df["frame"]) == [0, 1, 2]


@pytest.mark.parametrize("method", METHODS)
def test_evaluate(method, rec, results, capsys):
    out = _tracks(method, rec, results, capsys)
    code = main(["evaluate", str(rec), str(out), "--json"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    metrics = json.loads(captured.out)
    assert metrics["kind"] == "tracks" and metrics["num_frames"] == 3
    assert metrics["num_unknown_frames"] == 0 and 0 <= metrics["recall"] <= 1


@pytest.mark.parametrize("method", METHODS)
def test_compare(method, rec, tmp_path, capsys):
    out = tmp_path / "cmp"
    code, err = _run(["compare", rec, "--methods", method, "--serial", "--out", out,
                    *_fast(method)], capsys)
    assert code == 0, err
    table = (out / "table.csv").read_text()
    assert method in table and "ok" in table
