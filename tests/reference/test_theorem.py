"""Theorem 1's conditions (39)-(40), (54)-(55) with the paper's parameters and our graph."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize

from flexmas_env.flexmas_v0 import parallel_env
from flexmas_env.physics.parameters import ManipulatorParams
from flexmas_env.reference.controller import PaperETCController
from flexmas_env.reference.gains import (
    CODESIGN,
    paper_alt_trigger_params,
    paper_gains,
    paper_trigger_params,
)
from flexmas_env.reference.interface import CODESIGN_OPTIONS
from flexmas_env.reference.paper_numbers import PAPER_THEOREM_NUMBERS
from flexmas_env.reference.theorem import (
    XI_TERM_NAMES,
    TheoremCheck,
    check_theorem1,
    per_agent_varsigma,
)

# --------------------------------------------------------------------------------------
# local helpers: docs/model.md sections 1 and 3 (independent of flexmas_env.network.graph)
# --------------------------------------------------------------------------------------

# (receiver i, sender j, sign) for agents 1..6; the leader is pinned to agent 1 only
EDGES = [(2, 1, +1), (4, 1, -1), (3, 2, +1), (5, 4, +1), (6, 3, -1), (6, 5, +1), (5, 2, -1)]
GAUGE = np.array([1, 1, 1, -1, -1, -1], dtype=float)


def default_hbar() -> tuple[np.ndarray, np.ndarray]:
    """Hbar and d of docs/model.md section 3's default graph."""
    n = 6
    W = np.zeros((n, n))
    for i, j, w in EDGES:
        W[i - 1, j - 1] = w
    L = np.diag(np.abs(W).sum(axis=1)) - W  # L_ii = sum_j |w_ij|, L_ij = -w_ij
    B0 = np.diag([1.0, 0, 0, 0, 0, 0])
    H = B0 + L
    A = np.diag(GAUGE)
    Hu = A @ H @ A
    d = np.linalg.solve(Hu.T, np.ones(n))
    D = np.diag(d)
    return H.T @ D + D @ H, d


def paper_manipulators() -> list[ManipulatorParams]:
    """Paper section 4: l = 1, EI = 2+0.01i, T = 10+0.02i, Ih = 0.1+0.01i, m = 2.5+0.1i, ..."""
    return [
        ManipulatorParams(
            l=1.0,
            EI=2.0 + 0.01 * i,
            T=10.0 + 0.02 * i,
            Ih=0.10 + 0.01 * i,
            m=2.5 + 0.1 * i,
            rho=0.1 + 0.01 * i,
            c=20.0,
            name=f"agent {i}",
        )
        for i in range(1, 7)
    ]


HBAR, D_VEC = default_hbar()
AGENTS = paper_manipulators()


def test_local_graph_matches_model_md():
    np.testing.assert_allclose(D_VEC, [6, 3.25, 1.5, 1.75, 0.75, 0.5], rtol=1e-14)
    eig = np.linalg.eigvalsh(HBAR)
    assert eig[0] == pytest.approx(1.34, abs=5e-3)
    assert eig[-1] == pytest.approx(13.81, abs=5e-3)
    beta0 = HBAR @ (-0.5 * GAUGE)  # alpha_2(0) = -a_i theta_d
    np.testing.assert_allclose(beta0, [-3.5, -0.5, -0.5, 0.5, 0.5, 0.5], atol=1e-12)


def test_local_graph_matches_graph_module_if_present():
    try:
        from flexmas_env.network.graph import paper_graph

        Hbar = np.asarray(paper_graph().Hbar)
    except Exception as exc:  # another engineer's module, maybe not there yet
        pytest.skip(f"flexmas_env.network.graph.paper_graph unavailable: {exc}")
    np.testing.assert_allclose(Hbar, HBAR, atol=1e-12)


# --------------------------------------------------------------------------------------
# every varsigma = 12.5 (paper section 4)
# --------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def chk_first() -> TheoremCheck:
    return check_theorem1(AGENTS, HBAR, paper_gains(), paper_trigger_params())


@pytest.fixture(scope="module")
def chk_alt() -> TheoremCheck:
    return check_theorem1(AGENTS, HBAR, paper_gains(), paper_alt_trigger_params())


