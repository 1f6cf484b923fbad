"""A batched TorchRL env over the engine: ``B`` copies of ``flexmas_v0`` in one ``EnvBase``.

The ``[torchrl]`` extra (``pip install -e ".[torchrl]"``). This module imports torch,
torchrl and tensordict; ``import flexmas_env`` does not import it (import it explicitly)::

    from flexmas_env.envs.torchrl_env import FlexMASTorchRLEnv
    from torchrl.envs.utils import check_env_specs

    env = FlexMASTorchRLEnv(num_envs=64, frame_skip=10, horizon=2.0, seed=0)
    check_env_specs(env)
    td = env.rollout(100)          # td["next", "agents", "reward"]: (64, 100, 6, 1)

Layout (as TorchRL's VMAS env; ``B`` copies, ``N`` agents in one group ``"agents"``,
``D`` observation entries; every tensor has the leading batch axis ``B``):

====================================  =================  ===================================
key                                   shape              what
====================================  =================  ===================================
``("agents", "observation")``         ``(B, N, D)``      float32, ``Bounded`` by the layout
``("agents", "action")``              ``(B, N, 4)``      float32, ``Bounded(-1, 1)``
``("agents", "reward")``              ``(B, N, 1)``      float32 (the engine's, cast)
``("agents", "done" | "terminated"    ``(B, N, 1)``      bool, the copy's ending for every agent
| "truncated")``
``"done"``, ``"terminated"``,         ``(B, 1)``         bool, per copy
``"truncated"``
``"state"``                           ``(B, S)``         float32, ``vector_env().state()``;
                                                         on an abnormal ending clipped into
                                                         its bounds (NaN -> 0), as
                                                         ``parallel_env().state()`` is
``("agents", "info", key)``           ``(B, N, ...)``    every :data:`~.engine.INFO_KEYS`
                                                         entry: per-agent arrays keep their
                                                         trailing axis, per-agent scalars get
                                                         ``(B, N, 1)``, the per-copy
                                                         ``termination_reason`` and
                                                         ``observation_clipped`` are repeated
                                                         for every agent ``(B, N, 1)``;
                                                         floats as float32, flags as bool,
                                                         counts and codes as int64
====================================  =================  ===================================

``done = terminated | truncated``; a copy *terminates* on a constraint violation or an
abnormal state (with the terminal penalty in its rewards) and is *truncated* at
``max_cycles`` env steps.

Resets follow TorchRL's conventions: the env never restarts a copy by itself;
``reset()`` restarts every copy, and ``reset(td)`` with a ``"_reset"`` mask ``(B, 1)``
(or ``("agents", "_reset")`` ``(B, N, 1)``) restarts only the masked copies, the
others keep their state (the collectors and ``rollout`` do this after an ending).
Seeding: ``set_seed(s)`` (or ``seed=s``) makes copy ``k``'s next reset the reset of
``parallel_env(...).reset(seed=s + k)``; later resets continue each copy's own
generator, so copy ``k`` plays exactly the episodes of that single env (the engine's
seeding). ``set_seed`` returns ``s + B``, the first seed no copy uses.

The options are those of :func:`flexmas_env.parallel_env`, as objects or as plain data
(``scenario="paper"``, ``{"generator": "random", "n_agents": 12, "seed": 3}``,
``reward_weights`` as a dict...; :func:`flexmas_env.core.plain_data.env_kwargs_from_data`), so a
YAML or JSON config can be passed as ``FlexMASTorchRLEnv(num_envs, **config)``.

Runs on torchrl 0.14 (the ``dev`` extra) and on torchrl 0.10-0.11 (what BenchMARL 1.5.2
needs). The engine runs on the CPU in NumPy; ``device`` only places the tensors.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from flexmas_env.core.engine import INFO_KEYS, TERMINATION_REASONS, NetworkEngine
from flexmas_env.core.env_config import check_seed
from flexmas_env.core.plain_data import ENV_OPTIONS, env_kwargs_from_data
from flexmas_env.envs.vector import FlexMASVectorEnv

__all__ = ["FlexMASTorchRLEnv", "GROUP", "PER_COPY_INFO_KEYS"]

#: The one agent group (TorchRL's and BenchMARL's name for it, as VMAS's).
GROUP = "agents"
#: Info entries the engine gives per copy ``(B,)``; here repeated for every agent.
PER_COPY_INFO_KEYS = ("termination_reason", "observation_clipped")
#: Number of transmit inputs per agent (``cost_triggers`` counts 0..2 per step).
_N_INPUTS = 2


def _seed_value(seed: Any) -> int:
    s = check_seed(seed)
    if s is None:
        raise ValueError("FlexMASTorchRLEnv: seed must be an integer >= 0")
    return s


class FlexMASTorchRLEnv(EnvBase):
    """``B`` copies of ``flexmas_v0`` as one TorchRL env with ``batch_size=[B]``.

    The module docstring documents the layout, resets and seeding.

    Parameters
    ----------
    num_envs : int
        ``B >= 1``, the copies (TorchRL's batch size).
    seed : int, optional
        Calls :meth:`set_seed` (copy ``k`` starts from ``seed + k``).
    device : torch device, optional
        Where the tensors go (default CPU; the simulation runs in NumPy on the CPU).
    render_copy : int
        The copy :meth:`render` draws.
    **kwargs
        The options of :func:`flexmas_env.parallel_env`, as objects or plain data.

    Attributes
    ----------
    vector_env : FlexMASVectorEnv
        The batched front whose engine this env drives (spaces, names, scales,
        ``termination_message(k)``); its own ``step``/``reset`` are not used.
    group_map : dict
        ``{"agents": [agent names]}``.
    """

    _batch_locked = True

    def __init__(
        self,
        num_envs: int = 1,
        *,
        seed: int | None = None,
        device: Any = None,
        render_copy: int = 0,
        **kwargs: Any,
    ) -> None:
        unknown = [k for k in kwargs if k not in ENV_OPTIONS]
        if unknown:
            raise ValueError(
                f"FlexMASTorchRLEnv: unknown option(s) {unknown}; the options are "
                f"num_envs, seed, device, render_copy and those of parallel_env: "
                f"{list(ENV_OPTIONS)}"
            )
        env_kwargs = env_kwargs_from_data(kwargs, check=False)
        venv = FlexMASVectorEnv(num_envs=num_envs, render_copy=render_copy, **env_kwargs)
        B = venv.num_envs
        super().__init__(device=torch.device("cpu") if device is None else device, batch_size=[B])
        self.vector_env = venv
        self._engine = venv.engine
        self.num_envs = B
        self.n_agents = N = venv.n_agents
        self.agent_names = list(venv.possible_agents)
        self.group_map = {GROUP: list(self.agent_names)}
        self._pending_seeds: dict[int, int] = {}
        self._started = False
        self._term = np.zeros(B, dtype=bool)
        self._trunc = np.zeros(B, dtype=bool)
        self._info: dict[str, np.ndarray] = {}
        st = venv.single_state_space
        self._state_low = st.low.astype(np.float32)
        self._state_high = st.high.astype(np.float32)
        self._cpu = torch.device("cpu")
        self._b, self._bn = torch.Size([B]), torch.Size([B, N])
        self._make_specs(B, N)
        if seed is not None:
            self.set_seed(seed)

    # ================================================================== specs
    def _make_specs(self, B: int, N: int) -> None:
        dev = self.device
        venv = self.vector_env
        obs_box = venv.single_observation_space(self.agent_names[0])
        D = obs_box.shape[0]
        lo = torch.as_tensor(obs_box.low, dtype=torch.float32).expand(B, N, D)
        hi = torch.as_tensor(obs_box.high, dtype=torch.float32).expand(B, N, D)
        S = self._state_low.size
        infos = self._probe_infos()
        info_specs = {}
        for key in INFO_KEYS:
            shape = self._info_shape(key, infos[key], B, N)
            kind = infos[key].dtype.kind
            if kind == "b":
                info_specs[key] = Categorical(2, shape=shape, dtype=torch.bool, device=dev)
            elif key == "termination_reason":
                info_specs[key] = Categorical(
                    len(TERMINATION_REASONS), shape=shape, dtype=torch.int64, device=dev
                )
            elif key == "cost_triggers":
                info_specs[key] = Categorical(
                    _N_INPUTS + 1, shape=shape, dtype=torch.int64, device=dev
                )
            else:
                info_specs[key] = Unbounded(shape=shape, dtype=torch.float32, device=dev)
        self.observation_spec = Composite(
            {
                GROUP: Composite(
                    observation=Bounded(lo, hi, shape=(B, N, D), dtype=torch.float32, device=dev),
                    info=Composite(info_specs, shape=(B, N), device=dev),
                    shape=(B, N),
                    device=dev,
                ),
                "state": Bounded(
                    torch.as_tensor(self._state_low).expand(B, S),
                    torch.as_tensor(self._state_high).expand(B, S),
                    shape=(B, S),
                    dtype=torch.float32,
                    device=dev,
                ),
            },
            shape=(B,),
            device=dev,
        )
        self.action_spec = Composite(
            {
                GROUP: Composite(
                    action=Bounded(-1.0, 1.0, shape=(B, N, 4), dtype=torch.float32, device=dev),
                    shape=(B, N),
                    device=dev,
                )
            },
            shape=(B,),
            device=dev,
        )
        self.reward_spec = Composite(
            {
                GROUP: Composite(
                    reward=Unbounded(shape=(B, N, 1), dtype=torch.float32, device=dev),
                    shape=(B, N),
                    device=dev,
                )
            },
            shape=(B,),
            device=dev,
        )

        def flags(shape):
            return {
                k: Categorical(2, shape=shape, dtype=torch.bool, device=dev)
                for k in ("done", "terminated", "truncated")
            }

        self.done_spec = Composite(
            {**flags((B, 1)), GROUP: Composite(flags((B, N, 1)), shape=(B, N), device=dev)},
            shape=(B,),
            device=dev,
        )

    def _probe_infos(self) -> dict[str, np.ndarray]:
        """The info arrays of a reset of a one-copy engine on the same options (their keys,
        dtypes and shapes; this env's own generators are untouched)."""
        _, infos = NetworkEngine(self.vector_env.config, 1).reset([0])
        return infos

    @staticmethod
    def _info_shape(key: str, arr: np.ndarray, B: int, N: int) -> tuple[int, ...]:
        if key in PER_COPY_INFO_KEYS or arr.ndim == 2:
            return (B, N, 1)
        return (B, N, *arr.shape[2:])

    # ================================================================ seeding
    def _set_seed(self, seed: int | None) -> None:
        if seed is None:
            self._pending_seeds = {}
            return
        s = _seed_value(seed)
        self._pending_seeds = {k: s + k for k in range(self.num_envs)}

    def set_seed(self, seed: int | None = None, static_seed: bool = False) -> int | None:
        """Seed copy ``k``'s next reset with ``seed + k``; returns ``seed + B`` (the next free
        seed; ``seed`` itself with ``static_seed=True``)."""
        self._set_seed(seed)
        if seed is None or static_seed:
            return seed
        return int(seed) + self.num_envs

    # ================================================================== reset
    def _reset_mask(self, tensordict: TensorDictBase | None) -> np.ndarray | None:
        """The copies to restart (None: all)."""
        if tensordict is None:
            return None
        B = self.num_envs
        masks = [tensordict.get(key, None) for key in ("_reset", (GROUP, "_reset"))]
        masks = [m for m in masks if m is not None]
        if not masks:
            return None
        mask = np.zeros(B, dtype=bool)
        for m in masks:
            mask |= m.reshape(B, -1).any(-1).cpu().numpy()
        return mask

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        mask = self._reset_mask(tensordict) if self._started else None
        eng = self._engine
        if mask is None:
            rows = np.arange(self.num_envs)
        else:
            rows = np.flatnonzero(mask)
        if rows.size:
            seeds = [self._pending_seeds.pop(int(b), None) for b in rows]
            obs, infos = eng.reset(
                None if all(s is None for s in seeds) else seeds,
                None if mask is None else mask,
            )
            self._obs = obs
            if mask is None:
                self._info = infos
            else:  # new arrays: the step's may be the engine's own
                for k in INFO_KEYS:
                    merged = self._info[k].copy()
                    merged[rows] = infos[k][rows]
                    self._info[k] = merged
            self._started = True
            self._term = self._term.copy()
            self._trunc = self._trunc.copy()
            self._term[rows] = False
            self._trunc[rows] = False
        return self._output(self._obs, None, self._term, self._trunc, self._info)

    # =================================================================== step
    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get((GROUP, "action"))
        A = action.detach().cpu().numpy()
        obs, rew, term, trunc, infos = self._engine.step(A)
        self._obs = obs
        self._term = term
        self._trunc = trunc
        self._info = infos
        return self._output(obs, rew, term, trunc, infos)

    # ================================================================ outputs
    def _output(
        self,
        obs: np.ndarray,
        rew: np.ndarray | None,
        term: np.ndarray,
        trunc: np.ndarray,
        infos: dict[str, np.ndarray],
    ) -> TensorDictBase:
        B, N = self.num_envs, self.n_agents
        cpu = self._cpu
        # every tensor owns its memory (astype copies): the engine reuses some of its arrays
        done = term | trunc
        flags = np.stack([done, term, trunc])  # (3, B)
        copy_flags = torch.from_numpy(flags.reshape(3, B, 1))
        agent_flags = torch.from_numpy(np.repeat(flags.reshape(3, B, 1, 1), N, axis=2))
        info = {}
        with np.errstate(over="ignore", invalid="ignore"):  # an abnormal ending's huge values
            for key in INFO_KEYS:
                arr = infos[key]
                if key in PER_COPY_INFO_KEYS:
                    arr = np.repeat(arr.reshape(B, 1, 1), N, axis=1)
                elif arr.ndim == 2:
                    arr = arr[..., None]
                info[key] = torch.from_numpy(arr.astype(_TORCH_DTYPE[arr.dtype.kind]))
        state = self._engine.state()
        bad = infos["observation_clipped"]  # the copies whose state failed the engine's bounds
        if bad.any():  # clipped into the state space, NaN -> 0 (as parallel_env().state())
            st = np.nan_to_num(state[bad], nan=0.0)
            state[bad] = np.clip(st, self._state_low, self._state_high)
        bn = self._bn
        agents = {
            "observation": torch.from_numpy(obs.astype(np.float32)),
            "info": _td(info, bn, cpu),
            "done": agent_flags[0],
            "terminated": agent_flags[1],
            "truncated": agent_flags[2],
        }
        if rew is not None:
            agents["reward"] = torch.from_numpy(rew.astype(np.float32)[..., None])
        out = _td(
            {
                GROUP: _td(agents, bn, cpu),
                "state": torch.from_numpy(state),
                "done": copy_flags[0],
                "terminated": copy_flags[1],
                "truncated": copy_flags[2],
            },
            self._b,
            cpu,
        )
        return out if self.device == cpu else out.to(self.device)

    # ================================================================= extras
    @property
    def engine(self):
        """The batched :class:`~flexmas_env.core.engine.NetworkEngine`."""
        return self._engine

    @property
    def max_cycles(self) -> int:
        """Episode length in env steps (truncation)."""
        return self._engine.max_cycles

    def termination_message(self, copy: int) -> str | None:
        """A sentence on copy ``copy``'s last termination, or None."""
        return self.vector_env.termination_message(copy)

    def render(self, mode: str | None = None, **kwargs: Any) -> np.ndarray | None:
        """Copy ``render_copy`` drawn by :meth:`FlexMASVectorEnv.render` (needs a ``render_mode``;
        ``rgb_array``: uint8 ``(H, W, 3)``); the arguments are ignored."""
        return self.vector_env.render()

    def __repr__(self) -> str:
        return (
            f"FlexMASTorchRLEnv(num_envs={self.num_envs}, n_agents={self.n_agents}, "
            f"batch_size={self.batch_size}, device={self.device})"
        )


#: The tensors' numpy dtypes by the engine's dtype kind (floats as float32, as TorchRL's).
_TORCH_DTYPE = {"f": np.float32, "b": np.bool_, "i": np.int64, "u": np.int64}


def _td(source: dict, batch_size: torch.Size, device: torch.device) -> TensorDict:
    """A TensorDict of tensors already checked by construction (shapes, devices): without
    the constructor's per-entry validation where tensordict has the fast path."""
    new = getattr(TensorDict, "_new_unsafe", None)
    if new is None:
        return TensorDict(source, batch_size=batch_size, device=device)
    return new(source, batch_size=batch_size, device=device)
