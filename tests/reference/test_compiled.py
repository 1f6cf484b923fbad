"""The controller's compiled kernels: NumPy's arithmetic, in NumPy's order, bit for bit.

The kernels (:mod:`flexmas_env.reference.compiled`) replaced some forty NumPy calls
per sample; the published closed-loop runs stay unchanged only if every sum is
evaluated as NumPy evaluated it. Checked here piece by piece against NumPy on
random data (``einsum``'s squared distances, ``add.reduce``'s pairwise sums, the
time functions of the gains), the shortcuts of the linear map against its full
eight-accumulator evaluation, the BLAS product to within rounding, and the
fused paper-trigger step against the law, the trigger object and the hold
called one after the other.
"""

from __future__ import annotations

import numpy as np
import pytest

from flexmas_env.flexmas_v0 import parallel_env
from flexmas_env.reference import CommandLaw, PaperDynamicETC, PaperETCController
from flexmas_env.reference import compiled as K
from flexmas_env.reference.gains import paper_trigger_params
from tests.reference.test_batched import ENV_KW, B, streams
from tests.reference.test_batched import K as N_SAMPLES


@pytest.fixture(scope="module")
def env():
    e = parallel_env(**ENV_KW)
    yield e
    e.close()


def test_pairwise_sum_and_dot_are_numpys_add_reduce():
    rng = np.random.default_rng(0)
    for n in list(range(1, 40)) + [64, 127, 128, 129, 200, 300]:
        X = rng.standard_normal((30, n)) * 10.0 ** rng.uniform(-6, 6, (30, n))
        Y = rng.standard_normal((30, n))
        want = np.add.reduce(X, axis=-1)
        got = np.array([K.pairwise_sum(np.ascontiguousarray(x)) for x in X])
        np.testing.assert_array_equal(got, want)
        want = np.add.reduce(X * Y, axis=-1)
        got = np.array([K.pairwise_dot(X[None], Y[None], 0, i) for i in range(30)])
        np.testing.assert_array_equal(got, want)


def _random_plan_case(rng, D: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-agent maps (3, 16, D) with 0-4 non-zero columns per row (some past 8 * (D // 8))."""
    Mlin = np.zeros((3, 16, D))
    for q in range(16):
        cols = rng.choice(D, size=rng.integers(0, 5), replace=False)
        Mlin[:, q, cols] = rng.standard_normal((3, cols.size))
    x = rng.standard_normal(D) * 10.0 ** rng.uniform(-4, 4, D)
    return Mlin, x


def test_linear_map_shortcuts_are_the_eight_accumulator_sum():
    """Rows of one chain, one or two columns take shortcuts: the same numbers as the
    full evaluation (kind 2), and the BLAS product's to within rounding."""
    rng = np.random.default_rng(1)
    lanes = np.empty(8)
    for D in (26, 30, 19, 8):
        for _ in range(50):
            Mlin, x = _random_plan_case(rng, D)
            plan = K.linear_plan(Mlin)
            full = plan.copy()
            full[:, 0] = 2
            for i in range(3):
                got = np.empty((1, 16))
                ref = np.empty((1, 16))
                K.linear_map(Mlin, i, plan, x, got, 0, lanes)
                K.linear_map(Mlin, i, full, x, ref, 0, lanes)
                np.testing.assert_array_equal(got, ref)
                np.testing.assert_allclose(got[0], Mlin[i] @ x, rtol=1e-12, atol=1e-300)
    assert set(K.linear_plan(CommandLaw(parallel_env())._Mlin)[:, 0]) <= {0, 1, 2, 3, 4}


def test_law_features_times_and_sums_are_numpys(env):
    """The squared RBF distances (``einsum``), ``phi``/``varrho`` (the gains' functions)
    and ``v`` from the linear map (``add.reduce`` of ``E . F``), per copy at their own
    times, against NumPy restated on the kernels' own linear map."""
    rec, _ = streams()
    law = CommandLaw(env)
    law.reset(B)
    g = law.gains
    for k in range(0, 120):
        obs = rec["obs"][k].copy()
        obs[:, :, env.observation_names.index("time")] += np.array([0.0, 0.5, 3.0])[:, None]
        law(obs)
        Xs = law._Xs
        dx = Xs[:, :, None, :] - law._Cs
        np.testing.assert_array_equal(
            law._d2, np.einsum("nmpk,nmpk->nmp", dx, dx) * law._neg_inv_b2
        )
        t = law._t_copy
        np.testing.assert_array_equal(np.repeat([g.phi(x) for x in t], 6), law._phi_row)
        rho = np.repeat([g.varrho(x) for x in t], 6)[:, None, None]
        np.testing.assert_array_equal(law._z, np.tile(law._neg_rate_dt, (B, 1, 1)) * rho)
        lin = law._lin
        c = law._arg  # after the call: the cosine of the barrier's argument
        v = lin[:, 2:4] + lin[:, 14:16] / (c * c)
        F = law._F
        s = lin[:, 0:2]
        np.testing.assert_array_equal(F[:, :, -1], s / (np.abs(s) + law._phi_row[:, None]))
        np.testing.assert_array_equal(law._v, v - np.add.reduce(law._E * F, axis=-1))
        law.advance()


class _Unfused(PaperDynamicETC):
    """The paper's trigger under another class: the controller calls it as an object."""


@pytest.mark.parametrize("g_max", [None, 50.0])
def test_fused_paper_step_equals_law_trigger_and_hold_in_turn(env, g_max):
    rec, restarts = streams()
    opts = {} if g_max is None else {"g_max": g_max}
    fused = PaperETCController(env, **opts)
    turn = PaperETCController(env, trigger=_Unfused(paper_trigger_params(6), g_max=g_max))
    assert fused._fused and not turn._fused
    for c in (fused, turn):
        c.reset_batch(B)
    for k in range(N_SAMPLES):
        if restarts[k].any():
            fused.reset_copies(restarts[k])
            turn.reset_copies(restarts[k])
        np.testing.assert_array_equal(fused.act(rec["obs"][k]), turn.act(rec["obs"][k]))
        for name in ("continuous_command", "held_command", "weights", "dhat", "trigger_internal"):
            np.testing.assert_array_equal(getattr(fused, name), getattr(turn, name))
    np.testing.assert_array_equal(fused.event_counts, turn.event_counts)
