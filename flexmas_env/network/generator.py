"""Random N-agent scenarios on signed digraphs that satisfy Assumption 1, and a name registry.

:func:`random_scenario` draws, from a seed, a structurally balanced signed
digraph with a directed spanning tree rooted at the leader (Assumption 1,
``docs/model.md`` section 3) and puts the paper's manipulators, actuators,
disturbances, uncertainties, output bounds and leader angle on it (all taken
from :func:`flexmas_env.network.scenario.paper_scenario` and the paper's
constructors; no number is copied here). :func:`make_scenario` builds a
scenario by name from plain data (``"paper"``, the default, or ``"random"``).

Construction of the graph (everything drawn from ``np.random.default_rng(seed)``)
-------------------------------------------------------------------------------
1. *Gauge.* Agent 1 is in the leader's group (``a_1 = +1``); exactly
   ``antagonistic_fraction * N`` (rounded half up) other agents (at most
   ``N - leader_links``) drawn at random form the antagonistic group
   (``a_i = -1``, they track ``-theta_d``); the rest have ``a_i = +1``.
2. *Leader links.* Agent 1 and ``leader_links - 1`` further agents drawn from
   the leader's group receive the leader (``b_i = 1``). Pinned agents are all
   in the leader's group, so the leader's value reaches each of them with its
   own sign and the gauge is unique (each connected component contains a
   pinned agent with ``a = +1``).
3. *Spanning forest.* The other agents, in a random order, each receive from
   one agent drawn uniformly among the pinned agents and the agents placed
   before (a random recursive forest rooted at the pinned agents): every agent
   is reachable from the leader.
4. *Extra links.* Every other ordered pair ``j -> i`` (``i != j``) is a link
   with probability ``edge_probability``, independently.
5. *Signs.* Every link gets ``w_ij = a_i a_j``: cooperative inside a group,
   antagonistic across. Each cycle then has an even number of antagonistic
   links, i.e. the graph is structurally balanced by construction.
6. *Checks.* The graph is built through :class:`~flexmas_env.network.graph.SignedDigraph`,
   whose own Assumption 1 checks (no frustrated cycle, leader reachability,
   ``d > 0``, ``Hbar`` positive definite) run on it, and its gauge is compared
   with the drawn one.
7. *Initial constraint.* The boundary controller's barrier Lyapunov function
   needs the initial outputs inside the output constraint (8). From the zero
   initial state (the env's default: ``theta = 0``, no deflection)
   ``alpha_2(0) = -a theta_d``, ``alpha_1(0) = -l a theta_d`` and
   ``beta_m(0) = Hbar alpha_m(0)``, which for ``l = 1`` is
   ``beta_i(0) = -a_i (1 + d_i b_i) theta_d``. Since ``sum_i b_i d_i = N``, a
   pinned agent that feeds many agents gets a large ``d_i``; a draw with some
   ``|beta_m,i(0)| > beta0_limit * h_m`` is rejected and the graph is drawn
   again (same generator, so still a pure function of the seed), up to
   ``max_attempts`` times.

Cost
----
A draw is ``N * N`` uniform coin flips for step 4 (kept, so that a seed gives the
same scenario as it always did) and ``O(links)`` work; the rejection test of step 7
uses sparse ``H`` and a sparse LU for ``d``, so a rejected draw builds no dense
matrix. Only the kept draw goes through :class:`~flexmas_env.network.graph.SignedDigraph`,
whose dense checks cost ``O(N^3)`` time and about ``80 N^2`` bytes once: on one core,
``N = 2000`` about 5 s, ``N = 5000`` about 90 s and 2.2 GB; 100 rejected draws at
``N = 5000`` about 20 s. (Before, every draw was dense: ``N = 1600`` took 100 s.)

Disturbances for large N
------------------------
The paper's formulas continue in the agent number ``i``: ``d_m,i`` has the
offset ``0.1 i`` [N, N m] plus two unit sinusoids and ``f2_i`` the amplitude
``0.1 i``, against actuators saturating at ``|u| = 10``. For ``i > 80`` the
disturbance alone can exceed what the actuator can apply. With the reference
controller over 20 s we saw: ``N = 96`` broke the output constraint on 3 of 4
seeds; ``N = 72`` ran through but left ``max |alpha_2|`` at 0.01 - 0.44 rad;
``N = 12`` and ``48`` converged (``max |alpha_2| <= 0.006``); with ``"cycle"``
``N = 96`` converged on all 4 seeds (0.001). ``disturbance_indices="cycle"``
gives agent ``i`` the disturbance and uncertainty of the paper's agent
``((i - 1) mod 6) + 1``, like its manipulator parameters, which stays within
the paper's range for every ``N``. The default ``"continue"`` keeps ``paper_disturbance(N)`` and
``paper_uncertainty(N)``.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
from collections.abc import Callable, Mapping
from types import MappingProxyType
from typing import Any

import numpy as np

from flexmas_env.network.graph import SignedDigraph, agent_name
from flexmas_env.network.scenario import NetworkScenario, paper_scenario
from flexmas_env.physics.disturbances import (
    SinusoidalDisturbance,
    Uncertainty,
    paper_disturbance,
    paper_uncertainty,
)
from flexmas_env.physics.parameters import ActuatorParams, ManipulatorParams
from flexmas_env.validation import check_choice, check_int, check_real, check_size, field_of

__all__ = [
    "random_scenario",
    "random_graph",
    "CycledUncertainty",
    "cycled_disturbance",
    "DISTURBANCE_INDICES",
    "make_scenario",
    "SCENARIO_GENERATORS",
    "AGENTS_PER_LEADER_LINK",
    "EXTRA_LINKS_PER_AGENT",
]

_WHO = "random_scenario"

#: Default number of followers per leader link: ``leader_links = max(1, N // 6)``.
#: The paper's network pins 1 agent of 6 (``docs/model.md`` section 3).
AGENTS_PER_LEADER_LINK = 6

#: Default expected number of extra in-links per agent beyond the spanning forest:
#: ``edge_probability = min(1, 0.5 / (N - 1))``. The paper's graph has 2 links
#: beyond its spanning tree for 6 agents (1/3 per agent); 0.5 keeps the mean
#: in-degree near the paper's 7/6 for every N (sparse, so that the per-agent
#: coupling does not grow with N).
EXTRA_LINKS_PER_AGENT = 0.5


#: Relative band around ``beta0_limit`` in which the sparse rejection test defers to the
#: dense one on the :class:`SignedDigraph` (the two agree to round-off, about 1e-13).
_RATIO_TIE = 1e-9

#: Values of ``random_scenario(disturbance_indices=...)``: see the module docstring.
DISTURBANCE_INDICES = ("continue", "cycle")


# -------------------------------------------------------- cycled disturbances
def _cycle(n_agents: int, period: int) -> np.ndarray:
    return np.arange(n_agents) % period


def cycled_disturbance(n_agents: int, base: SinusoidalDisturbance) -> SinusoidalDisturbance:
    """Agent ``i`` (0-based) gets ``base``'s agent ``i mod base_N``, shapes ``(n_agents, 2, K)``."""
    idx = _cycle(n_agents, base.offset.shape[0])
    phase = base.phase[..., idx, :, :]
    return SinusoidalDisturbance(base.offset[idx], base.amplitude[idx], base.omega[idx], phase)


