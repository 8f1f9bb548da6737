"""Constraint domination (GAConfig.constraint = "deb"): a weight never buys a collision.

A feasible individual (violation <= FEASIBLE_VIOLATION) beats an infeasible one in selection,
elitism and the best-so-far; feasible ones compare by E, infeasible ones by violation. The
end-to-end test solves a generated cluttered scene with the schema's default weights (which,
under the paper's penalty, make cutting through an obstacle pay) and checks the plan with
shapely (tests/collision_oracle.py), not with jaxbump's own checker.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from collision_oracle import collides
from conftest import SMALL, small_config
from hypothesis import given, settings
from hypothesis import strategies as st

from jaxbump import load_scene, solve
from jaxbump.evolution import constraint, ga, operators
from jaxbump.tools import generate
from jaxbump.world.problem import make_problem
from jaxbump.world.scene import parse_scene

TOL = constraint.FEASIBLE_VIOLATION
DEB = ga.GAConfig(population=8, num_intermediate=2, constraint="deb")

# (no subnormals: XLA on the CPU flushes them to zero, so they tie with 0)
values = st.floats(0.0, 100.0, allow_nan=False, allow_subnormal=False, width=32)
violations = st.one_of(st.just(0.0), st.floats(0.0, 10.0, allow_subnormal=False, width=32))
# a few population sizes (each is one compilation of the ops under test), ties and all
pairs = st.sampled_from([2, 3, 17, 40]).flatmap(
    lambda n: st.lists(st.tuples(values, violations), min_size=n, max_size=n)
)


def _arrays(rows):
    e = jnp.asarray([r[0] for r in rows], jnp.float32)
    v = jnp.asarray([r[1] for r in rows], jnp.float32)
    return e, v


@settings(max_examples=60, deadline=None)
@given(pairs)
def test_order_key_ranks_feasible_by_energy_then_infeasible_by_violation(rows):
    e, v = _arrays(rows)
    order = np.argsort(np.asarray(constraint.order_key(e, v, DEB)))
    e, v = np.asarray(e), np.asarray(v)
    feasible = v[order] <= TOL
    # every feasible one before every infeasible one
    assert not np.any(np.diff(feasible.astype(int)) > 0)
    f = order[feasible]
    assert np.all(np.diff(e[f]) >= 0)
    i = order[~feasible]
    assert np.all(np.diff(v[i]) >= 0)
    # `better` agrees with the order
    a, b = order[0], order[-1]
    assert not bool(constraint.better(e[b], v[b], e[a], v[a], DEB))


@settings(max_examples=40, deadline=None)
@given(pairs, st.integers(0, 2**31 - 1))
def test_tournament_never_prefers_an_infeasible_entrant(rows, seed):
    e, v = _arrays(rows)
    fitness = constraint.fitness_of(e, v, DEB)
    key = jax.random.key(seed)
    winners = np.asarray(operators.tournament_selection(key, fitness, 16, 3))
    entrants = np.asarray(jax.random.randint(key, (16, 3), 0, len(rows)))
    v = np.asarray(v)
    for row, w in zip(entrants, winners, strict=True):
        if np.any(v[row] <= TOL):
            assert v[w] <= TOL


@pytest.mark.parametrize("rule", ["deb", "penalty"])
def test_elitism_keeps_a_feasible_parent_over_lower_energy_infeasible_ones(configs, rule):
    scene = load_scene(configs / "scene1.toml")
    problem = make_problem(scene)
    # a solve's config at conftest.SMALL (two elites; "penalty" is the default rule, so that
    # case runs the pinned test's compiled programs), one generation of its chunk
    config = small_config(scene)._replace(constraint=rule)
    assert config.elitism == 2 and config.population == 16
    state = ga.init_jit(jax.random.key(0), problem, config)
    energy = jnp.linspace(0.01, 0.02, 16).at[3].set(100.0)
    # float32, not weak-typed like jnp.full(16, 0.5): a weak-typed leaf of the state is
    # another program, not the pinned test's chunk
    violation = jnp.full(16, 0.5, jnp.float32).at[3].set(0.0)
    state = state._replace(
        energy=energy, violation=violation, fitness=constraint.fitness_of(energy, violation, config)
    )
    one, forever = state.generation + 1, jnp.int32(1000)
    new, _ = ga.run_chunk(state, problem, ga.make_params(), one, forever, config=config, length=25)
    assert int(new.generation) == 1
    kept = np.any((np.asarray(new.energy) == 100.0) & (np.asarray(new.violation) == 0.0))
    # Deb: the only feasible parent is an elite; the penalty keeps the two lowest E instead
    assert kept == (rule == "deb")


def _without_weights(text: str) -> str:
    return "\n".join(line for line in text.splitlines() if not line.startswith("weights ="))


def test_schema_default_weights_give_a_collision_free_plan():
    """Weights [0.4, 0.3, 0.3] (no [objective] weights): w1 tc outweighs w2 Flat, so under the
    paper's penalty (violation_price 0) a cut through an obstacle pays; the default solve (its
    violation price, the exact checker's choice) must not let it. A 4-joint, 4-task scene:
    Scene II's shapes, so that the solve at conftest.SMALL runs the pinned test's programs."""
    text = _without_weights(generate.cluttered_scene(204, num_joints=4, num_tasks=4))
    scene = parse_scene(text, source="generated")
    assert list(scene.weights) == [0.4, 0.3, 0.3]
    sol = solve(scene, seed=0, **SMALL)
    assert not collides(scene, sol.result.to_dict())
    assert sol.result.max_position_error < 2e-5 * scene.size
