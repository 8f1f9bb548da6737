"""jaxbump: time-optimal task scheduling for planar articulated arms among obstacles.

Implements Xidias, Zacharia & Aspragathos (Robotica 28, 2010): obstacles as bumps of a B-spline
surface, the arm as a polyline on it, and a GA over tour and configurations, all in JAX.
"""

from importlib.metadata import PackageNotFoundError as _NotFound
from importlib.metadata import version as _version

from jaxbump.evolution.ga import GAConfig, GAParams, GAState
from jaxbump.evolution.gradient import RefineConfig, Refined, refine
from jaxbump.model.checker import Verification, verify
from jaxbump.model.chromosome import Chromosome
from jaxbump.model.objective import Terms, cycle_time, energy, flatness, position_error, terms
from jaxbump.search.result import Result, ResultError, load_result
from jaxbump.search.solver import solve
from jaxbump.tools import cache as _cache
from jaxbump.tools.export import Trajectory, trajectory
from jaxbump.world.problem import Plan, Problem, make_problem
from jaxbump.world.scene import Scene, SceneError, load_scene, parse_scene
from jaxbump.world.surface import surface_height

_cache.enable_default()

try:
    __version__ = _version("jaxbump")
except _NotFound:  # run from a source tree that was never installed
    __version__ = "0+unknown"

__all__ = [
    "__version__",
    "Chromosome",
    "GAConfig",
    "GAParams",
    "GAState",
    "Plan",
    "Problem",
    "RefineConfig",
    "Refined",
    "Result",
    "ResultError",
    "Scene",
    "SceneError",
    "Terms",
    "Trajectory",
    "Verification",
    "cycle_time",
    "energy",
    "flatness",
    "load_result",
    "load_scene",
    "make_problem",
    "parse_scene",
    "position_error",
    "refine",
    "solve",
    "surface_height",
    "terms",
    "trajectory",
    "verify",
]
