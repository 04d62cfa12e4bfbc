"""Session files open in tools that know nothing of gazewoz: rosbags' AnyReader, mcap_ros2."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from .synthetic import SMALL, color_image, depth_image, make_session

STANDARD = {
    "sensor_msgs/msg/Image",
    "sensor_msgs/msg/CompressedImage",
    "sensor_msgs/msg/CameraInfo",
    "sensor_msgs/msg/JointState",
    "tf2_msgs/msg/TFMessage",
}


def test_anyreader_decodes_every_standard_message(tmp_path: Path) -> None:
    p = make_session(tmp_path / "s.mcap", n_frames=10)
    seen: dict[str, int] = {}
    n_depth = 0
    with AnyReader([p], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as r:
        for conn, _t, raw in r.messages():
            if conn.msgtype == "__schemaless__":  # gazewoz' JSON channels
                assert conn.ext.serialization_format == "json"
                json.loads(raw)
                continue
            msg = r.deserialize(raw, conn.msgtype)
            seen[conn.msgtype] = seen.get(conn.msgtype, 0) + 1
            if conn.topic == "/camera/depth/image_raw":
                depth = np.frombuffer(msg.data.tobytes(), "<u2").reshape(msg.height, msg.width)
                assert msg.encoding == "16UC1"
                np.testing.assert_array_equal(depth, depth_image(n_depth, SMALL))
                n_depth += 1
            if conn.msgtype == "sensor_msgs/msg/CameraInfo":
                assert msg.k[0] == SMALL.fx and msg.k[2] == SMALL.cx and msg.width == SMALL.width
    assert set(seen) == STANDARD - {"sensor_msgs/msg/CompressedImage"}  # colour is raw here
    assert seen["sensor_msgs/msg/Image"] == 20


def test_mcap_ros2_decodes_jpeg_colour(tmp_path: Path) -> None:
    import cv2

    p = make_session(tmp_path / "s.mcap", n_frames=5, jpeg_quality=95)
    with open(p, "rb") as f:
        r = make_reader(f, decoder_factories=[DecoderFactory()])
        msgs = [ros for _s, _c, _m, ros in r.iter_decoded_messages(topics=["/camera/color/image_raw/compressed"])]
        assert r.get_header().profile == "ros2"
    assert len(msgs) == 5 and msgs[0].format == "jpeg"
    img = cv2.imdecode(np.frombuffer(bytes(msgs[2].data), np.uint8), cv2.IMREAD_COLOR)[:, :, ::-1]
    assert np.abs(img.astype(int) - color_image(2, SMALL)).mean() < 3  # JPEG, so close rather than equal


def test_json_channels_carry_their_schema(tmp_path: Path) -> None:
    import jsonschema

    p = make_session(tmp_path / "s.mcap", n_frames=3)
    with open(p, "rb") as f:
        r = make_reader(f)
        channels = {c.topic: c for c in r.get_summary().channels.values()}
        ch = channels["/gazewoz/head_yaw"]
        assert ch.message_encoding == "json" and ch.metadata["schema_name"] == "gazewoz.HeadYawEstimate"
        schema = json.loads(ch.metadata["json_schema"])
        for _s, _c, m in r.iter_messages(topics=["/gazewoz/head_yaw"]):
            jsonschema.validate(json.loads(m.data), schema)
