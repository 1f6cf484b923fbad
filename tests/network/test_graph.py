"""Tests of flexmas_env.network.graph (docs/model.md section 3)."""

from __future__ import annotations

import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flexmas_env.network.graph import SignedDigraph, agent_name, paper_graph

PAPER_EDGES = [
    (1, 2, +1),
    (1, 4, -1),
    (2, 3, +1),
    (4, 5, +1),
    (3, 6, -1),
    (5, 6, +1),
    (2, 5, -1),
]


# ------------------------------------------------------------ default graph
def test_paper_graph_gauge_and_groups():
    g = paper_graph()
    assert g.n_agents == 6
    np.testing.assert_array_equal(g.gauge, [1, 1, 1, -1, -1, -1])
    assert g.groups == ((1, 2, 3), (4, 5, 6))
    assert g.pinned_agents == (1,)
    np.testing.assert_array_equal(g.A, np.diag([1, 1, 1, -1, -1, -1]))


def test_paper_graph_d_and_hbar_spectrum():
    g = paper_graph()
    np.testing.assert_allclose(g.d, [6, 3.25, 1.5, 1.75, 0.75, 0.5], rtol=0, atol=1e-12)
    np.testing.assert_allclose(g.D, np.diag(g.d))
    eig = np.linalg.eigvalsh(g.Hbar)
    assert round(eig.min(), 2) == 1.34
    assert round(eig.max(), 2) == 13.81
    np.testing.assert_allclose(g.hbar_eigenvalues, eig)
    np.testing.assert_array_equal(g.Hbar, g.Hbar.T)


def test_paper_graph_initial_beta():
    # theta = 0, y = 0, theta_d = 0.5: alpha1(0) = alpha2(0) = -a * 0.5 (l = 1)
    g = paper_graph()
    alpha0 = -0.5 * g.gauge
    np.testing.assert_allclose(g.Hbar @ alpha0, [-3.5, -0.5, -0.5, 0.5, 0.5, 0.5], atol=1e-12)


def test_paper_graph_matrices():
    g = paper_graph()
    W = np.zeros((6, 6))
    for j, i, s in PAPER_EDGES:
        W[i - 1, j - 1] = s
    np.testing.assert_array_equal(g.W, W)
    L = np.diag(np.abs(W).sum(axis=1)) - W
    np.testing.assert_array_equal(g.L, L)
    np.testing.assert_array_equal(g.B0, np.diag([1, 0, 0, 0, 0, 0]))
    np.testing.assert_array_equal(g.H, g.B0 + L)
    np.testing.assert_array_equal(g.H_unsigned, g.A @ g.H @ g.A)
    # Hbar = H^T D + D H = A (Hu^T D + D Hu) A
    Hu = g.H_unsigned
    np.testing.assert_allclose(g.Hbar, g.A @ (Hu.T @ g.D + g.D @ Hu) @ g.A)
    # Remark 1's printed d = A H^-T 1 is not positive (docs/model.md section 3)
    d_remark = g.A @ np.linalg.solve(g.H.T, np.ones(6))
    np.testing.assert_allclose(d_remark, [0, 0.75, 0.5, -1.75, -0.75, -0.5], atol=1e-12)


def test_unsigned_interaction_matrix_is_m_matrix():
    g = paper_graph()
    Hu = g.H_unsigned
    off = Hu - np.diag(np.diag(Hu))
    assert (off <= 0).all()
    assert (np.diag(Hu) > 0).all()
    assert (np.linalg.inv(Hu) >= -1e-12).all()  # nonsingular M-matrix: inverse >= 0
    np.testing.assert_allclose(Hu.T @ g.d, np.ones(6))


def test_arrays_are_read_only():
    g = paper_graph()
    for name in ("W", "pinned", "gauge", "A", "L", "B0", "H", "H_unsigned", "d", "D", "Hbar"):
        arr = getattr(g, name)
        assert not arr.flags.writeable, name
        with pytest.raises(ValueError):
            arr[0] = 0
    with pytest.raises(AttributeError):
        g.W = np.zeros((6, 6))  # type: ignore[misc]


