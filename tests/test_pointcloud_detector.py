"""The people detector end to end: the real PCL frame, synthetic rooms with furniture,
ceilings, a mis-calibrated camera and several cameras."""
import warnings

import numpy as np
import pytest

from bayestrack.errors import DropoutWarning
from bayestrack.geometry import Area, Camera, Rig
from bayestrack.io import RecordingWriter, load_recording
from bayestrack.pointcloud import DetectorConfig, PersonDetection, PointCloudDetector
from bayestrack.pointcloud.fusion import fuse_detections
from bayestrack.pointcloud.synthetic import Box, look_at_camera, render_scene, table
from conftest import SHARED_DATA

FIVE = SHARED_DATA / "pcl-five-people"
SHAPE_REASONS = {"box top", "flat top", "plane"}


def _check_contract(det: PersonDetection, cam: Camera, depth: np.ndarray):
    assert det.xy.shape == (2,) and 0.0 <= det.score <= 1.0
    assert det.camera == cam.name
    assert det.pixels.dtype == np.int32 and det.pixels.ndim == 2 and det.pixels.shape[1] == 2
    assert len(det.pixels) == len(det.depths) > 0
    v, u = det.pixels.T
    assert v.min() >= 0 and v.max() < cam.height and u.min() >= 0 and u.max() < cam.width
    np.testing.assert_allclose(det.depths, depth[v, u])
    assert det.cov.shape == (2, 2) and np.all(np.linalg.eigvalsh(det.cov) > 0)


def _match(found, truth, tol):
    """Every true position has its own detection within tol (greedy is enough here:
    the people are far apart relative to tol)."""
    xy = np.array([d.xy for d in found]).reshape(-1, 2)
    used = set()
    for t in truth:
        dist = np.linalg.norm(xy - t, axis=1)
        dist[list(used)] = np.inf
        j = int(np.argmin(dist))
        assert dist[j] <= tol, f"no detection within {tol} m of {t}: {xy}"
        used.add(j)


@pytest.fixture(scope="module")
def five():
    if not FIVE.is_dir():
        pytest.skip("shared data not available")
    return load_recording(FIVE)


def test_five_people_real_frame(five):
    det = PointCloudDetector()
    found = det.detect_frame(five, 0)
    gt = five.ground_truth()
    truth = gt[gt.frame == 0][["x", "y"]].to_numpy()
    assert len(found) == 5
    _match(found, truth, 0.3)
    depth = five.depth(0, "cam0")
    for d in found:
        _check_contract(d, five.rig["cam0"], depth)
        assert 1.5 < d.height < 2.0
    st = det.stages["cam0"]
    assert abs(st.ground_plane.offset) < 0.05 and st.ground_plane.normal[2] > 0.999
    assert len(st.voxels) < 0.05 * depth.size  # everything after the grid is small
    # The representative pixels, found when read, are pixels of their own voxels.
    rep = st.voxels.representative
    assert np.array_equal(st.voxels.inverse[rep], np.arange(len(st.voxels)))
    np.testing.assert_array_equal(st.pixels, np.column_stack(np.unravel_index(rep, depth.shape)))


def test_five_people_from_pcd(five):
    det = PointCloudDetector(DetectorConfig(source="pcd"))
    found = det.detect_frame(five, 0)
    assert len(found) == 5


# -- synthetic rooms -------------------------------------------------------------
VIEWS = {
    "front": lambda: look_at_camera("front", [0, 0, 1.27], [0, 4, 0.9]),  # robot
    "high": lambda: look_at_camera("high", [0, 0, 3.0], [0, 3.5, 0.0]),   # wall mount
}


def _furniture(kind, x, y, rng):
    yaw = rng.uniform(0, np.pi)
    if kind == "cabinet":  # person-sized: the score alone would not reject it
        return [Box(x, y, rng.uniform(0.4, 0.5), rng.uniform(0.3, 0.45), 0.0,
                    rng.uniform(1.5, 1.9), yaw)]
    if kind == "table":  # a high table, tall enough to pass the height gate
        return table(x, y, rng.uniform(0.6, 0.9), rng.uniform(0.5, 0.7),
                     height=rng.uniform(0.95, 1.15), yaw=yaw)
    return [Box(x, y, 0.5, 0.5, 0.0, rng.uniform(0.9, 1.3), yaw)]  # a crate


