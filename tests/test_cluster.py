"""Cluster optimization (jaxbump/search/cluster.py): the min-plus DP against brute force over every
choice, and its operator never worse than the configurations it starts from."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
from conftest import SMALL
from hypothesis import given, settings
from hypothesis import strategies as st

from jaxbump import load_scene
from jaxbump.evolution import ga
from jaxbump.evolution import settings as settings_lib
from jaxbump.model import chromosome as chrom_lib
from jaxbump.model import kinematics, objective
from jaxbump.model.chromosome import decode, random_chromosome, repair
from jaxbump.search import cluster
from jaxbump.world.problem import make_problem

dp = jax.jit(cluster.cycle_dp)
dp_all = jax.jit(cluster.cycle_dp_all)
# compiled, not op by op: eagerly, the repair's loops dispatch thousands of small programs
random_repaired = jax.jit(
    lambda k, problem, r: repair(problem, random_chromosome(k, problem, r, "keyed"), "keyed"),
    static_argnums=2,
)
leg_cost = jax.jit(cluster.leg_cost, static_argnums=4)
search_terms = jax.jit(chrom_lib.search_terms, static_argnums=2)  # one program, not one per op


def solve_dp(scene):
    """The cluster DP's sizes in a solve of `scene` at conftest.SMALL (cluster_seed candidates
    per task, the seed's Legs): the tests below on Scene II share the pinned test's compiled
    programs."""
    s = settings_lib.of_scene(scene, **SMALL)
    return s.cluster_seed, cluster.legs_of(s)


def _cycle_cost(node, edge, x):
    """What choosing candidate x[i] at every position i costs, nodes and legs, by plain sums."""
    m = len(x)
    return sum(node[i, x[i]] + edge[i, x[i], x[(i + 1) % m]] for i in range(m))


@settings(max_examples=40, deadline=None)
@given(st.integers(2, 5), st.integers(1, 4), st.integers(0, 2**31 - 1))
def test_cycle_dp_equals_brute_force(m, c, seed):
    rng = np.random.default_rng(seed)
    node = rng.uniform(0, 10, (m, c)).astype(np.float32)
    edge = rng.uniform(0, 10, (m, c, c)).astype(np.float32)
    choice, total = dp(node, edge)

    def cost(x):
        return _cycle_cost(node, edge, x)

    best = min(cost(x) for x in itertools.product(range(c), repeat=m))
    assert float(total) == np.float32(best) or abs(float(total) - best) <= 1e-4 * best
    assert abs(cost(np.asarray(choice)) - float(total)) <= 1e-4 * max(best, 1.0)


@settings(max_examples=30, deadline=None)
@given(st.integers(2, 4), st.integers(1, 4), st.integers(0, 2**31 - 1))
def test_cycle_dp_all_is_the_cheapest_cycle_through_each_start(m, c, seed):
    """Row s of cycle_dp_all: a cycle with candidate s at position 0, as cheap as the cheapest
    such cycle by brute force."""
    rng = np.random.default_rng(seed)
    node = rng.uniform(0, 10, (m, c)).astype(np.float32)
    edge = rng.uniform(0, 10, (m, c, c)).astype(np.float32)
    choices, totals = dp_all(node, edge)

    def cost(x):
        return _cycle_cost(node, edge, x)

    for s in range(c):
        best = min(cost((s, *x)) for x in itertools.product(range(c), repeat=m - 1))
        row = np.asarray(choices[s])
        assert row[0] == s
        assert abs(float(totals[s]) - best) <= 1e-4 * max(best, 1.0)
        assert abs(cost(row) - float(totals[s])) <= 1e-4 * max(best, 1.0)


def test_cycle_dp_returns_a_planted_optimum():
    """Candidate sets holding one known cheapest cycle (every other choice costs more)."""
    rng = np.random.default_rng(3)
    m, c = 6, 5
    plant = rng.integers(0, c, m)
    node = rng.uniform(1, 2, (m, c)).astype(np.float32)
    edge = rng.uniform(1, 2, (m, c, c)).astype(np.float32)
    node[np.arange(m), plant] = 0.1
    edge[np.arange(m), plant, np.roll(plant, -1)] = 0.1
    choice, total = dp(node, edge)
    np.testing.assert_array_equal(np.asarray(choice), plant)
    assert abs(float(total) - 1.2) < 1e-5


def test_leg_costs_add_up_to_the_search_terms(configs):
    """Nodes and legs as the DP charges them sum to the search's own (time, violation)."""
    scene = load_scene(configs / "scene2.toml")
    problem = make_problem(scene)
    config = ga.GAConfig(population=2, num_intermediate=scene.intermediate, motion_samples=4)
    chrom = random_repaired(jax.random.key(1), problem, 2)
    tour = chrom.tour
    task, offsets = chrom.task[tour], chrom.inter[tour]
    legs = [leg_cost(problem, task[i], task[(i + 1) % 4], offsets[i], 4) for i in range(4)]
    time = sum(float(t) for t, _ in legs)
    nodes = float(jnp.sum(objective.config_flatness(problem, task)))
    violation = nodes + sum(float(v) for _, v in legs)
    _, want_v = search_terms(problem, chrom, config)
    plan = decode(problem, chrom, "keyed")
    assert abs(time - float(objective.cycle_time(problem, plan))) < 1e-4 * time
    assert abs(violation - float(want_v)) <= 1e-5 + 1e-4 * float(want_v)