def test_input_is_copied():
    W = np.array([[0.0, 0.0], [1.0, 0.0]])
    b = np.array([1.0, 0.0])
    g = SignedDigraph.from_adjacency(W, b)
    W[1, 0] = -1.0
    b[1] = 1.0
    assert g.W[1, 0] == 1.0
    assert g.pinned[1] == 0.0


def test_from_adjacency_equals_from_edges():
    g = paper_graph()
    W = np.zeros((6, 6))
    for j, i, s in PAPER_EDGES:
        W[i - 1, j - 1] = s
    h = SignedDigraph.from_adjacency(W.tolist(), [1, 0, 0, 0, 0, 0])
    assert h == g
    assert hash(h) == hash(g)
    np.testing.assert_array_equal(h.Hbar, g.Hbar)
    assert SignedDigraph.from_edges(6, g.edges, g.pinned_agents) == g
    assert g != SignedDigraph.from_edges(6, PAPER_EDGES, [1, 2])


def test_edges_and_neighbours():
    g = paper_graph()
    assert sorted(g.edges) == sorted(PAPER_EDGES)
    assert g.neighbours(0) == ()
    assert g.neighbours(4) == (1, 3)  # agent 5 receives from 2 and 4
    assert g.neighbours(5) == (2, 4)  # agent 6 receives from 3 and 5
    with pytest.raises(ValueError, match="agent index"):
        g.neighbours(6)
    assert "n_agents=6" in repr(g)


def test_single_agent():
    g = SignedDigraph.from_edges(1, [], [1])
    np.testing.assert_array_equal(g.Hbar, [[2.0]])
    np.testing.assert_array_equal(g.gauge, [1.0])


def test_gauge_prefers_pinned_agent():
    # agent 1 is not pinned; agent 2 is; 2 -> 1 antagonistic
    g = SignedDigraph.from_edges(2, [(2, 1, -1)], [2])
    np.testing.assert_array_equal(g.gauge, [-1, 1])
    assert g.groups == ((2,), (1,))


# --------------------------------------------------------------- refusals
def test_unbalanced_triangle_is_refused_naming_its_agents():
    edges = [(1, 2, +1), (2, 3, +1), (3, 1, -1)]
    with pytest.raises(ValueError, match="not structurally balanced") as exc:
        SignedDigraph.from_edges(3, edges, [1])
    msg = str(exc.value)
    assert "manipulator_1 -> manipulator_2 -> manipulator_3 -> manipulator_1" in msg


def test_unbalanced_cycle_in_larger_graph_names_only_its_agents():
    # agents 4, 5, 6 form a frustrated triangle; 1..3 a balanced chain feeding it
    edges = [(1, 2, 1), (2, 3, -1), (3, 4, 1), (4, 5, 1), (5, 6, -1), (4, 6, 1)]
    with pytest.raises(ValueError, match="not structurally balanced") as exc:
        SignedDigraph.from_edges(6, edges, [1])
    named = set(re.findall(r"manipulator_(\d+)", str(exc.value)))
    assert named == {"4", "5", "6"}


def test_frustrated_two_cycle_is_refused():
    with pytest.raises(ValueError, match="manipulator_1 -> manipulator_2 -> manipulator_1"):
        SignedDigraph.from_edges(2, [(1, 2, 1), (2, 1, -1)], [1])


def test_unreachable_agent_is_refused_naming_it():
    # agent 3 sends to 2 but receives from nobody
    with pytest.raises(ValueError, match="no directed path from the leader") as exc:
        SignedDigraph.from_edges(3, [(1, 2, 1), (3, 2, 1)], [1])
    assert re.findall(r"manipulator_\d+", str(exc.value).split(":")[0]) == ["manipulator_3"]


def test_disconnected_component_is_refused():
    with pytest.raises(ValueError, match="manipulator_3, manipulator_4"):
        SignedDigraph.from_edges(4, [(1, 2, 1), (3, 4, -1), (4, 3, -1)], [1])


