"""A plan that collides is not a success: `jaxbump solve` exits 3, writes result.json marked
collision_free false and no trajectory.csv, and `jaxbump export` refuses it without --force.

The scene: a wall 0.12 thick on the y-axis, 3.5 to 7.5 from the base (the grid spacing is 0.32,
so no grid point lies in it and the bump surface is flat there), between the two task points of
a two-link arm whose first link is 4 long. The base joint's limits [0, 2 pi) do not wrap, so
the first link must sweep through the direction of the wall, and it reaches past 3.5.
"""

import contextlib
import io
import json
import tempfile
import types
from pathlib import Path

import numpy as np
import pytest
from collision_oracle import collides
from hypothesis import given, settings
from hypothesis import strategies as st

from jaxbump.tools.cli import EXIT_COLLIDES, EXIT_MISSES, main
from jaxbump.world.scene import load_scene, parse_scene


def two_link(name, polygons, points, robot=""):
    """A scene of the arm every test here uses (links 4 + 4, base at the origin, a 20 x 20
    workspace on the default 64 grid), so that all of them have one Problem shape and share
    compiled programs (and one run each: no cluster seed to compile). `polygons`: TOML arrays
    of vertices; `robot`: extra [robot] lines."""
    text = (
        f'name = "{name}"\n[workspace]\norigin = [-10.0, -10.0]\nsize = 20.0\n[robot]\n'
        f"base = [0.0, 0.0]\nlink_lengths = [4.0, 4.0]\njoint_velocity = 0.6\n{robot}"
    )
    text += "".join(f"[[obstacle]]\npolygon = {p}\n" for p in polygons)
    return text + "".join(f"[[task]]\npoint = [{x}, {y}]\n" for x, y in points)


THIN_POINTS = [(1.0, 5.0), (-1.0, 5.0)]
THIN_WALL = two_link(
    "thin-wall", ["[[-0.06, 3.5], [0.06, 3.5], [0.06, 7.5], [-0.06, 7.5]]"], THIN_POINTS
)


def test_a_colliding_plan_exits_3_without_a_trajectory(tmp_path, capsys):
    scene_file = tmp_path / "thin.toml"
    scene_file.write_text(THIN_WALL)
    out = tmp_path / "run"
    out.mkdir()
    (out / "trajectory.csv").write_text("stale\n")  # an earlier run's: must not survive
    argv = ["solve", str(scene_file), "--out", str(out), "--population", "30", "--runs", "1"]
    code = main(argv + ["--generations", "10", "--quiet"])
    err = capsys.readouterr().err
    assert code == EXIT_COLLIDES == 3
    assert err.count("\n") == 1 and "collides" in err
    # both task points have free configurations (reachability.probe): it is the move
    assert "every task point has collision-free configurations" in err
    doc = json.loads((out / "result.json").read_text())
    assert doc["collision_free"] is False
    # one run of 10 generations, then the retry ([ga] retry_motion_factor): 10 more
    assert doc["generations"] == 20
    assert collides(load_scene(scene_file), doc)  # independently: it does collide
    assert not (out / "trajectory.csv").exists()
    target = tmp_path / "traj.csv"
    export = ["export", str(scene_file), str(out / "result.json"), "--format", "csv"]
    assert main(export + ["--out", str(target)]) == 3
    assert not target.exists()
    assert main(export + ["--out", str(target), "--force"]) == 0
    assert target.read_text().startswith("t,joint_1,joint_2")


# Two task points, as THIN_WALL (so the solves below share its compiled programs): (5, 0) is
# free, (0, 5) is boxed in by a closed frame of four bars (test_reachability.py).
FRAME_BARS = [
    "[[-0.8, 4.2], [0.8, 4.2], [0.8, 4.4], [-0.8, 4.4]]",
    "[[-0.8, 5.6], [0.8, 5.6], [0.8, 5.8], [-0.8, 5.8]]",
    "[[-0.8, 4.3], [-0.6, 4.3], [-0.6, 5.7], [-0.8, 5.7]]",
    "[[0.6, 4.3], [0.8, 4.3], [0.8, 5.7], [0.6, 5.7]]",
]
FRAME = two_link("frame", FRAME_BARS, [(5.0, 0.0), (0.0, 5.0)])

# No obstacle; the shoulder in [-0.5, 0.5] and the elbow in [-2.5, 2.5] put both points out of
# reach ((5, 0) needs a shoulder of +-0.896 rad, (-5, -1) points backwards).
LIMITS = two_link(
    "limits", [], [(5.0, 0.0), (-5.0, -1.0)], "joint_limits = [[-0.5, 0.5], [-2.5, 2.5]]\n"
)


