"""ROS bags written with rosbags' own writers (ROS 1 and ROS 2) from a simulated robot
recording are imported back into the same recording."""
from __future__ import annotations

import numpy as np
import pytest

rosbags = pytest.importorskip("rosbags")

from rosbags.typesys import Stores, get_typestore  # noqa: E402

from bayestrack.cli import main  # noqa: E402
from bayestrack.io import load_recording  # noqa: E402
from bayestrack.io.odometry import mounting_of, rot_z  # noqa: E402
from bayestrack.io.rosbag import ground_pose, matrix_to_quat, quat_to_matrix  # noqa: E402
from bayestrack.sim.robot import RobotConfig, simulate_robot  # noqa: E402

T0 = 1_700_000_000.0
CAM_FRAME = "camera_depth_optical_frame"


@pytest.fixture(scope="module")
def robot(tmp_path_factory):
    path = tmp_path_factory.mktemp("bag") / "robot"
    # the import's machinery: the model's own people (ideal) are enough
    simulate_robot(path, RobotConfig(path="loop", frames=6, fps=30.0, size=(64, 48),
                                     people=2, ideal=True), rng=2)
    return load_recording(path)


def _msgs(ts):
    T = ts.types
    return (T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"], T)


def _header(ts, ros1, stamp, frame_id, seq=0):
    Header, Time, _ = _msgs(ts)
    sec = int(stamp)
    t = Time(sec=sec, nanosec=int(round((stamp - sec) * 1e9)))
    return Header(seq=seq, stamp=t, frame_id=frame_id) if ros1 else \
        Header(stamp=t, frame_id=frame_id)


def write_bag(rec, path, ros1: bool, depth_encoding="16UC1", compressed_rgb=False,
              storage="sqlite3"):
    """Write ``rec`` (one camera) as a bag: depth, colour, CameraInfo, odometry and
    the mounting in /tf_static (base_footprint -> the optical frame)."""
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    if "tf2_msgs/msg/TFMessage" not in ts.types:  # rosbags' ROS 1 store lacks tf2_msgs
        from rosbags.typesys import get_types_from_msg
        ts.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms",
                                       "tf2_msgs/msg/TFMessage"))
    _, _, T = _msgs(ts)
    if ros1:
        from rosbags.rosbag1 import Writer
        writer = Writer(path)
        serialize = ts.serialize_ros1
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer
        writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP
                        if storage == "mcap" else StoragePlugin.SQLITE3)
        serialize = ts.serialize_cdr
    cam = rec.rig.cameras[0]
    fps = rec.rig.fps
    with writer:
        def conn(topic, msgtype):
            return writer.add_connection(topic, msgtype, typestore=ts)
        c_depth = conn("/camera/depth/image_raw", "sensor_msgs/msg/Image")
        c_rgb = conn("/camera/rgb/image_raw/compressed" if compressed_rgb else
                     "/camera/rgb/image_raw",
                     "sensor_msgs/msg/CompressedImage" if compressed_rgb else
                     "sensor_msgs/msg/Image")
        c_info = conn("/camera/depth/camera_info", "sensor_msgs/msg/CameraInfo")
        c_odom = conn("/odom", "nav_msgs/msg/Odometry")
        c_tf = conn("/tf_static", "tf2_msgs/msg/TFMessage")

        def put(c, stamp, msg):
            writer.write(c, int(round(stamp * 1e9)), serialize(msg, c.msgtype))

        # The mounting as tf: the optical frame's pose in the base frame.
        R_bc, t_bc = cam.R.T, -cam.R.T @ cam.t
        q = matrix_to_quat(R_bc)
        tr = T["geometry_msgs/msg/TransformStamped"](
            header=_header(ts, ros1, T0, "base_footprint"), child_frame_id=CAM_FRAME,
            transform=T["geometry_msgs/msg/Transform"](
                translation=T["geometry_msgs/msg/Vector3"](x=t_bc[0], y=t_bc[1], z=t_bc[2]),
                rotation=T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3])))
        put(c_tf, T0, T["tf2_msgs/msg/TFMessage"](transforms=[tr]))
        roi = T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0,
                                                    width=0, do_rectify=False)
        info_kw = dict(header=_header(ts, ros1, T0, CAM_FRAME), height=cam.height,
                       width=cam.width, distortion_model="plumb_bob",
                       binning_x=0, binning_y=0, roi=roi)
        K, P = cam.K.reshape(-1), np.hstack([cam.K, np.zeros((3, 1))]).reshape(-1)
        if ros1:
            info = T["sensor_msgs/msg/CameraInfo"](D=np.zeros(5), K=K, R=np.eye(3).ravel(),
                                                   P=P, **info_kw)
        else:
            info = T["sensor_msgs/msg/CameraInfo"](d=np.zeros(5), k=K, r=np.eye(3).ravel(),
                                                   p=P, **info_kw)
        put(c_info, T0, info)
        cov = np.zeros(36)
        for i, f in enumerate(rec.frames):
            stamp = T0 + f / fps
            raw = rec.depth_raw(f, 0)
            if depth_encoding == "16UC1":
                data, step = raw.astype("<u2").tobytes(), 2 * cam.width
            else:
                data, step = (raw.astype(np.float32) * np.float32(0.001)).astype(
                    "<f4").tobytes(), 4 * cam.width
            put(c_depth, stamp, T["sensor_msgs/msg/Image"](
                header=_header(ts, ros1, stamp, CAM_FRAME, i), height=cam.height,
                width=cam.width, encoding=depth_encoding, is_bigendian=0, step=step,
                data=np.frombuffer(data, np.uint8)))
            rgb = rec.rgb(f, 0)
            # Colour a few milliseconds late, as an unsynchronised driver sends it.
            rgb_stamp = stamp + 0.004
            if compressed_rgb:
                import cv2
                ok, png = cv2.imencode(".png", rgb[..., ::-1])
                put(c_rgb, rgb_stamp, T["sensor_msgs/msg/CompressedImage"](
                    header=_header(ts, ros1, rgb_stamp, CAM_FRAME, i), format="png",
                    data=png.reshape(-1)))
            else:
                put(c_rgb, rgb_stamp, T["sensor_msgs/msg/Image"](
                    header=_header(ts, ros1, rgb_stamp, CAM_FRAME, i), height=cam.height,
                    width=cam.width, encoding="rgb8", is_bigendian=0, step=3 * cam.width,
                    data=rgb.reshape(-1)))
            x, y, yaw = rec.odometry.pose(f)
            q = matrix_to_quat(rot_z(yaw))
            pose = T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](x=x, y=y, z=0.0),
                orientation=T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]))
            zero = T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
            put(c_odom, stamp + 0.001, T["nav_msgs/msg/Odometry"](
                header=_header(ts, ros1, stamp + 0.001, "odom", i),
                child_frame_id="base_footprint",
                pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=cov),
                twist=T["geometry_msgs/msg/TwistWithCovariance"](
                    twist=T["geometry_msgs/msg/Twist"](linear=zero, angular=zero),
                    covariance=cov)))
    return path