@pytest.mark.parametrize(
    ("W", "pinned", "match"),
    [
        ([[1, 0], [1, 0]], [1, 0], "self-loop.*manipulator_1"),
        ([[0, 0], [0, -1]], [1, 0], "self-loop.*manipulator_2"),
        ([[0, 0], [2, 0]], [1, 0], "0, \\+1 or -1"),
        ([[0, 0], [0.5, 0]], [1, 0], "0, \\+1 or -1"),
        ([[0, 0], [np.inf, 0]], [1, 0], "0, \\+1 or -1"),
        ([[0, 0], [np.nan, 0]], [1, 0], "NaN"),
        ([[0, 0], [1, 0]], [0, 0], "no agent is pinned"),
        ([[0, 0], [1, 0]], [1, 0, 0], "pinned must have shape"),
        ([[0, 0], [1, 0]], [2, 0], "pinned entries must be 0 or 1"),
        ([[0, 0], [1, 0]], [np.nan, 1], "pinned entries must be 0 or 1"),
        ([[0, 0, 0], [1, 0, 0]], [1, 0], "square"),
        ([0, 1], [1, 0], "square"),
        (np.zeros((0, 0)), [], "at least one agent"),
        ([["a", 0], [1, 0]], [1, 0], "real numbers"),
        ([[False, True], [True, False]], [1, 0], "W must be an array of real numbers"),
        ([[0, 0], [1, 0]], [True, False], "pinned must be an array of real numbers"),
    ],
)
def test_bad_adjacency_is_refused(W, pinned, match):
    with pytest.raises(ValueError, match=match):
        SignedDigraph.from_adjacency(W, pinned)


@pytest.mark.parametrize(
    ("n", "edges", "pinned", "match"),
    [
        (2, [(1, 1, 1)], [1], "self-loop.*manipulator_1"),
        (2, [(1, 2, 1), (1, 2, 1)], [1], "duplicate edge manipulator_1 -> manipulator_2"),
        (2, [(1, 2, 1), (1, 2, -1)], [1], "duplicate edge"),
        (2, [(1, 2, 2)], [1], "sign must be \\+1 or -1"),
        (2, [(1, 2, 0)], [1], "sign must be \\+1 or -1"),
        (2, [(1, 3, 1)], [1], "receiver i must be an agent number in 1..2"),
        (2, [(0, 2, 1)], [1], "sender j must be an agent number"),
        (2, [(1, 2)], [1], "triple"),
        (2, [(1, 2, 1)], [], "no agent is pinned"),
        (2, [(1, 2, 1)], [3], "pinned agent must be an agent number"),
        (2, [(1, 2, 1)], [1, 1], "listed twice"),
        (0, [], [], "at least one agent"),
        (2, [(1.5, 2, 1)], [1], "must be an integer"),
    ],
)
def test_bad_edges_are_refused(n, edges, pinned, match):
    with pytest.raises(ValueError, match=match):
        SignedDigraph.from_edges(n, edges, pinned)


def test_direct_constructor_validates():
    with pytest.raises(ValueError, match="structurally balanced"):
        SignedDigraph(
            W=np.array([[0, 1, -1], [1, 0, 0], [0, 1, 0]], dtype=float),
            pinned=np.array([1, 0, 0]),
        )


def test_agent_name():
    assert agent_name(0) == "manipulator_1"


# ------------------------------------------------------- property tests
@st.composite
def balanced_graphs(draw):
    """Random balanced signed digraph on a random directed spanning tree from the leader.

    Returns (n, gauge, tree_edges, extra_edges, pinned), 0-based, edges as (j, i).
    """
    n = draw(st.integers(1, 8))
    a = np.array(draw(st.lists(st.sampled_from([1, -1]), min_size=n, max_size=n)))
    order = draw(st.permutations(range(n)))
    pinned = {order[0]}
    tree = []
    for pos in range(1, n):
        i = order[pos]
        # parent: the leader (-1) or an agent already in the tree
        parent = draw(st.sampled_from([-1, *order[:pos]]))
        if parent < 0:
            pinned.add(i)
        else:
            tree.append((parent, i))
    extra_pins = draw(st.sets(st.integers(0, n - 1), max_size=2))
    pinned |= extra_pins
    candidates = [(j, i) for i in range(n) for j in range(n) if i != j and (j, i) not in tree]
    extra = (
        draw(st.lists(st.sampled_from(candidates), unique=True, max_size=10)) if candidates else []
    )
    return n, a, tree, extra, sorted(pinned)