def _room(seed):
    """Two people and three pieces of furniture at random ranges on bearings 10 degrees
    apart or more, so that nothing hides anything (at 3.2 m a cabinet's diagonal spans
    +-5.7 degrees and a person +-3.6)."""
    rng = np.random.default_rng(seed)
    bearings = np.radians([-24, -12, 0, 12, 24]) + rng.uniform(-1, 1, 5) * np.pi / 180
    ranges = rng.uniform(3.2, 4.5, 5)
    slots = np.column_stack([ranges * np.sin(bearings), ranges * np.cos(bearings)])
    order = rng.permutation(5)
    people = slots[order[:2]]
    kinds = ["cabinet", "table", "crate"]
    boxes, things = [], slots[order[2:]]
    for kind, (x, y) in zip(kinds, things):
        boxes += _furniture(kind, x, y, rng)
    return people, things, boxes


@pytest.mark.parametrize("view", sorted(VIEWS))
@pytest.mark.parametrize("seed", range(5))
def test_people_found_furniture_rejected(view, seed):
    cam = VIEWS[view]()
    people, things, boxes = _room(seed)
    depth = render_scene(cam, boxes, people, noise=1.5e-3, rng=seed)
    det = PointCloudDetector(rng=seed)
    found = det.detect_cloud(cam, depth)
    assert len(found) == 2
    _match(found, people, 0.15)
    for d in found:
        _check_contract(d, cam, depth)
        assert abs(d.height - 1.74) < 0.06
        assert np.min(np.linalg.norm(things - d.xy, axis=1)) > 0.5
    # The cabinets are rejected for their shape, whatever their score (a person-sized
    # cabinet may score under min_score, since the expected area is that of a person
    # of its height: the shape tests are run on every cluster here).
    shapes = PointCloudDetector(DetectorConfig(min_score=0.0), rng=seed)
    shapes.detect_cloud(cam, depth)
    reasons = {c.reason for c in shapes.stages[cam.name].clusters
               if np.min(np.linalg.norm(things[:1] - c.mode, axis=1)) < 0.4}
    assert reasons & SHAPE_REASONS


@pytest.mark.parametrize("seed", range(3))
def test_steep_view_from_above(seed):
    """A camera 3.2 m up looking down at about 50 degrees: the expected silhouette
    shrinks towards the top-view one and people are still found."""
    rng = np.random.default_rng(seed)
    cam = look_at_camera("c", [0, 0, 3.2], [0, 2.2, 0])
    bearings = np.radians([-16, 0, 16]) + np.radians(rng.uniform(-1, 1, 3))
    ranges = rng.uniform(1.9, 2.6, 3)
    people = np.column_stack([ranges * np.sin(bearings), ranges * np.cos(bearings)])
    depth = render_scene(cam, [], people, noise=1.5e-3, rng=seed)
    found = PointCloudDetector(rng=seed).detect_cloud(cam, depth)
    assert len(found) == 3
    _match(found, people, 0.15)


def test_expected_occupancy_between_side_and_top():
    from bayestrack.pointcloud.planview import expected_occupancy

    assert expected_occupancy(0.0, 0.55, 0.15) == pytest.approx(0.55)
    assert expected_occupancy(np.pi / 2, 0.55, 0.15) == pytest.approx(0.15)
    assert expected_occupancy(-0.3, 0.55, 0.15) == pytest.approx(0.55)  # camera below head


