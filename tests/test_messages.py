from __future__ import annotations

import dataclasses
import json

import jsonschema
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from pipelines.messages import (
    JSON_MESSAGES,
    CameraIntrinsics,
    ColorFrame,
    CueEvent,
    DepthFrame,
    HeadYawEstimate,
    MessageError,
    ProtocolEvent,
    RobotState,
    Transform,
    json_schema,
)
from pipelines.session import codec

K = CameraIntrinsics(width=4, height=3, fx=5.0, fy=5.0, cx=2.0, cy=1.5)


def test_depth_frame_validates_shape_and_dtype() -> None:
    with pytest.raises(MessageError, match="shape"):
        DepthFrame(0, np.zeros((4, 3), np.uint16), K)
    with pytest.raises(MessageError, match="dtype"):
        DepthFrame(0, np.zeros((3, 4), np.float32), K)


def test_depth_frame_is_really_frozen() -> None:
    buf = np.full((3, 4), 1000, np.uint16)
    f = DepthFrame(0, buf, K)
    buf[0, 0] = 7  # the caller keeps writing to its buffer
    assert f.depth_mm[0, 0] == 1000
    with pytest.raises(ValueError):
        f.depth_mm[0, 0] = 1
    with pytest.raises(dataclasses.FrozenInstanceError):
        f.t_ns = 5  # type: ignore[misc]


def test_depth_m_marks_missing_returns_nan() -> None:
    d = np.array([[0, 1000, 2500, 65535]] * 3, np.uint16)
    m = DepthFrame(0, d, K).depth_m
    assert np.isnan(m[0, 0]) and m[0, 1] == pytest.approx(1.0) and m[0, 2] == pytest.approx(2.5)


def test_color_frame_decodes_jpeg_bytes() -> None:
    import cv2

    rgb = np.zeros((3, 4, 3), np.uint8)
    rgb[..., 0] = 255
    _ok, jpg = cv2.imencode(".png", rgb[:, :, ::-1])
    f = ColorFrame(0, jpg.tobytes(), K)
    np.testing.assert_array_equal(f.rgb, rgb)


def test_transform_must_be_rigid() -> None:
    T = np.eye(4)
    T[0, 0] = 2.0
    with pytest.raises(MessageError, match="rigid"):
        Transform(0, "a", "b", T)


def test_robot_state_lengths_agree() -> None:
    with pytest.raises(MessageError):
        RobotState(0, ("pan", "tilt"), (0.1,))
    assert RobotState(0, ("pan", "tilt"), (0.1, 0.2)).position_rad("tilt") == 0.2


def test_json_messages_check_field_types() -> None:
    with pytest.raises(MessageError, match="kind"):
        ProtocolEvent(0, "bogus", "x")  # type: ignore[arg-type]
    with pytest.raises(MessageError, match="integer"):
        ProtocolEvent(1.5, "stage", "x")  # type: ignore[arg-type]
    with pytest.raises(MessageError, match="number"):
        HeadYawEstimate(0, 1, "0.1", 0.1, None, "m")  # type: ignore[arg-type]
    with pytest.raises(MessageError, match="unknown fields"):
        ProtocolEvent.from_dict({"t_ns": 0, "kind": "stage", "value": "x", "extra": 1})
    with pytest.raises(MessageError, match="missing"):
        ProtocolEvent.from_dict({"t_ns": 0})


@pytest.mark.parametrize("cls", JSON_MESSAGES, ids=lambda c: c.__name__)
def test_json_schema_is_valid_and_names_every_field(cls: type) -> None:
    schema = json_schema(cls)
    jsonschema.Draft202012Validator.check_schema(schema)
    assert set(schema["properties"]) == {f.name for f in dataclasses.fields(cls)}


names = st.text(min_size=0, max_size=20)


@given(
    t=st.integers(0, 2**63 - 1),
    cue=names,
    phase=st.sampled_from(["queued", "started", "completed", "suppressed", "failed"]),
    latency=st.integers(0, 10**10),
    looking=st.none() | st.booleans(),
    detail=names,
)
def test_json_round_trip_matches_schema(
    t: int, cue: str, phase: str, latency: int, looking: bool | None, detail: str
) -> None:
    msg = CueEvent(t, "id", cue, phase, latency, looking, detail)  # type: ignore[arg-type]
    data = codec.encode_json(msg)
    jsonschema.validate(json.loads(data), json_schema(CueEvent))
    assert codec.decode_json(CueEvent.schema_name, data) == msg


@given(
    st.floats(-np.pi, np.pi),
    st.floats(-np.pi, np.pi),
    st.floats(-np.pi, np.pi),
    st.lists(st.floats(-10, 10), min_size=3, max_size=3),
)
def test_transform_round_trips_through_tf_message(a: float, b: float, c: float, xyz: list[float]) -> None:
    from scipy.spatial.transform import Rotation

    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("zyx", [a, b, c]).as_matrix()
    T[:3, 3] = xyz
    data = codec.encode_transform(Transform(123, "base_link", "camera", T))
    (back,) = codec.transforms_from_ros(codec.deserialize(data, codec.TF_MESSAGE))
    np.testing.assert_allclose(back.T_parent_child, T, atol=1e-9)
    assert (back.t_ns, back.parent_frame, back.child_frame) == (123, "base_link", "camera")
