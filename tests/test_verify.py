import numpy as np
import pytest

from jaxbump import load_scene, parse_scene, verify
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
