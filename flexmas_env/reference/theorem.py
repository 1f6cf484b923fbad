"""The sufficient conditions of the paper's Theorem 1, evaluated for given parameters.

Theorem 1 asks for positive ``varsigma_1, varsigma_2, varsigma_3`` with
``0 < Xi < 1`` (39)-(40) and for (54)-(55):

* (54a) ``lambda_m(mu c) - lambda_M(mu rho Hbar) > 0``
* (54b) ``lambda_m(nu k1 - mu m) >= 0``
* (55a) ``lambda_m(nu k2 - mu Ih) >= 0``
* (55b) ``kappa_mi - deltabar_mi gamma_mi - 1/2 >= 0`` for every agent i and input m
* (55c) ``deltabar_mi - 1/2 >= 0`` for every agent i and input m

All matrices but ``Hbar`` are diagonal with the per-agent values (``M =
diag(m_i)`` tip masses, ``K1 = diag(k1_i)``, ``K2 = diag(k2_i)``, ``rho``,
``c``, ``Ih``, ``mu``, ``nu`` likewise; ``varsigma`` may be per agent too).

Eigenvalues of non-symmetric products. ``diag(p) Hbar`` with ``p > 0`` and
``Hbar`` symmetric is similar to the symmetric ``diag(sqrt p) Hbar diag(sqrt p)``,
so its eigenvalues are real; we take "the max real eigenvalue", computed
through that symmetric form. Likewise ``diag(q) Hbar`` for any real ``q`` is
similar to ``Hbar^{1/2} diag(q) Hbar^{1/2}`` (``Hbar`` SPD), used for the
informational ``lambda_m((nu k1 - mu m) Hbar)`` that (52) contains where (54)
prints ``lambda_m(nu k1 - mu m)``; by Sylvester's law of inertia the two have
the same sign.

What we find with the paper's parameters and our default graph (docs/model.md
section 3), ``varsigma = 12.5`` (tests/reference/test_theorem.py asserts them):

=========================================  ===========  =================
quantity                                   ours         paper (section 4)
=========================================  ===========  =================
Xi (max term: varsigma2 m_1 / k1_1)        1.30         0.9762
graph term varsigma1*lambda_M(rho Hbar)/c  0.9726       (0.9762)
(54a)                                      178.87       18.7550
(54b)                                      24           24
(55a)                                      2.9          2.8
(55b) first set, per input                 {-3.0, 3.7}  min{4.5, 3.7}
(55b) second set, per input                {2.0, 3.6}
(55c) first set, per input                 {1.5, 0.5}   min{1.5, 0.5}
(55c) second set, per input                {4.5, 1.0}
=========================================  ===========  =================

So with one common ``varsigma`` Theorem 1's ``Xi < 1`` fails, and no common
value can fix it: the pair ``varsigma2 max(m/k1)`` / ``max(mu/nu)/varsigma2``
is at best ``sqrt(0.104 * 10) = 1.02``. Per-agent ``varsigma`` (the bound (39)
is a sum of per-agent Young inequalities, so per-agent values are legitimate;
the paper even writes ``varsigma_1i``) bring ``Xi`` down to 0.727, see
:func:`per_agent_varsigma`. (55b) fails for the default trigger set at agent 1,
input 1 (``7.5 - 2*5 - 0.5 = -3``) and holds for the second set. The paper's
printed (55c) values are those of the first set while its (55b) text quotes
the second set's parameters.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np

from flexmas_env.physics.parameters import ManipulatorParams

from .gains import ControllerGains, PaperDynamicETCParams
from .paper_numbers import PAPER_THEOREM_NUMBERS

__all__ = [
    "TheoremCheck",
    "VarsigmaChoice",
    "check_theorem1",
    "per_agent_varsigma",
    "XI_TERM_NAMES",
]

#: Names of the six terms of Xi (39), in the paper's order.
XI_TERM_NAMES: tuple[str, ...] = (
    "varsigma1*c^-1*rho*Hbar",
    "varsigma1^-1*mu*nu^-1",
    "varsigma2*M*K1^-1",
    "varsigma2^-1*mu*nu^-1",
    "varsigma3*Ih*K2^-1",
    "varsigma3^-1*mu*nu^-1",
)


def _agent_arrays(manipulators: Sequence[ManipulatorParams]) -> dict[str, np.ndarray]:
    names = ("l", "EI", "T", "Ih", "m", "rho", "c")
    if len(manipulators) < 1:
        raise ValueError("need at least one manipulator")
    return {k: np.array([float(getattr(p, k)) for p in manipulators]) for k in names}


def _check_hbar(Hbar: np.ndarray, n: int) -> np.ndarray:
    H = np.asarray(Hbar, dtype=float)
    if H.shape != (n, n):
        raise ValueError(f"Hbar must have shape ({n}, {n}), got {H.shape}")
    if not np.all(np.isfinite(H)):
        raise ValueError("Hbar must be finite")
    if not np.allclose(H, H.T, rtol=1e-10, atol=1e-12 * max(1.0, np.abs(H).max())):
        raise ValueError("Hbar must be symmetric (Hbar = H^T D + D H)")
    H = 0.5 * (H + H.T)
    lam = np.linalg.eigvalsh(H)
    if lam[0] <= 0:
        raise ValueError(f"Hbar must be positive definite, its eigenvalues are {lam}")
    return H


def _eig_diag_times_spd(p: np.ndarray, H: np.ndarray) -> np.ndarray:
    """Eigenvalues (real, ascending) of ``diag(p) @ H`` for ``p >= 0`` and symmetric ``H``."""
    r = np.sqrt(p)
    return np.linalg.eigvalsh(r[:, None] * H * r[None, :])


def _eig_diag_times_pd(q: np.ndarray, H: np.ndarray) -> np.ndarray:
    """Eigenvalues (real, ascending) of ``diag(q) @ H`` for any real ``q`` and SPD ``H``."""
    w, V = np.linalg.eigh(H)
    Hh = (V * np.sqrt(w)) @ V.T
    return np.linalg.eigvalsh(Hh @ np.diag(q) @ Hh)


def _varsigma_array(varsigma: Sequence[float | np.ndarray], n: int) -> np.ndarray:
    if len(varsigma) != 3:
        raise ValueError(f"varsigma needs 3 entries (varsigma1..3), got {varsigma!r}")
    out = np.empty((3, n))
    for k, v in enumerate(varsigma):
        a = np.asarray(v, dtype=float)
        if a.ndim == 0:
            a = np.full(n, float(a))
        if a.shape != (n,):
            raise ValueError(f"varsigma{k + 1} must be a scalar or shape ({n},), got {a.shape}")
        if not np.all(np.isfinite(a)) or np.any(a <= 0):
            raise ValueError(f"varsigma{k + 1} must be finite and > 0, got {a}")
        out[k] = a
    return out


def _failing(values: np.ndarray, strict: bool = False) -> tuple[tuple[int, int], ...]:
    bad = values <= 0 if strict else values < 0
    return tuple((int(i) + 1, int(m) + 1) for i, m in zip(*np.nonzero(bad), strict=True))


def _fmt(x: float) -> str:
    if not np.isfinite(x):
        return str(x)
    return f"{x:.5g}"


@dataclass(frozen=True, eq=False)
class TheoremCheck:
    """Theorem 1's conditions evaluated for one parameter set (see the module docstring).

    Attributes
    ----------
    varsigma : ndarray, shape (3, N)
        ``varsigma_1..3`` per agent used for Xi.
    xi_terms : Mapping[str, float]
        The six terms of Xi (39) by name (:data:`XI_TERM_NAMES`).
    xi_term_agents : Mapping[str, int | None]
        For the diagonal terms, the agent (1-based) attaining the max; None for
        the graph term.
    xi, xi_argmax : float, str
        ``Xi`` = the largest term, and its name.
    lambda_min_mu_c, lambda_max_mu_rho_hbar : float
        The two parts of (54a).
    cond_54a, cond_54b, cond_55a : float
        ``lambda_m(mu c) - lambda_M(mu rho Hbar)``, ``lambda_m(nu k1 - mu m)``,
        ``lambda_m(nu k2 - mu Ih)``.
    cond_52_k1_hbar, cond_52_k2_hbar : float
        Informational: ``lambda_m((nu k1 - mu m) Hbar)`` and
        ``lambda_m((nu k2 - mu Ih) Hbar)`` as they appear in (52).
    cond_55b, cond_55c : ndarray, shape (N, 2)
        ``kappa - deltabar gamma - 1/2`` and ``deltabar - 1/2`` per agent and input.
    cond_55b_min, cond_55c_min : ndarray, shape (2,)
        Their minima over agents, per input.
    cond_55b_failing, cond_55c_failing : tuple of (agent, input)
        1-based pairs where the condition fails.
    hbar_eigenvalues : ndarray, shape (N,)
        Ascending eigenvalues of ``Hbar``.
    holds : Mapping[str, bool]
        ``"Xi"`` (``0 < Xi < 1``), ``"54a"``, ``"54b"``, ``"55a"``, ``"55b"``, ``"55c"``.
    paper : Mapping[str, object]
        The paper's printed values (:data:`PAPER_THEOREM_NUMBERS`).
    """

    varsigma: np.ndarray
    xi_terms: Mapping[str, float]
    xi_term_agents: Mapping[str, int | None]
    xi: float
    xi_argmax: str
    lambda_min_mu_c: float
    lambda_max_mu_rho_hbar: float
    cond_54a: float
    cond_54b: float
    cond_55a: float
    cond_52_k1_hbar: float
    cond_52_k2_hbar: float
    cond_55b: np.ndarray
    cond_55b_min: np.ndarray
    cond_55b_failing: tuple[tuple[int, int], ...]
    cond_55c: np.ndarray
    cond_55c_min: np.ndarray
    cond_55c_failing: tuple[tuple[int, int], ...]
    hbar_eigenvalues: np.ndarray
    holds: Mapping[str, bool]
    paper: Mapping[str, float | tuple[float, float]] = field(
        default_factory=lambda: PAPER_THEOREM_NUMBERS
    )

    @property
    def all_hold(self) -> bool:
        """True when every condition of Theorem 1 holds."""
        return all(self.holds.values())

    def to_markdown(self) -> str:
        """A Markdown table: condition, our value, the paper's printed value, holds."""
        yes = {True: "yes", False: "**no**"}
        p = self.paper
        arg_agent = self.xi_term_agents[self.xi_argmax]
        where = self.xi_argmax + ("" if arg_agent is None else f", agent {arg_agent}")
        vs = self.varsigma
        vs_txt = (
            _fmt(float(vs[0, 0]))
            if np.all(vs == vs[0, 0])
            else "per agent: "
            + "; ".join("[" + ", ".join(_fmt(x) for x in row) + "]" for row in vs)
        )

        def pair(a: np.ndarray) -> str:
            return "{" + ", ".join(_fmt(float(x)) for x in a) + "}"

        def paper_value(key: str) -> str:
            v = p[key]
            return pair(np.asarray(v)) if isinstance(v, tuple) else _fmt(float(v))

        def fails(f: tuple[tuple[int, int], ...]) -> str:
            if not f:
                return ""
            return "; fails at (agent, input) " + ", ".join(f"({i}, {m})" for i, m in f)

        rows = [
            ("varsigma", vs_txt, paper_value("varsigma"), ""),
            (
                "0 < Xi < 1, (39)-(40)",
                f"{_fmt(self.xi)} (max: {where})",
                paper_value("Xi"),
                yes[self.holds["Xi"]],
            ),
        ]
        for name in XI_TERM_NAMES:
            agent = self.xi_term_agents[name]
            at = "" if agent is None else f" (agent {agent})"
            rows.append((f"  Xi term lambda_M({name})", _fmt(self.xi_terms[name]) + at, "", ""))
        rows += [
            (
                "(54a) lambda_m(mu c) - lambda_M(mu rho Hbar) > 0",
                f"{_fmt(self.lambda_min_mu_c)} - {_fmt(self.lambda_max_mu_rho_hbar)} "
                f"= {_fmt(self.cond_54a)}",
                paper_value("54a"),
                yes[self.holds["54a"]],
            ),
            (
                "(54b) lambda_m(nu k1 - mu m) >= 0",
                _fmt(self.cond_54b),
                paper_value("54b"),
                yes[self.holds["54b"]],
            ),
            (
                "(55a) lambda_m(nu k2 - mu Ih) >= 0",
                _fmt(self.cond_55a),
                paper_value("55a"),
                yes[self.holds["55a"]],
            ),
            (
                "(55b) min_i kappa_mi - deltabar_mi gamma_mi - 1/2 >= 0",
                "per input " + pair(self.cond_55b_min) + fails(self.cond_55b_failing),
                "min" + pair(np.asarray(p["55b"])) + f" = {paper_value('55b_min')}",
                yes[self.holds["55b"]],
            ),
            (
                "(55c) min_i deltabar_mi - 1/2 >= 0",
                "per input " + pair(self.cond_55c_min) + fails(self.cond_55c_failing),
                "min" + pair(np.asarray(p["55c"])) + f" = {paper_value('55c_min')}",
                yes[self.holds["55c"]],
            ),
            (
                "  (52) lambda_m((nu k1 - mu m) Hbar), lambda_m((nu k2 - mu Ih) Hbar)",
                f"{_fmt(self.cond_52_k1_hbar)}, {_fmt(self.cond_52_k2_hbar)}",
                "",
                "",
            ),
        ]
        lines = [
            "| condition | ours | paper's printed value | holds |",
            "|---|---|---|---|",
        ]
        lines += [f"| {a} | {b} | {c} | {d} |" for a, b, c, d in rows]
        return "\n".join(lines)


