"""Islands (GAConfig.islands = I > 1): the population as I islands of P / I individuals;
selection and elitism stay inside an island, and every migration_every generations the best
migrants of each island replace the worst of the next one (a ring)."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxbump.evolution import operators
from jaxbump.evolution.constraint import order_key
from jaxbump.evolution.settings import GAConfig


def select(key, fitness, num: int, config: GAConfig) -> jax.Array:
    """(islands, num) parent indices into the population, each island's drawn from itself."""

    def draw(key, fitness):
        if config.selection == "tournament":
            return operators.tournament_selection(key, fitness, num, 3)
        return operators.roulette_selection(key, fitness, num)

    if config.islands == 1:
        return draw(key, fitness)[None]
    island = config.population // config.islands
    local = jax.vmap(draw)(
        jax.random.split(key, config.islands), fitness.reshape(config.islands, island)
    )
    return local + (jnp.arange(config.islands, dtype=jnp.int32) * island)[:, None]


def per_island(order, values, k: int, config: GAConfig) -> jax.Array:
    """(islands * k,) population indices: the first k of each island by `order` (argsort)."""
    island = config.population // config.islands
    first = order(values.reshape(config.islands, island), axis=1)[:, :k]
    return (first + jnp.arange(config.islands, dtype=jnp.int32)[:, None] * island).reshape(-1)


def migrate(children, energy, violation, state, config: GAConfig):
    """Every config.migration_every generations the best config.migrants of island i replace
    the worst of island i + 1 (mod islands), copies carried with their energy and violation (a
    lax.cond: the other generations skip it)."""
    m = config.migrants

    def move(args):
        children, energy, violation = args
        key = order_key(energy, violation, config)
        best = per_island(jnp.argsort, key, m, config).reshape(config.islands, m)
        src = jnp.roll(best, 1, axis=0).reshape(-1)  # island i + 1 receives island i's best
        dst = per_island(jnp.argsort, -key, m, config)
        children = jax.tree_util.tree_map(lambda c: c.at[dst].set(c[src]), children)
        return children, energy.at[dst].set(energy[src]), violation.at[dst].set(violation[src])

    due = (state.generation + 1) % config.migration_every == 0
    return jax.lax.cond(due, move, lambda a: a, (children, energy, violation))
