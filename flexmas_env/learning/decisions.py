"""The one implementation of a mode's decisions, and the modes' constants.

:func:`decide` maps a policy's action to the env's action in a mode (the command, the
transmit decision against the bound or the tuned rule's thresholds); :class:`ModeLogic`
holds a mode's state on the plain env's observations, batched: the command law, the
held command, the extended observation, a sample's decision and restarts. The mode
wrapper :class:`flexmas_env.learning.modes.ModeVectorEnv` drives it at every sample, the
trained-policy loader (:mod:`training.policy`) on the plain env it evaluates on; the
modes themselves are documented in :mod:`flexmas_env.learning.modes`.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from flexmas_env.core.observations import OBS_LIMIT
from flexmas_env.learning.schedule import SCHEDULE_ACTION, Schedule
from flexmas_env.reference.interface import CODESIGN_OPTIONS, VARIANTS
from flexmas_env.reference.law import CommandLaw
from flexmas_env.reference.triggers import send_on_delta
from flexmas_env.validation import check_real

if TYPE_CHECKING:  # the wrapper builds its logic from itself; only its type is named here
    from flexmas_env.learning.modes import ModeVectorEnv

#: The modes.
MODES: tuple[str, ...] = ("full", "trigger", "residual", "safe-trigger", "threshold", "schedule")
#: The command-law variants (``command_law=``); ``"practical"`` is the default.
COMMAND_LAWS: tuple[str, ...] = tuple(VARIANTS)
#: The options of :class:`ModeVectorEnv` (``mode_options`` of :func:`make_mode_env`).
MODE_OPTIONS: tuple[str, ...] = (
    "command_law",
    "residual_fraction",
    "e_max",
    "safe_c",
    "safe_r",
    "decision_interval",
    "start_time_max",
    "free_knobs",
)
#: The per-mode info keys (every mode but ``full``).
MODE_INFO_KEYS: tuple[str, ...] = ("law_command", "mode_command", "held_command", "forced")
#: Scales of the sliding variables ``s1, s2`` in the observation (module docstring).
S_SCALE: tuple[float, float] = (0.25, 0.5)
#: Default bound of the residual correction, as a fraction of the action scale.
DEFAULT_RESIDUAL_FRACTION = 0.1
#: The old default ``e_max`` of ``safe-trigger``, as a fraction of the action scale.
DEFAULT_E_MAX_FRACTION = 0.1
#: ``safe-trigger``'s default ``(c_s, r_s)``: this factor times the tuned send-on-delta values.
DEFAULT_SAFE_FACTOR = 2.0
#: ``threshold``'s default decision interval [s] (10 samples at 1 ms).
DEFAULT_DECISION_INTERVAL = 0.01

_LAW_MODES = ("trigger", "residual", "safe-trigger", "threshold", "schedule")
#: Modes whose transmissions are the tuned rule's, with thresholds set by the action.
_RULE_MODES = ("threshold", "residual", "schedule")
RULE_MODES = _RULE_MODES  # public: training.run_config derives its flag modes from it
_FLAGS = np.array([-1.0, 1.0], dtype=np.float32)
#: The policy's action entries per agent, per mode.
ACTION_SIZES: dict[str, int] = {
    "full": 4, "trigger": 2, "residual": 4, "safe-trigger": 2, "threshold": 2,
    "schedule": len(SCHEDULE_ACTION),
}  # fmt: skip
#: The command law of ``schedule`` (``command_law`` of its wrapper): the co-design's.
CODESIGN_LAW = "codesign"


def make_law(spec: Any, command_law: str) -> CommandLaw:
    """A mode's command law: the variant ``command_law``, or with :data:`CODESIGN_LAW` the
    co-design's knobs (:data:`~flexmas_env.reference.interface.CODESIGN_OPTIONS`)."""
    if command_law == CODESIGN_LAW:
        return CommandLaw(spec, options=CODESIGN_OPTIONS)
    return CommandLaw(spec, variant=command_law)


def _the_bound(
    mode: str, bound: tuple[np.ndarray, np.ndarray] | None
) -> tuple[np.ndarray, np.ndarray]:
    """``(c S, r)`` of a mode that needs them (``safe-trigger``, ``threshold``, ``residual``)."""
    if bound is None:
        raise ValueError(f"modes: mode {mode!r} needs its bound (c S, r), got None")
    return bound