def test_improve_is_never_worse_than_its_start(configs):
    scene = load_scene(configs / "scene2.toml")
    problem = make_problem(scene)
    config = ga.GAConfig(population=2, num_intermediate=scene.intermediate)
    keys = jax.random.split(jax.random.key(7), 4)
    improve = jax.jit(cluster.improve, static_argnames=("motion_samples", "hood", "rounds"))
    price = settings_lib.of_scene(scene).dp_violation_price
    for k in keys:
        chrom = random_repaired(k, problem, 2)
        hood = cluster.Neighbourhood()
        new = improve(k, problem, chrom, 0.3, motion_samples=16, hood=hood, rounds=2, price=price)
        np.testing.assert_array_equal(np.asarray(new.tour), np.asarray(chrom.tour))

        def dp_cost(c):
            plan = decode(problem, c, "keyed")
            _, v = search_terms(problem, c, config)
            return float(objective.cycle_time(problem, plan)) + price * float(v)

        assert dp_cost(new) <= dp_cost(chrom) * (1 + 1e-5) + 1e-3


def _circle_scene(m, order):
    from jaxbump.world.scene import parse_scene

    angles = 2 * np.pi * np.asarray(order) / m
    tasks = "".join(
        f"[[task]]\npoint = [{float(4 * np.cos(a))!r}, {float(4 * np.sin(a))!r}]\n"
        for a in angles.tolist()
    )
    text = (
        'name = "circle"\n[workspace]\norigin = [-10.0, -10.0]\nsize = 20.0\n[robot]\n'
        "base = [0.0, 0.0]\nlink_lengths = [3.0, 3.0]\njoint_velocity = 0.6\n" + tasks
    )
    return parse_scene(text, source="circle")


def test_euclidean_tour_follows_points_on_a_circle():
    """Points on a circle, listed out of order: the shortest tour goes round the circle."""
    from jaxbump.search.baseline import euclidean_tour

    for m, order in ((6, [0, 3, 1, 5, 2, 4]), (12, [0, 7, 2, 9, 4, 11, 6, 1, 8, 3, 10, 5])):
        tour = euclidean_tour(_circle_scene(m, order))  # m = 12 takes the 2-opt path
        assert sorted(tour) == list(range(1, m + 1))
        steps = np.diff([order[t - 1] for t in tour + tour[:1]]) % m
        assert set(steps.tolist()) in ({1}, {m - 1})


def test_candidate_dp_puts_every_tip_on_its_point(configs):
    from jaxbump.search.baseline import candidate_dp

    scene = load_scene(configs / "scene1.toml")
    plan, check = candidate_dp(scene, [1, 3, 2], num_candidates=8, motion_samples=2)
    assert np.asarray(plan.tour).tolist() == [0, 2, 1]
    assert check.max_position_error < 2e-5 * scene.size


