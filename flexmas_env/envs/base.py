"""The fronts' common base: what every front on a :class:`~flexmas_env.core.engine.NetworkEngine`
exposes, written once, and the one autoreset implementation of the batched fronts.

A *front* adapts the batched engine to an API: :class:`flexmas_env.envs.parallel.FlexMASParallelEnv`
(PettingZoo, ``B = 1``, dicts of per-agent values),
:class:`~flexmas_env.envs.vector.FlexMASVectorEnv`
(dicts of ``(B, ...)`` arrays and an array interface, autoreset) and the mode wrapper
:class:`flexmas_env.learning.modes.ModeVectorEnv` (a control mode over a vector env, whose engine it
reaches through the env it wraps). :class:`Front` holds what they share:

* the static attributes derived from the engine (:meth:`Front._init_front`: ``config``,
  ``possible_agents``, ``n_agents``, ``action_scale``, ``layout``, ``observation_names``,
  ``observation_units``, ``observation_scale``, ``observation_index``, ``sample_time``, ``dt``,
  ``frame_skip``, ``scenario``, ``render_mode``, ``terminal_penalty``, ``step_penalty``), set
  as plain instance attributes so that reading them on a hot path costs no property call;
* the dynamic ones read from the engine (``engine``, ``simulator``, ``max_cycles`` (settable),
  ``horizon``, ``trigger_counts``);
* the per-agent space accessors (``observation_space(agent)``, ``action_space(agent)``, and
  on the batched fronts ``single_observation_space``, ``single_action_space``),
  ``unscale_observation``, drawing a copy, ``close``, pickling and copying.

Each front has its dict API and an array interface written on the engine's arrays,
``reset_arrays`` / ``step_arrays`` (observations ``(B, N, D)``, actions ``(B, N, A)``,
rewards ``(B, N)``, flags ``(B,)``, the infos as arrays with a leading copy axis): the
single env's is its one copy (``B = 1``), what :func:`flexmas_env.analysis.rollout.rollout`
drives for a policy that acts on batches.

The per-front differences are explicit class attributes, not copies of code:
:attr:`Front._front` (the name in error messages) and :attr:`Front._copies` (which copies the
per-copy properties show: ``0`` on the ``B = 1`` env, so ``trigger_counts`` is ``(N, 2)``;
``slice(None)`` on the batched fronts, ``(B, N, 2)``).

:class:`Autoreset` is the autoreset bookkeeping (``next_step`` / ``same_step``, the
``final_observation`` / ``final_info`` entries) used by the vector env on the engine's copies
and by the mode wrapper on its own per-copy state (the command law and the held command).
"""

from __future__ import annotations

import copy as _copy
import warnings
from collections.abc import Callable, Mapping, Sequence
from typing import Any, ClassVar

import gymnasium
import numpy as np

from flexmas_env.core import observations as _obs
from flexmas_env.core.engine import NetworkEngine
from flexmas_env.core.observations import OBS_LIMIT
from flexmas_env.core.options import RENDER_MODES
from flexmas_env.envs.render import BeamRenderer

__all__ = [
    "METADATA",
    "WRAPPED_ATTRIBUTES",
    "Front",
    "BatchedFront",
    "Autoreset",
    "state_names_and_space",
]

#: The fronts' ``metadata`` (PettingZoo's keys; the vector env adds ``autoreset_mode``).
METADATA: dict[str, Any] = {
    "name": "flexmas_v0",
    "render_modes": list(RENDER_MODES),
    "render_fps": 30,
    "is_parallelizable": True,
}


#: The static attributes a wrapper of a batched front (the mode wrapper) takes over from the
#: env it wraps (:meth:`BatchedFront._init_wrapper`).
WRAPPED_ATTRIBUTES: tuple[str, ...] = (
    "config",
    "num_envs",
    "n_agents",
    "autoreset_mode",
    "sample_time",
    "dt",
    "frame_skip",
    "scenario",
    "terminal_penalty",
    "step_penalty",
    "single_state_names",
    "single_state_space",
)


