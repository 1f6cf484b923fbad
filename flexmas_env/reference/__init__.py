"""The paper's reference controller: the policy, its gains, event triggers and Theorem-1 checks.

:class:`PaperETCController` (:mod:`.controller`) is the paper's adaptive
event-triggered boundary controller (26)-(32) as a ``flexmas_v0`` policy, for
one env (a dict of observations) or ``B`` copies (``(B, N, D)`` arrays of a
vector env). It is :class:`CommandLaw` (:mod:`.law`: the command law (26) and
the adaptive laws (27)-(28), batched, reusable by a policy that chooses
transmissions itself) plus a trigger, both built from an :class:`InterfaceSpec`
(:mod:`.interface`: the env's static interface as plain data, and the
controller's options and variants) or from an env. :mod:`.formulas` states the
law as pure functions (the readable reference the tests check against),
:mod:`.compiled` is the compiled arithmetic the law and the paper's trigger run.
The other pieces do not depend on the environment: :mod:`.gains` (every number
of the controller and of the triggers, with its source, and the paper's printed
results), :mod:`.triggers` (sampled event triggers vectorized over ``(B, N, 2)``,
their base class in :mod:`.trigger_base`) and :mod:`.theorem` (the sufficient
conditions of Theorem 1).
"""

from __future__ import annotations

from .controller import PaperETCController
from .formulas import (
    barrier_gain,
    control_law,
    leaky_step,
    network_inputs,
    robust_term,
    sliding_variable,
)
from .gains import (
    RBF_INPUT_NAMES,
    ControllerGains,
    Etc39Params,
    Etc43Params,
    PaperDynamicETCParams,
    default_rbf,
    paper_alt_trigger_params,
    paper_etc39_params,
    paper_etc43_params,
    paper_gains,
    paper_trigger_params,
    rbf_features,
)
from .interface import (
    FAITHFUL_OPTIONS,
    OBSERVATION_INPUTS,
    PRACTICAL_OPTIONS,
    VARIANTS,
    ControllerOptions,
    InterfaceSpec,
    as_interface_spec,
)
from .law import CommandLaw
from .paper_numbers import (
    PAPER_EVENT_COUNTS,
    PAPER_MAX_RATES,
    PAPER_N_SAMPLES,
    PAPER_TABLE1,
    PAPER_THEOREM_NUMBERS,
)
from .theorem import (
    XI_TERM_NAMES,
    TheoremCheck,
    VarsigmaChoice,
    check_theorem1,
    per_agent_varsigma,
)
from .trigger_base import Trigger
from .triggers import (
    TRIGGER_NAMES,
    PaperDynamicETC,
    RelativeThresholdETC,
    StaticDecayingETC,
    TimeTriggered,
    make_trigger,
)

__all__ = [
    "PaperETCController",
    "CommandLaw",
    "InterfaceSpec",
    "as_interface_spec",
    "ControllerOptions",
    "FAITHFUL_OPTIONS",
    "PRACTICAL_OPTIONS",
    "VARIANTS",
    "OBSERVATION_INPUTS",
    "sliding_variable",
    "barrier_gain",
    "robust_term",
    "control_law",
    "leaky_step",
    "network_inputs",
    "ControllerGains",
    "PaperDynamicETCParams",
    "Etc39Params",
    "Etc43Params",
    "paper_gains",
    "paper_trigger_params",
    "paper_alt_trigger_params",
    "paper_etc39_params",
    "paper_etc43_params",
    "default_rbf",
    "rbf_features",
    "RBF_INPUT_NAMES",
    "PAPER_N_SAMPLES",
    "PAPER_EVENT_COUNTS",
    "PAPER_MAX_RATES",
    "PAPER_TABLE1",
    "PAPER_THEOREM_NUMBERS",
    "Trigger",
    "PaperDynamicETC",
    "RelativeThresholdETC",
    "StaticDecayingETC",
    "TimeTriggered",
    "make_trigger",
    "TRIGGER_NAMES",
    "TheoremCheck",
    "VarsigmaChoice",
    "check_theorem1",
    "per_agent_varsigma",
    "XI_TERM_NAMES",
]
