import os
from pathlib import Path

import numpy as np
import pytest

from bayestrack.geometry import Area, Camera, Rig, look_at
from bayestrack.io.examples import DATA_VARIABLE, repository_data_dir

# CI installs the package from a wheel, which leaves the example recordings behind in
# the checkout these tests come from; point the package (and the CLI subprocesses the
# tests start) at them.
if (Path(__file__).resolve().parents[1] / "data").is_dir():
    os.environ.setdefault(DATA_VARIABLE, str(Path(__file__).resolve().parents[1] / "data"))


def _real_data_dir() -> Path:
    """$BAYESTRACK_SHARED_DATA, else the full recordings beside the project, else the
    repository's own copies (data/, with oak-topview trimmed to frames 200-319), so a
    fresh clone runs the real-recording tests too."""
    if os.environ.get("BAYESTRACK_SHARED_DATA"):
        return Path(os.environ["BAYESTRACK_SHARED_DATA"])
    beside = Path(__file__).resolve().parents[2] / "shared" / "data"
    if beside.is_dir():
        return beside
    return repository_data_dir() or beside


SHARED_DATA = _real_data_dir()
# The frames of oak-topview every copy has (the repository's trim); tests that use the
# recording pick from these so that they do the same with the full recording.
OAK_TRIM_FRAMES = range(200, 320)


def pytest_report_header(config):
    """Which real recordings the run reads: some claims are measured on the full
    oak-topview recording and skip on the repository's trimmed copy, so a run that
    found only the copy has not checked them."""
    depth = SHARED_DATA / "oak-topview" / "cam0" / "depth"
    if not depth.is_dir():
        return f"real recordings: none at {SHARED_DATA} (their tests skip)"
    full = sum(1 for _ in depth.glob("*.png")) > len(OAK_TRIM_FRAMES)
    return (f"real recordings: {SHARED_DATA} (oak-topview "
            f"{'full' if full else 'trimmed to frames 200-319: the full-recording tests skip'})")


@pytest.fixture
def shared_data():
    """The real recordings (see :func:`_real_data_dir`); tests using them skip without."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"real recordings not found at {SHARED_DATA}")
    return SHARED_DATA


def make_camera(name, eye, target, width=160, height=120, f=None, dist=None):
    f = f if f is not None else 0.66 * width
    K = np.array([[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1.0]])
    R, t = look_at(eye, target)
    return Camera(name, width, height, K, R, t, 0.001,
                  np.zeros(5) if dist is None else np.asarray(dist, float))


def overhead_rig(n_cameras=3, width=160, height=120, area=Area(0.0, 6.0, 0.0, 4.0)):
    """Cameras 3 m high at the area's edge, looking down at its middle, overlapping."""
    cx, cy = (area.xmin + area.xmax) / 2, (area.ymin + area.ymax) / 2
    cams = []
    for i in range(n_cameras):
        a = 2 * np.pi * i / n_cameras
        eye = [cx + 2.5 * np.cos(a), cy + 1.8 * np.sin(a), 3.0]
        cams.append(make_camera(f"cam{i}", eye, [cx - 0.5 * np.cos(a), cy - 0.4 * np.sin(a), 0],
                                width, height))
    return Rig(tuple(cams), area, 10.0)


@pytest.fixture
def small_rig():
    return overhead_rig()


def register_rows_method(name: str, rows_of, description: str = "a test stand-in"):
    """Register a stand-in method from a generator ``rows_of(rec, frames, people, rng)``
    of ``(frame, rows)`` pairs (rows: dicts with ``id, x, y`` and optionally ``score``),
    behind the same generic adapter as the real engines."""
    from dataclasses import dataclass

    from bayestrack.inference.base import FrameEstimate
    from bayestrack.methods import Method, register

    @dataclass(frozen=True)
    class NoSettings:
        pass

    class RowsEngine:
        def __init__(self, rec, config=NoSettings(), rng=None):
            self.rec, self.rng = rec, rng

        def run(self, frames, people=None):
            for frame, rows in rows_of(self.rec, frames, people, self.rng):
                xy = np.array([[r["x"], r["y"]] for r in rows], dtype=float).reshape(-1, 2)
                yield FrameEstimate(frame, xy, [r["id"] for r in rows],
                                    np.zeros((len(rows), 2, 2)),
                                    [r.get("score", 1.0) for r in rows])

    return register(Method(name, description, engine=RowsEngine, config=NoSettings,
                           uses_model=False))


