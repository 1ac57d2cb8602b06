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
from typing import Any

import numpy as np

from snpd.errors import ParameterError

__all__ = ["TurtleBot3Params", "RobotState", "TurtleBot3", "quantize", "wheel_speeds", "body_velocity", "integrate_arcs"]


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


def _sinc(a: np.ndarray) -> np.ndarray:
    """sin(a)/a; by its Taylor series where every |a| < 0.05 (exact to round-off there, and the
    usual case: a substep turns a robot by thousandths of a radian)."""
    if np.max(np.abs(a), initial=0.0) < 0.05:
        a2 = a * a
        return 1.0 - a2 / 6.0 * (1.0 - a2 / 20.0 * (1.0 - a2 / 42.0))
    safe = np.where(a == 0.0, 1.0, a)
    return np.where(a == 0.0, 1.0, np.sin(safe) / safe)


def integrate_arcs(pose: np.ndarray, v: np.ndarray, w: np.ndarray, h: float) -> np.ndarray:
    """Pose after consecutive arcs of ``h`` seconds each with constant ``(v[i], w[i])`` (axis 0: arcs).

    Exact for each arc: the chord has length ``v h sinc(w h / 2)`` and points along the heading at
    the middle of the arc. The heading is not wrapped.
    """
    dth = w * h
    heading = pose[..., 2] + np.concatenate([np.zeros_like(dth[:1]), np.cumsum(dth[:-1], axis=0)])
    mid = heading + 0.5 * dth
    chord = v * h * _sinc(0.5 * dth)
    out = np.empty_like(pose)
    # cumsum adds in order whatever the array's shape; np.sum may pair terms differently for a
    # single run than for a batch, and a batch member must reproduce its single run bit for bit
    out[..., 0] = pose[..., 0] + np.cumsum(chord * np.cos(mid), axis=0)[-1]
    out[..., 1] = pose[..., 1] + np.cumsum(chord * np.sin(mid), axis=0)[-1]
    out[..., 2] = heading[-1] + dth[-1]
    return out


def _wrap(pose: np.ndarray) -> np.ndarray:
    pose[..., 2] = np.mod(pose[..., 2] + np.pi, 2.0 * np.pi) - np.pi
    return pose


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

    def __init__(self, initial_pose, params: TurtleBot3Params | None = None, wheel_time_constant: Any = None) -> None:
        """``wheel_time_constant`` overrides ``params.wheel_time_constant`` with one value per robot
        (an array broadcastable to the batch shape), for batches of runs with different lags."""
        self.params = params or TurtleBot3Params()
        pose = np.array(initial_pose, dtype=float)
        if pose.shape[-1:] != (3,) or not np.all(np.isfinite(pose)):
            raise ParameterError("initial_pose", initial_pose, "must be finite (x, y, theta)")
        tau = np.asarray(self.params.wheel_time_constant if wheel_time_constant is None else wheel_time_constant, dtype=float)
        if not np.all(np.isfinite(tau)) or np.any(tau < 0):
            raise ParameterError("robot.wheel_time_constant", tau.tolist(), "must be finite and >= 0")
        self._tau = np.broadcast_to(tau, pose.shape[:-1])[..., None]  # per robot, against the wheel axis
        self._factors: tuple[float, np.ndarray, np.ndarray] | None = None
        self.slip = np.zeros(pose.shape[:-1] + (2,))
        self._odom_diverged = False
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
        """Integrate for ``dt`` seconds with the current command held.

        Each of the ``substeps`` arcs uses the exact mean wheel speeds over its interval (the wheels
        approach their targets exponentially), so the only approximation is constant body velocity
        within a substep. All substeps are computed at once along a leading axis.
        """
        p = self.params
        st = self.state
        n = p.substeps
        h = dt / n
        target = wheel_speeds(st.command[..., 0], st.command[..., 1], p)
        decay, mean_frac = self._lag_factors(h)
        powers = decay[None] ** np.arange(n).reshape((n,) + (1,) * decay.ndim)  # decay^i, i = 0..n-1
        gap = st.wheel - target
        mean_wheel = target + gap * (powers * mean_frac)
        if not self._odom_diverged and np.any(self.slip):
            self._odom_diverged = True  # from now on the encoders and the ground disagree
        v, w = body_velocity(mean_wheel, p, self.slip)
        pose = _wrap(integrate_arcs(st.pose, v, w, h))
        if self._odom_diverged:
            v_enc, w_enc = body_velocity(mean_wheel, p)
            st.odom = _wrap(integrate_arcs(st.odom, v_enc, w_enc, h))
        else:
            st.odom = pose.copy()
        st.pose = pose
        st.wheel = target + gap * (powers[-1] * decay)
        return st

    def _lag_factors(self, h: float) -> tuple[np.ndarray, np.ndarray]:
        """Per substep of ``h`` s: the wheel-speed decay ``exp(-h/tau)`` and the mean fraction of the
        remaining gap over the substep, ``tau (1 - decay) / h`` (0 and 0 for no lag)."""
        if self._factors is None or self._factors[0] != h:
            tau = self._tau
            lagged = tau > 0
            safe = np.where(lagged, tau, 1.0)
            decay = np.where(lagged, np.exp(-h / safe), 0.0)
            mean_frac = np.where(lagged, (1.0 - decay) * safe / h, 0.0)
            self._factors = (h, decay, mean_frac)
        return self._factors[1], self._factors[2]

    @property
    def velocity(self) -> np.ndarray:
        """Current body velocity (v, w) over the ground."""
        v, w = body_velocity(self.state.wheel, self.params, self.slip)
        return np.stack([v, w], axis=-1)
