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
(``MODEL.md`` in the shared folder has the model, sections 1-6).

The physics is the exact zero-order-hold step of an energy-consistent
finite-difference model (:mod:`flexmas_env.simulator`): stable at any ``dt``
and grid.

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
action scale of input m, ``H`` the horizon at construction; numbers for the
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
| 23  | since1    | time since input 1's last trigger (s) [*]   | 1               | [0, 1000] |
| 24  | since2    | time since input 2's last trigger (s) [*]   | 1               | [0, 1000] |
| 25  | time      | elapsed time (s)                            | H = 20          | [0, 1000] |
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
(:class:`flexmas_env.reward.RewardWeights`): ``w_alpha1 = w_alpha2 = w_vibration = 1``,
``w_trigger = 1e-4``; :mod:`flexmas_env.reward` says why (measured: the three
physical terms are comparable for a controlled paper run). With
``shared_reward=True`` every agent receives the team mean. ``infos[agent]``
carries each term unweighted (``cost_alpha1`` [m^2 s], ``cost_alpha2`` [rad^2 s],
``cost_vibration`` [J s], ``cost_triggers`` [count]) and also ``u`` (actual
actuator outputs after backlash and saturation, tip force then hub torque,
N and N m, over the step's last physics step), ``command`` (the held
commands), ``triggered`` (two bools), ``alpha``, ``beta`` (raw, as in the
observation), ``margin`` (``min(h_hi - beta, beta + h_lo)`` per input, > 0 while
the output constraint (8) holds) and ``violation`` (two bools: (8) broken now).
The per-input entries are lists of two Python floats (bools for ``triggered``
and ``violation``), input 1 first; ``np.asarray`` turns them into arrays.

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

The reward stays a finite float: on the last step of a non-finite episode an
agent whose terms are not finite gets 0 (its ``cost_*`` infos show the NaN).
On termination every agent's info has ``termination_reason`` (one of the
above), ``termination_agents`` (the agents that caused it) and
``termination_detail`` (a sentence naming the entry and its value). On the
last step of a non-finite or out-of-bounds episode the returned observation
is clipped into its space (NaN -> 0) so that it stays a valid element of it,
and ``infos[agent]["observation_clipped"]`` is True. Then ``env.agents`` is empty.

## Arguments

```python
import flexmas_env
env = flexmas_env.parallel_env(
    scenario=None,                 # NetworkScenario; default flexmas_env.paper_scenario()
    n_segments=20,                 # finite-difference segments per beam (>= 4)
    dt=1e-3,                       # physics step [s]
    frame_skip=1,                  # physics steps per env step (action held)
    horizon=None,                  # episode length [s]; default 20 s ...
    max_cycles=None,               # ... or in env steps (not both)
    actuator_nonlinearity=True,    # backlash + saturation
    disturbances=True,             # the scenario's d(t)
    uncertainties=True,            # the scenario's f(state)
    reward_weights=None,           # RewardWeights or dict(alpha1=, alpha2=, vibration=, trigger=)
    shared_reward=False,           # every agent gets the team mean
    terminate_on_violation=True,   # end on a broken output constraint (8)
    init_angle=0.0,                # [rad] random initial angles in +-init_angle
    init_deflection=0.0,           # [m] random initial tip deflection in +-init_deflection
    param_spread=0.0,              # [%] random parameter spread, 0 <= spread < 100
    randomize_disturbance_phase=False,
    observation_mode="boundary",   # or "profile" (also y at the grid nodes)
    render_mode=None,              # "rgb_array" or "human"
)
```

``env.sample_time = dt * frame_skip``; a horizon is rounded up to whole env
steps. ``render()`` accepts and ignores an argument (RLlib passes one); human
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

* v0: initial version.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections.abc import Mapping

import gymnasium
import numpy as np
from gymnasium.utils import EzPickle
from pettingzoo import ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec

from flexmas_env import observations as _obs
from flexmas_env.actuator import Actuator
from flexmas_env.disturbances import SinusoidalDisturbance
from flexmas_env.observations import OBS_LIMIT, ObservationLayout, ProtocolConstants
from flexmas_env.reward import REWARD_TERMS, RewardWeights
from flexmas_env.scenario import NetworkScenario, paper_scenario
from flexmas_env.simulator import DEFAULT_SEGMENTS, NetworkSimulator

__all__ = [
    "FlexMASParallelEnv",
    "raw_env",
    "env",
    "parallel_env",
    "ENV_ID",
    "TERMINATION_REASONS",
    "ACTION_MARGIN",
    "INFO_KEYS",
]

