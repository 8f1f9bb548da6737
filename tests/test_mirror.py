"""Mirror plans (jaxbump.search.mirror): a reflection keeps the tip and mirrors the links after
its joint, as the geometry of a reflection across a line says (computed here apart, with
shapely's affine reflection of the arm's polyline); a plan's mirror plans stay on their task
points and in the joint limits."""

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely import affinity
from shapely.geometry import LineString

from jaxbump import load_scene
from jaxbump.search import mirror


def joint_positions(theta, lengths, base):
    """The arm's joints (n + 1, 2) in plain NumPy (eqs. 1-2)."""
    absolute = np.cumsum(theta)
    steps = lengths[:, None] * np.stack([np.cos(absolute), np.sin(absolute)], axis=-1)
    return np.vstack([base, base + np.cumsum(steps, axis=0)])


def reflected_across(points, a, b):
    """`points` reflected across the line through a and b, by shapely: rotate the line onto the
    x-axis, mirror in y, rotate back."""
    angle = math.degrees(math.atan2(b[1] - a[1], b[0] - a[0]))
    line = LineString(points)
    flat = affinity.rotate(line, -angle, origin=tuple(a))
    flipped = affinity.scale(flat, xfact=1.0, yfact=-1.0, origin=tuple(a))
    return np.asarray(affinity.rotate(flipped, angle, origin=tuple(a)).coords)


arms = st.integers(2, 6).flatmap(
    lambda n: st.tuples(
        st.lists(st.floats(0.3, 3.0), min_size=n, max_size=n),
        st.lists(st.floats(-math.pi, math.pi), min_size=n, max_size=n),
        st.integers(0, n - 2),
    )
)


@settings(max_examples=200, deadline=None)
@given(arms, st.tuples(st.floats(-5, 5), st.floats(-5, 5)))
def test_a_reflection_is_the_arm_mirrored_across_the_line_from_its_joint_to_the_tip(arm, base):
    lengths, theta, k = (np.asarray(arm[0]), np.asarray(arm[1]), arm[2])
    base = np.asarray(base)
    before = joint_positions(theta, lengths, base)
    if np.linalg.norm(before[-1] - before[k]) < 1e-6:
        return  # no line: the tip sits on the joint
    after = joint_positions(mirror.reflect(theta, k, lengths, base), lengths, base)
    np.testing.assert_allclose(after[: k + 1], before[: k + 1], atol=1e-9)  # joints up to k stay
    want = reflected_across(before[k:], before[k], before[-1])
    np.testing.assert_allclose(after[k:], want, atol=1e-9)
    np.testing.assert_allclose(after[-1], before[-1], atol=1e-9)  # the tip stays


@settings(max_examples=100, deadline=None)
@given(arms)
def test_a_reflection_negates_the_later_joints_and_undoes_itself(arm):
    lengths, theta, k = (np.asarray(arm[0]), np.asarray(arm[1]), arm[2])
    base = np.zeros(2)
    tip = joint_positions(theta, lengths, base)[-1]
    if np.linalg.norm(tip - joint_positions(theta, lengths, base)[k]) < 1e-6:
        return
    once = mirror.reflect(theta, k, lengths, base)
    np.testing.assert_allclose(once[k + 1 :], -theta[k + 1 :], atol=1e-12)
    twice = mirror.reflect(once, k, lengths, base)
    turns = (twice - theta) / (2 * np.pi)
    np.testing.assert_allclose(turns, np.round(turns), atol=1e-9)


def test_masks_are_every_nonempty_set_of_joints_but_the_last_fewest_first():
    assert mirror.masks(2, 100) == [(0,)]
    assert mirror.masks(4, 100) == [(0,), (1,), (2,), (0, 1), (0, 2), (1, 2), (0, 1, 2)]
    assert mirror.masks(4, 3) == [(0,), (1,), (2,)]
    assert len(mirror.masks(6, 1000)) == 2**5 - 1


def test_a_cycle_is_moved_into_its_limits_by_whole_turns_or_refused():
    lo, hi = np.zeros(2), np.full(2, 2 * np.pi)
    cycle = np.array([[6.0, 1.0], [6.5, 1.2], [7.0, 1.1]])  # joint 0 crosses 2 pi (unwrapped)
    moved = mirror.into_limits(cycle, lo, hi, continuous=False)
    assert moved is None  # joint 0's cycle would have to cross its limit
    fits = np.array([[6.4, 1.0], [6.9, 1.2], [7.2, 1.1]])  # all above 2 pi: one turn down
    moved = mirror.into_limits(fits, lo, hi, continuous=False)
    np.testing.assert_allclose(moved, fits - np.array([2 * np.pi, 0.0]))
    wrapped = np.array([[0.1, 3.0], [6.2, 3.1]])  # a jump of almost a turn: unwrapped, -0.08
    assert mirror.into_limits(wrapped, lo, hi, continuous=False) is None
    cont = mirror.into_limits(wrapped, lo, hi, continuous=True)
    assert np.all((cont >= 0) & (cont < 2 * np.pi))


def test_mirror_plans_keep_the_tips_on_the_task_points_and_the_limits(configs):
    scene = load_scene(configs / "scene2.toml")
    rng = np.random.default_rng(0)
    n, m, r = scene.num_joints, scene.num_tasks, scene.intermediate
    lengths, base = np.asarray(scene.link_lengths, float), np.asarray(scene.base, float)
    # a coherent plan: one posture, nudged, so that every task configuration is near the others
    posture = np.array([1.2, 1.6, 5.2, 5.4])
    task = posture + 0.05 * rng.standard_normal((m, n))
    inter = posture + 0.05 * rng.standard_normal((m, r, n))
    tips = np.array([joint_positions(q, lengths, base)[-1] for q in task])
    found = mirror.mirror_plans(scene, np.arange(m), task, inter, 100)
    assert found, "no mirror plan fits Scene II's limits"
    limits = np.asarray(scene.joint_limits, float)
    for mask, mtask, minter in found:
        assert mtask.shape == task.shape and minter.shape == inter.shape
        got = np.array([joint_positions(q, lengths, base)[-1] for q in mtask])
        np.testing.assert_allclose(got, tips, atol=1e-9, err_msg=str(mask))
        for x in (mtask, minter):
            assert np.all(x >= limits[:, 0] - 1e-12) and np.all(x <= limits[:, 1] + 1e-12)
        # every reflection negates the last joint: it folds the other way for an odd mask
        sign = (-1) ** len(mask)
        turns = (mtask[:, -1] - sign * task[:, -1]) / (2 * np.pi)
        np.testing.assert_allclose(turns, np.round(turns), atol=1e-9, err_msg=str(mask))
