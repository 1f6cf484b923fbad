"""The signed communication digraph, leader pinning and the interaction matrices.

Specification: ``docs/model.md`` section 3 (the paper's Section 2.1, Assumption 1 and
Remark 1).

Conventions
-----------
* ``W[i, j] = w_ij`` in {-1, 0, +1}; ``w_ij != 0`` means agent ``i`` *receives*
  from agent ``j`` (the directed edge ``j -> i``). ``+1`` is a cooperative link,
  ``-1`` an antagonistic one.
* ``pinned[i] = b_i`` in {0, 1}; ``b_i = 1`` when agent ``i`` receives the leader
  (node 0).
* Arrays are indexed 0-based (agent ``i`` is row ``i``), but every message and
  every 1-based API (:meth:`SignedDigraph.from_edges`, :attr:`SignedDigraph.edges`,
  :attr:`SignedDigraph.pinned_agents`, :attr:`SignedDigraph.groups`) numbers the
  followers ``1..N`` and names them ``manipulator_<k>``, like the environment's
  agents.

Derived matrices (all read-only ``float64`` arrays, computed once on construction)::

    L   = diag(sum_j |w_ij|) - W          signed Laplacian
    B0  = diag(b)                         pinning matrix
    H   = B0 + L                          interaction matrix
    A   = diag(a)                         gauge, w_ij = |w_ij| a_i a_j
    Hu  = A H A                           unsigned interaction matrix (an M-matrix)
    d   = Hu^{-T} 1 > 0,  D = diag(d)
    Hbar = H^T D + D H                    symmetric positive definite

``d`` is taken from the unsigned ``Hu`` (as the paper's reference [4] does), not
from Remark 1's printed ``d = A H^{-T} 1``, which is not positive for a signed
graph; see ``docs/model.md`` section 3. With this ``d``, ``D Hu`` has unit column sums,
so ``Hu^T D + D Hu`` is a symmetric matrix with non-positive off-diagonal entries
and row sums ``1 + d_i b_i > 0``: strictly diagonally dominant, hence positive
definite, and ``Hbar = A (Hu^T D + D Hu) A`` is positive definite as well.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from flexmas_env.validation import check_int, check_real_array, readonly

__all__ = ["SignedDigraph", "paper_graph", "agent_name"]


def agent_name(index: int) -> str:
    """Name of the follower with 0-based ``index``: ``manipulator_<index + 1>``."""
    return f"manipulator_{index + 1}"


def _names(indices: Iterable[int]) -> str:
    return ", ".join(agent_name(int(k)) for k in indices)


def _as_float_array(name: str, value: object) -> np.ndarray:
    """A private float64 copy of an array of real numbers (no strings, no bools:
    :func:`flexmas_env.validation.check_real_array`); NaN and infinities are the caller's."""
    return np.array(check_real_array(value, name, finite=False), dtype=np.float64, copy=True)