@pytest.mark.parametrize("seed", range(3))
def test_person_sized_boxes_only_are_not_people(seed):
    """Negative control: with the furniture tests off the same boxes do get through."""
    rng = np.random.default_rng(100 + seed)
    cam = VIEWS["front"]()
    boxes = [Box(x, y, 0.45, 0.35, 0.0, rng.uniform(1.6, 1.85), rng.uniform(0, np.pi))
             for x, y in [(-1.0, 3.0), (0.0, 3.6), (1.0, 3.2)]]
    depth = render_scene(cam, boxes, noise=1.5e-3, rng=seed)
    assert PointCloudDetector(rng=seed).detect_cloud(cam, depth) == []
    off = DetectorConfig(max_top_width_ratio=np.inf, max_flat_top_area=np.inf,
                         max_plane_fraction=np.inf)
    assert len(PointCloudDetector(off, rng=seed).detect_cloud(cam, depth)) >= 2


@pytest.mark.parametrize("seed", range(2))
def test_background_subtraction_removes_the_static_scene(seed):
    cam = VIEWS["high"]()
    people, things, boxes = _room(seed)
    walls = [Box(0, 7, 10, 0.2, 0, 2.6), Box(-3.5, 3, 0.2, 10, 0, 2.6)]
    empty = render_scene(cam, boxes + walls, noise=1.5e-3, rng=100 + seed)
    depth = render_scene(cam, boxes + walls, people, noise=1.5e-3, rng=seed)
    det = PointCloudDetector(rng=seed)
    with_bg = det.detect_cloud(cam, depth, background=empty)
    kept_bg = det.stages[cam.name].kept.sum()
    without = det.detect_cloud(cam, depth)
    assert kept_bg < 0.5 * det.stages[cam.name].kept.sum()
    for found in (with_bg, without):
        assert len(found) == 2
        _match(found, people, 0.15)


@pytest.mark.parametrize("seed", range(2))
def test_low_ceiling_is_removed(seed):
    rng = np.random.default_rng(seed)
    cam = look_at_camera("c", [0, 0, 1.27], [0, 4, 1.1])
    people = np.array([[rng.uniform(-0.8, -0.4), 3.0], [rng.uniform(0.4, 0.8), 3.5]])
    ceiling = Box(0, 3, 10, 10, 2.25, 2.35)
    depth = render_scene(cam, [ceiling], people, noise=1.5e-3, rng=seed)
    det = PointCloudDetector(rng=seed)
    found = det.detect_cloud(cam, depth)
    st = det.stages["c"]
    assert st.ceiling_plane is not None
    assert -st.ceiling_plane.distance(np.zeros(3)) == pytest.approx(-2.25, abs=0.03)
    assert len(found) == 2
    _match(found, people, 0.15)
    # Without the ceiling plane the ceiling's voxels below the height cut survive.
    assert st.heights[st.kept].max() < 2.2


@pytest.mark.parametrize("dz", [-0.15, 0.2])
def test_ground_refit_follows_a_camera_off_its_calibration(dz):
    """The rig says 1.27 m but the robot's camera is at 1.27 + dz: the per-frame ground
    fit (within the prior's tolerance) keeps heights right."""
    people = np.array([[-0.5, 3.0], [0.6, 3.8]])
    true_cam = look_at_camera("c", [0, 0, 1.27 + dz], [0, 4, 0.9 + dz])
    rig_cam = look_at_camera("c", [0, 0, 1.27], [0, 4, 0.9])
    depth = render_scene(true_cam, [], people, noise=1.5e-3, rng=1)
    det = PointCloudDetector()
    found = det.detect_cloud(rig_cam, depth)
    assert det.stages["c"].ground_plane.offset == pytest.approx(dz, abs=0.02)
    assert len(found) == 2
    _match(found, people, 0.15)
    assert all(abs(d.height - 1.74) < 0.06 for d in found)


def test_uncalibrated_camera_uses_height_and_tilt():
    tilt = np.radians(8)
    true_cam = look_at_camera("c", [0, 0, 1.1], [0, 1.0, 1.1 - np.tan(tilt)])
    people = np.array([[-0.4, 2.8], [0.7, 3.6]])
    depth = render_scene(true_cam, [], people, noise=1.5e-3, rng=2)
    # An identity pose: nothing is known of the ground but the configured mounting.
    bare = Camera("c", true_cam.width, true_cam.height, true_cam.K, np.eye(3), np.zeros(3))
    cfg = DetectorConfig(use_rig_ground=False, camera_height=1.1, camera_tilt=tilt)
    found = PointCloudDetector(cfg).detect_cloud(bare, depth)
    assert len(found) == 2
    _match(found, people, 0.15)
    assert len(PointCloudDetector().detect_cloud(bare, depth)) == 0  # wrong prior


