"""Every option of ``parallel_env`` / ``vector_env`` as plain data (dicts, lists, numbers, strings).

For frameworks that hand the env a config dict (RLlib's ``env_creator(env_config)``,
Ray Tune's search spaces, JSON/TOML/YAML files), every keyword argument must be
expressible without Python objects. :func:`env_kwargs_from_data` turns such a dict
into the keyword arguments of :func:`flexmas_env.parallel_env` (or
:func:`flexmas_env.vector_env`), and :func:`env_kwargs_to_data` goes back.

The scenario as data: :mod:`flexmas_env.network.scenario_data` (:func:`scenario_from_data`,
:func:`scenario_to_data`, used here) lists its forms; objects are accepted
everywhere too, so the functions are no-ops on keyword arguments that already hold
objects.

The options and their kinds are declared once in :mod:`flexmas_env.core.options`
(:data:`ENV_OPTIONS` is their names). Every error is a ``ValueError`` whose message
starts with the path of the field (``env_config.dt: ...``). Nothing is converted
leniently: a number field takes an int or a float (``5`` and ``5.0``), an integer field
an int (``5.0`` is refused); a string (``"5"``) or a bool (``true``) is refused in either
(the rules of :mod:`flexmas_env.validation`, the same as the keyword arguments').

This module imports nothing of Ray.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import numpy as np

from flexmas_env.core.env_config import make_config
from flexmas_env.core.options import OPTIONS, VECTOR_OPTIONS, check_vector_options
from flexmas_env.network.scenario_data import (
    _check_keys,
    _fail,
    scenario_from_data,
    scenario_to_data,
)
from flexmas_env.validation import check_real, is_real

__all__ = [
    "ENV_OPTIONS",
    "env_kwargs_from_data",
    "env_kwargs_to_data",
]

#: The keyword arguments of ``parallel_env`` (:class:`flexmas_env.core.options.EnvOptions`).
ENV_OPTIONS: tuple[str, ...] = tuple(o.name for o in OPTIONS)
#: The number options, each checked finite here (``env_config.dt: must be finite``).
_FLOAT_OPTIONS: tuple[str, ...] = tuple(o.name for o in OPTIONS if o.kind == "float")


# ============================================================ env options
def _plain_scalar(value: Any) -> Any:
    """numpy scalars (e.g. from a Tune search space) as Python numbers."""
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        return float(value)
    return value


def env_kwargs_from_data(
    env_config: Mapping[str, Any], *, vector: bool = False, check: bool = True
) -> dict[str, Any]:
    """Keyword arguments of ``parallel_env`` (or ``vector_env`` with ``vector=True``).

    Parameters
    ----------
    env_config : dict
        Plain data: the options of :func:`flexmas_env.parallel_env` (``scenario`` in any
        form of :func:`scenario_from_data`, ``reward_weights`` as a dict), plus with
        ``vector=True`` ``num_envs``, ``autoreset_mode`` and ``render_copy``.
    vector : bool
        Accept the options of ``vector_env`` too.
    check : bool
        Validate the options now (:func:`flexmas_env.core.env_config.make_config`), so that a bad
        value fails here, naming the option, rather than when the env is built.

    Raises
    ------
    ValueError
        For an unknown option (listing the allowed ones) or a bad value (naming it).
    """
    if not isinstance(env_config, Mapping):
        raise _fail("env_config", f"must be a dict, got {type(env_config).__name__}")
    allowed = ENV_OPTIONS + (VECTOR_OPTIONS if vector else ())
    _check_keys(env_config, allowed, "env_config")
    kwargs = {k: _plain_scalar(v) for k, v in env_config.items()}
    if vector:
        try:
            kwargs.update(check_vector_options(kwargs))
        except ValueError as exc:
            raise _fail("env_config", str(exc)) from None
    if "scenario" in kwargs:
        kwargs["scenario"] = scenario_from_data(kwargs["scenario"], "env_config.scenario")
    if isinstance(kwargs.get("reward_weights"), Mapping):
        kwargs["reward_weights"] = {
            k: _plain_scalar(v) for k, v in kwargs["reward_weights"].items()
        }
    for key in _FLOAT_OPTIONS:
        v = kwargs.get(key)
        if is_real(v):  # named by its path even with check=False; the range is make_config's
            check_real(v, f"env_config.{key}:")
    if check:
        env_kw = {k: v for k, v in kwargs.items() if k in ENV_OPTIONS}
        try:
            make_config(**env_kw)
        except ValueError as exc:
            raise _fail("env_config", str(exc)) from None
    return kwargs


def env_kwargs_to_data(kwargs: Mapping[str, Any]) -> dict[str, Any]:
    """The plain form of keyword arguments of ``parallel_env``/``vector_env``.

    ``scenario`` through :func:`scenario_to_data`, ``reward_weights`` as a dict, numpy
    scalars as Python numbers; the rest as given.
    """
    out: dict[str, Any] = {}
    for key, value in kwargs.items():
        if key == "scenario":
            out[key] = scenario_to_data(scenario_from_data(value))
        elif (
            key == "reward_weights"
            and dataclasses.is_dataclass(value)
            and not isinstance(value, type)
        ):
            out[key] = dataclasses.asdict(value)
        else:
            out[key] = _plain_scalar(value)
    return out