def _xi_terms(
    a: Mapping[str, np.ndarray], H: np.ndarray, gains: ControllerGains, vs: np.ndarray
) -> tuple[dict[str, float], dict[str, int | None]]:
    """The terms of Xi (39) (their maxima over the agents) and the agent (1-based) of each
    maximum (None for the graph term, which is not per agent)."""
    mu, nu, k1, k2 = gains.mu, gains.nu, gains.k1, gains.k2
    rho, c, m, Ih = a["rho"], a["c"], a["m"], a["Ih"]
    # (39): the graph term lambda_M(varsigma1 c^-1 rho Hbar); infinite without damping
    if np.any(c <= 0):
        graph_term = float("inf")
    else:
        graph_term = float(_eig_diag_times_spd(vs[0] * rho / c, H)[-1])
    diag_terms = {
        XI_TERM_NAMES[1]: mu / (nu * vs[0]),
        XI_TERM_NAMES[2]: vs[1] * m / k1,
        XI_TERM_NAMES[3]: mu / (nu * vs[1]),
        XI_TERM_NAMES[4]: vs[2] * Ih / k2,
        XI_TERM_NAMES[5]: mu / (nu * vs[2]),
    }
    xi_terms = {XI_TERM_NAMES[0]: graph_term}
    xi_agents: dict[str, int | None] = {XI_TERM_NAMES[0]: None}
    for name, vals in diag_terms.items():
        xi_terms[name] = float(vals.max())
        xi_agents[name] = int(np.argmax(vals)) + 1
    return xi_terms, xi_agents


