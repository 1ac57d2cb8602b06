"""TurtleBot3 Waffle Pi model: differential drive with first-order wheel-speed lag.

Defaults and their sources:

* ``wheel_radius`` 0.033 m, ``wheel_separation`` 0.287 m, ``v_max`` 0.26 m/s, ``w_max`` 1.82 rad/s:
  TurtleBot3 Waffle Pi specification (ROBOTIS e-Manual; the same constants are in the
  turtlebot3_node parameters and the OpenCR firmware).
* ``command_resolution`` 0.01: the firmware's command resolution (velocities are handled in steps of
  0.01 m/s and 0.01 rad/s); commands are rounded to it.
* ``wheel_time_constant`` 0.1 s: chosen. The Dynamixel XM430 velocity loop with the firmware's
  acceleration profile reaches a commanded wheel speed within about a tenth of a second; this is an
  order-of-magnitude figure, not a measurement, and it is configurable.
* ``substeps`` 10: chosen; integration step of 1/300 s at the 30 Hz control rate, far below the
  wheel time constant, so the integration error is negligible (tests compare against finer steps).

Every function works on arrays with leading batch dimensions: a pose is ``(..., 3)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from snpd.errors import ParameterError

__all__ = ["TurtleBot3Params", "RobotState", "TurtleBot3", "quantize", "wheel_speeds", "body_velocity"]


@dataclass(frozen=True)
class TurtleBot3Params:
    wheel_radius: float = 0.033
    wheel_separation: float = 0.287
    v_max: float = 0.26
    w_max: float = 1.82
    command_resolution: float = 0.01
    wheel_time_constant: float = 0.1
    substeps: int = 10

    def __post_init__(self) -> None:
        for name in ("wheel_radius", "wheel_separation", "v_max", "w_max"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value > 0):
                raise ParameterError(f"robot.{name}", value, "must be a finite number > 0")
        for name in ("command_resolution", "wheel_time_constant"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value >= 0):
                raise ParameterError(f"robot.{name}", value, "must be a finite number >= 0 (0 disables it)")
        if not (isinstance(self.substeps, int) and self.substeps >= 1):
            raise ParameterError("robot.substeps", self.substeps, "must be an integer >= 1")


def quantize(x: np.ndarray, resolution: float) -> np.ndarray:
    """Round to the firmware's command resolution (no-op for resolution 0)."""
    if resolution == 0:
        return np.asarray(x, dtype=float)
    return np.round(np.asarray(x, dtype=float) / resolution) * resolution


def wheel_speeds(v: np.ndarray, w: np.ndarray, p: TurtleBot3Params) -> np.ndarray:
    """Wheel angular speeds ``(..., 2)`` = (left, right) in rad/s for body velocities (v, w)."""
    half = 0.5 * p.wheel_separation * np.asarray(w, dtype=float)
    return np.stack([(v - half) / p.wheel_radius, (v + half) / p.wheel_radius], axis=-1)


def body_velocity(wheel: np.ndarray, p: TurtleBot3Params, slip: np.ndarray | float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Body (v, w) from wheel speeds; ``slip`` in [0, 1] per wheel reduces each wheel's ground speed."""
    ground = wheel * p.wheel_radius * (1.0 - np.asarray(slip, dtype=float))
    return 0.5 * (ground[..., 0] + ground[..., 1]), (ground[..., 1] - ground[..., 0]) / p.wheel_separation


def _advance_pose(pose: np.ndarray, v: np.ndarray, w: np.ndarray, h: float) -> np.ndarray:
    """Exact motion along an arc with constant (v, w) for h seconds."""
    th = pose[..., 2]
    dth = w * h
    small = np.abs(dth) < 1e-9
    # sin(x)/x and (1-cos x)/x, with their limits near zero
    safe = np.where(small, 1.0, dth)
    a = np.where(small, 1.0 - dth**2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, dth / 2.0, (1.0 - np.cos(safe)) / safe)
    dist = v * h
    c, s = np.cos(th), np.sin(th)
    x = pose[..., 0] + dist * (a * c - b * s)
    y = pose[..., 1] + dist * (a * s + b * c)
    out = np.stack([x, y, th + dth], axis=-1)
    out[..., 2] = np.mod(out[..., 2] + np.pi, 2.0 * np.pi) - np.pi
    return out


@dataclass
class RobotState:
    """True pose, wheel speeds (left, right) and the encoder odometry pose of one robot or a batch."""

    pose: np.ndarray
    wheel: np.ndarray
    odom: np.ndarray
    command: np.ndarray = field(default_factory=lambda: np.zeros(2))


class TurtleBot3:
    """Simulated TurtleBot3 that holds its last (quantized, limited) command between steps.

    Like the real robot it has no command timeout. ``slip`` (per wheel, 0 = grip, 1 = spinning in
    place) is applied to the ground motion but not to the encoders, so the odometry drifts.
    """

    def __init__(self, initial_pose, params: TurtleBot3Params | None = None) -> None:
        self.params = params or TurtleBot3Params()
        pose = np.array(initial_pose, dtype=float)
        if pose.shape[-1:] != (3,) or not np.all(np.isfinite(pose)):
            raise ParameterError("initial_pose", initial_pose, "must be finite (x, y, theta)")
        self.slip = np.zeros(pose.shape[:-1] + (2,))
        self.state = RobotState(
            pose=pose, wheel=np.zeros(pose.shape[:-1] + (2,)), odom=pose.copy(),
            command=np.zeros(pose.shape[:-1] + (2,)),
        )

    def command(self, v, w) -> np.ndarray:
        """Set the velocity command as the firmware would: rounded to its resolution, then limited."""
        p = self.params
        v = np.clip(quantize(v, p.command_resolution), -p.v_max, p.v_max)
        w = np.clip(quantize(w, p.command_resolution), -p.w_max, p.w_max)
        self.state.command = np.stack(np.broadcast_arrays(v, w), axis=-1)
        return self.state.command

    def advance(self, dt: float) -> RobotState:
        """Integrate for ``dt`` seconds with the current command held."""
        p = self.params
        st = self.state
        target = wheel_speeds(st.command[..., 0], st.command[..., 1], p)
        h = dt / p.substeps
        decay = np.exp(-h / p.wheel_time_constant) if p.wheel_time_constant > 0 else 0.0
        # mean of an exponential approach over one substep, for the exact average velocity
        mean_frac = (1.0 - decay) * p.wheel_time_constant / h if p.wheel_time_constant > 0 else 0.0
        pose, odom, wheel = st.pose, st.odom, st.wheel
        for _ in range(p.substeps):
            mean_wheel = target + (wheel - target) * mean_frac
            v, w = body_velocity(mean_wheel, p, self.slip)
            pose = _advance_pose(pose, v, w, h)
            v_enc, w_enc = body_velocity(mean_wheel, p)
            odom = _advance_pose(odom, v_enc, w_enc, h)
            wheel = target + (wheel - target) * decay
        st.pose, st.odom, st.wheel = pose, odom, wheel
        return st

    @property
    def velocity(self) -> np.ndarray:
        """Current body velocity (v, w) over the ground."""
        v, w = body_velocity(self.state.wheel, self.params, self.slip)
        return np.stack([v, w], axis=-1)