def _build(n, a, edges, pinned, flip=None):
    signed = []
    for j, i in edges:
        s = int(a[i] * a[j])
        if flip == (j, i):
            s = -s
        signed.append((j + 1, i + 1, s))
    return SignedDigraph.from_edges(n, signed, [k + 1 for k in pinned])


def _components(n, edges):
    comp = list(range(n))

    def find(x):
        while comp[x] != x:
            comp[x] = comp[comp[x]]
            x = comp[x]
        return x

    for j, i in edges:
        comp[find(j)] = find(i)
    return [find(k) for k in range(n)]


@settings(max_examples=200, deadline=None)
@given(balanced_graphs())
def test_random_balanced_graphs_are_accepted(graph):
    n, a, tree, extra, pinned = graph
    g = _build(n, a, tree + extra, pinned)
    # the gauge found makes A W A nonnegative and equals the drawn one up to a sign
    # per connected component
    assert (g.A @ g.W @ g.A >= 0).all()
    np.testing.assert_array_equal(g.W, np.abs(g.W) * np.outer(g.gauge, g.gauge))
    comp = _components(n, tree + extra)
    for c in set(comp):
        members = [k for k in range(n) if comp[k] == c]
        ratio = g.gauge[members] * a[members]
        assert (ratio == ratio[0]).all()
        pinned_here = [k for k in members if k in pinned]
        assert g.gauge[min(pinned_here)] == 1.0
    # Hu is an M-matrix, d > 0, Hbar SPD
    off = g.H_unsigned - np.diag(np.diag(g.H_unsigned))
    assert (off <= 0).all()
    assert (g.d > 0).all()
    np.testing.assert_allclose(g.Hbar, g.Hbar.T)
    assert np.linalg.eigvalsh(g.Hbar).min() > 0
    assert g.hbar_eigenvalues.min() > 0


@settings(max_examples=200, deadline=None)
@given(balanced_graphs(), st.data())
def test_flipping_a_non_tree_edge_on_a_cycle_breaks_balance(graph, data):
    n, a, tree, extra, pinned = graph
    # every extra edge closes a cycle with the tree when its endpoints share a
    # component of the tree's undirected graph
    comp = _components(n, tree)
    on_cycle = [e for e in extra if comp[e[0]] == comp[e[1]]]
    if not on_cycle:
        return
    flip = data.draw(st.sampled_from(on_cycle))
    with pytest.raises(ValueError, match="not structurally balanced") as exc:
        _build(n, a, tree + extra, pinned, flip=flip)
    # the named cycle is a closed walk along existing links, without repeats
    names = re.search(r"the cycle (.*?) has an odd", str(exc.value)).group(1)
    cycle = [int(k) - 1 for k in re.findall(r"manipulator_(\d+)", names)]
    assert cycle[0] == cycle[-1]
    assert len(set(cycle[:-1])) == len(cycle) - 1 >= 2
    links = {frozenset(e) for e in tree + extra}
    pairs = list(zip(cycle[:-1], cycle[1:], strict=True))
    for u, v in pairs:
        assert frozenset((u, v)) in links
    signs = {}
    for j, i in tree + extra:
        s = a[i] * a[j] * (-1 if (j, i) == flip else 1)
        signs.setdefault(frozenset((j, i)), set()).add(s)
    if len(pairs) == 2:
        # a 2-cycle: two opposite links of opposite signs
        assert signs[frozenset(pairs[0])] == {1, -1}
    else:
        # a simple cycle of length >= 3: the product of the link signs is -1
        if all(len(signs[frozenset(p)]) == 1 for p in pairs):
            assert np.prod([next(iter(signs[frozenset(p)])) for p in pairs]) == -1
