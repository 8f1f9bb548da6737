"""Matplotlib figures: a scene and a result, a solve's convergence, and the comparisons of
`jaxbump compare` and `jaxbump sweep`. Every function returns a Figure (or draws on `ax`)."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Polygon
from matplotlib.ticker import EngFormatter

import jaxbump.model.checker as verify_lib

VARIANT_COLORS = {"ga": "tab:blue", "ga+refine": "tab:orange", "memetic": "tab:green"}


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


def anytime(history, stages=()):
    """The anytime view: cycle time against wall time (left) and the GA's objective
    evaluations (right). The line is each generation's best individual (by E, so it may
    collide), runs one after the other; the points are the stages after the runs (the pool's
    fastest candidate the search finds clear), the star the returned plan. When more time
    stops paying, the curve is flat."""
    fig, (ax_w, ax_e) = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    stages = list(stages)
    for ax, x, label in (
        (ax_w, "wall_s", "wall time since the start (s, compilation included)"),
        (ax_e, "evaluations", "GA objective evaluations"),
    ):
        xs = np.asarray(getattr(history, x), float)
        ax.plot(
            xs,
            history.cycle_time,
            color="tab:blue",
            lw=1.2,
            drawstyle="steps-post",  # a value holds until the next generation's
            label="GA: best individual",
        )
        for b in np.flatnonzero(np.diff(history.run)) + 1:
            ax.axvline(xs[b], color="0.75", ls="--", lw=1)
        after = [s for s in stages if s.name != "choice" and np.isfinite(s.cycle_time)]
        if after:
            ax.plot(
                [getattr(s, x) for s in after],
                [s.cycle_time for s in after],
                "o",
                drawstyle="steps-post",
                ls="-",
                color="tab:orange",
                ms=5,
                label="stages: fastest clear candidate",
            )
            if ax is ax_w:
                for k, s in enumerate(after):  # staggered: stages can end close together
                    ax.annotate(
                        s.name,
                        (s.wall_s, s.cycle_time),
                        fontsize=7,
                        rotation=30,
                        xytext=(3, 4 + 9 * (k % 2)),
                        textcoords="offset points",
                    )
        for s in stages:
            if s.name == "choice":
                ax.plot(
                    getattr(s, x),
                    s.cycle_time,
                    "*",
                    color="tab:green",
                    ms=13,
                    label=f"returned: {s.cycle_time:.4f} s",
                )
        ax.set_xlabel(label)
        ax.grid(alpha=0.3)
    finite = np.asarray(history.cycle_time, float)
    finite = np.concatenate([finite[np.isfinite(finite)], [s.cycle_time for s in stages]])
    finite = finite[np.isfinite(finite)]
    if finite.size:  # early generations can be far slower: keep the end in view
        lo, hi = float(finite.min()), float(np.percentile(finite, 90))
        ax_w.set_ylim(lo - 0.05 * (hi - lo + 1e-9), hi + 0.05 * (hi - lo + 1e-9))
    ax_w.set_ylabel("cycle time (s)")
    ax_w.set_title("anytime: cycle time against wall time")
    ax_e.set_title("against evaluations")
    ax_e.xaxis.set_major_formatter(EngFormatter())  # 20k, 40k: no overlapping digits
    ax_e.legend(fontsize=8)
    return fig


def joints(scene, result, *, dwell: float = 0.0):
    """Joint angles and velocities against time over one cycle, task points marked."""
    from jaxbump.tools.export import trajectory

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


def _task_labels(ax, scene):
    for k, p in enumerate(scene.tasks):
        ax.plot(*p, "k*", ms=10)
        ax.annotate(
            str(k + 1), p, xytext=(5, 5), textcoords="offset points", fontsize=12, weight="bold"
        )
    ax.plot(*scene.base, "ks", ms=8, label="base")


def surface(scene, result=None, *, resolution: int = 200, ax=None):
    """The bump surface S_z (eq. 3) in 3D over the workspace, obstacles outlined on the floor
    and at the bump height (the paper's fig. 3b); with a result, the arm at every task point
    lifted onto the surface."""
    from jaxbump.model.objective import bump_height
    from jaxbump.world.problem import make_problem

    problem = make_problem(scene)
    t = np.linspace(0.0, 1.0, resolution)
    uu, vv = np.meshgrid(t, t, indexing="ij")
    zz = np.asarray(bump_height(problem, np.stack([uu, vv], -1).astype(np.float32)))
    xx, yy = scene.origin[0] + scene.size * uu, scene.origin[1] + scene.size * vv
    if ax is None:
        fig = plt.figure(figsize=(8, 6.5))
        ax = fig.add_subplot(projection="3d")
    else:
        fig = ax.figure
    ax.plot_surface(xx, yy, zz, cmap="viridis", linewidth=0, rstride=1, cstride=1, alpha=0.85)
    for poly in scene.obstacles:
        ring = np.vstack([poly, poly[:1]])
        ax.plot(ring[:, 0], ring[:, 1], 0.0, color="k", lw=1.2)
        ax.plot(ring[:, 0], ring[:, 1], scene.obstacle_height, color="0.2", lw=0.8, ls="--")
    if result is not None:
        tour_ids, task, _ = _arrays(scene, result)
        for i in range(len(tour_ids)):
            pts = verify_lib.forward_kinematics(scene, task[i])
            uv = (pts - scene.origin) / scene.size
            z = np.asarray(bump_height(problem, uv.astype(np.float32)))
            ax.plot(
                pts[:, 0], pts[:, 1], z + 0.02 * scene.obstacle_height, "-o", color="r", ms=2, lw=2
            )
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_zlabel("S_z")
    ax.set_title(
        f"{scene.name}: bump surface ({scene.grid}x{scene.grid} control points, "
        f"degree {scene.degree[0]},{scene.degree[1]})"
    )
    return fig


def configurations(scene, result, ax=None):
    """The arm at every task point (obstacles filled, task ids labelled), one colour per stop
    of the tour, numbered in visiting order."""
    fig, ax = _workspace_axes(scene, ax)
    tour_ids, task, _ = _arrays(scene, result)
    colors = plt.cm.viridis(np.linspace(0, 0.9, len(tour_ids)))
    for i, k in enumerate(tour_ids):
        _draw_arm(
            ax, scene, task[i], color=colors[i], lw=2.5, label=f"stop {i + 1}: task {int(k) + 1}"
        )
    _task_labels(ax, scene)
    ax.set_title(f"{scene.name}: the arm at every task point")
    ax.legend(loc="lower left", fontsize=8)
    return fig


def intermediates(scene, result, leg: int = 0, ax=None):
    """One leg of the tour: the configuration at its start and end task point (bold) and the r
    intermediate configurations between them (thin, numbered), with the tip's path."""
    fig, ax = _workspace_axes(scene, ax)
    tour_ids, task, inter = _arrays(scene, result)
    m = len(tour_ids)
    if not 0 <= leg < m:
        raise ValueError(f"leg must be in 0..{m - 1}, got {leg}")
    start, end = task[leg], task[(leg + 1) % m]
    configs = np.vstack([start[None], inter[leg], end[None]])
    # The sampler closes the motion (last config back to the first): keep this leg's moves.
    samples, move, _ = verify_lib.sample_motion(scene, configs, 0.005 * scene.size)
    moves = len(configs) - 1
    tips = verify_lib.forward_kinematics(scene, samples[move < moves])[:, -1]
    ax.plot(tips[:, 0], tips[:, 1], "-", color="tab:red", lw=1.2, label="tip path")
    a, b = int(tour_ids[leg]) + 1, int(tour_ids[(leg + 1) % m]) + 1
    _draw_arm(ax, scene, start, color="tab:blue", lw=3, label=f"at task {a}")
    for j, cfg in enumerate(inter[leg]):
        pts = _draw_arm(
            ax,
            scene,
            cfg,
            color="0.35",
            lw=1.2,
            alpha=0.8,
            label="intermediate" if j == 0 else None,
        )
        ax.annotate(
            str(j + 1),
            pts[-1],
            xytext=(3, -10),
            textcoords="offset points",
            fontsize=8,
            color="0.3",
        )
    _draw_arm(ax, scene, end, color="tab:green", lw=3, label=f"at task {b}")
    _task_labels(ax, scene)
    ax.set_title(
        f"{scene.name}: leg {leg + 1}, task {a} to task {b} ({len(inter[leg])} "
        "intermediate configurations)"
    )
    ax.legend(loc="lower left", fontsize=8)
    return fig


def animate(scene, result, path, *, fps: int = 20, frames: int = 160, dwell: float = 0.3):
    """The whole cycle as a GIF at `path` (joint-space interpolation, timed as the cycle time
    assumes; `dwell` s at each task point), written with matplotlib's PillowWriter. Returns
    the number of frames written."""
    from matplotlib.animation import FuncAnimation, PillowWriter

    from jaxbump.tools.export import trajectory

    traj = trajectory(scene, result, dwell=dwell)
    duration = float(traj.time[-1])
    times = np.linspace(0.0, duration, max(int(frames), 2))
    positions = np.stack(
        [np.interp(times, traj.time, traj.positions[:, j]) for j in range(traj.positions.shape[1])],
        axis=-1,
    )
    joints = verify_lib.forward_kinematics(scene, positions)
    fig, ax = _workspace_axes(scene)
    _task_labels(ax, scene)
    (arm,) = ax.plot([], [], "-o", color="tab:blue", lw=3, ms=4)
    (trail,) = ax.plot([], [], "-", color="tab:red", lw=1)
    label = ax.set_title("")

    def draw(i):
        arm.set_data(joints[i, :, 0], joints[i, :, 1])
        trail.set_data(joints[: i + 1, -1, 0], joints[: i + 1, -1, 1])
        label.set_text(f"{scene.name}: t = {times[i]:.2f} s of {duration:.2f} s")
        return arm, trail, label

    anim = FuncAnimation(fig, draw, frames=len(times), blit=False)
    anim.save(str(path), writer=PillowWriter(fps=fps))
    plt.close(fig)
    return len(times)


def compare(rows, table: str):
    """`jaxbump compare`: per variant over seeds, the cycle time, position error and wall time
    (median as a bar), the collision-free share, E against wall time, and `table`."""
    variants = list(dict.fromkeys(r["variant"] for r in rows))
    fig, axes = plt.subplots(2, 3, figsize=(14, 8))
    panels = (
        ("cycle_time", "cycle time (s)", False),
        ("max_position_error", "max position error (world units)", True),
        ("wall_time_s", "wall time (s)", False),
    )
    for ax, (key, label, log) in zip(axes[0], panels, strict=True):
        for i, v in enumerate(variants):
            ys = [r[key] for r in rows if r["variant"] == v]
            ax.scatter(
                np.full(len(ys), i) + np.linspace(-0.15, 0.15, len(ys)),
                ys,
                color=VARIANT_COLORS.get(v),
                alpha=0.8,
            )
            ax.hlines(np.median(ys), i - 0.3, i + 0.3, color="k", lw=1)
        ax.set_xticks(range(len(variants)), variants)
        ax.set_ylabel(label)
        if log:
            ax.set_yscale("log")
        ax.grid(alpha=0.3)
    ax = axes[1, 0]
    rates = [np.mean([r["collision_free"] for r in rows if r["variant"] == v]) for v in variants]
    ax.bar(range(len(variants)), rates, color=[VARIANT_COLORS.get(v) for v in variants])
    ax.set_xticks(range(len(variants)), variants)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("collision-free share of seeds (exact check)")
    ax.grid(alpha=0.3, axis="y")
    ax = axes[1, 1]
    for v in variants:
        if v == "ga+refine":
            continue  # its GA curve is the ga curve; the refinement is one final step
        for j, r in enumerate(rr for rr in rows if rr["variant"] == v):
            h = r["history"]
            ax.plot(
                h.wall_s,
                h.best_energy,
                color=VARIANT_COLORS.get(v),
                alpha=0.6,
                label=v if j == 0 else None,
            )
    for r in rows:
        if r["variant"] == "ga+refine":
            ax.scatter(
                r["wall_time_s"],
                r["objective"],
                color=VARIANT_COLORS["ga+refine"],
                marker="x",
                label="ga+refine (final, eq. 9)",
            )
    handles, labels = ax.get_legend_handles_labels()
    uniq = dict(zip(labels, handles, strict=True))
    ax.legend(uniq.values(), uniq.keys())
    ax.set_xlabel("wall time (s), compilation included")
    ax.set_ylabel("best search E")
    ax.set_yscale("log")
    ax.grid(alpha=0.3)
    axes[1, 2].axis("off")
    axes[1, 2].text(0, 0.5, table.replace("  ", " "), family="monospace", fontsize=7, va="center")
    fig.suptitle("GA variants over seeds")
    fig.tight_layout()
    return fig


def sweep(rows: list[dict]):
    """`jaxbump sweep`: one panel per scene, every run's cycle time against its rates (filled:
    collision-free by the exact checker, hollow: collides), the median of the feasible runs as
    a bar."""
    scenes = list(dict.fromkeys(r["scene"] for r in rows))
    fig, axes = plt.subplots(
        1, len(scenes), figsize=(max(4.5, 1.2 * _num_rates(rows)) * len(scenes), 4), squeeze=False
    )
    for ax, scene in zip(axes[0], scenes, strict=True):
        mine = [r for r in rows if r["scene"] == scene]
        combos = list(
            dict.fromkeys(
                (r["crossover_rate"], r["mutation_rate"], r["mutation_sigma"]) for r in mine
            )
        )
        for i, combo in enumerate(combos):
            group = [
                r
                for r in mine
                if (r["crossover_rate"], r["mutation_rate"], r["mutation_sigma"]) == combo
            ]
            jitter = np.linspace(-0.15, 0.15, len(group)) if len(group) > 1 else [0.0]
            for dx, r in zip(jitter, group, strict=True):
                ax.scatter(
                    i + dx,
                    r["cycle_time"],
                    s=30,
                    color="C0",
                    facecolors="C0" if r["feasible"] else "none",
                    zorder=3,
                )
            ok = [r["cycle_time"] for r in group if r["feasible"]]
            if ok:
                ax.hlines(np.median(ok), i - 0.3, i + 0.3, color="C3", lw=2, zorder=2)
        ax.set_xticks(range(len(combos)))
        ax.set_xticklabels([f"pc {c:g}\npm {m:g}\nσ {g:g}" for c, m, g in combos], fontsize=8)
        ax.set_title(scene)
        ax.set_ylabel("cycle time (s)")
        ax.grid(axis="y", alpha=0.3)
    fig.suptitle("sweep: cycle time per run (filled: collision-free; red: median of those)")
    fig.tight_layout()
    return fig


def _num_rates(rows) -> int:
    return len({(r["crossover_rate"], r["mutation_rate"], r["mutation_sigma"]) for r in rows})
