"""The policy registry of ``flexmas-eval``: built-ins, ``sb3:``, ``rllib:``, ``module:callable``.

A policy is a callable ``observations (dict agent -> obs) -> actions (dict agent
-> action)``, optionally with ``reset(seed)`` (the protocol of
:func:`flexmas_env.rollout.rollout`). :func:`parse_policy` checks a ``--policy``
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
                               the strongest hand-tuned reference)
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
:func:`flexmas_env.rollout.rollout_batch`); ``flexmas-eval`` runs them batched.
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
"""

from __future__ import annotations

import importlib
import json
import os
import re
import sys
import zipfile
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from flexmas_env.reference.controller import PaperETCController
from flexmas_env.rollout import _reset_batch

__all__ = [
    "BUILTIN_POLICIES",
    "PolicyError",
    "PolicySpec",
    "ZeroPolicy",
    "RandomPolicy",
    "SB3Policy",
    "REFERENCE_POLICIES",
    "REFERENCE_TRIGGERS",
    "REFERENCE_VARIANTS",
    "REFERENCE_FRAME_SKIP",
    "reference_policy_name",
    "native_frame_skip",
    "acts_on_batches",
    "parse_policy",
    "check_policy",
    "make_policy",
    "policy_names_help",
]


_REPEATED_PREFIX = re.compile(r"^((?:policy )?'[^']*': |[^:\s][^:]*?: )\1+")


def one_prefix(text: str) -> str:
    """``text`` with a repeated leading prefix said once (``"policy 'X': policy 'X': m"``
    -> ``"policy 'X': m"``): messages are wrapped where they pass, and a wrapper may
    add what the inner message already says."""
    while True:
        new = _REPEATED_PREFIX.sub(r"\1", text)
        if new == text:
            return text
        text = new


class PolicyError(ValueError):
    """A ``--policy`` value that cannot be used; the message is one line naming it
    (a repeated prefix said once: :func:`one_prefix`)."""

    def __init__(self, message: object = "") -> None:
        super().__init__(one_prefix(str(message)))


#: Largest ``data`` entry of an SB3 zip that :func:`parse_policy` reads (a JSON document;
#: SB3 writes a few kB): a bound against zip bombs.
MAX_SB3_DATA_BYTES = 64 * 2**20


def _describe(exc: BaseException) -> str:
    """``Type: first line of the message`` (or just ``Type``)."""
    text = str(exc).strip()
    first = text.splitlines()[0] if text else ""
    return f"{type(exc).__name__}: {first}" if first else type(exc).__name__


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


#: name -> (description, factory(env) -> policy).
BUILTIN_POLICIES: Mapping[str, tuple[str, Callable[[Any], Any]]] = {
    "zero": ("no control (the paper's Case 1): zero command, never transmits", ZeroPolicy),
    **{name: _reference_entry(t, v) for name, (t, v) in REFERENCE_POLICIES.items()},
    "random": ("uniform random actions (seeded by the episode seed)", RandomPolicy),
}

#: The reference controllers' design rate: every sample of the physics (``frame_skip`` 1).
REFERENCE_FRAME_SKIP = 1


def policy_names_help() -> str:
    """One line listing the accepted ``--policy`` forms."""
    return ", ".join(BUILTIN_POLICIES) + ", sb3:PATH, rllib:DIR or module:callable"


