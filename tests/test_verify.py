import numpy as np
import pytest
import shapely
from collision_oracle import min_distance, swept_sector
from hypothesis import given, settings
from hypothesis import strategies as st

from jaxbump import SceneError, load_scene, parse_scene, verify
from jaxbump.model.checker import SolutionError, configuration_clearance, forward_kinematics
from jaxbump.world import geometry
from jaxbump.world.problem import Plan

# Hand-made collision-free configurations reaching each task point of the shipped scenes
# (found once by sampling the IK manifold and checked here, exactly, against the polygons).
HAND_MADE = {
    "scene1": [[5.0779, 1.8952, 1.1737], [0.0014, 0.0007, 1.1572], [1.3773, 6.279, 5.1506]],
    "scene2": [
        [6.2782, 5.9919, 0.6453, 1.5225],
        [1.2783, 1.2154, 4.3357, 0.0],
        [3.4474, 3.9946, 0.5358, 0.0],
        [2.3071, 6.0996, 1.7683, 5.0213],
    ],
    "scene3": [
        [5.3228, 6.2015, 1.6465, 0.1917],
        [6.1768, 1.8757, 4.1012, 1.2263],
        [5.9996, 2.0787, 5.6209, 0.3998],
        [2.9496, 5.3518, 5.4175, 6.0477],
        [3.7516, 4.3956, 6.1139, 0.4797],
        [4.3365, 4.447, 6.1986, 0.2388],
        [2.9309, 5.6845, 2.0663, 5.9239],
    ],
}

SCENE = """
name = "wall"
[workspace]
origin = [-5.0, -5.0]
size = 10.0
[robot]
base = [0.0, 0.0]
link_lengths = [2.0, 1.0]
joint_velocity = 1.0
[[obstacle]]
polygon = [[2.0, -0.1], [2.2, -0.1], [2.2, 0.1], [2.0, 0.1]]
[[task]]
point = [0.0, 2.5]
[[task]]
point = [0.0, -2.5]
[objective]
intermediate = 0
"""


def test_geometry_basics():
    sq = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    assert geometry.point_in_polygon([0.5, 0.5], sq)
    assert not geometry.point_in_polygon([1.5, 0.5], sq)
    assert geometry.signed_polygon_distance([0.5, 0.25], sq) == pytest.approx(-0.25)
    assert geometry.segment_segment_distance([2, 0], [2, 1], [1, 0], [1, 1]) == pytest.approx(1)
    assert geometry.segments_intersect(
        np.array([0, 0.0]), np.array([1, 1.0]), np.array([0, 1.0]), np.array([1, 0.0])
    )
    assert geometry.polygon_self_intersection([[0, 0], [1, 1], [1, 0], [0, 1]]) is not None
    assert geometry.polygon_self_intersection(sq) is None


def test_catches_a_link_swept_through_a_thin_obstacle():
    # Two configurations 0.3 rad above and below the x-axis, both well clear of the thin block
    # on it; with continuous joints the move between them takes the short way, across the
    # x-axis, and sweeps link 1 through the block. Only a check of the motion can see that.
    scene = parse_scene(
        SCENE.replace("joint_velocity = 1.0", "joint_velocity = 1.0\ncontinuous = true")
    )
    task = np.array([[0.3, 0.0], [2 * np.pi - 0.3, 0.0]])
    assert np.all(configuration_clearance(scene, task) > 0.4)
    check = verify(scene, Plan(np.array([0, 1]), task, np.zeros((2, 0, 2))))
    assert not check.collision_free
    assert check.min_clearance < -0.05  # the link passes through the block's middle
    assert check.worst_fraction == pytest.approx(0.5, abs=0.02)
    # limited joints go the long way round (through theta_0 = pi) and miss the block
    limited = parse_scene(SCENE)
    assert verify(limited, Plan(np.array([0, 1]), task, np.zeros((2, 0, 2)))).collision_free