def _conditions(
    a: Mapping[str, np.ndarray], H: np.ndarray, gains: ControllerGains, tp: PaperDynamicETCParams
) -> dict[str, Any]:
    """The left sides of (52), (54) and (55) (``tp``: the trigger parameters broadcast
    to ``(N, 2)``); ``c55b``, ``c55c`` read-only (N, 2) arrays."""
    mu, nu, k1, k2 = gains.mu, gains.nu, gains.k1, gains.k2
    rho, c, m, Ih = a["rho"], a["c"], a["m"], a["Ih"]
    c55b = gains.kappa - tp.deltabar * tp.gamma - 0.5
    c55c = tp.deltabar - 0.5
    c55b.setflags(write=False)
    c55c.setflags(write=False)
    lam_mu_c = float(np.min(mu * c))
    lam_mu_rho_h = float(_eig_diag_times_spd(mu * rho, H)[-1])
    return {
        "lam_mu_c": lam_mu_c,
        "lam_mu_rho_h": lam_mu_rho_h,
        "c54a": lam_mu_c - lam_mu_rho_h,
        "c54b": float(np.min(nu * k1 - mu * m)),
        "c55a": float(np.min(nu * k2 - mu * Ih)),
        "c52_1": float(_eig_diag_times_pd(nu * k1 - mu * m, H)[0]),
        "c52_2": float(_eig_diag_times_pd(nu * k2 - mu * Ih, H)[0]),
        "c55b": c55b,
        "c55c": c55c,
    }


