"""The chromosome (paper section 5.1), its two encodings, and how each decodes to a Plan.

A chromosome is a pytree: the tour as an int32 permutation (never stored as floats), and the
angle genes as float leaves.

- "paper": exactly section 5.1. `task[i]` is the configuration at tour position i and
  `inter[i]` the r intermediates of leg i, whatever task sits there: the angle blocks are
  positional, so crossover and inversion of the tour do not carry them along.
- "keyed": `task[k]` is the configuration of task id k (0-based), and `inter[k]` belongs to the
  leg leaving task k, stored as offsets from the straight joint-space line between the two task
  configurations of that leg. Reordering the tour keeps every task's configuration, and a leg's
  intermediates start out on the direct move (offset 0 costs no detour time).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxbump.model import kinematics, objective
from jaxbump.world.problem import Plan, Problem

# reach_task's tolerance (unit-square lengths): a tip this close to its task point is on it.
REACH_TOLERANCE = 1e-6

ENCODINGS = ("paper", "keyed")


class Chromosome(NamedTuple):
    """One individual (add a leading population axis for a population).

    tour:  (M,) int32, 0-based task ids in visiting order.
    task:  (M, n) float32, rad: task configurations (by tour position, or by task id if keyed).
    inter: (M, r, n) float32, rad: intermediate configurations (absolute, or offsets if keyed).
    """

    tour: jax.Array
    task: jax.Array
    inter: jax.Array


def offset_range(problem: Problem) -> jax.Array:
    """(n,) half-width of the range keyed offsets are drawn from: a quarter turn of the joint's
    range each way, enough to swing a link around an obstacle."""
    return 0.25 * (problem.joint_hi - problem.joint_lo)


def in_limits(problem: Problem, theta):
    """Angles into the joint range: wrapped for continuous joints, clipped otherwise."""
    wrapped = kinematics.wrap_angle(theta, problem.joint_lo)
    clipped = jnp.clip(theta, problem.joint_lo, problem.joint_hi)
    return jnp.where(problem.continuous, wrapped, clipped)


def decode(problem: Problem, chrom: Chromosome, encoding: str) -> Plan:
    """The Plan (tour order, absolute angles) a chromosome stands for."""
    if encoding == "paper":
        return Plan(chrom.tour, chrom.task, chrom.inter)
    if encoding != "keyed":
        raise ValueError(f"unknown encoding {encoding!r}")
    task = chrom.task[chrom.tour]  # (M, n) in tour order
    delta = objective.move_deltas(task, problem.continuous)
    r = chrom.inter.shape[-2]
    frac = (jnp.arange(1, r + 1, dtype=task.dtype) / (r + 1))[None, :, None]
    line = task[:, None, :] + frac * delta[:, None, :]
    inter = in_limits(problem, line + chrom.inter[chrom.tour])
    return Plan(chrom.tour, task, inter)


def search_terms(problem: Problem, chrom: Chromosome, config) -> tuple[jax.Array, jax.Array]:
    """(E, violation) of one chromosome as the search sees it (objective.search_terms of its
    decoded plan): what the GA (ga.GAConfig) and the gradient refinement
    (gradient.RefineConfig) minimize. `config`: anything with `encoding`, `motion_samples` and
    `violation_price`. NaN becomes +inf so it never wins."""
    plan = decode(problem, chrom, config.encoding)
    return objective.search_terms(problem, plan, config.motion_samples, config.violation_price)


def search_energy(problem: Problem, chrom: Chromosome, config) -> jax.Array:
    """E alone (`search_terms`)."""
    return search_terms(problem, chrom, config)[0]


def task_genes_by_tour_position(chrom: Chromosome, encoding: str) -> jax.Array:
    """(M,) index into `chrom.task` of the configuration used at each tour position."""
    if encoding == "paper":
        return jnp.arange(chrom.tour.shape[-1])
    return chrom.tour


def repair(problem: Problem, chrom: Chromosome, encoding: str) -> Chromosome:
    """Lamarckian repair: put the tip of every task configuration on its task point
    (kinematics.reach_task: the last two joints solved analytically, the proximal joints kept
    where they allow it, CCD first where they do not)."""
    slots = task_genes_by_tour_position(chrom, encoding)
    targets = problem.tasks[chrom.tour]  # (M, 2) target of each tour position
    solve = jax.vmap(kinematics.reach_task, in_axes=(0, 0, None, None, None, None))
    fixed = solve(
        chrom.task[slots],
        targets,
        problem.link_lengths,
        problem.base,
        problem.joint_lo,
        problem.joint_hi,
    )
    return chrom._replace(task=chrom.task.at[slots].set(fixed))


def repair_population(
    problem: Problem, population: Chromosome, encoding: str, chunk: int = 0
) -> Chromosome:
    """`repair` of every individual of a population (leading axis P), equal to
    jax.vmap(repair) but cheaper.

    The analytic two-link solve (reach_task's first try) is done for all P M task
    configurations; the iterative fallbacks only for those it leaves off target, gathered to
    the front and done `chunk` at a time in a while_loop (default: P M / 16, at least 64). In a
    GA generation only a few per cent need them (mutated proximal joints), so this costs a
    fraction of the vmapped version, which runs FABRIK twice on every configuration.
    """
    pop_size, m = population.tour.shape
    slots = jax.vmap(task_genes_by_tour_position, in_axes=(0, None))(population, encoding)
    theta = jnp.take_along_axis(population.task, slots[..., None], axis=1).reshape(pop_size * m, -1)
    targets = problem.tasks[population.tour].reshape(pop_size * m, 2)
    args = (problem.link_lengths, problem.base, problem.joint_lo, problem.joint_hi)
    start = jnp.clip(
        kinematics.wrap_angle(theta, problem.joint_lo), problem.joint_lo, problem.joint_hi
    )
    first = jax.vmap(kinematics.solve_last_two, in_axes=(0, 0) + (None,) * 4)(start, targets, *args)
    tips = kinematics.tip(first, problem.link_lengths, problem.base)
    need = jnp.linalg.norm(tips - targets, axis=-1) > REACH_TOLERANCE
    total = pop_size * m
    size = min(total, chunk or max(64, total // 16))
    order = jnp.argsort(~need, stable=True)  # the ones that need the fallbacks first
    count = jnp.sum(need)
    reach = jax.vmap(kinematics.reach_task, in_axes=(0, 0) + (None,) * 4)

    def body(carry):
        i, out = carry
        idx = jax.lax.dynamic_slice(jnp.pad(order, (0, size)), (i * size,), (size,))
        valid = (i * size + jnp.arange(size)) < count
        fixed = reach(theta[idx], targets[idx], *args)
        idx = jnp.where(valid, idx, total)  # out of bounds: dropped
        return i + 1, out.at[idx].set(fixed, mode="drop")

    _, fixed = jax.lax.while_loop(lambda c: c[0] * size < count, body, (jnp.int32(0), first))
    fixed = fixed.reshape(pop_size, m, -1)
    rows = jnp.arange(pop_size)[:, None]
    return population._replace(task=population.task.at[rows, slots].set(fixed))


def random_chromosome(key, problem: Problem, num_intermediate: int, encoding: str) -> Chromosome:
    """A uniformly random individual: random tour, angles uniform in the joint limits (offsets
    uniform in +-offset_range for the keyed encoding)."""
    key_tour, key_task, key_inter = jax.random.split(key, 3)
    m, n = problem.num_tasks, problem.num_joints
    lo, hi = problem.joint_lo, problem.joint_hi
    tour = jax.random.permutation(key_tour, m).astype(jnp.int32)
    task = jax.random.uniform(key_task, (m, n), lo.dtype, lo, hi)
    shape = (m, num_intermediate, n)
    if encoding == "keyed":
        # Half of the legs start on the straight joint-space move, half with a random detour.
        half = offset_range(problem)
        key_inter, key_direct = jax.random.split(key_inter)
        inter = jax.random.uniform(key_inter, shape, lo.dtype, -half, half)
        detour = jax.random.bernoulli(key_direct, 0.5, (m, 1, 1))
        inter = jnp.where(detour, inter, 0.0)
    else:
        inter = jax.random.uniform(key_inter, shape, lo.dtype, lo, hi)
    return Chromosome(tour, task, inter)


def gene_bounds(problem: Problem, num_intermediate: int, encoding: str):
    """(lo, hi) of every angle gene in the flat order [task genes, intermediate genes]."""
    m, n = problem.num_tasks, problem.num_joints
    task_lo = jnp.broadcast_to(problem.joint_lo, (m, n)).reshape(-1)
    task_hi = jnp.broadcast_to(problem.joint_hi, (m, n)).reshape(-1)
    if encoding == "keyed":
        half = offset_range(problem)
        ilo, ihi = -half, half
    else:
        ilo, ihi = problem.joint_lo, problem.joint_hi
    shape = (m, num_intermediate, n)
    inter_lo = jnp.broadcast_to(ilo, shape).reshape(-1)
    inter_hi = jnp.broadcast_to(ihi, shape).reshape(-1)
    return jnp.concatenate([task_lo, inter_lo]), jnp.concatenate([task_hi, inter_hi])


def flat_angles(chrom: Chromosome) -> jax.Array:
    """The angle genes as one vector [task (M n), inter (M r n)] for one-point crossover."""
    return jnp.concatenate([chrom.task.reshape(-1), chrom.inter.reshape(-1)])


def with_flat_angles(chrom: Chromosome, genes) -> Chromosome:
    """Inverse of flat_angles."""
    split = chrom.task.size
    return chrom._replace(
        task=genes[:split].reshape(chrom.task.shape), inter=genes[split:].reshape(chrom.inter.shape)
    )


def take(tree, idx):
    """Index the leading (population) axis of every leaf."""
    return jax.tree_util.tree_map(lambda x: x[idx], tree)


def as_rows(tree):
    """One individual (or any pytree) as a stack of one: a leading axis of length 1 on every
    leaf, the inverse of `take(stack, 0)`."""
    return jax.tree_util.tree_map(lambda x: x[None], tree)