@dataclass(frozen=True)
class PolicySpec:
    """A parsed ``--policy`` value.

    Attributes
    ----------
    spec : str
        The value as given.
    kind : {"builtin", "sb3", "rllib", "module"}
    label : str
        A file-name-safe name (figure prefix), unique within one run once
        :func:`unique_labels` has been applied.
    description : str
    model_path : Path or None
        ``sb3``: the model file.
    algo : {"ppo", "sac"} or None
        ``sb3``: the algorithm.
    model_env_kwargs : dict or None
        ``sb3``: ``env_kwargs`` from the ``config.json`` beside the model, if any.
    mode : str or None
        ``sb3``: the training mode of a ``flexmas-train`` run (its ``config.json`` has
        one): such a model is loaded with :func:`training.policy.load_trained`, with
        its mode's logic and its observation normalization, and unpickles nothing.
    """

    spec: str
    kind: str
    label: str
    description: str
    model_path: Path | None = None
    algo: str | None = None
    model_env_kwargs: dict[str, Any] | None = field(default=None, compare=False)
    mode: str | None = None

    def model_info(self) -> dict[str, Any] | None:
        """The ``model`` block of metrics.json (sb3 and rllib only)."""
        if self.kind == "rllib":
            return {
                "path": str(self.model_path),
                "algo": self.algo,
                "env_kwargs": self.model_env_kwargs,
                "mode": self.mode,
                "framework": "rllib",
            }
        if self.kind != "sb3":
            return None
        return {
            "path": str(self.model_path),
            "algo": self.algo,
            "env_kwargs": self.model_env_kwargs,
            "mode": self.mode,
        }


def _label(text: str) -> str:
    s = re.sub(r"[^A-Za-z0-9_.-]+", "-", text).strip("-.")
    return s or "policy"


def unique_labels(specs: list[PolicySpec]) -> list[PolicySpec]:
    """The specs with labels made unique (``-2``, ``-3``... appended to repeats)."""
    seen: dict[str, int] = {}
    out = []
    for sp in specs:
        base = sp.label
        n = seen.get(base, 0) + 1
        seen[base] = n
        out.append(sp if n == 1 else replace(sp, label=f"{base}-{n}"))
    return out


_PPO_KEYS = ("clip_range", "n_epochs", "gae_lambda")
_SAC_KEYS = ("target_entropy", "buffer_size", "tau")