def _same_recording(a, b):
    assert b.frames == a.frames and b.moving
    ca, cb = a.rig.cameras[0], b.rig.cameras[0]
    assert np.array_equal(cb.K, ca.K) and cb.shape == ca.shape
    assert abs(b.rig.fps - a.rig.fps) < 1e-6
    for f in a.frames:
        assert np.array_equal(b.depth_raw(f, 0), a.depth_raw(f, 0))
        assert np.array_equal(b.rgb(f, 0), a.rgb(f, 0))
        wa, wb = a.cameras_at(f)[0], b.cameras_at(f)[0]
        assert np.abs(wb.R - wa.R).max() < 1e-6 and np.abs(wb.t - wa.t).max() < 1e-6
        assert np.abs(b.odometry.pose(f) - a.odometry.pose(f)).max() < 1e-6


@pytest.mark.parametrize("ros1,encoding,compressed,storage", [
    (True, "16UC1", False, None), (True, "32FC1", True, None),
    (False, "16UC1", True, "sqlite3"), (False, "32FC1", False, "mcap")])
def test_bag_round_trip(robot, tmp_path, ros1, encoding, compressed, storage):
    bag = write_bag(robot, tmp_path / ("in.bag" if ros1 else "in_bag"), ros1, encoding,
                    compressed, storage or "sqlite3")
    rgb_topic = "/camera/rgb/image_raw" + ("/compressed" if compressed else "")
    out = tmp_path / "out"
    assert main(["import", str(bag), str(out), "--depth-topic", "/camera/depth/image_raw",
                 "--rgb-topic", rgb_topic, "--info-topic", "/camera/depth/camera_info",
                 "--odom-topic", "/odom"]) == 0
    _same_recording(robot, load_recording(out))


def test_bad_topic_and_bag_are_usage_errors(robot, tmp_path, capsys):
    bag = write_bag(robot, tmp_path / "in.bag", True)
    assert main(["import", str(bag), str(tmp_path / "o"), "--depth-topic", "/nope"]) == 2
    assert "/nope" in capsys.readouterr().err
    (tmp_path / "junk.bag").write_bytes(b"not a bag")
    assert main(["import", str(tmp_path / "junk.bag"), str(tmp_path / "o2"),
                 "--depth-topic", "/x"]) == 2
    err = capsys.readouterr().err
    assert "junk.bag" in err and "Traceback" not in err


def test_static_camera_is_placed_from_the_floor():
    # A camera 2.5 m up, pitched down 40 degrees, sees a flat floor: the pose from
    # the floor puts it 2.5 m above z = 0 with that pitch.
    from bayestrack.geometry import Camera
    from bayestrack.pointcloud.ground import height_tilt_pose

    R, t = height_tilt_pose(2.5, np.radians(40))
    K = np.array([[60.0, 0, 39.5], [0, 60.0, 29.5], [0, 0, 1]])
    cam = Camera("c", 80, 60, K, R, t)
    depth = cam.ground_depth()
    depth[~np.isfinite(depth)] = 0
    pts = Camera("c", 80, 60, K, np.eye(3), np.zeros(3)).backproject(depth)
    Rg, tg = ground_pose(pts)
    est = Camera("c", 80, 60, K, Rg, tg)
    assert est.center[2] == pytest.approx(2.5, abs=1e-6)
    assert np.degrees(np.arcsin(-Rg[2, 2])) == pytest.approx(40, abs=1e-4)


def test_quaternions_round_trip():
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        R = quat_to_matrix(*q)
        assert np.allclose(R @ R.T, np.eye(3)) and np.linalg.det(R) == pytest.approx(1)
        assert np.allclose(quat_to_matrix(*matrix_to_quat(R)), R)
