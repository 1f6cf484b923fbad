"""The versioned JSON schemas of ``metrics.json`` and ``table1.json``, and a small validator.

The schemas are JSON Schema (draft 2020-12) documents built from the field
tables below, so the tables are the single source of the metric names, units
and definitions (``docs/evaluation.md`` lists them too; a test checks both
agree). :func:`validate` implements the subset of JSON Schema the schemas use
(``type``, ``properties``, ``required``, ``additionalProperties``, ``items``,
``enum``, ``const``, ``minimum``, ``maximum``, ``minItems``, ``maxItems``,
``pattern`` and local ``$ref``), so no dependency is needed; any full JSON
Schema validator accepts the same documents (each output folder carries a copy
of the schema as ``metrics.schema.json``).

Versioning: ``schema_version`` is ``MAJOR.MINOR.PATCH``. A removed or renamed
field, or a changed meaning or unit, bumps MAJOR; a new optional field bumps
MINOR; documentation-only changes bump PATCH.

History of ``metrics.json``: 2.0.0 removed the timestamps and wall times
(``generated_at``, ``wall_time``, per episode ``wall_time``; they moved to
``manifest.json``) so the same command gives the same file, and added
``evaluation`` (sampling mode, batch size, ``deflection_after``), each policy's
``sampling`` and ``execution`` (batch layout), each episode's ``batch`` and the
metric ``max_deflection_after_t0``. 1.0.0: the first version. ``table1.json``
2.0.0 likewise dropped ``generated_at`` and ``wall_time``.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from typing import Any

__all__ = [
    "METRICS_SCHEMA",
    "METRICS_SCHEMA_ID",
    "METRICS_SCHEMA_VERSION",
    "TABLE1_SCHEMA",
    "TABLE1_SCHEMA_ID",
    "TABLE1_SCHEMA_VERSION",
    "AGENT_FIELDS",
    "AGGREGATION",
    "EPISODE_FIELDS",
    "SchemaError",
    "validate",
    "is_valid",
]

METRICS_SCHEMA_ID = "flexmas-eval/metrics"
METRICS_SCHEMA_VERSION = "2.0.0"
TABLE1_SCHEMA_ID = "flexmas-eval/table1"
TABLE1_SCHEMA_VERSION = "2.0.0"

_NUM = {"type": "number"}
_NUM_OR_NULL = {"type": ["number", "null"]}
_COUNT = {"type": "integer", "minimum": 0}

#: Per-agent metrics of one episode: name -> (JSON type, unit, definition). ``nullable``
#: types are ``["number", "null"]``. Input 1 is the tip force, input 2 the hub torque.
AGENT_FIELDS: dict[str, tuple[dict[str, Any], str, str]] = {
    "return": (_NUM, "-", "Episode return: sum of the agent's env rewards."),
    "cost_alpha1": (_NUM, "m^2 s", "Unweighted reward term: integral of alpha1^2 dt."),
    "cost_alpha2": (_NUM, "rad^2 s", "Unweighted reward term: integral of alpha2^2 dt."),
    "cost_vibration": (_NUM, "J s", "Unweighted reward term: integral of E_vib dt."),
    "cost_triggers": (_COUNT, "count", "Unweighted reward term: transmissions, both inputs."),
    "iae_alpha1": (_NUM, "m s", "Integral of |alpha1| dt (trapezoid over the samples)."),
    "iae_alpha2": (_NUM, "rad s", "Integral of |alpha2| dt (trapezoid over the samples)."),
    "settling_time_5pct": (
        _NUM_OR_NULL,
        "s",
        "The earliest sample time t_k such that |theta_i - a_i theta_d| <= 0.05 |theta_d| at "
        "t_k and at every later sample of the episode; 0 if always inside; null if outside at "
        "the last sample.",
    ),
    "settling_time_2pct": (_NUM_OR_NULL, "s", "As settling_time_5pct with 0.02 |theta_d|."),
    "tip_settling_time_5pct": (
        _NUM_OR_NULL,
        "s",
        "As settling_time_5pct for the tip: |x_i(l) - a_i l theta_d| <= 0.05 l |theta_d|.",
    ),
    "tip_settling_time_2pct": (_NUM_OR_NULL, "s", "As tip_settling_time_5pct with 0.02."),
    "final_abs_alpha1": (_NUM, "m", "|alpha1| = |x_i(l) - a_i l theta_d| at the last sample."),
    "final_abs_alpha2": (_NUM, "rad", "|alpha2| = |theta_i - a_i theta_d| at the last sample."),
    "max_vibration": (_NUM, "m", "max over the episode and the grid of |y_i(s, t)|."),
    "max_vibration_after_settling": (
        _NUM_OR_NULL,
        "m",
        "max over the grid of |y_i(s, t)| for t >= settling_time_5pct; null if not settled.",
    ),
    "max_deflection_after_t0": (
        _NUM_OR_NULL,
        "m",
        "max over the samples t >= T0 (evaluation.deflection_after, default 5 s) and the "
        "grid of |y_i(s, t)|: the residual vibration once the start-up transient is over; "
        "null if the episode ends before T0.",
    ),
    "vibration_energy_integral": (
        _NUM,
        "J s",
        "Integral of the vibration energy E_vib = 1/2 int (T y'^2 + EI y''^2 + rho yd^2) ds "
        "over the episode (equals cost_vibration).",
    ),
    "events_input1": (
        _COUNT,
        "count",
        "Transmissions of input 1 (the reference controller always transmits at t = 0).",
    ),
    "events_input2": (_COUNT, "count", "Transmissions of input 2."),
    "event_rate_input1": (_NUM, "-", "events_input1 / env steps (a fraction, 0..1)."),
    "event_rate_input2": (_NUM, "-", "events_input2 / env steps."),
    "min_inter_event_time_input1": (
        _NUM_OR_NULL,
        "s",
        "Smallest time between two consecutive transmissions of input 1; null with < 2 events.",
    ),
    "min_inter_event_time_input2": (_NUM_OR_NULL, "s", "As above, input 2."),
    "mean_inter_event_time_input1": (
        _NUM_OR_NULL,
        "s",
        "Mean time between consecutive transmissions of input 1; null with < 2 events.",
    ),
    "mean_inter_event_time_input2": (_NUM_OR_NULL, "s", "As above, input 2."),
    "max_beta_ratio_input1": (
        _NUM,
        "-",
        "max over the samples of |beta1| / h_1 (h_hi where beta > 0, else h_lo); "
        ">= 1 means the output constraint (8) was reached.",
    ),
    "max_beta_ratio_input2": (_NUM, "-", "As above for beta2 and h_2."),
    "min_constraint_margin_input1": (
        _NUM,
        "m",
        "min over the samples of min(h_hi - beta1, beta1 + h_lo); <= 0 means (8) broken.",
    ),
    "min_constraint_margin_input2": (_NUM, "rad", "As above for beta2."),
    "constraint_violated": (
        {"type": "boolean"},
        "-",
        "Whether any sample broke the output constraint (8) (a margin <= 0), either input.",
    ),
}

#: How the episode's ``aggregate`` combines the agents' values, per field:
#: ``mean`` over agents, ``sum``, ``max``, ``min``, ``any``; ``max_or_null`` is the largest
#: value, null if any agent's is null (the network settles when its last agent does);
#: ``min_nonnull`` / ``mean_nonnull`` ignore nulls (null if all are null).
AGGREGATION: dict[str, str] = {
    "return": "mean",
    "cost_alpha1": "mean",
    "cost_alpha2": "mean",
    "cost_vibration": "mean",
    "cost_triggers": "sum",
    "iae_alpha1": "mean",
    "iae_alpha2": "mean",
    "settling_time_5pct": "max_or_null",
    "settling_time_2pct": "max_or_null",
    "tip_settling_time_5pct": "max_or_null",
    "tip_settling_time_2pct": "max_or_null",
    "final_abs_alpha1": "max",
    "final_abs_alpha2": "max",
    "max_vibration": "max",
    "max_vibration_after_settling": "max_or_null",
    "max_deflection_after_t0": "max_or_null",
    "vibration_energy_integral": "mean",
    "events_input1": "sum",
    "events_input2": "sum",
    "event_rate_input1": "max",
    "event_rate_input2": "max",
    "min_inter_event_time_input1": "min_nonnull",
    "min_inter_event_time_input2": "min_nonnull",
    "mean_inter_event_time_input1": "mean_nonnull",
    "mean_inter_event_time_input2": "mean_nonnull",
    "max_beta_ratio_input1": "max",
    "max_beta_ratio_input2": "max",
    "min_constraint_margin_input1": "min",
    "min_constraint_margin_input2": "min",
    "constraint_violated": "any",
}

#: Fields of one episode besides ``agents`` and ``aggregate``.
EPISODE_FIELDS: dict[str, tuple[dict[str, Any], str, str]] = {
    "seed": ({"type": ["integer", "null"]}, "-", "Seed of env.reset and policy.reset."),
    "n_steps": (_COUNT, "count", "Env steps taken (fewer than scenario.n_steps if terminated)."),
    "duration": (_NUM, "s", "Simulated time, n_steps * sample_time."),
    "terminated": ({"type": "boolean"}, "-", "The env terminated the episode."),
    "truncated": ({"type": "boolean"}, "-", "The episode reached the horizon."),
    "termination_reason": (
        {"type": ["string", "null"]},
        "-",
        "Name of the env's termination_reason code (flexmas_env.core.engine.TERMINATION_REASONS: "
        "constraint_violation, non_finite_state, out_of_bounds); null if not terminated.",
    ),
    "termination_detail": (
        {"type": ["string", "null"]},
        "-",
        "The env's termination_message (a sentence naming the entry, agent and value), or null.",
    ),
    "batch": (
        {
            "type": "object",
            "properties": {
                "chunk": {"type": "integer", "minimum": 0},
                "copy": {"type": "integer", "minimum": 0},
                "size": {"type": "integer", "minimum": 1},
            },
            "required": ["chunk", "copy", "size"],
            "additionalProperties": False,
        },
        "-",
        "Where the episode ran: copy `copy` of chunk `chunk` (0-based, in seed order) of "
        "`size` copies; size 1 is one episode alone on flexmas_env.parallel_env.",
    ),
}


def _described(schema: Mapping[str, Any], unit: str, text: str) -> dict[str, Any]:
    out = dict(schema)
    out["description"] = f"[{unit}] {text}" if unit != "-" else text
    return out


def _agent_metrics_schema() -> dict[str, Any]:
    props = {k: _described(s, u, d) for k, (s, u, d) in AGENT_FIELDS.items()}
    return {
        "type": "object",
        "properties": props,
        "required": list(props),
        "additionalProperties": False,
    }


def _aggregate_schema() -> dict[str, Any]:
    props = {}
    for k, (s, u, d) in AGENT_FIELDS.items():
        rule = AGGREGATION[k]
        sch = dict(s)
        if rule in ("max_or_null", "min_nonnull", "mean_nonnull"):
            sch = dict(_NUM_OR_NULL)
        props[k] = _described(sch, u, f"Aggregate over agents ({rule}) of: {d}")
    return {
        "type": "object",
        "properties": props,
        "required": list(props),
        "additionalProperties": False,
    }


_STATS = {
    "type": "object",
    "description": "Statistics over the episodes of one aggregate field: mean, std "
    "(population), min, max over the non-null values and n, the number of non-null "
    "episodes (for booleans: count_true and n).",
    "properties": {
        "mean": _NUM_OR_NULL,
        "std": _NUM_OR_NULL,
        "min": _NUM_OR_NULL,
        "max": _NUM_OR_NULL,
        "count_true": _COUNT,
        "n": _COUNT,
    },
    "required": ["n"],
    "additionalProperties": False,
}

_FLOAT_PAIR = {"type": "array", "items": _NUM, "minItems": 2, "maxItems": 2}

_SCENARIO = {
    "type": "object",
    "description": "The scenario every policy ran on.",
    "properties": {
        "env_kwargs": {
            "type": "object",
            "description": "Keyword arguments of flexmas_env.parallel_env (JSON values).",
        },
        "agents": {"type": "array", "items": {"type": "string"}, "minItems": 1},
        "n_agents": {"type": "integer", "minimum": 1},
        "sample_time": _described(_NUM, "s", "Env step, dt * frame_skip."),
        "n_steps": _described(_COUNT, "count", "Env steps of a full episode (max_cycles)."),
        "horizon": _described(_NUM, "s", "n_steps * sample_time."),
        "theta_d": _described(_NUM, "rad", "Leader angle."),
        "gauge": {"type": "array", "items": _NUM, "description": "a_i = +-1 per agent."},
        "h_lo": _described(_FLOAT_PAIR, "m, rad", "Lower constraint magnitudes of (8)."),
        "h_hi": _described(_FLOAT_PAIR, "m, rad", "Upper constraint magnitudes of (8)."),
    },
    "required": [
        "env_kwargs",
        "agents",
        "n_agents",
        "sample_time",
        "n_steps",
        "horizon",
        "theta_d",
        "gauge",
        "h_lo",
        "h_hi",
    ],
    "additionalProperties": False,
}

_EVALUATION = {
    "type": "object",
    "description": "How the policies were run (the options that shape the results).",
    "properties": {
        "sampling": {
            "enum": ["native", "common"],
            "description": "native: each policy at the sampling it was designed or trained "
            "for (policies[].sampling); common: one frame_skip for all (--sampling).",
        },
        "batch_size": _described(
            {"type": "integer", "minimum": 1},
            "count",
            "--batch: the largest number of episodes of one policy run together as copies "
            "of one vector env (a chunk); the seeds are cut into chunks in order.",
        ),
        "deflection_after": _described(
            {"type": "number", "minimum": 0},
            "s",
            "T0 of max_deflection_after_t0 (--deflection-after).",
        ),
    },
    "required": ["sampling", "batch_size", "deflection_after"],
    "additionalProperties": False,
}

_SAMPLING = {
    "type": "object",
    "description": "The sampling this policy ran at, on the scenario's physics dt.",
    "properties": {
        "frame_skip": {"type": "integer", "minimum": 1},
        "dt": _described(_NUM, "s", "Physics step (the same for every policy)."),
        "sample_time": _described(_NUM, "s", "The policy's env step, dt * frame_skip."),
        "n_steps": _described(_COUNT, "count", "Env steps of a full episode."),
        "horizon": _described(_NUM, "s", "n_steps * sample_time."),
        "native_frame_skip": {
            "type": ["integer", "null"],
            "description": "The frame_skip the policy was designed or trained for (reference "
            "controllers 1, an SB3 model its training value); null if it has none.",
        },
        "source": {"type": "string", "description": "Why this frame_skip, in words."},
        "env_kwargs": {
            "type": "object",
            "description": "The flexmas_env.parallel_env keyword arguments of its episodes.",
        },
    },
    "required": [
        "frame_skip",
        "dt",
        "sample_time",
        "n_steps",
        "horizon",
        "native_frame_skip",
        "source",
        "env_kwargs",
    ],
    "additionalProperties": False,
}

_EXECUTION = {
    "type": "object",
    "description": "The batch layout of this policy's episodes (episodes[].batch per episode).",
    "properties": {
        "mode": {
            "enum": ["batched", "single"],
            "description": "batched: chunks of episodes as copies of flexmas_env.vector_env "
            "(a policy that acts on a batch); single: one episode at a time on "
            "flexmas_env.parallel_env (a policy for one network, or --batch 1).",
        },
        "batch_size": {"type": "integer", "minimum": 1},
        "chunks": {
            "type": "array",
            "items": {"type": "integer", "minimum": 1},
            "description": "Episodes per chunk, in seed order.",
        },
    },
    "required": ["mode", "batch_size", "chunks"],
    "additionalProperties": False,
}

_VERSION_PATTERN = r"^[0-9]+\.[0-9]+\.[0-9]+$"

METRICS_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "$id": METRICS_SCHEMA_ID,
    "title": "flexmas-eval metrics",
    "description": "Per-agent and aggregated metrics of one or more policies on one scenario "
    "and the same seeds (docs/evaluation.md).",
    "type": "object",
    "properties": {
        "schema": {"const": METRICS_SCHEMA_ID},
        "schema_version": {"type": "string", "pattern": _VERSION_PATTERN},
        "generator": {
            "type": "object",
            "properties": {
                "name": {"const": "flexmas-eval"},
                "package_version": {"type": "string"},
                "python": {"type": "string"},
                "argv": {"type": "array", "items": {"type": "string"}},
            },
            "required": ["name", "package_version", "python", "argv"],
            "additionalProperties": False,
        },
        "scenario": {"$ref": "#/$defs/scenario"},
        "evaluation": {"$ref": "#/$defs/evaluation"},
        "seeds": {"type": "array", "items": {"type": ["integer", "null"]}, "minItems": 1},
        "definitions": {
            "type": "object",
            "description": "Field name -> '[unit] definition' for the agent and aggregate "
            "fields, and the aggregation rule of each field.",
            "properties": {
                "agent_fields": {"type": "object"},
                "aggregation": {"type": "object"},
            },
            "required": ["agent_fields", "aggregation"],
        },
        "policies": {"type": "array", "items": {"$ref": "#/$defs/policy"}, "minItems": 1},
    },
    "required": [
        "schema",
        "schema_version",
        "generator",
        "scenario",
        "evaluation",
        "seeds",
        "definitions",
        "policies",
    ],
    "additionalProperties": False,
    "$defs": {
        "scenario": _SCENARIO,
        "evaluation": _EVALUATION,
        "sampling": _SAMPLING,
        "execution": _EXECUTION,
        "agent_metrics": _agent_metrics_schema(),
        "aggregate_metrics": _aggregate_schema(),
        "stats": _STATS,
        "episode": {
            "type": "object",
            "properties": {
                **{k: _described(s, u, d) for k, (s, u, d) in EPISODE_FIELDS.items()},
                "agents": {
                    "type": "object",
                    "description": "Agent name -> its metrics.",
                    "additionalProperties": {"$ref": "#/$defs/agent_metrics"},
                },
                "aggregate": {"$ref": "#/$defs/aggregate_metrics"},
            },
            "required": [*EPISODE_FIELDS, "agents", "aggregate"],
            "additionalProperties": False,
        },
        "policy": {
            "type": "object",
            "properties": {
                "name": {"type": "string", "description": "The --policy value as given."},
                "label": {"type": "string", "description": "File-name prefix of its figures."},
                "kind": {"enum": ["builtin", "sb3", "rllib", "module"]},
                "description": {"type": "string"},
                "model": {
                    "type": ["object", "null"],
                    "description": "sb3 policies: path, algo and the training env_kwargs "
                    "(config.json beside the model); null otherwise.",
                },
                "sampling": {"$ref": "#/$defs/sampling"},
                "execution": {"$ref": "#/$defs/execution"},
                "episodes": {
                    "type": "array",
                    "items": {"$ref": "#/$defs/episode"},
                    "minItems": 1,
                },
                "summary": {
                    "type": "object",
                    "description": "Aggregate field -> statistics over the episodes.",
                    "additionalProperties": {"$ref": "#/$defs/stats"},
                },
                "figures": {
                    "type": "array",
                    "items": {"type": "string"},
                    "description": "Figure files of this policy (first episode), relative "
                    "to the output folder.",
                },
            },
            "required": [
                "name",
                "label",
                "kind",
                "description",
                "sampling",
                "execution",
                "episodes",
                "summary",
                "figures",
            ],
            "additionalProperties": False,
        },
    },
}

_TABLE1_CELL = {
    "type": "object",
    "properties": {
        "input1": _COUNT,
        "input2": _COUNT,
        "max_rate_percent": _described(
            _NUM, "%", "Agent 1's larger event count over the samples, in percent."
        ),
        "network_max_rate_percent": _described(
            _NUM, "%", "The largest event rate over all agents and both inputs, in percent."
        ),
        "final_max_abs_alpha2": _described(
            _NUM, "rad", "max over agents of |alpha2| at the last sample."
        ),
        "constraint_violated": {"type": "boolean"},
    },
    "required": ["input1", "input2", "max_rate_percent"],
    "additionalProperties": False,
}

TABLE1_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "$id": TABLE1_SCHEMA_ID,
    "title": "flexmas-eval Table 1",
    "description": "The paper's Table 1 (events of agent 1) beside ours, per trigger and "
    "controller variant.",
    "type": "object",
    "properties": {
        "schema": {"const": TABLE1_SCHEMA_ID},
        "schema_version": {"type": "string", "pattern": _VERSION_PATTERN},
        "scenario": {"$ref": "#/$defs/scenario"},
        "seed": {"type": ["integer", "null"]},
        "agent": {"type": "string", "description": "The agent Table 1 reports (agent 1)."},
        "n_samples": _described(_COUNT, "count", "Our samples (env steps) per episode."),
        "paper_n_samples": _described(_COUNT, "count", "The paper's samples (20000)."),
        "variants": {"type": "array", "items": {"enum": ["faithful", "practical"]}},
        "rows": {
            "type": "array",
            "minItems": 1,
            "items": {
                "type": "object",
                "properties": {
                    "trigger": {"type": "string"},
                    "label": {"type": "string"},
                    "paper": {"$ref": "#/$defs/cell"},
                    "ours": {
                        "type": "object",
                        "description": "Variant -> our numbers.",
                        "additionalProperties": {"$ref": "#/$defs/cell"},
                    },
                },
                "required": ["trigger", "label", "paper", "ours"],
                "additionalProperties": False,
            },
        },
        "ordering": {
            "type": "object",
            "description": "Triggers sorted by agent 1's events (fewest first), per input: "
            "'paper' and each variant.",
        },
    },
    "required": [
        "schema",
        "schema_version",
        "scenario",
        "seed",
        "agent",
        "n_samples",
        "paper_n_samples",
        "variants",
        "rows",
        "ordering",
    ],
    "additionalProperties": False,
    "$defs": {"scenario": _SCENARIO, "cell": _TABLE1_CELL},
}


# --------------------------------------------------------------------------------------
# validator
# --------------------------------------------------------------------------------------


class SchemaError(ValueError):
    """A document does not validate; the message names the JSON path of the first error."""


_TYPES = {
    "object": lambda v: isinstance(v, Mapping),
    "array": lambda v: isinstance(v, (list, tuple)),
    "string": lambda v: isinstance(v, str),
    "boolean": lambda v: isinstance(v, bool),
    "null": lambda v: v is None,
    "integer": lambda v: isinstance(v, int) and not isinstance(v, bool),
    "number": lambda v: isinstance(v, (int, float)) and not isinstance(v, bool),
}


def _resolve(ref: str, root: Mapping[str, Any]) -> Mapping[str, Any]:
    if not ref.startswith("#/"):
        raise SchemaError(f"only local $ref are supported, got {ref!r}")
    node: Any = root
    for part in ref[2:].split("/"):
        node = node[part]
    return node


def _check(value: Any, schema: Mapping[str, Any], root: Mapping[str, Any], path: str) -> None:
    if "$ref" in schema:
        _check(value, _resolve(schema["$ref"], root), root, path)
    if "type" in schema:
        types = schema["type"]
        types = [types] if isinstance(types, str) else list(types)
        if not any(_TYPES[t](value) for t in types):
            raise SchemaError(f"{path}: expected {' or '.join(types)}, got {value!r:.80}")
    if isinstance(value, float) and not math.isfinite(value):
        raise SchemaError(f"{path}: non-finite number {value!r} (JSON has no NaN/inf)")
    if "const" in schema and value != schema["const"]:
        raise SchemaError(f"{path}: expected {schema['const']!r}, got {value!r:.80}")
    if "enum" in schema and value not in schema["enum"]:
        raise SchemaError(f"{path}: {value!r:.80} is not one of {schema['enum']}")
    if _TYPES["number"](value):
        if "minimum" in schema and value < schema["minimum"]:
            raise SchemaError(f"{path}: {value} < minimum {schema['minimum']}")
        if "maximum" in schema and value > schema["maximum"]:
            raise SchemaError(f"{path}: {value} > maximum {schema['maximum']}")
    if isinstance(value, str) and "pattern" in schema and not re.search(schema["pattern"], value):
        raise SchemaError(f"{path}: {value!r:.80} does not match {schema['pattern']!r}")
    if isinstance(value, Mapping):
        props = schema.get("properties", {})
        for key in schema.get("required", ()):
            if key not in value:
                raise SchemaError(f"{path}: missing required field {key!r}")
        extra = schema.get("additionalProperties", True)
        for key, item in value.items():
            if not isinstance(key, str):
                raise SchemaError(f"{path}: object key {key!r} is not a string")
            sub = f"{path}.{key}"
            if key in props:
                _check(item, props[key], root, sub)
            elif extra is False:
                raise SchemaError(f"{path}: unexpected field {key!r}")
            elif isinstance(extra, Mapping):
                _check(item, extra, root, sub)
    if isinstance(value, (list, tuple)):
        if "minItems" in schema and len(value) < schema["minItems"]:
            raise SchemaError(f"{path}: {len(value)} items, fewer than {schema['minItems']}")
        if "maxItems" in schema and len(value) > schema["maxItems"]:
            raise SchemaError(f"{path}: {len(value)} items, more than {schema['maxItems']}")
        if "items" in schema:
            for k, item in enumerate(value):
                _check(item, schema["items"], root, f"{path}[{k}]")


def validate(document: Any, schema: Mapping[str, Any] = METRICS_SCHEMA) -> None:
    """Raise :class:`SchemaError` if ``document`` does not validate against ``schema``.

    Parameters
    ----------
    document : object
        A parsed JSON document (dicts, lists, str, int, float, bool, None).
    schema : mapping
        :data:`METRICS_SCHEMA` (default) or :data:`TABLE1_SCHEMA`.
    """
    _check(document, schema, schema, "$")


def is_valid(document: Any, schema: Mapping[str, Any] = METRICS_SCHEMA) -> bool:
    """Whether ``document`` validates against ``schema`` (see :func:`validate`)."""
    try:
        validate(document, schema)
    except SchemaError:
        return False
    return True


def field_names(kind: str = "agent") -> Sequence[str]:
    """Names of the per-agent metric fields (``kind='agent'``) or the episode fields."""
    return tuple(AGENT_FIELDS) if kind == "agent" else tuple(EPISODE_FIELDS)