def test_xi_terms_with_varsigma_12_5(chk_first):
    t = chk_first.xi_terms
    assert tuple(t) == XI_TERM_NAMES
    # graph term: 12.5 * lambda_M(rho Hbar) / 20 (the paper prints 0.9762)
    assert t["varsigma1*c^-1*rho*Hbar"] == pytest.approx(0.97256, abs=1e-5)
    assert t["varsigma1^-1*mu*nu^-1"] == pytest.approx(10 / 12.5)  # max mu/nu = 20/2
    assert t["varsigma2*M*K1^-1"] == pytest.approx(12.5 * 2.6 / 25)  # agent 1 = 1.3
    assert t["varsigma2^-1*mu*nu^-1"] == pytest.approx(0.8)
    assert t["varsigma3*Ih*K2^-1"] == pytest.approx(12.5 * 0.11 / 2)  # agent 1 = 0.6875
    assert t["varsigma3^-1*mu*nu^-1"] == pytest.approx(0.8)
    assert chk_first.xi == pytest.approx(1.3)
    assert chk_first.xi_argmax == "varsigma2*M*K1^-1"
    assert chk_first.xi_term_agents["varsigma2*M*K1^-1"] == 1
    assert chk_first.xi_term_agents["varsigma1*c^-1*rho*Hbar"] is None
    assert chk_first.holds["Xi"] is False
    np.testing.assert_array_equal(chk_first.varsigma, 12.5)


def test_graph_term_equals_max_real_eigenvalue_of_the_product(chk_first):
    rho = np.array([a.rho for a in AGENTS])
    prod = 12.5 * np.diag(rho / 20.0) @ HBAR  # non-symmetric
    ev = np.linalg.eigvals(prod)
    np.testing.assert_allclose(ev.imag, 0.0, atol=1e-12)
    assert chk_first.xi_terms[XI_TERM_NAMES[0]] == pytest.approx(ev.real.max(), rel=1e-12)


def test_conditions_54_55a(chk_first):
    # (54a): lambda_m(mu c) = 200, lambda_M(mu rho Hbar) = 21.13; paper prints 18.7550
    assert chk_first.lambda_min_mu_c == pytest.approx(200.0)
    assert chk_first.lambda_max_mu_rho_hbar == pytest.approx(21.1324, abs=1e-4)
    assert chk_first.cond_54a == pytest.approx(178.8676, abs=1e-4)
    # (54b): min(2*25 - 10*2.6, 2*100 - 20*(2.5+0.1 i)) = 24, as printed
    assert chk_first.cond_54b == pytest.approx(24.0)
    # (55a): 2*2 - 10*0.11 = 2.9 (paper prints 2.8)
    assert chk_first.cond_55a == pytest.approx(2.9)
    for key in ("54a", "54b", "55a"):
        assert chk_first.holds[key] is True
    # (52)'s Hbar-weighted versions have the same sign (Sylvester)
    assert chk_first.cond_52_k1_hbar > 0 and chk_first.cond_52_k2_hbar > 0


def test_condition_55_first_trigger_set_fails_at_agent1_input1(chk_first):
    c = chk_first.cond_55b
    assert c.shape == (6, 2)
    assert c[0, 0] == pytest.approx(7.5 - 2 * 5 - 0.5)  # = -3
    np.testing.assert_allclose(chk_first.cond_55b_min, [-3.0, 3.7])
    assert chk_first.cond_55b_failing == ((1, 1),)
    assert chk_first.holds["55b"] is False
    np.testing.assert_allclose(chk_first.cond_55c_min, [1.5, 0.5])  # = the paper's printed pair
    assert chk_first.cond_55c_failing == ()
    assert chk_first.holds["55c"] is True
    assert not chk_first.all_hold


def test_condition_55_second_trigger_set_holds(chk_alt):
    np.testing.assert_allclose(chk_alt.cond_55b_min, [7.5 - 5 * 1 - 0.5, 5 - 1.5 * 0.6 - 0.5])
    np.testing.assert_allclose(chk_alt.cond_55b_min, [2.0, 3.6])  # paper prints min{4.5, 3.7}
    assert chk_alt.cond_55b_failing == ()
    np.testing.assert_allclose(chk_alt.cond_55c_min, [4.5, 1.0])
    assert chk_alt.holds["55b"] and chk_alt.holds["55c"]
    # Xi is independent of the trigger set and still fails
    assert chk_alt.xi == pytest.approx(1.3)
    assert chk_alt.holds == {
        "Xi": False,
        "54a": True,
        "54b": True,
        "55a": True,
        "55b": True,
        "55c": True,
    }