def state_names_and_space(engine: NetworkEngine) -> tuple[tuple[str, ...], gymnasium.spaces.Box]:
    """Names and bounds of :meth:`NetworkEngine.state` for one copy.

    Parameters
    ----------
    engine : NetworkEngine

    Returns
    -------
    names : tuple of str
        ``"<agent>.<entry>"`` per entry, agent by agent: the boundary observation entries,
        ``y_j``, ``yd_j`` (nodes 1..n) and ``tau1``, ``tau2``.
    space : gymnasium.spaces.Box
        Float32 bounds of one copy's state.
    """
    c = engine.config
    n = c.n_segments
    nb = _obs.N_BOUNDARY
    layout = engine.layout
    # backlash state bound: |tau| <= p (S + max(Br, -Bl)) with |v| <= S (nonlinear), S (ideal)
    S = engine.action_scale
    cmd_scale = layout.scale[_obs.SL_CMD]
    if c.actuator_nonlinearity:
        acts = c.scenario.actuators
        p = np.array([a.p for a in acts])
        br = np.array([a.Br for a in acts])
        bl = np.array([a.Bl for a in acts])
        tau_raw = p * (S + np.maximum(br, -bl))
    else:
        tau_raw = S
    tau_lim = np.maximum(np.max(tau_raw, axis=0) / cmd_scale, 1.0) * 1.001
    per_low = np.concatenate([layout.low[:nb], np.full(2 * n, -OBS_LIMIT), -tau_lim])
    per_high = np.concatenate([layout.high[:nb], np.full(2 * n, OBS_LIMIT), tau_lim])
    per_names = (
        list(layout.names[:nb])
        + [f"y_{j}" for j in range(1, n + 1)]
        + [f"yd_{j}" for j in range(1, n + 1)]
        + ["tau1", "tau2"]
    )
    names = tuple(f"{a}.{e}" for a in engine.agents for e in per_names)
    N = engine.n_agents
    space = gymnasium.spaces.Box(
        np.tile(per_low, N).astype(np.float32),
        np.tile(per_high, N).astype(np.float32),
        dtype=np.float32,
    )
    return names, space