@dataclass(frozen=True, eq=False)
class SignedDigraph:
    """A signed digraph of ``N`` followers with leader pinning (``docs/model.md`` section 3).

    Construction validates the weights and Assumption 1 (structural balance and a
    directed spanning tree rooted at the leader) and raises :class:`ValueError`
    naming the cause; then all the interaction matrices are computed once and
    stored as read-only arrays.

    Parameters
    ----------
    W : array_like, shape (N, N)
        Signed adjacency, ``W[i, j] = w_ij`` in {-1, 0, +1}; nonzero when agent
        ``i`` receives from agent ``j``. No self-loops. Stored as a read-only
        ``float64`` copy.
    pinned : array_like, shape (N,)
        ``b_i`` in {0, 1}: 1 when agent ``i`` receives the leader. At least one
        agent must be pinned. Stored as a read-only ``float64`` copy.

    Attributes
    ----------
    n_agents : int
        Number of followers ``N``.
    gauge : ndarray, shape (N,)
        ``a_i = +-1`` with ``w_ij = |w_ij| a_i a_j``. The gauge of each connected
        component of the underlying undirected graph is unique up to a sign; the
        sign is chosen so that the component's lowest-numbered pinned agent has
        ``a = +1`` (so the leader's value ``theta_d`` is tracked with its own
        sign by that agent). Another pinned agent of the same component may then
        have ``a = -1``: it tracks ``-theta_d`` (the gauge is forced by the signs).
    A, L, B0, H, H_unsigned, D, Hbar : ndarray, shape (N, N)
        See the module docstring. ``H_unsigned = A H A``.
    d : ndarray, shape (N,)
        ``Hu^{-T} 1``, all entries > 0.
    hbar_eigenvalues : ndarray, shape (N,)
        Eigenvalues of ``Hbar`` in ascending order, all > 0.

    Notes
    -----
    Equality compares ``W`` and ``pinned`` only (everything else follows from them).
    """

    W: np.ndarray
    pinned: np.ndarray

    n_agents: int = field(init=False, repr=False)
    gauge: np.ndarray = field(init=False, repr=False)
    A: np.ndarray = field(init=False, repr=False)
    L: np.ndarray = field(init=False, repr=False)
    B0: np.ndarray = field(init=False, repr=False)
    H: np.ndarray = field(init=False, repr=False)
    H_unsigned: np.ndarray = field(init=False, repr=False)
    d: np.ndarray = field(init=False, repr=False)
    D: np.ndarray = field(init=False, repr=False)
    Hbar: np.ndarray = field(init=False, repr=False)
    hbar_eigenvalues: np.ndarray = field(init=False, repr=False)

    # ------------------------------------------------------------------ build
    def __post_init__(self) -> None:
        W = _as_float_array("W", self.W)
        if W.ndim != 2 or W.shape[0] != W.shape[1]:
            raise ValueError(f"W must be a square (N, N) matrix, got shape {W.shape}")
        n = W.shape[0]
        if n < 1:
            raise ValueError("the graph needs at least one agent (N >= 1), got N = 0")
        if np.isnan(W).any():
            rows, cols = np.nonzero(np.isnan(W))
            raise ValueError(f"W contains NaN (first at W[{rows[0]}, {cols[0]}])")
        bad = ~np.isin(W, (-1.0, 0.0, 1.0))
        if bad.any():
            i, j = (int(k) for k in np.argwhere(bad)[0])
            raise ValueError(
                f"weights must be 0, +1 or -1; w[{agent_name(i)} <- {agent_name(j)}] "
                f"= W[{i}, {j}] = {W[i, j]}"
            )
        loops = np.flatnonzero(np.diag(W))
        if loops.size:
            raise ValueError(f"self-loops are not allowed: {_names(loops)} receives from itself")

        b = _as_float_array("pinned", self.pinned)
        if b.shape != (n,):
            raise ValueError(f"pinned must have shape ({n},) (one 0/1 per agent), got {b.shape}")
        bad_b = ~np.isin(b, (0.0, 1.0))
        if bad_b.any():
            k = int(np.flatnonzero(bad_b)[0])
            raise ValueError(f"pinned entries must be 0 or 1; {agent_name(k)} has {b[k]}")
        if not b.any():
            raise ValueError(
                "no agent is pinned: at least one agent must receive the leader "
                "(Assumption 1: a directed spanning tree rooted at the leader)"
            )

        gauge = _two_colour(W, b)  # Assumption 1 (a): raises if unbalanced
        _check_reachable(W, b)  # Assumption 1 (b): raises if some agent is unreachable

        A = np.diag(gauge)
        L = np.diag(np.abs(W).sum(axis=1)) - W
        B0 = np.diag(b)
        H = B0 + L
        Hu = A @ H @ A
        off = Hu - np.diag(np.diag(Hu))
        if (off > 0).any():  # cannot happen after _two_colour; kept as a guard
            raise ValueError("A H A is not an M-matrix: the gauge is inconsistent with W")
        d = np.linalg.solve(Hu.T, np.ones(n))
        if not (d > 0).all():
            raise ValueError(f"d = Hu^-T 1 must be positive, got {d}")
        D = np.diag(d)
        Hbar = H.T @ D + D @ H
        Hbar = 0.5 * (Hbar + Hbar.T)  # exact symmetry against round-off
        eig = np.linalg.eigvalsh(Hbar)
        if not (eig > 0).all():
            raise ValueError(f"Hbar = H^T D + D H is not positive definite (eigenvalues {eig})")

        values = {
            "W": W,
            "pinned": b,
            "n_agents": n,
            "gauge": gauge,
            "A": A,
            "L": L,
            "B0": B0,
            "H": H,
            "H_unsigned": Hu,
            "d": d,
            "D": D,
            "Hbar": Hbar,
            "hbar_eigenvalues": eig,
        }
        for name, value in values.items():
            if isinstance(value, np.ndarray):
                value = readonly(value)
            object.__setattr__(self, name, value)

    @classmethod
    def from_edges(
        cls,
        n_agents: int,
        edges: Iterable[tuple[int, int, int]],
        pinned: Iterable[int] | int,
    ) -> SignedDigraph:
        """Build from a list of signed edges, agents numbered ``1..n_agents``.

        Parameters
        ----------
        n_agents : int
            Number of followers ``N >= 1``.
        edges : iterable of (j, i, sign)
            Edge ``j -> i``: agent ``i`` receives from agent ``j`` with weight
            ``sign`` (+1 cooperative, -1 antagonistic). Each ordered pair at most once.
        pinned : iterable of int, or int
            The agents (1-based) that receive the leader.

        Returns
        -------
        SignedDigraph
        """
        n = check_int(n_agents, "n_agents")
        if n < 1:
            raise ValueError(f"the graph needs at least one agent (N >= 1), got N = {n}")

        def agent(value: object, what: str) -> int:
            k = check_int(value, what)
            if not 1 <= k <= n:
                raise ValueError(f"{what} must be an agent number in 1..{n}, got {k}")
            return k - 1

        W = np.zeros((n, n))
        seen: set[tuple[int, int]] = set()
        for edge in edges:
            try:
                j_raw, i_raw, s_raw = edge
            except (TypeError, ValueError) as exc:
                raise ValueError(f"an edge must be a triple (j, i, sign), got {edge!r}") from exc
            j = agent(j_raw, f"edge {edge!r}: sender j")
            i = agent(i_raw, f"edge {edge!r}: receiver i")
            sign = check_int(s_raw, f"edge {edge!r}: sign")
            if sign not in (1, -1):
                raise ValueError(f"edge {edge!r}: sign must be +1 or -1, got {sign}")
            if i == j:
                raise ValueError(
                    f"self-loops are not allowed: {agent_name(i)} receives from itself "
                    f"(edge {edge!r})"
                )
            if (j, i) in seen:
                raise ValueError(
                    f"duplicate edge {agent_name(j)} -> {agent_name(i)} (edge {edge!r})"
                )
            seen.add((j, i))
            W[i, j] = sign

        if isinstance(pinned, Iterable):
            pinned_list = list(pinned)
        else:
            pinned_list = [pinned]
        b = np.zeros(n)
        for k_raw in pinned_list:
            k = agent(k_raw, "pinned agent")
            if b[k]:
                raise ValueError(f"{agent_name(k)} is listed twice in pinned")
            b[k] = 1.0
        return cls(W=W, pinned=b)

    @classmethod
    def from_adjacency(
        cls, W: np.ndarray | Sequence[Sequence[float]], pinned: object
    ) -> SignedDigraph:
        """Build from a signed adjacency matrix and a 0/1 pinning vector.

        Parameters
        ----------
        W : array_like, shape (N, N)
            ``W[i, j] = w_ij`` in {-1, 0, +1}; nonzero when ``i`` receives from ``j``.
        pinned : array_like, shape (N,)
            ``b_i`` in {0, 1}.

        Returns
        -------
        SignedDigraph
        """
        return cls(W=W, pinned=pinned)  # type: ignore[arg-type]

    # ---------------------------------------------------------------- queries
    def __eq__(self, other: object) -> bool:
        if not isinstance(other, SignedDigraph):
            return NotImplemented
        return bool(np.array_equal(self.W, other.W) and np.array_equal(self.pinned, other.pinned))

    def __hash__(self) -> int:
        return hash((self.W.shape, self.W.tobytes(), self.pinned.tobytes()))

    def __repr__(self) -> str:
        edges = ", ".join(f"{j}->{i}({'+' if s > 0 else '-'})" for j, i, s in self.edges)
        return (
            f"SignedDigraph(n_agents={self.n_agents}, pinned={list(self.pinned_agents)}, "
            f"edges=[{edges}])"
        )

    @property
    def edges(self) -> tuple[tuple[int, int, int], ...]:
        """Signed edges ``(j, i, sign)``, 1-based, ``i`` receives from ``j``.

        Sorted by receiver then sender; ``from_edges(N, g.edges, g.pinned_agents) == g``.
        """
        rows, cols = np.nonzero(self.W)
        return tuple(
            (int(j) + 1, int(i) + 1, int(self.W[i, j])) for i, j in zip(rows, cols, strict=True)
        )

    @property
    def pinned_agents(self) -> tuple[int, ...]:
        """The 1-based agents that receive the leader."""
        return tuple(int(k) + 1 for k in np.flatnonzero(self.pinned))

    @property
    def groups(self) -> tuple[tuple[int, ...], tuple[int, ...]]:
        """The two groups of the structural-balance bipartition, 1-based.

        ``(agents with a = +1, agents with a = -1)``; for display.
        """
        pos = tuple(int(k) + 1 for k in np.flatnonzero(self.gauge > 0))
        neg = tuple(int(k) + 1 for k in np.flatnonzero(self.gauge < 0))
        return pos, neg

    def neighbours(self, i: int) -> tuple[int, ...]:
        """In-neighbours of agent ``i``: the agents ``j`` it receives from (``w_ij != 0``).

        Parameters
        ----------
        i : int
            0-based agent index.

        Returns
        -------
        tuple of int
            0-based indices ``j``, ascending. The leader is not included (see
            :attr:`pinned`).
        """
        k = check_int(i, "agent index")
        if not 0 <= k < self.n_agents:
            raise ValueError(f"agent index must be in 0..{self.n_agents - 1}, got {k}")
        return tuple(int(j) for j in np.flatnonzero(self.W[k]))


