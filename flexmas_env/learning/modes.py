"""Control modes for learned policies: wrappers over the vector env, batched like it.

The env stays physics and API: its action is always ``[command1, command2,
flag1, flag2]`` per agent. A mode decides which part of that action a learned
policy produces and which part the paper's command law (26)-(28)
(:class:`flexmas_env.reference.CommandLaw`) produces:

================  =====================  ================================================
mode              policy action (per     what reaches the env
                  agent)
================  =====================  ================================================
``full``          ``Box(-1, 1, (4,))``   the policy's action itself (identity wrapper)
``trigger``       ``Box(-1, 1, (2,))``   the law's command ``v_k``, held between the
                  (transmit flags)       transmissions the policy decides (a learned
                                         event trigger)
``residual``      ``Box(-1, 1, (4,))``   ``v_k + residual_fraction * action_scale * c``
                  ``[c1, c2, a1, a2]``   (``c`` clipped to ``[-1, 1]``), transmitted as in
                                         ``threshold`` with the exponents ``a``; held for
                                         ``decision_interval`` (action 0: the tuned rule)
``safe-trigger``  ``Box(-1, 1, (2,))``   as ``trigger``, and an input transmits anyway
                                         whenever ``|vartheta_{k-1} - v_k| >=
                                         c_s S + r_s |vartheta_{k-1}|``
``threshold``     ``Box(-1, 1, (2,))``   the law's command ``v_k``, transmitted by the
                  (``a_m`` per input)    tuned send-on-delta rule with ``c_m, r_m`` times
                                         ``10**a_m``, held for ``decision_interval``
``schedule``      ``Box(-1, 1, (5,))``   as ``threshold`` on ``send-on-delta-codesign``, the
                  ``[b1, b2, b_phi,      law's ``k_m`` and ``phi_floor`` set by ``b``
                  a1, a2]``              (:mod:`~flexmas_env.learning.schedule`; action 0:
                                         ``send-on-delta-codesign`` bit for bit);
                                         ``free_knobs`` fixes the others at 0
================  =====================  ================================================

``threshold`` (a learned trigger that starts as the best hand-tuned one)
-----------------------------------------------------------------------
The policy sets the thresholds of the mixed send-on-delta rule
(:class:`flexmas_env.reference.triggers.SendOnDeltaETC`, tuned values
:data:`flexmas_env.reference.gains.TUNED_SEND_ON_DELTA`): input ``m`` transmits at
sample ``k`` when ``|vartheta_{k-1} - v_k| >= 10**a_m (c_m S_m + r_m |vartheta_{k-1}|)``,
``S_m`` the action scale, ``a_m`` the action clipped to ``[-1, 1]`` (a decade either
way). ``a = 0`` is exactly the tuned rule: with a zero action the closed loop is
bit for bit ``send-on-delta-practical`` (:class:`PaperETCController` with
``trigger="send-on-delta"``), first-sample transmission included, so an untrained
policy (action means 0) is the best hand-designed trigger and learning is measured
against it (``residual`` adds a command correction to the same transmissions).
One policy step is one decision: the action is held for
``decision_interval`` seconds (default :data:`~.decisions.DEFAULT_DECISION_INTERVAL`, 10 ms:
a whole number ``K`` of samples), the rule decides at every sample, and the step's reward
is the sum over its samples (the discount ``gamma`` is per decision: ``gamma**(1/K)``
per sample). A decision is shorter when a copy's episode ends inside it (the step
stops at that sample for every copy), and a step that restarts a copy
(``next_step`` autoreset) is one sample long.

Staggered starts (``start_time_max``, any mode: a stationary training distribution)
---------------------------------------------------------------------------------
With ``start_time_max = T0 > 0`` every episode of a copy starts at its own time
``t0`` on a 0.1 s grid in ``[0, T0]``, drawn from the copy's generator (so from its
seed, reproducibly), from the state that the tuned rule's closed loop
(``send-on-delta`` on this mode's command law) reaches there: the beams, clocks,
actuators' play, held commands and trigger times, the copy's parameters and
disturbance phases, the command law's adaptive estimates and ``v_{k-1}`` and the
mode's held command (:mod:`~flexmas_env.learning.staggered_starts`: one warm-up of ``T0``
at the first reset, snapshots every 0.1 s). The episode then lasts the env's ``horizon`` from
``t0``, its event count starting at 0; :attr:`ModeVectorEnv.start_steps` gives each
copy's ``t0`` in samples. Time entries are scaled by a fixed 20 s, not the horizon,
so a policy trained on 2 s episodes from ``t0`` sees the times of a 20 s evaluation.
Evaluation (``flexmas-eval``) always starts at ``t = 0``.

Order of operations at sample ``k`` (the paper's, as in :class:`PaperETCController`)
---------------------------------------------------------------------------------
The observation returned at sample ``k`` already carries the law's view of it:
``v_k, s_k = law(obs_k)`` is computed when ``obs_k`` arrives (at reset or at the
end of the previous step), and the extra entries are ``e_k = vartheta_{k-1} - v_k``
and ``s_k``. Then ``step_arrays(actions_k)``:

1. flags: the policy's (``> 0``), or-ed in ``safe-trigger`` with the forced ones
   ``|e_k| >= c_s S + r_s |vartheta_{k-1}|``; in ``threshold`` the rule's;
2. ``vartheta_k = where(flag, command_k, vartheta_{k-1})`` with ``command_k = v_k``
   (``residual``: plus the correction); raw, unclipped values, as the controller's;
3. ``law.advance()``: the adaptive laws (27)-(28) over the sample;
4. env step with ``[clip(vartheta_k / action_scale, -1, 1), +-1 flags]`` (float32,
   exactly the controller's action);
5. ``v_{k+1}, s_{k+1} = law(obs_{k+1})`` and the extended observation.

Nothing is forced at an episode's first sample (``vartheta_{-1} = 0``, so a policy
that does not transmit holds a zero command; the paper's triggers transmit
there). With a policy that transmits exactly where the paper's trigger would
(a :class:`~flexmas_env.reference.triggers.Trigger` fed :attr:`ModeVectorEnv.measurement_error`,
:attr:`~ModeVectorEnv.sliding_variable`, :attr:`~ModeVectorEnv.held_command` and
:attr:`~ModeVectorEnv.sample_times`), ``trigger`` mode is bit for bit the
``paper-etc`` closed loop (:class:`PaperETCController` on the plain vector env).

The extra observation entries (after the env's ``D``)
-----------------------------------------------------
=============  ======================================  ===============================
name           raw value (units of the command / s)    scale (``scaled = raw / scale``)
=============  ======================================  ===============================
``err1/2``     ``e_k = vartheta_{k-1} - v_k``          the env's ``cmd1/2`` scale (the
                                                       largest action scale per input)
``s1/2``       the sliding variable ``s_k``            :data:`S_SCALE` ``= (0.25, 0.5)``
``law1/2``     ``v_k`` (``residual`` only)             the env's ``cmd1/2`` scale
=============  ======================================  ===============================

Each extra entry is clipped to ``+-OBS_LIMIT`` (1000) so the observation stays in
its space (``v`` reaches 18 action scales at the paper run's start, and the
barrier term grows without bound near the constraint); the raw values are the
attributes :attr:`ModeVectorEnv.law_command`, :attr:`~ModeVectorEnv.sliding_variable`,
:attr:`~ModeVectorEnv.measurement_error`. ``S_SCALE`` comes from the paper run
(practical law, paper trigger, seed 0): after the first second ``|s1|`` has median
0.016 and 99th percentile 0.23, ``|s2|`` 0.09 and 0.54 (both peak at 35 at
``t = 0``). **The time since each input's last event is not repeated**: it is the
env's own ``since1/since2`` entry (scaled by a fixed 20 s), and in every mode the
events are exactly the env's transmissions.

Infos
-----
The env's infos, plus per mode (numeric ``(B, N, 2)`` arrays, present from reset
on; a copy's reset row is 0 / False, like the env's, and in ``same_step`` the
ending step's values are in ``infos["final_info"]``):

* ``law_command``: ``v_k`` of the decision (raw);
* ``mode_command``: ``command_k`` (``v_k``, plus the correction in ``residual``),
  what a transmission sends, raw and before clipping;
* ``held_command``: ``vartheta_k`` after the decision (raw, unclipped); the
  post-decision hold error is ``held_command - law_command``;
* ``forced``: bool, the transmissions forced by ``e_max`` (``safe-trigger``; else False).

``full`` mode adds nothing (it is the env).

Defaults (and why)
------------------
The defaults of ``residual_fraction`` and of ``safe-trigger``'s bound (``safe_c``, ``safe_r``,
``e_max``), and the reasons for them: :mod:`flexmas_env.learning.mode_setup`, which checks
the options and resolves them.

Autoreset
---------
As the vector env's (``next_step``: a copy restarts at the step after its
end; ``same_step``: in the same call). When a copy restarts, its command law
(estimates, ``v_{k-1}``) and its held command restart too (a masked reset), so
its next observation's extras are those of a fresh episode;
:attr:`ModeVectorEnv.first_sample` marks those copies. In ``same_step`` the
``final_observation`` is extended too, with the law's ``v, s`` of the final
observation (the values the next decision would have used).

Pickling a :class:`ModeVectorEnv` mid-episode (or :func:`copy.deepcopy`) gives a
twin that continues bit for bit.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium
import numpy as np

from flexmas_env.envs.base import Autoreset, BatchedFront
from flexmas_env.envs.vector import vector_env
from flexmas_env.learning.decisions import (
    ACTION_SIZES,
    MODE_INFO_KEYS,
    MODE_OPTIONS,
    MODES,
    RULE_MODES,
    ModeLogic,
    make_law,
)
from flexmas_env.learning.mode_setup import (
    GivenOptions,
    check_mode_options,
    check_start_time,
    extended_spaces,
    extra_entries,
    resolve_options,
)
from flexmas_env.learning.schedule import SCHEDULE_KNOBS
from flexmas_env.learning.staggered_starts import StartPool
from flexmas_env.reference.interface import InterfaceSpec
from flexmas_env.reference.law import CommandLaw  # the type of the attribute

__all__ = [
    "ModeVectorEnv",
    "make_mode_env",
]

class ModeVectorEnv(BatchedFront):
    """A control mode over a vector env: the same array API, batched over ``(B, N)``.

    The attributes it shares with the vector env (``config``, ``num_envs``, ``n_agents``,
    ``sample_time``, ..., :data:`flexmas_env.envs.base.WRAPPED_ATTRIBUTES`) are taken over from
    it; ``engine``, ``simulator``, ``max_cycles``, ``horizon``, ``trigger_counts``,
    ``times`` and ``termination_message`` are read from its engine
    (:class:`flexmas_env.envs.base.BatchedFront`); the decisions are a :class:`ModeLogic`'s
    (:attr:`logic`), the autoreset of the law and the hold an
    :class:`~flexmas_env.envs.base.Autoreset`'s.

    Parameters
    ----------
    venv : FlexMASVectorEnv
        The vector env (:func:`flexmas_env.vector_env`), either autoreset mode.
        The wrapper owns it from now on (do not step it directly).
    mode : {"full", "trigger", "residual", "safe-trigger", "threshold", "schedule"}
    command_law : {"practical", "faithful"}, optional
        The variant of the command law (default ``"practical"``); not for ``full`` and
        ``schedule`` (the co-design's law).
    residual_fraction : float, optional
        ``residual`` only: the correction is ``residual_fraction * action_scale * c``,
        ``c`` in ``[-1, 1]``; in ``(0, 1]``, default
        :data:`~.decisions.DEFAULT_RESIDUAL_FRACTION`.
    e_max : float or array_like, shape (2,) or (N, 2), optional
        ``safe-trigger`` only: an absolute bound on ``|vartheta - v|`` per input, in the
        command's units [N, N m], > 0, instead of the mixed bound (not with ``safe_c``).
    safe_c, safe_r : float or array_like, shape (2,) or (N, 2), optional
        ``safe-trigger`` only: the mixed bound ``|vartheta - v| >= c_s S + r_s |vartheta|``;
        ``c_s`` > 0 (a fraction of the action scale), ``r_s`` >= 0, each at most 10;
        default :data:`~.decisions.DEFAULT_SAFE_FACTOR` times the tuned send-on-delta values.
    decision_interval : float, optional
        ``threshold``, ``residual`` and ``schedule``: how long one decision holds [s], a whole
        number of samples from one sample to 1 s; default
        :data:`~.decisions.DEFAULT_DECISION_INTERVAL`.
    start_time_max : float, optional
        Staggered starts (module docstring): each episode starts at a ``t0`` uniform in
        ``[0, start_time_max]`` [s] (0, the default: at ``t = 0``); ``start_time_max``
        plus the horizon at most 20000 s.
    free_knobs : list of str, optional
        ``schedule`` only: the knobs the action sets, distinct names of
        :data:`~flexmas_env.learning.schedule.SCHEDULE_KNOBS` (``"k"``, ``"phi"``,
        ``"thresholds"``; default all); a fixed knob's entries are held at 0, the co-design's.

    Attributes
    ----------
    venv : FlexMASVectorEnv
    mode, command_law : str
    law : CommandLaw or None
        None in ``full`` mode.
    residual_fraction : float or None
    e_max : ndarray (N, 2) or None
    free_knobs : tuple of str or None
        ``schedule``: the free knobs, in :data:`~flexmas_env.learning.schedule.SCHEDULE_KNOBS`'
        order; None in the other modes.
    observation_names, observation_scale
        The env's, plus the extra entries (module docstring).
    logic : ModeLogic
        The decision logic (the law, the held command), driven at every sample.
    """

    _front = "modes"

    def __init__(
        self,
        venv: Any,
        mode: str,
        command_law: str | None = None,
        residual_fraction: float | None = None,
        e_max: float | Sequence[float] | np.ndarray | None = None,
        safe_c: float | Sequence[float] | np.ndarray | None = None,
        safe_r: float | Sequence[float] | np.ndarray | None = None,
        decision_interval: float | None = None,
        start_time_max: float | None = None,
        free_knobs: Sequence[str] | None = None,
    ) -> None:
        given = GivenOptions(
            command_law, residual_fraction, e_max, safe_c, safe_r, decision_interval, free_knobs
        )
        command_law = self._check_mode_options(venv, mode, given)
        self.venv = venv
        self.mode = mode
        self.command_law = command_law
        self._init_wrapper(venv)
        B = self.num_envs
        self.action_scale = np.asarray(venv.action_scale)  # (N, 2)
        self._D = len(venv.observation_names)

        base_names = tuple(venv.observation_names)
        base_scale = np.asarray(venv.observation_scale, dtype=np.float64)
        base_obs = venv.single_observation_space(self.possible_agents[0])
        idx = {n: k for k, n in enumerate(base_names)}
        self.residual_fraction: float | None = None
        self.e_max: np.ndarray | None = None
        self.bound: tuple[np.ndarray, np.ndarray] | None = None
        self.decision_samples = 1
        self.decision_interval: float | None = None
        self.free_knobs: tuple[str, ...] | None = None
        self.law: CommandLaw | None = None
        self.start_time_max = check_start_time(start_time_max, venv.horizon)
        extra_names, extra_scale = self._init_law(
            venv, command_law, base_names, base_scale, idx, given
        )
        self._init_spaces(base_names, base_scale, base_obs, extra_names, extra_scale)
        self._i_time = idx["time"]
        self._time_scale = float(base_scale[idx["time"]])
        self.logic = ModeLogic(self, law=self.law)
        self.logic._alloc(B)  # zeros before the first reset
        self._t = np.zeros(B)
        self._first = np.ones(B, dtype=bool)
        self._autoreset = Autoreset(self.autoreset_mode, B)  # the law's and the hold's
        self._t0_steps = np.zeros(B, dtype=np.int64)  # each episode's start t0 [samples]
        self._pool: StartPool | None = None
        self._started = False

    @staticmethod
    def _check_mode_options(venv: Any, mode: str, given: GivenOptions) -> str | None:
        """Refuse a bad env, mode or an option the mode does not take; the command law
        (``"practical"`` by default, None in ``full``): :func:`.mode_setup.check_mode_options`."""
        if isinstance(venv, ModeVectorEnv):
            raise ValueError("modes: venv is a ModeVectorEnv already; wrap the vector env itself")
        for attr in ("reset_arrays", "step_arrays", "num_envs", "possible_agents"):
            if not hasattr(venv, attr):
                raise ValueError(
                    f"modes: venv must be a flexmas vector env (flexmas_env.vector_env), "
                    f"got {type(venv).__name__} without {attr!r}"
                )
        return check_mode_options(mode, given)

    def _init_law(
        self,
        venv: Any,
        command_law: str | None,
        base_names: tuple[str, ...],
        base_scale: np.ndarray,
        idx: dict[str, int],
        given: GivenOptions,
    ) -> tuple[tuple[str, ...], np.ndarray]:
        """The command law, the mode's bound or rule and decision interval; returns the
        extra observation entries' names and scales."""
        mode = self.mode
        if mode == "full":
            extra_names: tuple[str, ...] = ()
            extra_scale = np.zeros(0)
            self._n_act = 4
        else:
            assert command_law is not None  # check_mode_options: every mode but full has one
            spec = InterfaceSpec.from_env(venv)
            self.law = make_law(spec, command_law)
            cmd_scale = base_scale[[idx["cmd1"], idx["cmd2"]]]
            extra_names, extra_scale = extra_entries(mode, cmd_scale, base_names)
            self._n_act = ACTION_SIZES[mode]
            opts = resolve_options(
                mode, self.n_agents, self.action_scale, self.sample_time, given
            )
            self.free_knobs = opts.free_knobs
            self.residual_fraction = opts.residual_fraction
            self.e_max = opts.e_max
            self.bound = opts.bound
            self.decision_samples = opts.decision_samples
            self.decision_interval = opts.decision_interval
        return extra_names, extra_scale

    def _init_spaces(
        self,
        base_names: tuple[str, ...],
        base_scale: np.ndarray,
        base_obs: gymnasium.spaces.Box,
        extra_names: tuple[str, ...],
        extra_scale: np.ndarray,
    ) -> None:
        """The observation names, scales and index, and the per-copy and batched spaces."""
        self.observation_names = base_names + extra_names
        self.observation_scale = np.concatenate([base_scale, extra_scale])
        self.observation_scale.flags.writeable = False
        self.observation_index = {n: k for k, n in enumerate(self.observation_names)}
        self.extra_observation_names = extra_names
        self.single_obs_dim = self._D + len(extra_names)
        single_obs, single_act, obs, act = extended_spaces(
            base_obs, len(extra_names), self._n_act, self.num_envs
        )
        agents = self.possible_agents
        self._single_observation_spaces = dict.fromkeys(agents, single_obs)
        self._single_action_spaces = dict.fromkeys(agents, single_act)
        self._observation_spaces = dict.fromkeys(agents, obs)
        self._action_spaces = dict.fromkeys(agents, act)

    # ================================================================ properties
    @property
    def metadata(self) -> dict[str, Any]:
        """The vector env's ``metadata``."""
        return self.venv.metadata

    @property
    def render_mode(self) -> str | None:
        """The vector env's ``render_mode`` (settable: it sets the vector env's)."""
        return self.venv.render_mode

    @render_mode.setter
    def render_mode(self, value: str | None) -> None:
        self.venv.render_mode = value

    @property
    def render_copy(self) -> int:
        """The copy :meth:`render` draws (the vector env's, settable)."""
        return self.venv.render_copy

    @render_copy.setter
    def render_copy(self, value: int) -> None:
        self.venv.render_copy = value

    def _law_only(self, name: str) -> None:
        if self.law is None:
            raise AttributeError(f"modes: {name} has no meaning in mode 'full' (no command law)")

    @property
    def law_command(self) -> np.ndarray:
        """Raw ``v_k`` of the current observation, ``(B, N, 2)`` [N, N m] (a copy)."""
        self._law_only("law_command")
        return np.array(self.logic.v)

    @property
    def sliding_variable(self) -> np.ndarray:
        """Raw ``s_k`` of the current observation, ``(B, N, 2)`` (a copy)."""
        self._law_only("sliding_variable")
        return np.array(self.logic.s)

    @property
    def held_command(self) -> np.ndarray:
        """Raw held command ``vartheta_{k-1}`` before the next decision, ``(B, N, 2)`` (a copy)."""
        self._law_only("held_command")
        return self.logic.held.copy()

    @property
    def measurement_error(self) -> np.ndarray:
        """Raw ``e_k = vartheta_{k-1} - v_k``, ``(B, N, 2)``: what a trigger decides on."""
        self._law_only("measurement_error")
        return self.logic.held - self.logic.v

    @property
    def sample_times(self) -> np.ndarray:
        """Each copy's ``t_k`` as the command law reads it (its ``time`` entry), ``(B,)``."""
        self._law_only("sample_times")
        return self._t.copy()

    @property
    def first_sample(self) -> np.ndarray:
        """``(B,)`` bool: copies whose current observation is an episode's first (their law
        and hold have just restarted)."""
        return self._first.copy()

    def unscale_observation(self, obs: np.ndarray) -> np.ndarray:
        """Raw float64 values of extended observations ``(..., D')``."""
        arr = np.asarray(obs, dtype=np.float64)
        if arr.ndim == 0 or arr.shape[-1] != self.single_obs_dim:
            raise ValueError(
                f"modes: last axis must have length {self.single_obs_dim}, got shape {arr.shape}"
            )
        return arr * self.observation_scale

    def state(self) -> np.ndarray:
        """The vector env's global states ``(B, state_dim)``."""
        return self.venv.state()

    # ========================================================== the command law
    def _evaluate(self, obs: np.ndarray) -> None:
        """Steps 1-2 on ``obs (B, N, D)``: ``v``, ``s`` (the law's pending sample) and ``t``."""
        self.logic.evaluate(obs)
        self._t = obs[:, 0, self._i_time].astype(np.float64) * self._time_scale

    def _mode_infos(self, v, cmd, held, forced) -> dict[str, np.ndarray]:
        return {"law_command": v, "mode_command": cmd, "held_command": held, "forced": forced}

    def _zero_infos(self) -> dict[str, np.ndarray]:
        shape = (self.num_envs, self.n_agents, 2)
        return self._mode_infos(
            np.zeros(shape), np.zeros(shape), np.zeros(shape), np.zeros(shape, dtype=bool)
        )

    # ========================================================== staggered starts
    def _stagger(self, mask: np.ndarray, obs: np.ndarray) -> np.ndarray:
        """Move the copies ``mask`` (just restarted at ``t = 0``) to their drawn
        ``t0`` (:mod:`~flexmas_env.learning.staggered_starts`); returns every copy's
        observations afterwards."""
        if self._pool is None:  # built once, at the first reset, from these fresh copies
            self._pool = StartPool(
                self.venv, obs, self.start_time_max, self.command_law or "practical"
            )
        pool = self._pool
        eng = self.venv.engine
        rows, picks = [], []
        for b in np.flatnonzero(mask).tolist():
            j, p = pool.draw(eng.generator(b))
            self._t0_steps[b] = pool.steps[j]
            if j > 0:
                rows.append(b)
                picks.append((j, p))
        if not rows:
            return obs
        pool.apply(self, np.array(rows), picks)
        return eng.observe()

    # ===================================================================== reset
    def reset_arrays(
        self, seed: int | Sequence[int | None] | None = None, options: dict | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every copy: extended observations ``(B, N, D')`` and the infos.

        A mode resets every copy together (its decisions and filters are the batch's):
        Gymnasium's ``options["reset_mask"]`` is refused in one line.
        """
        if isinstance(options, Mapping) and "reset_mask" in options:
            raise ValueError(
                "modes: options['reset_mask'] is not supported: a mode env resets every copy "
                "(its copies restart on their own at their episodes' ends)"
            )
        obs, infos = self.venv.reset_arrays(seed, options)
        self._started = True
        B = self.num_envs
        self._first = np.ones(B, dtype=bool)
        self._autoreset.reset()
        self._t0_steps = np.zeros(B, dtype=np.int64)
        self.logic.reset(B)
        if self.start_time_max > 0.0:
            obs = self._stagger(self._first, obs)
        if self.law is None:
            return obs, infos
        self._evaluate(obs)
        infos.update(self._zero_infos())
        return self.logic.extend(obs), infos

    @property
    def start_steps(self) -> np.ndarray:
        """Each copy's episode start ``t0`` in samples, ``(B,)`` (0 without staggered starts)."""
        return self._t0_steps.copy()

    # ====================================================================== step
    def step_arrays(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """One decision with the policy's actions ``(B, N, A)``: one sample, or in
        ``threshold`` mode ``decision_interval`` of them (rewards summed).

        Returns extended observations ``(B, N, D')`` float32, rewards ``(B, N)``,
        terminated and truncated ``(B,)`` bool and the infos (the env's and
        :data:`MODE_INFO_KEYS`; in ``threshold``/``residual`` those of the decision's last
        sample, with ``infos["samples"]``, the samples the decision held).
        """
        if not self._started:
            raise RuntimeError("modes: call reset_arrays() before step_arrays()")
        B, N = self.num_envs, self.n_agents
        A = np.asarray(actions)
        if A.shape != (B, N, self._n_act) or A.dtype.kind not in "fiu":
            raise ValueError(
                f"modes: mode {self.mode!r}: actions must be a real array of shape "
                f"({B}, {N}, {self._n_act}), got {A.dtype} {A.shape}"
            )
        if self.law is None:  # full: the env itself
            obs, rew, term, trunc, infos = self.venv.step_arrays(A)
            restarted = self._autoreset.step(rew, term, trunc, infos)  # which copies, only
            self._first = restarted
            if self.start_time_max > 0.0 and restarted.any():
                obs = self._stagger(restarted, obs)
            return obs, rew, term, trunc, infos
        if A.dtype.kind == "f" and not np.isfinite(A.sum()):
            raise ValueError("modes: actions must be finite (NaN and inf are refused)")
        K = self.decision_samples
        if K == 1 or self._autoreset.pending.any():  # a restarting step is one sample (above)
            rew, term, trunc, infos = self._sample(A)
            ext = self._extended(infos)
            if self.mode in RULE_MODES:
                infos["samples"] = np.ones(B, dtype=np.int64)
            return ext, rew, term, trunc, infos
        total = np.zeros((B, N))
        for j in range(K):
            rew, term, trunc, infos = self._sample(A)
            total += rew
            if j == K - 1 or (term | trunc).any():  # its last sample, or a copy ended in it
                break
        ext = self._extended(infos)
        infos["samples"] = np.full(B, j + 1, dtype=np.int64)
        return ext, total, term, trunc, infos

    def _sample(self, A: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """One sample of a mode with a law: decide, advance the law, step the env, restart
        and stagger ended copies, evaluate the law on the new observation; the rewards,
        flags and infos."""
        logic = self.logic
        # a staggered episode's first sample is not a fresh start (nothing forced there)
        act, cmd, forced = logic.step(A, self._first & (self._t0_steps == 0))
        v = logic.v  # the decision's (schedule: computed again when its knobs changed)
        obs, rew, term, trunc, infos = self.venv.step_arrays(act)
        infos.update(self._mode_infos(np.array(v), np.array(cmd), logic.held.copy(), forced))

        # 5. autoreset of the law and the hold; v, s of the new observation
        restarted = self._autoreset.step(
            rew, term, trunc, infos, MODE_INFO_KEYS, self._restart, final=lambda: self._final(infos)
        )
        self._first = restarted.copy()
        if self.start_time_max > 0.0 and restarted.any():
            obs = self._stagger(restarted, obs)
        elif restarted.any():
            self._t0_steps[restarted] = 0
        self._obs = obs
        self._evaluate(obs)
        return rew, term, trunc, infos

    def _extended(self, infos: dict[str, Any]) -> np.ndarray:
        """The last sample's extended observation (with the law's ``v, s`` of it); in
        ``same_step`` also the final observation of a step where no copy restarted."""
        ext = self.logic.extend(self._obs)
        self._autoreset.finish(infos, ext)
        return ext

    def _restart(self, mask: np.ndarray) -> tuple[None, dict[str, np.ndarray]]:
        """The autoreset's ``restart``: the law and the hold of the copies ``mask`` (their
        env copies restarted already) and their reset infos."""
        self.logic.restart(mask)
        return None, self._zero_infos()

    def _final(self, infos: dict[str, Any]) -> np.ndarray:
        """``same_step``: the env's final observation extended with the law's ``v, s`` of it
        (the values the next decision would have used)."""
        law = self.law
        assert law is not None  # only a mode with a command law extends its observations
        final_obs = infos["final_observation"]
        return self.logic.extend(final_obs, *law(final_obs))

    # ============================================================ render, close
    def render(self, *args: Any, **kwargs: Any) -> np.ndarray | None:
        """The vector env's ``render`` (copy :attr:`render_copy`)."""
        return self.venv.render(*args, **kwargs)

    def close(self) -> None:
        """Close the vector env (its render window, if any)."""
        self.venv.close()

    def __repr__(self) -> str:
        opts = ""
        if self.law is not None:
            opts = f", command_law={self.command_law!r}"
        if self.residual_fraction is not None:
            opts += f", residual_fraction={self.residual_fraction:g}"
        if self.e_max is not None:
            opts += f", e_max={self.e_max[0].tolist()}"
        if self.decision_interval is not None:
            opts += f", decision_interval={self.decision_interval:g}"
        if self.start_time_max > 0.0:
            opts += f", start_time_max={self.start_time_max:g}"
        if self.free_knobs not in (None, tuple(SCHEDULE_KNOBS)):
            opts += f", free_knobs={list(self.free_knobs)}"
        return (
            f"ModeVectorEnv(mode={self.mode!r}{opts}, num_envs={self.num_envs}, "
            f"n_agents={self.n_agents}, autoreset_mode={self.autoreset_mode!r})"
        )


def make_mode_env(
    mode: str,
    num_envs: int = 1,
    autoreset_mode: str = "next_step",
    mode_options: Mapping[str, Any] | None = None,
    **env_kwargs: Any,
) -> ModeVectorEnv:
    """``ModeVectorEnv(vector_env(num_envs, autoreset_mode, **env_kwargs), mode, **mode_options)``.

    ``mode_options`` holds :data:`MODE_OPTIONS` (``command_law``, ``residual_fraction``,
    ``e_max``, ..., ``free_knobs``); ``env_kwargs`` every keyword argument of
    :func:`flexmas_env.parallel_env`.
    """
    if mode_options is None:
        mode_options = {}
    if not isinstance(mode_options, Mapping):
        raise ValueError(
            f"make_mode_env: mode_options must be a dict or None, got {mode_options!r}"
        )
    unknown = sorted(set(mode_options) - set(MODE_OPTIONS))
    if unknown:
        raise ValueError(
            f"make_mode_env: unknown mode_options {unknown}; allowed: {list(MODE_OPTIONS)}"
        )
    if not isinstance(mode, str) or mode not in MODES:  # before building the env
        raise ValueError(f"modes: mode must be one of {MODES}, got {mode!r}")
    venv = vector_env(num_envs=num_envs, autoreset_mode=autoreset_mode, **env_kwargs)
    return ModeVectorEnv(venv, mode, **mode_options)
