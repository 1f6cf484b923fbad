"""The batched engine and the per-copy simulator: clocks, masked resets, parameters, forces."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import flexmas_env
from flexmas_env import NetworkSimulator, paper_scenario
from flexmas_env.core.engine import NetworkEngine
from flexmas_env.core.env_config import make_config
from flexmas_env.core.initial_states import draw_episode
from flexmas_env.physics.disturbances import FunctionUncertainty

RANDOMIZED = dict(
    init_angle=0.2, init_deflection=0.01, param_spread=10.0, randomize_disturbance_phase=True
)


def spread_params(sc, factor):
    return tuple(
        dataclasses.replace(p, EI=p.EI * factor, rho=p.rho * factor) for p in sc.manipulators
    )


def test_masked_reset_restarts_only_the_selected_copies():
    sc = paper_scenario()
    sim = NetworkSimulator(sc, batch_size=3)
    v = np.full((3, 6, 2), 2.0)
    for _ in range(5):
        sim.step(v)
    z_before = sim.z.copy()
    sim.reset(mask=np.array([False, True, False]))
    np.testing.assert_array_equal(sim.z[[0, 2]], z_before[[0, 2]])
    assert np.all(sim.z[1] == 0) and np.all(sim.actuator.tau[1] == 0)
    np.testing.assert_array_equal(sim.step_counts, [5, 0, 5])
    with pytest.raises(RuntimeError, match="own clocks"):
        _ = sim.t
    np.testing.assert_allclose(sim.times, [5e-3, 0.0, 5e-3])


def test_per_copy_parameters_equal_a_simulator_built_with_them():
    sc = paper_scenario()
    varied = spread_params(sc, 1.07)
    sim = NetworkSimulator(sc, batch_size=2)
    sim.set_parameters(np.array([False, True]), [varied])
    own = NetworkSimulator(dataclasses.replace(sc, manipulators=varied))
    base = NetworkSimulator(sc)
    z0 = sim.state_from_profile(0.1, 0.0)
    for s in (sim, own, base):
        s.reset(z0[:1] if s is not sim else z0)
    v = np.full((2, 6, 2), 1.5)
    for _ in range(50):
        sim.step(v)
        own.step(v[:1])
        base.step(v[:1])
    np.testing.assert_allclose(sim.z[1], own.z[0], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(sim.z[0], base.z[0], rtol=1e-12, atol=1e-15)
    # the energies use each copy's own parameters
    np.testing.assert_allclose(sim.energy()[1], own.energy()[0], rtol=1e-10)
    np.testing.assert_allclose(sim.vibration_energy()[1], own.vibration_energy()[0], rtol=1e-10)
    np.testing.assert_allclose(sim.dissipation_rate()[1], own.dissipation_rate()[0], rtol=1e-10)
    assert sim.copy_parameters(1) == varied and sim.copy_parameters(0) == sc.manipulators
    with pytest.raises(ValueError, match="'l'"):
        sim.set_parameters(None, [[dataclasses.replace(p, l=2.0) for p in sc.manipulators]] * 2)


def test_user_functions_of_a_scalar_time_get_each_copys_time():
    """The slower path: a user's d(t) and fn(signals, t) called once per distinct time."""
    calls = []

    def d(t):
        calls.append(t)
        return np.full((6, 2), np.sin(3.0 * t))

    def f(signals, t):
        return 0.01 * np.cos(t) * signals[..., :2]

    sc = dataclasses.replace(
        paper_scenario(), disturbance=d, uncertainty=FunctionUncertainty(fn=f, n_agents=6)
    )
    kw = dict(scenario=sc, max_cycles=7, frame_skip=2)
    v = flexmas_env.vector_env(2, **kw)
    singles = [flexmas_env.parallel_env(**kw) for _ in range(2)]
    v.reset_arrays(seed=0)
    for e in singles:
        e.reset(seed=0)
    v.step_arrays(np.zeros((2, 6, 4)))
    for e in singles:
        e.step({a: np.zeros(4) for a in e.possible_agents})
    v.engine.reset(mask=np.array([True, False]))  # copy 0 restarts: the clocks now differ
    singles[0].reset()
    rng = np.random.default_rng(0)
    calls.clear()
    for _ in range(4):
        A = rng.uniform(-1, 1, (2, 6, 4))
        n0 = len(calls)
        v.step_arrays(A)
        assert len(calls) - n0 == 2 * 2  # frame_skip 2, two distinct clocks: one call each
        assert len(set(calls[n0:])) == 4
        for k, e in enumerate(singles):
            if e.agents:
                e.step({a: A[k, i] for i, a in enumerate(e.possible_agents)})
        for k, e in enumerate(singles):
            z1, z2 = v.simulator.z[k], e.simulator.z[0]
            assert np.abs(z1 - z2).max() <= 1e-12 * np.abs(z2).max()


