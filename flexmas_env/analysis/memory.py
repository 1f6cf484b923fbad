"""The memory a run needs, estimated from its shapes, and the check against what is free.

A run's arrays are sized by its options before anything is computed: the batched
engine by ``num_envs`` copies of ``N`` agents with ``2 (n_segments + 1)`` states each
(and, with ``param_spread``, a step matrix per copy), a recorded episode by its
``max_cycles`` steps. :func:`estimate_memory` adds those sizes up, without building
anything, so that a command can refuse a run that cannot fit *before* it builds the
env or writes a file, with one line saying how much it would need
(:func:`check_memory`); ``flexmas-eval`` and ``flexmas-train`` both use it.

The estimate counts the large arrays (their shapes are in the code that allocates
them: :class:`~flexmas_env.core.engine.NetworkEngine`, :func:`flexmas_env.analysis.rollout.rollout`
and :func:`~flexmas_env.analysis.rollout.rollout_batch_iter`, SB3's buffers) with an allowance
for the temporaries of a step; it is meant to be within a factor of about 2 above
what the run allocates (``tests/envs/test_hostile_inputs.py`` measures it), never far below.
Python objects, the interpreter and the libraries are not counted.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from flexmas_env.core.env_config import EnvConfig, make_config
from flexmas_env.core.observations import N_BOUNDARY
from flexmas_env.core.reward import REWARD_TERMS
from flexmas_env.physics.step_blocks import BLOCK_CHUNK, N_SIGNALS
from flexmas_env.validation import available_memory, format_bytes

__all__ = ["MemoryEstimate", "estimate_memory", "check_memory"]

#: Bytes per float64 and float32 entry.
_F8, _F4 = 8, 4
#: Per copy and agent: the info entries of a step (u, command, margins, costs, ...).
_INFO_ENTRIES = 40
#: Per agent slot of a learner's VecEnv and network, live during a step: SB3's info
#: dicts and the policy's tensors (measured: about 1.7 KiB per slot for the infos).
_LEARNER_SLOT_BYTES = 4096
#: A recording's temporaries beyond its buffers (slicing, the metrics' passes) and the
#: fixed cost of measuring an episode (measured: the buffers' sum is within 10 %).
_SLACK, _METRICS = 1.3, 2 * 2**20
#: Observation entries a mode env may append (measurement error, sliding variable, ...).
_MODE_EXTRA_OBS = 8
#: SB3's defaults when a config does not set them.
_SB3_DEFAULTS = {"ppo": ("n_steps", 2048), "sac": ("buffer_size", 1_000_000)}


@dataclass(frozen=True)
class MemoryEstimate:
    """Bytes per part of a run (``parts``: name -> bytes, floats so a huge one cannot
    overflow) and a short description of the shapes behind each."""

    parts: tuple[tuple[str, float, str], ...]

    @property
    def total(self) -> float:
        return float(sum(b for _, b, _ in self.parts))

    def __add__(self, other: MemoryEstimate) -> MemoryEstimate:
        return MemoryEstimate(self.parts + other.parts)

    def times(self, k: int, why: str) -> MemoryEstimate:
        """``k`` of these at once (``--jobs`` workers each running one)."""
        if k == 1:
            return self
        return MemoryEstimate(
            tuple((f"{name} x{k} ({why})", b * k, d) for name, b, d in self.parts)
        )

    def text(self) -> str:
        """``about 58 GiB of memory (recording: 2e+07 steps x 6 agents x 1 episode, 57 GiB;
        ...)``: the total and the parts, largest first."""
        shown = sorted(self.parts, key=lambda p: -p[1])
        body = "; ".join(f"{name}: {d}, {format_bytes(b)}" for name, b, d in shown if b > 0)
        return f"about {format_bytes(self.total)} of memory ({body})"


def _config(env_kwargs: Any) -> Any:

    if isinstance(env_kwargs, EnvConfig):
        return env_kwargs
    return make_config(**dict(env_kwargs))


def estimate_memory(
    env_kwargs: Mapping[str, Any] | Any,
    num_envs: int = 1,
    *,
    recorded_copies: int = 0,
    learner: str | None = None,
    learner_size: int | None = None,
) -> MemoryEstimate:
    """The memory of one env (``num_envs`` copies) and what is recorded or learned on it.

    Parameters
    ----------
    env_kwargs : dict or EnvConfig
        Keyword arguments of ``parallel_env`` / ``vector_env`` (checked by
        :func:`flexmas_env.core.env_config.make_config`: a bad one raises its ``ValueError``).
    num_envs : int
        Copies in the batched engine.
    recorded_copies : int
        Episodes recorded at once (every step, for the metrics): ``1`` is
        :func:`flexmas_env.analysis.rollout.rollout`'s layout, more is one
        :func:`~flexmas_env.analysis.rollout.rollout_batch_iter` chunk of that many copies
        (the engine then has that many copies too). ``0``: nothing recorded.
    learner : {"ppo", "sac"}, optional
        An SB3 learner on the ``num_envs * N`` agent slots.
    learner_size : int, optional
        PPO's ``n_steps`` (per slot) or SAC's ``buffer_size`` (transitions); default
        SB3's (2048, 1 000 000).

    Long for its memory model: one term per part of a run, each with the reason for its size.
    """

    c = _config(env_kwargs)
    N = c.scenario.n_agents
    n = c.n_segments
    S = 2 * (n + 1)  # states per agent
    R = S + 2 + N_SIGNALS  # one row of the simulator's buffer
    D = N_BOUNDARY + (n if c.observation_mode == "profile" else 0)
    T = float(c.max_cycles)
    K = 0
    dist = c.scenario.disturbance
    if c.randomize_disturbance_phase and hasattr(dist, "phase"):
        K = int(getattr(dist.phase, "shape", (0,))[-1])
    B = max(int(num_envs), int(recorded_copies), 1)
    parts: list[tuple[str, float, str]] = []

    # ------------------------------------------------------------------ the engine
    per_copy = N * (3 * R * _F8 + D * (2 * _F4 + _F8) + _INFO_ENTRIES * _F8)
    per_copy += 2 * N * 2 * K * _F8
    shared = 8 * N * (S + 2) * R * _F8 + 2**20  # step matrices, models, caches
    if c.param_spread > 0.0:
        # each copy-agent its own step block, held once (the per-copy store); the blocks
        # are built in batches of BLOCK_CHUNK whose temporaries (about 16 augmented
        # matrices and blocks each) do not grow with B
        per_copy += N * (S + 2) * R * _F8
        shared += 16 * BLOCK_CHUNK * (S + 2) * R * _F8
    copies = f"{B} {'copy' if B == 1 else 'copies'}"
    parts.append(("engine", B * per_copy + shared, f"{copies} x {N} agents x {S} states"))

    # ------------------------------------------------------------------ recording
    n_terms = len(REWARD_TERMS)
    n_nodes = n + 1
    step = (7 + n_terms) * _F8 + 4 * _F8  # u, command, triggered, terms, reward; held, cont.
    trajectory = T * N * ((7 + n_terms) * _F8 + D * _F8)  # one episode while it is measured
    if recorded_copies == 1:
        rec = _SLACK * (T * N * (n_nodes * _F8 + D * _F4 + step) + trajectory) + _METRICS
        parts.append(("recording", rec, f"{T:.3g} steps x {N} agents x 1 episode"))
    elif recorded_copies > 1:
        Bc = int(recorded_copies)
        profiles = min(T, 1000.0) * N * Bc * n_nodes * _F8  # profile_every keeps ~1000
        rec = T * N * (Bc * (D * _F4 + _F8 + step) + step) + profiles + trajectory
        rec = _SLACK * rec + _METRICS
        parts.append(("recording", rec, f"{T:.3g} steps x {N} agents x {Bc} copies"))

    # ------------------------------------------------------------------ a learner
    if learner is not None:
        key, default = _SB3_DEFAULTS[learner]
        size = float(default if learner_size is None else learner_size)
        slots = B * N
        Dm = D + _MODE_EXTRA_OBS
        if learner == "ppo":  # RolloutBuffer: n_steps x slots of obs, action and 6 scalars,
            buf = 2 * size * slots * (Dm + 4 + 6) * _F4  # flattened (a copy) for training
            what = f"PPO rollout buffer, n_steps {size:.0f} x {slots} slots"
        else:  # ReplayBuffer: obs and next obs, action, reward, done, timeout
            buf = size * (2 * Dm + 4 + 3) * _F4
            what = f"SAC replay buffer, buffer_size {size:.3g} transitions"
        parts.append(("learner", buf + slots * _LEARNER_SLOT_BYTES, what))
    return MemoryEstimate(tuple(parts))


#: What to change, by the largest part.
_HINTS = {
    "engine": "use fewer copies (num_envs) or fewer agents or segments",
    "recording": "shorten the episodes (horizon, or a larger dt) or record fewer copies at "
    "once (--batch, final_eval.batch)",
    "episodes": "give fewer seeds (--seeds, --episodes)",
    "learner": "use a smaller buffer (algo_kwargs.n_steps, algo_kwargs.buffer_size) or fewer "
    "copies (num_envs)",
}


class NotEnoughMemory(ValueError):
    """The run would need more memory than is available (one line)."""


def check_memory(*estimates: MemoryEstimate, available: int | None = None) -> MemoryEstimate:
    """Refuse a run whose estimated memory exceeds what is available.

    The estimates are summed (parts alive at the same time). ``available`` defaults
    to :func:`available_memory`; when that is unknown only a run that could not be
    addressed at all (more than 2**63 bytes) is refused.

    Raises
    ------
    NotEnoughMemory
        A ``ValueError``, one line: how much the run would need, of what, and how much
        is available.
    """
    total = MemoryEstimate(tuple(p for e in estimates for p in e.parts))
    free = available_memory() if available is None else available
    limit = float(free) if free is not None else float(2**63)
    need = total.total
    if not math.isfinite(need) or need > limit:
        have = f"the {format_bytes(free)} available" if free is not None else "what can exist"
        largest = max(total.parts, key=lambda p: p[1])[0].split(" ")[0]
        raise NotEnoughMemory(
            f"this run would need {total.text()}, more than {have}; {_HINTS[largest]}"
        )
    return total
