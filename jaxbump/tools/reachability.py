"""Which task points have a collision-free configuration at all: the answer behind a plan that
still collides.

A plan can collide because the search did not find a way around an obstacle, or because some
task point cannot be reached without touching one (a point in a narrow pocket, behind a wall,
or so close to an obstacle that the links cannot clear it). `probe` tells these apart the only
way that is available for a redundant arm, by sampling: `num` configurations per task point
with the tip on it (`cluster.ik_samples`: proximal joints uniform within their limits, the last
two solved analytically, FABRIK where that does not reach), each checked by the exact checker
(polygons in float64, not the surface). A task none of whose reaching samples is collision-free
is *blocked*: no collision-free configuration was found among `num` (this is evidence, not a
proof; a free pocket thinner than the sampling can exist). `jaxbump solve` reports blocked
tasks by name when its plan collides (exit 3).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import numpy as np

from jaxbump.model import checker
from jaxbump.search.cluster import ik_samples
from jaxbump.world import programs
from jaxbump.world.problem import make_problem
from jaxbump.world.scene import Scene

NUM_SAMPLES = 4096
# A sample reaches its task point when its tip is this close (unit square: world / size):
# the analytic solution lands to float32 rounding, a point out of reach misses by far more.
REACH_TOLERANCE = 1e-4


_ik_samples = programs.jit(ik_samples, static_argnums=3)


class TaskReach(NamedTuple):
    task: int  # task id, 1-based as in tours
    point: tuple[float, float]  # world units
    reached: int  # samples whose tip lands on the point
    free: int  # of those, collision-free by the exact checker
    best_clearance: float  # the largest exact clearance among reaching samples (nan: none)

    @property
    def blocked(self) -> bool:
        return self.free == 0

    @property
    def where(self) -> str:
        return f"task {self.task} at ({self.point[0]:.4g}, {self.point[1]:.4g})"

    def describe(self, num: int) -> str:
        where = self.where
        if self.reached == 0:
            return f"{where} is out of the arm's reach within its joint limits ({num} samples)"
        return (
            f"{where} has no collision-free configuration among {self.reached} of {num} "
            f"samples that reach it (best clearance {self.best_clearance:.3g})"
        )


def probe(scene: Scene, num: int = NUM_SAMPLES, seed: int = 0) -> list[TaskReach]:
    """Sample `num` configurations on every task point and check each exactly (see module)."""
    problem = make_problem(scene)
    configs, miss = _ik_samples(jax.random.key(seed), problem, problem.tasks, num)
    configs = np.asarray(configs, float)
    reached = np.asarray(miss) <= REACH_TOLERANCE  # unit-square lengths
    clearance = checker.configuration_clearance(scene, configs)  # (M, num), world units
    out = []
    for k in range(scene.num_tasks):
        c = clearance[k][reached[k]]
        out.append(
            TaskReach(
                task=k + 1,
                point=(float(scene.tasks[k, 0]), float(scene.tasks[k, 1])),
                reached=int(reached[k].sum()),
                free=int(np.sum(c > 0.0)),  # as verify: collision-free is clearance > 0
                best_clearance=float(c.max()) if c.size else float("nan"),
            )
        )
    return out


def blocked_summary(scene: Scene, num: int = NUM_SAMPLES) -> str:
    """One clause for a colliding plan's message: the blocked tasks by name, or that every task
    point has collision-free configurations (so the moves between them are what collides)."""
    reach = probe(scene, num)
    blocked = [r for r in reach if r.blocked]
    if not blocked:
        return (
            f"every task point has collision-free configurations (exact check of {num} "
            "samples each), so the moves between them collide"
        )
    return "; ".join(r.describe(num) for r in blocked)