#: Registry id (PettingZoo 1.27 registry, both "aec" and "parallel").
ENV_ID = "flexmas_env/flexmas-v0"
#: Default episode length [s] (the paper's 20000 samples at 1 ms).
DEFAULT_HORIZON = 20.0
#: ``action_scale = ACTION_MARGIN * max |end of the unsaturated command range|``.
ACTION_MARGIN = 1.25
#: The values of ``infos[agent]["termination_reason"]``.
TERMINATION_REASONS = ("constraint_violation", "non_finite_state", "out_of_bounds")
#: Up to this many agents the observation is one dense affine map (cost ~N^2).
_DENSE_MAP_MAX_AGENTS = 16
#: Parameters scaled by ``param_spread``.
SPREAD_FIELDS = ("EI", "T", "Ih", "m", "rho", "c")

#: The keys of ``infos[agent]`` at every step (values: lists of two Python floats or
#: bools for the per-input entries, floats / int for the reward terms).
INFO_KEYS = (
    "u",
    "command",
    "triggered",
    "alpha",
    "beta",
    "margin",
    "violation",
    *REWARD_TERMS,
)


def _check_bool(name: str, value: object) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"flexmas_v0: {name} must be a bool (True or False), got {value!r}")
    return bool(value)


def _check_int(name: str, value: object, minimum: int) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"flexmas_v0: {name} must be an integer >= {minimum}, got {value!r}")
    if value < minimum:
        raise ValueError(f"flexmas_v0: {name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def _check_float(name: str, value: object, allowed: str, unit: str = "") -> float:
    """``allowed``: '>0', '>=0'."""
    words = {">0": "> 0", ">=0": ">= 0"}[allowed]
    unit_txt = f" [{unit}]" if unit else ""
    if isinstance(value, (bool, np.bool_)):
        raise ValueError(
            f"flexmas_v0: {name} must be a finite number {words}{unit_txt}, got {value!r}"
        )
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError) as exc:
        raise ValueError(
            f"flexmas_v0: {name} must be a finite number {words}{unit_txt}, got {value!r}"
        ) from exc
    ok = math.isfinite(v) and (v > 0 if allowed == ">0" else v >= 0)
    if not ok:
        raise ValueError(f"flexmas_v0: {name} must be a finite number {words}{unit_txt}, got {v}")
    return v


