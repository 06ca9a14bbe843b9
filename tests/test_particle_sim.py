"""The ``pf`` tracker on small simulated scenes (3 cameras at 188x120, the likelihood
at 94x60): identities through crossings and occlusion, a person standing still,
people entering and leaving (with and without model mismatch), and a camera that
stops delivering frames halfway.  Figures are pooled over several seeds (CLEAR MOT
over all sequences together), with the default 64 particles per person."""
from __future__ import annotations

import shutil
import warnings

import numpy as np
import pandas as pd
import pytest

from bayestrack.errors import DropoutWarning, UsageError
from bayestrack.eval import evaluate_tracks
from bayestrack.inference.particle import ParticleFilterConfig, ParticleTracker
from bayestrack.io import load_recording
from bayestrack.methods import get_method
from bayestrack.sim import SimulationConfig, build_scene, simulate
from bayestrack.sim.motion import Trajectories
from bayestrack.sim.simulator import SimulatedScene
from conftest import assert_in_the_issues_bands, pooled_coverage

SIZE = (188, 120)
COLUMNS = ["frame", "id", "x", "y", "sxx", "sxy", "syy", "score"]


def base_config(**kwargs):
    return SimulationConfig(**{"cameras": 3, "size": SIZE, "rgb": False, **kwargs})


def scripted_scene(paths: np.ndarray, cameras=None, seed=0) -> SimulatedScene:
    """A scene whose people follow ``paths`` (T, n, 2) exactly, in the simulator's
    room, rig and sensor noise."""
    scene = build_scene(base_config(people=0, frames=1), rng=seed)
    rig = scene.rig if cameras is None else scene.rig.subset([f"cam{i}" for i in cameras])
    T, n, _ = paths.shape
    vel = np.gradient(paths, axis=0) * rig.fps
    traj = Trajectories(rig.fps, list(paths), [np.arange(n)] * T, list(vel),
                        np.tile([0.2, 1.5, 0.12], (n, 1)))
    return SimulatedScene(rig, scene.room, traj, np.zeros((n, 3, 3)), scene.noise, rgb=False,
                          rng=np.random.default_rng(seed + 1))


def run(scene, seed, drop=None, **config):
    """Track every frame of an in-memory scene; the tracks table and the tracker.
    ``drop`` = (camera index, first frame index) removes that camera from then on."""
    bgs = [scene.background_measurement(i) for i in range(len(scene.rig))]
    tracker = ParticleTracker(scene.rig, bgs, ParticleFilterConfig(**config), rng=seed)
    rows = []
    for t in range(len(scene.trajectories)):
        depths = list(scene.render(t).depth)
        if drop is not None and t >= drop[1]:
            depths[drop[0]] = None
        rows += [{"frame": scene.first_frame + t, **r}
                 for r in tracker.step(scene.first_frame + t, depths)]
    return pd.DataFrame(rows, columns=COLUMNS), tracker


def ids_of(tracks, gt):
    """For each true id, the set of track ids matched to it (within 0.5 m)."""
    out: dict[int, set] = {}
    for f, g in gt.groupby("frame"):
        h = tracks[tracks.frame == f]
        for _, p in g.iterrows():
            if len(h):
                d = np.hypot(h.x - p.x, h.y - p.y).to_numpy()
                if d.min() < 0.5:
                    out.setdefault(int(p.id), set()).add(int(h.id.iloc[int(np.argmin(d))]))
                    continue
            out.setdefault(int(p.id), set()).add(-1)
    return out


def pooled(results):
    """CLEAR MOT over several sequences together, and the worst IDF1."""
    s = {k: sum(r[k] for r in results) for k in
         ("num_misses", "num_false_positives", "num_switches", "num_objects", "num_matches")}
    mota = 1 - (s["num_misses"] + s["num_false_positives"] + s["num_switches"]) / s["num_objects"]
    scored = [r for r in results if r["num_objects"] > 0]
    idf1 = np.average([r["idf1"] for r in scored], weights=[r["num_objects"] for r in scored])
    return mota, idf1, s


