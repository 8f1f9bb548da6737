"""The exact checker's terms one at a time, on geometry whose answer is known by hand:
the distance to a wall, to an obstacle, a penetration depth, a capsule's width, the position
error and joint-limit violations. Each scene is built so that only the term under test can be
the minimum (the others are far larger), so deleting or breaking any one term fails a test."""

import math

import numpy as np
import pytest

from jaxbump import parse_scene, verify
from jaxbump.model.checker import configuration_clearance
from jaxbump.world.problem import Plan


def _scene(obstacles="", width=0.0, limits=None, size=40.0):
    """A 2-link arm (links 3 and 2) at the centre of a `size` square, tasks on the x-axis."""
    lim = "" if limits is None else f"\njoint_limits = {limits}"
    return parse_scene(
        f"""
name = "hand"
[workspace]
origin = [{-size / 2}, {-size / 2}]
size = {size}
[robot]
base = [0.0, 0.0]
link_lengths = [3.0, 2.0]
joint_velocity = 1.0
link_width = {width}{lim}
{obstacles}
[[task]]
point = [5.0, 0.0]
[[task]]
point = [0.0, 5.0]
[objective]
intermediate = 0
""",
        source="hand",
    )


STRAIGHT = [0.0, 0.0]  # the arm along +x: segment from (0, 0) to (5, 0)


def _still(config):
    """A plan that stays in one configuration (both task configurations equal)."""
    c = np.asarray(config, float)
    return Plan(np.array([0, 1]), np.stack([c, c]), np.zeros((2, 0, 2)))


def test_wall_distance_alone():
    # no obstacles; the tip (5, 0) is 15 from the right wall of a 40 square: the nearest
    # approach of the straight arm to any wall
    scene = _scene()
    assert configuration_clearance(scene, [STRAIGHT])[0] == pytest.approx(15.0)
    # a 12 square: the tip is 1 from the wall x = 6
    assert configuration_clearance(_scene(size=12.0), [STRAIGHT])[0] == pytest.approx(1.0)


def test_obstacle_distance_alone():
    # a square 0.7 above the middle of the arm (x in [2, 3], y in [0.7, 1.7])
    square = "[[obstacle]]\npolygon = [[2.0, 0.7], [3.0, 0.7], [3.0, 1.7], [2.0, 1.7]]"
    scene = _scene(square)
    assert configuration_clearance(scene, [STRAIGHT])[0] == pytest.approx(0.7)
    # beyond the tip, diagonally: nearest corner (6, 1) is sqrt(2) from the tip (5, 0)
    corner = "[[obstacle]]\npolygon = [[6.0, 1.0], [7.0, 1.0], [7.0, 2.0], [6.0, 2.0]]"
    assert configuration_clearance(_scene(corner), [STRAIGHT])[0] == pytest.approx(math.sqrt(2))


def test_penetration_depth_alone():
    # the arm crosses a square x in [2, 3], y in [-0.5, 0.5] through its centre: the deepest
    # point on the link, (2.5, 0), is 0.5 from the boundary (the depth is measured at 65
    # points along the 3-long link, so to within half their spacing)
    square = "[[obstacle]]\npolygon = [[2.0, -0.5], [3.0, -0.5], [3.0, 0.5], [2.0, 0.5]]"
    scene = _scene(square)
    clearance = configuration_clearance(scene, [STRAIGHT])[0]
    assert clearance == pytest.approx(-0.5, abs=3.0 / 64 / 2)
    # a slab y in [-0.1, 0.3] crossed off centre: the link (y = 0) is 0.1 from its lower side
    slab = "[[obstacle]]\npolygon = [[2.0, -0.1], [3.0, -0.1], [3.0, 0.3], [2.0, 0.3]]"
    clearance = configuration_clearance(_scene(slab), [STRAIGHT])[0]
    assert clearance == pytest.approx(-0.1, abs=1e-9)


def test_capsule_width_is_subtracted():
    square = "[[obstacle]]\npolygon = [[2.0, 0.7], [3.0, 0.7], [3.0, 1.7], [2.0, 1.7]]"
    thick = _scene(square, width=0.4)
    assert configuration_clearance(thick, [STRAIGHT])[0] == pytest.approx(0.7 - 0.2)


def test_verify_reports_the_whole_motion_and_the_worst_move():
    # from the straight arm to the arm pointing up (+y): the base joint turns a quarter; the
    # square sits beyond the diagonal, so the motion, not either end, passes nearest
    square = "[[obstacle]]\npolygon = [[4.0, 4.0], [5.0, 4.0], [5.0, 5.0], [4.0, 5.0]]"
    scene = _scene(square)
    up = [math.pi / 2, 0.0]
    plan = Plan(np.array([0, 1]), np.array([STRAIGHT, up], float), np.zeros((2, 0, 2)))
    check = verify(scene, plan)
    ends = configuration_clearance(scene, [STRAIGHT, up])
    # at 45 degrees the tip (radius 5) passes the corner (4, 4) at distance 4 sqrt(2) - 5
    assert check.min_clearance < ends.min()
    assert check.min_clearance == pytest.approx(4 * math.sqrt(2) - 5, abs=2e-3)
    assert check.collision_free
    assert check.worst_fraction == pytest.approx(0.5, abs=0.01)


def test_position_error_alone():
    scene = _scene()
    # straight arm: tip (5, 0) on task 1; the second configuration's tip is 5 from task 2
    plan = Plan(np.array([0, 1]), np.array([STRAIGHT, STRAIGHT], float), np.zeros((2, 0, 2)))
    check = verify(scene, plan)
    assert check.position_errors[0] == pytest.approx(0.0, abs=1e-12)
    assert check.position_errors[1] == pytest.approx(math.hypot(5.0, 5.0))
    assert check.max_position_error == pytest.approx(math.hypot(5.0, 5.0))


def test_joint_limit_violations_alone():
    scene = _scene(limits="[[-1.0, 1.0], [0.0, 3.0]]")
    # joint 0 at 1.2 (above 1.0) in the first configuration, joint 1 at -0.5 in the second
    plan = Plan(np.array([0, 1]), np.array([[1.2, 0.0], [0.0, -0.5]]), np.zeros((2, 0, 2)))
    check = verify(scene, plan)
    assert check.joint_limit_violations == ((0, 0, pytest.approx(1.2)), (1, 1, -0.5))
    inside = Plan(np.array([0, 1]), np.array([[0.9, 0.0], [0.0, 2.9]]), np.zeros((2, 0, 2)))
    assert verify(scene, inside).joint_limit_violations == ()
