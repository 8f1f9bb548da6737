"""The objective must be finite: a plan whose E (or a term of it) is NaN or infinite is an
error that names the term, never a result (ObjectiveError; the CLI exits 1 with one line)."""

from __future__ import annotations

import numpy as np

from jaxbump.evolution.settings import GAConfig
from jaxbump.model import objective
from jaxbump.world import programs
from jaxbump.world.problem import Plan
from jaxbump.world.scene import Scene


class ObjectiveError(RuntimeError):
    """The objective of the best plan is NaN or infinite; nothing is written. The message names
    the term."""


@programs.jit(static_argnames="motion_samples")
def _terms(problem, plan: Plan, motion_samples: int):
    """E's terms of `plan`, and the motion Flat when motion_samples > 0: one compiled program
    (op by op, the guard compiled some 100 small programs on a solve's first plan)."""
    t = objective.terms(problem, plan)
    motion = objective.motion_flatness(problem, plan, motion_samples) if motion_samples else None
    return t, motion


def check_objective(scene: Scene, problem, plan: Plan, config: GAConfig, where: str):
    """Raise ObjectiveError naming every term of E that is not finite for `plan`."""
    t, motion = _terms(problem, plan, config.motion_samples)
    values = [
        ("cycle time tc (eq. 7)", t.cycle_time),
        ("Flat (eq. 5)", t.flatness),
        ("position error D (eq. 8)", t.position_error),
    ]
    if motion is not None:
        values.append(("motion Flat", motion))
    bad = [f"{name} = {float(v)}" for name, v in values if not np.isfinite(float(v))]
    if not bad and np.isfinite(float(t.energy)):
        return
    if not bad:
        bad = [f"E (eq. 9) = {float(t.energy)} (the weighted sum overflows)"]
    raise ObjectiveError(
        f"{scene.name}: the objective is not finite {where}: {', '.join(bad)}; no result written "
        "(look for extreme magnitudes in the scene: joint_velocity, link_lengths, size)"
    )