class Front:
    """The attributes every front on one :class:`NetworkEngine` exposes (module docstring).

    A subclass sets ``self._engine`` (through :meth:`_init_front`, or to the engine of the
    env it wraps), its space dicts ``_observation_spaces`` and ``_action_spaces`` (agent ->
    space) and, if it draws, ``_renderer = None``.

    Attributes
    ----------
    _front : str
        The front's name at the start of its error messages (class attribute).
    _copies : int or slice
        The copies the per-copy properties show (class attribute): ``0`` for a ``B = 1``
        front (arrays of copy 0), ``slice(None)`` for a batched one (``(B, ...)`` arrays).
    _render_hint : str
        What :meth:`_draw` tells a caller without a ``render_mode`` to pass.
    """

    _front: ClassVar[str] = "front"
    _copies: ClassVar[int | slice] = slice(None)
    _render_hint: ClassVar[str] = "render_mode='rgb_array'"
    _engine: NetworkEngine
    _observation_spaces: dict[str, gymnasium.spaces.Box]
    _action_spaces: dict[str, gymnasium.spaces.Box]
    _renderer: BeamRenderer | None

    def _init_front(self, engine: NetworkEngine) -> None:
        """Set the static attributes derived from ``engine`` (the module docstring's list)."""
        config = engine.config
        layout = engine.layout
        self._engine = engine
        self.config = config
        self.possible_agents: list[str] = list(engine.agents)
        self.n_agents: int = engine.n_agents
        self.action_scale: np.ndarray = engine.action_scale
        self.layout: _obs.ObservationLayout = layout
        self.observation_names: tuple[str, ...] = layout.names
        self.observation_units: tuple[str, ...] = layout.units
        self.observation_scale: np.ndarray = layout.scale
        self.observation_index: dict[str, int] = layout.index
        self.sample_time: float = config.sample_time
        self.dt: float = config.dt
        self.frame_skip: int = config.frame_skip
        self.scenario = config.scenario
        self.render_mode: str | None = config.render_mode
        self.terminal_penalty: float = engine.terminal_penalty
        self.step_penalty: np.ndarray = engine.step_penalty
        self._renderer = None

    # ================================================================ the engine
    @property
    def engine(self) -> NetworkEngine:
        """The batched engine this front adapts (``B = 1`` for the single env)."""
        return self._engine

    @property
    def simulator(self) -> Any:
        """The physics of the engine's copies
        (:class:`~flexmas_env.core.simulator.NetworkSimulator`)."""
        return self._engine.sim

    @property
    def max_cycles(self) -> int:
        """Episode length in env steps (truncation); settable (PettingZoo's tests set it)."""
        return self._engine.max_cycles

    @max_cycles.setter
    def max_cycles(self, value: int) -> None:
        self._engine.max_cycles = value

    @property
    def horizon(self) -> float:
        """Episode length [s], ``max_cycles * sample_time``."""
        return self._engine.horizon

    @property
    def trigger_counts(self) -> np.ndarray:
        """Triggers so far in the episode, per agent and input, int (a copy): ``(N, 2)`` on
        the ``B = 1`` env, ``(B, N, 2)`` (each copy's current episode) on a batched front."""
        return self._engine.counts[self._copies].copy()

    # ==================================================================== spaces
    def _space(self, spaces: Mapping[str, Any], agent: str) -> gymnasium.spaces.Box:
        try:
            return spaces[agent]
        except (KeyError, TypeError):
            raise ValueError(
                f"{self._front}: unknown agent {agent!r}; agents are {self.possible_agents}"
            ) from None

    def observation_space(self, agent: str) -> gymnasium.spaces.Box:
        """The (cached) observation space of ``agent``: ``(D,)``, batched ``(B, D)``."""
        return self._space(self._observation_spaces, agent)

    def action_space(self, agent: str) -> gymnasium.spaces.Box:
        """The (cached) action space of ``agent``: ``(4,)``, batched ``(B, A)``."""
        return self._space(self._action_spaces, agent)

    def unscale_observation(self, obs: np.ndarray) -> np.ndarray:
        """Raw float64 values (SI units) of observations, shape ``(D,)`` or ``(..., D)``."""
        return self.layout.unscale(obs)

    # ============================================================ render, close
    def _get_renderer(self, mode: str) -> BeamRenderer:
        """The renderer (made at the first call, drawing in ``mode``, the ``render_mode``)."""
        if self._renderer is None:
            eng = self._engine
            consts = eng.consts
            self._renderer = BeamRenderer(eng.agents, consts.l, consts.references[:, 0], mode=mode)
        return self._renderer

    def _draw(self, b: int) -> np.ndarray | None:
        """Draw copy ``b`` (``rgb_array``: uint8 (H, W, 3); ``human``: a window, None); without
        a ``render_mode`` warn and return None."""
        if self.render_mode is None:
            warnings.warn(
                f"{self._front}: render() called without a render_mode; pass {self._render_hint}",
                stacklevel=3,
            )
            return None
        eng = self._engine
        return self._get_renderer(self.render_mode).draw(
            eng.profiles(b), eng.last_triggered[b], eng.counts[b], float(eng.times[b])
        )

    def close(self) -> None:
        """Close the render window, if any."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # ============================================================ copy, pickle
    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        if "_renderer" in state:
            state["_renderer"] = None  # a window is not state; it is reopened on demand
        return state

    def __copy__(self) -> Any:
        # an independent copy: sharing the state buffers could not branch a rollout
        return _copy.deepcopy(self)


class BatchedFront(Front):
    """A front of ``B`` copies: per-copy times and termination messages, the per-copy spaces.

    A subclass also sets ``_single_observation_spaces`` and ``_single_action_spaces``.
    """

    _single_observation_spaces: dict[str, gymnasium.spaces.Box]
    _single_action_spaces: dict[str, gymnasium.spaces.Box]
    # set by the subclass (the vector env) or taken over from the env a wrapper wraps
    num_envs: int
    autoreset_mode: str
    single_state_names: tuple[str, ...]
    single_state_space: gymnasium.spaces.Box

    def _init_wrapper(self, env: Any) -> None:
        """A wrapper's static attributes, taken over from the batched front ``env`` it wraps
        (:data:`WRAPPED_ATTRIBUTES`; ``possible_agents`` and ``agents`` as lists of their own),
        and its engine, from which the dynamic ones are read."""
        self._engine = env.engine
        for name in WRAPPED_ATTRIBUTES:
            setattr(self, name, getattr(env, name))
        self.possible_agents = list(env.possible_agents)
        self.agents = list(env.possible_agents)

    @property
    def times(self) -> np.ndarray:
        """Each copy's elapsed time [s], ``(B,)``."""
        return self._engine.times

    def termination_message(self, copy: int) -> str | None:
        """A sentence on copy ``copy``'s last termination (the entry, agent and value), or None."""
        return self._engine.termination_message(copy)

    def single_observation_space(self, agent: str) -> gymnasium.spaces.Box:
        """The per-copy observation space ``(D,)`` of ``agent``."""
        return self._space(self._single_observation_spaces, agent)

    def single_action_space(self, agent: str) -> gymnasium.spaces.Box:
        """The per-copy action space of ``agent``: ``Box(-1, 1, (A,))``."""
        return self._space(self._single_action_spaces, agent)


#: The reset of the copies ``mask``: their observations (or None: a layer whose
#: observations the layer below has restarted) and infos (rows outside ``mask`` unused).
RestartFn = Callable[[np.ndarray], tuple[np.ndarray | None, Mapping[str, np.ndarray]]]


