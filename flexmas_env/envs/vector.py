"""``flexmas_env.vector_env(num_envs=B)``: ``B`` copies of ``flexmas_v0`` in one batched engine.

A multi-agent vector env in the layout of VMAS: dicts agent -> arrays with a
leading batch axis, on the same :class:`~flexmas_env.core.engine.NetworkEngine` as
the single env (one step implementation), with Gymnasium 1.x ``VectorEnv``
conventions where they apply and PettingZoo's per-agent methods.

Spaces and shapes
-----------------
=====================================  ==============================================
``observation_space(agent)``           ``Box`` of shape ``(B, D)`` float32 (batched)
``single_observation_space(agent)``    the per-copy ``Box (D,)`` of ``parallel_env``
``action_space(agent)``                ``Box(-1, 1, (B, 4), float32)`` (batched)
``single_action_space(agent)``         ``Box(-1, 1, (4,), float32)``
``step`` returns                       ``obs[agent] (B, D)`` float32, ``rewards[agent] (B,)``,
                                       ``terminations[agent]`` / ``truncations[agent] (B,)``
                                       bool, ``infos``: a dict of numeric arrays (below)
=====================================  ==============================================

``step_arrays(actions (B, N, 4))`` and ``reset_arrays`` are the array interface
(``obs (B, N, D)``, ``rewards (B, N)``, ``terminated``/``truncated (B,)``); the dict
API is a view on them.

Infos
-----
A fixed set of keys (:data:`flexmas_env.core.engine.INFO_KEYS`) at every step from
reset on, each an array with a leading batch axis: the per-agent entries
``(B, N, ...)`` (agent axis in ``possible_agents`` order: ``u``, ``command``,
``triggered``, ``alpha``, ``beta``, ``margin``, ``violation`` ``(B, N, 2)``; the
``cost_*`` terms ``(B, N)``; ``termination_agents (B, N)`` bool), and per copy
``termination_reason (B,)`` int (``TERMINATION_REASONS[code]``) and
``observation_clipped (B,)`` bool. :meth:`FlexMASVectorEnv.termination_message`
gives a sentence on a copy's last termination.

Autoreset
---------
As ``gymnasium.vector.AutoresetMode``; ``autoreset_mode`` takes the enum
(``AutoresetMode.NEXT_STEP``, ``AutoresetMode.SAME_STEP``) or a string
(``"next_step"``/``"NextStep"``, ``"same_step"``/``"SameStep"``); ``DISABLED`` is
refused. ``venv.autoreset_mode`` is the string (``"next_step"`` or ``"same_step"``),
``venv.metadata["autoreset_mode"]`` the enum (what Gymnasium's wrappers, e.g.
``RecordEpisodeStatistics``, read).

* ``"next_step"`` (default): a copy that ended keeps its last observation; the
  next ``step`` restarts it instead of stepping it (its action is ignored whatever
  its values, NaN included, its reward 0, its flags False, its infos the reset infos).
  Every other copy's action must be finite (NaN and inf are refused).
* ``"same_step"``: a copy that ends restarts in the same call; the returned
  observation is the new episode's first, and the ending's observation and infos
  come in ``infos["final_observation"][agent] (B, D)`` and ``infos["final_info"]``
  (the step's info arrays), with the masks ``infos["_final_observation"]`` and
  ``infos["_final_info"]`` ``(B,)`` bool (numeric arrays, not Gymnasium's
  object arrays of None).

Seeding: ``reset(seed=s)`` seeds copy ``k`` with ``s + k`` (``s`` an integer, a numpy
integer or a 0-d integer array); ``reset(seed=[s0, s1, ...])`` gives each copy its
own; copy ``k`` then plays exactly the episodes of
``parallel_env(...).reset(seed=s + k)`` (each copy continues its own generator on
autoreset). Every keyword argument of :func:`flexmas_env.parallel_env` is accepted
(another is refused, naming it and listing the allowed ones).

The ``infos`` arrays are the caller's: none is a view of the engine's state.
"""

from __future__ import annotations

import inspect
from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium
import numpy as np
from gymnasium.vector import AutoresetMode

from flexmas_env.core.engine import INFO_KEYS, NetworkEngine
from flexmas_env.core.env_config import check_seed, make_config
from flexmas_env.core.options import (
    VECTOR_OPTIONS,
    check_autoreset_mode,
    check_num_envs,
    check_render_copy,
)
from flexmas_env.envs.base import METADATA, Autoreset, BatchedFront, state_names_and_space

__all__ = ["FlexMASVectorEnv", "vector_env"]

_ENUMS = {"next_step": AutoresetMode.NEXT_STEP, "same_step": AutoresetMode.SAME_STEP}
_ENV_OPTIONS = tuple(inspect.signature(make_config).parameters)


