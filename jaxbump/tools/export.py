"""The planned cycle as a time-parameterized joint trajectory, and its JSON / CSV export.

The timing is exactly the one the cycle time assumes (eqs. 6-7): every move between successive
configurations lasts max_j |dtheta_j| / thetadot_j, all joints move linearly and arrive
together, and the tip does not stop at a task point unless `dwell` > 0 adds a stop there.
With continuous joints each joint turns the shorter way, and positions are reported unwrapped
(cumulative from the first configuration), so that linear interpolation between two points is
the motion itself.
"""

from __future__ import annotations

import json
import math
from typing import NamedTuple

import numpy as np

from jaxbump.model import checker
from jaxbump.world import tabular
from jaxbump.world.scene import Scene


class Trajectory(NamedTuple):
    """Waypoints of the closed cycle, NumPy float64.

    time:       (T,) s from the start, non-decreasing; time[-1] is the cycle time (+ dwells).
    positions:  (T, n) rad.
    velocities: (T, n) rad/s: of the move that starts at this point (0 during a dwell and at the
                last point, where the cycle ends back at its first configuration, at rest).
    tips:       (T, 2) world units, the end-effector.
    task:       (T,) int: the 1-based task id where the tip is at a task point, else 0.
    """

    time: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    tips: np.ndarray
    task: np.ndarray

    @property
    def duration(self) -> float:
        return float(self.time[-1])


def trajectory(scene: Scene, result, *, dwell: float = 0.0, rate: float | None = None):
    """The closed motion of a result (or Plan, or result mapping) as a Trajectory.

    Args:
      dwell: seconds to stay at every task point (the arrival and the departure are then two
        points with the same positions).
      rate: if given (Hz), resample: a point every 1 / rate s, plus the instant of every task
        point (so each task appears exactly once), plus the end of the cycle.
    """
    if not (math.isfinite(dwell) and dwell >= 0):
        raise ValueError(f"dwell must be a finite number >= 0, got {dwell}")
    if rate is not None and not (math.isfinite(rate) and rate > 0):
        raise ValueError(f"rate must be a finite number > 0, got {rate}")
    tour, task, inter = checker.solution_arrays(scene, result)
    configs = checker.sequence(task, inter)
    delta = checker.move_deltas(scene, configs)
    durations = np.max(np.abs(delta) / scene.joint_velocity, axis=-1)
    r = inter.shape[1]
    times, positions, velocities, labels = [0.0], [configs[0]], [], [int(tour[0]) + 1]
    if dwell > 0:
        times.append(dwell)
        positions.append(configs[0])
        velocities.append(np.zeros(scene.num_joints))
        labels.append(int(tour[0]) + 1)
    for k, (d, dt) in enumerate(zip(delta, durations, strict=True)):
        arriving = (k + 1) % (1 + r) == 0  # the move ends on a task configuration
        label = int(tour[((k + 1) // (1 + r)) % len(tour)]) + 1 if arriving else 0
        if dt > 0:
            velocities.append(d / dt)  # of the point the move starts from
            times.append(times[-1] + dt)
            positions.append(positions[-1] + d)
            labels.append(label)
        elif label:
            labels[-1] = label  # a zero-length move onto a task: mark the point already there
        if label and dwell > 0 and k + 1 < len(delta):
            times.append(times[-1] + dwell)
            positions.append(positions[-1])
            velocities.append(np.zeros(scene.num_joints))
            labels.append(label)
    velocities.append(np.zeros(scene.num_joints))  # the cycle ends at rest
    traj = _make(scene, np.array(times), np.array(positions), np.array(velocities), labels)
    return traj if rate is None else resample(scene, traj, rate)


def _make(scene, times, positions, velocities, labels):
    tips = checker.forward_kinematics(scene, positions)[:, -1]
    return Trajectory(times, positions, velocities, tips, np.array(labels, int))


def resample(scene: Scene, traj: Trajectory, rate: float) -> Trajectory:
    """Points every 1 / rate s on the piecewise-linear path, plus the task instants and the end."""
    end = traj.duration
    grid = np.arange(0.0, end, 1.0 / rate)
    task_times = traj.time[traj.task > 0]
    times = np.unique(np.concatenate([grid, task_times, [end]]))
    # the segment each time falls in: the last waypoint at or before it (the move starting there)
    seg = np.clip(np.searchsorted(traj.time, times, side="right") - 1, 0, len(traj.time) - 1)
    span = np.diff(traj.time, append=traj.time[-1])
    frac = np.where(
        span[seg] > 0, (times - traj.time[seg]) / np.where(span[seg] > 0, span[seg], 1), 0
    )
    nxt = np.minimum(seg + 1, len(traj.time) - 1)
    positions = traj.positions[seg] + frac[:, None] * (traj.positions[nxt] - traj.positions[seg])
    velocities = traj.velocities[seg]
    labels = np.zeros(len(times), int)
    for t, task_id in zip(task_times, traj.task[traj.task > 0], strict=True):
        i = int(np.searchsorted(times, t))
        if labels[i] == 0:
            labels[i] = task_id
    return _make(scene, times, positions, velocities, labels)


def joint_names(n: int) -> list[str]:
    return [f"joint_{j + 1}" for j in range(n)]


def to_joint_trajectory(traj: Trajectory) -> dict:
    """The ROS trajectory_msgs/JointTrajectory layout: joint_names, and points with positions,
    velocities and time_from_start as {sec, nanosec}."""
    points = []
    for t, q, v in zip(traj.time, traj.positions, traj.velocities, strict=True):
        ns = round(float(t) * 1e9)
        points.append(
            {
                "positions": [float(x) for x in q],
                "velocities": [float(x) for x in v],
                "time_from_start": {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000},
            }
        )
    return {"joint_names": joint_names(traj.positions.shape[1]), "points": points}


def to_csv(traj: Trajectory) -> str:
    """CSV with the header t,joint_1..joint_n,x_tip,y_tip,task (task empty between tasks)."""
    columns = ["t", *joint_names(traj.positions.shape[1]), "x_tip", "y_tip", "task"]
    rows = (
        [float(t), *(float(x) for x in q), float(tip[0]), float(tip[1]), int(task) or None]
        for t, q, tip, task in zip(traj.time, traj.positions, traj.tips, traj.task, strict=True)
    )
    return tabular.to_csv(columns, rows)


def to_json(traj: Trajectory) -> str:
    return json.dumps(to_joint_trajectory(traj), indent=1)
