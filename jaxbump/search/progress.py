"""The progress bar of a solve (tqdm): generations done over all runs, the best E, its cycle
time and whether the current best is collision-free by the exact checker."""

from __future__ import annotations

from jaxbump.evolution.settings import Settings
from jaxbump.model import chromosome as chrom_lib
from jaxbump.model.checker import verify
from jaxbump.world.scene import Scene


def bar(scene: Scene, s: Settings):
    """A tqdm bar over every generation of the solve's runs."""
    from tqdm.auto import tqdm

    return tqdm(
        total=s.generations * s.runs,
        desc=f"{scene.name}",
        unit="gen",
        dynamic_ncols=True,
        leave=True,
    )


def updater(bar, scene: Scene, problem, config, run: int, s: Settings):
    """A callback that moves the bar and shows best E, cycle time and the exact feasibility of
    the current best (checked only when the best changed)."""
    cache = {}
    offset = run * s.generations

    def update(state, metrics):
        done = int(state.generation)
        bar.n = offset + done
        key = float(state.best_energy)
        if key not in cache:
            plan = chrom_lib.decode(problem, state.best, config.encoding)
            cache.clear()
            cache[key] = verify(scene, plan).collision_free
        bar.set_postfix(
            run=run + 1,
            E=f"{key:.4g}",
            tc=f"{float(metrics.cycle_time[-1]):.3f}s",
            feasible="yes" if cache[key] else "no",
        )
        bar.refresh()

    return update
