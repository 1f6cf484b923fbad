"""The reference controller on the paper scenario (docs/model.md section 7), one run per fixture.

Default scenario: 6 agents, 20 s at dt = 1 ms, backlash, saturation,
disturbances and uncertainties all on. Every trajectory is computed once per
module (module-scoped fixtures) and shared by the tests. The thresholds are
the paper's claims where our implementation meets them; where it does not
(asymptotic convergence, the event counts) the tests assert what holds and
``docs/reference_controller.md`` reports the numbers (``benchmarks/reference_report.py``).
"""

from __future__ import annotations

import numpy as np
import pytest

from flexmas_env.analysis.rollout import rollout
from flexmas_env.analysis.trajectory import Trajectory
from flexmas_env.flexmas_v0 import parallel_env
from flexmas_env.physics.actuator import Actuator
from flexmas_env.reference import PaperETCController

H = np.array([25.0, 26.0])  # paper section 4: |beta1| < 25, |beta2| < 26

# Randomization of the robustness runs: initial angles, tip deflections, 10 % parameter
# spread, random disturbance phases (the env's keyword arguments).
ROBUST_ENV = {
    "init_angle": 0.5,
    "init_deflection": 0.05,
    "param_spread": 10.0,
    "randomize_disturbance_phase": True,
}
#: Robustness horizon [s]: covers the transient (every paper-scenario agent settles within
#: 1 s) with margin; the full 20 s runs are in benchmarks/reference_report.py.
ROBUST_HORIZON = 4.0
N_ROBUST = 20


def _run(trigger: str = "paper", variant: str = "faithful", **env_kwargs) -> Trajectory:
    env = parallel_env(terminate_on_violation=False, **env_kwargs)
    return rollout(env, PaperETCController(env, trigger=trigger, variant=variant), seed=0)


@pytest.fixture(scope="module")
def faithful() -> Trajectory:
    return _run("paper", "faithful")


@pytest.fixture(scope="module")
def practical() -> Trajectory:
    return _run("paper", "practical")


@pytest.fixture(scope="module")
def time_triggered() -> Trajectory:
    return _run("time", "faithful")


@pytest.fixture(scope="module")
def comparison() -> dict[str, Trajectory]:
    return {name: _run(name, "faithful") for name in ("etc-39", "etc-43")}


@pytest.fixture(scope="module")
def uncontrolled() -> Trajectory:
    env = parallel_env(terminate_on_violation=False)
    zero = {a: np.array([0.0, 0.0, -1.0, -1.0], dtype=np.float32) for a in env.possible_agents}
    return rollout(env, lambda obs: zero, seed=0)


def window(tr: Trajectory, a: np.ndarray, lo: float, hi: float = np.inf) -> np.ndarray:
    m = (tr.t >= lo) & (tr.t <= hi)
    return a[m]


def iae(tr: Trajectory) -> np.ndarray:
    """Integral of sum_i |alpha_i| per component (trapezoid), shape (2,)."""
    x = np.abs(tr.alpha).sum(axis=1)
    return 0.5 * (x[1:] + x[:-1]).sum(axis=0) * tr.sample_time


# --------------------------------------------------------------------------------------
# constraints (8), tracking (5), vibration
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["faithful", "practical"])
def test_output_constraints_hold_at_every_sample(name, request):
    tr = request.getfixturevalue(name)
    assert tr.n_steps == 20000 and tr.truncated and not tr.terminated
    assert np.all(np.abs(tr.beta[..., 0]) < H[0])
    assert np.all(np.abs(tr.beta[..., 1]) < H[1])
    assert np.all(tr.constraint_margin() > 0)


@pytest.mark.parametrize("name", ["faithful", "practical"])
def test_bipartite_tracking_within_two_seconds_and_stays(name, request):
    tr = request.getfixturevalue(name)
    # every agent goes to a_i theta_d and its tip to a_i l theta_d (paper: "before two
    # seconds"): inside 0.02 rad / 0.02 m from 2 s on, for good
    settle = tr.settling_time(0.02)
    assert np.all(settle <= 2.0), settle
    err = tr.tracking_error()
    assert window(tr, err, 2.0).max() <= 0.02
    # the signs: group {1, 2, 3} at +theta_d, group {4, 5, 6} at -theta_d
    np.testing.assert_array_equal(np.sign(tr.theta[-1]), tr.gauge)
    np.testing.assert_array_equal(np.sign(tr.x_tip[-1]), tr.gauge)


@pytest.mark.parametrize("name", ["faithful", "practical"])
def test_errors_and_vibration_decay_and_stay_small(name, request):
    """The transient decays and everything stays small; it does not converge to 0.

    The paper claims asymptotic convergence (Theorem 1). Under its persistent
    disturbances our runs settle into a forced response of a few millimetres
    whose envelope follows the disturbances' (``d2`` peaks again at t = 4 pi,
    where the angle error of agent 6 reaches about 0.01 rad), so only bounds
    and the decay of the transient are asserted (numbers in the doc).
    """
    tr = request.getfixturevalue(name)
    err = tr.tracking_error()
    assert window(tr, err, 5.0).max() < 0.015  # 1.5 cm, 0.015 rad after 5 s
    assert window(tr, err, 15.0).max() < 0.01  # 1 cm, 0.01 rad after 15 s
    y = tr.max_deflection
    assert y.max() > 0.1  # the saturated start bends the beams (about 0.3 m)
    assert window(tr, y, 2.0).max() < 0.05 * y.max()  # vibration suppressed after 2 s
    assert window(tr, y, 2.0).max() < 0.015  # < 1.5 cm after 2 s
    assert window(tr, y, 15.0).max() < 0.01  # < 1 cm after 15 s


