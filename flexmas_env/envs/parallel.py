r"""Networked flexible-link manipulators: a PettingZoo parallel environment.

## Description

``N`` flexible-link manipulators (Euler-Bernoulli beams clamped to rotating
hubs, a payload at each tip) must reach *bipartite consensus* with a leader
over a signed communication digraph: the agents of one group turn to the
leader's angle ``theta_d``, those of the other group to ``-theta_d``
(``a_i theta_d`` with the graph's gauge ``a_i = +-1``), with the beams'
vibration suppressed. Each agent acts at the boundary only: a force at its tip
and a torque at its hub, through an actuator with backlash and saturation,
under external disturbances and modelling uncertainties. It also decides when
to *communicate*: a new command reaches the actuator only when the agent
transmits it (a trigger), otherwise the actuator keeps the last command it
received. These are the two decisions of the event-triggered boundary
controller of "Asymptotical event-based input-output constrained boundary
control of flexible manipulator agents under a signed digraph"
(``docs/model.md`` has the model, sections 1-6).

The physics is the exact zero-order-hold step of an energy-consistent
finite-difference model (:mod:`flexmas_env.core.simulator`): stable at any ``dt``
and grid. This class is a thin ``B = 1`` adapter (agent names, dicts,
PettingZoo semantics) on the batched :class:`flexmas_env.core.engine.NetworkEngine`,
the one place where a step happens; :func:`flexmas_env.vector_env` is the
batched front on the same engine. ``env.reset_arrays`` and ``env.step_arrays``
are the same reset and step on the engine's arrays of its one copy (observations
``(1, N, D)``, actions ``(1, N, 4)``, the infos as the vector env's arrays), for
policies that act on batches; the dicts are a view on them.

## Action Space

Per agent ``Box(-1, 1, (4,), float32)``:

| Num | Action    | Meaning                                                           |
|-----|-----------|-------------------------------------------------------------------|
| 0   | command 1 | tip force command ``v1 = action[0] * action_scale[i, 0]`` [N]     |
| 1   | command 2 | hub torque command ``v2 = action[1] * action_scale[i, 1]`` [N m]  |
| 2   | transmit 1| ``> 0``: send ``v1`` to actuator 1 (one trigger); else keep its last command |
| 3   | transmit 2| ``> 0``: send ``v2`` to actuator 2; else keep its last command    |

``env.action_scale`` (N, 2) is 1.25 times the largest ``|end|`` of the
actuator's unsaturated command range ``[uL/p + Bl, uR/p + Br]`` (commands
beyond it only saturate): 21.083 N and 25.25 N m on the paper scenario, so
``[-1, 1]`` covers the whole useful range with 25 % margin. **Commands are
clipped to the action space**: values outside ``[-1, 1]`` are clipped to it
(this is the only clipping). NaN or infinite values, a wrong shape, a missing
or an unknown agent raise a ``ValueError`` naming the agent. The command is
held over the ``frame_skip`` physics steps of one env step; before the first
trigger an actuator's command is 0. Triggers are counted per agent and input
(``env.trigger_counts``).

## Observation Space

Per agent ``Box(low, high, (n_obs,), float32)``, ``n_obs = 26`` (boundary mode)
or ``26 + n_segments`` (profile mode). Entry ``k`` is ``raw[k] / scale[k]``;
``env.observation_names``, ``env.observation_scale`` and
``env.unscale_observation(obs)`` give the names, the scales and the raw values
back. ``l`` is the link length (largest over agents), ``h_m = max(h_lo_m, h_hi_m)``
the output-constraint magnitude (8), ``lam = lambda_max(Hbar)``, ``S_m`` the largest
action scale of input m, ``T = 20 s`` the fixed time scale (``TIME_SCALE``: not the
horizon, so short training episodes and 20 s evaluations observe the same times; a
horizon of up to 1000 T = 20000 s keeps the times in bounds); numbers for the
paper scenario. Bounds are those of the scaled entries (the space's ``low`` and
``high``); raw bounds are ``bounds * scale``.

| Num | Name      | Raw value (unit)                            | Scale           | Bounds    |
|-----|-----------|---------------------------------------------|-----------------|-----------|
| 0   | theta     | hub angle (rad)                             | 1               | +-1000    |
| 1   | thetad    | hub rate (rad/s)                            | 1               | +-1000    |
| 2   | y_tip     | tip deflection y(l) (m)                     | 0.1             | +-1000    |
| 3   | yd_tip    | its rate (m/s)                              | 1               | +-1000    |
| 4   | x_tip     | tip position x(l) = l theta + y(l) (m)      | l = 1           | +-1000    |
| 5   | xd_tip    | its rate (m/s)                              | l = 1           | +-1000    |
| 6   | dy_tip    | tip slope y'(l) (-)                         | 0.1             | +-1000    |
| 7   | ddy_root  | root curvature y''(0) (1/m)                 | 1               | +-1000    |
| 8   | dddy_tip  | y'''(l) (1/m^2)                             | 1               | +-1000    |
| 9   | alpha1    | tracking error (6): l alpha2 + y(l) (m)     | l = 1           | +-1000    |
| 10  | alpha2    | tracking error (6): theta - a theta_d (rad) | 1               | +-1000    |
| 11  | alphad1   | l thetad + yd(l) (m/s)                      | l = 1           | +-1000    |
| 12  | alphad2   | thetad (rad/s)                              | 1               | +-1000    |
| 13  | beta1     | (Hbar alpha1)_i, protocol (7) (m)           | h_1 = 25        | +-1000    |
| 14  | beta2     | (Hbar alpha2)_i (rad)                       | h_2 = 26        | +-1000    |
| 15  | betad1    | (Hbar alphad1)_i (m/s)                      | lam l = 13.81   | +-1000    |
| 16  | betad2    | (Hbar alphad2)_i (rad/s)                    | lam = 13.81     | +-1000    |
| 17  | hbeta1    | (Hbar beta1)_i, in (26) (m)                 | lam h_1 = 345.2 | +-1000    |
| 18  | hbeta2    | (Hbar beta2)_i (rad)                        | lam h_2 = 359.0 | +-1000    |
| 19  | ref_theta | a theta_d (rad)                             | 1               | +-1000    |
| 20  | ref_tip   | a l theta_d (m)                             | l = 1           | +-1000    |
| 21  | cmd1      | last transmitted tip-force command (N)      | S_1 = 21.08     | [-1, 1]   |
| 22  | cmd2      | last transmitted hub-torque command (N m)   | S_2 = 25.25     | [-1, 1]   |
| 23  | since1    | time since input 1's last trigger (s) [*]   | T = 20          | [0, 1000] |
| 24  | since2    | time since input 2's last trigger (s) [*]   | T = 20          | [0, 1000] |
| 25  | time      | elapsed time (s)                            | T = 20          | [0, 1000] |
| 26+ | y_j       | profile mode: y at grid node j = 1..n (m)   | 0.1             | +-1000    |

[*] before the input's first trigger: the elapsed time.

Entries 0-8 are the agent's own boundary measurements; 13-18 are what the
interaction protocol delivers (computed from the whole network's alphas, each
agent receiving its own row). Angles and beta have no physical bound: the
bounds are wide and finite, and nothing is ever clipped silently: a state
whose observation would leave them (or a non-finite state) ends the episode
(see Episode End). ``state()`` / ``state_space`` give the global state for
centralized critics: per agent (in agent order) the 26 boundary entries, then
``y`` and ``yd`` at nodes 1..n (scales 0.1 m and 1 m/s, bounds +-1000) and the
two backlash states ``tau`` (scaled by ``S_m``), flattened, float32
(``env.state_names``). ``env.beam_profiles()`` returns each agent's grid ``s``,
deflection ``y`` and velocity ``yd`` (clamp node included), ``theta`` and ``thetad``.

## Rewards

Per agent and env step::

    r_i = -( w_alpha1 int alpha1^2 dt + w_alpha2 int alpha2^2 dt
           + w_vibration int E_vib dt + w_trigger * (triggers in the step) )

with ``E_vib = 1/2 int (T y'^2 + EI y''^2) ds + 1/2 int rho yd^2 ds`` the agent's
vibration energy (trapezoid rule over the physics steps). Defaults
(:class:`flexmas_env.core.reward.RewardWeights`): ``w_alpha1 = w_alpha2 = w_vibration = 1``,
``w_trigger = 1e-4``; :mod:`flexmas_env.core.reward` says why (measured: the three
physical terms are comparable for a controlled paper run). With
``shared_reward=True`` every agent receives the team mean. ``infos[agent]``
has a fixed set of keys (:data:`INFO_KEYS`) with numeric values at every step
from reset on: each term unweighted (``cost_alpha1`` [m^2 s], ``cost_alpha2``
[rad^2 s], ``cost_vibration`` [J s], ``cost_triggers`` [count]), ``u`` (actual
actuator outputs after backlash and saturation, tip force then hub torque, N
and N m, over the step's last physics step), ``command`` (the held commands),
``triggered`` (two bools), ``alpha``, ``beta`` (raw, as in the observation),
``margin`` (``min(h_hi - beta, beta + h_lo)`` per input, > 0 while the output
constraint (8) holds), ``violation`` (two bools: (8) broken now), and the
ending: ``termination_reason`` (an int code, 0 while running;
``TERMINATION_REASONS[code]`` is its name), ``termination_agents`` (N bools in
``possible_agents`` order: the agents that caused it) and
``observation_clipped`` (bool). The per-input entries are lists of two
Python floats (bools for ``triggered`` and ``violation``), input 1 first;
``np.asarray`` turns them into arrays. No info value is a string, so
array-converting wrappers (TorchRL's ``PettingZooWrapper``) take them.

## Starting State

By default all zero (beams straight and at rest, hubs at angle 0, backlash
states 0, commands 0), the paper's initial state. Optional randomization, all
drawn from ``np.random.default_rng(seed)``: hub angles uniform in
``+-init_angle`` rad; a tip deflection uniform in ``+-init_deflection`` m times
the static tip-load shape ``(3 (s/l)^2 - (s/l)^3)/2`` (which satisfies the
boundary conditions (1b)); beam parameters ``EI, T, Ih, m, rho, c`` scaled by
independent factors uniform in ``[1 - param_spread/100, 1 + param_spread/100]``;
disturbance phases uniform in ``[0, 2 pi)`` per component.

## Episode End

The episode ends for all agents at once (the network is one coupled system):

1. Termination, ``"constraint_violation"``: some ``beta_m,i`` left
   ``(-h_lo_m, h_hi_m)`` (8). Switch off with ``terminate_on_violation=False``
   (then ``infos[agent]["violation"]`` still flags it) so that any run can go the
   full horizon.
2. Termination, ``"non_finite_state"``: the state is no longer finite (always ends).
3. Termination, ``"out_of_bounds"``: an observation or state entry would leave its
   bounds (always ends).
4. Truncation: ``max_cycles`` env steps (the horizon).

Rewards stay finite floats: each step's physical cost terms are bounded
(``min(raw, bound)``, a NaN cost becomes the bound; :func:`flexmas_env.core.reward.cost_bounds`:
``alpha`` through the constraints (8), ``E_vib`` by 10 J), so runs inside the
bounds get their raw costs bit for bit. On every termination (1., 2. or 3.)
agent ``i``'s reward is its step reward minus ``r * p_i``, ``r`` the steps left in
the episode and ``p_i`` the largest cost one step can have
(``env.step_penalty``; :func:`flexmas_env.core.reward.terminal_penalty`): the rest of
the episode could not have cost more, so ending an episode early (by a blow-up
or by breaking a constraint) is never rewarded over a run that goes to its
horizon; with all rewards negative, a termination without it would be a way
out of the costs. ``env.terminal_penalty`` is the largest such penalty (a
termination at the first step, worst agent): 2.08e4 on the paper scenario at
20 s, against a ``zero``-policy return of about -100. On termination
``termination_reason`` and ``termination_agents`` are set in every agent's info
and ``env.termination_message`` is a sentence naming the entry and its value.
On the last step of a non-finite or out-of-bounds episode the returned
observation is clipped into its space (NaN -> 0) so that it stays a valid
element of it, and ``observation_clipped`` is True. Then ``env.agents`` is empty.

## Arguments

```python
import flexmas_env
env = flexmas_env.parallel_env(
    scenario=None,                 # NetworkScenario or plain data (core.plain_data); "paper"
    horizon=None,                  # episode length [s] (default 20 s: the paper's 20000 samples)
    max_cycles=None,               # episode length in env steps (not with horizon)
    dt=1e-3,                       # physics step [s]
    frame_skip=1,                  # physics steps per env step (action held), in [1, 10000]
    n_segments=20,                 # finite-difference segments per beam, in [4, 500]
    actuator_nonlinearity=True,    # backlash and saturation
    disturbances=True,             # the scenario's d(t)
    uncertainties=True,            # the scenario's f(state)
    reward_weights=None,           # reward weights alpha1, alpha2, vibration, trigger
    shared_reward=False,           # every agent gets the team mean
    terminate_on_violation=True,   # end an episode when an output constraint (8) breaks
    init_angle=0.0,                # random initial hub angles in +-init_angle [rad]
    init_deflection=0.0,           # random initial tip deflection in +-init_deflection [m]
    param_spread=0.0,              # random beam-parameter spread [%], in [0, 100)
    randomize_disturbance_phase=False, # random disturbance phases
    observation_mode="boundary",   # observation layout: "boundary" or "profile"
    render_mode=None,              # how render() draws: "rgb_array" or "human"
    num_threads=None,              # engine threads (default $FLEXMAS_NUM_THREADS or 1)
)
```

``env.sample_time = dt * frame_skip``; a horizon is rounded up to whole env
steps. Every option is checked at construction (:func:`flexmas_env.core.env_config.make_config`),
including that the initial observation stays inside its bounds for every seed
(``init_angle``, ``init_deflection`` and the scenario's ``theta_d`` and bounds);
``reset(seed=)`` takes None or an integer >= 0.

``raw_env`` is this parallel class (in PettingZoo's own environments ``raw_env``
is the AEC class); ``env()`` gives the AEC form.

``render()`` accepts and ignores an argument (RLlib passes one); human
mode also draws during ``step`` at about ``render_fps`` frames per simulated
second, and without a display it draws off-screen and shows nothing.

## Examples

```python
import numpy as np
import flexmas_env

env = flexmas_env.parallel_env(horizon=2.0)
obs, infos = env.reset(seed=0)
while env.agents:
    actions = {a: env.action_space(a).sample() for a in env.agents}
    obs, rewards, terminations, truncations, infos = env.step(actions)
raw = env.unscale_observation(obs["manipulator_1"])      # SI units
print(dict(zip(env.observation_names, raw)))

aec = flexmas_env.env()                                   # AEC form
```

## Version History

* v0: initial version. Since the batched engine: numeric infos with a fixed key
  set, ``since`` scaled by the horizon, a finite terminal penalty on abnormal
  terminations, the env's dynamic state pickled and copied. Since the learnable
  triggers: the time entries scaled by a fixed 20 s (bit-identical at the default
  horizon), per-step costs bounded, the terminal penalty the bounds times the
  remaining steps.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import gymnasium
import numpy as np
from pettingzoo import ParallelEnv  # type: ignore[import-untyped]  # PettingZoo has no types

from flexmas_env.core.engine import (
    NetworkEngine,
)
from flexmas_env.core.env_config import check_seed, make_config
from flexmas_env.envs.base import METADATA, Front, state_names_and_space

__all__ = ["ENV_ID", "FlexMASParallelEnv"]

#: Registry id (PettingZoo 1.27 registry, both "aec" and "parallel").
ENV_ID = "flexmas_env/flexmas-v0"

#: Per-input info entries, in the order of the packed row the adapter slices.
_PACKED = ("u", "command", "alpha", "beta", "margin")


def _agent_infos(names: tuple[str, ...], info: Mapping[str, np.ndarray]) -> dict[str, dict]:
    """Per-agent info dicts of copy 0 of the engine's arrays (Python floats, ints, bools)."""
    costs = [info[k][0][:, None] for k in ("cost_alpha1", "cost_alpha2", "cost_vibration")]
    rows = np.concatenate([info[k][0] for k in _PACKED] + costs, axis=1).tolist()
    trig = info["triggered"][0].tolist()
    viol = info["violation"][0].tolist()
    ntrig = info["cost_triggers"][0].tolist()
    reason = int(info["termination_reason"][0])
    culprits = info["termination_agents"][0].tolist()
    clipped = bool(info["observation_clipped"][0])
    return {
        name: {
            "u": r[0:2],
            "command": r[2:4],
            "triggered": tr,
            "alpha": r[4:6],
            "beta": r[6:8],
            "margin": r[8:10],
            "violation": vi,
            "cost_alpha1": r[10],
            "cost_alpha2": r[11],
            "cost_vibration": r[12],
            "cost_triggers": nt,
            "termination_reason": reason,
            "termination_agents": culprits,
            "observation_clipped": clipped,
        }
        for name, r, tr, vi, nt in zip(names, rows, trig, viol, ntrig, strict=True)
    }