def test_draw_episode_is_a_pure_function_of_the_generator():
    cfg = make_config(init_angle=0.2, init_deflection=0.01, param_spread=10.0,
                      randomize_disturbance_phase=True)  # fmt: skip
    d1 = draw_episode(np.random.default_rng(5), cfg)
    d2 = draw_episode(np.random.default_rng(5), cfg)
    assert d1.manipulators == d2.manipulators
    for a, b in ((d1.phase, d2.phase), (d1.theta, d2.theta), (d1.amplitude, d2.amplitude)):
        np.testing.assert_array_equal(a, b)
    off = draw_episode(np.random.default_rng(5), make_config())
    assert off.manipulators is off.phase is off.theta is off.amplitude is None


def test_cost_bounds_follow_from_the_constraints_and_clip_states_beyond_them():
    """alpha bounded through (8) (|alpha_i| <= sum_j |Hbar^-1|_ij h), E_vib by its constant;
    a state beyond the bounds costs exactly the bound, finite, and a NaN state too."""
    from flexmas_env.core.reward import VIBRATION_RATE_BOUND

    eng = NetworkEngine(make_config(terminate_on_violation=False), 3)
    Hinv = np.linalg.inv(np.asarray(paper_scenario().graph.Hbar, dtype=float))
    expect = np.abs(Hinv).sum(axis=1)[:, None] * np.array([25.0, 26.0])
    np.testing.assert_allclose(np.sqrt(eng.cost_bounds[:, :2] / eng.sample_time), expect)
    assert np.all(eng.cost_bounds[:, 2] == VIBRATION_RATE_BOUND * eng.sample_time)
    # |beta_i| = h for the whole network reached exactly: alpha = Hbar^-1 (h, ..., h) stays inside
    assert np.all(np.abs(Hinv @ np.full(6, 25.0)) <= expect[:, 0] + 1e-12)
    eng.reset()
    sim = eng.sim
    z = np.zeros((3, 6, sim.n_state))
    z[1, :, 0] = 100.0  # copy 1: every hub at 100 rad, alpha2 far beyond its bound
    z[2, 3, 2] = np.nan  # copy 2: a NaN node
    sim._buf[..., : sim.n_state] = z.transpose(1, 0, 2)
    sim._buf[..., sim.n_state + 2 :] = np.einsum(
        "nks,nbs->nbk", sim._signal_maps, sim._buf[..., : sim.n_state]
    )
    eng._prev_rate[...] = eng._rates()  # what a reset starts the sums from
    _, rew, _, _, info = eng.step(np.zeros((3, 6, 4)))
    assert np.all(np.isfinite(rew))
    np.testing.assert_array_equal(info["cost_alpha2"][1], eng.cost_bounds[:, 1])
    assert info["cost_vibration"][2, 3] == eng.cost_bounds[3, 2]  # NaN -> the bound
    assert np.all(info["cost_alpha2"][0] < eng.cost_bounds[:, 1])  # copy 0: inside, raw


#: The pinned return of :func:`test_rewards_inside_the_bounds_are_unchanged` and its
#: tolerance. The return sums 6,000 rewards of a closed loop; the BLAS and the CPU choose
#: the summation order of the matrix products, so two CPUs differ in the last digits: one
#: machine gave -4.6096846675306615 (the pin until 0.2.0), this machine and an AMD one
#: -4.609684667529532, 1.1e-12 apart (2.4e-13 relative, about 1,300 ulps of the result).
#: The tolerance is 8x that spread. It guards the rewards' meaning (a changed term or
#: bound moves the return by far more); a reordering of the arithmetic (the band sum of
#: issue 16 moved the pin by 2.7e-14) is below it and is caught by the bit-for-bit tests
#: that compare two runs on one machine.
PINNED_RETURN = -4.609684667529532
PINNED_RETURN_RTOL = 2e-12


