"""The closed loop: leader on a path, followers under the formation controller, camera in between.

One control step per camera frame, at ``t_k = k / rate``:

1. the camera exposes the true poses at ``t_k`` and delivers the frame exposed ``latency`` frames
   earlier (or nothing, if that frame was dropped);
2. the leader receives its path command for ``t_k``;
3. on a delivered frame the controller computes new follower commands from the measured poses
   and the leader's commanded velocity; otherwise every robot keeps its last command, as a real
   TurtleBot3 does;
4. all robots move for one frame period with their commands held.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from snpd.formation import FormationController, offset_point, relative_pose
from snpd.sim.paths import LeaderPath
from snpd.sim.turtlebot3 import TurtleBot3, TurtleBot3Params

__all__ = ["Camera", "run_formation", "SERIES_FIELDS"]


class Camera(Protocol):
    def frame(self, true_poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...


# name -> trailing shape per follower (leader fields have no follower axis)
SERIES_FIELDS = (
    "t", "valid", "leader_pose", "follower_pose", "leader_meas", "follower_meas", "leader_cmd",
    "e_x", "e_y", "e_x_true", "e_y_true", "weights_x", "weights_y", "P_x", "P_y",
    "u_x", "u_y", "v_raw", "w_raw", "v", "w", "saturated",
)


def run_formation(
    path: LeaderPath,
    follower_initial: Any,
    controller: FormationController,
    camera: Camera,
    duration: float,
    rate: float,
    robot: TurtleBot3Params | None = None,
    leader_initial: Any = None,
) -> dict[str, np.ndarray]:
    """Simulate the formation for ``duration`` seconds; return the time series.

    ``follower_initial`` is ``(3,)`` or ``(n_followers, 3)`` world poses. Every series has time as its
    first axis; follower quantities then have a follower axis.
    """
    robot = robot or TurtleBot3Params()
    dt = 1.0 / rate
    n_steps = int(round(duration * rate))
    fol0 = np.atleast_2d(np.asarray(follower_initial, dtype=float))
    n_f = fol0.shape[0]
    leader = TurtleBot3(path.initial_pose if leader_initial is None else leader_initial, robot)
    followers = TurtleBot3(fol0, robot)
    d = controller.params.d
    ref = controller.reference

    out: dict[str, np.ndarray] = {
        "t": np.arange(n_steps) * dt,
        "valid": np.zeros(n_steps, dtype=bool),
        "leader_pose": np.empty((n_steps, 3)),
        "leader_meas": np.full((n_steps, 3), np.nan),
        "leader_cmd": np.empty((n_steps, 2)),
        "saturated": np.zeros((n_steps, n_f), dtype=bool),
    }
    for name in ("follower_pose", "follower_meas"):
        out[name] = np.full((n_steps, n_f, 3), np.nan)
    for name in ("weights_x", "weights_y"):
        out[name] = np.empty((n_steps, n_f, 2))
    for name in ("P_x", "P_y"):
        out[name] = np.empty((n_steps, n_f, 2, 2))
    for name in ("e_x", "e_y", "e_x_true", "e_y_true", "u_x", "u_y", "v_raw", "w_raw", "v", "w"):
        out[name] = np.full((n_steps, n_f), np.nan)

    last = None
    for k in range(n_steps):
        t = k * dt
        true = np.concatenate([leader.state.pose[None, :], followers.state.pose], axis=0)
        meas, valid = camera.frame(true)
        v_lead, w_lead = path.command(t)
        leader.command(v_lead, w_lead)
        lead_cmd = np.array([float(v_lead), float(w_lead)])
        if bool(valid):
            last = controller.step(meas[0], meas[1:], lead_cmd, t)
            followers.command(last.v, last.w)
            out["leader_meas"][k] = meas[0]
            out["follower_meas"][k] = meas[1:]
        out["valid"][k] = bool(valid)
        out["t"][k] = t
        out["leader_pose"][k] = leader.state.pose
        out["follower_pose"][k] = followers.state.pose
        out["leader_cmd"][k] = lead_cmd
        xh_t, yh_t = offset_point(relative_pose(leader.state.pose, followers.state.pose), d)
        out["e_x_true"][k] = ref[0] - xh_t
        out["e_y_true"][k] = ref[1] - yh_t
        if last is not None:
            for name in ("e_x", "e_y", "u_x", "u_y", "v_raw", "w_raw", "v", "w", "saturated"):
                out[name][k] = getattr(last, name)
            out["weights_x"][k] = controller.neuron_x.w
            out["weights_y"][k] = controller.neuron_y.w
            out["P_x"][k] = controller.neuron_x.P
            out["P_y"][k] = controller.neuron_y.P
        else:
            out["weights_x"][k] = controller.neuron_x.w0
            out["weights_y"][k] = controller.neuron_y.w0
            out["P_x"][k] = controller.neuron_x.P0
            out["P_y"][k] = controller.neuron_y.P0
            out["v"][k] = out["w"][k] = 0.0
        leader.advance(dt)
        followers.advance(dt)
    return out
