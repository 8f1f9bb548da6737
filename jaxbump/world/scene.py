"""Scene files: the TOML format, its schema and every check, in one place.

`load_scene(path)` reads a scene and returns a `Scene`; any defect raises `SceneError` with one
line naming the file, the key and what is wrong. The schema below (`_SCHEMA`) holds every key,
its type, its default and its own check; checks that relate keys to each other live in
`_check_geometry`. Adding a key is one entry in `_SCHEMA` (and its field in `Scene`).
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from jaxbump.world import geometry

TWO_PI = 2.0 * math.pi


class SceneError(ValueError):
    """A scene file is malformed; the message is one line: `file: key: what is wrong`."""


# --------------------------------------------------------------------------------------------
# Value checks. Each takes (value, fail) and returns the normalized value; `fail(msg)` raises.


def _is_number(x):
    return isinstance(x, int | float) and not isinstance(x, bool)


_FLOAT32_MAX = float(np.finfo(np.float32).max)
_FLOAT32_TINY = float(np.finfo(np.float32).tiny)


def _finite(x, fail):
    if not _is_number(x):
        fail(f"expected a number, got {_describe(x)}")
    if not math.isfinite(x):
        fail(f"must be finite, got {x}")
    if abs(x) > _FLOAT32_MAX or 0 < abs(x) < _FLOAT32_TINY:
        # the solver computes in float32: such a number would become inf or lose its precision
        fail(f"{x} is outside the float32 range the solver computes in (1.2e-38 to 3.4e38)")
    return float(x)


def _describe(x):
    if isinstance(x, dict):
        return "a table"
    if isinstance(x, list):
        return "a list"
    return f"{type(x).__name__} {x!r}"


def number(lo=None, hi=None, *, lo_open=False, hi_open=False):
    def check(x, fail):
        x = _finite(x, fail)
        if lo is not None and (x < lo or (lo_open and x == lo)):
            fail(f"must be {'>' if lo_open else '>='} {lo}, got {x}")
        if hi is not None and (x > hi or (hi_open and x == hi)):
            fail(f"must be {'<' if hi_open else '<='} {hi}, got {x}")
        return x

    return check


def integer(lo=None, hi=None):
    def check(x, fail):
        if not isinstance(x, int) or isinstance(x, bool):
            fail(f"expected an integer, got {_describe(x)}")
        if lo is not None and x < lo:
            fail(f"must be >= {lo}, got {x}")
        if hi is not None and x > hi:
            fail(f"must be <= {hi}, got {x}")
        return int(x)

    return check


def boolean(x, fail):
    if not isinstance(x, bool):
        fail(f"expected true or false, got {_describe(x)}")
    return x


def text(x, fail):
    if not isinstance(x, str):
        fail(f"expected a string, got {_describe(x)}")
    return x


def choice(*options):
    def check(x, fail):
        text(x, fail)
        if x not in options:
            fail(f"must be one of {', '.join(repr(o) for o in options)}, got {x!r}")
        return x

    return check


def vector(length, item=None):
    item = item or number()

    def check(x, fail):
        if not isinstance(x, list):
            fail(f"expected a list of {length} numbers, got {_describe(x)}")
        if len(x) != length:
            fail(f"expected {length} numbers, got {len(x)}")
        return [item(v, lambda m, i=i: fail(f"item {i}: {m}")) for i, v in enumerate(x)]

    return check


def number_list(item, min_len=1):
    def check(x, fail):
        if not isinstance(x, list):
            fail(f"expected a list of numbers, got {_describe(x)}")
        if len(x) < min_len:
            fail(f"expected at least {min_len} numbers, got {len(x)}")
        return [item(v, lambda m, i=i: fail(f"item {i}: {m}")) for i, v in enumerate(x)]

    return check


def scalar_or_list(item):
    """One number for all joints, or a list (length checked against the arm later)."""

    def check(x, fail):
        if isinstance(x, list):
            return number_list(item)(x, fail)
        return item(x, fail)

    return check


def polygon(x, fail):
    if not isinstance(x, list) or not all(isinstance(v, list) for v in x):
        fail(f"expected a list of [x, y] vertices, got {_describe(x)}")
    if len(x) < 3:
        fail(f"a polygon needs at least 3 vertices, got {len(x)}")
    pts = np.array([vector(2)(v, lambda m, i=i: fail(f"vertex {i}: {m}")) for i, v in enumerate(x)])
    defect = geometry.polygon_self_intersection(pts)
    if defect:
        fail(f"polygon is not simple: {defect}")
    return pts


def joint_limits(x, fail):
    """[lo, hi] for every joint (returns (2,)), or a list of [lo, hi] pairs (returns (k, 2))."""
    if not isinstance(x, list) or not x:
        fail(f"expected [lo, hi] or a list of [lo, hi] pairs, got {_describe(x)}")
    nested = all(isinstance(v, list) for v in x)
    out = []
    for i, pair in enumerate(x if nested else [x]):
        label = f"pair {i}: " if nested else ""
        lo, hi = vector(2)(pair, lambda m, label=label: fail(label + m))
        if lo >= hi:
            fail(f"{label}lo must be < hi, got [{lo}, {hi}]")
        out.append((lo, hi))
    return np.array(out) if nested else np.array(out[0])


# --------------------------------------------------------------------------------------------
# The schema: section -> key -> (check, default). `REQUIRED` marks keys without a default.

REQUIRED = object()
_Check = Callable[[Any, Callable[[str], None]], Any]

_SCHEMA: dict[str, dict[str, tuple[_Check, Any]]] = {
    "": {"name": (text, REQUIRED)},
    "workspace": {
        "origin": (vector(2), REQUIRED),
        "size": (number(0.0, lo_open=True), REQUIRED),
    },
    "robot": {
        "base": (vector(2), REQUIRED),
        "link_lengths": (number_list(number(0.0, lo_open=True), min_len=2), REQUIRED),
        "joint_velocity": (scalar_or_list(number(0.0, lo_open=True)), REQUIRED),
        "joint_limits": (joint_limits, [0.0, TWO_PI]),
        "continuous": (boolean, False),
        "link_width": (number(0.0), 0.0),
        "clearance": (number(0.0), 0.0),
    },
    "obstacle": {"polygon": (polygon, REQUIRED)},  # array of tables
    "task": {"point": (vector(2), REQUIRED)},  # array of tables
    "surface": {
        "grid": (integer(2, 2048), 64),
        "degree": (vector(2, integer(1, 9)), [2, 2]),
        "obstacle_height": (number(0.0, 1.0, lo_open=True), 1.0),
        "rasterization": (choice("cover", "inside"), "cover"),
    },
    "objective": {
        "weights": (vector(3, number(0.0, 1.0)), [0.4, 0.3, 0.3]),
        "intermediate": (integer(0, 64), 2),
        "link_samples": (integer(1, 256), 8),
    },
    "ga": {
        "population": (integer(2, 10_000_000), 300),
        "generations": (integer(1, 10_000_000), None),  # the preset's (settings.PRESETS)
        "stall_generations": (integer(1, 10_000_000), 100),
        "crossover_rate": (number(0.0, 1.0), 0.75),
        "mutation_rate": (number(0.0, 1.0), 0.035),
        "seeding_fraction": (number(0.0, 1.0), 0.1),
        "runs": (integer(1, 1000), 3),
        "seed": (integer(0, 2**31 - 1), 0),
        # Beyond the paper (settings.PRESETS gives each preset's values for these).
        "preset": (choice("default", "paper"), "default"),
        "encoding": (choice("keyed", "paper"), None),
        "elitism": (integer(0), None),
        "repair": (choice("ik", "none"), None),
        "motion_samples": (integer(0, 64), None),
        "elbow_flip": (boolean, None),
        "two_opt": (integer(0, 1000), None),
        "islands": (integer(1, 100_000), None),
        "migration_every": (integer(1, 10_000_000), None),
        "migrants": (integer(1, 10_000_000), None),
        "constraint": (choice("deb", "feasible_first", "penalty"), None),
        "violation_price": (number(0.0, 1e9), None),
        "euclidean_start": (boolean, None),
        "cluster_seed": (integer(0, 4096), None),
        "refine_pool": (integer(0, 4096), None),
        "mirror_plans": (integer(0, 4096), None),
        # The candidates and their refinement (jaxbump.search.pool).
        "candidates": (integer(1, 4096), 32),
        "refine_pool_steps": (integer(1, 100_000), 300),
        "refine_pool_short_steps": (integer(1, 100_000), 20),
        "refine_pool_rate": (number(0.0, 10.0, lo_open=True), 0.03),
        "refine_pool_violation": (number(0.0, 1e9), 1e-3),
        "refine_between_runs": (integer(0, 4096), 4),
        # The cluster DP (jaxbump.search.cluster): the seeds between runs, the final DP plans
        # and the fold plans.
        "cluster_seed_plans": (integer(1, 4096), 8),
        "final_dp_plans": (integer(0, 4096), 8),
        "fold_plans": (integer(0, 4096), 8),
        "dp_motion_samples": (integer(1, 1024), 8),
        "dp_detours": (integer(1, 4096), 16),
        "dp_detour_sigma": (number(0.0, 10.0), 0.15),
        "dp_detour_prune": (integer(1, 4096), 8),
        "dp_violation_price": (number(1.0, 1e9), 1e5),
        "project_steps": (integer(1, 10_000), 30),
        "project_damping": (number(0.0, 1e3, lo_open=True), 1e-3),
        "screen_candidates": (integer(2, 4096), 64),
        "screen_motion_samples": (integer(1, 1024), 4),
        "screen_all_tours": (integer(1, 10_000_000), 720),
        # When the chosen plan collides: one more run with denser motion samples.
        "retry_motion_factor": (integer(0, 64), 2),
        "retry_motion_samples": (integer(1, 1024), 64),
        # The configuration roadmap (jaxbump.search.discrete): its plans join the candidates.
        "roadmap": (integer(0, 1024), None),  # the preset's
        "roadmap_vias": (integer(0, 100_000), 1600),
        "roadmap_oversample": (integer(1, 64), 8),
        "roadmap_via_sigma": (number(0.0, 10.0), 0.3),
        "roadmap_edge_samples": (integer(8, 4096), 64),
        "roadmap_enumerate": (integer(1, 10_000_000), 20_000),
        "roadmap_tour_population": (integer(2, 100_000), 256),
        "roadmap_tour_generations": (integer(1, 100_000), 60),
        "roadmap_tour_inversion": (number(0.0, 1.0), 0.3),
        "roadmap_plans": (integer(1, 1024), 8),
        "roadmap_slack": (number(0.0, 100.0), 0.1),
        "roadmap_edges": (integer(0, 100_000_000), 50_000),
        "roadmap_probe": (integer(0, 1024), 16),
        "roadmap_probe_vias": (integer(0, 100_000), 200),
        # The layered descent (jaxbump.search.layered): the exact DP over configurations for
        # the fastest tours of the pool, iterated around them; its plans join the candidates.
        "descent": (integer(0, 1024), None),  # the preset's
        "descent_nodes": (integer(2, 4096), 48),
        "descent_local": (integer(0, 4096), 32),
        "descent_rounds": (integer(0, 10_000), 8),
        "descent_sigma": (number(0.0, 10.0), 0.5),
        "descent_shrink": (number(0.0, 1.0), 0.5),
        # The gradient-refined variants (jaxbump.refine; docs/algorithm.md, "Variants").
        "variant": (choice("ga", "ga+refine", "memetic"), "ga"),
        "refine_every": (integer(1, 10_000_000), 25),
        "refine_top": (integer(1, 10_000), 4),
        "refine_steps": (integer(1, 100_000), 20),
        "refine_optimizer": (choice("adam", "lbfgs"), "adam"),
        "final_refine_steps": (integer(1, 100_000), 300),
    },
}
_ARRAY_TABLES = ("obstacle", "task")
_OPTIONAL_SECTIONS = ("surface", "objective", "ga")


@dataclasses.dataclass(frozen=True)
class Scene:
    """A validated scene. Lengths in world units, angles in radians, times in seconds.

    Arrays: `origin` (2,), `base` (2,), `link_lengths` (n,), `joint_velocity` (n,) rad/s,
    `joint_limits` (n, 2) rad, `tasks` (M, 2), each of `obstacles` (k_i, 2).
    `ga` holds the [ga] table as given, with None where a preset decides
    (`jaxbump.evolution.settings`).
    """

    name: str
    source: str
    origin: np.ndarray
    size: float
    base: np.ndarray
    link_lengths: np.ndarray
    joint_velocity: np.ndarray
    joint_limits: np.ndarray
    continuous: bool
    link_width: float
    clearance: float
    obstacles: tuple[np.ndarray, ...]
    tasks: np.ndarray
    grid: int
    degree: tuple[int, int]
    obstacle_height: float
    weights: np.ndarray
    intermediate: int
    link_samples: int
    ga: dict
    rasterization: str = "cover"

    @property
    def num_joints(self) -> int:
        return len(self.link_lengths)

    @property
    def num_tasks(self) -> int:
        return len(self.tasks)

    def to_unit(self, points):
        """World points (..., 2) to the unit square of the bump surface."""
        return (np.asarray(points, float) - self.origin) / self.size

    @property
    def margin(self) -> float:
        """World units a link's axis must keep from every obstacle and wall: half the link
        width plus the required clearance."""
        return 0.5 * self.link_width + self.clearance

    def reach(self) -> tuple[float, float]:
        """Inner and outer radius of the annulus the tip can reach (joint limits ignored)."""
        total = float(np.sum(self.link_lengths))
        return max(0.0, 2.0 * float(np.max(self.link_lengths)) - total), total

    def replace(self, **changes) -> Scene:
        """A copy with fields changed (no re-validation: for in-code overrides like `ga`)."""
        return dataclasses.replace(self, **changes)

    def summary(self) -> str:
        inner, outer = self.reach()
        lines = [
            f"scene {self.name!r} ({self.source})",
            f"  workspace: origin {self.origin.tolist()}, size {self.size:g}",
            f"  arm: {self.num_joints} joints, links {self.link_lengths.tolist()}, base "
            f"{self.base.tolist()}, reach [{inner:g}, {outer:g}], "
            f"{'continuous joints' if self.continuous else 'limited joints'}",
            f"  {len(self.obstacles)} obstacles, {self.num_tasks} task points",
            f"  surface: {self.grid}x{self.grid} grid, degree {self.degree}, "
            f"height {self.obstacle_height:g}",
            f"  objective: weights {self.weights.tolist()}, r = {self.intermediate}, "
            f"{self.link_samples} samples per link",
        ]
        return "\n".join(lines)


# The keys a [ga] table may hold (GA_FIELDS: in the schema's order).
GA_FIELDS = tuple(_SCHEMA["ga"])
GA_KEYS = frozenset(GA_FIELDS)

# Keys renamed in a section: old -> new. The old name is still read, with a FutureWarning, for
# one version (CHANGELOG.md says which).
RENAMED_KEYS = {"ga": {"polish": "refine_pool"}}


def _renamed(table: dict, section: str, source: str, label: str) -> dict:
    """The table with renamed keys under their new names (a FutureWarning for each)."""
    renames = RENAMED_KEYS.get(section, {})
    out = {}
    for key, value in table.items():
        if key in renames:
            new = renames[key]
            if new in table:
                raise SceneError(f"{source}: {label}{key}: renamed to {new!r}, which is set too")
            warnings.warn(
                f"{source}: {label}{key}: renamed to {label}{new}; the old name is deprecated",
                FutureWarning,
                stacklevel=4,
            )
            key = new
        out[key] = value
    return out


def _unknown(key: str, known, source: str, label: str) -> SceneError:
    hint = _closest(key, known)
    return SceneError(
        f"{source}: {label}{key}: unknown key" + (f" (did you mean {hint!r}?)" if hint else "")
    )


def check_ga_table(table: dict, source: str, label: str = "ga.") -> dict:
    """Validate the keys given in a [ga]-like table (a sweep's overrides) by the scene schema;
    returns them normalized, without defaults. Raises SceneError."""
    schema = _SCHEMA["ga"]
    out = {}
    for key, value in _renamed(table, "ga", source, label).items():
        if key not in schema:
            raise _unknown(key, schema, source, label)

        def fail(msg, key=key):
            raise SceneError(f"{source}: {label}{key}: {msg}")

        out[key] = schema[key][0](value, fail)
    return out


def load_scene(path) -> Scene:
    """Read and validate a scene file (TOML). Raises SceneError on any defect."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as err:
        raise SceneError(f"{path}: cannot read file: {err.strerror or err}") from None
    return parse_scene(raw, source=str(path))


def parse_scene(data: bytes | str, source: str = "<string>") -> Scene:
    """Validate TOML text (bytes or str) as a scene; `source` names it in error messages."""
    if isinstance(data, bytes):
        try:
            data = data.decode("utf-8")
        except UnicodeDecodeError as err:
            raise SceneError(f"{source}: not UTF-8 text (byte {err.start})") from None
    try:
        doc = tomllib.loads(data)
    except tomllib.TOMLDecodeError as err:
        msg = " ".join(str(err).split())
        raise SceneError(f"{source}: invalid TOML: {msg}") from None
    return _build(doc, source)


def _failer(source: str):
    """key -> fail(msg), which raises `SceneError("source: key: msg")`."""

    def failer(key):
        def fail(msg):
            raise SceneError(f"{source}: {key}: {msg}")

        return fail

    return failer


def _read_table(table: dict, section: str, source: str, label: str) -> dict:
    """Every key of `section`'s schema: checked where given, its default where not."""
    schema = _SCHEMA[section]
    table = _renamed(table, section, source, label)
    for key in table:
        if key not in schema:
            raise _unknown(key, schema, source, label)
    out = {}
    for key, (check, default) in schema.items():
        if key in table:
            out[key] = check(table[key], _failer(source)(label + key))
        elif default is REQUIRED:
            raise SceneError(f"{source}: {label}{key}: missing required key")
        else:
            out[key] = default
    return out


def _sections(doc: dict, source: str) -> tuple[dict, dict]:
    """(the top-level keys, read; section name -> its raw table or list of tables)."""
    top_keys = {k: v for k, v in doc.items() if k not in _SCHEMA or k == ""}
    sections = {}
    for key, value in doc.items():
        if key in _SCHEMA and key != "":
            if key in _ARRAY_TABLES:
                if not isinstance(value, list) or not all(isinstance(t, dict) for t in value):
                    raise SceneError(f"{source}: {key}: expected [[{key}]] tables")
            elif not isinstance(value, dict):
                raise SceneError(f"{source}: {key}: expected a [{key}] table")
            sections[key] = value
    for key in top_keys:
        if key not in _SCHEMA[""]:
            raise _unknown(key, {**_SCHEMA[""], **{s: 0 for s in _SCHEMA if s}}, source, "")
    for section in ("workspace", "robot"):
        if section not in sections:
            raise SceneError(f"{source}: {section}: missing required table [{section}]")
    return _read_table(top_keys, "", source, ""), sections


def _joint_limits(limits, n: int, fail) -> np.ndarray:
    """(n, 2) radians from one [lo, hi] pair or n of them."""
    limits = np.asarray(limits, float)
    if limits.ndim == 1:
        return np.tile(limits, (n, 1))
    if len(limits) != n:
        fail(f"expected 1 or {n} [lo, hi] pairs, got {len(limits)}")
    return limits


def _check_surface_and_weights(surface: dict, objective: dict, failer) -> None:
    weights = np.array(objective["weights"])
    if abs(float(np.sum(weights)) - 1.0) > 1e-6:
        failer("objective.weights")(f"must sum to 1, got {float(np.sum(weights)):.6g}")
    degree = tuple(surface["degree"])
    if surface["grid"] < max(degree) + 1:
        failer("surface.grid")(
            f"must be at least degree + 1 = {max(degree) + 1}, got {surface['grid']}"
        )


def _build(doc: dict, source: str) -> Scene:
    failer = _failer(source)
    top, sections = _sections(doc, source)
    ws = _read_table(sections["workspace"], "workspace", source, "workspace.")
    robot = _read_table(sections["robot"], "robot", source, "robot.")
    obstacles = [
        _read_table(t, "obstacle", source, f"obstacle[{i}].")["polygon"]
        for i, t in enumerate(sections.get("obstacle", []))
    ]
    tasks = [
        _read_table(t, "task", source, f"task[{i}].")["point"]
        for i, t in enumerate(sections.get("task", []))
    ]
    if len(tasks) < 2:
        raise SceneError(
            f"{source}: task: at least two [[task]] tables are needed, got {len(tasks)}"
        )
    opt = {s: _read_table(sections.get(s, {}), s, source, f"{s}.") for s in _OPTIONAL_SECTIONS}
    n = len(robot["link_lengths"])
    surface, objective = opt["surface"], opt["objective"]
    _check_surface_and_weights(surface, objective, failer)
    scene = Scene(
        name=top["name"],
        source=source,
        origin=np.array(ws["origin"]),
        size=ws["size"],
        base=np.array(robot["base"]),
        link_lengths=np.array(robot["link_lengths"]),
        joint_velocity=_per_joint(robot["joint_velocity"], n, failer("robot.joint_velocity")),
        joint_limits=_joint_limits(robot["joint_limits"], n, failer("robot.joint_limits")),
        continuous=robot["continuous"],
        link_width=robot["link_width"],
        clearance=robot["clearance"],
        obstacles=tuple(obstacles),
        tasks=np.array(tasks, float),
        grid=surface["grid"],
        degree=tuple(surface["degree"]),
        obstacle_height=surface["obstacle_height"],
        rasterization=surface["rasterization"],
        weights=np.array(objective["weights"]),
        intermediate=objective["intermediate"],
        link_samples=objective["link_samples"],
        ga=dict(opt["ga"]),
    )
    _check_geometry(scene, failer)
    return scene


def _per_joint(value, n, fail):
    if isinstance(value, list):
        if len(value) != n:
            fail(f"expected one number or {n} (one per joint), got {len(value)}")
        return np.array(value, float)
    return np.full(n, float(value))


def _check_geometry(scene: Scene, failer):
    """Checks that relate keys to each other: where the base and the task points may lie."""
    lo, hi = scene.origin, scene.origin + scene.size
    half = scene.margin
    if np.any(scene.base < lo) or np.any(scene.base > hi):
        failer("robot.base")(f"{scene.base.tolist()} lies outside the workspace square")
    for k, poly in enumerate(scene.obstacles):
        if geometry.point_in_polygon(scene.base, poly):
            failer("robot.base")(f"{scene.base.tolist()} lies inside obstacle[{k}]")
        # the first link starts at the base: an obstacle touching it touches every configuration
        if float(geometry.polygon_boundary_distance(scene.base, poly)) <= half:
            failer("robot.base")(
                f"{scene.base.tolist()} touches obstacle[{k}] (every configuration would)"
            )
    inner, outer = scene.reach()
    for i, p in enumerate(scene.tasks):
        fail = failer(f"task[{i}].point")
        if np.any(p < lo + half) or np.any(p > hi - half):
            fail(f"{p.tolist()} lies outside the workspace square")
        for k, poly in enumerate(scene.obstacles):
            inside = geometry.point_in_polygon(p, poly)
            dist = float(geometry.polygon_boundary_distance(p, poly))
            if inside or dist <= half:
                keep = "link_width/2 + clearance" if scene.clearance else "link_width/2"
                where = "inside" if inside else f"within {keep} of"
                fail(f"{p.tolist()} lies {where} obstacle[{k}]")
        r = float(np.linalg.norm(p - scene.base))
        if r > outer + 1e-12 or r < inner - 1e-12:
            fail(
                f"{p.tolist()} is out of the arm's reach: distance {r:.6g} from the base, "
                f"reach is [{inner:.6g}, {outer:.6g}]"
            )


def _closest(key, options):
    """The option nearest to a mistyped key (edit distance <= 3), or None."""

    def dist(a, b):
        prev = list(range(len(b) + 1))
        for i, ca in enumerate(a, 1):
            cur = [i]
            for j, cb in enumerate(b, 1):
                cur.append(min(prev[j] + 1, cur[j - 1] + 1, prev[j - 1] + (ca != cb)))
            prev = cur
        return prev[-1]

    best = min((o for o in options if o), key=lambda o: dist(key, o), default=None)
    return best if best is not None and dist(key, best) <= 3 else None