def test_paper_numbers_do_not_follow_from_its_parameters(chk_first):
    p = PAPER_THEOREM_NUMBERS
    assert chk_first.cond_54a == pytest.approx(10 * p["54a"], rel=0.05)  # 178.9 vs 18.755
    assert chk_first.cond_54b == p["54b"]
    assert chk_first.cond_55a != pytest.approx(p["55a"])


def test_markdown_table(chk_first):
    md = chk_first.to_markdown()
    lines = md.splitlines()
    assert lines[0] == "| condition | ours | paper's printed value | holds |"
    assert all(line.startswith("|") and line.endswith("|") for line in lines)
    assert "0.9762" in md and "18.755" in md and "178.87" in md
    assert "fails at (agent, input) (1, 1)" in md
    assert "**no**" in md
    for name in XI_TERM_NAMES:
        assert name in md


# --------------------------------------------------------------------------------------
# per-agent varsigma
# --------------------------------------------------------------------------------------


def _xi(vs: np.ndarray) -> float:
    return check_theorem1(AGENTS, HBAR, paper_gains(), paper_alt_trigger_params(), vs).xi


def test_per_agent_varsigma_brings_xi_below_one():
    best = per_agent_varsigma(AGENTS, HBAR, paper_gains())
    assert best.varsigma.shape == (3, 6)
    assert best.xi == pytest.approx(0.72685, abs=1e-5)
    np.testing.assert_allclose(best.pair_xi, [0.72685, np.sqrt(0.52), np.sqrt(0.4)], atol=1e-5)
    assert best.feasible
    chk = check_theorem1(
        AGENTS, HBAR, paper_gains(), paper_alt_trigger_params(), varsigma=best.varsigma
    )
    assert chk.xi == pytest.approx(best.xi, rel=1e-12)
    assert chk.holds["Xi"]
    assert chk.all_hold  # with the second trigger set every condition of Theorem 1 holds
    md = chk.to_markdown()
    assert "per agent" in md
    # the default trigger set still fails (55b), whatever varsigma
    chk1 = check_theorem1(AGENTS, HBAR, paper_gains(), paper_trigger_params(), best.varsigma)
    assert chk1.holds["Xi"] and not chk1.holds["55b"]


def test_no_common_varsigma_brings_xi_below_one():
    best = per_agent_varsigma(AGENTS, HBAR, paper_gains())
    # pair 2 with common values: sqrt(max(m/k1) * max(mu/nu)) = sqrt(0.104 * 10)
    assert best.scalar_pair_xi[1] == pytest.approx(np.sqrt(1.04))
    assert best.scalar_xi == pytest.approx(1.0198, abs=1e-4)
    assert not best.scalar_feasible
    assert _xi(np.broadcast_to(best.scalar_varsigma[:, None], (3, 6))) == pytest.approx(
        best.scalar_xi, rel=1e-12
    )
    # a scan over one common varsigma for all three never gets below 1
    assert min(_xi([v, v, v]) for v in np.linspace(5.0, 20.0, 301)) > 1.0


def test_closed_form_is_not_beaten_by_numerical_search():
    best = per_agent_varsigma(AGENTS, HBAR, paper_gains())
    rng = np.random.default_rng(0)

    def obj(z: np.ndarray) -> float:
        return _xi(np.exp(z).reshape(3, 6))

    found = []
    for _ in range(4):
        z0 = np.log(12.5) + rng.normal(0.0, 0.3, 18)
        res = minimize(obj, z0, method="Nelder-Mead", options={"maxiter": 4000, "xatol": 1e-6})
        found.append(res.fun)
        assert res.fun >= best.xi - 1e-9
    # the search gets reasonably close to the bound (it is a non-smooth max)
    assert min(found) < 0.80


def test_per_agent_varsigma_optimum_is_local_in_every_direction():
    best = per_agent_varsigma(AGENTS, HBAR, paper_gains())
    rng = np.random.default_rng(5)
    for _ in range(200):
        pert = np.exp(rng.normal(0.0, 0.05, (3, 6)))
        assert _xi(best.varsigma * pert) >= best.xi - 1e-12


