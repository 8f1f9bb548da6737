"""How the GA orders individuals: by E alone (constraint "penalty", the paper), or by Deb's
constraint domination ("deb": a feasible individual beats an infeasible one, feasible ones
compare by E, infeasible ones by violation) or "feasible_first". Selection, elitism,
migration, the best-so-far and the memetic write-back all use `order_key` / `better` /
`fitness_of`, so none of them prefers an infeasible individual to a feasible one under "deb".
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxbump.evolution.settings import GAConfig

# Deb's feasibility rule: an individual is feasible when its violation (Flat summed over every
# configuration and motion sample the search looks at, unit heights) is at most this. Flat is
# exactly 0 where no raised control point is within a basis function's support, so this admits
# only vanishing touches of a bump's outer fringe; the exact checker stays the truth.
FEASIBLE_VIOLATION = 1e-4


def order_key(energy, violation, config: GAConfig) -> jax.Array:
    """(P,) keys whose ascending order is best first: E itself with constraint "penalty"; with
    "deb" the rank under constraint domination (feasible by E, then infeasible by violation,
    ties by E), int32."""
    if config.constraint == "penalty":
        return energy
    order = jnp.lexsort((energy, _shortfall(violation, config)))
    return jnp.zeros(order.shape, jnp.int32).at[order].set(jnp.arange(order.shape[0]))


def _shortfall(violation, config: GAConfig) -> jax.Array:
    """What ranks an individual before E does: 0 when feasible; else its violation ("deb") or
    1 ("feasible_first": infeasible ones then compare by E, whose w2 Flat term still counts
    their collisions)."""
    infeasible = violation > FEASIBLE_VIOLATION
    if config.constraint == "feasible_first":
        return infeasible.astype(violation.dtype)
    return jnp.where(infeasible, violation, 0.0)


def better(energy, violation, other_energy, other_violation, config: GAConfig) -> jax.Array:
    """Whether (energy, violation) beats (other_energy, other_violation): strictly lower E with
    "penalty"; constraint domination with "deb"."""
    if config.constraint == "penalty":
        return energy < other_energy
    mine, theirs = _shortfall(violation, config), _shortfall(other_violation, config)
    return (mine < theirs) | ((mine == theirs) & (energy < other_energy))


def fitness_of(energy, violation, config: GAConfig) -> jax.Array:
    """(P,) what selection maximizes: 1 / E (0 where E is not finite or not positive) with
    "penalty" (the paper's roulette wheel), P - rank with "deb" (a tournament then applies
    constraint domination; a roulette wheel becomes linear ranking)."""
    if config.constraint == "penalty":
        return jnp.where(jnp.isfinite(energy) & (energy > 0), 1.0 / energy, 0.0)
    key = order_key(energy, violation, config)
    return (energy.shape[0] - key).astype(jnp.float32)
