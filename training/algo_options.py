"""The options of SB3's algorithms that a ``flexmas-train`` config may set: every one
declared with its type and range (:data:`ALGO_OPTIONS`), one value checked
(:func:`check_algo_option`), learning-rate schedules (:func:`make_schedule`) and
``policy_kwargs`` (:data:`ACTIVATIONS`). Re-exported by :mod:`training.run_config`."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, NamedTuple

from training.errors import ConfigError

__all__ = ["ALGO_OPTIONS", "ACTIVATIONS", "check_algo_option", "make_schedule"]

#: Keys of algo_kwargs that the trainer sets itself.
_RESERVED_ALGO_KWARGS = (
    "policy",
    "env",
    "seed",
    "device",
    "verbose",
    "tensorboard_log",
    "policy_kwargs",
    "_init_setup_model",
)
#: Activation functions of ``policy_kwargs.activation_fn``, by name (torch.nn classes).
ACTIVATIONS: tuple[str, ...] = ("tanh", "relu", "elu", "leaky_relu", "gelu", "silu")


def make_schedule(value: Any, where: str) -> Any:
    """A number, or ``"linear:START"`` / ``"linear:START:END"`` (SB3's progress 1 -> 0).

    Returns the float or an SB3 ``LinearSchedule`` (a picklable class, no lambda).
    """
    if isinstance(value, bool):
        raise ConfigError(f"{where} must be a number or 'linear:START[:END]', got {value!r}")
    if isinstance(value, (int, float)):
        if not (math.isfinite(value) and value > 0):
            raise ConfigError(f"{where} must be > 0, got {value!r}")
        return float(value)
    if isinstance(value, str) and value.startswith("linear:"):
        parts = value.split(":")[1:]
        try:
            nums = [float(p) for p in parts]
        except ValueError:
            nums = []
        ok = len(nums) in (1, 2) and all(math.isfinite(x) and x >= 0 for x in nums)
        if not ok or nums[0] <= 0:  # it starts > 0 and may end at 0
            raise ConfigError(
                f"{where}: expected 'linear:START' or 'linear:START:END', got {value!r}"
            )
        start, end = nums[0], (nums[1] if len(nums) == 2 else 0.0)
        from stable_baselines3.common.utils import LinearSchedule

        return LinearSchedule(start, end, 1.0)
    raise ConfigError(f"{where} must be a number or 'linear:START[:END]', got {value!r}")


class _Opt(NamedTuple):
    """One option of ``algo_kwargs``: its kind and, for numbers, the allowed interval."""

    kind: str  # int, float, bool, schedule, train_freq, ent_coef, target_entropy, object
    lo: float = -math.inf
    hi: float = math.inf
    lo_open: bool = False
    hi_open: bool = False
    none: bool = False  # None (JSON null) allowed: the option's "off"
    also: tuple[Any, ...] = ()  # single values allowed besides the interval

    def contains(self, x: float) -> bool:
        above = x > self.lo if self.lo_open else x >= self.lo
        below = x < self.hi if self.hi_open else x <= self.hi
        return (above and below) or x in self.also

    def text(self) -> str:
        """The allowed values, as the error message says them."""
        if self.kind == "bool":
            return "true or false"
        noun = "an integer" if self.kind in ("int", "train_freq") else "a number"

        def num(x: float) -> str:
            return str(int(x)) if float(x).is_integer() else repr(x)

        if self.hi == math.inf:
            rng = f"{noun} {'>' if self.lo_open else '>='} {num(self.lo)}"
        else:
            rng = (
                f"{noun} in {'(' if self.lo_open else '['}{num(self.lo)}, {num(self.hi)}"
                f"{')' if self.hi_open else ']'}"
            )
        if self.kind == "train_freq":
            rng += ", or [that, 'step' or 'episode']"
        elif self.kind == "ent_coef":
            rng += ", 'auto' or 'auto_X' (X > 0: the initial value)"
        elif self.kind == "target_entropy":
            rng = "'auto' or a finite number"
        elif self.kind == "schedule":
            rng = "a number > 0 or 'linear:START[:END]'"
        for v in self.also:
            rng = f"{v} or {rng}"
        return rng + (" (or null: off)" if self.none else "")


_POS_INT = _Opt("int", 1)
_NONNEG_INT = _Opt("int", 0)
_UNIT = _Opt("float", 0, 1, lo_open=True)  # (0, 1]
_NONNEG = _Opt("float", 0)
_POS = _Opt("float", 0, lo_open=True)
_BOOL = _Opt("bool")
_SCHEDULE = _Opt("schedule")
_OBJECT = _Opt("object")
_SDE_FREQ = _Opt("int", -1)  # -1: only at the start of a rollout

#: Every option of SB3's ``PPO`` and ``SAC`` (2.x) that ``algo_kwargs`` may set, with its
#: type and allowed range; every value is checked against it before anything runs.
#: SB3 documents no ranges: these are the meaningful ones (a discount ``gamma`` in
#: (0, 1], ``gae_lambda`` in [0, 1], ``tau`` in (0, 1], counts >= 1, coefficients >= 0,
#: ``max_grad_norm`` > 0). Ints are taken for numbers, integral floats (``4.0``) for
#: integers; booleans and strings are never numbers. ``object`` options (classes,
#: noise objects) cannot be written in a config.
ALGO_OPTIONS: dict[str, dict[str, _Opt]] = {
    "ppo": {
        "learning_rate": _SCHEDULE,
        "n_steps": _POS_INT,
        "batch_size": _POS_INT,
        "n_epochs": _POS_INT,
        "gamma": _UNIT,
        "gae_lambda": _Opt("float", 0, 1),
        "clip_range": _SCHEDULE,
        "clip_range_vf": _Opt("schedule", none=True),
        "normalize_advantage": _BOOL,
        "ent_coef": _NONNEG,
        "vf_coef": _NONNEG,
        "max_grad_norm": _POS,
        "use_sde": _BOOL,
        "sde_sample_freq": _SDE_FREQ,
        "rollout_buffer_class": _OBJECT,
        "rollout_buffer_kwargs": _OBJECT,
        "target_kl": _Opt("float", 0, lo_open=True, none=True),
        "stats_window_size": _POS_INT,
    },
    "sac": {
        "learning_rate": _SCHEDULE,
        "buffer_size": _POS_INT,
        "learning_starts": _NONNEG_INT,
        "batch_size": _POS_INT,
        "tau": _UNIT,
        "gamma": _UNIT,
        "train_freq": _Opt("train_freq", 1),
        "gradient_steps": _Opt("int", 1, also=(-1,)),  # -1: as many as env steps
        "action_noise": _OBJECT,
        "replay_buffer_class": _OBJECT,
        "replay_buffer_kwargs": _OBJECT,
        "optimize_memory_usage": _BOOL,
        "n_steps": _POS_INT,
        "ent_coef": _Opt("ent_coef", 0),
        "target_update_interval": _POS_INT,
        "target_entropy": _Opt("target_entropy"),
        "use_sde": _BOOL,
        "sde_sample_freq": _SDE_FREQ,
        "use_sde_at_warmup": _BOOL,
        "stats_window_size": _POS_INT,
    },
}


def _number(value: Any, integer: bool) -> int | float | None:
    """``value`` as an int (``integer``: ints and integral floats) or a finite float."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    if not math.isfinite(value):
        return None
    if integer:
        return int(value) if float(value).is_integer() else None
    return float(value)


def check_algo_option(algo: str, key: str, value: Any) -> Any:
    """``algo_kwargs.KEY = value`` checked against :data:`ALGO_OPTIONS`; the value as saved.

    Raises
    ------
    ConfigError
        One line naming the option and the allowed values.
    """
    if key in _RESERVED_ALGO_KWARGS:
        where = {"policy_kwargs": "the [policy_kwargs] table", "seed": "the top-level seed"}
        raise ConfigError(
            f"algo_kwargs.{key} is set by the trainer"
            + (f"; use {where[key]}" if key in where else "")
        )
    table = ALGO_OPTIONS[algo]
    if key not in table:
        raise ConfigError(
            f"unknown config key algo_kwargs.{key} for {algo.upper()}; allowed: "
            f"{', '.join(sorted(k for k, o in table.items() if o.kind != 'object'))}"
        )
    opt = table[key]
    name = f"algo_kwargs.{key}"
    if opt.kind == "object":
        raise ConfigError(f"{name}: a Python object of SB3's; it cannot be set in a config")
    if value is None and opt.none:
        return None
    if opt.kind == "schedule":
        try:
            make_schedule(value, name)
        except ConfigError:
            pass
        else:
            return value
    elif opt.kind == "bool":
        if isinstance(value, bool):
            return value
    elif opt.kind in ("int", "float"):
        v = _number(value, opt.kind == "int")
        if v is not None and opt.contains(v):
            return v
    elif opt.kind == "train_freq":
        v = _number(value, True)
        if v is not None and opt.contains(v):
            return v
        if isinstance(value, (list, tuple)) and len(value) == 2:
            n = _number(value[0], True)
            if n is not None and opt.contains(n) and value[1] in ("step", "episode"):
                return [n, value[1]]
    elif opt.kind == "ent_coef":
        if value == "auto":
            return value
        if isinstance(value, str) and value.startswith("auto_"):
            try:
                init = float(value[len("auto_") :])
            except ValueError:
                init = math.nan
            if math.isfinite(init) and init > 0:
                return value
        else:
            v = _number(value, False)
            if v is not None and opt.contains(v):
                return v
    elif opt.kind == "target_entropy":
        if value == "auto":
            return value
        v = _number(value, False)
        if v is not None:
            return v
    raise ConfigError(f"{name} must be {opt.text()} for {algo.upper()}, got {value!r}")


def _check_algo_kwargs(algo: str, kw: Mapping[str, Any]) -> dict[str, Any]:
    """Every option of ``algo_kwargs`` (:func:`check_algo_option`); the checked table."""
    return {key: check_algo_option(algo, key, val) for key, val in kw.items()}


def _check_policy_kwargs(kw: dict[str, Any]) -> None:
    if "activation_fn" in kw and kw["activation_fn"] not in ACTIVATIONS:
        raise ConfigError(
            f"policy_kwargs.activation_fn must be one of {', '.join(ACTIVATIONS)}, got "
            f"{kw['activation_fn']!r}"
        )
    if "net_arch" in kw:
        na = kw["net_arch"]
        ok = isinstance(na, list) and all(
            isinstance(x, int) and not isinstance(x, bool) and x > 0 for x in na
        )
        if isinstance(na, dict):
            ok = set(na) <= {"pi", "vf", "qf"} and all(
                isinstance(v, list)
                and all(isinstance(x, int) and not isinstance(x, bool) and x > 0 for x in v)
                for v in na.values()
            )
        if not ok:
            raise ConfigError(
                "policy_kwargs.net_arch must be a list of layer sizes or a table pi/vf/qf of "
                f"them, got {na!r}"
            )
