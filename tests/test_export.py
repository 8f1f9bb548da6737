import json

import numpy as np
import pytest
from conftest import small_scene

from jaxbump import parse_scene, trajectory
from jaxbump.model.checker import forward_kinematics
from jaxbump.model.objective import cycle_time
from jaxbump.tools.cli import main
from jaxbump.tools.export import to_csv, to_joint_trajectory
from jaxbump.world.problem import Plan, make_problem

SCENE = """
name = "two-link"
[workspace]
origin = [-5.0, -5.0]
size = 10.0
[robot]
base = [0.0, 0.0]
link_lengths = [2.0, 1.0]
joint_velocity = [0.5, 1.5]
CONT
[[task]]
point = [3.0, 0.0]
[[task]]
point = [0.0, 2.5]
[[task]]
point = [-2.0, -1.0]
[objective]
intermediate = 2
"""


def _ik(scene, p, elbow=1.0):
    l1, l2 = scene.link_lengths
    d = np.linalg.norm(p)
    q2 = elbow * np.arccos(np.clip((d * d - l1 * l1 - l2 * l2) / (2 * l1 * l2), -1, 1))
    q1 = np.arctan2(p[1], p[0]) - np.arctan2(l2 * np.sin(q2), l1 + l2 * np.cos(q2))
    return np.mod([q1, q2], 2 * np.pi)


def _plan(scene, seed=0):
    rng = np.random.default_rng(seed)
    tour = rng.permutation(3)
    task = np.array([_ik(scene, scene.tasks[t], rng.choice([-1, 1])) for t in tour])
    inter = rng.uniform(0, 2 * np.pi, (3, 2, 2))
    return Plan(tour, task, inter)


@pytest.mark.parametrize("continuous", [False, True])
def test_timing_matches_cycle_time_and_limits(continuous):
    scene = parse_scene(SCENE.replace("CONT", f"continuous = {str(continuous).lower()}"))
    for seed in range(3):
        plan = _plan(scene, seed)
        traj = trajectory(scene, plan)
        tc = float(cycle_time(make_problem(scene), plan))
        assert traj.duration == pytest.approx(tc, rel=1e-5)
        assert np.all(np.diff(traj.time) > 0)
        # no joint faster than its limit, and velocity x duration = displacement on every move
        assert np.all(np.abs(traj.velocities) <= scene.joint_velocity * (1 + 1e-9))
        moved = traj.velocities[:-1] * np.diff(traj.time)[:, None]
        np.testing.assert_allclose(moved, np.diff(traj.positions, axis=0), atol=1e-9)
        # at least one joint moves at its limit on every move (the slowest joint sets the time)
        share = np.max(np.abs(traj.velocities[:-1]) / scene.joint_velocity, axis=1)
        np.testing.assert_allclose(share, 1.0, atol=1e-9)
        # the tip is on each task point at its stamped time, and the cycle closes
        marked = traj.task > 0
        np.testing.assert_allclose(traj.tips[marked], scene.tasks[traj.task[marked] - 1], atol=1e-9)
        assert sorted(set(traj.task[marked].tolist())) == [1, 2, 3]
        np.testing.assert_allclose(traj.tips[-1], traj.tips[0], atol=1e-9)


def test_dwell_adds_stops():
    scene = parse_scene(SCENE.replace("CONT", ""))
    plan = _plan(scene, 1)
    base = trajectory(scene, plan)
    traj = trajectory(scene, plan, dwell=0.5)
    assert traj.duration == pytest.approx(base.duration + 3 * 0.5)
    stops = np.flatnonzero(np.all(traj.velocities == 0, axis=1))[:-1]
    assert len(stops) == 3
    np.testing.assert_allclose(np.diff(traj.time)[stops], 0.5)


def test_resampled_stays_on_the_path():
    scene = parse_scene(SCENE.replace("CONT", ""))
    plan = _plan(scene, 2)
    way = trajectory(scene, plan)
    res = trajectory(scene, plan, rate=20.0)
    grid = np.arange(0, way.duration, 0.05)
    assert np.all(np.isin(np.round(grid, 9), np.round(res.time, 9)))
    assert res.time[-1] == pytest.approx(way.duration)
    for j in range(2):
        np.testing.assert_allclose(
            res.positions[:, j], np.interp(res.time, way.time, way.positions[:, j]), atol=1e-9
        )
    np.testing.assert_allclose(res.tips, forward_kinematics(scene, res.positions)[:, -1])
    marked = res.task > 0
    assert sorted(res.task[marked].tolist()) == sorted(way.task[way.task > 0].tolist())
    np.testing.assert_allclose(res.tips[marked], scene.tasks[res.task[marked] - 1], atol=1e-9)


def test_json_layout_and_csv_header():
    scene = parse_scene(SCENE.replace("CONT", ""))
    traj = trajectory(scene, _plan(scene))
    doc = json.loads(json.dumps(to_joint_trajectory(traj)))
    assert doc["joint_names"] == ["joint_1", "joint_2"]
    p = doc["points"][1]
    assert set(p) == {"positions", "velocities", "time_from_start"}
    assert set(p["time_from_start"]) == {"sec", "nanosec"}
    t = p["time_from_start"]["sec"] + p["time_from_start"]["nanosec"] * 1e-9
    assert t == pytest.approx(traj.time[1], abs=1e-9)
    lines = to_csv(traj).splitlines()
    assert lines[0] == "t,joint_1,joint_2,x_tip,y_tip,task"
    assert len(lines) == len(traj.time) + 1
    assert lines[2].endswith(",")  # an intermediate configuration: empty task


def test_cli_export(configs, tmp_path):
    out = tmp_path / "run"
    scene, small = small_scene(tmp_path, "scene1")  # the pinned test's solve of scene 1
    assert main(["solve", str(scene), "--out", str(out), *small, "--quiet"]) == 0
    header = (out / "trajectory.csv").read_text().splitlines()[0]
    assert header == "t,joint_1,joint_2,joint_3,x_tip,y_tip,task"
    res = json.loads((out / "result.json").read_text())
    f = tmp_path / "traj.json"
    assert (
        main(
            [
                "export",
                str(configs / "scene1.toml"),
                str(out / "result.json"),
                "--format",
                "json",
                "--out",
                str(f),
                "--rate",
                "10",
            ]
        )
        == 0
    )
    doc = json.loads(f.read_text())
    last = doc["points"][-1]["time_from_start"]
    assert last["sec"] + last["nanosec"] * 1e-9 == pytest.approx(res["cycle_time"], rel=1e-5)
    assert (
        main(
            [
                "export",
                str(configs / "scene1.toml"),
                str(out / "result.json"),
                "--out",
                str(f),
                "--rate",
                "-1",
            ]
        )
        == 2
    )


def test_joints_plot(tmp_path):
    import matplotlib.pyplot as plt

    from jaxbump.tools import plot

    scene = parse_scene(SCENE.replace("CONT", ""))
    fig = plot.joints(scene, _plan(scene), dwell=0.2)
    assert len(fig.axes) == 2 and len(fig.axes[0].lines) >= 2
    fig.savefig(tmp_path / "joints.png", dpi=80)
    assert (tmp_path / "joints.png").stat().st_size > 1000
    plt.close(fig)