# --------------------------------------------------------------------------------------
# validation
# --------------------------------------------------------------------------------------


def test_input_validation():
    g, p = paper_gains(), paper_trigger_params()
    with pytest.raises(ValueError, match="symmetric"):
        check_theorem1(AGENTS, HBAR + np.triu(np.ones((6, 6)), 1), g, p)
    with pytest.raises(ValueError, match="positive definite"):
        check_theorem1(AGENTS, -HBAR, g, p)
    with pytest.raises(ValueError, match="shape"):
        check_theorem1(AGENTS, HBAR[:5, :5], g, p)
    with pytest.raises(ValueError, match="agents"):
        check_theorem1(AGENTS[:5], HBAR[:5, :5], g, p)
    with pytest.raises(ValueError, match="varsigma"):
        check_theorem1(AGENTS, HBAR, g, p, varsigma=(1.0, 2.0))
    with pytest.raises(ValueError, match="varsigma2"):
        check_theorem1(AGENTS, HBAR, g, p, varsigma=(1.0, -2.0, 1.0))
    with pytest.raises(ValueError, match="varsigma3"):
        check_theorem1(AGENTS, HBAR, g, p, varsigma=(1.0, 1.0, np.ones(5)))


def test_per_agent_varsigma_arrays_accepted():
    vs = (np.full(6, 12.5), 12.5, np.full(6, 12.5))
    chk = check_theorem1(AGENTS, HBAR, paper_gains(), paper_trigger_params(), varsigma=vs)
    assert chk.xi == pytest.approx(1.3)


# --------------------------------------------------------------------------------------
# the co-design's gains (flexmas_env.reference.gains.CODESIGN), docs/reference_controller.md
# --------------------------------------------------------------------------------------


def _scaled_gains(k_scale, kappa_scale=(1.0, 1.0)):
    g = paper_gains()
    return g.replace(k=g.k * np.asarray(k_scale), kappa=g.kappa * np.asarray(kappa_scale))


def test_theorem1_with_the_codesign_gains():
    """k x 0.25: (54b), (55a) and Xi < 1 fail, also with the best per-agent varsigma."""
    assert CODESIGN.k_scale == (0.25, 0.25) and CODESIGN.kappa_scale == (1.0, 1.0)
    g = _scaled_gains(CODESIGN.k_scale, CODESIGN.kappa_scale)
    in_force = PaperETCController(parallel_env(), options=CODESIGN_OPTIONS).gains
    np.testing.assert_array_equal(in_force.k, g.k)  # the gains the policy runs with
    chk = check_theorem1(AGENTS, HBAR, g, paper_alt_trigger_params())
    assert chk.xi == pytest.approx(12.5 * 2.6 / 6.25)  # varsigma2 m_1 / (0.25 k1_1) = 5.2
    assert chk.cond_54a == pytest.approx(178.8676, abs=1e-4)  # k does not enter (54a)
    assert chk.cond_54b == pytest.approx(2 * 6.25 - 10 * 2.6)  # agent 1: -13.5
    assert chk.cond_55a == pytest.approx(2 * 1.0 - 20 * 0.16)  # agent 6: -1.2
    assert {k for k, v in chk.holds.items() if not v} == {"Xi", "54b", "55a"}
    best = per_agent_varsigma(AGENTS, HBAR, g)
    assert best.xi == pytest.approx(np.sqrt(0.52 / 0.25))  # pair 2: 1.4422
    assert not best.feasible


def test_theorem1_k_conditions_need_k_scale_above_0_52():
    """(54b) binds at agent 1 (2 * 25 s = 10 * 2.6); Xi's pair 2 is sqrt(0.52 / s)."""
    for s, ok in ((0.53, True), (0.52, False), (0.5, False)):
        g = _scaled_gains((s, s))
        best = per_agent_varsigma(AGENTS, HBAR, g)
        chk = check_theorem1(AGENTS, HBAR, g, paper_alt_trigger_params(), varsigma=best.varsigma)
        assert chk.all_hold is ok, s
        assert (chk.cond_54b >= 0) is (s >= 0.52)