def test_clear_motion_reports_true_clearance():
    # Swing from straight up to straight down through the left (theta_0: pi/2 -> pi -> 3 pi/2
    # and back): the block lies at x >= 2, the walls 5 from the base and the arm reaches 3, so
    # the nearest approach is the arm pointing up or down, 2 from the block's inner edge.
    scene = parse_scene(SCENE.replace("intermediate = 0", "intermediate = 1"))
    task = np.array([[np.pi / 2, 0.0], [3 * np.pi / 2, 0.0]])
    inter = np.full((2, 1, 2), 0.0)
    inter[:, 0, 0] = np.pi
    check = verify(scene, Plan(np.array([0, 1]), task, inter))
    assert check.collision_free
    assert check.min_clearance == pytest.approx(2.0, abs=1e-2)


def test_hand_made_configurations(configs):
    for name, task_cfgs in HAND_MADE.items():
        scene = load_scene(configs / f"{name}.toml")
        tips = forward_kinematics(scene, np.array(task_cfgs))[:, -1]
        assert np.all(np.linalg.norm(tips - scene.tasks, axis=-1) < 1e-2)  # 4-decimal angles
        assert np.all(configuration_clearance(scene, np.array(task_cfgs)) > 0.1)


def test_malformed_solutions_raise():
    scene = parse_scene(SCENE)
    with pytest.raises(SolutionError, match="permutation|exactly once"):
        verify(
            scene,
            {"tour": [1, 1], "task_configs": [[0, 0], [0, 0]], "intermediate_configs": [[], []]},
        )
    with pytest.raises(SolutionError, match="task_configs"):
        verify(scene, {"tour": [1, 2], "task_configs": [[0, 0]], "intermediate_configs": [[], []]})
    with pytest.raises(SolutionError, match="missing"):
        verify(scene, {"tour": [1, 2]})


def test_capsule_width_counts():
    scene = parse_scene(
        SCENE.replace("joint_velocity = 1.0", "joint_velocity = 1.0\nlink_width = 0.6")
    )
    task = np.array([[np.pi / 2, 0.0], [3 * np.pi / 2, 0.0]])
    thin = parse_scene(SCENE)
    assert configuration_clearance(thin, task[:1])[0] == pytest.approx(2.0, abs=1e-9)
    assert configuration_clearance(scene, task[:1])[0] == pytest.approx(1.7, abs=1e-9)


# ---------------------------------------------------------------------------------------------
# The certified check: a motion is "free" only when its clearance is proven over the continuum.

# A straight two-link arm (5 long) swinging about the base through a wall on the y-axis: the
# issue's case, a wall 0.0156 thick in a workspace of 20 (0.078% of it).
SWING = """
name = "swing"
[workspace]
origin = [-10.0, -10.0]
size = 20.0
[robot]
base = [0.0, 0.0]
link_lengths = [2.5, 2.5]
joint_velocity = 1.0
{robot}
[[obstacle]]
polygon = {wall}
[[task]]
point = [3.0, -3.0]
[[task]]
point = [-3.0, -3.0]
[objective]
intermediate = 0
"""


def wall_polygon(centre, along, across, length, thickness):
    """Corners of a rectangle: `length` along the unit vector `along`, `thickness` across."""
    c, u, v = np.asarray(centre), np.asarray(along), np.asarray(across)
    h, w = 0.5 * length * u, 0.5 * thickness * v
    return np.array([c - h - w, c + h - w, c + h + w, c - h + w])


def swing_scene(wall, robot=""):
    text = ", ".join(f"[{float(x)!r}, {float(y)!r}]" for x, y in wall)
    return parse_scene(SWING.format(wall=f"[{text}]", robot=robot), "swing")


def swing_plan(a0, a1):
    """There and back between two straight poses of the base joint."""
    return Plan(np.array([0, 1]), np.array([[a0, 0.0], [a1, 0.0]]), np.zeros((2, 0, 2)))