def _controlled_return() -> float:
    from flexmas_env.reference import PaperETCController

    env = flexmas_env.vector_env(2, horizon=0.5, **{**RANDOMIZED, "param_spread": 0.0})
    ctl = PaperETCController(env, trigger="paper", variant="practical")
    ctl.reset_batch(2)
    obs, _ = env.reset_arrays(seed=[3, 4])
    R = np.zeros((2, 6))
    for _ in range(500):
        obs, r, _, _, _ = env.step_arrays(ctl.act(obs))
        R += r
    return float(R.sum())


def test_rewards_inside_the_bounds_are_unchanged():
    """The return of a controlled run: bit for bit on a rerun on this machine, and the value
    pinned on other machines within the tolerance stated at :data:`PINNED_RETURN_RTOL`."""
    first = _controlled_return()
    assert _controlled_return() == first
    assert first == pytest.approx(PINNED_RETURN, rel=PINNED_RETURN_RTOL, abs=0.0)


def test_a_broken_constraint_ends_with_the_penalty_of_the_remaining_steps():
    """The terminating step costs its own (bounded) cost plus the remaining steps times the
    largest step cost, so ending early never pays: the terminated return is below the
    return of the same run going on to the horizon."""
    sc = dataclasses.replace(paper_scenario(), h_lo=(4.0, 4.0), h_hi=(4.0, 4.0))
    kw = dict(scenario=sc, init_angle=0.3, frame_skip=50)
    eng = NetworkEngine(make_config(**kw), 1)
    cont = NetworkEngine(make_config(terminate_on_violation=False, **kw), 1)
    eng.reset([4])
    cont.reset([4])
    total = np.zeros(6)
    for k in range(1, eng.max_cycles + 1):
        _, rew, term, _, info = eng.step(np.zeros((1, 6, 4)))
        _, rew_c, _, _, info_c = cont.step(np.zeros((1, 6, 4)))
        total += rew[0]
        if term[0]:
            break
    assert term[0] and info["termination_reason"][0] == 1  # constraint_violation
    left = eng.max_cycles - k
    assert left > 0
    np.testing.assert_allclose(rew[0], rew_c[0] - left * eng.step_penalty, rtol=1e-12)
    assert np.all(np.isfinite(rew)) and not info["observation_clipped"][0]
    total_c = total - rew[0] + rew_c[0]
    for _ in range(left):
        _, rew_c, _, _, _ = cont.step(np.zeros((1, 6, 4)))
        total_c += rew_c[0]
    assert np.all(total < total_c)  # ending early never pays
    assert eng.terminal_penalty == eng.step_penalty.max() * (eng.max_cycles - 1)


def test_step_refuses_bad_actions_naming_the_copy_and_agent():
    eng = NetworkEngine(make_config(), 2)
    eng.reset()
    A = np.zeros((2, 6, 4))
    A[1, 2, 0] = np.nan
    with pytest.raises(ValueError, match="copy 1, manipulator_3"):
        eng.step(A)
    with pytest.raises(ValueError, match="shape"):
        eng.step(np.zeros((2, 6, 3)))
    with pytest.raises(ValueError, match="real array"):
        eng.step(np.zeros((2, 6, 4), dtype=complex))


