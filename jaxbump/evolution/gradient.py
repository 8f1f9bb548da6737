"""Gradient refinement of the angle genes for a fixed tour (optax), the GA's local search.

For a fixed tour the objective is smooth almost everywhere in the angles: the surface is a
C^(p-1) spline, the kinematics are trigonometric. Two pieces of E are not smooth and are replaced,
inside the loss only, by surrogates:

- the max over joints in eq. 6 (the slowest joint sets a move's time) becomes a log-sum-exp with
  temperature tau (seconds), tau LSE(x / tau) >= max(x), tightened geometrically from
  `temperature[0]` to `temperature[1]` over the steps: early on every joint near the slowest one
  feels the gradient (a hard max gives a gradient to one joint only, which stalls the descent
  when two joints are equally slow), late the surrogate is within tau log n of the true tc;
- |dtheta| becomes sqrt(dtheta^2 + eps^2), so a joint that does not move has a gradient of 0,
  not a sign that flips every step.

The task configurations are parameterized by their proximal joints: the last two joints are
solved analytically (kinematics.solve_last_two, elbow branch kept) inside the loss, so the tip
stays on its task point while the proximal joints move and D is 0 wherever the point is within
reach; the gradient flows through that solution. Reach is kept as a hard constraint: a step
that takes a task point out of the last two links' reach is undone for that configuration
(w3 D alone, squared and small, would let the descent trade the tip's accuracy for time).
Joint limits are kept by projection: after every step the genes are clipped into their bounds
(wrapped for continuous joints).

What is reported is never the surrogate: every step the true search energy (eq. 9, plus the
Flat of the moves when motion_samples > 0, as chromosome.search_energy) of the projected genes is
evaluated, and the best iterate by that measure is returned (the start included, so a
refinement never makes E worse).
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import optax

from jaxbump.model import chromosome as chrom_lib
from jaxbump.model import kinematics, objective
from jaxbump.model.chromosome import Chromosome
from jaxbump.world import programs
from jaxbump.world.problem import Plan, Problem

OPTIMIZERS = ("adam", "lbfgs")
# The key the motion jitter's shifts come from (folded with the step): a refinement stays a
# deterministic function of its inputs.
JITTER_SEED = 17
# Unit square: a refined iterate whose tips are all this close to their points (half of the
# 1e-4 of the workspace size that ga+refine keeps its plans within) may replace the GA's plan.
MISS_TOLERANCE = 5e-5


class RefineConfig(NamedTuple):
    """Static settings of a refinement (changing one recompiles).

    steps:          optimizer steps.
    optimizer:      "adam" (default) or "lbfgs" (optax.lbfgs with its zoom line search).
    learning_rate:  Adam's step (rad), decayed exponentially to a tenth over the steps;
                    ignored by L-BFGS (the line search sets the step).
    temperature:    (start, end) of the log-sum-exp temperature, seconds.
    abs_eps:        rad, the smoothing of |dtheta|.
    encoding:       the chromosome encoding ("keyed" or "paper").
    motion_samples: as ga.GAConfig: the Flat of this many configurations inside every move
                    is part of the energy refined.
    violation_price: as ga.GAConfig: Flat weighs objective.flat_weight(weights, this).
    motion_jitter:  the loss's motion samples sit at fractions shifted by a fresh uniform per
                    move every step (objective.motion_flatness's `shift`), so over its steps
                    the descent sees every part of every move; the true energy that picks the
                    best iterate keeps the search's fixed samples. Without it a descent towards
                    an obstacle can park a link between two fixed samples: refined Scene III
                    plans go 0.003-0.026 world units into an obstacle there,
                    seen only by the exact checker. Adam only: L-BFGS's curvature pairs and
                    line search need one loss across steps.
    """

    steps: int = 100
    optimizer: str = "adam"
    learning_rate: float = 0.01
    temperature: tuple[float, float] = (0.05, 0.001)
    abs_eps: float = 1e-4
    encoding: str = "keyed"
    motion_samples: int = 16
    violation_price: float = 0.0
    motion_jitter: bool = True


class Refined(NamedTuple):
    """What `refine` returns (leading axis k when refining k chromosomes).

    chromosome:   the best iterate by the true search energy among those whose tips are no
                  further off their task points than the given one's (or MISS_TOLERANCE of the
                  workspace); the given chromosome if none is better.
    energy:       its true search energy.
    start_energy: the true search energy of the chromosome given.
    history:      (steps,) the true search energy after every step (not the best so far).
    """

    chromosome: Chromosome
    energy: jax.Array
    start_energy: jax.Array
    history: jax.Array


def smooth_cycle_time(problem: Problem, plan: Plan, temperature, abs_eps) -> jax.Array:
    """The surrogate of tc (eqs. 6-7): the sum over moves of
    tau LSE_j(sqrt(d_j^2 + eps^2) / v_j / tau)."""
    delta = objective.move_deltas(objective.configuration_sequence(plan), problem.continuous)
    times = jnp.sqrt(delta * delta + abs_eps * abs_eps) / problem.joint_velocity
    return jnp.sum(temperature * jax.nn.logsumexp(times / temperature, axis=-1))


def snap(problem: Problem, chrom: Chromosome, encoding: str) -> Chromosome:
    """The last two joints of every task configuration solved onto its task point (the elbow
    branch each has now kept); differentiable in the proximal joints.

    Of the solution's angles modulo 2 pi, the one nearest the current angle is taken, clipped to
    the limits: solve_last_two wraps into [lo, lo + 2 pi), and an angle crossing a limit would
    otherwise jump by a full turn, and the moves with it. Where the clip takes the tip off its
    point, refine_one undoes the step for that configuration (reach is a hard constraint).
    """
    slots = chrom_lib.task_genes_by_tour_position(chrom, encoding)
    solve = jax.vmap(kinematics.solve_last_two, in_axes=(0, 0, None, None, None, None))
    old = chrom.task[slots]
    solved = solve(
        old,
        problem.tasks[chrom.tour],
        problem.link_lengths,
        problem.base,
        problem.joint_lo,
        problem.joint_hi,
    )
    step = kinematics.shorter_way(solved - old)
    nearest = jnp.clip(old + step, problem.joint_lo, problem.joint_hi)
    fixed = jnp.where(problem.continuous, solved, nearest)
    return chrom._replace(task=chrom.task.at[slots].set(fixed))


def project(problem: Problem, chrom: Chromosome, encoding: str) -> Chromosome:
    """Genes into their bounds: wrapped for continuous joints, clipped otherwise."""
    lo, hi = chrom_lib.gene_bounds(problem, chrom.inter.shape[-2], encoding)
    genes = chrom_lib.flat_angles(chrom)
    wrapped = lo + jnp.mod(genes - lo, hi - lo)
    absolute = jnp.arange(genes.shape[0]) < chrom.task.size
    if encoding == "paper":
        absolute = jnp.ones_like(absolute)
    genes = jnp.where(problem.continuous & absolute, wrapped, jnp.clip(genes, lo, hi))
    return chrom_lib.with_flat_angles(chrom, genes)


def surrogate_energy(
    problem: Problem, chrom: Chromosome, temperature, config: RefineConfig, shift=None
):
    """The smooth loss: E of eq. 9 with the surrogate tc, plus w2 times the Flat of the moves
    when config.motion_samples > 0 (at fractions shifted by `shift`, objective.motion_flatness),
    on the snapped chromosome."""
    plan = chrom_lib.decode(problem, snap(problem, chrom, config.encoding), config.encoding)
    w = problem.weights
    w_flat = objective.flat_weight(w, config.violation_price)
    e = w[0] * smooth_cycle_time(problem, plan, temperature, config.abs_eps)
    joints = objective.sequence_joints(problem, plan)
    e = (
        e
        + w_flat * objective.flatness(problem, plan, joints)
        + w[2] * objective.position_error(problem, plan, joints)
    )
    if config.motion_samples:
        motion = objective.motion_flatness(problem, plan, config.motion_samples, shift)
        e = e + w_flat * motion
    return e


def _tip_misses(problem: Problem, plan: Plan) -> jax.Array:
    """(M,) distance of every tip from its task point, unit square."""
    tips = kinematics.tip(plan.task_configs, problem.link_lengths, problem.base)
    miss = tips - problem.tasks[plan.tour]
    return jnp.sqrt(jnp.sum(miss * miss, axis=-1))


def _misses(problem: Problem, chrom: Chromosome, config: RefineConfig) -> jax.Array:
    """The largest distance of a tip from its task point, unit square."""
    return jnp.max(_tip_misses(problem, chrom_lib.decode(problem, chrom, config.encoding)))


def _optimizer(config: RefineConfig):
    if config.optimizer == "adam":
        schedule = optax.exponential_decay(
            config.learning_rate, max(config.steps, 1), 0.1, end_value=0.1 * config.learning_rate
        )
        return optax.adam(schedule)
    if config.optimizer == "lbfgs":
        return optax.lbfgs()
    raise ValueError(f"unknown optimizer {config.optimizer!r}; expected one of {OPTIMIZERS}")


def refine_one(problem: Problem, chrom: Chromosome, config: RefineConfig) -> Refined:
    """Refine one chromosome (no leading axis); see the module docstring."""
    opt = _optimizer(config)
    start = project(problem, snap(problem, chrom, config.encoding), config.encoding)
    params = (start.task, start.inter)
    t0, t1 = config.temperature
    steps = config.steps

    moves = chrom.task.shape[0] * (chrom.inter.shape[1] + 1)

    def loss(params, temperature, shift):
        task, inter = params
        return surrogate_energy(
            problem, chrom._replace(task=task, inter=inter), temperature, config, shift
        )

    def body(carry, i):
        params, opt_state, best, best_e = carry
        temperature = t0 * (t1 / t0) ** (i / max(steps - 1, 1))
        shift = None
        if config.motion_jitter and config.motion_samples and config.optimizer == "adam":
            key = jax.random.fold_in(jax.random.key(JITTER_SEED), i.astype(jnp.int32))
            shift = jax.random.uniform(key, (moves,), params[0].dtype)
        value, grads = jax.value_and_grad(loss)(params, temperature, shift)
        grads = jax.tree_util.tree_map(lambda g: jnp.where(jnp.isfinite(g), g, 0.0), grads)
        updates, opt_state = opt.update(
            grads,
            opt_state,
            params,
            value=value,
            grad=grads,
            value_fn=partial(loss, temperature=temperature, shift=shift),
        )
        previous = params
        params = optax.apply_updates(params, updates)
        current = project(
            problem,
            snap(problem, chrom._replace(task=params[0], inter=params[1]), config.encoding),
            config.encoding,
        )
        # Reach is a hard constraint: a task configuration whose tip the snap could not put
        # back on its point (the point left the last two links' reach) keeps its last value.
        miss = _tip_misses(problem, chrom_lib.decode(problem, current, config.encoding))
        off = jnp.zeros(miss.shape, bool).at[slots].set(miss > allowed)
        task = jnp.where(off[:, None], previous[0], current.task)
        current = current._replace(task=task)
        params = (current.task, current.inter)
        e = chrom_lib.search_energy(problem, current, config)
        better = (e < best_e) & (_misses(problem, current, config) <= max_miss)
        best = jax.tree_util.tree_map(lambda a, b: jnp.where(better, a, b), current, best)
        return (params, opt_state, best, jnp.where(better, e, best_e)), e

    start_e = chrom_lib.search_energy(problem, start, config)
    given_e = chrom_lib.search_energy(problem, chrom, config)
    # The chromosome as given competes too: snapping can cost E (a tip moved onto its point).
    first = jax.tree_util.tree_map(lambda a, b: jnp.where(given_e <= start_e, a, b), chrom, start)
    first_e = jnp.minimum(given_e, start_e)
    # An iterate counts only if no tip is further off its point than in the chromosome given
    # (or MISS_TOLERANCE of the workspace): w3 D is too small in E to keep the tips on by itself.
    max_miss = jnp.maximum(_misses(problem, chrom, config), MISS_TOLERANCE)
    slots = chrom_lib.task_genes_by_tour_position(chrom, config.encoding)
    allowed = jnp.maximum(
        _tip_misses(problem, chrom_lib.decode(problem, start, config.encoding)), MISS_TOLERANCE
    )
    carry = (params, opt.init(params), first, first_e)
    (_, _, best, best_e), history = jax.lax.scan(body, carry, jnp.arange(steps, dtype=jnp.float32))
    return Refined(best, best_e, given_e, history)


def refine(
    problem: Problem, chromosomes: Chromosome, config: RefineConfig | None = None, **kwargs
) -> Refined:
    """Refine k chromosomes (leading axis k) for their fixed tours: one vmapped, compiled call.

    Keyword arguments override fields of `config` (a RefineConfig; default RefineConfig()):
    `jaxbump.refine(problem, chroms, steps=200, optimizer="lbfgs")`.
    """
    config = (config or RefineConfig())._replace(**kwargs)
    if config.optimizer not in OPTIMIZERS:
        raise ValueError(f"unknown optimizer {config.optimizer!r}; expected one of {OPTIMIZERS}")
    if config.steps < 1:
        raise ValueError(f"steps must be >= 1, got {config.steps}")
    return _refine_batch(problem, chromosomes, config)


@programs.jit(static_argnames="config")
def _refine_batch(problem, chromosomes, config):
    return jax.vmap(refine_one, in_axes=(None, 0, None))(problem, chromosomes, config)
