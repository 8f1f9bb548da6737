"""Settings: the one path from a scene's [ga] table and overrides to what a GA run needs.

    s, config, params = settings.resolve(scene, population=200, seed=3)

- `Settings`: every [ga] value with the preset's values filled in (PRESETS), each given value
  checked by the scene schema (scene.check_ga_table: one line naming the key on a bad value);
- `GAConfig` and `config_of`: the GA's static configuration (what fixes shapes and code paths;
  changing one recompiles), checked by `check_config` (ConfigError: settings that do not fit
  together, such as islands that do not divide the population);
- `GAParams` and `params_of`: the traced rates (a sweep over rates is a vmap of them);
- `parse_seeds`: the seed grammar ('0-9', '0,3,5', '0-2,7') of the CLI and the sweep specs.

solve, sweep, bench and the benchmarks all call `resolve` (or its three parts).

Adding an option is three edits: its key in scene._SCHEMA["ga"] (default None when a preset
sets it), its value in each preset below, and, when the compiled step reads it, a field of the
same name in GAConfig (`config_of` copies every GAConfig field that has a setting of that
name). `Settings` is made from the schema and the presets, so it needs no edit.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from jaxbump.world.scene import GA_FIELDS, GA_KEYS, Scene, check_ga_table

CONSTRAINTS = ("penalty", "deb", "feasible_first")


class GAConfig(NamedTuple):
    """Static settings: changing one recompiles.

    population:       number of individuals P.
    num_intermediate: r, intermediate configurations per leg.
    encoding:         "paper" or "keyed" (see chromosome.py).
    selection:        "roulette" (the paper: probability proportional to 1/E) or "tournament"
                      (the best of 3 drawn at random; insensitive to how E is scaled).
    mutation:         "reset" (the paper: with probability mutation_rate one angle gene is
                      replaced by a uniform value in its range) or "gaussian" (that, and also
                      every angle gene with probability mutation_rate gets N(0, sigma) added,
                      sigma shrinking linearly to a tenth over the run).
    crossover:        angle genes: "one_point" (the paper) or "blocks" (keyed encoding only:
                      each task's configuration and leg offsets come whole from either parent,
                      uniformly, so good configurations of different tasks can be combined).
    elitism:          the best k of a generation replace the worst k children (0: off).
    repair:           re-solve the last two joints of task configurations analytically.
    motion_samples:   configurations inside every move where the search also measures Flat
                      (0: the paper's eq. 9 alone).
    elbow_flip:       mutation also mirrors the elbow (the last joint's angle negated) of each
                      task configuration with probability mutation_rate; with repair the last two
                      joints are then solved on the other IK branch.
    two_opt:          keyed encoding: up to this many best-improvement 2-opt moves on every
                      child's tour, judged by their exact change of the cycle time (two_opt.py;
                      0: off).
    refine_every:     memetic variant: every this many generations the best `refine_top`
                      individuals are refined by gradient (gradient.py, `refine_steps` Adam steps)
                      inside the compiled step and written back (0: off, the pure GA).
    islands:          1: one population, parents drawn from all of it (the paper). I > 1: the
                      population is I islands of population / I individuals; selection and
                      elitism stay inside an island, and every `migration_every` generations
                      the best `migrants` of each island replace the worst of the next one
                      (a ring). Independent islands keep several basins of a multimodal problem
                      alive where one population converges on one.
    constraint:       "penalty" (collisions are the Flat term of E; see violation_price) or
                      "deb" (Deb's constraint domination: a feasible individual, whose violation
                      is at most FEASIBLE_VIOLATION, beats an infeasible one; feasible ones
                      compare by E, infeasible ones by violation, then E), used by selection,
                      elitism, migration, the best-so-far and the memetic write-back.
                      "feasible_first": feasible ones first, then everyone by E. Both measured
                      worse than "penalty" on Scene II (docs/algorithm.md), so opt-in.
    violation_price:  seconds of cycle time the search charges, at the least, per unit of
                      violation: the weight of Flat (and of the motion samples) in the search
                      energy is max(w2, w1 violation_price), so the weights can raise the price
                      of touching an obstacle but not lower it (0: w2 as given, the paper).
                      Reported objectives stay eq. 9.
    devices:          the population axis is sharded over the first `devices` devices (a Mesh
                      with the axis "pop"): every individual's variation runs where it lives and
                      the evaluation is a shard_map, each device evaluating its own shard.
                      Selection gathers parents across the shards (islands = 1) or, with
                      islands a multiple of devices, within a device's islands. Changes where
                      the numbers are computed, not the random draws (threefry is partitionable).
    """

    population: int
    num_intermediate: int
    encoding: str = "keyed"
    selection: str = "tournament"
    mutation: str = "gaussian"
    crossover: str = "blocks"
    elitism: int = 2
    repair: bool = True
    motion_samples: int = 16
    elbow_flip: bool = True
    two_opt: int = 2
    refine_every: int = 0
    refine_top: int = 4
    refine_steps: int = 20
    islands: int = 1
    migration_every: int = 10
    migrants: int = 2
    devices: int = 1
    constraint: str = "penalty"
    violation_price: float = 300.0


class ConfigError(ValueError):
    """Settings that do not fit together (the message says which and why)."""


def check_config(config: GAConfig) -> None:
    """Raise ConfigError for settings no population can have (called by `init`)."""
    p, i, d = config.population, config.islands, config.devices
    if i < 1 or p % i or p // i < 2:
        raise ConfigError(
            f"islands {i} must divide the population {p} into islands of 2 or more individuals"
        )
    if i > 1 and not 1 <= config.migrants < p // i:
        raise ConfigError(
            f"migrants {config.migrants} must be 1..{p // i - 1} (island size {p // i})"
        )
    if i > 1 and config.migration_every < 1:
        raise ConfigError(f"migration_every must be >= 1, got {config.migration_every}")
    if config.constraint not in CONSTRAINTS:
        raise ConfigError(f"constraint must be one of {CONSTRAINTS}, got {config.constraint!r}")
    if d < 1 or p % d:
        raise ConfigError(f"devices {d} must divide the population {p}")
    if d > 1 and len(jax.devices()) < d:
        raise ConfigError(
            f"devices {d}: this process sees {len(jax.devices())} "
            f"{jax.devices()[0].platform.upper()} device(s) (on a CPU, "
            f"XLA_FLAGS=--xla_force_host_platform_device_count={d} gives {d})"
        )


class GAParams(NamedTuple):
    """Traced hyperparameters: () float32 each.

    crossover_rate, mutation_rate: probabilities (section 5.3).
    mutation_sigma: rad, initial step of the gaussian mutation.
    horizon: generations over which the gaussian step shrinks (the run's generation limit).
    free_tour: 1 the tours evolve; 0 every individual keeps the tour it has (no inversion, no
        2-opt; Order Crossover of equal tours is that tour): the GA over configurations only,
        the decoupled approach the paper compares against, and the run after a cluster seed.
        Traced, so that a run with a free tour and one with a fixed tour share one compiled
        chunk (solver.py runs both).
    """

    crossover_rate: jax.Array
    mutation_rate: jax.Array
    mutation_sigma: jax.Array
    horizon: jax.Array
    free_tour: jax.Array


def make_params(
    crossover_rate=0.75, mutation_rate=0.035, mutation_sigma=0.3, horizon=500, free_tour=True
):
    return GAParams(
        jnp.float32(crossover_rate),
        jnp.float32(mutation_rate),
        jnp.float32(mutation_sigma),
        jnp.float32(horizon),
        jnp.float32(free_tour),
    )


# Values of the options beyond the paper, per preset. "paper" is section 5 as written; "default" is
# what jaxbump recommends (docs/algorithm.md, "What the default adds"). A key here that is not a
# [ga] key (selection, mutation, ...) is a preset-only setting: overrides may set it.
PRESETS = {
    "paper": {
        "generations": 500,
        "encoding": "paper",
        "selection": "roulette",
        "mutation": "reset",
        "crossover": "one_point",
        "elitism": 0,
        "repair": "none",
        "motion_samples": 0,
        "mutation_sigma": 0.0,
        "elbow_flip": False,
        "two_opt": 0,
        "islands": 1,
        "migration_every": 10,
        "migrants": 2,
        "constraint": "penalty",
        "violation_price": 0.0,
        "euclidean_start": False,
        "cluster_seed": 0,
        "refine_pool": 0,
        "mirror_plans": 0,
        "roadmap": 0,
        "descent": 0,
    },
    "default": {
        # 300 against 500 generations a run, seeds 0-9: Scene III
        # median 6.146 -> 6.030 s, wall 86-97 -> 64-78 s; Scene II median 4.262 -> 4.455 s
        # (worst 4.763 both), wall 41-81 -> 32-50 s. The refinement finishes what the GA leaves.
        "generations": 300,
        "encoding": "keyed",
        "selection": "tournament",
        "mutation": "gaussian",
        "crossover": "blocks",
        "elitism": 2,
        "repair": "ik",
        "motion_samples": 16,
        "mutation_sigma": 0.3,
        "elbow_flip": True,
        "two_opt": 2,
        "islands": 1,
        "migration_every": 10,
        "migrants": 2,
        "constraint": "penalty",
        "violation_price": 300.0,
        "euclidean_start": False,
        "cluster_seed": 128,
        "refine_pool": 16,
        "mirror_plans": 15,
        "roadmap": 64,
        "descent": 4,
    },
}

_PRESET_ONLY = tuple(k for k in PRESETS["default"] if k not in GA_KEYS)
assert all(set(p) == set(PRESETS["default"]) for p in PRESETS.values()), "presets differ in keys"

# Every [ga] key (schema order), then the preset-only ones. Values: as the schema checks them
# (int, float, bool, str); scene._SCHEMA["ga"] gives each key's range, docs/formats.md each meaning.
Settings = NamedTuple("Settings", [(k, Any) for k in (*GA_FIELDS, *_PRESET_ONLY)])
Settings.__doc__ = "Every [ga] value, the preset's filled in (settings.PRESETS, scene._SCHEMA)."


class Resolved(NamedTuple):
    settings: Settings
    config: GAConfig
    params: GAParams


def of_scene(scene: Scene, **overrides) -> Settings:
    """The scene's [ga] table with its preset filled in and `overrides` (not None) applied,
    each checked by the scene schema (SceneError, one line, on a bad value or unknown key)."""
    given = {k: v for k, v in scene.ga.items() if v is not None}
    overrides = {k: v for k, v in overrides.items() if v is not None}
    # the preset-only fields (selection, mutation, ...: not [ga] keys) pass as given
    internal = {k: v for k, v in overrides.items() if k in _PRESET_ONLY}
    table = {k: v for k, v in overrides.items() if k not in internal}
    given.update(check_ga_table(table, "option", ""), **internal)
    values = dict(PRESETS[given.get("preset", "default")])
    values.update(given)
    values.setdefault("preset", "default")
    if values["encoding"] != "keyed":
        # blocks and 2-opt's carried legs belong to task ids: keyed encoding only
        if values["crossover"] == "blocks":
            values["crossover"] = "one_point"
        values["two_opt"] = 0
    return Settings(**{f: values[f] for f in Settings._fields})


# GAConfig fields that are not a setting of the same name, copied as is
_DERIVED = {
    "num_intermediate": lambda scene, s: scene.intermediate,
    "elitism": lambda scene, s: min(s.elitism, s.population // s.islands - 1),
    "repair": lambda scene, s: s.repair == "ik",
    "refine_every": lambda scene, s: s.refine_every if s.variant == "memetic" else 0,
}


def config_of(scene: Scene, s: Settings, devices: int = 1) -> GAConfig:
    """The static GAConfig of settings `s` on `scene`, population sharded over `devices`."""
    values = {f: getattr(s, f) for f in GAConfig._fields if f in Settings._fields}
    values.update({f: rule(scene, s) for f, rule in _DERIVED.items()}, devices=devices)
    return GAConfig(**values)


def params_of(s: Settings, horizon: int | None = None) -> GAParams:
    """The traced rates; the gaussian step shrinks over `horizon` generations (the run's
    generation limit unless given)."""
    return make_params(
        s.crossover_rate,
        s.mutation_rate,
        s.mutation_sigma,
        s.generations if horizon is None else horizon,
    )


def resolve(scene: Scene, *, devices: int = 1, **overrides) -> Resolved:
    """Settings, config (checked: ConfigError) and params of `scene` with `overrides`."""
    s = of_scene(scene, **overrides)
    config = config_of(scene, s, devices)
    check_config(config)
    return Resolved(s, config, params_of(s))


class SeedError(ValueError):
    """A seed list that does not parse."""


def parse_seeds(text: str) -> list[int]:
    """'0-9' or '0,3,5' (or a mix: '0-2,7') to a list of seeds (SeedError when malformed)."""
    seeds = []
    try:
        for part in text.split(","):
            a, sep, b = part.strip().partition("-")
            seeds += list(range(int(a), int(b) + 1)) if sep else [int(a)]
    except ValueError:
        raise SeedError(f"expected e.g. 0-9 or 0,3,5, got {text!r}") from None
    if not seeds or min(seeds) < 0:
        raise SeedError(f"expected non-negative seeds, got {text!r}")
    return seeds