def test_the_state_bound_check_catches_one_interior_node_in_a_batch():
    """The cheap energy bound must not hide a single node outside its bound (nor a NaN)."""
    eng = NetworkEngine(make_config(terminate_on_violation=False), 3)
    eng.reset()
    sim = eng.sim
    n = sim.n_segments
    z = np.zeros((3, 6, sim.n_state))
    z[1, 2, n // 2] = 1.01 * eng.zlim[n // 2]  # copy 1, agent 3, an interior y node
    z[2, 4, n + 2 + n // 3] = np.nan  # copy 2, agent 5, an interior yd node
    sim._buf[..., : sim.n_state] = z.transpose(1, 0, 2)
    eng._rates()
    np.testing.assert_array_equal(eng._copies_ok()[2], [True, False, False])


def _expm_counter(monkeypatch):
    """Count the matrices whose exponential the simulator computes."""
    from flexmas_env.physics import step_blocks

    count = [0]
    real = step_blocks.expm

    def counting(a):
        count[0] += 1 if np.ndim(a) == 2 else len(a)
        return real(a)

    monkeypatch.setattr(step_blocks, "expm", counting)
    return count


def test_the_block_store_holds_each_block_once(monkeypatch):
    """Per-copy blocks live in one (N, B, S + 2, X) array, nowhere else: no cache entry per
    copy, no other array of the store's size; each slot is its copy's block."""
    from flexmas_env.physics.step_blocks import STEP_CACHE, step_blocks

    env = flexmas_env.vector_env(5, **RANDOMIZED)
    cached = len(STEP_CACHE)
    count = _expm_counter(monkeypatch)
    env.reset(seed=3)
    sim = env.simulator
    N, B = sim.n_agents, sim.batch_size
    store = sim._Gc
    assert store.shape == (N, B, *sim._G.shape[1:])
    assert len(STEP_CACHE) == cached  # no per-copy entry
    assert count[0] == N * B  # one exponential per (distinct) copy-agent
    arrays = {k: v for k, v in vars(sim).items() if isinstance(v, np.ndarray)}
    big = [k for k, v in arrays.items() if v.nbytes >= store.nbytes]
    assert big == ["_Gc"]
    for b in range(B):
        for i, p in enumerate(sim.copy_parameters(b)):
            own = step_blocks([p], sim.n_segments, sim.dt, sim._gains[i])[0]
            np.testing.assert_array_equal(store[i, b], own)


def test_building_the_store_makes_no_full_size_temporary():
    import tracemalloc

    sc = paper_scenario()
    sim = NetworkSimulator(sc, batch_size=96)
    rng = np.random.default_rng(1)
    params = [[dataclasses.replace(p, EI=p.EI * rng.uniform(0.9, 1.1)) for p in sc.manipulators]
              for _ in range(96)]  # fmt: skip
    tracemalloc.start()
    try:
        sim.set_parameters(None, params)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    store = sim._Gc.nbytes
    assert peak < store + 0.15 * store + 2**20  # the store, one batch of temporaries


def test_unchanged_and_repeated_parameters_compute_no_new_exponential(monkeypatch):
    env = flexmas_env.vector_env(4, **RANDOMIZED)
    env.reset(seed=0)
    sim = env.simulator
    before = sim._Gc.copy()
    count = _expm_counter(monkeypatch)
    env.reset(seed=0)  # the same seeds: the same parameters
    assert count[0] == 0
    np.testing.assert_array_equal(sim._Gc, before)
    mask = np.array([False, True, False, True])
    env.engine.reset([11, 12], mask=mask)  # two copies redraw theirs
    assert count[0] == 2 * sim.n_agents
    np.testing.assert_array_equal(sim._Gc[:, [0, 2]], before[:, [0, 2]])
    same = [sim.copy_parameters(1)] * 4  # one set for every copy: computed once per agent
    sim.set_parameters(None, [list(ps) for ps in same])
    assert count[0] == 3 * sim.n_agents  # one computation per agent for the three copies
    for b in range(4):
        np.testing.assert_array_equal(sim._Gc[:, b], sim._Gc[:, 1])
    sim.set_parameters(None, None)  # the scenario's again: the shared blocks
    np.testing.assert_array_equal(sim._Gc, np.broadcast_to(sim._G[:, None], sim._Gc.shape))
    assert sim.copy_parameters(2) == tuple(sim.scenario.manipulators)


def test_parameter_arrays_equal_parameter_objects():
    from flexmas_env.physics.step_blocks import PARAMETER_FIELDS

    sc = paper_scenario()
    varied = spread_params(sc, 1.05)
    a, b = NetworkSimulator(sc, batch_size=2), NetworkSimulator(sc, batch_size=2)
    a.set_parameters(np.array([False, True]), [varied])
    values = np.array([[getattr(p, f) for f in PARAMETER_FIELDS] for p in varied])
    b.set_parameters(np.array([False, True]), values[None])
    np.testing.assert_array_equal(a._Gc, b._Gc)
    assert b.copy_parameters(1) == varied
    bad = values.copy()
    bad[2, PARAMETER_FIELDS.index("EI")] = -1.0
    with pytest.raises(ValueError, match="manipulator_3: field 'EI'"):
        b.set_parameters(np.array([True, False]), bad[None])
