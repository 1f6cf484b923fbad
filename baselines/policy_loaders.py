"""Loading the models behind ``sb3:`` and ``rllib:`` policies, and the registry of loaders.

``flexmas-eval`` loads a plain SB3 model itself (:func:`load_sb3_model`,
:class:`SB3Policy`). The two kinds whose loading code belongs to ``training/`` -- a
``flexmas-train`` run (its mode's logic and normalization around the network) and an
RLlib checkpoint -- are found through the **policy-loader registry**: the entry-point
group :data:`LOADER_GROUP` of the installed distributions (``pyproject.toml``'s
``[project.entry-points."flexmas_env.policy_loaders"]``), looked up by name with
:func:`importlib.metadata.entry_points`. So ``baselines/`` never imports ``training/``
(``training/`` imports ``baselines/``'s shared pieces: dependencies go one way), and
another package can register a loader of its own.

==================== ================================================================
loader name          contract
==================== ================================================================
``flexmas-train``    ``load(path) -> policy`` with ``check_env(env)`` (``ValueError`` if
                     the env does not fit) and ``fresh()`` (a new policy on the same
                     model): :func:`training.policy.load_trained`
``rllib``            ``load(path) -> policy`` with ``module`` (its ``observation_space``)
                     and the batch protocol: :func:`training.rllib_train.load_rllib_policy`
==================== ================================================================

Every model is loaded once per process (:data:`_MODEL_CACHE`), with one torch thread.
Re-exported by :mod:`baselines.policies`.
"""

from __future__ import annotations

import os
import zipfile
from collections.abc import Callable, Mapping
from importlib.metadata import entry_points
from typing import Any

import numpy as np

from baselines.policy_specs import PolicyError, PolicySpec, _describe

__all__ = [
    "LOADER_GROUP",
    "SB3Policy",
    "policy_loader",
    "load_trained_policy",
    "load_sb3_model",
    "load_rllib",
]

#: The entry-point group of the policy loaders (``pyproject.toml``).
LOADER_GROUP = "flexmas_env.policy_loaders"
#: The loader of a ``flexmas-train`` run (``sb3:`` with a mode in its ``config.json``).
TRAINED_LOADER = "flexmas-train"
#: The loader of an RLlib checkpoint (``rllib:``).
RLLIB_LOADER = "rllib"


class LoaderMissing(LookupError):
    """No distribution registers the policy loader asked for."""


def policy_loader(name: str) -> Callable[..., Any]:
    """The policy loader registered as ``name`` in :data:`LOADER_GROUP` (imported now).

    Raises
    ------
    LoaderMissing
        No installed distribution registers ``name`` (the package is not installed, or
        its metadata predates the registry: reinstall it).
    ImportError
        The loader's module needs what is not installed (torch, Ray).
    """
    found = entry_points(group=LOADER_GROUP, name=name)
    for ep in found:
        return ep.load()
    raise LoaderMissing(
        f"no policy loader {name!r} is registered (entry-point group {LOADER_GROUP!r}; "
        "install the package: pip install -e .)"
    )


#: (model path, kind) -> the loaded model or policy: each is loaded once per process.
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

    The registry's :data:`TRAINED_LOADER` (:func:`training.policy.load_trained`): the
    model's weights without unpickling, its mode's logic (the paper's command law and
    the hold in ``trigger``, ``residual``, ``safe-trigger``) and its saved observation
    normalization.
    """
    key = (str(spec.model_path), "trained")
    if key in _MODEL_CACHE:
        return _MODEL_CACHE[key]
    _torch_one_thread(spec)
    try:
        load_trained = policy_loader(TRAINED_LOADER)
    except LoaderMissing as exc:
        raise PolicyError(f"policy {spec.spec!r}: {exc}") from None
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
        msg = _zip_damage(spec.model_path, exc) or msg
        raise PolicyError(
            f"policy {spec.spec!r}: cannot load the {str(spec.algo).upper()} model: {msg}"
        ) from None
    _MODEL_CACHE[key] = model
    return model


def _zip_damage(path: Any, exc: BaseException) -> str | None:
    """What is wrong with a model file whose zip archive SB3 could not read (SB3 says only
    "the file <reader> wasn't a zip-file"): its size and zipfile's reason; else None."""
    bad = next((e for e in (exc, exc.__cause__) if isinstance(e, zipfile.BadZipFile)), None)
    if bad is None:
        return None
    try:
        size = f"{os.path.getsize(path)} bytes"
    except OSError:
        size = "size unknown"
    return (
        f"its zip archive is damaged or truncated ({size}: {str(bad).splitlines()[0]}); "
        "copy the file again"
    )


def load_rllib(spec: PolicySpec) -> Any:
    """Load (once per process) the shared module of an ``rllib`` spec
    (the registry's :data:`RLLIB_LOADER`, :func:`training.rllib_train.load_rllib_policy`;
    it unpickles the checkpoint)."""
    key = (str(spec.model_path), "rllib")
    if key in _MODEL_CACHE:
        return _MODEL_CACHE[key]
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    try:
        load_rllib_policy = policy_loader(RLLIB_LOADER)
    except LoaderMissing as exc:
        raise PolicyError(f"policy {spec.spec!r}: {exc}") from None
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
