"""Matplotlib figures of a scene and a result. Every function returns a Figure."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Polygon

import jaxbump.checker as verify_lib


def _workspace_axes(scene, ax=None):
    if ax is None:
        fig, ax = plt.subplots(figsize=(6.4, 6.4))
    else:
        fig = ax.figure
    lo, size = scene.origin, scene.size
    ax.add_patch(plt.Rectangle(lo, size, size, fill=False, ec="0.3", lw=1.5))
    for poly in scene.obstacles:
        ax.add_patch(Polygon(poly, closed=True, fc="0.55", ec="0.2", lw=1.0, alpha=0.9))
    ax.set_xlim(lo[0] - 0.02 * size, lo[0] + 1.02 * size)
    ax.set_ylim(lo[1] - 0.02 * size, lo[1] + 1.02 * size)
    ax.set_aspect("equal")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    return fig, ax


def _arrays(scene, result):
    return verify_lib.solution_arrays(scene, result)


def _draw_arm(ax, scene, theta, **style):
    joints = verify_lib.forward_kinematics(scene, np.asarray(theta, float))
    ax.plot(joints[:, 0], joints[:, 1], "-o", ms=3, **style)
    return joints


def tour(scene, result, ax=None):
    """Obstacles, numbered task points, the arm at every task point and the tip's closed path
    through the whole motion (intermediates included)."""
    fig, ax = _workspace_axes(scene, ax)
    tour_ids, task, inter = _arrays(scene, result)
    configs = verify_lib.sequence(task, inter)
    samples, _, _ = verify_lib.sample_motion(scene, configs, 0.01 * scene.size)
    tips = verify_lib.forward_kinematics(scene, samples)[:, -1]
    tips = np.vstack([tips, tips[:1]])
    ax.plot(tips[:, 0], tips[:, 1], "-", color="tab:red", lw=1.2, label="tip path")
    colors = plt.cm.viridis(np.linspace(0, 0.9, len(tour_ids)))
    for i in range(len(tour_ids)):
        _draw_arm(ax, scene, task[i], color=colors[i], lw=2, alpha=0.9)
    for k, p in enumerate(scene.tasks):
        ax.plot(*p, "k*", ms=10)
        ax.annotate(
            str(k + 1), p, xytext=(5, 5), textcoords="offset points", fontsize=12, weight="bold"
        )
    ax.plot(*scene.base, "ks", ms=8)
    order = "-".join(str(int(t) + 1) for t in tour_ids) + f"-{int(tour_ids[0]) + 1}"
    title = f"{scene.name}: tour {order}"
    if hasattr(result, "cycle_time"):
        title += f", cycle {result.cycle_time:.3f} s"
        title += ", collision-free" if result.collision_free else ", COLLIDES"
    ax.set_title(title)
    ax.legend(loc="lower left")
    return fig


def convergence(history, ax=None):
    """Best and mean E per generation, runs one after the other."""
    if ax is None:
        fig, ax = plt.subplots(figsize=(7, 4))
    else:
        fig = ax.figure
    gen = np.arange(1, len(history.best_energy) + 1)
    ax.plot(gen, history.best_energy, label="best E", color="tab:blue")
    ax.plot(gen, history.mean_energy, label="mean E", color="tab:orange", alpha=0.7)
    for b in np.flatnonzero(np.diff(history.run)) + 1:
        ax.axvline(b + 0.5, color="0.6", ls="--", lw=1)
    ax.set_yscale("log")
    ax.set_xlabel("generation (all runs)")
    ax.set_ylabel("E (search objective)")
    ax.set_title("convergence")
    ax.legend()
    ax.grid(alpha=0.3)
    return fig


def joints(scene, result, *, dwell: float = 0.0):
    """Joint angles and velocities against time over one cycle, task points marked."""
    from jaxbump.export import trajectory

    traj = trajectory(scene, result, dwell=dwell)
    fig, (ax_q, ax_v) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for j in range(traj.positions.shape[1]):
        ax_q.plot(traj.time, traj.positions[:, j], label=f"joint {j + 1}")
        # velocities are constant over each move: draw them as steps
        ax_v.step(traj.time, traj.velocities[:, j], where="post", label=f"joint {j + 1}")
    for v in np.unique(scene.joint_velocity):  # the velocity limits
        ax_v.axhline(v, color="0.8", lw=0.8)
        ax_v.axhline(-v, color="0.8", lw=0.8)
    top = ax_q.get_ylim()[1]
    for t, task in zip(traj.time, traj.task, strict=True):
        if task:
            for ax in (ax_q, ax_v):
                ax.axvline(t, color="0.6", ls=":", lw=1)
            ax_q.annotate(
                str(task), (t, top), xytext=(2, -12), textcoords="offset points", fontsize=9
            )
    ax_q.set_ylabel("angle (rad)")
    ax_v.set_ylabel("velocity (rad/s)")
    ax_v.set_xlabel("time (s)")
    ax_q.set_title(f"{scene.name}: joint motion over one cycle ({traj.duration:.3f} s)")
    ax_q.legend(loc="upper right", fontsize=8)
    ax_q.grid(alpha=0.3)
    ax_v.grid(alpha=0.3)
    return fig