@dataclasses.dataclass(frozen=True, eq=False)
class CycledUncertainty:
    """An agent-wise uncertainty of ``P`` agents repeated over ``n_agents`` agents.

    Agent ``i`` (0-based) gets ``base``'s agent ``i mod P``. ``base`` must act
    on each agent's own signals only (as :class:`~flexmas_env.physics.disturbances.PaperUncertainty`
    does): its ``nonlinear`` is evaluated on the signals regrouped in blocks of
    ``P`` agents.

    Parameters
    ----------
    base : Uncertainty
        The uncertainty of ``P`` agents, ``linear_gain`` of shape ``(P, 2, n_signals)``.
    n_agents : int
        ``N >= 1``.
    """

    base: Uncertainty
    n_agents: int
    _gain: np.ndarray = dataclasses.field(init=False, repr=False)

    def __post_init__(self) -> None:
        gain = np.asarray(self.base.linear_gain, dtype=float)
        if gain.ndim != 3 or gain.shape[0] < 1 or gain.shape[1] != 2:
            raise ValueError(
                f"CycledUncertainty: field 'base' needs a linear_gain of shape (P, 2, n_signals), "
                f"got {gain.shape}"
            )
        check_int(self.n_agents, field_of("CycledUncertainty", "n_agents"), low=1)
        tiled = gain[_cycle(self.n_agents, gain.shape[0])]
        tiled.flags.writeable = False
        object.__setattr__(self, "_gain", tiled)

    @property
    def period(self) -> int:
        """``P``, the number of agents of ``base``."""
        return int(np.shape(self.base.linear_gain)[0])

    @property
    def linear_gain(self) -> np.ndarray:
        """Shape ``(N, 2, n_signals)``."""
        return self._gain

    def nonlinear(self, signals: np.ndarray, t: float) -> np.ndarray:
        """``(..., N, n_signals) -> (..., N, 2)``."""
        n, p = self.n_agents, self.period
        blocks = -(-n // p)
        sig = np.asarray(signals, dtype=float)
        lead = sig.shape[:-2]
        if blocks * p != n:
            pad = np.zeros(lead + (blocks * p - n, sig.shape[-1]))
            sig = np.concatenate([sig, pad], axis=-2)
        out = self.base.nonlinear(sig.reshape(lead + (blocks, p, sig.shape[-1])), t)
        return np.asarray(out).reshape(lead + (blocks * p, 2))[..., :n, :]

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, CycledUncertainty):
            return NotImplemented
        return self.n_agents == other.n_agents and self.base == other.base


