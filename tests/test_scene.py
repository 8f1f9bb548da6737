import numpy as np
import pytest

from jaxbump import SceneError, load_scene, parse_scene

VALID = """
name = "t"
[workspace]
origin = [-10.0, -10.0]
size = 20.0
[robot]
base = [0.0, 0.0]
link_lengths = [2.5, 2.5, 2.5]
joint_velocity = 0.6
[[obstacle]]
polygon = [[1.0, 1.0], [3.0, 1.0], [2.0, 3.0]]
[[task]]
point = [4.0, 5.0]
[[task]]
point = [-3.0, 2.0]
"""


def test_valid_and_defaults():
    s = parse_scene(VALID, "v.toml")
    assert s.num_joints == 3 and s.num_tasks == 2
    np.testing.assert_allclose(s.joint_velocity, [0.6] * 3)
    np.testing.assert_allclose(s.joint_limits, [[0, 2 * np.pi]] * 3)
    assert s.grid == 64 and s.degree == (2, 2) and s.intermediate == 2
    assert s.ga["population"] == 300 and s.ga["mutation_rate"] == 0.035
    np.testing.assert_allclose(s.weights, [0.4, 0.3, 0.3])


@pytest.mark.parametrize("name", ["scene1", "scene2", "scene3"])
def test_shipped_configs_load(configs, name):
    load_scene(configs / f"{name}.toml")


def _sub(old, new):
    assert old in VALID
    return VALID.replace(old, new)


DEFECTS = [
    # (text, key in message, words in message)
    (VALID + "\n[ga]\npopultion = 10\n", "ga.popultion", "unknown key"),
    (VALID + "\nextra = 1\n", "extra", "unknown key"),
    (_sub('name = "t"\n', ""), "name", "missing"),
    (_sub("size = 20.0", ""), "workspace.size", "missing"),
    (_sub("joint_velocity = 0.6", ""), "robot.joint_velocity", "missing"),
    (_sub("[workspace]\norigin = [-10.0, -10.0]\nsize = 20.0\n", ""), "workspace", "missing"),
    (_sub('name = "t"', "name = 3"), "name", "string"),
    (_sub("size = 20.0", 'size = "20"'), "workspace.size", "number"),
    (_sub("size = 20.0", "size = -1.0"), "workspace.size", "> 0"),
    (_sub("size = 20.0", "size = nan"), "workspace.size", "finite"),
    (_sub("size = 20.0", "size = 1e39"), "workspace.size", "float32 range"),
    (_sub("joint_velocity = 0.6", "joint_velocity = 1e-39"), "robot.joint_velocity", "float32"),
    (
        _sub("link_lengths = [2.5, 2.5, 2.5]", "link_lengths = [2.5, 0.0, 2.5]"),
        "robot.link_lengths",
        "> 0",
    ),
    (
        _sub("link_lengths = [2.5, 2.5, 2.5]", "link_lengths = [2.5]"),
        "robot.link_lengths",
        "at least 2",
    ),
    (_sub("joint_velocity = 0.6", "joint_velocity = [0.6, 0.6]"), "robot.joint_velocity", "3"),
    (_sub("joint_velocity = 0.6", "joint_velocity = 0.0"), "robot.joint_velocity", "> 0"),
    (
        _sub("joint_velocity = 0.6", "joint_velocity = 0.6\njoint_limits = [1.0, 1.0]"),
        "robot.joint_limits",
        "lo must be < hi",
    ),
    (
        _sub("joint_velocity = 0.6", "joint_velocity = 0.6\ncontinuous = 1"),
        "robot.continuous",
        "true or false",
    ),
    (
        _sub(
            "polygon = [[1.0, 1.0], [3.0, 1.0], [2.0, 3.0]]", "polygon = [[1.0, 1.0], [3.0, 1.0]]"
        ),
        "obstacle[0].polygon",
        "at least 3",
    ),
    (
        _sub(
            "polygon = [[1.0, 1.0], [3.0, 1.0], [2.0, 3.0]]",
            "polygon = [[0.5, 0.5], [1.5, 1.5], [1.5, 0.5], [0.5, 1.5]]",
        ),
        "obstacle[0].polygon",
        "not simple",
    ),
    (_sub("point = [4.0, 5.0]", "point = [2.0, 1.5]"), "task[0].point", "inside obstacle[0]"),
    (_sub("point = [4.0, 5.0]", "point = [7.0, 7.0]"), "task[0].point", "reach"),
    (_sub("point = [4.0, 5.0]", "point = [4.0, 5.0]\nsize = 1"), "task[0].size", "unknown"),
    (_sub("origin = [-10.0, -10.0]", "origin = [-1.0, -1.0]"), "task", "outside the workspace"),
    (_sub("[[task]]\npoint = [-3.0, 2.0]\n", ""), "task", "at least two"),
    (VALID + "\n[objective]\nweights = [0.5, 0.6, -0.1]\n", "objective.weights", ">= 0"),
    (VALID + "\n[objective]\nweights = [0.5, 0.3, 0.3]\n", "objective.weights", "sum to 1"),
    (VALID + "\n[surface]\ngrid = 3\ndegree = [3, 3]\n", "surface.grid", "degree + 1"),
    (VALID + "\n[surface]\ndegree = [0, 2]\n", "surface.degree", ">= 1"),
    (VALID + "\n[surface]\nobstacle_height = 1.5\n", "surface.obstacle_height", "<= 1"),
    (VALID + "\n[ga]\npopulation = 2.5\n", "ga.population", "integer"),
    (VALID + '\n[ga]\nencoding = "binary"\n', "ga.encoding", "one of"),
    ('name = "t"\n[workspace\n', "invalid TOML", ""),
]