def test_project_onto_lands_on_the_point_near_its_start(configs):
    """A configuration already on the point stays (to float32 rounding); one off it lands on
    it, within the limits."""
    scene = load_scene(configs / "scene2.toml")
    problem = make_problem(scene)
    projection = cluster.projection_of(settings_lib.of_scene(scene))
    project = jax.jit(lambda q, t: cluster.project_onto(problem, q, t, projection))
    chrom = random_repaired(jax.random.key(3), problem, 2)
    for k in range(4):
        q = chrom.task[k]
        on, miss = project(q, problem.tasks[k])
        assert float(miss) < 1e-5
        np.testing.assert_allclose(np.asarray(on), np.asarray(q), atol=2e-3)
        far, miss = project(q + 0.4, problem.tasks[(k + 1) % 4])
        assert float(miss) < 1e-5
        assert np.all(np.asarray(far) >= np.asarray(problem.joint_lo) - 1e-6)
        assert np.all(np.asarray(far) <= np.asarray(problem.joint_hi) + 1e-6)


def test_seed_plan_costs_no_more_than_its_own_configurations_moved_directly(configs):
    """Slot 0 holds the chromosome's own configurations, detour 0 is the direct move and the
    own offsets are detours too, so the DP's cycle costs at most what the own configurations
    cost with direct legs, and with their own legs; the seed keeps the tour and every tip on
    its point."""
    scene = load_scene(configs / "scene2.toml")
    problem = make_problem(scene)
    r = scene.intermediate
    num, dp_legs = solve_dp(scene)  # test_seed_plans' seed_plan program
    samples, price = dp_legs.motion_samples, dp_legs.price
    for k in jax.random.split(jax.random.key(11), 2):
        chrom = random_repaired(k, problem, r)
        seeded, cost = cluster.seed_plan_jit(k, problem, chrom, num, dp_legs)
        np.testing.assert_array_equal(np.asarray(seeded.tour), np.asarray(chrom.tour))
        direct = chrom._replace(inter=jnp.zeros_like(chrom.inter))
        task = direct.task[direct.tour]
        legs = [
            leg_cost(problem, task[i], task[(i + 1) % 4], direct.inter[0], samples)
            for i in range(4)
        ]
        nodes = float(jnp.sum(objective.config_flatness(problem, task)))
        own = sum(float(t) + price * float(v) for t, v in legs)
        own += price * nodes
        assert float(cost) <= own * (1 + 1e-5) + 1e-3
        own_legs = [
            leg_cost(problem, task[i], task[(i + 1) % 4], chrom.inter[chrom.tour[i]], samples)
            for i in range(4)
        ]
        with_offsets = sum(float(t) + price * float(v) for t, v in own_legs)
        assert float(cost) <= (with_offsets + price * nodes) * (1 + 1e-5) + 1e-3
        plan = decode(problem, seeded, "keyed")
        tips = jax.vmap(lambda th: kinematics.tip(th, problem.link_lengths, problem.base))(
            plan.task_configs
        )
        np.testing.assert_allclose(tips, problem.tasks[plan.tour], atol=1e-5)
        # the DP's cost is the search's own (time, violation) of the seed
        config = ga.GAConfig(population=2, num_intermediate=r, motion_samples=samples)
        _, v = search_terms(problem, seeded, config)
        want = float(objective.cycle_time(problem, plan)) + price * float(v)
        assert abs(float(cost) - want) <= 1e-3 * want + 1e-3


def test_seed_plans_are_the_cheapest_cycles_through_distinct_starts(configs):
    """seed_plans: row 0 is seed_plan's plan, the costs rise, every row keeps the tour and
    its tips on their points, and no two rows share their candidate at tour position 0."""
    scene = load_scene(configs / "scene2.toml")
    problem = make_problem(scene)
    chrom = random_repaired(jax.random.key(4), problem, scene.intermediate)
    key = jax.random.key(8)
    top = settings_lib.of_scene(scene).final_dp_plans
    plans, costs = cluster.seed_plans_jit(key, problem, chrom, *solve_dp(scene), top)
    one, cost = cluster.seed_plan_jit(key, problem, chrom, *solve_dp(scene))
    costs = np.asarray(costs)
    assert costs.shape == (top,) and (np.diff(costs) >= 0).all()
    assert abs(float(cost) - costs[0]) <= 1e-6 * costs[0]
    for a, b in zip(jax.tree_util.tree_leaves(one), jax.tree_util.tree_leaves(plans), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b[0]))
    first = []
    for i in range(top):
        p = decode(problem, chrom_lib.take(plans, i), "keyed")
        np.testing.assert_array_equal(np.asarray(p.tour), np.asarray(chrom.tour))
        tips = jax.vmap(lambda th: kinematics.tip(th, problem.link_lengths, problem.base))(
            p.task_configs
        )
        np.testing.assert_allclose(tips, problem.tasks[p.tour], atol=1e-5)
        first.append(tuple(np.asarray(p.task_configs[0]).round(6)))
    assert len(set(first)) == top