# -- identities ------------------------------------------------------------------
@pytest.mark.parametrize("seed", [0, 1])
def test_two_people_passing_each_other_keep_their_identities(seed):
    T = 40
    s = np.linspace(0, 1, T)[:, None]
    a = np.column_stack([1.2 + 3.6 * s[:, 0], np.full(T, 1.75)])
    b = np.column_stack([4.8 - 3.6 * s[:, 0], np.full(T, 2.3)])  # 0.55 m apart when level
    scene = scripted_scene(np.stack([a, b], axis=1), seed=seed)
    tracks, tracker = run(scene, seed)
    gt = scene.ground_truth()
    matched = ids_of(tracks, gt)
    # each person has one identity, in every frame, and not the other's
    assert all(len(v) == 1 and -1 not in v for v in matched.values()), matched
    assert matched[0] != matched[1]
    m = evaluate_tracks(gt, tracks)
    assert m["num_switches"] == 0 and m["mota"] >= 0.95
    assert m["motp"] < 0.1


@pytest.mark.parametrize("seed", [0, 1])
def test_identity_survives_occlusion_by_another_person(seed):
    """One camera; B walks right behind A (seen from the camera) for several frames."""
    T = 40
    s = np.linspace(0, 1, T)
    cam = build_scene(base_config(people=0, frames=1), rng=0).rig.cameras[0].center[:2]
    a = np.tile([2.2, 2.0], (T, 1))
    direction = (a[0] - cam) / np.linalg.norm(a[0] - cam)
    side = np.array([-direction[1], direction[0]])
    b = a[0] + 0.6 * direction + np.outer(1.6 * s - 0.8, side)  # crosses behind A
    scene = scripted_scene(np.stack([a, b], axis=1), cameras=[0], seed=seed)
    hidden = []
    for t in range(T):
        ids = scene.render(t, noise=scene.noise).ids[0]
        hidden.append((ids == 1).sum())
    hidden = np.array(hidden)
    # the test is meaningful: B loses most of its pixels for several frames
    assert (hidden < 0.35 * np.median(hidden)).sum() >= 4
    tracks, tracker = run(scene, seed)
    gt = scene.ground_truth()
    matched = ids_of(tracks, gt)
    assert all(len(v - {-1}) == 1 for v in matched.values()), matched
    m = evaluate_tracks(gt, tracks)
    assert m["num_switches"] == 0 and m["idf1"] >= 0.9 and m["mota"] >= 0.85


@pytest.mark.parametrize("seed", [0, 1])
def test_person_standing_still_is_tracked_throughout(seed):
    T = 40
    still = np.tile([3.0, 2.0], (T, 1))
    s = np.linspace(0, 1, T)
    walker = np.column_stack([1.0 + 4.0 * s, 1.0 + 0.5 * s])
    scene = scripted_scene(np.stack([still, walker], axis=1), seed=seed)
    tracks, tracker = run(scene, seed)
    gt = scene.ground_truth()
    mine = ids_of(tracks, gt)[0]
    assert len(mine) == 1 and -1 not in mine  # one id, found in every frame
    t0 = tracks[tracks.id == next(iter(mine))]
    assert len(t0) == T and np.hypot(t0.x - 3.0, t0.y - 2.0).max() < 0.1
    assert t0.score.iloc[0] >= 0.5 and t0.score.iloc[2:].min() > 0.99


# -- figures ---------------------------------------------------------------------
def enter_leave_results(seeds, mismatch=False, ideal=False):
    results = []
    for seed in seeds:
        scene = build_scene(base_config(people=2 + (2 * seed) % 7, frames=80, enter_leave=True,
                                        mismatch=mismatch, ideal=ideal), rng=seed)
        tracks, tracker = run(scene, seed)
        results.append(evaluate_tracks(scene.ground_truth(), tracks, frames=scene.frames))
    return results


#: The realistic simulator's people (articulated bodies, children): found with pf's
#: girth (issue 13; before it, children were born and deleted again, MOTA 0.82).
REALISTIC = pytest.param(False, marks=pytest.mark.slow)


@pytest.mark.parametrize("ideal", [True, REALISTIC])
def test_people_entering_and_leaving(ideal):
    results = enter_leave_results(range(8), ideal=ideal)
    mota, idf1, s = pooled(results)
    print("MOTA", mota, "IDF1", idf1, s)
    assert s["num_objects"] > 1000
    assert mota >= 0.95
    assert idf1 >= 0.9
    assert s["num_switches"] <= s["num_matches"] / 100