@pytest.mark.parametrize("text,key,words", DEFECTS)
def test_defects_raise_one_line_scene_error(text, key, words):
    with pytest.raises(SceneError) as info:
        parse_scene(text, "bad.toml")
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith("bad.toml: ")
    assert key in msg and words in msg


def test_unknown_key_suggests(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text(VALID + "\n[ga]\npopultion = 10\n")
    with pytest.raises(
        SceneError, match=r"s\.toml: ga\.popultion: unknown key \(did you mean 'population'\?\)"
    ):
        load_scene(f)


def test_a_renamed_key_is_read_under_its_new_name_with_a_warning():
    with pytest.warns(FutureWarning, match=r"r\.toml: ga\.polish: renamed to ga\.refine_pool"):
        s = parse_scene(VALID + "\n[ga]\npolish = 5\n", "r.toml")
    assert s.ga["refine_pool"] == 5 and "polish" not in s.ga
    with pytest.raises(SceneError, match=r"ga\.polish: renamed to 'refine_pool', which is set"):
        parse_scene(VALID + "\n[ga]\npolish = 5\nrefine_pool = 4\n", "r.toml")


def test_missing_file_and_binary(tmp_path):
    with pytest.raises(SceneError, match="cannot read"):
        load_scene(tmp_path / "nope.toml")
    f = tmp_path / "b.toml"
    f.write_bytes(b"\xff\xfe\x00")
    with pytest.raises(SceneError, match="UTF-8"):
        load_scene(f)


def test_link_width_grows_obstacles_for_tasks():
    text = _sub("point = [4.0, 5.0]", "point = [3.2, 1.0]")
    parse_scene(text)  # 0.2 from the obstacle: fine without width
    with pytest.raises(SceneError, match="link_width/2"):
        parse_scene(text.replace("joint_velocity = 0.6", "joint_velocity = 0.6\nlink_width = 0.5"))


_DEGENERATE_BASE = """name = "t"
[workspace]
origin = [-10.0, -10.0]
size = 20.0
[robot]
base = [0.0, 0.0]
link_lengths = [3.0, 3.0]
joint_velocity = 0.6
[[task]]
point = [4.0, 1.0]
[[task]]
point = [-4.0, 1.0]
"""


@pytest.mark.parametrize(
    "polygon,width,message",
    [
        ("[[1.0, 3.0], [2.0, 3.0], [2.0, 3.0], [1.5, 4.0]]", 0.0, "coincide"),
        ("[[1.0, 3.0], [1.5, 3.0], [2.0, 3.0]]", 0.0, "zero area"),
        ("[[0.0, 0.0], [1.0, 0.0], [0.5, -1.0]]", 0.0, "touches obstacle[0]"),
        ("[[0.2, 0.0], [1.0, 0.0], [0.5, -1.0]]", 0.5, "touches obstacle[0]"),
        ("[[4.1, 0.8], [5.0, 0.0], [4.5, 2.0]]", 0.5, "within link_width/2 of obstacle[0]"),
        # 0.2 from the task point: within a clearance of 0.25 asked for by thin links
        ("[[4.1, 0.8], [5.0, 0.0], [4.5, 2.0]]", "0.0\nclearance = 0.25", "+ clearance of"),
    ],
)
def test_degenerate_obstacles_are_refused_with_one_line(polygon, width, message):
    """Repeated vertices, zero area, an obstacle touching the base (or within link_width/2 of
    it), a task point within link_width/2 (+ the clearance asked for) of an obstacle."""
    text = _DEGENERATE_BASE.replace(
        "joint_velocity = 0.6", f"joint_velocity = 0.6\nlink_width = {width}"
    )
    with pytest.raises(SceneError) as err:
        parse_scene(text + f"[[obstacle]]\npolygon = {polygon}\n", source="t")
    assert message in str(err.value) and "\n" not in str(err.value)


def test_collinear_vertices_and_obstacles_outside_are_accepted():
    """A collinear middle vertex changes nothing; an obstacle wholly outside the workspace
    raises no grid point (the walls are high there already)."""
    from jaxbump.world.surface import z_values

    plain = "[[obstacle]]\npolygon = [[1.0, 3.0], [2.0, 3.0], [1.5, 4.0]]\n"
    extra = "[[obstacle]]\npolygon = [[1.0, 3.0], [1.5, 3.0], [2.0, 3.0], [1.5, 4.0]]\n"
    a = z_values(parse_scene(_DEGENERATE_BASE + plain, source="t"))
    b = z_values(parse_scene(_DEGENERATE_BASE + extra, source="t"))
    np.testing.assert_array_equal(a, b)
    outside = "[[obstacle]]\npolygon = [[20.0, 20.0], [21.0, 20.0], [20.5, 21.0]]\n"
    assert not z_values(parse_scene(_DEGENERATE_BASE + outside, source="t")).any()


def test_generated_cluttered_scene_with_capsule_links():
    # generate.cluttered_scene(link_width=w): the scene carries the width, and every task point
    # has a configuration whose capsules clear every obstacle (checked here by the exact
    # checker on IK samples, independently of the generator's own search).
    from jaxbump.model.checker import configuration_clearance
    from jaxbump.tools import generate

    text = generate.cluttered_scene(7, num_joints=3, num_tasks=4, link_width=0.4)
    scene = parse_scene(text, source="generated")
    assert scene.link_width == 0.4 and scene.num_joints == 3 and scene.num_tasks == 4
    assert "link_width" not in generate.cluttered_scene(7, num_joints=3, num_tasks=4)
    rng = np.random.default_rng(0)
    l1, l2 = scene.link_lengths[1], scene.link_lengths[2]
    for point in scene.tasks:
        theta0 = rng.uniform(0.0, 2 * np.pi, 4096)
        start = scene.base + scene.link_lengths[0] * np.stack([np.cos(theta0), np.sin(theta0)], 1)
        d = point - start
        c = (np.sum(d * d, 1) - l1 * l1 - l2 * l2) / (2 * l1 * l2)
        ok = np.abs(c) <= 1
        elbow = np.where(rng.random(4096) < 0.5, 1.0, -1.0) * np.arccos(np.clip(c, -1, 1))
        shoulder = np.arctan2(d[:, 1], d[:, 0]) - np.arctan2(
            l2 * np.sin(elbow), l1 + l2 * np.cos(elbow)
        )
        configs = np.mod(np.stack([theta0, shoulder - theta0, elbow], 1)[ok], 2 * np.pi)
        assert configuration_clearance(scene, configs).max() > 0
    with pytest.raises(ValueError, match="link_width"):
        generate.cluttered_scene(7, num_joints=3, num_tasks=4, link_width=-1.0)
