"""The simulated robot: a pan/tilt head that carries the depth camera and performs cues.

The joint-attention cue follows thesis §2.2.2 (RobotAssist): from mutual gaze the head turns
to the object (pan) and lowers by 20-30°, at about 150°/s, holds, and comes back to the
person. Hold times are not given in the thesis; ``hold_s`` is a parameter.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pipelines.robot_model import MAX_HEAD_SPEED_RAD_S, clamp_pan_tilt

__all__ = ["Move", "SimRobot"]


@dataclass
class Move:
    """Head motion towards a target pose, at a bounded speed, then a hold."""

    pan_rad: float
    tilt_rad: float
    hold_s: float = 0.0
    speed_rad_s: float | None = None
    """None: the head's full speed (a faster one is capped to it)."""


@dataclass
class SimRobot:
    """Head state and the queue of moves it is executing. ``step`` advances it in time."""

    speed_rad_s: float = MAX_HEAD_SPEED_RAD_S
    pan_rad: float = 0.0
    tilt_rad: float = 0.0
    rest_pan_rad: float = 0.0
    rest_tilt_rad: float = 0.0
    cue: str | None = None
    """The cue being performed (None when idle)."""
    cue_started_s: float | None = None
    _moves: list[Move] = field(default_factory=list)
    _held_since: float | None = None

    def look_at(self, pan_rad: float, tilt_rad: float) -> None:
        """Turn the head (and its camera) to a new resting direction."""
        self.rest_pan_rad, self.rest_tilt_rad = pan_rad, tilt_rad
        self._moves.append(Move(pan_rad, tilt_rad))

    def joint_attention(
        self, name: str, object_pan_rad: float, t_s: float, lower_rad: float = np.radians(25), hold_s: float = 1.0
    ) -> bool:
        """Start a JA glance at an object (pan angle in the robot's frame) and back.

        Returns False (and does nothing) if a cue is already running."""
        if self.cue is not None:
            return False
        self.cue, self.cue_started_s = name, t_s
        self._moves += [
            Move(object_pan_rad, self.rest_tilt_rad + lower_rad, hold_s),
            Move(self.rest_pan_rad, self.rest_tilt_rad),
        ]
        return True

    def perform(self, name: str, moves: list[Move], t_s: float, cancel: bool = False) -> bool:
        """Start a cue made of arbitrary moves (the WoZ console's cue plans).

        ``cancel`` first drops whatever is queued or running (a stop). Returns False (and does
        nothing) if another cue is running and ``cancel`` is not set."""
        if cancel:
            self._moves.clear()
            self._held_since = None
            self.cue = self.cue_started_s = None
        elif self.cue is not None:
            return False
        self.cue, self.cue_started_s = name, t_s
        self._moves += [Move(*clamp_pan_tilt(m.pan_rad, m.tilt_rad), m.hold_s, m.speed_rad_s) for m in moves]
        return True

    @property
    def busy(self) -> bool:
        return bool(self._moves)

    def step(self, t_s: float, dt_s: float) -> str | None:
        """Advance by dt; returns the name of a cue that just completed, if any."""
        if not self._moves:
            if self.cue is not None:  # a cue of no moves (or all done at once) completes on the next step
                done, self.cue, self.cue_started_s = self.cue, None, None
                return done
            return None
        m = self._moves[0]
        speed = self.speed_rad_s if m.speed_rad_s is None else min(m.speed_rad_s, self.speed_rad_s)
        step = speed * dt_s
        dp, dtl = m.pan_rad - self.pan_rad, m.tilt_rad - self.tilt_rad
        dist = float(np.hypot(dp, dtl))
        if dist > step:
            self.pan_rad += dp / dist * step
            self.tilt_rad += dtl / dist * step
            self._clamp()
            return None
        self.pan_rad, self.tilt_rad = m.pan_rad, m.tilt_rad
        self._clamp()
        self._held_since = t_s if self._held_since is None else self._held_since
        if t_s - self._held_since + 1e-9 < m.hold_s:
            return None
        self._moves.pop(0)
        self._held_since = None
        if not self._moves and self.cue is not None:
            done, self.cue, self.cue_started_s = self.cue, None, None
            return done
        return None

    def _clamp(self) -> None:
        self.pan_rad, self.tilt_rad = clamp_pan_tilt(self.pan_rad, self.tilt_rad)