def test_a_wall_thinner_than_the_sampling_step_is_a_collision():
    scene = swing_scene(wall_polygon((0.0, 3.75), (0, 1), (1, 0), 1.5, 0.0156))
    check = verify(scene, swing_plan(np.pi / 2 - 0.3, np.pi / 2 + 0.3))
    assert check.status == "collides" and not check.collision_free
    assert check.min_clearance == pytest.approx(-0.0078, abs=1e-4)  # the pose at pi / 2
    assert check.certified_clearance <= check.min_clearance
    assert check.worst_fraction == pytest.approx(0.5, abs=1e-3)
    # 1e-4 of the workspace, a twentieth of the first samples' step: a collision
    thinner = swing_scene(wall_polygon((0.0, 3.75), (0, 1), (1, 0), 1.5, 2e-3))
    assert verify(thinner, swing_plan(np.pi / 2 - 0.3, np.pi / 2 + 0.3)).status == "collides"
    # 1e-5 of it: half of it is within the tolerance of the link, so "touching", never free
    foil = verify(
        swing_scene(wall_polygon((0.0, 3.75), (0, 1), (1, 0), 1.5, 2e-4)),
        swing_plan(np.pi / 2 - 0.3, np.pi / 2 + 0.3),
    )
    assert foil.status == "touching" and not foil.collision_free


def test_grazing_touching_and_clear_motions():
    # the arm's tip sweeps an arc of radius 5; a wall across the y-axis at height 5 + gap
    def check(gap, **kw):
        wall = wall_polygon((0.0, 5.0 + gap + 0.5), (1, 0), (0, 1), 2.0, 1.0)
        return verify(swing_scene(wall, **kw), swing_plan(np.pi / 2 - 0.3, np.pi / 2 + 0.3))

    clear = check(0.01)  # 0.01 at the top of the arc
    assert clear.status == "free" and clear.collision_free
    assert 0.0 < clear.certified_clearance <= 0.01 <= clear.min_clearance + 1e-9
    assert clear.min_clearance == pytest.approx(0.01, abs=1e-6)
    touching = check(0.0)  # the tip touches the wall at pi / 2 and nowhere penetrates
    assert touching.status == "touching" and not touching.collision_free
    assert abs(touching.min_clearance) < 1e-12 and touching.certified_clearance <= 0.0
    grazing = check(0.01 * clear.tolerance)  # far closer than the arm moves in an interval
    assert grazing.status == "touching"
    deep = check(-0.001)  # the tip dips 0.001 into the wall
    assert deep.status == "collides" and deep.min_clearance == pytest.approx(-0.001, abs=1e-4)


def test_a_required_clearance_is_kept_over_the_whole_motion():
    wall = wall_polygon((0.0, 5.0 + 0.05 + 0.5), (1, 0), (0, 1), 2.0, 1.0)  # 0.05 above the arc
    plan = swing_plan(np.pi / 2 - 0.3, np.pi / 2 + 0.3)
    loose = verify(swing_scene(wall, "clearance = 0.04"), plan)
    assert loose.status == "free" and loose.required_clearance == 0.04
    assert loose.certified_clearance > 0.04
    tight = verify(swing_scene(wall, "clearance = 0.06"), plan)
    assert tight.status == "touching" and not tight.collision_free
    assert tight.min_clearance == pytest.approx(0.05, abs=1e-6)


def test_a_required_clearance_is_refused_at_task_points_that_cannot_keep_it():
    wall = wall_polygon((3.0, -3.75), (1, 0), (0, 1), 1.0, 0.5)  # 0.5 below task 1 at (3, -3)
    swing_scene(wall, "clearance = 0.4")
    with pytest.raises(SceneError, match=r"task\[0\]\.point: .*within link_width/2 \+ clearance"):
        swing_scene(wall, "clearance = 0.6")