def decide(
    mode: str,
    action: np.ndarray,
    v: np.ndarray,
    held: np.ndarray,
    bound: tuple[np.ndarray, np.ndarray] | None,
    residual_step: np.ndarray | None,
    inv_action_scale: np.ndarray,
    force: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One sample's decision of a mode with a command law (``trigger``, ``residual``,
    ``safe-trigger``, ``threshold``), for :class:`ModeVectorEnv` and any evaluator that
    drives the env (the trained-policy loader).

    1. the flags: the policy's (``action[..., -2:] > 0``), or-ed in ``safe-trigger`` with
       the rule ``|vartheta_{k-1} - v_k| >= c_s S + r_s |vartheta_{k-1}|`` (the forced ones);
       in ``threshold`` and ``residual`` the tuned rule with its ``c S`` and ``r`` times
       ``10**a`` (``a`` the action's last two entries;
       :func:`~flexmas_env.reference.triggers.send_on_delta`), or-ed with ``force``;
    2. the command: ``v_k``, plus in ``residual`` ``clip(action[..., :2]) * residual_step``;
    3. the hold: ``vartheta_k = where(flag, command, vartheta_{k-1})``;
    4. the env action: ``[clip(vartheta_k / action_scale, -1, 1), +-1]`` float32.

    Parameters
    ----------
    mode : str
    action : ndarray, shape (B, N, A)
    v, held : ndarray, shape (B, N, 2)
        The law's command ``v_k`` and the held command ``vartheta_{k-1}`` [N, N m].
    bound : (c_abs, r) of ndarray (N, 2), or None
        ``safe-trigger``'s bound and ``threshold``'s tuned rule: ``c S`` [N, N m] and ``r``.
    residual_step : ndarray or None
        ``residual``'s ``fraction * action_scale``.
    inv_action_scale : ndarray, shape (N, 2)
    force : ndarray of bool, shape (B,), optional
        ``threshold`` and ``residual``: copies at an episode's first sample (every input
        transmits, as the tuned rule's trigger does).

    Returns
    -------
    env_action : ndarray float32, shape (B, N, 4)
    held : ndarray, shape (B, N, 2)
        ``vartheta_k``.
    command : ndarray, shape (B, N, 2)
        The mode's command before the hold.
    forced : ndarray of bool, shape (B, N, 2)
        The transmissions forced by the bound (``safe-trigger``) or by ``force``.
    """
    B, N = action.shape[:2]
    if mode in _RULE_MODES:
        f = np.power(10.0, np.clip(action[..., -2:], -1.0, 1.0, dtype=np.float64))
        c_abs, r = _the_bound(mode, bound)
        flags = send_on_delta(held - v, held, c_abs * f, r * f)
        forced = np.zeros((B, N, 2), dtype=bool)
        if force is not None and force.any():
            forced[force] = ~flags[force]
            flags |= forced
    else:
        flags = action[..., -2:] > 0.0
        if mode == "safe-trigger":
            forced = send_on_delta(held - v, held, *_the_bound(mode, bound))
            forced &= ~flags
            flags = flags | forced
        else:
            forced = np.zeros((B, N, 2), dtype=bool)
    if mode == "residual":
        corr = np.clip(action[..., :2], -1.0, 1.0, dtype=np.float64)
        cmd = v + corr * residual_step
    else:
        cmd = v
    held = np.where(flags, cmd, held)
    act = np.empty((B, N, 4), dtype=np.float32)
    c = act[..., :2]
    np.multiply(held, inv_action_scale, out=c, casting="same_kind")
    np.minimum(c, 1.0, out=c)
    np.maximum(c, -1.0, out=c)
    act[..., 2:] = _FLAGS[flags.view(np.uint8)]
    return act, held, cmd, forced


class ModeLogic:
    """A mode's decision logic on the plain env's observations, batched over ``(B, N)``:
    the one implementation of it.

    :class:`ModeVectorEnv` drives it at every sample of the env it steps (:meth:`evaluate`,
    :meth:`extend`, :meth:`step`, :meth:`restart` on its autoreset); an evaluator that
    steps the plain env itself and only asks a policy for actions
    (:class:`training.policy.TrainedPolicy`) drives it with :meth:`observe` and
    :meth:`decide`, which add what the wrapper's step structure does: a copy restarts when
    its observation's ``time`` entry is 0 (an episode's first sample), and in ``threshold``
    and ``residual`` the network's action is taken every :attr:`decision_samples` samples
    from the episode's start (:attr:`due`) and held in between.

    Per sample ``k``: ``v_k, s_k = law(obs_k)``, the extended observation
    ``[obs_k, e_k / scale, s_k / S_SCALE, (v_k / scale)]`` (clipped to ``+-OBS_LIMIT``);
    then, with the action, :func:`decide` (the flags, the hold
    ``vartheta_k = where(flag, command_k, vartheta_{k-1})``, the env action
    ``[clip(vartheta_k / action_scale, -1, 1), +-1]`` float32; in ``threshold`` and
    ``residual`` an episode's first sample transmits every input, as the tuned rule does)
    and ``law.advance()``. ``full``: the observation as it is and the action as it is
    (float32).

    Parameters
    ----------
    template : ModeVectorEnv
        Of the mode, options and env kwargs (any batch size): its options, scales, bounds
        and its law's gains and variant.
    law : CommandLaw, optional
        The law to drive (the wrapper's own); default a new one like the template's.

    Attributes
    ----------
    mode : str
    law : CommandLaw or None
        None in ``full``.
    n_agents, D, obs_dim, act_dim : int
        ``N``, the plain observation length, the extended one ``D'`` and the mode's action
        length ``A``.
    decision_samples : int
        Samples per decision (1 but in ``threshold`` and ``residual``).
    batch_size : int
        ``B`` of the last :meth:`reset` (0 before).
    held, v, s : ndarray, shape (B, N, 2)
        The held command ``vartheta``, the law's ``v_k`` and ``s_k`` (raw).
    first : ndarray of bool, shape (B,)
        Copies at an episode's first sample (no decision since their reset).
    """

    def __init__(self, template: ModeVectorEnv, law: CommandLaw | None = None) -> None:
        self.mode = template.mode
        self.n_agents = template.n_agents
        self.D = len(template.venv.observation_names)
        self.obs_dim = template.single_obs_dim
        self.act_dim = template.single_action_space(template.possible_agents[0]).shape[0]
        self.decision_samples = int(template.decision_samples)
        self.law: CommandLaw | None = None
        self.schedule: Schedule | None = None
        self.batch_size = 0
        self._started = False
        self._alloc(0)
        if template.law is None:
            return
        if law is None:
            t = template.law
            law = CommandLaw(t.spec, options=t.options)  # the template's: the paper's gains
        self.law = law
        if self.mode == "schedule":
            assert template.free_knobs is not None  # resolved by the wrapper in this mode
            self.schedule = Schedule(law, self.n_agents, template.sample_time, template.free_knobs)
        self.action_scale = np.asarray(template.action_scale, dtype=np.float64)
        self._inv_action_scale = 1.0 / self.action_scale
        self._inv_extra_scale = 1.0 / np.asarray(template.observation_scale[self.D :])
        self.bound = template.bound  # safe-trigger's and the rule modes' (c S, r), or None
        self.residual_fraction = template.residual_fraction
        fraction = self.residual_fraction
        self._residual_step = (
            fraction * self.action_scale
            if self.mode == "residual" and fraction is not None
            else None
        )
        self._i_time = template.venv.observation_index["time"]

    @property
    def _law(self) -> CommandLaw:
        """The command law (every mode but ``full``, which has none)."""
        if self.law is None:
            raise RuntimeError(f"modes: mode {self.mode!r} has no command law")
        return self.law

    def _alloc(self, B: int) -> None:
        N = self.n_agents
        self.held = np.zeros((B, N, 2))  # raw vartheta_{k-1}
        self.v = np.zeros((B, N, 2))  # raw v_k of the current observation (the law's arrays)
        self.s = np.zeros((B, N, 2))
        self.first = np.ones(B, dtype=bool)
        self.k = np.zeros(B, dtype=np.int64)  # samples since the episode's start
        self.action = np.zeros((B, N, self.act_dim))  # decide(): the held network action
        self._obs: np.ndarray | None = None  # the last evaluated observations

    # ------------------------------------------------------------- the wrapper's
    def reset(self, batch_size: int) -> None:
        """Every copy at an episode's start (the law's initial state, no held command)."""
        self.batch_size = B = int(batch_size)
        self._started = False
        if self.law is not None:
            self.law.reset(B)
            self._alloc(B)
        if self.schedule is not None:
            self.schedule.reset(B)

    def restart(self, mask: np.ndarray) -> None:
        """The copies ``mask`` start an episode: their law and hold restart (before their
        new observation is evaluated)."""
        self._law.reset(mask=mask)
        self.held[mask] = 0.0
        self.k[mask] = 0
        self.first[mask] = True
        if self.schedule is not None:
            self.schedule.restart(mask)

    def evaluate(self, obs: np.ndarray) -> None:
        """``v_k, s_k = law(obs_k)`` on the plain observations ``(B, N, D)``."""
        self.v, self.s = self._law(obs)
        self._obs = obs

    def extend(
        self, obs: np.ndarray, v: np.ndarray | None = None, s: np.ndarray | None = None
    ) -> np.ndarray:
        """The plain observations plus the extra entries (with ``v, s``, default the last
        evaluated), float32 ``(B, N, D')``."""
        v = self.v if v is None else v
        s = self.s if s is None else s
        B, N, D = obs.shape
        out = np.empty((B, N, self.obs_dim), dtype=np.float32)
        out[..., :D] = obs
        ext = np.empty((B, N, self.obs_dim - D))
        np.subtract(self.held, v, out=ext[..., 0:2])
        ext[..., 2:4] = s
        if self.mode == "residual":
            ext[..., 4:6] = v
        elif self.schedule is not None:
            ext[..., 4:] = self.schedule.extras()
        ext *= self._inv_extra_scale
        if not np.isfinite(ext.sum()):
            np.nan_to_num(ext, copy=False, nan=0.0)
        np.clip(ext, -OBS_LIMIT, OBS_LIMIT, out=ext)
        out[..., D:] = ext
        return out

    def step(
        self, action: np.ndarray, first: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One sample's decision with the mode's action ``(B, N, A)``, then ``law.advance()``.

        ``first`` ``(B,)`` bool: the copies at the first sample of an episode that starts
        fresh (in ``threshold`` and ``residual`` each of their inputs transmits). Returns
        the env action ``(B, N, 4)`` float32, the mode's command and the forced
        transmissions (:func:`decide`); :attr:`held` is ``vartheta_k``.
        """
        force = first if self.mode in _RULE_MODES else None
        sched = self.schedule
        if sched is not None:
            if sched.apply(action) and self._obs is not None:
                self.v, self.s = self._law(self._obs)  # v_k with the decision's knobs
            action = sched.exponents  # clipped, the fixed knobs' entries 0
        act, self.held, cmd, forced = decide(
            self.mode,
            action,
            self.v,
            self.held,
            self.bound,
            self._residual_step,
            self._inv_action_scale,
            force,
        )
        if sched is not None:
            sched.count(act[..., 2:] > 0.0)
        self.first = np.zeros(self.batch_size, dtype=bool)
        self.k += 1
        self._law.advance()  # the adaptive laws over the sample
        return act, cmd, forced

    # ----------------------------------------------------------- an evaluator's
    def observe(self, obs: np.ndarray) -> np.ndarray:
        """The extended observation ``(B, N, D')`` float32 of the plain ``obs (B, N, D)``;
        a copy whose ``time`` entry is 0 (after the first call) restarts first."""
        if self.law is None:
            self._started = True
            return np.asarray(obs, dtype=np.float32)
        if self._started:
            restart = obs[:, 0, self._i_time] == 0.0  # a copy's first sample (autoreset)
            if restart.any():
                self.restart(restart)
        self._started = True
        self.evaluate(obs)
        return self.extend(obs)

    @property
    def due(self) -> np.ndarray:
        """``(B,)`` bool: copies whose network decides at this sample (every sample, but in
        ``threshold``/``residual`` every ``decision_samples`` samples from the episode's
        start)."""
        if self.law is None or self.decision_samples == 1:
            return np.ones(self.batch_size, dtype=bool)
        return self.k % self.decision_samples == 0

    def decide(self, action: np.ndarray | None) -> np.ndarray:
        """The env action ``(B, N, 4)`` float32 for the network's action ``(B, N, A)``.

        In ``threshold`` and ``residual`` the action of the copies :attr:`due` is taken and
        held (the others' rows of ``action`` are ignored; it may be None when none is due),
        and an episode's first sample transmits every input, as the tuned rule does.
        """
        if self.law is None:
            return np.asarray(action).astype(np.float32)
        if self.mode in _RULE_MODES:
            due = self.due
            if due.any():
                self.action[due] = np.asarray(action)[due]
            A = self.action
        else:
            A = np.asarray(action)
        return self.step(A, self.first)[0]

    @property
    def law_command(self) -> np.ndarray:
        """Raw ``v_k`` of the last observation ``(B, N, 2)`` (a copy)."""
        return np.array(self.v)

    @property
    def held_command(self) -> np.ndarray:
        """Raw held command ``vartheta_k`` after the last decision ``(B, N, 2)`` (a copy)."""
        return self.held.copy()


def _positive_float(name: str, value: Any, upper: float = math.inf) -> float:
    """A mode option: a finite real number in ``(0, upper]``
    (:func:`flexmas_env.validation.check_real`)."""
    high = None if math.isinf(upper) else upper
    return check_real(value, f"modes: {name}", low=0.0, high=high, low_open=True)