def _reset_mask(options: Mapping[str, Any] | None, num_envs: int) -> np.ndarray | None:
    """``options["reset_mask"]`` checked as Gymnasium checks it (one line), or None."""
    if not options or "reset_mask" not in options:
        return None
    mask = options["reset_mask"]
    where = "vector_env: options['reset_mask']"
    if not isinstance(mask, np.ndarray) or mask.dtype != np.bool_:
        raise ValueError(f"{where} must be a numpy array of dtype bool, got {mask!r}")
    if mask.shape != (num_envs,):
        raise ValueError(f"{where} must have shape ({num_envs},), got {mask.shape}")
    if not mask.any():
        raise ValueError(f"{where} must hold at least one True (a copy to reset)")
    return mask.copy()


class FlexMASVectorEnv(BatchedFront):
    """``B`` copies of ``flexmas_v0``; the module docstring documents it.

    The attributes it shares with the other fronts (``engine``, ``simulator``,
    ``max_cycles``, ``horizon``, ``trigger_counts``, ``times``, ``termination_message``, the
    spaces, ``action_scale``, ``layout``, the observation names and scales,
    ``sample_time``, ...) come from :class:`flexmas_env.envs.base.BatchedFront`, as
    ``(B, ...)`` arrays; the autoreset is :class:`flexmas_env.envs.base.Autoreset`.

    Parameters
    ----------
    num_envs : int
        ``B >= 1``.
    autoreset_mode : gymnasium.vector.AutoresetMode or str
        ``NEXT_STEP`` (``"next_step"``, ``"NextStep"``) or ``SAME_STEP``
        (``"same_step"``, ``"SameStep"``).
    render_copy : int
        The copy :meth:`render` draws, in ``[0, B)`` (settable).
    **kwargs
        Every keyword argument of :func:`flexmas_env.parallel_env`.
    """

    metadata = {**METADATA, "autoreset_mode": AutoresetMode.NEXT_STEP}
    _front = "vector_env"

    def __init__(
        self,
        num_envs: int = 1,
        autoreset_mode: str | AutoresetMode = "next_step",
        render_copy: int = 0,
        **kwargs: Any,
    ) -> None:
        unknown = [k for k in kwargs if k not in _ENV_OPTIONS]
        if unknown:
            raise ValueError(
                f"vector_env: unknown option(s) {unknown}; allowed: {list(VECTOR_OPTIONS)} and "
                f"the options of parallel_env {list(_ENV_OPTIONS)}"
            )
        num_envs = check_num_envs(num_envs)
        autoreset_mode = check_autoreset_mode(autoreset_mode)
        render_copy = check_render_copy(render_copy, num_envs)
        engine = NetworkEngine(make_config(**kwargs), num_envs)
        self._init_front(engine)
        self.num_envs = B = engine.num_envs
        self.autoreset_mode = autoreset_mode
        self.metadata = {**type(self).metadata, "autoreset_mode": _ENUMS[autoreset_mode]}
        self.agents = list(engine.agents)
        lo, hi = engine.layout.low, engine.layout.high
        single_obs = gymnasium.spaces.Box(lo, hi, dtype=np.float32)
        single_act = gymnasium.spaces.Box(-1.0, 1.0, shape=(4,), dtype=np.float32)
        obs_space = gymnasium.spaces.Box(
            np.broadcast_to(lo, (B, lo.size)), np.broadcast_to(hi, (B, hi.size)), dtype=np.float32
        )
        act_space = gymnasium.spaces.Box(-1.0, 1.0, shape=(B, 4), dtype=np.float32)
        agents = self.possible_agents
        self._single_observation_spaces = dict.fromkeys(agents, single_obs)
        self._single_action_spaces = dict.fromkeys(agents, single_act)
        self._observation_spaces = dict.fromkeys(agents, obs_space)
        self._action_spaces = dict.fromkeys(agents, act_space)
        self.single_state_names, self.single_state_space = state_names_and_space(engine)
        self._render_copy = render_copy
        self._autoreset = Autoreset(autoreset_mode, B)
        self._obs: np.ndarray | None = None

    # ================================================================ properties
    @property
    def render_copy(self) -> int:
        """The copy :meth:`render` draws, in ``[0, num_envs)``."""
        return self._render_copy

    @render_copy.setter
    def render_copy(self, value: int) -> None:
        self._render_copy = check_render_copy(value, self.num_envs)

    # ===================================================================== reset
    def _seeds(self, seed: int | Sequence[int | None] | None) -> list[int | None]:
        B = self.num_envs
        if seed is None:
            return [None] * B
        if isinstance(seed, (list, tuple)) or (isinstance(seed, np.ndarray) and seed.ndim):
            if len(seed) != B:
                raise ValueError(
                    f"vector_env: seed must hold {B} entries (one per copy), got {len(seed)}"
                )
            return [check_seed(s) for s in seed]
        s = check_seed(seed)
        assert s is not None  # seed is not None here
        return [s + k for k in range(B)]

    def reset_arrays(
        self, seed: int | Sequence[int | None] | None = None, options: dict | None = None
    ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Reset every copy, or those of ``options["reset_mask"]``; observations
        ``(B, N, D)`` and infos (arrays).

        ``reset_mask`` (Gymnasium's option): a ``(B,)`` bool array with at least one True;
        only those copies start new episodes (the others go on from their state, their
        observations are those of it). ``seed`` is then read as for a full reset and used
        for the masked copies only (an int ``s`` still gives copy ``k`` the seed ``s + k``).
        """
        if options is not None and not isinstance(options, Mapping):
            raise ValueError(f"vector_env: options must be a dict or None, got {options!r}")
        mask = _reset_mask(options, self.num_envs)
        seeds = self._seeds(seed)
        if mask is None:
            obs, infos = self._engine.reset(seeds)
            self._autoreset.reset()
        else:
            if self._obs is None:
                raise RuntimeError("vector_env: reset every copy before a masked reset")
            obs, infos = self._engine.reset([seeds[b] for b in np.flatnonzero(mask)], mask)
            self._autoreset.pending[mask] = False
        self._obs = obs
        return obs, infos

    def reset(
        self, seed: int | Sequence[int | None] | None = None, options: dict | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Reset every copy: ``obs[agent] (B, D)`` and the infos (arrays)."""
        obs, infos = self.reset_arrays(seed, options)
        return self._obs_dict(obs), infos

    # ====================================================================== step
    def step_arrays(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Step with actions ``(B, N, 4)``: obs ``(B, N, D)``, rewards ``(B, N)``,
        terminated and truncated ``(B,)``, infos (arrays; see the module docstring)."""
        if self._obs is None:
            raise RuntimeError("vector_env: call reset() before step()")
        pending = self._autoreset.pending
        if self.autoreset_mode == "next_step" and pending.any():
            A = np.asarray(actions)
            if A.shape == (self.num_envs, self.n_agents, 4) and A.dtype.kind in "fiu":
                # the copies restarted below: their actions are ignored, whatever their values
                A = A.astype(np.float64, copy=True)
                A[pending] = 0.0
                actions = A
        obs, rew, term, trunc, infos = self._engine.step(actions)
        infos["triggered"] = infos["triggered"].copy()  # the engine keeps it (render draws it)
        self._autoreset.step(rew, term, trunc, infos, INFO_KEYS, self._restart, obs)
        self._autoreset.finish(infos, obs)
        self._obs = obs
        if self.render_mode == "human":
            self.render()
        return obs, rew, term, trunc, infos

    def step(self, actions: Mapping[str, np.ndarray]):
        """Step with ``actions[agent] (B, 4)``; dicts of ``(B, ...)`` arrays out."""
        A = self._stack_actions(actions)
        obs, rew, term, trunc, infos = self.step_arrays(A)
        names = self.possible_agents
        if "final_observation" in infos:
            infos["final_observation"] = self._obs_dict(infos["final_observation"])
        return (
            self._obs_dict(obs),
            {a: rew[:, i] for i, a in enumerate(names)},
            dict.fromkeys(names, term),
            dict.fromkeys(names, trunc),
            infos,
        )

    def _stack_actions(self, actions: Mapping[str, np.ndarray]) -> np.ndarray:
        if not isinstance(actions, Mapping):
            raise ValueError(
                f"vector_env: actions must be a dict agent -> (B, 4) array, got "
                f"{type(actions).__name__}"
            )
        names = self._engine.agents
        if set(actions) != set(names):
            missing = [a for a in names if a not in actions]
            unknown = [a for a in actions if a not in names]
            raise ValueError(f"vector_env: missing agents {missing}, unknown agents {unknown}")
        B = self.num_envs
        out = np.empty((B, len(names), 4))
        for i, a in enumerate(names):  # stacking the dict; the step itself has no agent loop
            arr = np.asarray(actions[a])
            if arr.shape != (B, 4) or arr.dtype.kind not in "fiu":
                raise ValueError(
                    f"vector_env: {a}: action must be a real array of shape ({B}, 4), got "
                    f"{arr.dtype} {arr.shape}"
                )
            out[:, i] = arr
        return out

    def _obs_dict(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        return {a: obs[:, i] for i, a in enumerate(self.possible_agents)}

    # ===================================================================== state
    def state(self) -> np.ndarray:
        """Global states ``(B, state_dim)`` float32 (per copy as ``parallel_env().state()``)."""
        return self._engine.state()

    def _restart(self, mask: np.ndarray) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Reset the copies ``mask`` (the autoreset's ``restart``)."""
        return self._engine.reset(None, mask=mask)

    # ==================================================================== render
    def render(self, *args: Any, **kwargs: Any) -> np.ndarray | None:
        """Draw copy :attr:`render_copy` (``rgb_array``: uint8 (H, W, 3)); arguments ignored."""
        return self._draw(self.render_copy)

    def __repr__(self) -> str:
        return (
            f"FlexMASVectorEnv(num_envs={self.num_envs}, n_agents={self.n_agents}, "
            f"autoreset_mode={self.autoreset_mode!r})"
        )


def vector_env(
    num_envs: int = 1, autoreset_mode: str | AutoresetMode = "next_step", **kwargs: Any
) -> FlexMASVectorEnv:
    """``num_envs`` copies of ``flexmas_v0`` in one batched engine (module docstring)."""
    return FlexMASVectorEnv(num_envs=num_envs, autoreset_mode=autoreset_mode, **kwargs)