def check_theorem1(
    manipulators: Sequence[ManipulatorParams],
    Hbar: np.ndarray,
    gains: ControllerGains,
    trigger_params: PaperDynamicETCParams,
    varsigma: Sequence[float | np.ndarray] = (12.5, 12.5, 12.5),
) -> TheoremCheck:
    """Evaluate Xi (39) and the conditions (54)-(55) of Theorem 1.

    Parameters
    ----------
    manipulators : sequence of N objects
        Each with float attributes ``l, EI, T, Ih, m, rho, c`` (e.g.
        :class:`flexmas_env.physics.parameters.ManipulatorParams`), SI units.
    Hbar : ndarray, shape (N, N)
        The symmetric positive definite interaction matrix ``H^T D + D H``.
    gains : ControllerGains
        ``k1, k2, kappa, mu, nu`` are used.
    trigger_params : PaperDynamicETCParams
        ``gamma, deltabar`` are used (``(2,)`` or ``(N, 2)``).
    varsigma : sequence of 3
        ``varsigma_1, varsigma_2, varsigma_3``, each a scalar or an ``(N,)``
        array of per-agent values (> 0).

    Returns
    -------
    TheoremCheck

    Raises
    ------
    ValueError
        On inconsistent sizes, a non-symmetric or non-positive-definite ``Hbar``,
        or a non-positive ``varsigma``.

    Examples
    --------
    >>> from flexmas_env.reference import check_theorem1, per_agent_varsigma
    >>> chk = check_theorem1(agents, Hbar, paper_gains(), paper_trigger_params())  # doctest: +SKIP
    >>> chk.xi, chk.xi_argmax  # doctest: +SKIP
    (1.3, 'varsigma2*M*K1^-1')
    >>> best = per_agent_varsigma(agents, Hbar, paper_gains())  # doctest: +SKIP
    >>> check_theorem1(agents, Hbar, paper_gains(), paper_trigger_params(),
    ...                varsigma=best.varsigma).xi  # doctest: +SKIP
    0.7268...

    Long for its docstring and its report: one line per condition of Theorem 1, each with its
    equation number.
    """
    a = _agent_arrays(manipulators)
    n = a["m"].size
    if gains.n_agents != n:
        raise ValueError(f"gains are for {gains.n_agents} agents, manipulators are {n}")
    H = _check_hbar(Hbar, n)
    tp = trigger_params.broadcast(n)
    vs = _varsigma_array(varsigma, n)
    xi_terms, xi_agents = _xi_terms(a, H, gains, vs)
    xi_argmax = max(XI_TERM_NAMES, key=lambda k: xi_terms[k])  # first of equal maxima
    xi = xi_terms[xi_argmax]
    cond = _conditions(a, H, gains, tp)
    lam_mu_c, lam_mu_rho_h = cond["lam_mu_c"], cond["lam_mu_rho_h"]
    c54a, c54b, c55a = cond["c54a"], cond["c54b"], cond["c55a"]
    c52_1, c52_2, c55b, c55c = cond["c52_1"], cond["c52_2"], cond["c55b"], cond["c55c"]

    holds = {
        "Xi": bool(0.0 < xi < 1.0),
        "54a": bool(c54a > 0.0),
        "54b": bool(c54b >= 0.0),
        "55a": bool(c55a >= 0.0),
        "55b": bool(np.all(c55b >= 0.0)),
        "55c": bool(np.all(c55c >= 0.0)),
    }
    vs.setflags(write=False)
    eig = np.linalg.eigvalsh(H)
    eig.setflags(write=False)
    return TheoremCheck(
        varsigma=vs,
        xi_terms=MappingProxyType(xi_terms),
        xi_term_agents=MappingProxyType(xi_agents),
        xi=xi,
        xi_argmax=xi_argmax,
        lambda_min_mu_c=lam_mu_c,
        lambda_max_mu_rho_hbar=lam_mu_rho_h,
        cond_54a=c54a,
        cond_54b=c54b,
        cond_55a=c55a,
        cond_52_k1_hbar=c52_1,
        cond_52_k2_hbar=c52_2,
        cond_55b=c55b,
        cond_55b_min=c55b.min(axis=0),
        cond_55b_failing=_failing(c55b),
        cond_55c=c55c,
        cond_55c_min=c55c.min(axis=0),
        cond_55c_failing=_failing(c55c),
        hbar_eigenvalues=eig,
        holds=MappingProxyType(holds),
    )


