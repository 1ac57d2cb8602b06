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
* ``substeps`` 1: chosen. Within a control step the command is constant, so the wheel speeds, the
  body velocities and the heading are known in closed form; the position integral is done by
  3-point Gauss-Legendre quadrature per substep, which one substep already makes exact to well
  under a micrometre (a test compares against 2000 fine steps).

Every function works on arrays with leading batch dimensions: a pose is ``(..., 3)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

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
    substeps: int = 1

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


# 3-point Gauss-Legendre nodes and weights on [0, 1]: exact for polynomials up to degree 5
_GL_NODES = 0.5 * (1.0 + np.array([-np.sqrt(0.6), 0.0, np.sqrt(0.6)]))
_GL_WEIGHTS = np.array([5.0, 8.0, 5.0]) / 18.0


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
        self._factors: tuple[float, tuple[np.ndarray, ...]] | None = None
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

        Each wheel approaches its commanded speed exponentially, so over a substep of ``h`` s the
        body velocity is ``v(t) = v_T + (v_0 - v_T) exp(-t / tau)`` (likewise ``omega``) and the heading
        is its exact integral; ``x`` and ``y`` integrate ``v cos(theta)`` and ``v sin(theta)`` by 3-point
        Gauss-Legendre quadrature.
        """
        p = self.params
        st = self.state
        h = dt / p.substeps
        target = wheel_speeds(st.command[..., 0], st.command[..., 1], p)
        lag = self._lag_factors(h)
        if not self._odom_diverged and np.any(self.slip):
            self._odom_diverged = True  # from now on the encoders and the ground disagree
        pose, odom, wheel = st.pose, st.odom, st.wheel
        for _ in range(p.substeps):
            gap = wheel - target
            new_pose = self._integrate(pose, target, gap, self.slip, h, lag)
            odom = self._integrate(odom, target, gap, 0.0, h, lag) if self._odom_diverged else new_pose
            pose = new_pose
            wheel = target + gap * lag[2][..., None]
        st.pose, st.odom, st.wheel = _wrap(pose), (_wrap(odom) if odom is not pose else pose.copy()), wheel
        return st

    def _integrate(self, pose, target, gap, slip, h, lag) -> np.ndarray:
        E, G, e_end, g_end = lag
        v_t, w_t = body_velocity(target, self.params, slip)
        dv, dw = body_velocity(gap, self.params, slip)  # body velocity is linear in the wheel speeds
        t = h * _GL_NODES.reshape((3,) + (1,) * v_t.ndim)
        theta = pose[..., 2] + w_t * t + dw * G
        v = v_t + dv * E
        vc, vs = v * np.cos(theta), v * np.sin(theta)
        wq = h * _GL_WEIGHTS
        out = np.empty(np.broadcast_shapes(pose.shape, v_t.shape + (3,)))
        out[..., 0] = pose[..., 0] + (wq[0] * vc[0] + wq[1] * vc[1] + wq[2] * vc[2])
        out[..., 1] = pose[..., 1] + (wq[0] * vs[0] + wq[1] * vs[1] + wq[2] * vs[2])
        out[..., 2] = pose[..., 2] + w_t * h + dw * g_end
        return out

    def _lag_factors(self, h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """For a substep of ``h`` s: ``exp(-t/tau)`` and ``tau (1 - exp(-t/tau))`` at the quadrature
        nodes (leading axis) and at ``t = h`` (all zero for no lag)."""
        if self._factors is None or self._factors[0] != h:
            tau = self._tau[..., 0]
            lagged = tau > 0
            safe = np.where(lagged, tau, 1.0)
            t = h * _GL_NODES.reshape((3,) + (1,) * tau.ndim)
            E = np.where(lagged, np.exp(-t / safe), 0.0)
            G = np.where(lagged, safe * (1.0 - E), 0.0)
            e_end = np.where(lagged, np.exp(-h / safe), 0.0)
            g_end = np.where(lagged, safe * (1.0 - e_end), 0.0)
            self._factors = (h, (E, G, e_end, g_end))
        return self._factors[1]

    @property
    def velocity(self) -> np.ndarray:
        """Current body velocity (v, w) over the ground."""
        v, w = body_velocity(self.state.wheel, self.params, self.slip)
        return np.stack([v, w], axis=-1)
