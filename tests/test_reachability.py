"""Task points without a collision-free configuration (jaxbump/tools/reachability.py): a point boxed
in by a closed frame (every configuration that reaches it crosses the frame, by geometry
alone), points out of reach within the joint limits, and free points. The solves that name them
(exit 3 and 4) are in test_colliding.py, beside the thin wall whose compiled programs they share."""

import numpy as np
from test_colliding import FRAME_BARS, two_link

from jaxbump.tools.reachability import blocked_summary, probe
from jaxbump.world.scene import parse_scene

# Task 2 sits inside a closed square frame of four bars 0.2 thick (they overlap at the
# corners): the tip inside, the base outside, so every arm reaching it crosses a bar.
POINTS = [(5.0, 0.0), (0.0, 5.0), (-5.0, -1.0)]


def frame(limits=""):
    return parse_scene(two_link("frame", FRAME_BARS, POINTS, limits + "\n"))


def test_a_boxed_in_task_is_blocked_and_the_others_are_free():
    scene = frame()
    reach = probe(scene, num=512)
    assert [r.task for r in reach] == [1, 2, 3]
    assert [r.blocked for r in reach] == [False, True, False]
    boxed = reach[1]
    assert boxed.reached == 512 and boxed.free == 0 and boxed.best_clearance < 0
    # the free points are 4.2 from the nearest bar or wall at best (a link along the x axis)
    assert reach[0].free > 0 and 0 < reach[0].best_clearance <= 4.2 + 1e-9
    text = blocked_summary(scene, num=512)
    assert text.startswith("task 2 at (0, 5) has no collision-free configuration among 512")
    assert "task 1" not in text and "task 3" not in text


def test_points_out_of_reach_within_the_joint_limits_are_named():
    # shoulder in [-0.5, 0.5], elbow in [-2.5, 2.5]: (5, 0) needs a shoulder of +-0.896 rad,
    # (-5, -1) points backwards; neither can be reached. (0, 5) is out of reach too.
    scene = frame("joint_limits = [[-0.5, 0.5], [-2.5, 2.5]]")
    reach = probe(scene, num=512)
    assert [r.reached for r in reach] == [0, 0, 0]
    assert blocked_summary(scene, num=512).count("is out of the arm's reach") == 3
    # with the elbow free enough, (5, 0) comes within reach: cos(elbow) = -7/32
    scene = frame("joint_limits = [[-1.0, 1.0], [-2.5, 2.5]]")
    reach = probe(scene, num=512)
    elbow = np.arccos(-7 / 32)
    assert elbow < 2.5 and reach[0].reached > 0 and reach[0].free > 0