# -- several cameras ------------------------------------------------------------------
def _two_camera_recording(path, people):
    cams = [look_at_camera("cam0", [-2.5, 0.0, 2.5], [0.0, 3.0, 0.5]),
            look_at_camera("cam1", [2.5, 6.0, 2.5], [0.0, 3.0, 0.5])]
    rig = Rig(tuple(cams), Area(-2.0, 2.0, 1.0, 5.0), fps=10)
    w = RecordingWriter(path, rig)
    for f in range(2):
        for i, cam in enumerate(cams):
            w.write_depth(f, cam.name, render_scene(cam, [], people, noise=1.5e-3,
                                                    rng=10 * f + i))
    return load_recording(path)


def test_detect_frame_fuses_cameras_and_survives_dropouts(tmp_path):
    people = np.array([[-0.8, 2.2], [0.9, 3.0], [0.0, 4.2]])
    rec = _two_camera_recording(tmp_path / "rec", people)
    det = PointCloudDetector()
    found = det.detect_frame(rec, 0)
    per_camera = [len(det.stages[c].detections) for c in ("cam0", "cam1")]
    assert per_camera == [3, 3]
    assert len(found) == 3
    _match(found, people, 0.12)
    assert {d.camera for d in found} <= {"cam0", "cam1"}
    # A fused detection is tighter than either camera's alone.
    singles = det.stages["cam0"].detections + det.stages["cam1"].detections
    for d in found:
        alone = [s for s in singles if np.linalg.norm(s.xy - d.xy) < 0.4]
        assert len(alone) == 2
        assert np.trace(d.cov) < min(np.trace(s.cov) for s in alone)
    (tmp_path / "rec" / "cam1" / "depth" / "000001.png").unlink()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        found = det.detect_frame(rec, 1)
    assert any(issubclass(w.category, DropoutWarning) for w in caught)
    assert set(det.stages) == {"cam0"} and len(found) == 3


def test_config_validation():
    from bayestrack.errors import UsageError

    for bad in ({"voxel_size": 0}, {"min_depth": 9.0}, {"source": "ply"},
                {"min_height": 2.5}, {"bandwidth": -1.0}, {"outlier_k": 0}):
        with pytest.raises(UsageError) as err:
            DetectorConfig(**bad)
        assert err.value.field in set(bad) | {"min_depth", "min_height"}
    with pytest.raises(ValueError):
        PointCloudDetector().detect_cloud(VIEWS["front"](), np.zeros((10, 10)))


def _det(xy, score, cam, cov=None):
    return PersonDetection(np.array(xy, float), score, 1.7, cam, np.zeros((1, 2), np.int32),
                           np.ones(1), cov)


def test_fuse_detections():
    c = 0.01 * np.eye(2)
    dets = [_det([0, 0], 0.9, "a", c), _det([0.2, 0], 0.6, "b", c), _det([0.1, 0.1], 0.8, "a", c),
            _det([3, 3], 0.5, "b", None), _det([3.1, 3], 0.7, "c", c)]
    out = fuse_detections(dets, radius=0.4)
    assert len(out) == 3
    best = out[0]
    assert best.score == 0.9 and best.camera == "a"
    np.testing.assert_allclose(best.xy, [(0.9 * 0 + 0.6 * 0.2) / 1.5, 0])
    np.testing.assert_allclose(best.cov, c / 2)
    # Two detections from one camera are two people.
    assert any(np.allclose(d.xy, [0.1, 0.1]) for d in out)
    far = [d for d in out if d.xy[0] > 2][0]
    assert far.cov is None and far.camera == "c"
    assert fuse_detections([]) == []