def solve_cli(tmp_path, text, capsys):
    scene_file = tmp_path / "scene.toml"
    scene_file.write_text(text)
    out = tmp_path / "run"
    argv = ["solve", str(scene_file), "--out", str(out), "--population", "30", "--runs", "1"]
    code = main(argv + ["--generations", "10", "--quiet"])
    return code, capsys.readouterr().err, scene_file, out


def test_a_solve_that_cannot_avoid_the_frame_names_the_task(tmp_path, capsys):
    code, err, _, out = solve_cli(tmp_path, FRAME, capsys)
    assert code == EXIT_COLLIDES
    assert err.count("\n") == 1 and "the best plan found collides" in err
    assert "task 2 at (0, 5) has no collision-free configuration" in err
    assert "task 1" not in err
    assert not (out / "trajectory.csv").exists()
    assert collides(parse_scene(FRAME), json.loads((out / "result.json").read_text()))


def test_a_plan_that_misses_unreachable_points_exits_4_without_a_trajectory(tmp_path, capsys):
    """Collision-free but off its task points: not a success. Exit 4, result.json, no
    trajectory.csv; export refuses it, verify exits 1."""
    code, err, scene_file, out = solve_cli(tmp_path, LIMITS, capsys)
    assert code == EXIT_MISSES == 4
    assert err.count("\n") == 1 and "the best plan found misses task" in err
    assert err.count("(out of the arm's reach within its joint limits)") == 2
    doc = json.loads((out / "result.json").read_text())
    assert doc["collision_free"] is True and doc["max_position_error"] > 0.5
    assert not (out / "trajectory.csv").exists()
    export = ["export", str(scene_file), str(out / "result.json"), "--out", str(tmp_path / "t")]
    assert main(export) == EXIT_MISSES and not (tmp_path / "t").exists()
    assert "the plan misses task" in capsys.readouterr().err
    assert main(["verify", str(scene_file), str(out / "result.json")]) == 1
    assert "missed_tasks: " in capsys.readouterr().out


# A family of thin walls between the two task points of THIN_WALL (same shapes, so the same
# compiled programs): thickness a fraction of the grid spacing, tilted from the vertical, 4
# long. Centred at y = 5.5 (from about 3.5 up) the first link cannot pass it (exit 3); centred
# at 6.6 (from 4.6 up, beyond the first link) a folded arm can (exit 0, mostly).
SPACING = 20.0 / 64


def thin_wall_scene(fraction, degrees, centre_y, shift=0.0):
    half_t, half_l = 0.5 * fraction * SPACING, 2.0
    a = np.radians(degrees)
    along, across = np.array([np.sin(a), np.cos(a)]), np.array([np.cos(a), -np.sin(a)])
    centre = np.array([shift, centre_y])
    signs = ((-1, -1), (-1, 1), (1, 1), (1, -1))
    corners = [centre + s * half_l * along + u * half_t * across for s, u in signs]
    polygon = ", ".join(f"[{x:.6f}, {y:.6f}]" for x, y in corners)
    return two_link("thin-wall", [f"[{polygon}]"], THIN_POINTS)


def check_never_exit_0_with_a_collision(tmp_path, text, capsys):
    """Exit 0 only with a plan an independent check (shapely) finds collision-free and a
    trajectory; otherwise exit 3 with no trajectory.csv."""
    code, err, _, out = solve_cli(tmp_path, text, capsys)
    doc = json.loads((out / "result.json").read_text())
    if code == 0:
        assert doc["collision_free"] is True
        assert not collides(parse_scene(text), doc)
        assert (out / "trajectory.csv").exists()
    else:
        assert code == EXIT_COLLIDES, err
        assert doc["collision_free"] is False and not (out / "trajectory.csv").exists()
    return code


@pytest.mark.parametrize("centre_y", [5.5, 6.6])
@pytest.mark.parametrize("fraction", [0.05, 0.3])
@pytest.mark.parametrize("degrees", [0.0, 15.0, -15.0])
def test_thin_walls_are_solved_free_or_reported_never_exit_0_colliding(
    fraction, degrees, centre_y, tmp_path, capsys
):
    text = thin_wall_scene(fraction, degrees, centre_y)
    code = check_never_exit_0_with_a_collision(tmp_path, text, capsys)
    if centre_y == 5.5:
        assert code == EXIT_COLLIDES  # unavoidable: the first link reaches past its foot