class FlexMASParallelEnv(Front, ParallelEnv):
    """The ``flexmas_v0`` parallel environment; the module docstring documents it.

    Keyword arguments: see the module docstring, section Arguments. The attributes it
    shares with the other fronts (``engine``, ``simulator``, ``max_cycles``, ``horizon``,
    ``trigger_counts``, ``action_scale``, ``layout``, the observation names and scales,
    ``sample_time``, ...) come from :class:`flexmas_env.envs.base.Front`, as views of the
    engine's one copy.
    """

    metadata = METADATA
    _front = "flexmas_v0"
    _copies = 0
    _render_hint = "render_mode='rgb_array' or 'human' to the constructor"

    def __init__(self, **kwargs) -> None:
        config = make_config(**kwargs)
        engine = NetworkEngine(config, 1)
        self._init_front(engine)
        for f in dataclasses.fields(config):  # the options as attributes (max_cycles: a property)
            if f.name != "max_cycles":
                setattr(self, f.name, getattr(config, f.name))
        self._N = engine.n_agents
        self.agents: list[str] = []
        self._names = engine.agents
        self._agent_set = frozenset(self._names)
        self.agent_index = {name: i for i, name in enumerate(self._names)}
        layout = engine.layout
        self._action_spaces = {
            name: gymnasium.spaces.Box(-1.0, 1.0, shape=(4,), dtype=np.float32)
            for name in self._names
        }
        self._observation_spaces = {
            name: gymnasium.spaces.Box(layout.low, layout.high, dtype=np.float32)
            for name in self._names
        }
        self.state_names, self.state_space = state_names_and_space(engine)
        self._render_every = max(1, round(1.0 / (self.metadata["render_fps"] * self.sample_time)))

    # ============================================================ properties
    @property
    def time(self) -> float:
        """Elapsed time [s]."""
        return float(self._engine.times[0])

    @property
    def termination_message(self) -> str | None:
        """A sentence on the last termination (the entry, agent and value), or None."""
        return self._engine.termination_message(0)

    # ================================================================= reset
    def reset(
        self, seed: int | None = None, options: dict | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict]]:
        """Start an episode. All randomness comes from ``np.random.default_rng(seed)``.

        ``seed``: None (continue this env's generator) or an integer >= 0.
        ``options`` is accepted (a dict or None) and not used.
        """
        obs32, info = self.reset_arrays(seed, options)
        return dict(zip(self._names, obs32[0], strict=True)), _agent_infos(self._names, info)

    def reset_arrays(
        self, seed: int | None = None, options: dict | None = None
    ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """:meth:`reset` on the engine's arrays: the observations and infos of its one copy.

        Parameters
        ----------
        seed, options
            As for :meth:`reset`.

        Returns
        -------
        obs : ndarray float32, shape (1, N, D)
            Agent ``i``'s observation is ``obs[0, i]`` (``possible_agents`` order).
        infos : dict of ndarray
            The keys of :data:`flexmas_env.core.engine.INFO_KEYS`, each with a leading axis
            of one copy, as the vector env's ``reset_arrays`` gives them (per-agent entries
            ``(1, N, ...)``, ``termination_reason`` and ``observation_clipped`` ``(1,)``);
            the caller's arrays.
        """
        if options is not None and not isinstance(options, Mapping):
            raise ValueError(f"flexmas_v0: options must be a dict or None, got {options!r}")
        seed = check_seed(seed)
        obs32, info = self._engine.reset([seed])
        self.agents = list(self._names)
        if self.render_mode == "human":
            self.render()
        return obs32, info

    # ================================================================== step
    def step(self, actions: dict[str, np.ndarray]):
        """Advance one env step (``frame_skip`` physics steps) with every agent's action.

        Commands are clipped to the action space ``[-1, 1]``; NaN/inf values, a
        wrong shape or type, a missing or unknown agent raise ``ValueError``.
        """
        self._check_live("step")
        A = self._validated_actions(actions)[None]
        try:  # the engine's compiled check refuses NaN and inf before anything changed
            obs32, rew, term, trunc, info = self._engine.step(A)
        except ValueError as exc:
            raise self._refused(A, exc) from None
        names = self._names
        terminated, truncated = bool(term[0]), bool(trunc[0])
        observations = dict(zip(names, obs32[0], strict=True))
        rewards = dict(zip(names, rew[0].tolist(), strict=True))
        infos = _agent_infos(names, info)
        self._stepped(terminated, truncated)
        return (
            observations,
            rewards,
            dict.fromkeys(names, terminated),
            dict.fromkeys(names, truncated),
            infos,
        )

    def step_arrays(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray]]:
        """:meth:`step` on the engine's arrays: actions ``(1, N, 4)`` of its one copy in.

        The same step as :meth:`step` with the dict of the rows ``actions[0, i]`` (agent
        ``i`` in ``possible_agents`` order): commands clipped to ``[-1, 1]``, NaN or inf
        refused naming the agent, ``env.agents`` emptied when the episode ends.

        Parameters
        ----------
        actions : array_like, shape (1, N, 4)
            Real actions.

        Returns
        -------
        obs : ndarray float32, shape (1, N, D)
        rewards : ndarray float64, shape (1, N)
        terminated, truncated : ndarray of bool, shape (1,)
        infos : dict of ndarray
            As :meth:`reset_arrays` returns them (the values :meth:`step` puts in its
            per-agent dicts); the caller's arrays, none a view of the engine's state.

        Raises
        ------
        ValueError
            Actions of another shape, not real, or not finite (nothing has changed then).
        """
        self._check_live("step_arrays")
        try:
            obs32, rew, term, trunc, info = self._engine.step(actions)
        except ValueError as exc:  # refused before anything changed
            raise self._refused(actions, exc) from None
        info["triggered"] = info["triggered"].copy()  # the engine keeps it (render draws it)
        self._stepped(bool(term[0]), bool(trunc[0]))
        return obs32, rew, term, trunc, info

    # --------------------------------------------------------------- helpers
    def _check_live(self, method: str) -> None:
        """RuntimeError unless an episode is running."""
        if not self.agents:
            raise RuntimeError(
                f"flexmas_v0: {method}() called with no live agents; call reset() first "
                "(the episode has ended or was never started)"
            )

    def _stepped(self, terminated: bool, truncated: bool) -> None:
        """After a step: end the agents with the episode, draw in ``human`` mode."""
        if terminated or truncated:
            self.agents = []
        if self.render_mode == "human" and (
            int(self._engine.cycles[0]) % self._render_every == 0 or not self.agents
        ):
            self._render_human_in_step()

    def _refused(self, actions: object, exc: ValueError) -> ValueError:
        """The error of refused array actions: naming the agent (as :meth:`step` does) where
        a row is not finite, else the engine's ``exc``."""
        try:
            A = np.asarray(actions)
        except (TypeError, ValueError):
            return exc
        err = self._non_finite(A[0]) if A.shape == (1, self._N, 4) else None
        return exc if err is None else err

    def _non_finite(self, A: np.ndarray) -> ValueError | None:
        """The error naming the first agent whose row of ``A`` (N, 4) is not finite, or None."""
        if A.shape != (self._N, 4) or A.dtype.kind not in "fiu":
            return None
        bad = np.flatnonzero(~np.isfinite(A).all(axis=1))
        if not bad.size:
            return None
        i = int(bad[0])
        return ValueError(
            f"flexmas_v0: {self._names[i]}: action must be finite (NaN and inf are "
            f"refused; finite values are clipped to [-1, 1]), got {A[i].tolist()}"
        )

    def _validated_actions(self, actions: object) -> np.ndarray:
        """Stack the actions in agent order as a real (N, 4) array, or raise ValueError.

        NaN and inf are left to the engine's compiled check, which refuses them before
        anything changed; :meth:`step` then names the agent (:meth:`_refused`)."""
        if type(actions) is not dict and not isinstance(actions, Mapping):
            raise ValueError(
                f"flexmas_v0: actions must be a dict agent -> action, got {type(actions).__name__}"
            )
        if actions.keys() != self._agent_set:
            missing = [a for a in self._names if a not in actions]
            unknown = [a for a in actions if a not in self._agent_set]
            parts = []
            if missing:
                parts.append(f"missing action for agent(s) {missing}")
            if unknown:
                parts.append(f"unknown agent(s) {unknown} (agents are {list(self._names)})")
            raise ValueError("flexmas_v0: " + "; ".join(parts))
        try:
            A = np.array([actions[a] for a in self._names])
        except (TypeError, ValueError):
            A = None
        if A is None or A.shape != (self._N, 4) or A.dtype.kind not in "fiu":
            for name in self._names:
                _check_one_action(name, actions[name])
            raise ValueError(f"flexmas_v0: actions could not be stacked to shape ({self._N}, 4)")
        return A  # finiteness: the engine's check (step names the agent, _refused)

    def vibration_energy(self) -> np.ndarray:
        """Vibration energy per agent [J], (N,).

        ``1/2 int (T y'^2 + EI y''^2) + 1/2 int rho yd^2`` (discrete, as the reward uses it).
        """
        return self._engine.sim.vibration_energy()[0]

    # ================================================================= state
    def state(self) -> np.ndarray:
        """Global state for centralized critics, float32, see ``state_names``.

        Per agent: the 26 boundary observation entries, ``y`` and ``yd`` at nodes
        1..n (scaled by 0.1 m and 1 m/s) and the backlash states ``tau`` (scaled by
        the command scales). Only on the last step of a non-finite or
        out-of-bounds episode (``termination_reason`` says so) is it clipped into
        ``state_space`` (NaN -> 0), as the observations are.
        """
        if not self._engine.started:
            raise RuntimeError("flexmas_v0: call reset() before state()")
        st = self._engine.state()[0]
        return np.clip(np.nan_to_num(st, nan=0.0), self.state_space.low, self.state_space.high)

    def beam_profiles(self) -> dict[str, dict[str, np.ndarray | float]]:
        """Per agent: grid ``s`` [m], deflection ``y`` [m] and velocity ``yd`` [m/s] on it
        (clamp node included), ``theta`` [rad] and ``thetad`` [rad/s]."""
        return self._engine.profiles(0)

    # ================================================================ render
    def render(self, *args, **kwargs) -> np.ndarray | None:
        """Draw all beams (``rgb_array``: uint8 (H, W, 3); ``human``: a window, None).

        Any argument is accepted and ignored (RLlib passes the mode).
        """
        return self._draw(0)

    def _render_human_in_step(self) -> None:
        r = self._get_renderer("human")
        if not (r.has_figure and r.headless):  # headless: nothing to show between frames
            self.render()


def _check_one_action(name: str, action: object) -> None:
    a = np.asarray(action)
    if a.dtype.kind not in "fiu":
        raise ValueError(
            f"flexmas_v0: {name}: action must be an array of 4 real numbers in [-1, 1], "
            f"got {action!r} (dtype {a.dtype})"
        )
    if a.shape != (4,):
        raise ValueError(
            f"flexmas_v0: {name}: action must have shape (4,) (command 1, command 2, "
            f"transmit 1, transmit 2), got shape {a.shape}"
        )