def test_people_entering_and_leaving_under_model_mismatch():
    results = enter_leave_results(range(8, 14), mismatch=True)
    mota, idf1, s = pooled(results)
    print("MOTA", mota, "IDF1", idf1, s)
    assert s["num_objects"] > 800
    assert mota >= 0.9


@pytest.mark.parametrize("ideal", [True, REALISTIC])
def test_camera_stopping_halfway_costs_little(tmp_path, ideal):
    """Simulate recordings, delete one camera's depth files from the middle on, and
    run the registered method on both versions of each."""
    method = get_method("pf")
    full, dropped = [], []
    # seed 1's realistic recording has nobody inside the area, so it scored nothing
    for seed in (0, 2, 3):
        out = tmp_path / f"rec{seed}"
        cfg = base_config(people=5, frames=40, enter_leave=True, ideal=ideal)
        simulate(out, cfg, rng=seed)
        for variant, store in (("full", full), ("dropped", dropped)):
            if variant == "dropped":
                for f in range(20, 40):
                    (out / "cam1" / "depth" / f"{f:06d}.png").unlink()
            rec = load_recording(out)
            if seed == 0 and variant == "full":
                with pytest.raises(UsageError):
                    list(method.track(rec, rec.frames[:1], bogus=1))
                capped = list(method.track(rec, rec.frames[:6], people=1, rng=0))
                assert max(len(rows) for _, rows in capped) == 1
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                rows = [{"frame": f, **r} for f, rs in method.track(rec, rec.frames, rng=seed)
                        for r in rs]
            n_warn = sum(issubclass(w.category, DropoutWarning) for w in caught)
            assert n_warn == (20 if variant == "dropped" else 0)
            tracks = pd.DataFrame(rows, columns=COLUMNS)
            assert set(tracks.columns) >= {"id", "x", "y", "sxx", "sxy", "syy", "score"}
            assert tracks.score.between(0, 1).all()
            store.append(evaluate_tracks(rec.ground_truth(), tracks, frames=rec.frames))
        shutil.rmtree(out)
    m_full, _, _ = pooled(full)
    m_drop, _, _ = pooled(dropped)
    print("full", m_full, "dropped", m_drop)
    assert m_full >= 0.9
    assert m_drop >= m_full - 0.05


def _band_bodies(lo, hi):
    """Simulated bodies whose height (top of the head) is uniform in about [lo, hi]."""
    from bayestrack.sim import BodyVariation

    return BodyVariation(mismatch=True, mismatch_height=(lo - 0.22, hi - 0.22),
                         mismatch_head=(0.105, 0.115), mismatch_radius=(0.18, 0.22),
                         mismatch_min_offset=(0.0, 0.0))


@pytest.mark.parametrize("band,seed,ideal", [
    ((1.1, 1.4), 1, True), ((1.1, 1.4), 1, False),
    ((1.85, 2.0), 2, True), ((1.85, 2.0), 2, False)],
    ids=["child-ideal", "child-realistic", "tall-ideal", "tall-realistic"])
def test_particles_carry_heights(band, seed, ideal):
    """Children and tall people (issue 19): every particle carries the person's
    height, so the filter finds them all once confirmed and reports their heights to
    a few centimetres (``height``, ``sh`` columns)."""
    scene = build_scene(base_config(people=3, frames=8, bodies=_band_bodies(*band),
                                    ideal=ideal), rng=seed)
    bgs = [scene.background_measurement(i) for i in range(len(scene.rig))]
    tracker = ParticleTracker(scene.rig, bgs, ParticleFilterConfig(), rng=seed)
    rows = []
    for t in range(8):
        rows += [{"frame": t, **r} for r in tracker.step(t, list(scene.render(t).depth))]
    tracks = pd.DataFrame(rows)
    assert {"height", "sh"} <= set(tracks.columns) and (tracks["sh"] > 0).all()
    m = evaluate_tracks(scene.ground_truth(), tracks, frames=range(3, 8))
    band_key = "recall_height_lt_1.3" if band[1] < 1.5 else "recall_height_ge_1.9"
    covered = [k for k in m if k.startswith("recall_height_") and m[f"num_{k[7:]}"] > 0]
    assert all(m[k] >= 0.95 for k in covered), {k: m[k] for k in covered}
    assert band_key in covered or m["num_height_1.3_1.6"] + m["num_height_1.6_1.9"] > 0
    assert m["height_error_median"] <= 0.05


