"""A ``--policy`` value parsed and checked without running anything: :func:`parse_policy`.

:class:`PolicySpec` is what the rest of ``flexmas-eval`` passes around; :class:`PolicyError`
the one-line error of a value that cannot be used. ``sb3:`` and ``rllib:`` values are checked
from their files (the SB3 archive's JSON ``data`` entry, the RLlib module's files and the
run's ``config.json``): no pickle is read and neither torch nor Ray is imported. Re-exported
by :mod:`baselines.policies` (its docstring describes the forms).
"""

from __future__ import annotations

import importlib
import json
import os
import re
import sys
import zipfile
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from baselines.policy_builtins import BUILTIN_POLICIES, policy_names_help

__all__ = [
    "PolicyError",
    "PolicySpec",
    "MAX_SB3_DATA_BYTES",
    "one_prefix",
    "parse_policy",
    "unique_labels",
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


def first_zip_entry(path: Path) -> bytes:
    """The name of the first local entry of a zip file (b"" if none can be read)."""
    with open(path, "rb") as fh:
        head = fh.read(30 + 64)
    if len(head) < 30 or head[:4] != b"PK\x03\x04":
        return b""
    n = int.from_bytes(head[26:28], "little")
    return head[30 : 30 + n]


def truncated_sb3_zip(path: Path, names: set[str] | None) -> bool:
    """Whether ``path`` is an SB3 archive cut short: it begins as one (its first entry is
    ``data``) but its directory is missing (``names`` None: :mod:`zipfile` found none) or
    lists no ``data`` (the directory found is the one of ``policy.pth``'s inner archive)."""
    try:
        return first_zip_entry(path) == b"data" and (names is None or "data" not in names)
    except OSError:
        return False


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
    size = path.stat().st_size
    truncated = (
        f"policy {spec!r}: {raw} is truncated ({size} bytes; the end of its zip archive is "
        "missing): a copy or a write cut short"
    )
    try:
        with zipfile.ZipFile(path) as zf:
            names = set(zf.namelist())
            if truncated_sb3_zip(path, names):
                raise PolicyError(truncated)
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
    ) as exc:
        cut = isinstance(exc, zipfile.BadZipFile) and truncated_sb3_zip(path, None)
        raise PolicyError(truncated if cut else not_sb3) from None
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