# ------------------------------------------------------------------ validation
def _check_fraction(field: str, value: object, *, open_low: bool = False) -> float:
    """A finite real number in ``[0, 1]`` (``(0, 1]`` with ``open_low``)."""
    return check_real(value, field_of(_WHO, field), low=0.0, high=1.0, low_open=open_low)


def _check_integer(field: str, value: object, minimum: int) -> int:
    """An integer ``>= minimum`` (not a bool, a float such as 12.0 or a string)."""
    return check_int(value, field_of(_WHO, field), low=minimum)


# ------------------------------------------------------------------- the graph
#: Rows of the extra-link coin flips drawn at once (bounds the draw's memory to about
#: ``_ROW_CHUNK * N`` doubles; the stream is the same as one ``(N, N)`` draw).
_ROW_CHUNK_DOUBLES = 1 << 21


@dataclasses.dataclass(frozen=True)
class _Draw:
    """Steps 1-5 of one draw as sparse data: links ``j -> i`` as ``(rows i, cols j)``."""

    n: int
    rows: np.ndarray
    cols: np.ndarray
    pinned: np.ndarray
    gauge: np.ndarray

    def W(self) -> np.ndarray:
        W = np.zeros((self.n, self.n))
        W[self.rows, self.cols] = self.gauge[self.rows] * self.gauge[self.cols]
        return W