@settings(max_examples=30, deadline=None)
@given(st.integers(2, 6), st.integers(0, 2**31 - 1))
def test_fold_signature_is_the_sign_of_every_joint_after_the_first(n, seed):
    """fold_signature against NumPy: bit j - 1 set where joint j, as a point on the circle,
    lies in the upper half (angle in (0, pi)), whatever turns the value carries."""
    rng = np.random.default_rng(seed)
    q = rng.uniform(-4 * np.pi, 4 * np.pi, (7, n)).astype(np.float32)
    got = np.asarray(cluster.fold_signature(jnp.asarray(q)))
    upper = np.sin(q[:, 1:].astype(np.float64)) > 0
    np.testing.assert_array_equal(got, (upper * 2 ** np.arange(n - 1)).sum(axis=1))


def test_fold_plans_are_the_cheapest_cycle_of_every_signature(configs):
    """fold_plans against brute force over every choice of 16 candidates at each of Scene II's 4
    positions, on the same legs (`_tour_legs` with the same key): per fold signature, the
    cheapest cycle whose every candidate has that signature (inf where a position has none),
    and each plan's configurations are that cycle's, tips on their points."""
    scene = load_scene(configs / "scene2.toml")
    problem = make_problem(scene)
    chrom = random_repaired(jax.random.key(4), problem, scene.intermediate)
    key = jax.random.key(3)
    plans, costs = cluster.fold_plans_jit(key, problem, chrom, *solve_dp(scene))
    legs = jax.jit(cluster._tour_legs, static_argnums=(3, 4))
    cands, node, _, edge, _ = (np.asarray(x) for x in legs(key, problem, chrom, *solve_dp(scene)))
    folds = np.asarray(cluster.fold_signature(jnp.asarray(cands)))
    m, c = node.shape
    best = {}
    for x in itertools.product(range(c), repeat=m):
        sig = {int(folds[i, x[i]]) for i in range(m)}
        if len(sig) == 1:
            s = sig.pop()
            cost = _cycle_cost(node.astype(np.float64), edge.astype(np.float64), x)
            if cost < best.get(s, (np.inf,))[0]:
                best[s] = (cost, x)
    costs = np.asarray(costs)
    assert costs.shape == (2 ** (problem.num_joints - 1),)
    assert best  # some signature has a candidate at every position
    for s in range(costs.size):
        if s not in best:
            assert np.isinf(costs[s])
            continue
        cost, x = best[s]
        np.testing.assert_allclose(costs[s], cost, rtol=1e-5)
        p = decode(problem, chrom_lib.take(plans, s), "keyed")
        np.testing.assert_array_equal(np.asarray(p.tour), np.asarray(chrom.tour))
        chosen = cands[np.arange(m), list(x)]
        np.testing.assert_allclose(np.asarray(p.task_configs), chosen, atol=1e-6)
        tips = jax.vmap(lambda th: kinematics.tip(th, problem.link_lengths, problem.base))(
            p.task_configs
        )
        np.testing.assert_allclose(tips, problem.tasks[p.tour], atol=1e-5)


