"""A real ROS robot and its camera through rosbridge: ``--robot rosbridge://HOST:PORT`` and
``--sensor rosbridge[://HOST:PORT]``.

``link`` is the only module that imports roslibpy (the optional ``ros`` extra), and only when a
connection is opened; parsing URLs and configuration works without it. It speaks the rosbridge
v2 JSON protocol (advertise, publish, subscribe) over one websocket per robot or sensor, on
roslibpy's asyncio transport, which reconnects by itself.

``RosbridgeRobot`` implements ``woz.robot.Robot``:

- head goals go out as one ``trajectory_msgs/JointTrajectory`` per cue on ``head_topic``: the
  goals, clamped to the joint limits and speed as for the simulated head (``clamp_goal``), become
  timed points (time = distance / speed, a hold repeats the point later), positions only, so the
  controller interpolates linearly at the commanded speed, as the simulated head moves;
- words go out as ``std_msgs/String`` on ``speech_topic``, lights as a ``std_msgs/String`` colour
  on ``lights_topic``, the passenger-information display as a ``std_msgs/String`` holding JSON on
  ``display_topic``;
- ``sensor_msgs/JointState`` from ``joint_states_topic`` is the feedback: a message that holds
  both head joints becomes a ``RobotState`` (the head joints renamed ``head_pan``/``head_tilt``,
  stamped at receipt on the console's clock, as everything in a session is);
- the link is healthy while the websocket is up and joint states arrive; otherwise cues are
  refused with the reason (``RobotUnavailableError``), and the link comes back by itself.

A head cue's phases come from the joint states, through ``woz.cue_lifecycle`` as for the simulated
robot: ``acknowledged`` at the first joint state that shows the head moving towards its goal (the
command reached the controller), ``started`` once it has moved 0.2°, ``completed`` when the trajectory's time is
up and the head is at its last point; ``failed`` when no motion towards the goal shows within
``ack_timeout_s``, when the goal is not reached ``goal_timeout_s`` after the trajectory's end,
or when the link is lost. Words and display modes have no feedback topic: they are acknowledged
and started once published, and completed after the estimated time of saying the line
(``Speech.seconds_for``) or the display's flash time.

``RosbridgeSource`` implements ``woz.sources.Source``: depth (``sensor_msgs/Image``, ``16UC1`` mm
or ``32FC1`` m), its ``CameraInfo``, and optionally colour (``rgb8``/``bgr8`` ``Image``, or a
``CompressedImage`` when the topic ends in ``/compressed``) with its ``CameraInfo``, throttled at
the bridge to the sensor rate. Frames are stamped at receipt. The camera's pose is not read
(no tf): the Read pipeline levels the cloud on the floor it finds, as for a recording without one.

Topic names and timings are ``RosRobotConfig`` / ``RosSensorConfig``, read from the ``[robot]``
and ``[sensor]`` tables of a TOML file (``load_ros_config``); docs/console.md lists them.
"""

from __future__ import annotations

from .convert import color_from_message, depth_from_image, head_points, intrinsics_from_camera_info
from .link import (
    DEFAULT_PORT,
    BridgeUrl,
    Clock,
    RosbridgeError,
    RosRobotConfig,
    RosSensorConfig,
    check_reachable,
    load_ros_config,
    parse_url,
)
from .robot import RosbridgeRobot
from .sensor import RosbridgeSource

__all__ = [
    "DEFAULT_PORT",
    "BridgeUrl",
    "Clock",
    "RosRobotConfig",
    "RosSensorConfig",
    "RosbridgeError",
    "RosbridgeRobot",
    "RosbridgeSource",
    "check_reachable",
    "color_from_message",
    "depth_from_image",
    "head_points",
    "intrinsics_from_camera_info",
    "load_ros_config",
    "parse_url",
]
