"""The memetic variant's step inside the compiled generation: every refine_every generations the
best refine_top children are refined by gradient (gradient.refine_one) and written back only
where the search's own evaluation does not find them worse."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxbump.evolution.constraint import better, order_key
from jaxbump.evolution.gradient import RefineConfig, refine_one
from jaxbump.evolution.settings import GAConfig
from jaxbump.model import chromosome as chrom_lib
from jaxbump.model.chromosome import take


def refine_config(config: GAConfig):
    """The refinement the memetic variant runs (same encoding and motion samples as the GA)."""
    return RefineConfig(
        steps=config.refine_steps,
        encoding=config.encoding,
        motion_samples=config.motion_samples,
        violation_price=config.violation_price,
    )


def memetic(problem, children, energy, violation, state, config: GAConfig):
    """Every config.refine_every generations: refine the best refine_top children (one
    vmapped refinement, a real branch of lax.cond: the other generations skip its cost). A
    refined individual replaces its original only where it is not worse by `better` on the
    search's own evaluation, so refinement never brings a collision into the population."""
    top = min(config.refine_top, config.population)
    rconfig = refine_config(config)

    def refine_children(args):
        children, energy, violation = args
        idx = jnp.argsort(order_key(energy, violation, config))[:top]
        out = jax.vmap(refine_one, in_axes=(None, 0, None))(problem, take(children, idx), rconfig)
        e, v = jax.vmap(chrom_lib.search_terms, in_axes=(None, 0, None))(
            problem, out.chromosome, config
        )
        keep = ~better(energy[idx], violation[idx], e, v, config)
        chosen = jax.tree_util.tree_map(
            lambda r, c: jnp.where(keep.reshape((-1,) + (1,) * (r.ndim - 1)), r, c),
            out.chromosome,
            take(children, idx),
        )
        children = jax.tree_util.tree_map(lambda c, r: c.at[idx].set(r), children, chosen)
        energy = energy.at[idx].set(jnp.where(keep, e, energy[idx]))
        violation = violation.at[idx].set(jnp.where(keep, v, violation[idx]))
        return children, energy, violation

    due = (state.generation + 1) % config.refine_every == 0
    return jax.lax.cond(due, refine_children, lambda a: a, (children, energy, violation))