def pooled_coverage(runs) -> dict:
    """``evaluate``'s ellipse coverage and mean NEES (the dicts of
    :func:`~bayestrack.eval.evaluate_tracks`) pooled over the runs' matches."""
    n = np.array([m["num_calibration_pairs"] for m in runs], float)
    return {"num_calibration_pairs": int(n.sum()),
            **{k: float(np.average([m[k] for m in runs], weights=n))
               for k in ("ellipse_coverage_50", "ellipse_coverage_90", "mean_nees")}}


def assert_in_the_issues_bands(coverage: dict, pairs: int) -> None:
    """Issue 13's bands for a reported covariance: its 90 % ellipses hold 0.85-0.95 of
    at least ``pairs`` matched people, its 50 % ones 0.42-0.58 (``coverage`` as
    :func:`pooled_coverage` gives it)."""
    assert coverage["num_calibration_pairs"] >= pairs, coverage
    assert 0.85 <= coverage["ellipse_coverage_90"] <= 0.95, coverage
    assert 0.42 <= coverage["ellipse_coverage_50"] <= 0.58, coverage


def command_line_coverage(method: str, folder: Path, seeds, scales=(1.0,),
                          frames: int = 20) -> dict:
    """:func:`pooled_coverage` of ``method``'s tracks as ``track`` and ``evaluate``
    make them on realistic recordings at the simulator's defaults (5 people, ``frames``
    frames; written and read, so the sensor noise is fitted), one per seed, with the
    reported covariances scaled by each of ``scales`` (the key of each result)."""
    import pandas as pd

    from bayestrack.eval import evaluate_tracks
    from bayestrack.io import load_recording
    from bayestrack.methods import get_method
    from bayestrack.sim import SimulationConfig, simulate

    runs = {scale: [] for scale in scales}
    for seed in seeds:
        simulate(folder / f"r{seed}", SimulationConfig(people=5, frames=frames), rng=seed)
        rec = load_recording(folder / f"r{seed}")
        tracks = pd.DataFrame([{"frame": f, **r} for f, rows in
                               get_method(method).track(rec, rec.frames, rng=seed)
                               for r in rows])
        for scale in scales:
            scaled = tracks.assign(**{k: tracks[k] * scale for k in ("sxx", "sxy", "syy")})
            runs[scale].append(evaluate_tracks(rec.ground_truth(), scaled, frames=rec.frames))
    return {scale: pooled_coverage(r) for scale, r in runs.items()}


def run_cli(argv, capsys) -> tuple[int, list[str]]:
    """Exit status and stderr lines of one ``bayestrack`` command line (argparse's own
    usage errors exit too); no traceback may reach the user."""
    from bayestrack.cli import main

    try:
        code = main([str(a) for a in argv])
    except SystemExit as exc:
        code = exc.code
    err = capsys.readouterr().err.strip().splitlines()
    assert not any("Traceback" in line for line in err)
    return code, err


def snapshot(folder) -> dict:
    """Every file below ``folder`` and its bytes: equal snapshots mean nothing was lost
    or changed."""
    return {p: p.read_bytes() for p in sorted(Path(folder).rglob("*")) if p.is_file()}


def reference_rig():
    """The speed issues' reference rig (benchmarks/common.py): three cameras 3 m up at
    the edge of a 6 x 4 m area, 376 x 240."""
    K = np.array([[250.0, 0, 187.5], [0, 250.0, 119.5], [0, 0, 1]])
    cams = []
    for i in range(3):
        a = 2 * np.pi * i / 3
        R, t = look_at([3 + 2.5 * np.cos(a), 2 + 1.8 * np.sin(a), 3.0],
                       [3 - 0.5 * np.cos(a), 2 - 0.4 * np.sin(a), 0.0])
        cams.append(Camera(f"cam{i}", 376, 240, K, R, t))
    return Rig(tuple(cams), Area(0.0, 6.0, 0.0, 4.0), 10.0)
