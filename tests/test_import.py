"""Import of real ROS 1 bags (../shared/data) and of rosbag2 directories (sqlite3, mcap)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from pipelines.messages import ColorFrame, DepthFrame
from pipelines.session import Session, SessionError
from pipelines.session.ros_import import ImportTopics, import_recording

BAGS = ["2019-05-03-12-41-38.bag", "2019-05-03-12-42-18.bag", "2019-05-03-12-42-30.bag"]
ROS1 = get_typestore(Stores.ROS1_NOETIC)
ROS2 = get_typestore(Stores.ROS2_JAZZY)


def _originals(bag: Path) -> dict[str, object]:
    with AnyReader([bag], default_typestore=ROS1) as r:
        return {c.topic: r.deserialize(raw, c.msgtype) for c, _t, raw in r.messages()}


@pytest.mark.parametrize("name", BAGS)
def test_real_ros1_bag_keeps_depth_in_mm_and_intrinsics(shared_data: Path, tmp_path: Path, name: str) -> None:
    bag = shared_data / "ros1-person-2m" / name
    out = import_recording(bag, tmp_path / "s.mcap").out
    orig = _originals(bag)
    d = orig["/hero/head_rgbd_sensor/depth_registered/image"]
    depth_m = np.frombuffer(d.data.tobytes(), "<f4").reshape(d.height, d.width)
    expected_mm = np.where(np.isfinite(depth_m), np.rint(np.nan_to_num(depth_m) * 1000), 0).astype(np.uint16)
    info = orig["/hero/head_rgbd_sensor/rgb/camera_info"]
    rgb = orig["/hero/head_rgbd_sensor/rgb/image_raw"]
    with Session.open(out) as s:
        (frame,) = s.messages(["/camera/depth/image_raw"])
        assert isinstance(frame, DepthFrame)
        np.testing.assert_array_equal(frame.depth_mm, expected_mm)
        assert 0.25 < (frame.depth_mm > 0).mean() < 0.5  # "about a third of pixels valid"
        k = frame.intrinsics
        np.testing.assert_allclose([k.fx, k.fy, k.cx, k.cy], [info.K[0], info.K[4], info.K[2], info.K[5]])
        assert (k.width, k.height) == (640, 480) and k.distortion == tuple(info.D)
        assert frame.frame_id == "head_rgbd_sensor_rgb_frame"
        assert frame.t_ns == d.header.stamp.sec * 10**9 + d.header.stamp.nanosec
        (color,) = s.messages(["/camera/color/image_raw"])
        assert isinstance(color, ColorFrame)
        np.testing.assert_array_equal(color.rgb, rgb.data.reshape(480, 640, 3))  # lossless by default
        assert s.metadata.source == f"import:{name}"
        assert s.config["import"]["depth"] == "/hero/head_rgbd_sensor/depth_registered/image"


def test_wrong_depth_encoding_is_refused(shared_data: Path, tmp_path: Path) -> None:
    bag = shared_data / "ros1-person-2m" / BAGS[0]
    with pytest.raises(SessionError, match="'rgb8' is not 16UC1"):  # a colour stream forced in as depth
        import_recording(bag, tmp_path / "s.mcap", topics=ImportTopics(depth="/hero/head_rgbd_sensor/rgb/image_raw"))
    assert not list(tmp_path.iterdir())


def _header(t_ns: int, frame: str) -> object:
    T = ROS2.types
    return T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=t_ns // 10**9, nanosec=t_ns % 10**9), frame_id=frame
    )


def _write_rosbag2(path: Path, storage: StoragePlugin, n: int = 5) -> list[np.ndarray]:
    import cv2

    T = ROS2.types
    depths = [np.full((6, 8), 1000 + i, np.uint16) for i in range(n)]
    depths[0][0, 0] = 0
    with Writer(path, version=9, storage_plugin=storage) as w:
        cd = w.add_connection("/xtion/depth/image", "sensor_msgs/msg/Image", typestore=ROS2)
        ci = w.add_connection("/xtion/depth/camera_info", "sensor_msgs/msg/CameraInfo", typestore=ROS2)
        cc = w.add_connection("/xtion/rgb/image/compressed", "sensor_msgs/msg/CompressedImage", typestore=ROS2)
        cri = w.add_connection("/xtion/rgb/camera_info", "sensor_msgs/msg/CameraInfo", typestore=ROS2)
        roi = T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
        for i, d in enumerate(depths):
            t = 1_700_000_000_000_000_000 + i * 33_000_000
            for conn, frame in ((ci, "depth_frame"), (cri, "rgb_frame")):
                info = T["sensor_msgs/msg/CameraInfo"](
                    header=_header(t, frame),
                    height=6,
                    width=8,
                    distortion_model="plumb_bob",
                    d=np.zeros(5),
                    k=np.array([5.0, 0, 4, 0, 5.0, 3, 0, 0, 1]),
                    r=np.eye(3).ravel(),
                    p=np.zeros(12),
                    binning_x=0,
                    binning_y=0,
                    roi=roi,
                )
                w.write(conn, t, ROS2.serialize_cdr(info, "sensor_msgs/msg/CameraInfo"))
            img = T["sensor_msgs/msg/Image"](
                header=_header(t, "depth_frame"),
                height=6,
                width=8,
                encoding="16UC1",
                is_bigendian=0,
                step=16,
                data=d.view(np.uint8).ravel(),
            )
            w.write(cd, t, ROS2.serialize_cdr(img, "sensor_msgs/msg/Image"))
            jpg = cv2.imencode(".jpg", np.zeros((6, 8, 3), np.uint8))[1].ravel()
            comp = T["sensor_msgs/msg/CompressedImage"](header=_header(t, "rgb_frame"), format="jpeg", data=jpg)
            w.write(cc, t, ROS2.serialize_cdr(comp, "sensor_msgs/msg/CompressedImage"))
    return depths


@pytest.mark.parametrize("storage", [StoragePlugin.SQLITE3, StoragePlugin.MCAP], ids=["sqlite3", "mcap"])
def test_rosbag2_directory(tmp_path: Path, storage: StoragePlugin) -> None:
    depths = _write_rosbag2(tmp_path / "bag", storage)
    rep = import_recording(tmp_path / "bag", tmp_path / "s.mcap", camera="xtion")
    assert rep.topics == ImportTopics(
        "/xtion/depth/image", "/xtion/depth/camera_info", "/xtion/rgb/image/compressed", "/xtion/rgb/camera_info"
    )
    with Session.open(rep.out) as s:
        frames = list(s.messages(["/xtion/depth/image_raw"]))
        assert len(frames) == 5 and s.cameras() == ["xtion"]
        for f, d in zip(frames, depths, strict=True):
            np.testing.assert_array_equal(f.depth_mm, d)
        assert s.streams["/xtion/color/image_raw/compressed"].count == 5


def test_overrides_and_their_errors(tmp_path: Path) -> None:
    _write_rosbag2(tmp_path / "bag", StoragePlugin.SQLITE3)
    with pytest.raises(SessionError, match="no topic '/nope'"):
        import_recording(tmp_path / "bag", tmp_path / "a.mcap", topics=ImportTopics(depth="/nope"))
    with pytest.raises(SessionError, match="is a sensor_msgs/msg/CameraInfo"):
        import_recording(tmp_path / "bag", tmp_path / "b.mcap", topics=ImportTopics(depth="/xtion/depth/camera_info"))
    with pytest.raises(SessionError, match="expected sensor_msgs/msg/Image"):
        import_recording(
            tmp_path / "bag", tmp_path / "c.mcap", topics=ImportTopics(depth="/xtion/rgb/image/compressed")
        )
    assert not list(tmp_path.glob("*.mcap")) and not list(tmp_path.glob(".*partial"))


def test_bad_inputs_leave_nothing_behind(tmp_path: Path) -> None:
    (tmp_path / "junk.bag").write_bytes(b"#ROSBAG V2.0\n" + b"\x00" * 50)
    (tmp_path / "empty").mkdir()
    for src in (tmp_path / "missing.bag", tmp_path / "junk.bag", tmp_path / "empty"):
        with pytest.raises(SessionError, match=str(src.name)):
            import_recording(src, tmp_path / "out.mcap")
        assert not (tmp_path / "out.mcap").exists()
    assert not list(tmp_path.glob(".*partial"))