class Autoreset:
    """The autoreset of a batched front, in place on a step's outputs (one implementation).

    ``next_step``: a copy that ended restarts at the next step instead of stepping: its
    outputs there are its reset's (observation and infos; reward 0, flags False).
    ``same_step``: a copy that ends restarts in the same step; the ending's observation and
    infos go to ``infos["final_observation"]`` and ``infos["final_info"]``, with the masks
    ``infos["_final_observation"]`` and ``infos["_final_info"]`` ``(B,)`` bool.

    The vector env applies it to the engine's copies; the mode wrapper, on the outputs of
    the vector env it wraps (which restarted the engine's copies already), to its own
    per-copy state and info keys. Both see the same restarting copies.

    Parameters
    ----------
    mode : {"next_step", "same_step"}
    num_envs : int

    Attributes
    ----------
    pending : ndarray of bool, shape (B,)
        ``next_step``: the copies that ended at the last step (the next step restarts
        them); always False in ``same_step``.
    """

    def __init__(self, mode: str, num_envs: int) -> None:
        self.mode = mode
        self.same_step = mode == "same_step"
        self.num_envs = num_envs
        self.pending = np.zeros(num_envs, dtype=bool)

    def reset(self) -> None:
        """Every copy just restarted (a reset): nothing pending."""
        self.pending = np.zeros(self.num_envs, dtype=bool)

    def step(
        self,
        rew: np.ndarray,
        term: np.ndarray,
        trunc: np.ndarray,
        infos: dict[str, Any],
        keys: Sequence[str] = (),
        restart: RestartFn | None = None,
        obs: np.ndarray | None = None,
        final: Callable[[], np.ndarray] | None = None,
    ) -> np.ndarray:
        """Restart the copies due at this step, in place on its outputs.

        Parameters
        ----------
        rew, term, trunc : ndarray, shape (B, N), (B,), (B,)
            The step's rewards and flags (``next_step``: the restarted copies' set to 0 and
            False).
        infos : dict
            The step's infos; the entries ``keys`` are this layer's (the restarted rows take
            the reset's values; in ``same_step`` copies of them before go to
            ``infos["final_info"]``).
        keys : sequence of str
            This layer's info keys.
        restart : callable, optional
            ``restart(mask) -> (obs or None, infos)``: reset the copies ``mask`` and give their
            new observations and the values of ``keys``. None: a layer without state of its
            own, which only needs to know which copies restarted.
        obs : ndarray, shape (B, ...), optional
            The step's observations, whose restarted rows take the reset's (None: the layer
            below restarted them).
        final : callable, optional
            ``same_step``: ``final()`` is the final observation of the restarting copies as
            this layer returns it (called before ``restart``); default a copy of ``obs``.
            When no copy restarts, ``infos["final_observation"]`` is None until
            :meth:`finish` sets it to the returned observation.

        Returns
        -------
        ndarray of bool, shape (B,)
            The copies restarted at this step.
        """
        if not self.same_step:
            mask = self.pending
            if restart is not None and mask.any():
                robs, rinfo = restart(mask)
                if obs is not None:
                    assert robs is not None  # a layer passing obs restarts its rows
                    obs[mask] = robs[mask]
                rew[mask] = 0.0
                term[mask] = False
                trunc[mask] = False
                for k in keys:
                    infos[k][mask] = rinfo[k][mask]
            self.pending = term | trunc
            return mask
        mask = term | trunc
        if restart is None:
            return mask
        finals = {k: infos[k].copy() for k in keys}
        final_obs = None
        if mask.any():
            if final is None:
                assert obs is not None  # without final(), the final observation is obs's
                final_obs = obs.copy()
            else:
                final_obs = final()
            robs, rinfo = restart(mask)
            if obs is not None:
                assert robs is not None  # a layer passing obs restarts its rows
                obs[mask] = robs[mask]
            for k in keys:
                infos[k][mask] = rinfo[k][mask]
        infos["final_observation"] = final_obs
        infos["_final_observation"] = mask
        if "final_info" in infos:
            infos["final_info"].update(finals)
        else:
            infos["final_info"] = finals
        infos["_final_info"] = mask.copy()
        return mask

    def finish(self, infos: dict[str, Any], obs: np.ndarray) -> None:
        """``same_step``: the final observation of a step where no copy restarted is the
        observation returned (a copy of ``obs``)."""
        if self.same_step and infos["final_observation"] is None:
            infos["final_observation"] = obs.copy()
