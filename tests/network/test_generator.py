"""Random scenarios on signed digraphs satisfying Assumption 1, and the scenario registry."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import flexmas_env
from flexmas_env.network.generator import (
    AGENTS_PER_LEADER_LINK,
    SCENARIO_GENERATORS,
    CycledUncertainty,
    make_scenario,
    random_graph,
    random_scenario,
)
from flexmas_env.network.graph import SignedDigraph
from flexmas_env.network.scenario import NetworkScenario, paper_scenario
from flexmas_env.physics.disturbances import paper_disturbance, paper_uncertainty
from flexmas_env.reference import PaperETCController

SIZES = (6, 7, 12, 24, 48, 96)


def _reachable_from_leader(W: np.ndarray, pinned: np.ndarray) -> np.ndarray:
    """Independent of graph.py: transitive closure by repeated boolean products."""
    n = W.shape[0]
    reach = pinned > 0
    adj = (W != 0).astype(int)  # adj[i, j]: i receives from j
    for _ in range(n):
        reach = reach | (adj @ reach.astype(int) > 0)
    return reach


def _assert_assumption_1(sc: NetworkScenario, n: int) -> None:
    g = sc.graph
    assert isinstance(g, SignedDigraph) and g.n_agents == n == sc.n_agents
    W, b, a = np.asarray(g.W), np.asarray(g.pinned), np.asarray(g.gauge)
    # structural balance: A W A >= 0 with the graph's own gauge
    assert (np.diag(a) @ W @ np.diag(a) >= 0).all()
    assert set(np.unique(W)) <= {-1.0, 0.0, 1.0} and not np.diag(W).any()
    # every agent reachable from the leader
    assert _reachable_from_leader(W, b).all()
    # the consequences Remark 1 draws from Assumption 1
    assert (np.asarray(g.d) > 0).all() and (np.asarray(g.hbar_eigenvalues) > 0).all()
    # rebuilding through the public constructor runs the checks again
    assert SignedDigraph.from_edges(n, g.edges, g.pinned_agents) == g
    # agent 1 pinned (the generic gains' rule); pinned agents in the leader's group
    assert b[0] == 1 and (a[b > 0] == 1).all()
    # initial outputs inside the default beta0_limit = 0.5 of the constraint (8)
    beta0 = -(1.0 + np.asarray(g.d) * b) * a * sc.theta_d  # l = 1 for every agent
    np.testing.assert_allclose(np.asarray(g.Hbar) @ (-a * sc.theta_d), beta0, atol=1e-9)
    assert np.abs(beta0).max() <= 0.5 * min(sc.h_lo + sc.h_hi)


@pytest.mark.parametrize("n", SIZES)
def test_assumption_1_holds_for_many_seeds(n):
    for seed in range(15):
        _assert_assumption_1(random_scenario(n, seed), n)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"edge_probability": 0.0},
        {"edge_probability": 0.3, "leader_links": 12},
        {"antagonistic_fraction": 0.0},
        {"antagonistic_fraction": 1.0},
        {"antagonistic_fraction": 0.2, "leader_links": 5},
    ],
)
def test_assumption_1_holds_for_other_arguments(kwargs):
    for seed in range(5):
        _assert_assumption_1(random_scenario(24, seed, **kwargs), 24)


def test_tiny_networks():
    for n in (1, 2, 3):
        sc = random_scenario(n, 0)
        _assert_assumption_1(sc, n)
    one = random_scenario(1, 0).graph
    assert one.edges == () and one.pinned_agents == (1,)


@pytest.mark.parametrize("n", (12, 48, 96))
def test_both_signs_occur_for_larger_n(n):
    for seed in range(5):
        g = random_scenario(n, seed).graph
        signs = {s for _, _, s in g.edges}
        assert signs == {1, -1}
        pos, neg = g.groups
        assert len(neg) == n // 2 and len(pos) == n - n // 2  # default fraction 0.5


def test_antagonistic_fraction_sets_the_group_size():
    g = random_scenario(20, 1, antagonistic_fraction=0.25).graph
    assert len(g.groups[1]) == 5
    assert len(random_scenario(5, 1, antagonistic_fraction=0.5).graph.groups[1]) == 3  # 2.5 up
    g0 = random_scenario(20, 1, antagonistic_fraction=0.0).graph
    assert g0.groups[1] == () and all(s == 1 for _, _, s in g0.edges)
    # all but the pinned agents antagonistic
    g1 = random_scenario(20, 1, antagonistic_fraction=1.0, leader_links=3).graph
    assert g1.groups[0] == g1.pinned_agents and len(g1.groups[1]) == 17


def test_leader_links_and_edge_probability():
    n = 30
    g = random_scenario(n, 2).graph
    assert len(g.pinned_agents) == max(1, n // AGENTS_PER_LEADER_LINK) == 5
    g = random_scenario(n, 2, leader_links=7).graph
    assert len(g.pinned_agents) == 7 and g.pinned_agents[0] == 1
    tree = random_scenario(n, 2, edge_probability=0.0, leader_links=4).graph
    assert len(tree.edges) == n - 4  # the spanning forest only, one in-link per non-pinned
    full = random_scenario(8, 2, edge_probability=1.0, leader_links=8).graph
    assert len(full.edges) == 8 * 7
    # sparse by default: mean in-degree below 2 at every size
    for n in (12, 96):
        assert len(random_scenario(n, 0).graph.edges) / n < 2.0


def test_same_seed_gives_an_equal_scenario():
    assert random_scenario(24, 5) == random_scenario(24, 5)
    kw = {"edge_probability": 0.2, "antagonistic_fraction": 0.3, "leader_links": 4}
    assert random_scenario(24, 5, **kw) == random_scenario(24, 5, **kw)
    assert random_scenario(24, 5).name == "random(n_agents=24, seed=5)"


def test_different_seeds_give_different_graphs():
    graphs = [random_scenario(24, s).graph for s in range(20)]
    assert len(set(graphs)) == len(graphs)


def test_does_not_touch_the_global_random_state():
    # the legacy global generator is what a careless implementation would consume
    np.random.seed(123)  # noqa: NPY002
    before = np.random.get_state()[1].copy()  # noqa: NPY002
    random_scenario(12, 0)
    np.testing.assert_array_equal(np.random.get_state()[1], before)  # noqa: NPY002


def test_random_graph_advances_its_generator():
    rng = np.random.default_rng(0)
    kw = {"edge_probability": 0.1, "antagonistic_fraction": 0.5, "leader_links": 2}
    first, second = random_graph(12, rng, **kw), random_graph(12, rng, **kw)
    assert first != second
    assert random_graph(12, np.random.default_rng(0), **kw) == first


def test_reuses_the_paper_parameters():
    base = paper_scenario()
    n = 14
    sc = random_scenario(n, 4)
    assert sc.agent_names == tuple(f"manipulator_{i}" for i in range(1, n + 1))
    for i in range(n):
        assert sc.manipulators[i] == dataclasses.replace(
            base.manipulators[i % 6], name=f"manipulator_{i + 1}"
        )
        assert sc.actuators[i] == dataclasses.replace(
            base.actuators[i % 6], name=f"manipulator_{i + 1}"
        )
    assert (sc.theta_d, sc.h_lo, sc.h_hi) == (base.theta_d, base.h_lo, base.h_hi)
    assert sc.disturbance == paper_disturbance(n)
    assert sc.uncertainty == paper_uncertainty(n)


def test_cycled_disturbance_and_uncertainty():
    n = 15  # not a multiple of 6: the last block is padded
    sc = random_scenario(n, 0, disturbance_indices="cycle")
    assert sc.graph == random_scenario(n, 0).graph  # the option does not change the draw
    idx = np.arange(n) % 6
    d6, f6 = paper_disturbance(6), paper_uncertainty(6)
    for t in (0.0, 0.7, 3.1):
        np.testing.assert_allclose(sc.disturbance(t), d6(t)[idx])
    assert isinstance(sc.uncertainty, CycledUncertainty) and sc.uncertainty.period == 6
    np.testing.assert_array_equal(sc.uncertainty.linear_gain, f6.linear_gain[idx])
    sig = np.random.default_rng(1).normal(size=(3, n, f6.linear_gain.shape[-1]))
    got = sc.uncertainty.nonlinear(sig, 0.3)
    assert got.shape == (3, n, 2) and sc.uncertainty.nonlinear(sig[0], 0.3).shape == (n, 2)
    for i in range(n):
        one = np.zeros((3, 6, sig.shape[-1]))
        one[:, i % 6] = sig[:, i]
        np.testing.assert_allclose(got[:, i], f6.nonlinear(one, 0.3)[:, i % 6])
    assert sc == random_scenario(n, 0, disturbance_indices="cycle")
    # bounded for any N: the offsets stay the paper's 0.1 .. 0.6
    big = random_scenario(96, 0, disturbance_indices="cycle")
    assert np.abs(big.disturbance.offset).max() == pytest.approx(0.6)
    assert np.abs(random_scenario(96, 0).disturbance.offset).max() == pytest.approx(9.6)


@pytest.mark.parametrize(("n", "indices"), [(12, "continue"), (48, "continue"), (48, "cycle")])
def test_env_resets_and_steps(n, indices):
    sc = random_scenario(n, seed=3, disturbance_indices=indices)
    env = flexmas_env.parallel_env(scenario=sc, horizon=0.01)
    obs, infos = env.reset(seed=0)
    assert env.possible_agents == list(sc.agent_names) and len(obs) == n
    # the env's beta(0) is the generator's: -a (1 + d b) theta_d
    g = sc.graph
    expect = -(1.0 + np.asarray(g.d) * np.asarray(g.pinned)) * np.asarray(g.gauge) * 0.5
    beta = np.array([infos[a]["beta"] for a in env.possible_agents])
    np.testing.assert_allclose(beta, np.stack([expect, expect], axis=1), rtol=1e-5, atol=1e-6)
    assert not any(any(infos[a]["violation"]) for a in env.possible_agents)
    steps = 0
    while env.agents:
        actions = {a: np.zeros(env.action_space(a).shape, np.float32) for a in env.agents}
        obs, rewards, terms, truncs, infos = env.step(actions)
        steps += 1
        assert all(np.isfinite(o).all() for o in obs.values())
        assert all(np.isfinite(r) for r in rewards.values())
    assert steps == 10 and all(truncs.values()) and not any(terms.values())


def test_reference_controller_runs_on_a_generated_scenario():
    env = flexmas_env.parallel_env(scenario=random_scenario(12, seed=3), horizon=0.02)
    ctl = PaperETCController(env)
    obs, _ = env.reset(seed=0)
    ctl.reset(0)
    steps = 0
    while env.agents:
        actions = ctl(obs)
        assert set(actions) == set(env.possible_agents)
        for a, act in actions.items():
            assert np.isfinite(act).all() and env.action_space(a).contains(act)
        obs, rewards, terms, truncs, infos = env.step(actions)
        steps += 1
    assert steps == 20 and not any(terms.values())
    assert np.isfinite(ctl.continuous_command).all()


@pytest.mark.parametrize(
    ("args", "kwargs", "field"),
    [
        ((0, 0), {}, "n_agents"),
        ((-3, 0), {}, "n_agents"),
        ((2.5, 0), {}, "n_agents"),
        ((True, 0), {}, "n_agents"),
        (("6", 0), {}, "n_agents"),
        ((6, -1), {}, "seed"),
        ((6, None), {}, "seed"),
        ((6, 0.5), {}, "seed"),
        ((6, 0), {"edge_probability": -0.1}, "edge_probability"),
        ((6, 0), {"edge_probability": 1.5}, "edge_probability"),
        ((6, 0), {"edge_probability": float("nan")}, "edge_probability"),
        ((6, 0), {"edge_probability": "x"}, "edge_probability"),
        ((6, 0), {"edge_probability": "0.3"}, "edge_probability"),  # no lenient conversion
        ((6, 0), {"antagonistic_fraction": "0.5"}, "antagonistic_fraction"),
        ((6, 0), {"beta0_limit": True}, "beta0_limit"),
        ((6.0, 0), {}, "n_agents"),
        ((6, 3.0), {}, "seed"),
        ((6, "3"), {}, "seed"),
        ((6, 0), {"leader_links": 2.0}, "leader_links"),
        ((6, 0), {"max_attempts": "10"}, "max_attempts"),
        ((6, 0), {"antagonistic_fraction": 2.0}, "antagonistic_fraction"),
        ((6, 0), {"antagonistic_fraction": -0.5}, "antagonistic_fraction"),
        ((6, 0), {"leader_links": 0}, "leader_links"),
        ((6, 0), {"leader_links": 7}, "leader_links"),
        ((6, 0), {"leader_links": 1.5}, "leader_links"),
        ((6, 0), {"beta0_limit": 0.0}, "beta0_limit"),
        ((6, 0), {"beta0_limit": 1.2}, "beta0_limit"),
        ((6, 0), {"max_attempts": 0}, "max_attempts"),
        ((6, 0), {"name": 3}, "name"),
        ((6, 0), {"disturbance_indices": "wrap"}, "disturbance_indices"),
    ],
)
def test_bad_arguments_are_refused_by_name(args, kwargs, field):
    with pytest.raises(ValueError, match=f"'{field}'"):
        random_scenario(*args, **kwargs)


def test_range_is_named_in_the_message():
    with pytest.raises(ValueError, match=r"must be a finite number in \[0, 1\], got 1.5"):
        random_scenario(6, 0, edge_probability=1.5)
    with pytest.raises(ValueError, match=r"must be an integer >= 1"):
        random_scenario(0, 0)
    with pytest.raises(ValueError, match=r"1\.\.n_agents = 1\.\.6"):
        random_scenario(6, 0, leader_links=7)


def test_infeasible_initial_constraint_is_refused():
    # sum_i b_i d_i = N: one leader link for 60 agents gives beta_1(0) = -(1 + 60) / 2
    with pytest.raises(ValueError, match="leader_links"):
        random_scenario(60, 0, leader_links=1, max_attempts=3)
    # the same network with a loose limit is accepted when it fits the bound
    sc = random_scenario(40, 0, leader_links=1, beta0_limit=1.0)
    assert abs(sc.graph.d[0] - 40) < 1e-9


def test_make_scenario():
    assert SCENARIO_GENERATORS["random"] is random_scenario
    assert make_scenario() == paper_scenario()
    assert make_scenario("paper") == paper_scenario()
    kw = {"n_agents": 18, "seed": 7, "leader_links": 2}
    assert make_scenario("random", **kw) == random_scenario(18, 7, leader_links=2)


@pytest.mark.parametrize(
    ("name", "kwargs", "match"),
    [
        ("grid", {}, "unknown scenario name 'grid'.*known: \\['paper', 'random'\\]"),
        (None, {}, "unknown scenario name None"),
        ("paper", {"n_agents": 6}, "takes no argument.*'n_agents'.*allowed: none"),
        ("random", {"n_agents": 6, "seed": 0, "edges": 3}, "'edges'.*allowed: \\['n_agents'"),
        ("random", {"n_agents": 6}, "needs the argument.*'seed'"),
        ("random", {"n_agents": 0, "seed": 0}, "'n_agents' must be an integer >= 1"),
    ],
)
def test_make_scenario_refuses_clearly(name, kwargs, match):
    with pytest.raises(ValueError, match=match):
        make_scenario(name, **kwargs)


# Fingerprints of draws recorded with the generator as it was before the fast rejection
# test (commit df90f4b): sha256 of W, pinned (float64 bytes) and the name, first 16 hex
# digits, and the number of draws it took. The fast path must give the same scenarios.
_RECORDED = [
    (1, 0, {}, "807eee0deb46850b"),
    (2, 5, {}, "304ebc54adf6bb76"),
    (6, 0, {}, "86dddd6d63bc1c61"),
    (7, 11, {}, "6b56362d8a423c9e"),
    (12, 3, {}, "145838dbc20f3517"),
    (24, 0, {}, "f7a6ca4df6b08fc8"),
    (48, 1, {}, "cb79ff765084f551"),
    (96, 2, {}, "22d304cd34bbbd4b"),
    (150, 4, {}, "5c08ec8dee408fea"),
    (300, 0, {}, "01b0feee07798b34"),
    (500, 1, {}, "67b0376a0f5576c5"),  # 2 draws
    (20, 7, {"edge_probability": 0.3}, "cacb845ef47d490d"),
    (30, 2, {"antagonistic_fraction": 0.0}, "bcf0f8d6f213002c"),
    (30, 2, {"antagonistic_fraction": 1.0}, "2c40267387adfaa6"),
    (40, 9, {"leader_links": 1, "beta0_limit": 1.0, "max_attempts": 300}, "4d85decac1f839f4"),
    (60, 3, {"leader_links": 2, "max_attempts": 500, "beta0_limit": 1.0}, "d78d2a991e80cd63"),
    (25, 6, {"beta0_limit": 0.2, "max_attempts": 1000}, "68b4536dadd68a18"),
    (18, 8, {"disturbance_indices": "cycle"}, "1cb1960f5c466e01"),
    (10, 1, {"edge_probability": 1.0}, "499cb8ca75e3d0c3"),
    (10, 1, {"edge_probability": 0.0, "leader_links": 10}, "851d613395432f5c"),
    (12, 1, {"beta0_limit": 0.16}, "1448db12c530a3ae"),  # 18 draws
    (30, 1, {"beta0_limit": 0.2}, "e223f99cad0e121f"),  # 21 draws
    (60, 1, {"beta0_limit": 0.25}, "d5c4d3488826b3bc"),  # 41 draws
    (60, 2, {"beta0_limit": 0.25, "edge_probability": 0.05}, "a5dd4868828d9a71"),  # 12 draws
    (600, 0, {}, "58e32c6e99324272"),  # 31 draws
    (700, 1, {}, "af9c0d5f925339e5"),  # 64 draws
]


def _fingerprint(sc: NetworkScenario) -> str:
    import hashlib

    h = hashlib.sha256()
    h.update(np.asarray(sc.graph.W, dtype=np.float64).tobytes())
    h.update(np.asarray(sc.graph.pinned, dtype=np.float64).tobytes())
    h.update(sc.name.encode())
    return h.hexdigest()[:16]


@pytest.mark.parametrize(("n", "seed", "kwargs", "expected"), _RECORDED)
def test_draws_equal_the_recorded_ones(n, seed, kwargs, expected):
    assert _fingerprint(random_scenario(n, seed, **kwargs)) == expected


def test_the_recorded_failure_is_unchanged():
    msg = (
        "random_scenario: no draw of 50 (field 'max_attempts') keeps the initial outputs "
        "within beta0_limit = 0.16 of the output constraint (best max |beta(0)| / h = 0.178) "
        "for n_agents = 30, leader_links = 5; raise 'leader_links' (sum_i b_i d_i = N, so each "
        "leader link carries about N / leader_links = 6 agents), 'beta0_limit' or 'max_attempts'"
    )
    with pytest.raises(ValueError) as info:
        random_scenario(30, 0, beta0_limit=0.16, max_attempts=50)
    assert str(info.value) == msg


def _count_graphs(monkeypatch) -> list[int]:
    import flexmas_env.network.generator as gen

    built = [0]
    real = SignedDigraph

    def counting(*args, **kwargs):
        built[0] += 1
        return real(*args, **kwargs)

    monkeypatch.setattr(gen, "SignedDigraph", counting)
    return built


def test_rejected_draws_build_no_dense_graph(monkeypatch):
    # 41 draws (recorded above): the rejection test is sparse, only the kept draw is
    # built as a SignedDigraph (dense O(N^3) checks); it was built for every draw
    built = _count_graphs(monkeypatch)
    sc = random_scenario(60, 1, beta0_limit=0.25)
    assert _fingerprint(sc) == "d5c4d3488826b3bc" and built[0] == 1
    built[0] = 0
    with pytest.raises(ValueError, match="no draw of 50"):
        random_scenario(30, 0, beta0_limit=0.16, max_attempts=50)
    assert built[0] == 0


def test_large_networks_are_drawn_quickly():
    import time

    # n = 1600 took 103 s (100 dense draws of O(N^3)); the draws are now O(N^2) coin flips
    t0 = time.perf_counter()
    with pytest.raises(ValueError, match="no draw of 20"):
        random_scenario(3000, 0, max_attempts=20)
    assert time.perf_counter() - t0 < 30.0


@pytest.mark.parametrize("case", [_RECORDED[k] for k in (4, 16, 20, 22)])
def test_the_dense_decision_near_the_limit_gives_the_same_draws(monkeypatch, case):
    import flexmas_env.network.generator as gen

    monkeypatch.setattr(gen, "_RATIO_TIE", math.inf)  # every draw decided the dense way
    n, seed, kwargs, expected = case
    assert _fingerprint(random_scenario(n, seed, **kwargs)) == expected


def test_the_sparse_ratio_equals_the_dense_one():
    import flexmas_env.network.generator as gen

    rng = np.random.default_rng(4)
    base = paper_scenario()
    h = np.minimum(np.asarray(base.h_lo), np.asarray(base.h_hi))
    for n in (1, 2, 7, 40):
        draw = gen._draw(n, rng, min(1.0, 2.0 / max(n - 1, 1)), 0.5, max(1, n // 6))
        lengths = rng.uniform(0.5, 1.5, n)
        dense = np.max(np.abs(gen._initial_beta(gen._graph(draw), lengths, 0.5)) / h)
        sparse = gen._initial_ratio_sparse(draw, lengths, 0.5, h)
        assert sparse == pytest.approx(dense, rel=1e-12)


def test_a_scenario_beyond_the_memory_is_refused_before_drawing():
    """``random_scenario(10**9, 0)`` used to hold 1.4 GB and run on past 60 s: the graph's
    dense matrices are estimated first and the call refused in one line."""
    import time

    t0 = time.perf_counter()
    with pytest.raises(ValueError, match=r"^random_scenario: n_agents = 1000000000 would need"):
        random_scenario(10**9, 0)
    assert time.perf_counter() - t0 < 5


def test_the_graph_memory_estimate_covers_a_drawn_scenario():
    """:data:`GRAPH_BYTES_PER_PAIR` x N**2 is at least what drawing a scenario holds at its
    peak (tracemalloc), and within 2x of it, at N = 300."""
    import tracemalloc

    from flexmas_env.network.generator import GRAPH_BYTES_PER_PAIR

    random_scenario(12, 0)  # imports and caches first
    tracemalloc.start()
    random_scenario(300, 0, disturbance_indices="cycle")
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    est = GRAPH_BYTES_PER_PAIR * 300**2
    assert peak <= est <= 2 * peak, (peak, est)