def test_uncontrolled_case_1_does_not_track(uncontrolled, faithful):
    err = uncontrolled.tracking_error()
    # paper Figures 4-5: without control neither the tips nor the angles track
    assert window(uncontrolled, err, 15.0).min() > 0.1
    assert iae(uncontrolled).min() > 100 * iae(faithful).max()


def test_time_triggered_is_no_better_than_ten_percent(time_triggered, faithful, practical):
    assert time_triggered.event_counts.min() == 20000
    for etc in (faithful, practical):
        assert np.all(iae(time_triggered) <= 1.1 * iae(etc))
        assert np.all(iae(etc) <= 1.1 * iae(time_triggered))


def test_clipping_the_transmitted_command_does_not_change_u(faithful):
    """Replay the raw held commands and the clipped ones through the actuator: same ``u``."""
    env = parallel_env()
    raw = faithful.policy_held_command
    scale = env.action_scale
    assert np.abs(raw[:, :, 0]).max() > 10 * scale[0, 0]  # v1 is far beyond the scale
    clipped = np.clip(raw, -scale, scale)

    def replay(cmds):
        act = Actuator.from_params(env.scenario.actuators)
        return np.stack([act(cmds[k][None])[0].copy() for k in range(cmds.shape[0])])

    u_raw = replay(raw)
    np.testing.assert_array_equal(u_raw, replay(clipped))  # exactly: clipping changes nothing
    # the env's commands are the clipped ones through the float32 action: u agrees to that
    # rounding, and the env's recorded u is the replay of its commands exactly
    np.testing.assert_allclose(faithful.command, clipped, rtol=2e-7, atol=1e-12)
    np.testing.assert_array_equal(faithful.u, replay(faithful.command))
    np.testing.assert_allclose(faithful.u, u_raw, rtol=0, atol=1e-5)


# --------------------------------------------------------------------------------------
# events: Zeno statistics, Table 1
# --------------------------------------------------------------------------------------


def test_event_statistics_and_the_faithful_chattering(faithful, practical):
    ev_f, ev_p = faithful.events(), practical.events()
    for ev in (ev_f, ev_p):
        # every agent and input transmits at t = 0 and keeps transmitting
        assert np.all(ev["counts"] >= 100)
        # a sampled trigger's gaps are at least one sample by construction
        assert np.all(ev["min_interval"] >= 1e-3 - 1e-12)
    # the faithful trigger fires on consecutive samples for every agent (chattering)
    np.testing.assert_allclose(ev_f["min_interval"][:, 0], 1e-3)
    # the faithful variant chatters: s Dhat / (|s| + e^{-t}) becomes a relay (one-sample gaps)
    assert ev_f["one_sample_share_total"][0] > 0.3
    assert ev_f["max_rate"][0] > 0.1  # > 10 % of the samples on input 1 (paper: 1.045 %)
    # the practical variant (a floor on phi) removes the chattering and most events
    assert np.all(ev_p["one_sample_share_total"] < 0.01)
    assert ev_p["counts"][:, 0].sum() < ev_f["counts"][:, 0].sum() / 4
    assert ev_p["counts"][:, 1].sum() < ev_f["counts"][:, 1].sum()
    assert np.all(ev_p["max_rate"] < 0.1)


def test_table1_comparison_triggers(comparison, faithful):
    """The same controller with [39] and [43]: every run keeps the constraints and tracks.

    Summed over the network the paper's trigger transmits least on both inputs;
    Table 1's agent-1 ordering does not fully come out ([39] transmits less than
    the paper's trigger on agent 1's input 1, see the doc): only what holds is asserted.
    """
    for tr in comparison.values():
        assert not tr.terminated and np.all(tr.constraint_margin() > 0)
        assert np.all(tr.settling_time(0.02) <= 2.0)
        c = tr.event_counts
        assert np.all(c >= 1) and np.all(c < tr.n_steps)
    total = faithful.event_counts.sum(axis=0)
    for tr in comparison.values():
        assert np.all(total < tr.event_counts.sum(axis=0))
    # agent 1, input 2 (Table 1's second column): the paper's trigger transmits least
    assert all(faithful.event_counts[0, 1] < tr.event_counts[0, 1] for tr in comparison.values())


# --------------------------------------------------------------------------------------
# robustness
# --------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def robust_runs() -> list[Trajectory]:
    env = parallel_env(horizon=ROBUST_HORIZON, **ROBUST_ENV)  # terminates on a violation
    ctl = PaperETCController(env)
    return [rollout(env, ctl, seed=seed) for seed in range(N_ROBUST)]


def test_robustness_on_randomized_scenarios(robust_runs):
    held = [not tr.terminated and bool(np.all(tr.constraint_margin() > 0)) for tr in robust_runs]
    assert sum(held) == N_ROBUST, held
    for tr in robust_runs:
        # the randomization is in force: distinct initial angles and deflections
        assert np.abs(tr.theta[0]).max() > 0 and tr.max_deflection[0].max() > 0
        assert np.all(tr.settling_time(0.02) <= 2.0)
    starts = np.array([tr.theta[0] for tr in robust_runs])
    assert np.unique(starts.round(6), axis=0).shape[0] == N_ROBUST