def test_pruned_detours_only_lose_on_slow_colliding_legs(configs):
    """detour_edges with `keep`: a leg whose direct move is collision-free costs the same as
    with every detour tried (no detour beats it); the kept colliding legs cost the same too;
    the others are never cheaper; and with keep >= every colliding leg all of it is equal."""
    scene = load_scene(configs / "scene2.toml")
    problem = make_problem(scene)
    r, n = scene.intermediate, problem.num_joints
    k1, k2 = jax.random.split(jax.random.key(2))
    s = settings_lib.of_scene(scene)
    configs_, _ = cluster.coherent_candidates(
        k1, problem, problem.tasks, 12, cluster.projection_of(s)
    )
    offsets = 0.15 * jax.random.normal(k2, (8, r, n))
    offsets = offsets.at[0].set(0.0)
    price = jnp.float32(s.dp_violation_price)
    edges = jax.jit(cluster.detour_edges, static_argnums=(3, 5))
    full, _ = edges(problem, configs_, offsets, 4, price, None)
    direct, _ = edges(problem, configs_, offsets[:1], 4, price, None)
    direct_time, _ = edges(problem, configs_, offsets[:1], 4, jnp.float32(0.0), None)
    colliding = np.asarray(direct) > np.asarray(direct_time)  # violation > 0
    assert colliding.any() and (~colliding).any()
    pruned, which = edges(problem, configs_, offsets, 4, price, 20)
    full, pruned, direct = np.asarray(full), np.asarray(pruned), np.asarray(direct)
    np.testing.assert_allclose(pruned[~colliding], full[~colliding], rtol=1e-6)
    assert (pruned >= full * (1 - 1e-6)).all() and (pruned <= direct * (1 + 1e-6)).all()
    tried = pruned < direct * (1 - 1e-6)  # legs a detour made cheaper
    np.testing.assert_allclose(pruned[tried], full[tried], rtol=1e-6)
    assert (np.asarray(which)[tried] > 0).all() and tried.sum(axis=(1, 2)).max() <= 20
    everything, _ = edges(problem, configs_, offsets, 4, price, 144)
    np.testing.assert_allclose(np.asarray(everything), full, rtol=1e-6)


def test_screened_tours_are_every_order_up_to_seven_points_and_neighbours_above():
    """M <= 7: every order of positions 1..M-1, the tour itself first, position 0 kept; M = 9:
    the tour, its 2-opt and or-opt neighbours, each a permutation, all distinct."""
    for m in (3, 4, 7):
        tour = jnp.asarray(np.random.default_rng(m).permutation(m), jnp.int32)
        rows = np.asarray(cluster.screened_tours(tour, 720))
        assert len(rows) == len(list(itertools.permutations(range(m - 1))))
        assert (rows[0] == np.asarray(tour)).all() and (rows[:, 0] == int(tour[0])).all()
        assert len({tuple(r) for r in rows}) == len(rows)
    tour = jnp.asarray([4, 0, 7, 2, 8, 1, 3, 6, 5], jnp.int32)
    rows = np.asarray(cluster.screened_tours(tour, 720))
    assert (rows[0] == np.asarray(tour)).all() and len({tuple(r) for r in rows}) == len(rows)
    assert all(sorted(r) == list(range(9)) for r in rows.tolist())
    t = np.asarray(tour).tolist()
    swapped = t[:3] + t[3:6][::-1] + t[6:]  # a 2-opt move
    moved = [t[0], t[5], *t[1:5], *t[6:]]  # position 5 moved to position 1: or-opt
    assert swapped in rows.tolist() and moved in rows.tolist()


def test_screen_costs_every_tour_as_seed_plan_does(configs):
    """The screen's shared pair edges and min-plus product give, for every screened tour, the
    cost seed_plan's own DP finds on that tour with the same key and candidates; and
    cycle_cost is cycle_dp's total."""
    scene = load_scene(configs / "scene2.toml")
    problem = make_problem(scene)
    chrom = random_repaired(jax.random.key(5), problem, 2)
    key = jax.random.key(9)
    screen = cluster.screen_of(settings_lib.of_scene(scene))
    tours, costs = cluster.screen_tours_jit(key, problem, chrom, screen)
    assert tours.shape == (6, 4)
    plan = jax.jit(cluster.seed_plan, static_argnums=(3, 4))
    for t, c in zip(np.asarray(tours), np.asarray(costs), strict=True):
        tour = chrom._replace(tour=jnp.asarray(t))
        _, want = plan(key, problem, tour, screen.candidates, screen.legs)
        assert abs(float(c) - float(want)) <= 1e-5 * float(want)
    rng = np.random.default_rng(0)
    node, edge = rng.random((5, 6)), rng.random((5, 6, 6))
    _, total = cluster.cycle_dp(jnp.asarray(node), jnp.asarray(edge))
    assert abs(float(cluster.cycle_cost(jnp.asarray(node), jnp.asarray(edge))) - total) < 1e-6