def _sb3_spec(spec: str) -> PolicySpec:
    raw = spec[len("sb3:") :]
    if not raw:
        raise PolicyError(f"policy {spec!r}: give the model file, e.g. sb3:runs/ppo/model.zip")
    path = Path(raw).expanduser()
    if path.is_dir():
        if not (path / "model.zip").is_file():
            raise PolicyError(f"policy {spec!r}: folder {raw} holds no model.zip")
        path = path / "model.zip"
    if not path.exists():
        raise PolicyError(f"policy {spec!r}: model file not found: {raw}")
    not_sb3 = (
        f"policy {spec!r}: {raw} is not a stable-baselines3 model "
        "(expected the .zip written by model.save())"
    )
    try:
        with zipfile.ZipFile(path) as zf:
            names = set(zf.namelist())
            if "data" not in names or "policy.pth" not in names:
                raise PolicyError(not_sb3)
            if zf.getinfo("data").file_size > MAX_SB3_DATA_BYTES:
                raise PolicyError(not_sb3)
            data = json.loads(zf.read("data"))
    except (
        zipfile.BadZipFile,
        zipfile.LargeZipFile,
        OSError,
        UnicodeDecodeError,
        json.JSONDecodeError,
        RecursionError,
        NotImplementedError,  # an unsupported compression method
        EOFError,
        RuntimeError,  # an encrypted entry
    ):
        raise PolicyError(not_sb3) from None
    if not isinstance(data, dict) or "observation_space" not in data:
        raise PolicyError(not_sb3)

    algo = None
    env_kwargs = None
    mode = None
    config = path.parent / "config.json"
    if not config.is_file() and path.parent.name == "checkpoints":
        config = path.parent.parent / "config.json"  # a flexmas-train checkpoint
    if config.is_file():
        try:
            cfg = json.loads(config.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise PolicyError(f"policy {spec!r}: cannot read {config}: {exc}") from None
        if not isinstance(cfg, dict):
            raise PolicyError(f"policy {spec!r}: {config} must hold a JSON object")
        if cfg.get("env_kwargs") is not None:
            if not isinstance(cfg["env_kwargs"], dict):
                raise PolicyError(f"policy {spec!r}: env_kwargs in {config} must be an object")
            env_kwargs = dict(cfg["env_kwargs"])
        if isinstance(cfg.get("algo"), str):
            algo = cfg["algo"].lower()
        if isinstance(cfg.get("mode"), str):
            mode = cfg["mode"]
    if algo is None:
        if all(k in data for k in _PPO_KEYS):
            algo = "ppo"
        elif all(k in data for k in _SAC_KEYS):
            algo = "sac"
    if algo not in ("ppo", "sac"):
        raise PolicyError(
            f"policy {spec!r}: only PPO and SAC models are supported, {raw} is "
            f"{'an unknown algorithm' if algo is None else repr(algo)}"
        )
    stem = path.parent.name if path.name == "model.zip" and path.parent.name else path.stem
    return PolicySpec(
        spec=spec,
        kind="sb3",
        label=_label(f"sb3-{stem}"),
        description=f"stable-baselines3 {algo.upper()} model {raw} (parameter sharing)",
        model_path=path.resolve(),
        algo=algo,
        model_env_kwargs=env_kwargs,
        mode=mode,
    )


#: Where the shared module of an RLlib run lies (the order of
#: :func:`training.rllib_train._module_dir`), relative to the folder given.
_RLLIB_MODULE_DIRS = (
    "checkpoint/learner_group/learner/rl_module/shared",
    "learner_group/learner/rl_module/shared",
    "rl_module/shared",
    ".",
)


def _rllib_spec(spec: str) -> PolicySpec:
    raw = spec[len("rllib:") :]
    if not raw:
        raise PolicyError(
            f"policy {spec!r}: give the run folder, e.g. rllib:runs/ppo_rllib (or its checkpoint)"
        )
    path = Path(raw).expanduser()
    if not path.is_dir():
        what = "not found" if not path.exists() else "not a folder"
        raise PolicyError(f"policy {spec!r}: {raw}: {what} (give an RLlib run folder)")
    module = next(
        (path / d for d in _RLLIB_MODULE_DIRS if (path / d / "class_and_ctor_args.pkl").is_file()),
        None,
    )
    if module is None:
        raise PolicyError(
            f"policy {spec!r}: {raw} holds no RLlib module 'shared' (give the folder "
            "flexmas-train --backend rllib wrote, or its checkpoint)"
        )
    env_kwargs = None
    for folder in (path, path.parent):
        config = folder / "config.json"
        if not config.is_file():
            continue
        try:
            record = json.loads(config.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise PolicyError(f"policy {spec!r}: cannot read {config}: {exc}") from None
        env = record.get("config", {}).get("env") if isinstance(record, dict) else None
        if isinstance(record, dict) and record.get("format") == "flexmas-rllib":
            if not isinstance(env, dict):
                raise PolicyError(f"policy {spec!r}: {config} has no env config")
            env_kwargs = {k: v for k, v in env.items() if k not in ("variant", "num_copies")}
        break
    stem = path.name if path.name != "checkpoint" else path.parent.name
    return PolicySpec(
        spec=spec,
        kind="rllib",
        label=_label(f"rllib-{stem}"),
        description=f"RLlib PPO checkpoint {raw} (one shared module)",
        model_path=module.resolve(),
        algo="ppo",
        model_env_kwargs=env_kwargs,
    )


def _module_target(spec: str) -> Any:
    mod_name, _, attr = spec.partition(":")
    if not mod_name or not attr:
        raise PolicyError(f"policy {spec!r}: expected module:callable")
    cwd = os.getcwd()
    if cwd not in sys.path and "" not in sys.path:
        sys.path.append(cwd)
    try:
        module = importlib.import_module(mod_name)
    except KeyboardInterrupt:
        raise
    except BaseException as exc:  # any import-time failure of the user's module, SystemExit too
        raise PolicyError(
            f"policy {spec!r}: cannot import module {mod_name!r}: {_describe(exc)}"
        ) from None
    obj: Any = module
    for part in attr.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise PolicyError(f"policy {spec!r}: module {mod_name!r} has no {attr!r}") from None
        except KeyboardInterrupt:
            raise
        except BaseException as exc:  # a module __getattr__ or a property that fails
            raise PolicyError(f"policy {spec!r}: cannot get {attr!r}: {_describe(exc)}") from None
    if not callable(obj):
        raise PolicyError(f"policy {spec!r}: {attr!r} is not callable (expected callable(env))")
    return obj


def parse_policy(spec: str) -> PolicySpec:
    """Parse and check one ``--policy`` value (nothing is run).

    Raises
    ------
    PolicyError
        Unknown name, missing model file, a file that is not an SB3 model, an
        unsupported algorithm, a module or attribute that cannot be imported.
    """
    if not isinstance(spec, str) or not spec.strip():
        raise PolicyError(f"empty policy name; choose one of {policy_names_help()}")
    spec = spec.strip()
    if spec in BUILTIN_POLICIES:
        return PolicySpec(spec, "builtin", _label(spec), BUILTIN_POLICIES[spec][0])
    if spec.startswith("sb3:"):
        return _sb3_spec(spec)
    if spec.startswith("rllib:"):
        return _rllib_spec(spec)
    if ":" in spec and re.fullmatch(r"[A-Za-z_][\w.]*:[A-Za-z_][\w.]*", spec):
        target = _module_target(spec)
        doc = (getattr(target, "__doc__", None) or "").strip().splitlines()
        return PolicySpec(
            spec,
            "module",
            _label(spec.replace(":", "-")),
            f"user policy {spec}" + (f": {doc[0]}" if doc else ""),
        )
    raise PolicyError(f"unknown policy {spec!r}; choose one of {policy_names_help()}")


# --------------------------------------------------------------------------------------
# stable-baselines3
# --------------------------------------------------------------------------------------

_MODEL_CACHE: dict[tuple[str, str], Any] = {}


def _torch_one_thread(spec: PolicySpec) -> None:
    """Import torch and SB3 with one thread, or a PolicyError naming the policy."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    try:
        import stable_baselines3  # noqa: F401
        import torch
    except ImportError as exc:
        raise PolicyError(
            f"policy {spec.spec!r}: stable-baselines3 and torch are needed "
            f"(pip install -e '.[train]'): {exc}"
        ) from None
    torch.set_num_threads(1)


def load_trained_policy(spec: PolicySpec) -> Any:
    """Load (once per process) a ``flexmas-train`` run's policy (``spec.mode`` is set).

    :func:`training.policy.load_trained`: the model's weights without unpickling, its
    mode's logic (the paper's command law and the hold in ``trigger``, ``residual``,
    ``safe-trigger``) and its saved observation normalization.
    """
    key = (str(spec.model_path), "trained")
    if key in _MODEL_CACHE:
        return _MODEL_CACHE[key]
    _torch_one_thread(spec)
    from training.policy import load_trained

    try:
        pol = load_trained(spec.model_path)
    except KeyboardInterrupt:
        raise
    except BaseException as exc:
        raise PolicyError(f"policy {spec.spec!r}: cannot load the run: {_describe(exc)}") from exc
    _MODEL_CACHE[key] = pol
    return pol


def load_sb3_model(spec: PolicySpec) -> Any:
    """Load (once per process) the SB3 model of an ``sb3`` spec, on the CPU, one thread.

    This unpickles the file: it runs the code the file carries (see the module
    docstring). Only ``spec.model_path`` itself is read (as an open file, so SB3
    never tries another name).
    """
    key = (str(spec.model_path), str(spec.algo))
    if key in _MODEL_CACHE:
        return _MODEL_CACHE[key]
    _torch_one_thread(spec)
    from stable_baselines3 import PPO, SAC

    cls = {"ppo": PPO, "sac": SAC}[str(spec.algo)]
    try:
        with open(str(spec.model_path), "rb") as fh:
            model = cls.load(fh, device="cpu")
    except KeyboardInterrupt:
        raise
    except BaseException as exc:  # SB3 raises many kinds on a foreign or corrupt zip
        msg = str(exc).splitlines()[0] if str(exc).strip() else type(exc).__name__
        if not isinstance(exc, Exception):  # SystemExit & co. from the unpickled code
            msg = _describe(exc)
        raise PolicyError(
            f"policy {spec.spec!r}: cannot load the {str(spec.algo).upper()} model: {msg}"
        ) from None
    _MODEL_CACHE[key] = model
    return model


def load_rllib(spec: PolicySpec) -> Any:
    """Load (once per process) the shared module of an ``rllib`` spec
    (:func:`training.rllib_train.load_rllib_policy`; it unpickles the checkpoint)."""
    key = (str(spec.model_path), "rllib")
    if key in _MODEL_CACHE:
        return _MODEL_CACHE[key]
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    try:
        from training.rllib_train import load_rllib_policy
    except ImportError as exc:
        raise PolicyError(
            f"policy {spec.spec!r}: Ray's RLlib and torch are needed (pip install -e "
            f"'.[ray]'): {exc}"
        ) from None
    try:
        pol = load_rllib_policy(spec.model_path)
    except KeyboardInterrupt:
        raise
    except BaseException as exc:
        raise PolicyError(
            f"policy {spec.spec!r}: cannot load the RLlib checkpoint: {_describe(exc)}"
        ) from exc
    _MODEL_CACHE[key] = pol
    return pol


def _space_text(space: Any) -> str:
    shape = getattr(space, "shape", None)
    return f"{type(space).__name__}(shape={shape})"


def _same_box(a: Any, b: Any) -> bool:
    if type(a).__name__ != type(b).__name__ or getattr(a, "shape", None) != getattr(b, "shape", 0):
        return False
    try:
        return bool(
            np.allclose(np.asarray(a.low, float), np.asarray(b.low, float))
            and np.allclose(np.asarray(a.high, float), np.asarray(b.high, float))
        )
    except (AttributeError, ValueError, TypeError):
        return a == b


class SB3Policy:
    """A stable-baselines3 model acting for every agent on its own observation.

    Parameters
    ----------
    model : stable_baselines3 BaseAlgorithm
        PPO or SAC, trained with parameter sharing (one policy for all agents).
    env : FlexMASParallelEnv
        For the agent order.
    deterministic : bool
        ``model.predict(..., deterministic=...)``.
    """

    def __init__(self, model: Any, env: Any, deterministic: bool = True) -> None:
        self.model = model
        self.agents = tuple(env.possible_agents)
        self.deterministic = deterministic

    def reset(self, seed: int | None = None) -> None:
        """Nothing to reset: the models are feed-forward (``seed`` unused)."""

    def reset_batch(self, batch_size: int, seeds: Any = None) -> None:
        """Nothing to reset (feed-forward models)."""

    def __call__(self, observations: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        batch = np.stack([observations[a] for a in self.agents])
        act, _ = self.model.predict(batch, deterministic=self.deterministic)
        act = np.asarray(act, dtype=np.float32).reshape(len(self.agents), -1)
        return dict(zip(self.agents, act, strict=True))

    def act(self, observations: np.ndarray) -> np.ndarray:
        """Actions ``(B, N, 4)``: one ``predict`` on all ``B * N`` agent observations."""
        obs = np.asarray(observations)
        B, N = obs.shape[:2]
        act, _ = self.model.predict(obs.reshape(B * N, -1), deterministic=self.deterministic)
        return np.asarray(act, dtype=np.float32).reshape(B, N, -1)


def native_frame_skip(spec: PolicySpec) -> int | None:
    """The ``frame_skip`` a policy was designed or trained for, or None if it has none.

    Reference controllers: :data:`REFERENCE_FRAME_SKIP` (1: every physics step, their
    design rate). SB3 models: ``frame_skip`` of the ``env_kwargs`` in the
    ``config.json`` beside the model (1, the env's default, when the config does not
    set it); None without a ``config.json`` (unknown). ``zero``, ``random`` and
    ``module:callable``: None (they run at the evaluation's ``--frame-skip``).
    """
    if spec.kind == "builtin":
        return REFERENCE_FRAME_SKIP if spec.spec in REFERENCE_POLICIES else None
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
            from training.policy import TrainedPolicy

            loaded = load_trained_policy(spec)
            return TrainedPolicy(loaded.model, loaded.config, loaded.normalizer)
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
