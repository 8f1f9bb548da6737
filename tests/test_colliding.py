"""A plan that collides is not a success: `jaxbump solve` exits 3, writes result.json marked
collision_free false and no trajectory.csv, and `jaxbump export` refuses it without --force.

The scene: a wall 0.12 thick on the y-axis, 3.5 to 7.5 from the base (the grid spacing is 0.32,
so no grid point lies in it and the bump surface is flat there), between the two task points of
a two-link arm whose first link is 4 long. The base joint's limits [0, 2 pi) do not wrap, so
the first link must sweep through the direction of the wall, and it reaches past 3.5.
"""

import json

from collision_oracle import collides

from jaxbump.cli import EXIT_COLLIDES, main
from jaxbump.scene import load_scene

THIN_WALL = """
name = "thin-wall"
[workspace]
origin = [-10.0, -10.0]
size = 20.0
[robot]
base = [0.0, 0.0]
link_lengths = [4.0, 4.0]
joint_velocity = 0.6
[[obstacle]]
polygon = [[-0.06, 3.5], [0.06, 3.5], [0.06, 7.5], [-0.06, 7.5]]
[[task]]
point = [1.0, 5.0]
[[task]]
point = [-1.0, 5.0]
"""


def test_a_colliding_plan_exits_3_without_a_trajectory(tmp_path, capsys):
    scene_file = tmp_path / "thin.toml"
    scene_file.write_text(THIN_WALL)
    out = tmp_path / "run"
    out.mkdir()
    (out / "trajectory.csv").write_text("stale\n")  # an earlier run's: must not survive
    argv = ["solve", str(scene_file), "--out", str(out), "--population", "30"]
    code = main(argv + ["--generations", "10", "--quiet"])
    err = capsys.readouterr().err
    assert code == EXIT_COLLIDES == 3
    assert err.count("\n") == 1 and "collides" in err
    # both task points have free configurations (reachability.probe): it is the move
    assert "every task point has collision-free configurations" in err
    doc = json.loads((out / "result.json").read_text())
    assert doc["collision_free"] is False
    # 2 runs of 10 generations, then the retry (solve.RETRY_MOTION_FACTOR): 10 more
    assert doc["generations"] == 30
    assert collides(load_scene(scene_file), doc)  # independently: it does collide
    assert not (out / "trajectory.csv").exists()
    target = tmp_path / "traj.csv"
    export = ["export", str(scene_file), str(out / "result.json"), "--format", "csv"]
    assert main(export + ["--out", str(target)]) == 3
    assert not target.exists()
    assert main(export + ["--out", str(target), "--force"]) == 0
    assert target.read_text().startswith("t,joint_1,joint_2")
