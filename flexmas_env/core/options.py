"""Every option of ``parallel_env`` / ``vector_env``, declared once.

:class:`EnvOptions` is a dataclass whose fields are the keyword arguments of
:func:`flexmas_env.parallel_env`, each with its default and, in the field's
``metadata``, its kind, bounds, unit and one line of help. Everything else is
derived from it:

* :func:`flexmas_env.core.env_config.make_config` (its signature is :class:`EnvOptions`'s)
  checks each option by its kind and bounds; :class:`flexmas_env.core.env_config.EnvConfig`'s
  fields are the stored options;
* :data:`flexmas_env.core.plain_data.ENV_OPTIONS`, the plain-data schema;
* ``flexmas-eval``'s scenario argument group and ``flexmas-train``'s ``--horizon`` and
  ``--frame-skip`` (:func:`baselines.cli.add_env_arguments`);
* the argument block of :mod:`flexmas_env.flexmas_v0`'s docstring
  and the option table of docs/environment.md (:mod:`tools.options_docs`:
  ``python -m tools.options_docs`` prints them, ``--write`` puts them in place);
  ``tests/core/test_options.py`` checks that the files hold exactly that text.

Adding an option is one field here plus its use in the engine.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import MISSING, asdict, dataclass, field, fields
from typing import Any

from gymnasium.vector import AutoresetMode

from flexmas_env.core.observations import OBSERVATION_MODES
from flexmas_env.core.reward import RewardWeights
from flexmas_env.core.simulator import DEFAULT_SEGMENTS, MAX_SEGMENTS
from flexmas_env.network.scenario import NetworkScenario
from flexmas_env.physics.beam import MIN_SEGMENTS
from flexmas_env.validation import check_int, in_range, range_text

__all__ = [
    "AUTORESET_MODES",
    "VECTOR_OPTIONS",
    "check_autoreset_mode",
    "check_num_envs",
    "check_render_copy",
    "check_vector_options",
    "EnvOptions",
    "Option",
    "OPTIONS",
    "OPTION",
    "KINDS",
    "DEFAULT_HORIZON",
    "MAX_FRAME_SKIP",
    "RENDER_MODES",
    "REWARD_WEIGHT_KEYS",
]

#: Default episode length [s] (the paper's 20000 samples at 1 ms).
DEFAULT_HORIZON = 20.0
#: Largest ``frame_skip``: one env step then costs about 0.2 s of physics at N = 6.
MAX_FRAME_SKIP = 10_000
#: Render modes of every front.
RENDER_MODES = ("rgb_array", "human")
#: The keys of ``reward_weights`` (:class:`~flexmas_env.core.reward.RewardWeights`' fields).
REWARD_WEIGHT_KEYS: tuple[str, ...] = tuple(f.name for f in fields(RewardWeights))
#: The kinds of option: how an option is checked and how a command line reads it.
KINDS = ("scenario", "int", "float", "bool", "choice", "weights")


def _option(
    default: Any,
    kind: str,
    help: str,
    *,
    unit: str = "",
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
    high_open: bool = False,
    choices: tuple[str, ...] = (),
    optional: bool = False,
    default_text: str = "",
    metavar: str = "",
    cli: bool = True,
    stored: bool = True,
    stored_type: str = "",
) -> Any:
    """One field of :class:`EnvOptions`: its default and its declaration as metadata."""
    meta = {
        "kind": kind,
        "help": help,
        "unit": unit,
        "low": low,
        "high": high,
        "low_open": low_open,
        "high_open": high_open,
        "choices": choices,
        "optional": optional,
        "default_text": default_text,
        "metavar": metavar,
        "cli": cli,
        "stored": stored,
        "stored_type": stored_type,
    }
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class EnvOptions:
    """The keyword arguments of :func:`flexmas_env.parallel_env`, as given (unchecked).

    Each field's ``metadata`` declares the option (:class:`Option` reads it): ``kind``
    (:data:`KINDS`), ``help`` (one line), ``unit``, the bounds ``low``/``high`` (open
    with ``low_open``/``high_open``), ``choices``, ``optional`` (None allowed),
    ``default_text`` (what a None default means), ``metavar`` and ``cli`` (a command-line
    flag of ``flexmas-eval``), ``stored`` (a field of
    :class:`~flexmas_env.core.env_config.EnvConfig`) and ``stored_type`` (its type there).
    """

    scenario: NetworkScenario | str | Mapping[str, Any] | None = _option(
        None,
        "scenario",
        'NetworkScenario or plain data (core.plain_data); "paper"',
        default_text="the paper scenario",
        cli=False,
        stored_type="NetworkScenario",
    )
    horizon: float | None = _option(
        None,
        "float",
        "episode length",
        unit="s",
        low=0.0,
        low_open=True,
        optional=True,
        default_text="20 s: the paper's 20000 samples",
        metavar="S",
        stored=False,
    )
    max_cycles: int | None = _option(
        None,
        "int",
        "episode length in env steps (not with horizon)",
        low=1,
        optional=True,
        metavar="N",
        stored_type="int",
    )
    dt: float = _option(
        1e-3, "float", "physics step", unit="s", low=0.0, low_open=True, metavar="S"
    )
    frame_skip: int = _option(
        1,
        "int",
        "physics steps per env step (action held)",
        low=1,
        high=MAX_FRAME_SKIP,
        metavar="K",
    )
    n_segments: int = _option(
        DEFAULT_SEGMENTS,
        "int",
        "finite-difference segments per beam",
        low=MIN_SEGMENTS,
        high=MAX_SEGMENTS,
        metavar="N",
    )
    actuator_nonlinearity: bool = _option(True, "bool", "backlash and saturation")
    disturbances: bool = _option(True, "bool", "the scenario's d(t)")
    uncertainties: bool = _option(True, "bool", "the scenario's f(state)")
    reward_weights: RewardWeights | Mapping[str, float] | None = _option(
        None,
        "weights",
        "reward weights " + ", ".join(REWARD_WEIGHT_KEYS),
        low=0.0,
        default_text=", ".join(f"{k}={v:g}" for k, v in asdict(RewardWeights()).items()),
        metavar=REWARD_WEIGHT_KEYS[0] + "=W,...",
        stored_type="RewardWeights",
    )
    shared_reward: bool = _option(False, "bool", "every agent gets the team mean")
    terminate_on_violation: bool = _option(
        True, "bool", "end an episode when an output constraint (8) breaks"
    )
    init_angle: float = _option(
        0.0,
        "float",
        "random initial hub angles in +-init_angle",
        unit="rad",
        low=0.0,
        metavar="RAD",
    )
    init_deflection: float = _option(
        0.0,
        "float",
        "random initial tip deflection in +-init_deflection",
        unit="m",
        low=0.0,
        metavar="M",
    )
    param_spread: float = _option(
        0.0,
        "float",
        "random beam-parameter spread",
        unit="%",
        low=0.0,
        high=100.0,
        high_open=True,
        metavar="PCT",
    )
    randomize_disturbance_phase: bool = _option(False, "bool", "random disturbance phases")
    observation_mode: str = _option(
        "boundary",
        "choice",
        "observation layout",
        choices=OBSERVATION_MODES,
    )
    render_mode: str | None = _option(
        None, "choice", "how render() draws", choices=RENDER_MODES, optional=True, cli=False
    )
    num_threads: int | None = _option(
        None,
        "int",
        "engine threads",
        low=1,
        optional=True,
        default_text="$FLEXMAS_NUM_THREADS or 1",
        metavar="T",
    )


def _num(x: float) -> str:
    return f"{x:g}"


@dataclass(frozen=True)
class Option:
    """One option of :class:`EnvOptions`: its name, default and declaration (read-only)."""

    name: str
    default: Any
    kind: str
    help: str
    unit: str
    low: float | None
    high: float | None
    low_open: bool
    high_open: bool
    choices: tuple[str, ...]
    optional: bool
    default_text: str
    metavar: str
    cli: bool
    stored: bool
    stored_type: str
    type_hint: str

    @property
    def flag(self) -> str:
        """The command-line flag: ``--frame-skip`` for ``frame_skip``."""
        return "--" + self.name.replace("_", "-")

    def bounds_text(self) -> str:
        """The allowed numbers: ``> 0``, ``>= 1``, ``in [4, 500]``, ``in [0, 100)``
        (:func:`flexmas_env.validation.range_text`, as the messages say them)."""
        if self.low is None:
            return ""
        return range_text(self.low, self.high, low_open=self.low_open, high_open=self.high_open)

    def in_bounds(self, value: float) -> bool:
        """Whether the number ``value`` lies inside the bounds (a NaN never does)."""
        return in_range(
            value, self.low, self.high, low_open=self.low_open, high_open=self.high_open
        )

    def default_words(self) -> str:
        """The default as the help texts say it: ``on``, ``off``, ``20``, ``1e-3``, ..."""
        if self.default is None:
            return self.default_text
        if self.kind == "bool":
            return "on" if self.default else "off"
        if isinstance(self.default, float) and 0 < abs(self.default) < 1e-2:
            return f"{self.default:.0e}".replace("e-0", "e-")
        if isinstance(self.default, float):
            return _num(self.default)
        return str(self.default)

    def allowed_text(self) -> str:
        """What the option takes, for the option table of docs/environment.md."""
        if self.kind == "int":
            text = f"integer {self.bounds_text()}"
        elif self.kind == "float":
            text = f"number {self.bounds_text()}"
        elif self.kind == "bool":
            text = "bool"
        elif self.kind == "choice":
            text = ", ".join(f'`"{c}"`' for c in self.choices)
        elif self.kind == "weights":
            text = f"`RewardWeights` or a dict of {', '.join(REWARD_WEIGHT_KEYS)} (each >= 0)"
        else:
            text = "`NetworkScenario` or plain data"
        return f"{text} or None" if self.optional else text

    def line_help(self) -> str:
        """The one line of :func:`docstring_block`: help, unit, bounds, a None default."""
        text = f"{self.help} [{self.unit}]" if self.unit else self.help
        if self.kind == "choice":
            return f"{text}: " + " or ".join(f'"{c}"' for c in self.choices)
        if self.kind in ("int", "float") and self.high is not None:
            text += f", {self.bounds_text()}"
        if self.kind in ("int", "float") and self.default is None and self.default_text:
            text += f" (default {self.default_text})"
        return text

    def literal(self) -> str:
        """The default as Python source: ``None``, ``True``, ``20``, ``1e-3``, ``"boundary"``."""
        if isinstance(self.default, str):
            return f'"{self.default}"'
        if isinstance(self.default, float) and self.default:
            return self.default_words()
        return repr(self.default)

    def cli_help(self, default_words: str | None = None, note: str = "") -> str:
        """A command line's help: help, unit, the default (``default_words`` instead if
        given), then ``note`` after a semicolon; ``%`` escaped for argparse."""
        text = f"{self.help} [{self.unit}]" if self.unit else self.help
        words = self.default_words() if default_words is None else default_words
        if words:
            text += f" ({words})"
        if note:
            text += f"; {note}"
        return text.replace("%", "%%")


def _options() -> tuple[Option, ...]:
    out = []
    for f in fields(EnvOptions):
        meta = dict(f.metadata)
        if f.default is MISSING or set(meta) != {
            "kind",
            "help",
            "unit",
            "low",
            "high",
            "low_open",
            "high_open",
            "choices",
            "optional",
            "default_text",
            "metavar",
            "cli",
            "stored",
            "stored_type",
        }:  # pragma: no cover - a field declared without _option
            raise TypeError(f"EnvOptions.{f.name} must be declared with _option()")
        if meta["kind"] not in KINDS:  # pragma: no cover - a declaration error
            raise TypeError(f"EnvOptions.{f.name}: unknown kind {meta['kind']!r}")
        out.append(Option(name=f.name, default=f.default, type_hint=str(f.type), **meta))
    return tuple(out)


#: The declarations, in the order of :class:`EnvOptions`.
OPTIONS: tuple[Option, ...] = _options()
#: The declarations by name.
OPTION: Mapping[str, Option] = {o.name: o for o in OPTIONS}


# ============================================================ the vector env's own options
#: The autoreset modes (the names of ``venv.autoreset_mode``).
AUTORESET_MODES = ("next_step", "same_step")
_NAMES = {
    "next_step": "next_step",
    "NextStep": "next_step",
    AutoresetMode.NEXT_STEP: "next_step",
    "same_step": "same_step",
    "SameStep": "same_step",
    AutoresetMode.SAME_STEP: "same_step",
}
#: The keyword arguments of ``vector_env`` beyond those of ``parallel_env``.
VECTOR_OPTIONS = ("num_envs", "autoreset_mode", "render_copy")


def check_autoreset_mode(value: object) -> str:
    """``"next_step"`` or ``"same_step"`` from the enum or one of its spellings; else one line."""
    try:
        name = _NAMES.get(value)
    except TypeError:  # unhashable
        name = None
    if name is None:
        raise ValueError(
            "vector_env: autoreset_mode must be gymnasium.vector.AutoresetMode.NEXT_STEP or "
            "SAME_STEP, or one of 'next_step', 'NextStep', 'same_step', 'SameStep' "
            f"(DISABLED is not supported: a copy restarts on its own), got {value!r}"
        )
    return name


def check_num_envs(value: object) -> int:
    """``num_envs``: an integer >= 1 (:func:`flexmas_env.validation.check_int`)."""
    return check_int(value, "vector_env: num_envs", low=1)


def check_render_copy(value: object, num_envs: int) -> int:
    """``render_copy``: a copy's index, an integer in ``[0, num_envs)``."""
    return check_int(value, "vector_env: render_copy", low=0, high=num_envs, high_open=True)


def check_vector_options(options: Mapping[str, Any]) -> dict[str, Any]:
    """Check ``num_envs``, ``autoreset_mode`` and ``render_copy`` of ``options`` (those given).

    Returns the checked values (``autoreset_mode`` as its name); the other keys are
    left alone. Used by :func:`flexmas_env.envs.vector.vector_env` and by
    :func:`flexmas_env.core.plain_data.env_kwargs_from_data` (``vector=True``).
    """
    out: dict[str, Any] = {}
    if "num_envs" in options:
        out["num_envs"] = check_num_envs(options["num_envs"])
    if "autoreset_mode" in options:
        out["autoreset_mode"] = check_autoreset_mode(options["autoreset_mode"])
    if "render_copy" in options:
        out["render_copy"] = check_render_copy(options["render_copy"], out.get("num_envs", 1))
    return out