@dataclass(frozen=True, eq=False)
class VarsigmaChoice:
    """The ``varsigma`` minimizing Xi (39), per agent and common to all agents.

    Attributes
    ----------
    varsigma : ndarray, shape (3, N)
        Per-agent ``varsigma_1..3`` attaining the per-agent minimum.
    xi : float
        ``min Xi`` over per-agent ``varsigma > 0`` (exact, see
        :func:`per_agent_varsigma`).
    pair_xi : ndarray, shape (3,)
        The minimum of each pair of terms (``varsigma_k`` and ``1/varsigma_k``).
    scalar_varsigma : ndarray, shape (3,)
        The best ``varsigma_k`` common to every agent.
    scalar_xi : float
        ``min Xi`` over common ``varsigma_k`` (one value per k).
    scalar_pair_xi : ndarray, shape (3,)
        Per-pair minima with common values.
    """

    varsigma: np.ndarray
    xi: float
    pair_xi: np.ndarray
    scalar_varsigma: np.ndarray
    scalar_xi: float
    scalar_pair_xi: np.ndarray

    @property
    def feasible(self) -> bool:
        """True if per-agent ``varsigma`` can make ``Xi < 1``."""
        return self.xi < 1.0

    @property
    def scalar_feasible(self) -> bool:
        """True if common ``varsigma_k`` values can make ``Xi < 1``."""
        return self.scalar_xi < 1.0