# ---------------------------------------------------------------- Assumption 1
def _two_colour(W: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Gauge ``a`` with ``w_ij = |w_ij| a_i a_j`` by BFS on the undirected graph.

    ``+1`` links join agents of the same group, ``-1`` links opposite groups. Each
    connected component is explored from its lowest-numbered pinned agent (or its
    lowest-numbered agent if none is pinned), which gets ``a = +1``. Raises
    ``ValueError`` naming a frustrated cycle (odd number of ``-1`` links).
    """
    n = W.shape[0]
    # undirected adjacency lists: (neighbour, sign), both edge directions, parallel
    # edges (w_ij and w_ji both nonzero) kept separately so that a +/- pair is found
    adj: list[list[tuple[int, int]]] = [[] for _ in range(n)]
    for i, j in zip(*np.nonzero(W), strict=True):
        s = int(W[i, j])
        adj[int(i)].append((int(j), s))
        adj[int(j)].append((int(i), s))

    colour = np.zeros(n)
    parent = [-1] * n
    depth = [0] * n
    roots = [int(k) for k in np.flatnonzero(b)] + list(range(n))
    for root in roots:
        if colour[root]:
            continue
        colour[root] = 1.0
        queue = deque([root])
        while queue:
            u = queue.popleft()
            for v, s in adj[u]:
                want = colour[u] * s
                if not colour[v]:
                    colour[v] = want
                    parent[v] = u
                    depth[v] = depth[u] + 1
                    queue.append(v)
                elif colour[v] != want:
                    cycle = _orient(_cycle_through(u, v, parent, depth), W)
                    path = " -> ".join(agent_name(k) for k in cycle + [cycle[0]])
                    raise ValueError(
                        f"graph is not structurally balanced: the cycle {path} has an odd "
                        "number of antagonistic (-1) links (links taken in either "
                        "direction), so no gauge a_i = +-1 with w_ij = |w_ij| a_i a_j exists "
                        "(Assumption 1)"
                    )
    return colour


def _cycle_through(u: int, v: int, parent: list[int], depth: list[int]) -> list[int]:
    """The cycle closed by the non-tree link ``u - v`` through the BFS tree.

    Returns the agents in cycle order, rotated to start at the lowest index.
    """
    pu, pv = [u], [v]
    while depth[pu[-1]] > depth[pv[-1]]:
        pu.append(parent[pu[-1]])
    while depth[pv[-1]] > depth[pu[-1]]:
        pv.append(parent[pv[-1]])
    while pu[-1] != pv[-1]:
        pu.append(parent[pu[-1]])
        pv.append(parent[pv[-1]])
    # pu: u ... lca, pv: v ... lca; cycle lca -> ... -> u -> v -> ... -> (lca)
    cycle = pu[::-1] + pv[:-1]
    start = cycle.index(min(cycle))
    return cycle[start:] + cycle[:start]


def _orient(cycle: list[int], W: np.ndarray) -> list[int]:
    """Traverse ``cycle`` in the direction that follows more of the directed edges.

    ``k -> m`` follows an edge when ``m`` receives from ``k`` (``W[m, k] != 0``);
    ties keep the given direction. The first agent stays first.
    """
    nxt = cycle[1:] + cycle[:1]
    forward = sum(bool(W[m, k]) for k, m in zip(cycle, nxt, strict=True))
    backward = sum(bool(W[k, m]) for k, m in zip(cycle, nxt, strict=True))
    return cycle if forward >= backward else cycle[:1] + cycle[1:][::-1]


def _check_reachable(W: np.ndarray, b: np.ndarray) -> None:
    """Raise ``ValueError`` unless every agent is reachable from the leader.

    Directed edges: leader -> i when ``b_i = 1``; ``j -> i`` when ``w_ij != 0``.
    """
    seen = b > 0
    frontier = np.flatnonzero(seen)
    receives = W != 0
    while frontier.size:
        new = receives[:, frontier].any(axis=1) & ~seen
        seen |= new
        frontier = np.flatnonzero(new)
    if not seen.all():
        missing = np.flatnonzero(~seen)
        raise ValueError(
            f"no directed path from the leader to {_names(missing)}: the graph has no "
            "directed spanning tree rooted at the leader (Assumption 1); pin "
            f"{'it' if missing.size == 1 else 'them'} or add an edge towards "
            f"{'it' if missing.size == 1 else 'them'}"
        )


# ------------------------------------------------------------- default graph
def paper_graph() -> SignedDigraph:
    """The default 6-follower graph of ``docs/model.md`` section 3.

    The paper's Figure 3 (its graph) did not survive in the text; this graph is the
    project's decision (``docs/model.md`` section 3): structurally balanced with groups
    {1, 2, 3} (``a = +1``) and {4, 5, 6} (``a = -1``), leader pinned to agent 1 only.
    It gives ``d = [6, 3.25, 1.5, 1.75, 0.75, 0.5]`` and ``eig(Hbar)`` in
    ``[1.34, 13.81]``.
    """
    edges = [
        (1, 2, +1),  # docs/model.md section 3: 1 -> 2 (+), same group {1,2,3}
        (1, 4, -1),  # docs/model.md section 3: 1 -> 4 (-), across the groups
        (2, 3, +1),  # docs/model.md section 3: 2 -> 3 (+), same group {1,2,3}
        (4, 5, +1),  # docs/model.md section 3: 4 -> 5 (+), same group {4,5,6}
        (3, 6, -1),  # docs/model.md section 3: 3 -> 6 (-), across the groups
        (5, 6, +1),  # docs/model.md section 3: 5 -> 6 (+), same group {4,5,6}
        (2, 5, -1),  # docs/model.md section 3: 2 -> 5 (-), across the groups
    ]
    pinned = [1]  # docs/model.md section 3: 0 -> 1, the leader is received by agent 1 only
    return SignedDigraph.from_edges(6, edges, pinned)