@settings(max_examples=4, deadline=None, derandomize=True)
@given(
    st.floats(0.05, 0.3),
    st.floats(-15.0, 15.0),
    st.floats(5.5, 6.8),
    st.floats(-0.3, 0.3),
)
def test_random_thin_walls_never_exit_0_with_a_colliding_plan(fraction, degrees, centre_y, shift):
    with tempfile.TemporaryDirectory() as folder, _Capture() as capsys:
        text = thin_wall_scene(fraction, degrees, centre_y, shift)
        check_never_exit_0_with_a_collision(Path(folder), text, capsys)


class _Capture:
    """capsys for a hypothesis example (function-scoped fixtures do not reset between them)."""

    def __enter__(self):
        self.buf = io.StringIO()
        self._redirect = contextlib.redirect_stderr(self.buf)
        self._redirect.__enter__()
        return self

    def __exit__(self, *exc):
        return self._redirect.__exit__(*exc)

    def readouterr(self):
        err = self.buf.getvalue()
        self.buf.seek(0)
        self.buf.truncate()
        return types.SimpleNamespace(err=err)


def test_a_wall_a_ten_thousandth_of_the_workspace_thick_is_no_way_through(tmp_path, capsys):
    """THIN_WALL's arm and points, the wall 0.002 thick (1e-4 of the workspace, 0.0064 of a grid
    cell): a twentieth of the checker's first sampling step. Unavoidable, so exit 3."""
    text = thin_wall_scene(1e-4 * 20.0 / SPACING, 0.0, 5.5)
    code, err, scene_file, out = solve_cli(tmp_path, text, capsys)
    assert code == EXIT_COLLIDES, err
    assert not (out / "trajectory.csv").exists()
    doc = json.loads((out / "result.json").read_text())
    assert doc["collision_free"] is False
    assert collides(parse_scene(text), doc, max_step=5e-5)  # shapely, sampled finer than the wall
    target = tmp_path / "traj.csv"
    assert main(["export", str(scene_file), str(out / "result.json"), "--out", str(target)]) == 3
    assert not target.exists()


# The swing: a straight two-link arm (2.5 + 2.5) from pi/2 - 0.3 to pi/2 + 0.3 and back,
# through a wall on the y-axis, as a result file for the CLI.
SWING = """
name = "swing"
[workspace]
origin = [-10.0, -10.0]
size = 20.0
[robot]
base = [0.0, 0.0]
link_lengths = [2.5, 2.5]
joint_velocity = 1.0
[[obstacle]]
polygon = [[{a}, 3.0], [{b}, 3.0], [{b}, 4.5], [{a}, 4.5]]
[[task]]
point = [{x0}, {y0}]
[[task]]
point = [{x1}, {y1}]
[objective]
intermediate = 0
"""


def swing_files(folder, thickness, offset):
    a0, a1 = np.pi / 2 - 0.3, np.pi / 2 + 0.3
    tips = [(5.0 * np.cos(a), 5.0 * np.sin(a)) for a in (a0, a1)]
    scene = folder / "swing.toml"
    scene.write_text(
        SWING.format(
            a=offset - thickness / 2,
            b=offset + thickness / 2,
            x0=tips[0][0],
            y0=tips[0][1],
            x1=tips[1][0],
            y1=tips[1][1],
        )
    )
    doc = {
        "scene": "swing",
        "tour": [1, 2],
        "task_configs": [[a0, 0.0], [a1, 0.0]],
        "intermediate_configs": [[], []],
        "cycle_time": 1.2,
        "flat": 0.0,
        "position_error": 0.0,
        "max_position_error": 0.0,
        "objective": 0.0,
        "collision_free": True,  # what a sampled check said: the CLI must not believe it
        "min_clearance": 0.00087,
        "generations": 1,
        "evaluations": 1,
        "wall_time_s": 0.0,
        "seed": 0,
    }
    result = folder / "result.json"
    result.write_text(json.dumps(doc))
    return scene, result


@settings(max_examples=12, deadline=None, derandomize=True)
@given(st.floats(2e-3, 4e-2), st.floats(-1.0, 1.0))
def test_verify_and_export_report_a_swing_through_a_thin_wall(thickness, offset):
    """Walls from 1e-4 to 2e-3 of the workspace thick, anywhere the swing crosses: `jaxbump
    verify` exits 1 and says collides, `jaxbump export` refuses (3)."""
    with tempfile.TemporaryDirectory() as folder, _Capture() as capsys:
        scene, result = swing_files(Path(folder), thickness, offset)
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            assert main(["verify", str(scene), str(result), "--json"]) == 1
        assert json.loads(out.getvalue())["status"] == "collides"
        target = Path(folder) / "t.json"
        assert main(["export", str(scene), str(result), "--out", str(target)]) == 3
        assert not target.exists() and "collides" in capsys.readouterr().err