def _ghost_in_cabinet(**config):
    """A person placed in the room's cabinet of an empty scene; its scores over 10
    frames and its track."""
    scene = build_scene(base_config(people=0, frames=10), rng=0)
    cabinet = next(b for b in scene.room.furniture if b.name == "cabinet")
    assert cabinet.hi[2] > 1.75  # taller than the model's person: hidden in every view
    centre = (np.asarray(cabinet.lo[:2]) + np.asarray(cabinet.hi[:2])) / 2
    bgs = [scene.background_measurement(i) for i in range(len(scene.rig))]
    tracker = ParticleTracker(scene.rig, bgs, ParticleFilterConfig(max_births=0, **config),
                              rng=0)
    ghost = tracker.filter.add_target([*centre, 0.0, 0.0], np.diag([1e-4] * 4))
    scores = []
    for t in range(10):
        tracker.step(t, list(scene.render(t).depth))
        scores.append(ghost.score)
    return scores, ghost


def test_a_track_inside_furniture_is_not_kept():
    """A person no camera could see even with nobody else in the scene (inside the
    cabinet, hidden in every view) is not kept as one hidden by others is: it
    survives as one outside the area and is deleted within a few frames; before,
    its factor of one kept such a ghost for 56 frames of a realistic scene (issue
    13)."""
    scores, ghost = _ghost_in_cabinet()
    assert not ghost.filter.seeable
    assert ghost.state.name == "DELETED", scores
    # negative control: surviving there as anywhere else in the area keeps the ghost
    scores, ghost = _ghost_in_cabinet(p_survival_outside=ParticleFilterConfig().p_survival)
    assert ghost.state.name != "DELETED" and scores[4] > 0.8, scores


# -- reported covariance -----------------------------------------------------------
@pytest.mark.slow  # 12 realistic recordings of 20 frames, each tracked 2-3 ways: 30-90 s
def test_reported_ellipses_cover_realistic_errors(tmp_path):
    """Issue 13: pf's reported covariance (the Kalman covariance of its views'
    information, :mod:`bayestrack.inference.particle`, "Reported covariance")
    covers the truth as the issue asks, read as a t (:func:`~bayestrack.models.
    tempering.credible_radius2`), on recordings its ``n_eff`` was not calibrated on
    (seeds 8-19; it was on 0-7), as ``track --method pf`` and ``evaluate`` measure it.
    Pooled over twelve seeds: sets of four spread 0.46-0.65 at 50 % (a person's
    error persists over its frames, so 20 people are few).  Negative controls on the
    same means (the settings change the report only): the particles' own covariance
    (``view_pixels=None``, widened by the tempering exponent ``beta``, a sampling
    device) over-covers, and the filter of the untempered likelihood (every view's
    information kept; seeds 8-11) covers almost nobody.  Measured (50 % / 90 %, mean
    NEES): 0.55 / 0.88, 5.3; the particles' 0.75 / 0.98, 0.94; untempered 0.01 /
    0.02, 790."""
    from bayestrack.io import load_recording
    from bayestrack.sim import simulate

    ways = {"reported": {}, "particles": {"filter.view_pixels": None},
            "untempered": {"filter.view_pixels": 1e12, "filter.seen_exponent": 0.0}}
    out = {k: [] for k in ways}
    for seed in range(8, 20):
        simulate(tmp_path / f"r{seed}", base_config(people=5, frames=20), rng=seed)
        rec = load_recording(tmp_path / f"r{seed}")
        gt = rec.ground_truth()
        means = []
        for name, options in ways.items():
            if name == "untempered" and seed >= 12:
                continue
            rows = [{"frame": f, **r} for f, rs in
                    get_method("pf").track(rec, rec.frames, rng=seed, **options) for r in rs]
            tracks = pd.DataFrame(rows)
            out[name].append(evaluate_tracks(gt, tracks, frames=rec.frames))
            means.append(tracks[["frame", "id", "x", "y"]].to_numpy())
        assert all(np.array_equal(m, means[0]) for m in means)
    cov, wide, neg = (pooled_coverage(out[k]) for k in ways)
    print(cov, wide, neg)
    assert_in_the_issues_bands(cov, 1000)
    assert wide["ellipse_coverage_50"] > 0.68 and wide["ellipse_coverage_90"] > 0.96, wide
    assert neg["ellipse_coverage_90"] < 0.2 and neg["mean_nees"] > 100, neg