def per_agent_varsigma(
    manipulators: Sequence[ManipulatorParams], Hbar: np.ndarray, gains: ControllerGains
) -> VarsigmaChoice:
    """Minimize Xi (39) over positive per-agent ``varsigma`` (closed form, exact).

    Each ``varsigma_k`` appears in exactly two terms of Xi, one increasing
    (``U_k(varsigma_k)``) and one decreasing (``max_i r_i / varsigma_k,i`` with
    ``r = mu / nu``), and the three pairs are independent, so
    ``min Xi = max_k min_{varsigma_k} max(U_k, max_i r_i / varsigma_k,i)``.
    For pair k, fix the decreasing term's value ``tau``: it needs
    ``varsigma_k,i >= r_i / tau`` for every i, and ``U_k`` is non-decreasing in
    every ``varsigma_k,i`` (for the graph term because
    ``lambda_M(diag(p) Hbar) = lambda_M(Hbar^{1/2} diag(p) Hbar^{1/2})`` is
    monotone in ``p``), so the smallest admissible choice ``varsigma_k = r / tau``
    is optimal and gives ``U_k = L_k / tau`` with

    * ``L_1 = lambda_M(mu nu^-1 c^-1 rho Hbar)``,
    * ``L_2 = max_i mu_i m_i / (nu_i k1_i)``,
    * ``L_3 = max_i mu_i Ih_i / (nu_i k2_i)``.

    ``max(tau, L_k / tau)`` is smallest at ``tau = sqrt(L_k)``: the pair's
    minimum is ``sqrt(L_k)`` and ``min Xi = sqrt(max_k L_k)``. We return
    ``varsigma_1 = r / sqrt(L_1)`` and, for the diagonal pairs, the choice that
    balances every agent's own two terms, ``varsigma_2,i = sqrt(r_i k1_i / m_i)``,
    ``varsigma_3,i = sqrt(r_i k2_i / Ih_i)`` (same pair minimum, and each agent
    gets its own best margin).

    With one value per ``varsigma_k`` common to all agents, pair k is
    ``max(varsigma a_k, b / varsigma)`` with ``b = max_i r_i`` and
    ``a_1 = lambda_M(c^-1 rho Hbar)``, ``a_2 = max(m/k1)``, ``a_3 = max(Ih/k2)``:
    best ``varsigma = sqrt(b / a_k)``, value ``sqrt(a_k b)``.

    Paper parameters with our default graph: per agent ``min Xi = 0.7268``
    (the graph pair binds; diagonal pairs 0.7211 and 0.6325), so Theorem 1's
    ``Xi < 1`` *can* be met; with common values the best is ``1.0198`` (pair 2:
    agent 1's ``m/k1 = 0.104`` against agents 2..6's ``mu/nu = 10``): no common
    ``varsigma`` satisfies it.

    Parameters
    ----------
    manipulators, Hbar, gains
        As for :func:`check_theorem1`.

    Returns
    -------
    VarsigmaChoice

    Long for its docstring: the terms of varsigma, each with its equation number.
    """
    a = _agent_arrays(manipulators)
    n = a["m"].size
    if gains.n_agents != n:
        raise ValueError(f"gains are for {gains.n_agents} agents, manipulators are {n}")
    H = _check_hbar(Hbar, n)
    r = gains.mu / gains.nu
    rho, c, m, Ih = a["rho"], a["c"], a["m"], a["Ih"]
    if np.any(c <= 0):
        raise ValueError("Xi is infinite without damping (some c = 0): no varsigma helps")
    L1 = float(_eig_diag_times_spd(r * rho / c, H)[-1])
    L2 = float(np.max(r * m / gains.k1))
    L3 = float(np.max(r * Ih / gains.k2))
    pair = np.sqrt([L1, L2, L3])
    vs = np.empty((3, n))
    vs[0] = r / pair[0]
    # balance each agent's own pair; an agent without payload (m_i = 0) has no k1 term and
    # only needs its decreasing term at the pair's minimum
    m_safe = np.where(m > 0, m, 1.0)
    vs[1] = np.where(m > 0, np.sqrt(r * gains.k1 / m_safe), r / max(pair[1], 1e-300))
    vs[2] = np.sqrt(r * gains.k2 / Ih)

    b = float(np.max(r))
    a_k = np.array(
        [
            float(_eig_diag_times_spd(rho / c, H)[-1]),
            float(np.max(m / gains.k1)),
            float(np.max(Ih / gains.k2)),
        ]
    )
    with np.errstate(divide="ignore"):
        scalar_vs = np.sqrt(b / a_k)
    scalar_pair = np.sqrt(a_k * b)
    for arr in (vs, pair, scalar_vs, scalar_pair):
        arr.setflags(write=False)
    return VarsigmaChoice(
        varsigma=vs,
        xi=float(pair.max()),
        pair_xi=pair,
        scalar_varsigma=scalar_vs,
        scalar_xi=float(scalar_pair.max()),
        scalar_pair_xi=scalar_pair,
    )
