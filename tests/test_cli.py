"""The command line: exit codes, one-line errors, frame-by-frame output, --resume."""
import subprocess
import sys
from dataclasses import dataclass

import numpy as np
import pandas as pd
import pytest
import yaml

from bayestrack.cli import main
from bayestrack.inference.base import FrameEstimate
from bayestrack.methods import Method, register
from bayestrack.sim import SimulationConfig, simulate


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    path = tmp_path_factory.mktemp("cli") / "rec"
    simulate(path, SimulationConfig(people=2, frames=12, cameras=2, size=(94, 60)), rng=5)
    return path


_FAIL_AT = {"frame": None}  # set by a test to interrupt the stand-in at that frame


@dataclass(frozen=True)
class NoiseConfig:
    sigma: float = 0.02
    fail_at: int | None = None


class NoisyTruth:
    """A stateful stand-in engine: positions are truth plus noise that depends on the
    frames seen so far, so a resumed run must replay to match."""

    def __init__(self, rec, config=NoiseConfig(), rng=None):
        self.rec, self.config, self.rng = rec, config, rng

    def run(self, frames, people=None):
        gt = self.rec.ground_truth()
        for frame in frames:
            fail_at = self.config.fail_at if self.config.fail_at is not None \
                else _FAIL_AT["frame"]
            if frame == fail_at:
                raise KeyboardInterrupt
            rows = gt[gt["frame"] == frame]
            noise = self.rng.normal(0, self.config.sigma, (len(rows), 2))
            xy = rows[["x", "y"]].to_numpy() + noise
            yield FrameEstimate(frame, xy, rows["id"].to_numpy(), np.zeros((len(xy), 2, 2)),
                                np.full(len(xy), 0.9))


register(Method("cli-truth", "ground truth plus noise", engine=NoisyTruth, config=NoiseConfig,
                uses_model=False))


def test_info_clean_and_broken(recording, tmp_path, capsys):
    assert main(["info", str(recording)]) == 0
    assert "problems: none" in capsys.readouterr().out
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "rig.yaml").write_text(yaml.safe_dump({"fps": 0, "cameras": []}))
    assert main(["info", str(broken)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3  # fps, area, cameras: every problem, one line each
    assert all(str(broken / "rig.yaml") in line for line in err)


@pytest.mark.parametrize("argv", [
    ["track", "{missing}", "--method", "cli-truth", "--out", "{out}"],
    ["track", "{rec}", "--method", "no-such-method", "--out", "{out}"],
    ["track", "{rec}", "--method", "cli-truth", "--frames", "50:60", "--out", "{out}"],
    ["detect", "{rec}", "--method", "cli-truth", "--frames", "x", "--out", "{out}"],
    ["evaluate", "{rec}", "{missing}"],
    ["simulate", "{out}", "--frames", "-1"],
    ["track", "{rec}", "--out", "{out}"],
])
def test_bad_input_exits_2_with_one_line(recording, tmp_path, capsys, argv):
    subs = {"rec": str(recording), "missing": str(tmp_path / "nope"),
            "out": str(tmp_path / "out.csv")}
    code = None
    try:
        code = main([a.format(**subs) for a in argv])
    except SystemExit as exc:  # argparse's own usage errors
        code = exc.code
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert "Traceback" not in "\n".join(err)
    assert 1 <= len([line for line in err if "error" in line or ":" in line]) <= 3


def test_track_count_detect_write_tables(recording, tmp_path):
    out = tmp_path / "tracks.csv"
    assert main(["track", str(recording), "--method", "cli-truth", "--out", str(out)]) == 0
    tracks = pd.read_csv(out)
    assert list(tracks.columns) == ["frame", "id", "x", "y", "sxx", "sxy", "syy", "score",
                                    "height", "sh"]
    assert sorted(tracks["frame"].unique()) == list(range(12))
    counts = tmp_path / "counts.csv"
    assert main(["count", str(recording), "--method", "cli-truth", "--out", str(counts)]) == 0
    assert pd.read_csv(counts)["n"].tolist() == tracks.groupby("frame").size().tolist()
    det = tmp_path / "det.csv"
    assert main(["detect", str(recording), "--method", "cli-truth", "--frames", "3:5",
                 "--out", str(det)]) == 0
    d = pd.read_csv(det)
    assert list(d.columns) == ["frame", "x", "y", "score", "height"]
    assert set(d["frame"]) == {3, 4, 5}


def test_a_command_opens_its_recording_once(recording, tmp_path, monkeypatch):
    """Choosing the method's defaults (fixed or moving rig) and running the command
    share one opened recording: opening checks every file's header."""
    import bayestrack.cli.common as common

    opened = []

    def counting(path, odometry=None):
        opened.append(path)
        return load_recording(path, odometry=odometry)

    load_recording = common.load_recording
    import bayestrack.io

    monkeypatch.setattr(common, "load_recording", counting)
    monkeypatch.setattr(bayestrack.io, "load_recording", counting)
    out = tmp_path / "tracks.csv"
    assert main(["track", str(recording), "--method", "cli-truth", "--frames", "0:1",
                 "--out", str(out)]) == 0
    assert len(opened) == 1, opened


def test_interrupted_track_leaves_valid_table_and_resume_matches(recording, tmp_path,
                                                                 monkeypatch):
    full = tmp_path / "full.csv"
    assert main(["track", str(recording), "--method", "cli-truth", "--seed", "3",
                 "--out", str(full)]) == 0
    part = tmp_path / "part.csv"
    part.write_text("an earlier result\n")
    monkeypatch.setitem(_FAIL_AT, "frame", 7)
    assert main(["track", str(recording), "--method", "cli-truth", "--seed", "3",
                 "--out", str(part)]) == 130
    assert part.read_text() == "an earlier result\n"  # the earlier OUT is untouched
    partial = tmp_path / "part.csv.partial"
    done = pd.read_csv(partial)  # a valid table of the frames finished
    assert done["frame"].max() == 6
    assert not (tmp_path / "part.csv.lock").exists()
    with open(partial, "a") as fh:  # and a torn last line, as a crash mid-write leaves
        fh.write("6,0,1.2")
    monkeypatch.setitem(_FAIL_AT, "frame", None)
    assert main(["track", str(recording), "--method", "cli-truth", "--seed", "3",
                 "--out", str(part), "--resume"]) == 0
    assert part.read_text() == full.read_text()
    assert not partial.exists()


def test_console_script_runs_without_traceback(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "bayestrack", "info", str(tmp_path)],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and "rig.yaml" in proc.stderr
