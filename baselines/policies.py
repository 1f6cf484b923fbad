"""The policy registry of ``flexmas-eval``: built-ins, ``sb3:``, ``rllib:``, ``module:callable``.

A policy is a callable ``observations (dict agent -> obs) -> actions (dict agent
-> action)``, optionally with ``reset(seed)`` (the protocol of
:func:`flexmas_env.analysis.rollout.rollout`). :func:`parse_policy` checks a ``--policy``
value without running anything (it raises :class:`PolicyError`, a one-line
message, for an unknown name, a missing or non-SB3 model file, an import
failure); :func:`check_policy` checks it against the env (an SB3 model's
spaces); :func:`make_policy` builds a fresh policy for one episode.

Built-in policies
-----------------
============================== ===========================================================
``zero``                       zero command, never transmits: the paper's Case 1 (no control)
``paper-etc``                  the reference controller (26)-(28), faithful, with the paper's
                               dynamic trigger (29)-(32), first parameter set
``paper-etc-alt``              the same with the paper's second trigger parameter set
``etc-39``                     the faithful controller with the comparison trigger of [39]
``etc-43``                     the faithful controller with the comparison trigger of [43]
``time-triggered``             the faithful controller transmitting at every sample
``send-on-delta``              the faithful controller with the tuned mixed send-on-delta
                               trigger ``|e| >= c S + r |vartheta|`` (not the paper's)
``<any of the six>-practical`` the practical variant of the controller with that trigger
                               (``paper-etc-practical``, ``paper-etc-alt-practical``,
                               ``etc-39-practical``, ``etc-43-practical``,
                               ``time-triggered-practical``, ``send-on-delta-practical``:
                               the tuned send-on-delta rule)
``send-on-delta-codesign``     the tuned rule's thresholds with the command law's knobs
                               co-tuned (:data:`flexmas_env.reference.gains.CODESIGN`): the
                               strongest hand-designed reference
``random``                     uniform random actions in the action space (seeded by the episode)
============================== ===========================================================

The reference policies are named by their trigger (:data:`REFERENCE_TRIGGERS`:
trigger name of :func:`flexmas_env.reference.triggers.make_trigger` -> policy
name) for the faithful command law, with ``-practical`` appended for the
practical one: every (trigger, variant) pair of the reference controller is a
policy (:data:`REFERENCE_POLICIES`, :func:`reference_policy_name`).

Batches and sampling
--------------------
Every built-in policy and :class:`SB3Policy` also acts on a batch of copies
(``reset_batch(B)``, ``act(obs (B, N, D)) -> (B, N, 4)``; the protocol of
:func:`flexmas_env.analysis.rollout.rollout_batch`); ``flexmas-eval`` runs them batched.
:func:`native_frame_skip` gives the sampling a policy was designed or trained
for: ``frame_skip`` 1 (the physics ``dt``, 1 kHz on the paper scenario) for the
reference controllers, an SB3 model's training ``frame_skip`` (its
``config.json``), and None (no sampling of its own) for ``zero``, ``random`` and
``module:callable`` policies.

``sb3:PATH``: a stable-baselines3 PPO or SAC model saved by ``model.save()``
(``PATH`` is the ``.zip`` or a folder holding ``model.zip``), trained with
parameter sharing: the model is called on every agent's own observation (one
batched ``predict``, deterministic). If a ``config.json`` with ``env_kwargs``
(written by :func:`training.train.train`) lies beside the model, the evaluation
builds its env with those kwargs (command-line options override them). torch
and SB3 are imported only for such a policy, with ``torch.set_num_threads(1)``.

**Security**: an SB3 ``.zip`` holds pickles, and loading it runs whatever code
they carry (inherent to stable-baselines3). :func:`parse_policy` only reads the
archive's JSON ``data`` entry (no pickle); the model is loaded by
:func:`check_policy` / :func:`make_policy`, from exactly the file named (an open
file object is handed to SB3, so it never falls back to ``PATH.zip``). Callers
should load it only once every other argument has been checked, and only
models you trust should be evaluated at all.

``rllib:DIR``: an RLlib PPO checkpoint of :func:`training.rllib_train.train_rllib`
(``flexmas-train --backend rllib``): ``DIR`` is the run folder (``config.json`` and
``checkpoint/``) or its ``checkpoint/``; the shared module acts for every agent on its
own observation (deterministic: the distribution's mode), batched. :func:`parse_policy`
checks the folder (the module's files, the run's ``config.json``, from which the
training env options are taken as for ``sb3``) without importing Ray; the module is
loaded by :func:`check_policy` (needs ``ray[rllib]``: the ``.[ray]`` extra).
**Security**: an RLlib checkpoint holds pickles (``class_and_ctor_args.pkl``), and
loading it runs whatever code they carry; evaluate only checkpoints you trust.

``module:callable``: ``callable(env)`` must return a policy (a class such as
``flexmas_env.reference.controller:PaperETCController`` works as it is). The
current folder is importable. A fresh policy is built for every episode.

Policy code (a module's import, a factory, an SB3 unpickler) that raises any
``BaseException`` but ``KeyboardInterrupt`` -- ``SystemExit`` included -- is
reported as a :class:`PolicyError` naming the policy, never as an exit.

Modules
-------
This module is the registry's face; the parts live in :mod:`baselines.policy_builtins`
(the built-ins), :mod:`baselines.policy_specs` (parsing: :class:`PolicySpec`,
:func:`parse_policy`), :mod:`baselines.policy_loaders` (SB3 models, and the
entry-point registry through which a ``flexmas-train`` run or an RLlib checkpoint is
loaded without ``baselines`` importing ``training``); here: what a spec implies
(:func:`native_frame_skip`, :func:`acts_on_batches`), :func:`check_policy`,
:func:`make_policy` and :class:`BatchOfOne`.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from baselines.policy_builtins import (
    BUILTIN_POLICIES,
    CODESIGN_POLICY,
    REFERENCE_FRAME_SKIP,
    REFERENCE_POLICIES,
)
from baselines.policy_loaders import (
    SB3Policy,
    _same_box,
    _space_text,
    load_rllib,
    load_sb3_model,
    load_trained_policy,
)
from baselines.policy_specs import (
    PolicyError,
    PolicySpec,
    _describe,
    _module_target,
)
from flexmas_env.analysis.rollout import _reset_batch

__all__ = [
    "BatchOfOne",
    "native_frame_skip",
    "acts_on_batches",
    "check_policy",
    "make_policy",
]


def native_frame_skip(spec: PolicySpec) -> int | None:
    """The ``frame_skip`` a policy was designed or trained for, or None if it has none.

    Reference controllers: :data:`REFERENCE_FRAME_SKIP` (1: every physics step, their
    design rate). SB3 models: ``frame_skip`` of the ``env_kwargs`` in the
    ``config.json`` beside the model (1, the env's default, when the config does not
    set it); None without a ``config.json`` (unknown). ``zero``, ``random`` and
    ``module:callable``: None (they run at the evaluation's ``--frame-skip``).
    """
    if spec.kind == "builtin":
        reference = spec.spec in REFERENCE_POLICIES or spec.spec == CODESIGN_POLICY
        return REFERENCE_FRAME_SKIP if reference else None
    if spec.kind in ("sb3", "rllib"):
        if spec.model_env_kwargs is None:
            return None
        fs = spec.model_env_kwargs.get("frame_skip", 1)
        return int(fs) if isinstance(fs, (int, float)) and not isinstance(fs, bool) else None
    return None


def acts_on_batches(spec: PolicySpec) -> bool:
    """Whether the policies of ``spec`` act on a batch (known before building one).

    Built-ins and SB3 models do; a ``module:callable`` does if it is a class with
    ``act`` and ``reset_batch`` methods (such as
    ``flexmas_env.reference.controller:PaperETCController``). Any other callable is
    run one copy at a time.
    """
    if spec.kind in ("builtin", "sb3", "rllib"):
        return True
    try:
        target = _module_target(spec.spec)
    except PolicyError:
        return False
    return (
        isinstance(target, type)
        and callable(getattr(target, "act", None))
        and callable(getattr(target, "reset_batch", None))
    )


def check_policy(spec: PolicySpec, env: Any) -> None:
    """Check a parsed policy against the env it will run on.

    ``sb3``: loads the model and compares its observation and action spaces
    with the env's (agent 1's; every agent has the same).

    Raises
    ------
    PolicyError
        The spaces differ, or the model cannot be loaded.
    """
    if spec.kind == "rllib":
        pol = load_rllib(spec)
        mine = getattr(pol.module, "observation_space", None)
        theirs = env.observation_space(env.possible_agents[0])
        if getattr(mine, "shape", None) is not None and mine.shape != theirs.shape:
            raise PolicyError(
                f"policy {spec.spec!r}: the module's observation space {_space_text(mine)} "
                f"does not match the env's {_space_text(theirs)}; evaluate it on the env it "
                "was trained on (the run's config.json env)"
            )
        return
    if spec.kind != "sb3":
        return
    if spec.mode is not None:
        loaded = load_trained_policy(spec)  # a PolicyError naming the policy
        try:
            loaded.check_env(env)
        except ValueError as exc:
            raise PolicyError(f"policy {spec.spec!r}: {exc}") from None
        return
    model = load_sb3_model(spec)
    agent = env.possible_agents[0]
    for what, mine, theirs in (
        ("observation", model.observation_space, env.observation_space(agent)),
        ("action", model.action_space, env.action_space(agent)),
    ):
        if not _same_box(mine, theirs):
            extra = ""
            if getattr(mine, "shape", None) == getattr(theirs, "shape", None):
                extra = " (same shape, different bounds)"
            raise PolicyError(
                f"policy {spec.spec!r}: the model's {what} space {_space_text(mine)} does not "
                f"match the env's {_space_text(theirs)}{extra}; evaluate it on the env it was "
                "trained on (config.json env_kwargs, or the matching --observation-mode, "
                "--n-segments)"
            )


def make_policy(spec: PolicySpec, env: Any) -> Any:
    """A fresh policy for one episode on ``env``.

    Raises
    ------
    PolicyError
        A ``module:callable`` factory that fails (any ``BaseException`` but
        ``KeyboardInterrupt``, ``SystemExit`` included; the original is the
        ``__cause__``) or returns something not callable.
    """
    if spec.kind == "builtin":
        return BUILTIN_POLICIES[spec.spec][1](env)
    if spec.kind == "rllib":  # feed-forward and stateless: one per process serves all
        return load_rllib(spec)
    if spec.kind == "sb3":
        if spec.mode is not None:  # a fresh policy (its own law and hold) on the shared model
            return load_trained_policy(spec).fresh()
        return SB3Policy(load_sb3_model(spec), env)
    target = _module_target(spec.spec)
    try:
        policy = target(env)
        ok = callable(policy)
        batch_only = not ok and _is_batch_policy(policy)
    except KeyboardInterrupt:
        raise
    except BaseException as exc:
        raise PolicyError(f"policy {spec.spec!r}: callable(env) failed: {_describe(exc)}") from exc
    if batch_only:  # the batch protocol alone: one episode at a time is a batch of one
        return BatchOfOne(policy, env)
    if not ok:
        raise PolicyError(
            f"policy {spec.spec!r}: callable(env) returned a {type(policy).__name__}, "
            "which is not a policy (observations -> actions, or the batch protocol: "
            "reset_batch(B) and act(obs (B, N, D)) -> (B, N, 4))"
        )
    return policy


def _is_batch_policy(policy: Any) -> bool:
    return callable(getattr(policy, "act", None)) and callable(getattr(policy, "reset_batch", None))


class BatchOfOne:
    """A policy of the batch protocol alone (``reset_batch``, ``act``) run on one episode.

    ``flexmas-eval`` runs such a policy batched (its ``act`` on ``(B, N, D)``); for a
    chunk of one seed (``--batch 1``, a single seed) this adapter makes it the per-episode
    callable: ``reset(seed)`` is ``reset_batch(1, seeds=[seed])`` (or ``reset_batch(1)``),
    a step is ``act(obs[None])[0]``, and a batched ``continuous_command`` /
    ``held_command`` ``(1, N, 2)`` reads as ``(N, 2)``.

    The wrapped policy is :attr:`policy`; its other attributes read through.
    """

    def __init__(self, policy: Any, env: Any) -> None:
        self.policy = policy
        self.agents = tuple(env.possible_agents)

    def reset(self, seed: int | None = None) -> None:
        _reset_batch(self.policy, [seed])

    def __call__(self, observations: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        obs = np.stack([np.asarray(observations[a]) for a in self.agents])[None]
        act = np.asarray(self.policy.act(obs))
        if act.shape[:2] != (1, len(self.agents)):
            raise ValueError(
                f"act(obs (1, {len(self.agents)}, D)) returned shape {act.shape}, expected "
                f"(1, {len(self.agents)}, 4)"
            )
        return dict(zip(self.agents, act[0], strict=True))

    def __getattr__(self, name: str) -> Any:
        if name in ("continuous_command", "held_command"):
            value = getattr(self.policy, name)
            arr = np.asarray(value)
            return arr[0] if arr.ndim == 3 else arr
        if name.startswith("__") or name == "policy":
            raise AttributeError(name)
        return getattr(self.policy, name)
