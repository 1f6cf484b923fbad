"""Staggered starts: training episodes that begin out of phase, from the tuned rule's states.

A learned policy trained on copies that all start at ``t = 0`` sees one phase of the
episode at a time (the first second's transient, then the steady state), so what it
learns late is never applied early. With staggered starts each training episode of a
copy begins at its own time ``t0`` in ``[0, T0]``, from the state the tuned
send-on-delta rule's closed loop (:class:`flexmas_env.reference.PaperETCController`
with ``trigger="send-on-delta"``) reaches there.

How (:class:`StartPool`)
------------------------
At the first reset of a :class:`~flexmas_env.learning.modes.ModeVectorEnv` with
``start_time_max = T0 > 0``, a twin of its vector env (a deep copy: the same copies,
seeds, parameters and disturbance phases, all at ``t = 0``) runs the tuned rule on
every copy up to ``T0``, and the pool keeps each copy's whole state every
:data:`START_SPACING` seconds: the beams, clocks, actuators' play, held commands and
trigger times (:meth:`~flexmas_env.core.engine.NetworkEngine.get_rows`), the copy's
parameters and disturbance phases, the command law's adaptive estimates and
``v_{k-1}`` and the rule's held command (the rule has no internal variable). A copy
whose episode ends during the warm-up (a broken constraint) contributes its
snapshots up to then. This costs one warm-up of ``T0`` per env, not one per episode.

Each new episode of copy ``b`` then draws, from the copy's own generator (so from
its seed, reproducibly), a grid time ``t0 = j * START_SPACING``, ``j`` uniform in
``0..J``, and a pool copy ``p`` uniform among those that reached ``t0``; ``j = 0`` keeps
the fresh episode the env has just drawn (its own parameters, at ``t = 0``), any
other ``j`` puts the copy into snapshot ``(p, j)``, its parameters and phases
included. The episode then lasts the env's horizon from ``t0``.
"""

from __future__ import annotations

import copy as _copy
from typing import Any

import numpy as np

from flexmas_env.reference.controller import PaperETCController
from flexmas_env.reference.gains import codesign_send_on_delta_params
from flexmas_env.reference.interface import CODESIGN_OPTIONS
from flexmas_env.reference.triggers import SendOnDeltaETC

__all__ = ["START_SPACING", "StartPool"]

#: Spacing of the pool's snapshots in time [s].
START_SPACING = 0.1


def _warmup_controller(venv: Any, command_law: str) -> PaperETCController:
    """The tuned rule on the law ``command_law`` (a variant), or with ``"codesign"`` (the
    ``schedule`` mode's) ``send-on-delta-codesign``: its thresholds and law."""
    if command_law != "codesign":
        return PaperETCController(venv, trigger="send-on-delta", variant=command_law)
    params = codesign_send_on_delta_params(venv.n_agents)
    trig = SendOnDeltaETC(params, scale=np.array(venv.action_scale))
    return PaperETCController(venv, trigger=trig, variant="practical", options=CODESIGN_OPTIONS)


def _gather(states: list[Any], picks: list[tuple[int, int]]) -> Any:
    """The rows ``picks = [(j, p), ...]`` of a list of snapshot dicts, in order."""
    first = states[0]
    if isinstance(first, dict):
        return {k: _gather([st[k] for st in states], picks) for k in first}
    if first is None:
        return None
    if isinstance(first, list):
        return [states[j][p] for j, p in picks]
    return np.stack([states[j][p] for j, p in picks])


class StartPool:
    """The tuned rule's states on a time grid, for the staggered starts of a mode env.

    Parameters
    ----------
    venv : FlexMASVectorEnv
        The mode env's vector env, every copy just reset at ``t = 0``.
    obs : ndarray float32, shape (B, N, D)
        Its observations.
    start_time_max : float
        ``T0`` [s], > 0.
    command_law : str
        The command-law variant (the mode's), whose state the copies take over; ``"codesign"``
        (``schedule``): ``send-on-delta-codesign``'s (the event rates of ``schedule`` start
        at 0 at ``t0``).

    Attributes
    ----------
    steps : ndarray of int, shape (J + 1,)
        The grid's sample indices ``k_j`` (``k_0 = 0``).
    reached : ndarray of bool, shape (J + 1, B)
        Whether pool copy ``p`` reached grid time ``j`` in its episode.
    """

    def __init__(self, venv: Any, obs: np.ndarray, start_time_max: float, command_law: str):
        dt = venv.sample_time
        B = venv.num_envs
        every = max(1, round(START_SPACING / dt))
        J = int(start_time_max / (every * dt) + 1e-9)
        self.steps = np.arange(J + 1, dtype=np.int64) * every
        twin = _copy.deepcopy(venv)
        twin.max_cycles = int(self.steps[-1]) + 1  # no copy truncates on the way
        ctl = _warmup_controller(twin, command_law)
        ctl.reset_batch(B)
        all_copies = np.ones(B, dtype=bool)
        rows = np.arange(B)
        alive = np.ones(B, dtype=bool)
        self.reached = np.zeros((J + 1, B), dtype=bool)
        self.reached[0] = True
        self._states: list[dict[str, Any]] = [{}]  # j = 0: the fresh episode, not stored
        wobs = obs
        for k in range(1, int(self.steps[-1]) + 1):
            wobs, _, term, trunc, _ = twin.step_arrays(ctl.act(wobs))
            alive &= ~(term | trunc)
            if k % every == 0:
                self.reached[k // every] = alive
                self._states.append(
                    {
                        "engine": twin.engine.get_rows(rows),
                        "law": ctl.law.get_rows(all_copies),
                        "held": ctl.held_command,
                    }
                )

    @property
    def n_times(self) -> int:
        """``J + 1``: the grid times, ``t = 0`` included."""
        return self.steps.size

    def draw(self, rng: np.random.Generator) -> tuple[int, int]:
        """``(j, p)``: a grid time uniform in ``0..J`` and a pool copy that reached it."""
        j = int(rng.integers(0, self.n_times))
        ok = np.flatnonzero(self.reached[j])
        return j, int(ok[rng.integers(0, ok.size)])

    def apply(self, env: Any, rows: np.ndarray, picks: list[tuple[int, int]]) -> None:
        """Put the copies ``rows`` (increasing) of the mode env ``env`` into the pool's
        snapshots ``picks`` (one ``(j, p)`` with ``j >= 1`` per row)."""
        if len(rows) == 0:
            return
        state = _gather(self._states[1:], [(j - 1, p) for j, p in picks])
        env.venv.engine.set_rows(rows, state["engine"])
        if env.law is not None:
            mask = np.zeros(env.num_envs, dtype=bool)
            mask[rows] = True
            env.law.set_rows(mask, state["law"])
            env.logic.held[rows] = state["held"]
