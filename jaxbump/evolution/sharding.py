"""The population axis over several devices: a 1-D mesh ("pop",) and the constraint that puts
every leaf's leading axis on it (GAConfig.devices; a no-op on one device)."""

from __future__ import annotations

import jax
import numpy as np

from jaxbump.evolution.settings import GAConfig


def mesh(config: GAConfig) -> jax.sharding.Mesh:
    """The 1-D mesh ("pop",) over the first config.devices devices."""
    return jax.sharding.Mesh(np.asarray(jax.devices()[: config.devices]), ("pop",))


def shard(tree, config: GAConfig):
    """Constrain every leaf's leading (population) axis to be split over the mesh (no-op on
    one device)."""
    if config.devices == 1:
        return tree
    spec = jax.sharding.NamedSharding(mesh(config), jax.sharding.PartitionSpec("pop"))
    return jax.tree_util.tree_map(lambda x: jax.lax.with_sharding_constraint(x, spec), tree)
