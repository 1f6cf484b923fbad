"""The built-in policies of ``flexmas-eval``: ``zero``, ``random`` and every reference controller.

Every combination of a trigger and a command law (:data:`REFERENCE_POLICIES`), and the
co-tuned ``send-on-delta-codesign`` (:data:`CODESIGN_POLICY`: its thresholds and its
command law's knobs chosen jointly, :data:`flexmas_env.reference.gains.CODESIGN`).
Re-exported by :mod:`baselines.policies` (the module docstring there lists them).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from flexmas_env.reference.controller import PaperETCController
from flexmas_env.reference.gains import CODESIGN, codesign_send_on_delta_params
from flexmas_env.reference.interface import CODESIGN_OPTIONS, as_interface_spec
from flexmas_env.reference.triggers import SendOnDeltaETC

__all__ = [
    "BUILTIN_POLICIES",
    "ZeroPolicy",
    "RandomPolicy",
    "REFERENCE_POLICIES",
    "REFERENCE_TRIGGERS",
    "REFERENCE_VARIANTS",
    "REFERENCE_FRAME_SKIP",
    "CODESIGN_POLICY",
    "codesign_controller",
    "reference_policy_name",
    "policy_names_help",
]


def _controller(trigger: str, variant: str = "faithful") -> Callable[[Any], Any]:
    def build(env: Any) -> Any:
        return PaperETCController(env, trigger=trigger, variant=variant)

    return build


class ZeroPolicy:
    """No control: command 0 and no transmission for every agent (the paper's Case 1).

    The env's actuators start with command 0 and keep it, so ``u = 0`` throughout
    (with the backlash state at 0 the output of a zero command is 0). Acts on one
    env (``__call__``) or a batch (``reset_batch``, ``act``).
    """

    def __init__(self, env: Any) -> None:
        self.agents = tuple(env.possible_agents)
        self._action = np.array([0.0, 0.0, -1.0, -1.0], dtype=np.float32)

    def reset(self, seed: int | None = None) -> None:
        """Nothing to reset (``seed`` unused)."""

    def reset_batch(self, batch_size: int, seeds: Any = None) -> None:
        """Nothing to reset (``batch_size`` and ``seeds`` unused)."""

    def __call__(self, observations: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        return {a: self._action.copy() for a in self.agents}

    def act(self, observations: np.ndarray) -> np.ndarray:
        """Actions ``(B, N, 4)`` float32 for observations ``(B, N, D)``."""
        obs = np.asarray(observations)
        return np.broadcast_to(self._action, (*obs.shape[:2], 4)).copy()


class RandomPolicy:
    """Uniform random actions in ``[-1, 1]^4`` per agent, from ``default_rng(seed)``.

    A pure function of each episode's seed: on one env ``reset(seed)`` reseeds its
    generator; on a batch ``reset_batch(B, seeds)`` gives copy ``k`` its own
    ``default_rng(seeds[k])``, so copy ``k`` draws exactly the actions of a
    single-env episode with seed ``seeds[k]``, whatever the batch around it.
    """

    def __init__(self, env: Any) -> None:
        self.agents = tuple(env.possible_agents)
        agent = self.agents[0]
        single = getattr(env, "single_action_space", None)
        space = single(agent) if callable(single) else env.action_space(agent)
        self._low = np.asarray(space.low, dtype=np.float64)
        self._high = np.asarray(space.high, dtype=np.float64)
        self._rng = np.random.default_rng()
        self._rngs: list[np.random.Generator] = []

    def reset(self, seed: int | None = None) -> None:
        """Reseed: the same seed gives the same action sequence."""
        self._rng = np.random.default_rng(seed)

    def reset_batch(self, batch_size: int, seeds: Any = None) -> None:
        """One generator per copy: ``default_rng(seeds[k])`` (unseeded without ``seeds``)."""
        B = int(batch_size)
        seeds = [None] * B if seeds is None else list(seeds)
        if len(seeds) != B:
            raise ValueError(f"RandomPolicy: need {B} seeds, got {len(seeds)}")
        self._rngs = [np.random.default_rng(s) for s in seeds]

    def _draw(self, rng: np.random.Generator) -> np.ndarray:
        a = rng.uniform(self._low, self._high, size=(len(self.agents), self._low.size))
        return a.astype(np.float32)

    def __call__(self, observations: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        return dict(zip(self.agents, self._draw(self._rng), strict=True))

    def act(self, observations: np.ndarray) -> np.ndarray:
        """Actions ``(B, N, 4)`` float32: copy ``k`` from its own generator."""
        B = np.asarray(observations).shape[0]
        if B != len(self._rngs):
            raise RuntimeError(
                f"RandomPolicy: {B} copies observed, {len(self._rngs)} generators "
                "(call reset_batch(B, seeds) first)"
            )
        return np.stack([self._draw(rng) for rng in self._rngs])


#: Trigger of :func:`flexmas_env.reference.triggers.make_trigger` -> the name of the
#: faithful reference policy with it (the practical one appends ``-practical``).
REFERENCE_TRIGGERS: Mapping[str, str] = {
    "paper": "paper-etc",
    "paper-alt": "paper-etc-alt",
    "etc-39": "etc-39",
    "etc-43": "etc-43",
    "time": "time-triggered",
    "send-on-delta": "send-on-delta",
}
#: The command laws of the reference controller.
REFERENCE_VARIANTS: tuple[str, ...] = ("faithful", "practical")

_TRIGGER_TEXT: Mapping[str, str] = {
    "paper": "paper's dynamic ETC (29)-(32), first parameter set",
    "paper-alt": "paper's dynamic ETC, second trigger parameter set",
    "etc-39": "relative-threshold ETC of [39]",
    "etc-43": "static decaying ETC of [43]",
    "time": "transmits at every sample (time-triggered)",
    "send-on-delta": (
        "tuned mixed send-on-delta trigger |e| >= c S + r |vartheta| (not the paper's; "
        "flexmas_env.reference.gains.TUNED_SEND_ON_DELTA)"
    ),
}


def reference_policy_name(trigger: str, variant: str = "faithful") -> str:
    """The built-in policy name of the reference controller with ``trigger`` and ``variant``."""
    if trigger not in REFERENCE_TRIGGERS or variant not in REFERENCE_VARIANTS:
        raise ValueError(f"no reference policy for trigger {trigger!r}, variant {variant!r}")
    base = REFERENCE_TRIGGERS[trigger]
    return base if variant == "faithful" else f"{base}-practical"


#: Built-in policy name -> (trigger, variant): every combination of the reference controller.
REFERENCE_POLICIES: Mapping[str, tuple[str, str]] = {
    reference_policy_name(t, v): (t, v) for v in REFERENCE_VARIANTS for t in REFERENCE_TRIGGERS
}


def _reference_entry(trigger: str, variant: str) -> tuple[str, Callable[[Any], Any]]:
    law = "faithful (26)-(28)" if variant == "faithful" else "practical variant"
    return (f"reference controller, {law}, {_TRIGGER_TEXT[trigger]}", _controller(trigger, variant))


#: The co-tuned reference policy: its name (not a trigger x law combination of
#: :data:`REFERENCE_POLICIES`; its trigger is ``send-on-delta``, its law the practical one
#: with the knobs of :data:`flexmas_env.reference.interface.CODESIGN_OPTIONS`).
CODESIGN_POLICY = "send-on-delta-codesign"


def codesign_controller(env: Any) -> PaperETCController:
    """``send-on-delta-codesign``: the mixed send-on-delta rule with the co-tuned thresholds
    (:func:`~flexmas_env.reference.gains.codesign_send_on_delta_params`) on the command law
    with the co-tuned knobs (:data:`~flexmas_env.reference.interface.CODESIGN_OPTIONS`).

    Parameters
    ----------
    env : env, InterfaceSpec or mapping
        What :class:`PaperETCController` takes (the action scale sets the thresholds).
    """
    spec = as_interface_spec(env)
    params = codesign_send_on_delta_params(spec.n_agents)
    trig = SendOnDeltaETC(params, scale=np.array(spec.action_scale))
    return PaperETCController(spec, trigger=trig, variant="practical", options=CODESIGN_OPTIONS)


def _codesign_text() -> str:
    d = CODESIGN
    return (
        f"reference controller, co-tuned law (k x {d.k_scale[0]:g}/{d.k_scale[1]:g}, kappa x "
        f"{d.kappa_scale[0]:g}/{d.kappa_scale[1]:g}, phi_floor {d.phi_floor:g}), mixed "
        f"send-on-delta trigger with co-tuned thresholds c = {d.c}, r = {d.r} (not the "
        "paper's; flexmas_env.reference.gains.CODESIGN, benchmarks/tune_codesign.py)"
    )


#: name -> (description, factory(env) -> policy).
BUILTIN_POLICIES: Mapping[str, tuple[str, Callable[[Any], Any]]] = {
    "zero": ("no control (the paper's Case 1): zero command, never transmits", ZeroPolicy),
    **{name: _reference_entry(t, v) for name, (t, v) in REFERENCE_POLICIES.items()},
    CODESIGN_POLICY: (_codesign_text(), codesign_controller),
    "random": ("uniform random actions (seeded by the episode seed)", RandomPolicy),
}

#: The reference controllers' design rate: every sample of the physics (``frame_skip`` 1).
REFERENCE_FRAME_SKIP = 1


def policy_names_help() -> str:
    """One line listing the accepted ``--policy`` forms."""
    return ", ".join(BUILTIN_POLICIES) + ", sb3:PATH, rllib:DIR or module:callable"