def _draw(n: int, rng: np.random.Generator, p: float, q: float, k: int) -> _Draw:
    """Steps 1-5 of the module docstring: the draws of :func:`random_graph`, in its order.

    The extra-link coin flips are ``N * N`` uniform doubles (``rng.random((N, N))``,
    drawn in row blocks: the same stream), so the cost is ``O(N^2)`` cheap draws plus
    ``O(links)``; nothing here is a dense ``N x N`` matrix product or solve.
    """
    # 1. gauge: agent 1 in the leader's group, n_neg random others antagonistic
    n_neg = min(math.floor(q * n + 0.5), n - k)  # rounded half up
    gauge = np.ones(n)
    others = 1 + rng.permutation(n - 1)  # agents 2..N (0-based 1..N-1), shuffled
    gauge[others[:n_neg]] = -1.0
    # 2. leader links: agent 1 and k - 1 further agents of the leader's group
    leader_group = others[n_neg:]  # shuffled, all with a = +1
    pinned_idx = np.concatenate(([0], rng.permutation(leader_group)[: k - 1])).astype(int)
    pinned = np.zeros(n)
    pinned[pinned_idx] = 1.0
    # 3. spanning forest rooted at the pinned agents (random recursive forest)
    rest = rng.permutation(np.flatnonzero(pinned == 0))
    placed = list(pinned_idx)
    parents = np.empty(rest.size, dtype=np.int64)
    for t, child in enumerate(rest):
        parents[t] = placed[int(rng.integers(len(placed)))]  # child receives from parent
        placed.append(int(child))
    # 4. extra links, independently with probability p (row blocks of rng.random((n, n)))
    flat = [rest.astype(np.int64) * n + parents]
    step = max(1, _ROW_CHUNK_DOUBLES // n)
    for start in range(0, n, step):
        block = rng.random((min(step, n - start), n))
        flat.append(np.flatnonzero(block < p) + start * n)
    lin = np.unique(np.concatenate(flat))
    rows, cols = np.divmod(lin, n)
    off = rows != cols  # no self-loops
    # 5. signs from the gauge (in W): w_ij = a_i a_j
    return _Draw(n, rows[off], cols[off], pinned, gauge)


def _graph(draw: _Draw) -> SignedDigraph:
    """Step 6: the existing Assumption 1 checks, through :class:`SignedDigraph`."""
    graph = SignedDigraph(W=draw.W(), pinned=draw.pinned)
    if not np.array_equal(graph.gauge, draw.gauge):  # cannot happen; a guard on the construction
        raise AssertionError("random_graph: SignedDigraph found another gauge than drawn")
    return graph


def random_graph(
    n_agents: int,
    rng: np.random.Generator,
    *,
    edge_probability: float,
    antagonistic_fraction: float,
    leader_links: int,
) -> SignedDigraph:
    """One draw of steps 1-6 of the module docstring (no initial-constraint check).

    Parameters
    ----------
    n_agents : int
        Number of followers ``N >= 1``.
    rng : numpy.random.Generator
        Source of randomness; advanced by the draw.
    edge_probability : float
        Probability in ``[0, 1]`` of each extra ordered link ``j -> i``.
    antagonistic_fraction : float
        Fraction in ``[0, 1]`` of the agents in the antagonistic group
        (``fraction * N`` rounded half up, at most ``N - leader_links``).
    leader_links : int
        Number of pinned agents, in ``1..N``; agent 1 is always one of them.

    Returns
    -------
    SignedDigraph
        Validated by its constructor; ``graph.gauge`` equals the drawn gauge.
    """
    return _graph(_draw(n_agents, rng, edge_probability, antagonistic_fraction, leader_links))


def _initial_beta(graph: SignedDigraph, lengths: np.ndarray, theta_d: float) -> np.ndarray:
    """``beta_m(0) = Hbar alpha_m(0)`` from the zero state, shape (N, 2) (m = 1, 2)."""
    a = graph.gauge
    alpha = np.stack([-lengths * a * theta_d, -a * theta_d], axis=1)  # (6): theta = y = 0
    return graph.Hbar @ alpha


def _initial_ratio_sparse(draw: _Draw, lengths: np.ndarray, theta_d: float, h: np.ndarray) -> float:
    """``max |beta_m(0)| / h_m`` of a draw in ``O(links)`` (sparse ``H``, sparse LU for ``d``).

    The same quantity as ``_initial_beta`` on the :class:`SignedDigraph` (``Hbar alpha =
    H^T (d * alpha) + d * (H alpha)``, ``d = Hu^{-T} 1``), to round-off.
    """
    from scipy.sparse import csc_matrix, diags
    from scipy.sparse.linalg import spsolve

    n, a = draw.n, draw.gauge
    w = a[draw.rows] * a[draw.cols]
    W = csc_matrix((w, (draw.rows, draw.cols)), shape=(n, n))
    indeg = np.bincount(draw.rows, minlength=n).astype(float)
    H = (diags(indeg + draw.pinned) - W).tocsc()
    Hu = diags(a) @ H @ diags(a)
    d = np.atleast_1d(spsolve(Hu.T.tocsc(), np.ones(n)))
    alpha = np.stack([-lengths * a * theta_d, -a * theta_d], axis=1)
    beta = H.T @ (d[:, None] * alpha) + d[:, None] * (H @ alpha)
    return float(np.max(np.abs(beta) / h))


# ---------------------------------------------------------------- the scenario
#: The memory a drawn scenario holds per ordered pair of agents (its graph's dense
#: ``N x N`` matrices and their temporaries), measured with tracemalloc: 92-109 bytes
#: for N = 100..400, rounded up. ``random_scenario`` refuses what it cannot hold, before
#: drawing (it used to run on for a minute at N = 10**9).
GRAPH_BYTES_PER_PAIR = 128.0


def random_scenario(
    n_agents: int,
    seed: int,
    *,
    edge_probability: float | None = None,
    antagonistic_fraction: float = 0.5,
    leader_links: int | None = None,
    beta0_limit: float = 0.5,
    max_attempts: int = 100,
    disturbance_indices: str = "continue",
    name: str | None = None,
) -> NetworkScenario:
    """A random ``n_agents``-agent scenario on a signed digraph satisfying Assumption 1.

    A pure function of its arguments: the graph is drawn from
    ``np.random.default_rng(seed)`` as described in the module docstring, so
    equal arguments give equal scenarios. Everything else is the paper's:
    agent ``i`` (1-based) gets the manipulator and actuator parameters of the
    paper's agent ``((i - 1) mod 6) + 1`` (from :func:`paper_scenario`, renamed
    ``manipulator_<i>``), the disturbance and uncertainty are
    ``paper_disturbance(n_agents)`` and ``paper_uncertainty(n_agents)``
    (whose formulas continue in ``i``; see ``disturbance_indices``), and
    ``theta_d``, ``h_lo``, ``h_hi`` are :func:`paper_scenario`'s. Agent 1 is
    always pinned, which is what the reference controller's generic gains
    ``paper_gains(N, generic=True)`` assume (agent 1 gets the paper's
    pinned-agent gains).

    Parameters
    ----------
    n_agents : int
        Number of followers ``N >= 1``.
    seed : int
        Seed ``>= 0`` of ``np.random.default_rng``.
    edge_probability : float, optional
        Probability in ``[0, 1]`` that an ordered pair ``j -> i`` (``i != j``)
        not in the spanning forest is a link (agent ``i`` receives from ``j``).
        Default ``min(1, EXTRA_LINKS_PER_AGENT / (N - 1))`` (0 for ``N = 1``):
        about 0.5 extra in-links per agent for every ``N``, so the mean
        in-degree stays near the paper graph's (7 links / 6 agents) and the
        graph stays sparse as ``N`` grows. A constant probability gives dense
        graphs, whose ``Hbar`` grows with ``N``.
    antagonistic_fraction : float
        Fraction in ``[0, 1]`` of the followers in the antagonistic group
        (``a_i = -1``: they converge to ``-theta_d``): ``fraction * N`` rounded
        half up, at most ``N - leader_links`` (the pinned agents are in the
        leader's group). Default 0.5, the paper graph's 3 of 6. The fraction of
        antagonistic *links* follows: about ``2 q (1 - q)`` of the extra links
        for a group fraction ``q``.
    leader_links : int, optional
        Number of followers that receive the leader (``b_i = 1``), in ``1..N``.
        Agent 1 is always one; the others are drawn from the leader's group.
        Default ``max(1, N // AGENTS_PER_LEADER_LINK)`` (one per 6 agents, as
        in the paper). Because ``sum_i b_i d_i = N``, few leader links for
        many agents give a pinned agent a large ``d_i`` and a large initial
        ``beta`` (``(1 + d_i) theta_d`` [m, rad]); with one leader link and the
        paper's ``theta_d = 0.5 rad``, ``h = 25``, ``N >= 49`` is infeasible.
    beta0_limit : float
        Largest allowed ``|beta_m,i(0)| / h_m`` in ``(0, 1]`` from the zero
        initial state (``h_m = min(h_lo_m, h_hi_m)``, dimensionless); draws
        outside are rejected. Default 0.5 (the paper scenario has
        ``3.5 / 25 = 0.14``): at ``beta = h / 2`` the barrier gain is
        ``sec^2(pi / 8) = 1.17``, far from its pole at ``beta = h``.
    max_attempts : int
        Number of draws ``>= 1`` before giving up with a ``ValueError``.
        Default 100.
    disturbance_indices : {"continue", "cycle"}
        ``"continue"`` (default): ``paper_disturbance(N)``,
        ``paper_uncertainty(N)``, whose offsets and amplitudes ``0.1 i`` grow
        with the agent number and approach the actuators' saturation (10 N,
        10 N m) for ``i`` near 80 and beyond. ``"cycle"``: agent ``i`` gets the
        paper's agent ``((i - 1) mod 6) + 1``'s disturbance and uncertainty
        (:func:`cycled_disturbance`, :class:`CycledUncertainty`), bounded for
        every ``N``; use it for ``N`` beyond about 50.
    name : str, optional
        The scenario's label; default ``"random(n_agents=N, seed=S)"``.

    Returns
    -------
    NetworkScenario
        ``n_agents`` agents; ``scenario.graph`` satisfies Assumption 1 (checked
        by :class:`SignedDigraph`) and ``scenario.graph.gauge`` is the drawn
        bipartition.

    Raises
    ------
    ValueError
        For an argument outside its range (the message names the field and the
        allowed range), or when no draw of ``max_attempts`` satisfies
        ``beta0_limit`` (the message suggests more leader links).

    Examples
    --------
    >>> import flexmas_env
    >>> from flexmas_env.network.generator import random_scenario
    >>> sc = random_scenario(12, seed=3)
    >>> env = flexmas_env.parallel_env(scenario=sc)

    """
    n = _check_integer("n_agents", n_agents, 1)
    check_size(
        GRAPH_BYTES_PER_PAIR * float(n) ** 2,
        f"random_scenario: n_agents = {n}",
        f"the graph's dense {n} x {n} matrices",
        "give fewer agents",
    )
    seed_ = _check_integer("seed", seed, 0)
    p = _edge_probability(n, edge_probability)
    q = _check_fraction("antagonistic_fraction", antagonistic_fraction)
    k = _leader_links(n, leader_links)
    limit = _check_fraction("beta0_limit", beta0_limit, open_low=True)
    attempts = _check_integer("max_attempts", max_attempts, 1)
    _check_disturbance_indices(disturbance_indices)
    label = _label(name, n, seed_)
    return _paper_network(n, seed_, p, q, k, limit, attempts, disturbance_indices, label)


def _paper_network(
    n: int,
    seed: int,
    p: float,
    q: float,
    k: int,
    limit: float,
    attempts: int,
    disturbance_indices: str,
    label: str,
) -> NetworkScenario:
    """:func:`random_scenario` of checked arguments: the accepted graph drawn from
    ``default_rng(seed)`` with the paper's plants, bounds, leader and disturbances."""
    base = paper_scenario()
    manipulators, actuators = _paper_plants(base, n)
    lengths = np.array([m.l for m in manipulators])
    h = np.minimum(np.asarray(base.h_lo), np.asarray(base.h_hi))  # (2,)
    rng = np.random.default_rng(seed)
    graph = _accepted_graph(rng, n, p, q, k, lengths, base.theta_d, h, limit, attempts)
    disturbance, uncertainty = _disturbance_and_uncertainty(n, disturbance_indices, base.n_agents)
    return NetworkScenario(
        manipulators=manipulators,
        actuators=actuators,
        graph=graph,
        theta_d=base.theta_d,
        h_lo=base.h_lo,
        h_hi=base.h_hi,
        disturbance=disturbance,
        uncertainty=uncertainty,
        name=label,
    )


def _edge_probability(n: int, edge_probability: float | None) -> float:
    """The checked ``edge_probability``, or its default ``min(1, EXTRA_LINKS_PER_AGENT /
    (N - 1))`` (0 for ``N = 1``)."""
    if edge_probability is None:
        return min(1.0, EXTRA_LINKS_PER_AGENT / (n - 1)) if n > 1 else 0.0
    return _check_fraction("edge_probability", edge_probability)


def _leader_links(n: int, leader_links: int | None) -> int:
    """The checked ``leader_links`` (``1..N``), or its default ``max(1, N //
    AGENTS_PER_LEADER_LINK)``."""
    if leader_links is None:
        return max(1, n // AGENTS_PER_LEADER_LINK)
    k = _check_integer("leader_links", leader_links, 1)
    if k > n:
        raise ValueError(f"{_WHO}: field 'leader_links' must be in 1..n_agents = 1..{n}, got {k}")
    return k


def _check_disturbance_indices(value: object) -> None:
    """ValueError unless ``value`` is one of :data:`DISTURBANCE_INDICES`."""
    check_choice(value, field_of(_WHO, "disturbance_indices"), DISTURBANCE_INDICES)


def _label(name: object, n: int, seed: int) -> str:
    """The scenario's name: ``name``, or ``"random(n_agents=N, seed=S)"`` for None."""
    if name is None:
        return f"random(n_agents={n}, seed={seed})"
    if isinstance(name, str):
        return name
    raise ValueError(f"{_WHO}: field 'name' must be a str or None, got {name!r}")


def _paper_plants(
    base: NetworkScenario, n: int
) -> tuple[tuple[ManipulatorParams, ...], tuple[ActuatorParams, ...]]:
    """Agent ``i`` (0-based) gets the paper's agent ``i mod 6``'s manipulator and actuator,
    renamed ``manipulator_<i + 1>``."""
    n_paper = base.n_agents
    manipulators = tuple(
        dataclasses.replace(base.manipulators[i % n_paper], name=agent_name(i)) for i in range(n)
    )
    actuators = tuple(
        dataclasses.replace(base.actuators[i % n_paper], name=agent_name(i)) for i in range(n)
    )
    return manipulators, actuators


def _accepted_graph(
    rng: np.random.Generator,
    n: int,
    p: float,
    q: float,
    k: int,
    lengths: np.ndarray,
    theta_d: float,
    h: np.ndarray,
    limit: float,
    attempts: int,
) -> SignedDigraph:
    """The first of ``attempts`` draws (:func:`_draw`) whose initial outputs keep
    ``max |beta(0)| / h <= limit``, as a :class:`SignedDigraph`; ValueError if none.

    The rejection test is the sparse one, in ``O(links)``; only a ratio within
    :data:`_RATIO_TIE` of the limit (round-off) is decided by the dense graph's ``beta``.
    ``lengths`` (N,) [m], ``theta_d`` [rad], ``h`` (2,) the constraint magnitudes.
    """
    worst = math.inf
    for _ in range(attempts):
        draw = _draw(n, rng, p, q, k)
        ratio = _initial_ratio_sparse(draw, lengths, theta_d, h)
        graph = None
        if abs(ratio - limit) <= _RATIO_TIE * limit:
            graph = _graph(draw)
            ratio = float(np.max(np.abs(_initial_beta(graph, lengths, theta_d)) / h))
        worst = min(worst, ratio)
        if ratio <= limit:
            return _graph(draw) if graph is None else graph
    raise ValueError(
        f"{_WHO}: no draw of {attempts} (field 'max_attempts') keeps the initial outputs "
        f"within beta0_limit = {limit:g} of the output constraint (best max "
        f"|beta(0)| / h = {worst:.3g}) for n_agents = {n}, leader_links = {k}; "
        "raise 'leader_links' (sum_i b_i d_i = N, so each leader link carries about "
        f"N / leader_links = {n / k:.3g} agents), 'beta0_limit' or 'max_attempts'"
    )


def _disturbance_and_uncertainty(
    n: int, indices: str, n_paper: int
) -> tuple[SinusoidalDisturbance, Uncertainty]:
    """``paper_disturbance(N)``, ``paper_uncertainty(N)`` (``"continue"``), or the paper's
    six agents' cycled over ``N`` (``"cycle"``)."""
    if indices == "continue":
        return paper_disturbance(n), paper_uncertainty(n)
    return (
        cycled_disturbance(n, paper_disturbance(n_paper)),
        CycledUncertainty(paper_uncertainty(n_paper), n),
    )


# ------------------------------------------------------------------ registry
#: Scenario generators by name, for :func:`make_scenario` (``"paper"`` is built in).
SCENARIO_GENERATORS: dict[str, Callable[..., NetworkScenario]] = {"random": random_scenario}

_BUILTIN: Mapping[str, Callable[[], NetworkScenario]] = MappingProxyType({"paper": paper_scenario})


def make_scenario(name: str = "paper", **kwargs: Any) -> NetworkScenario:
    """A scenario by name, from plain data.

    Parameters
    ----------
    name : str
        ``"paper"`` (default): :func:`paper_scenario`, which takes no keyword
        arguments; ``"random"``: :func:`random_scenario` with ``kwargs``
        (``n_agents`` and ``seed`` are required); or any other name in
        :data:`SCENARIO_GENERATORS`.
    **kwargs
        Arguments of the generator.

    Returns
    -------
    NetworkScenario

    Raises
    ------
    ValueError
        For an unknown name, or keyword arguments the generator does not take
        or misses (the message lists the allowed ones), or a bad value.

    Examples
    --------
    >>> from flexmas_env.network.generator import make_scenario
    >>> make_scenario("random", n_agents=24, seed=0).n_agents
    24
    """
    table: dict[str, Callable[..., NetworkScenario]] = {**_BUILTIN, **SCENARIO_GENERATORS}
    if not isinstance(name, str) or name not in table:
        raise ValueError(f"make_scenario: unknown scenario name {name!r}; known: {sorted(table)}")
    fn = table[name]
    params = inspect.signature(fn).parameters
    allowed = [p for p, par in params.items() if par.kind is not par.VAR_KEYWORD]
    unknown = sorted(set(kwargs) - set(allowed))
    if unknown and not any(par.kind is par.VAR_KEYWORD for par in params.values()):
        raise ValueError(
            f"make_scenario: scenario {name!r} takes no argument(s) {unknown}; "
            f"allowed: {allowed if allowed else 'none'}"
        )
    missing = [
        p
        for p, par in params.items()
        if par.default is par.empty
        and par.kind in (par.POSITIONAL_OR_KEYWORD, par.KEYWORD_ONLY)
        and p not in kwargs
    ]
    if missing:
        raise ValueError(
            f"make_scenario: scenario {name!r} needs the argument(s) {missing}; allowed: {allowed}"
        )
    return fn(**kwargs)