@settings(max_examples=150, deadline=None, derandomize=True)
@given(
    thickness=st.floats(2e-3, 0.05),  # 1e-4 to 2.5e-3 of the workspace
    tilt=st.floats(-0.6, 0.6),  # rad, the wall's angle off the radial direction
    radius=st.floats(2.0, 6.0),  # its centre's distance from the base
    angle=st.floats(0.3, 2.8),  # and its direction
    start=st.floats(-0.8, 0.8),  # the swing, relative to the wall's direction
    length=st.floats(0.01, 1.6),
    width=st.sampled_from([0.0, 0.1]),
)
def test_the_certified_check_agrees_with_the_swept_area(
    thickness, tilt, radius, angle, start, length, width
):
    """A straight arm turning about the base sweeps a sector (grown by half the width for a
    capsule): shapely on that area is the oracle. Where it penetrates the wall the check never
    says free; where it stays clear by more than the tolerance the check says free with a
    certified clearance at or below the oracle's distance."""
    centre = radius * np.array([np.cos(angle), np.sin(angle)])
    radial = np.array([np.cos(angle + tilt), np.sin(angle + tilt)])
    wall = wall_polygon(centre, radial, (-radial[1], radial[0]), 0.8, thickness)
    a0 = angle + start
    robot = f"link_width = {width}" if width else ""
    scene = swing_scene(wall, robot)
    check = verify(scene, swing_plan(a0, a0 + length))
    wall_shape = shapely.Polygon(wall)
    inner = swept_sector((0, 0), 5.0, a0, a0 + length, width / 2, outer=False)
    outer = swept_sector((0, 0), 5.0, a0, a0 + length, width / 2, outer=True)
    if inner.intersection(wall_shape).area > 1e-12:
        assert check.status != "free"
        assert check.status == "collides"
    gap = outer.distance(wall_shape)
    if gap > 2 * check.tolerance:
        assert check.status == "free"
        assert 0.0 < check.certified_clearance <= gap + 1e-9


@settings(max_examples=40, deadline=None, derandomize=True)
@given(
    thickness=st.floats(2e-3, 0.05),
    centre=st.tuples(st.floats(-4.0, 4.0), st.floats(1.0, 4.0)),
    tilt=st.floats(0.0, np.pi),
    q0=st.tuples(st.floats(0.0, np.pi), st.floats(-2.5, 2.5)),
    q1=st.tuples(st.floats(0.0, np.pi), st.floats(-2.5, 2.5)),
)
def test_the_certified_check_agrees_with_dense_sampling_on_bent_arms(
    thickness, centre, tilt, q0, q1
):
    """Both joints move: the oracle is shapely on poses sampled a tenth of the wall's thickness
    of arm motion apart (so it cannot step over the wall). Penetration it finds is never free."""
    along = np.array([np.cos(tilt), np.sin(tilt)])
    wall = wall_polygon(centre, along, (-along[1], along[0]), 1.0, thickness)
    scene = swing_scene(wall)  # limited joints: the move is q1 - q0 itself, never wrapped
    task = np.array([q0, q1], float)
    check = verify(scene, Plan(np.array([0, 1]), task, np.zeros((2, 0, 2))))
    dense = min_distance(scene, np.array([q0, q1, q0], float), thickness / 10)
    if dense <= 0.0:
        assert check.status != "free"
    assert check.certified_clearance <= dense + 1e-9  # a lower bound of the true minimum


def test_a_solve_keeps_the_clearance_asked_for(configs):
    """Scene I with [robot] clearance = 0.3 at the suite's small settings (the pinned test's
    compiled programs: the clearance changes the surface's values, not its shapes): the plan
    returned keeps 0.3 from the obstacle over the whole motion, by the certified bound and by
    shapely on poses sampled 1e-3 rad apart."""
    from conftest import SMALL

    from jaxbump import solve

    text = (configs / "scene1.toml").read_text()
    scene = parse_scene(
        text.replace("joint_velocity = 0.6", "joint_velocity = 0.6\nclearance = 0.3")
    )
    assert scene.clearance == 0.3 and scene.margin == 0.3
    result = solve(scene, seed=0, **SMALL).result
    assert result.collision_free
    check = verify(scene, result)
    assert check.status == "free" and check.certified_clearance > 0.3
    configs_ = np.concatenate(
        [np.asarray(result.task_configs)[:, None], np.asarray(result.intermediate_configs)], 1
    ).reshape(-1, scene.num_joints)
    closed = np.concatenate([configs_, configs_[:1]])
    assert min_distance(scene, closed, 1e-3) > 0.3
