"""How much memory a population needs, by XLA's account of the compiled programs, checked
before any generation runs (MemoryNeeded names what it needs and what is available)."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxbump.evolution import ga
from jaxbump.evolution.settings import GAConfig, make_params
from jaxbump.world.problem import Problem


class MemoryNeeded(RuntimeError):
    """A population too large for this machine's memory; the message names what it needs."""


def memory_needed(problem: Problem, config: GAConfig, chunk: int, start_tour=None) -> int:
    """Bytes one compiled chunk of generations needs: its arguments, outputs and temporaries,
    by XLA's own account of the compiled program (nothing is allocated to find out, and the
    compiled chunk is the one `run` then calls, from the compilation cache). The chunk is
    lowered for the state the compiled init returns (its `out_info`, and on several devices its
    output shardings: the chunk `run` calls, not a second program), so that nothing is traced
    that a second solve of the same shapes would trace again."""
    inputs = ga.init_inputs(problem, config, None, start_tour)
    init, state = compiled(ga.init_program, jax.random.key(0), problem, config, *inputs)
    if config.devices > 1:  # the state `run` passes lives on the mesh: lower the chunk for that
        state = jax.tree_util.tree_map(
            lambda s, sharding: jax.ShapeDtypeStruct(s.shape, s.dtype, sharding=sharding),
            state,
            init.output_shardings,
        )
    never = jnp.int32(1)
    chunk_program, _ = compiled(
        ga.run_chunk, state, problem, make_params(), never, never, config=config, length=chunk
    )
    stats = []
    for program in (init, chunk_program):
        m = program.memory_analysis()
        if m is None:
            return 0
        stats.append(program_bytes(m))
    return max(stats)


def compiled(jitted, *args, **kwargs):
    """(compiled program, its outputs' ShapeDtypeStructs) of a `programs.jit` function for
    these arguments: the stored program a call runs when there is one, else the plain jit's."""
    program = jitted.compiled(*args, **kwargs)
    if program is not None:
        return program, program.out_info
    lowered = jitted.lower(*args, **kwargs)
    return lowered.compile(), lowered.out_info


def program_bytes(memory_analysis) -> int:
    """Bytes a compiled program needs by XLA's account (`Compiled.memory_analysis()`):
    arguments, outputs and temporaries, less what outputs share with arguments."""
    m = memory_analysis
    return (
        m.argument_size_in_bytes
        + m.output_size_in_bytes
        + m.temp_size_in_bytes
        - m.alias_size_in_bytes
    )


def available_memory() -> int | None:
    """Bytes the OS says a new allocation can get (Linux MemAvailable), or None if unknown."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


def check_memory(problem: Problem, config: GAConfig, chunk: int, start_tour=None) -> int:
    """Raise MemoryNeeded, before any generation runs, when the compiled chunk needs more than
    90% of the available memory. Returns the bytes needed."""
    need = memory_needed(problem, config, chunk, start_tour)
    refuse_if_short(
        need,
        f"population {config.population} needs about {{need}} for one compiled chunk of {chunk} "
        "generations (XLA's estimate) and {have} are available: use a smaller population",
    )
    return need


def refuse_if_short(need: int, message: str) -> None:
    """MemoryNeeded(message, its {need} and {have} filled in GiB) when `need` bytes are more
    than 90% of the available memory (nothing when that is unknown)."""
    have = available_memory()
    if have is not None and need > 0.9 * have:
        gib = 2.0**30
        raise MemoryNeeded(
            message.format(need=f"{need / gib:.1f} GiB", have=f"{have / gib:.1f} GiB")
        )