class FlexMASParallelEnv(ParallelEnv, EzPickle):
    """The ``flexmas_v0`` parallel environment; the module docstring documents it.

    Keyword arguments: see the module docstring, section Arguments.
    """

    metadata = {
        "name": "flexmas_v0",
        "render_modes": ["rgb_array", "human"],
        "render_fps": 30,
        "is_parallelizable": True,
    }

    def __init__(
        self,
        scenario: NetworkScenario | None = None,
        n_segments: int = DEFAULT_SEGMENTS,
        dt: float = 1e-3,
        frame_skip: int = 1,
        horizon: float | None = None,
        max_cycles: int | None = None,
        actuator_nonlinearity: bool = True,
        disturbances: bool = True,
        uncertainties: bool = True,
        reward_weights: RewardWeights | Mapping[str, float] | None = None,
        shared_reward: bool = False,
        terminate_on_violation: bool = True,
        init_angle: float = 0.0,
        init_deflection: float = 0.0,
        param_spread: float = 0.0,
        randomize_disturbance_phase: bool = False,
        observation_mode: str = "boundary",
        render_mode: str | None = None,
    ) -> None:
        EzPickle.__init__(
            self,
            scenario=scenario,
            n_segments=n_segments,
            dt=dt,
            frame_skip=frame_skip,
            horizon=horizon,
            max_cycles=max_cycles,
            actuator_nonlinearity=actuator_nonlinearity,
            disturbances=disturbances,
            uncertainties=uncertainties,
            reward_weights=reward_weights,
            shared_reward=shared_reward,
            terminate_on_violation=terminate_on_violation,
            init_angle=init_angle,
            init_deflection=init_deflection,
            param_spread=param_spread,
            randomize_disturbance_phase=randomize_disturbance_phase,
            observation_mode=observation_mode,
            render_mode=render_mode,
        )
        # ----------------------------------------------------------- validate
        if scenario is None:
            scenario = paper_scenario()
        if not isinstance(scenario, NetworkScenario):
            raise ValueError(
                "flexmas_v0: scenario must be a flexmas_env.NetworkScenario (e.g. "
                f"flexmas_env.paper_scenario()), got {type(scenario).__name__}"
            )
        self.scenario: NetworkScenario = scenario
        self.n_segments = _check_int("n_segments", n_segments, 4)
        self.dt = _check_float("dt", dt, ">0", "s")
        self.frame_skip = _check_int("frame_skip", frame_skip, 1)
        self.sample_time = self.dt * self.frame_skip
        if horizon is not None and max_cycles is not None:
            raise ValueError(
                "flexmas_v0: give horizon (seconds) or max_cycles (env steps), not both; "
                f"got horizon={horizon!r}, max_cycles={max_cycles!r}"
            )
        if max_cycles is not None:
            self._max_cycles = _check_int("max_cycles", max_cycles, 1)
        else:
            h = DEFAULT_HORIZON if horizon is None else _check_float("horizon", horizon, ">0", "s")
            n = h / self.sample_time
            self._max_cycles = max(1, round(n) if abs(n - round(n)) <= 1e-9 * n else math.ceil(n))
        self.actuator_nonlinearity = _check_bool("actuator_nonlinearity", actuator_nonlinearity)
        self.disturbances = _check_bool("disturbances", disturbances)
        self.uncertainties = _check_bool("uncertainties", uncertainties)
        self.reward_weights = RewardWeights.coerce(reward_weights)
        self.shared_reward = _check_bool("shared_reward", shared_reward)
        self.terminate_on_violation = _check_bool("terminate_on_violation", terminate_on_violation)
        self.init_angle = _check_float("init_angle", init_angle, ">=0", "rad")
        self.init_deflection = _check_float("init_deflection", init_deflection, ">=0", "m")
        self.param_spread = _check_float("param_spread", param_spread, ">=0", "%")
        if self.param_spread >= 100.0:
            raise ValueError(
                f"flexmas_v0: param_spread must be in [0, 100) [%], got {self.param_spread}"
            )
        self.randomize_disturbance_phase = _check_bool(
            "randomize_disturbance_phase", randomize_disturbance_phase
        )
        if self.randomize_disturbance_phase and not isinstance(
            scenario.disturbance, SinusoidalDisturbance
        ):
            raise ValueError(
                "flexmas_v0: randomize_disturbance_phase needs a SinusoidalDisturbance in the "
                f"scenario, got {type(scenario.disturbance).__name__}"
            )
        if observation_mode not in _obs.OBSERVATION_MODES:
            raise ValueError(
                f"flexmas_v0: observation_mode must be one of {_obs.OBSERVATION_MODES}, "
                f"got {observation_mode!r}"
            )
        self.observation_mode = observation_mode
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"flexmas_v0: render_mode must be None or one of "
                f"{self.metadata['render_modes']}, got {render_mode!r}"
            )
        self.render_mode = render_mode

        # ------------------------------------------------------------- agents
        N = scenario.n_agents
        self._N = N
        self.possible_agents = list(scenario.agent_names)
        self.agents: list[str] = []
        self._names = tuple(self.possible_agents)
        self._agent_set = frozenset(self._names)
        self.agent_index = {name: i for i, name in enumerate(self._names)}

        # ------------------------------------------------------------ actions
        lo, hi = Actuator.from_params(scenario.actuators, nonlinear=True).unsaturated_command_range
        action_scale = ACTION_MARGIN * np.maximum(np.abs(lo), np.abs(hi))
        action_scale.flags.writeable = False
        self.action_scale: np.ndarray = action_scale
        self._action_spaces = {
            name: gymnasium.spaces.Box(-1.0, 1.0, shape=(4,), dtype=np.float32)
            for name in self._names
        }

        # ------------------------------------------------------- observations
        layout = _obs.build_layout(
            scenario,
            self.n_segments,
            action_scale,
            time_scale=self._max_cycles * self.sample_time,
            mode=observation_mode,
        )
        self.layout: ObservationLayout = layout
        self.observation_names: tuple[str, ...] = layout.names
        self.observation_units: tuple[str, ...] = layout.units
        self.observation_scale: np.ndarray = layout.scale
        self.observation_index: dict[str, int] = layout.index
        self._obs_low = layout.low
        self._obs_high = layout.high
        self._observation_spaces = {
            name: gymnasium.spaces.Box(layout.low, layout.high, dtype=np.float32)
            for name in self._names
        }
        self._consts = ProtocolConstants.from_scenario(scenario)
        self._h_lo = np.array(scenario.h_lo, dtype=np.float64)
        self._h_hi = np.array(scenario.h_hi, dtype=np.float64)
        self._weights = self.reward_weights.as_array()

        # --------------------------------------------------------- simulator
        self._sim_kwargs = {
            "actuator_nonlinearity": self.actuator_nonlinearity,
            "disturbances": self.disturbances,
            "uncertainties": self.uncertainties,
        }
        self._set_simulator(
            NetworkSimulator(scenario, self.n_segments, self.dt, **self._sim_kwargs)
        )
        self._build_state_space()

        # ------------------------------------------------------------- state
        self._rng: np.random.Generator | None = None
        # the affine observation map owns the held commands: its input vector holds them
        self._omap = _obs.ObservationMap(self._consts) if N <= _DENSE_MAP_MAX_AGENTS else None
        self._held2 = self._omap.held if self._omap is not None else np.zeros((N, 2))
        self._held = self._held2[None]  # (1, N, 2) view for the simulator
        self._last_trigger = np.zeros((N, 2))
        self._since = np.zeros((N, 2))
        self._counts = np.zeros((N, 2), dtype=np.int64)
        self._last_triggered = np.zeros((N, 2), dtype=bool)
        self._cycles = 0
        self._n_obs = layout.n_obs
        self._prev_rate = np.zeros((N, 3))
        self._neg_weights = -self._weights
        self._started = False
        self._renderer = None
        self._render_every = max(1, round(1.0 / (self.metadata["render_fps"] * self.sample_time)))

    # ================================================================ set-up
    def _set_simulator(self, sim: NetworkSimulator) -> None:
        """Adopt a simulator and precompute what the step needs of it."""
        self.simulator = sim
        S = sim.n_state
        nq = S // 2
        Q = np.zeros((self._N, S, S))
        for i, model in enumerate(sim.models):
            Q[i, :nq, :nq] = 0.5 * model.K
            Q[i, nq:, nq:] = 0.5 * model.kinetic_vib
        self._Qvib = Q
        scale = self.observation_scale
        idx = self.observation_index
        zlim = np.empty(S)
        zlim[0] = OBS_LIMIT * scale[idx["theta"]]
        zlim[1:nq] = OBS_LIMIT * scale[idx["y_tip"]]
        zlim[nq] = OBS_LIMIT * scale[idx["thetad"]]
        zlim[nq + 1 :] = OBS_LIMIT * scale[idx["yd_tip"]]
        self._zlim = zlim
        self._inv_zlim = 1.0 / zlim

    def _build_state_space(self) -> None:
        n = self.n_segments
        idx = self.observation_index
        nb = _obs.N_BOUNDARY
        names: list[str] = []
        low: list[np.ndarray] = []
        high: list[np.ndarray] = []
        # backlash state bound: |tau| <= p (S + max(Br, -Bl)) with |v| <= S (nonlinear), S (ideal)
        S = self.action_scale
        cmd_scale = self.observation_scale[_obs.SL_CMD]
        if self.actuator_nonlinearity:
            p = np.array([a.p for a in self.scenario.actuators])
            br = np.array([a.Br for a in self.scenario.actuators])
            bl = np.array([a.Bl for a in self.scenario.actuators])
            tau_raw = p * (S + np.maximum(br, -bl))
        else:
            tau_raw = S
        tau_lim = np.maximum(np.max(tau_raw, axis=0) / cmd_scale, 1.0) * 1.001
        self._tau_scale = cmd_scale
        per_low = np.concatenate([self._obs_low[:nb], np.full(2 * n, -OBS_LIMIT), -tau_lim]).astype(
            np.float32
        )
        per_high = np.concatenate([self._obs_high[:nb], np.full(2 * n, OBS_LIMIT), tau_lim]).astype(
            np.float32
        )
        per_names = (
            list(self.observation_names[:nb])
            + [f"y_{j}" for j in range(1, n + 1)]
            + [f"yd_{j}" for j in range(1, n + 1)]
            + ["tau1", "tau2"]
        )
        for name in self._names:
            names += [f"{name}.{e}" for e in per_names]
            low.append(per_low)
            high.append(per_high)
        self.state_names: tuple[str, ...] = tuple(names)
        self.state_space = gymnasium.spaces.Box(
            np.concatenate(low), np.concatenate(high), dtype=np.float32
        )
        self._state_prof_scale = np.array(
            [self.observation_scale[idx["y_tip"]], self.observation_scale[idx["yd_tip"]]]
        )

    # ============================================================ properties
    @property
    def max_cycles(self) -> int:
        """Episode length in env steps (truncation); settable (PettingZoo's tests set it)."""
        return self._max_cycles

    @max_cycles.setter
    def max_cycles(self, value: int) -> None:
        self._max_cycles = _check_int("max_cycles", value, 1)

    @property
    def horizon(self) -> float:
        """Episode length [s], ``max_cycles * sample_time``."""
        return self._max_cycles * self.sample_time

    @property
    def trigger_counts(self) -> np.ndarray:
        """Triggers so far in the episode, per agent and input, shape (N, 2) int (a copy)."""
        return self._counts.copy()

    @property
    def time(self) -> float:
        """Elapsed time [s]."""
        return self.simulator.t

    def observation_space(self, agent: str) -> gymnasium.spaces.Box:
        """The (cached) observation space of ``agent``."""
        try:
            return self._observation_spaces[agent]
        except (KeyError, TypeError):
            raise ValueError(
                f"flexmas_v0: unknown agent {agent!r}; agents are {self.possible_agents}"
            ) from None

    def action_space(self, agent: str) -> gymnasium.spaces.Box:
        """The (cached) action space of ``agent``."""
        try:
            return self._action_spaces[agent]
        except (KeyError, TypeError):
            raise ValueError(
                f"flexmas_v0: unknown agent {agent!r}; agents are {self.possible_agents}"
            ) from None

    def unscale_observation(self, obs: np.ndarray) -> np.ndarray:
        """Raw float64 values (SI units) of observations, shape ``(n_obs,)`` or ``(..., n_obs)``."""
        return self.layout.unscale(obs)

    # ================================================================= reset
    def reset(
        self, seed: int | None = None, options: dict | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict]]:
        """Start an episode. All randomness comes from ``np.random.default_rng(seed)``.

        ``options`` is accepted (a dict or None) and not used.
        """
        if options is not None and not isinstance(options, Mapping):
            raise ValueError(f"flexmas_v0: options must be a dict or None, got {options!r}")
        if seed is not None or self._rng is None:
            self._rng = np.random.default_rng(seed)
        rng = self._rng
        N = self._N
        base = self.scenario
        variant = base
        if self.param_spread > 0.0:
            f = rng.uniform(
                1.0 - self.param_spread / 100.0,
                1.0 + self.param_spread / 100.0,
                size=(N, len(SPREAD_FIELDS)),
            )
            manipulators = tuple(
                dataclasses.replace(
                    p, **{fld: getattr(p, fld) * f[i, k] for k, fld in enumerate(SPREAD_FIELDS)}
                )
                for i, p in enumerate(base.manipulators)
            )
            variant = dataclasses.replace(variant, manipulators=manipulators)
        if self.randomize_disturbance_phase:
            d = base.disturbance
            phase = rng.uniform(0.0, 2.0 * np.pi, size=d.amplitude.shape)
            variant = dataclasses.replace(variant, disturbance=d.with_phase(phase))
        if variant is not base:  # a fresh variant each reset (the expm cache helps repeats)
            self._set_simulator(
                NetworkSimulator(variant, self.n_segments, self.dt, **self._sim_kwargs)
            )
        sim = self.simulator
        z0 = None
        if self.init_angle > 0.0 or self.init_deflection > 0.0:
            theta = rng.uniform(-self.init_angle, self.init_angle, size=N)
            amp = rng.uniform(-self.init_deflection, self.init_deflection, size=N)
            xi = sim.grid / sim.grid[:, -1:]
            shape = 0.5 * (3.0 * xi**2 - xi**3)
            z0 = sim.state_from_profile(theta[None, :], (amp[:, None] * shape)[None])
        sim.reset(z0)

        self._held.fill(0.0)
        self._last_trigger.fill(0.0)
        self._counts.fill(0)
        self._last_triggered.fill(False)
        self._cycles = 0
        self.agents = list(self._names)
        self._started = True

        raw = self._observe()
        obs32 = self._scale(raw)
        if not (self._obs_ok(obs32) and self._state_ok(sim.z[0])):
            raise ValueError(
                "flexmas_v0: the initial state is outside the observation bounds; reduce "
                f"init_angle ({self.init_angle}) or init_deflection ({self.init_deflection})"
            )
        self._prev_rate = self._rates(raw, sim.z[0])
        beta = raw[:, _obs.SL_BETA]
        margin, viol = self._margins(beta)
        alpha_l, beta_l, margin_l = raw[:, _obs.SL_ALPHA].tolist(), beta.tolist(), margin.tolist()
        infos = {
            name: {
                "u": [0.0, 0.0],
                "command": [0.0, 0.0],
                "triggered": [False, False],
                "alpha": alpha_l[i],
                "beta": beta_l[i],
                "margin": margin_l[i],
                "violation": vi,
                "cost_alpha1": 0.0,
                "cost_alpha2": 0.0,
                "cost_vibration": 0.0,
                "cost_triggers": 0,
            }
            for i, (name, vi) in enumerate(zip(self._names, viol.tolist(), strict=True))
        }
        if self.render_mode == "human":
            self.render()
        return dict(zip(self._names, obs32, strict=True)), infos

    # ================================================================== step
    def step(self, actions: dict[str, np.ndarray]):
        """Advance one env step (``frame_skip`` physics steps) with every agent's action.

        Commands are clipped to the action space ``[-1, 1]``; NaN/inf values, a
        wrong shape, a missing or unknown agent raise ``ValueError``.
        """
        if not self.agents:
            raise RuntimeError(
                "flexmas_v0: step() called with no live agents; call reset() first "
                "(the episode has ended or was never started)"
            )
        A = self._validated_actions(actions)
        np.minimum(A, 1.0, out=A)  # commands are clipped to the action space
        np.maximum(A, -1.0, out=A)
        sim = self.simulator
        N = self._N
        trig = A[:, 2:] > 0.0
        np.copyto(self._held2, A[:, :2] * self.action_scale, where=trig)
        np.copyto(self._last_trigger, sim.t, where=trig)
        self._counts += trig
        self._last_triggered = trig

        # physics; trapezoid rule of the cost rates over the physics steps
        held = self._held
        fs = self.frame_skip
        costs = np.empty((N, 4))
        acc = costs[:, :3]
        np.copyto(acc, self._prev_rate)
        for k in range(fs):
            u = sim.step(held)
            raw = self._observe()
            z = sim.z[0]
            rate = self._rates(raw, z)
            acc += rate
            if k < fs - 1:
                acc += rate
        self._prev_rate = rate
        acc *= 0.5 * self.dt
        ntrig = np.add(trig[:, 0], trig[:, 1], dtype=np.int64)
        costs[:, 3] = ntrig
        self._cycles += 1

        # observations, bounds, constraints
        obs32 = self._scale(raw)
        ok = self._obs_ok(obs32)
        zok = self._state_ok(z)
        beta = raw[:, _obs.SL_BETA]
        margin, viol = self._margins(beta)
        reason = None
        if not (ok and zok):
            reason = "non_finite_state" if not sim.is_finite().all() else "out_of_bounds"
        elif self.terminate_on_violation and viol.any():
            reason = "constraint_violation"
        terminated = reason is not None
        truncated = self._cycles >= self._max_cycles

        rewards = np.matmul(costs, self._neg_weights)
        if reason == "non_finite_state":  # keep rewards finite; infos keep the NaN terms
            rewards = np.nan_to_num(rewards, nan=0.0, posinf=0.0, neginf=0.0)
        if self.shared_reward:
            rewards = np.full(N, rewards.mean())
        names = self._names
        # one packed array -> one tolist(): per agent a row of Python floats, sliced per key
        rows = np.concatenate(
            (u[0], self._held2, raw[:, _obs.SL_ALPHA], beta, margin, costs[:, :3]), axis=1
        ).tolist()
        infos = {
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
            }
            for name, r, tr, vi, nt in zip(
                names, rows, trig.tolist(), viol.tolist(), ntrig.tolist(), strict=True
            )
        }
        if terminated:
            self._annotate_termination(infos, reason, raw, obs32, viol)
            if reason != "constraint_violation":
                obs32 = np.nan_to_num(obs32, nan=0.0)
                np.clip(obs32, self._obs_low, self._obs_high, out=obs32)
                for info in infos.values():
                    info["observation_clipped"] = True
        observations = dict(zip(names, obs32, strict=True))
        reward_dict = dict(zip(names, rewards.tolist(), strict=True))
        terminations = dict.fromkeys(names, terminated)
        truncations = dict.fromkeys(names, truncated)
        if terminated or truncated:
            self.agents = []
        if self.render_mode == "human" and (
            self._cycles % self._render_every == 0 or not self.agents
        ):
            self._render_human_in_step()
        return observations, reward_dict, terminations, truncations, infos

    # --------------------------------------------------------------- helpers
    def _validated_actions(self, actions: object) -> np.ndarray:
        """Stack the actions in agent order as float64 (N, 4), or raise ValueError."""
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
            A = np.array([actions[a] for a in self._names], dtype=np.float64)
        except (TypeError, ValueError):
            A = None
        if A is None or A.shape != (self._N, 4):
            for name in self._names:
                self._check_one_action(name, actions[name])
            raise ValueError(f"flexmas_v0: actions could not be stacked to shape ({self._N}, 4)")
        if not math.isfinite(A.sum()) and not np.isfinite(A).all():  # fast path: one sum
            i = int(np.flatnonzero(~np.isfinite(A).all(axis=1))[0])
            raise ValueError(
                f"flexmas_v0: {self._names[i]}: action must be finite (NaN and inf are "
                f"refused; finite values are clipped to [-1, 1]), got {A[i].tolist()}"
            )
        return A

    def _check_one_action(self, name: str, action: object) -> None:
        try:
            a = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(
                f"flexmas_v0: {name}: action must be an array of 4 real numbers in [-1, 1], "
                f"got {action!r}"
            ) from None
        if a.shape != (4,):
            raise ValueError(
                f"flexmas_v0: {name}: action must have shape (4,) (command 1, command 2, "
                f"transmit 1, transmit 2), got shape {a.shape}"
            )

    def _observe(self) -> np.ndarray:
        """Raw observations of all agents, a fresh float64 (N, n_obs) array."""
        sim = self.simulator
        t = sim.t
        omap = self._omap
        raw = np.empty((self._N, self._n_obs))
        if omap is None:
            np.subtract(t, self._last_trigger, out=self._since)
            profile = sim.z[0][:, 1 : self.n_segments + 1] if self.layout.n_profile else None
            return _obs.raw_observations(
                sim.signals[0], self._held2, self._since, t, self._consts, profile, out=raw
            )
        omap.signals[...] = sim.signals[0]
        np.subtract(t, self._last_trigger, out=omap.since)
        omap.set_time(t)
        if self.layout.n_profile:
            raw[:, : _obs.N_BOUNDARY] = omap()
            raw[:, _obs.N_BOUNDARY :] = sim.z[0][:, 1 : self.n_segments + 1]
        else:
            omap(out=raw)
        return raw

    def _scale(self, raw: np.ndarray) -> np.ndarray:
        out = np.empty(raw.shape, dtype=np.float32)
        np.divide(raw, self.observation_scale, out=out, casting="same_kind")
        return out

    def _obs_ok(self, obs32: np.ndarray) -> bool:
        """Whether every observation is finite and inside its bounds.

        The commands lie in [-1, 1] and the times are >= 0 by construction
        (clipped actions scaled by at most the largest scale; ``since <= time``),
        so ``|obs| <= OBS_LIMIT`` is the whole check (NaN fails it too).
        """
        return bool(np.abs(obs32).max() <= OBS_LIMIT)

    def _state_ok(self, z: np.ndarray) -> bool:
        """Whether the beam state ``z`` (N, S) (state()'s profile entries) is finite, in bounds."""
        return bool((np.abs(z) * self._inv_zlim).max() <= 1.0)

    def _margins(self, beta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Constraint margins ``min(h_hi - beta, beta + h_lo)`` and violations (margin <= 0)."""
        margin = np.minimum(self._h_hi - beta, beta + self._h_lo)
        return margin, margin <= 0.0

    def _rates(self, raw: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Cost rates ``[alpha1^2, alpha2^2, E_vib]`` per agent, (N, 3), from raw obs and state."""
        rate = np.empty((self._N, 3))
        np.square(raw[:, _obs.SL_ALPHA], out=rate[:, :2])
        w = np.matmul(z[:, None, :], self._Qvib)
        rate[:, 2] = np.matmul(w, z[:, :, None]).ravel()
        return rate

    def vibration_energy(self) -> np.ndarray:
        """Vibration energy per agent [J], (N,).

        ``1/2 int (T y'^2 + EI y''^2) + 1/2 int rho yd^2`` (discrete, as the reward uses it).
        """
        z = self.simulator.z[0]
        w = np.matmul(z[:, None, :], self._Qvib)
        return np.matmul(w, z[:, :, None]).ravel()

    def _annotate_termination(
        self,
        infos: dict[str, dict],
        reason: str,
        raw: np.ndarray,
        obs32: np.ndarray,
        viol: np.ndarray,
    ) -> None:
        names = self._names
        if reason == "constraint_violation":
            rows, cols = np.nonzero(viol)
            culprits = sorted({names[i] for i in rows})
            i, m = int(rows[0]), int(cols[0])
            b = raw[i, _obs.SL_BETA.start + m]
            detail = (
                f"{names[i]}: output constraint (8) broken, beta{m + 1} = {b:.6g} not in "
                f"(-{self._h_lo[m]:g}, {self._h_hi[m]:g})"
            )
        elif reason == "non_finite_state":
            fin = np.isfinite(self.simulator.z[0]).all(axis=1)
            culprits = [names[i] for i in np.flatnonzero(~fin)]
            detail = f"{', '.join(culprits)}: the state is no longer finite"
        else:
            bad = ~((obs32 >= self._obs_low) & (obs32 <= self._obs_high))
            if bad.any():
                rows, cols = np.nonzero(bad)
                culprits = sorted({names[i] for i in rows})
                i, k = int(rows[0]), int(cols[0])
                detail = (
                    f"{names[i]}: observation entry {self.observation_names[k]!r} = "
                    f"{raw[i, k]:.6g} (scaled {raw[i, k] / self.observation_scale[k]:.6g}) "
                    f"outside its bounds [{self._obs_low[k]:g}, {self._obs_high[k]:g}] (scaled)"
                )
            else:
                z = self.simulator.z[0]
                rows, cols = np.nonzero(~(np.abs(z) <= self._zlim))
                culprits = sorted({names[i] for i in rows})
                i, k = int(rows[0]), int(cols[0])
                detail = f"{names[i]}: state entry {k} = {z[i, k]:.6g} outside +-{self._zlim[k]:g}"
        for info in infos.values():
            info["termination_reason"] = reason
            info["termination_agents"] = tuple(culprits)
            info["termination_detail"] = detail

    # ================================================================= state
    def state(self) -> np.ndarray:
        """Global state for centralized critics, float32, see ``state_names``.

        Per agent: the 26 boundary observation entries, ``y`` and ``yd`` at nodes
        1..n (scaled by 0.1 m and 1 m/s) and the backlash states ``tau`` (scaled by
        the command scales). Only on the last step of a non-finite or
        out-of-bounds episode (``termination_reason`` says so) is it clipped into
        ``state_space`` (NaN -> 0), as the observations are.
        """
        if not self._started:
            raise RuntimeError("flexmas_v0: call reset() before state()")
        sim = self.simulator
        raw = self._observe()
        nb = _obs.N_BOUNDARY
        n = self.n_segments
        obs = raw[:, :nb] / self.observation_scale[:nb]
        z = sim.z[0]
        y = z[:, 1 : n + 1] / self._state_prof_scale[0]
        yd = z[:, n + 2 :] / self._state_prof_scale[1]
        tau = sim.actuator.tau[0] / self._tau_scale
        st = np.concatenate([obs, y, yd, tau], axis=1).astype(np.float32)
        low = self.state_space.low.reshape(self._N, -1)
        high = self.state_space.high.reshape(self._N, -1)
        st = np.clip(np.nan_to_num(st, nan=0.0), low, high)  # only reached on a terminal step
        return st.ravel()

    def beam_profiles(self) -> dict[str, dict[str, np.ndarray | float]]:
        """Per agent: grid ``s`` [m], deflection ``y`` [m] and velocity ``yd`` [m/s] on it
        (clamp node included), ``theta`` [rad] and ``thetad`` [rad/s]."""
        sim = self.simulator
        y, yd = sim.profiles()
        z = sim.z[0]
        nq = sim.n_state // 2
        grid = sim.grid
        return {
            name: {
                "s": grid[i].copy(),
                "y": y[0, i].copy(),
                "yd": yd[0, i].copy(),
                "theta": float(z[i, 0]),
                "thetad": float(z[i, nq]),
            }
            for i, name in enumerate(self._names)
        }

    # ================================================================ render
    def _get_renderer(self):
        if self._renderer is None:
            from flexmas_env.render import BeamRenderer

            self._renderer = BeamRenderer(
                self._names,
                self._consts.l,
                self._consts.references[:, 0],
                mode=self.render_mode,
            )
        return self._renderer

    def render(self, *args, **kwargs) -> np.ndarray | None:
        """Draw all beams (``rgb_array``: uint8 (H, W, 3); ``human``: a window, None).

        Any argument is accepted and ignored (RLlib passes the mode).
        """
        if self.render_mode is None:
            warnings.warn(
                "flexmas_v0: render() called without a render_mode; pass "
                "render_mode='rgb_array' or 'human' to the constructor",
                stacklevel=2,
            )
            return None
        return self._get_renderer().draw(
            self.beam_profiles(), self._last_triggered, self._counts, self.simulator.t
        )

    def _render_human_in_step(self) -> None:
        r = self._get_renderer()
        if not (r.has_figure and r.headless):  # headless: nothing to show between frames
            self.render()

    def close(self) -> None:
        """Close the render window, if any."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


#: The unwrapped parallel environment class.
raw_env = FlexMASParallelEnv


def parallel_env(**kwargs) -> FlexMASParallelEnv:
    """The ``flexmas_v0`` parallel environment; keyword arguments in the module docstring."""
    return FlexMASParallelEnv(**kwargs)


def env(**kwargs):
    """The AEC form of ``flexmas_v0`` (``parallel_to_aec``, order-enforced)."""
    return parallel_to_aec(FlexMASParallelEnv(**kwargs))


def _register() -> None:
    """Register ``flexmas_env/flexmas-v0`` in PettingZoo's registries (once)."""
    try:
        from pettingzoo import aec_registry, parallel_registry, register
    except ImportError:  # PettingZoo without a registry
        return
    if ENV_ID not in parallel_registry:
        register("parallel", ENV_ID, entry_point="flexmas_env.flexmas_v0:parallel_env")
    if ENV_ID not in aec_registry:
        register("aec", ENV_ID, entry_point="flexmas_env.flexmas_v0:env")


_register()
