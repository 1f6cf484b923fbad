"""``VecNormalize`` statistics as a ``.npz`` of plain arrays (no pickle), and their use.

SB3's ``VecNormalize.save`` pickles the wrapper, and loading a pickle runs code.
:func:`save_stats` writes what the normalization needs instead, as NumPy arrays
in a ``.npz`` (read back with ``allow_pickle=False``):

==================  ===============================================================
``obs_mean``        ``(D,)`` float64, running mean of the observations
``obs_var``         ``(D,)`` float64, running variance
``obs_count``       ``()`` float64, the running count
``ret_mean``        ``()`` float64 / ``ret_var``, ``ret_count``: the discounted-return
                    statistics of the reward normalization
``clip_obs``        ``()`` float64 / ``clip_reward``, ``epsilon``, ``gamma``
``norm_obs``        ``()`` bool / ``norm_reward``
``format``          ``()`` str: :data:`FORMAT`
==================  ===============================================================

:class:`ObsNormalizer` applies them exactly as ``VecNormalize.normalize_obs``
(``clip((obs - mean) / sqrt(var + epsilon), -clip_obs, clip_obs)`` in float64,
then float32), so a policy evaluated outside the VecEnv sees the observations it
was trained on. :func:`restore` puts them back into a ``VecNormalize`` (resume).

:func:`load_stats` refuses, in one line naming the file and the entry, a file that
is missing, truncated or not such a ``.npz``, and statistics that no ``VecNormalize``
can hold (a negative or non-finite variance, non-finite means, wrong shapes or
types, counts, clips or ``epsilon`` not ``> 0``, ``gamma`` outside ``[0, 1]``).
"""

from __future__ import annotations

import math
import os
import zipfile
import zlib
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["FORMAT", "save_stats", "load_stats", "restore", "ObsNormalizer", "stats_path"]

FORMAT = "flexmas-vecnormalize-v1"
_KEYS = (
    "obs_mean",
    "obs_var",
    "obs_count",
    "ret_mean",
    "ret_var",
    "ret_count",
    "clip_obs",
    "clip_reward",
    "epsilon",
    "gamma",
    "norm_obs",
    "norm_reward",
    "format",
)


def stats_path(model_path: str | Path) -> Path:
    """The statistics file beside a model: ``model.zip`` -> ``vecnormalize.npz``,
    ``best_model.zip`` -> ``best_vecnormalize.npz``, ``X.zip`` -> ``X_vecnormalize.npz``
    (a stem ending in ``model`` drops that word)."""
    p = Path(model_path)
    stem = p.stem[: -len("model")] if p.stem.endswith("model") else p.stem + "_"
    return p.with_name(f"{stem}vecnormalize.npz")


def save_stats(vec_normalize: Any, path: str | Path) -> Path:
    """Write the statistics of a ``VecNormalize`` to ``path`` (atomically: a temporary
    file renamed into place)."""
    vn = vec_normalize
    path = Path(path)
    arrays = {
        "obs_mean": np.asarray(vn.obs_rms.mean, dtype=np.float64),
        "obs_var": np.asarray(vn.obs_rms.var, dtype=np.float64),
        "obs_count": np.float64(vn.obs_rms.count),
        "ret_mean": np.float64(vn.ret_rms.mean),
        "ret_var": np.float64(vn.ret_rms.var),
        "ret_count": np.float64(vn.ret_rms.count),
        "clip_obs": np.float64(vn.clip_obs),
        "clip_reward": np.float64(vn.clip_reward),
        "epsilon": np.float64(vn.epsilon),
        "gamma": np.float64(vn.gamma),
        "norm_obs": np.bool_(vn.norm_obs),
        "norm_reward": np.bool_(vn.norm_reward),
        "format": np.str_(FORMAT),
    }
    tmp = path.with_name(path.name + ".tmp.npz")
    with open(tmp, "wb") as fh:
        np.savez(fh, **arrays)
    os.replace(tmp, path)
    return path


#: The scalar statistics and what each must be (``()`` float64 entries).
_SCALARS = {
    "obs_count": ("a finite number > 0", lambda v: math.isfinite(v) and v > 0),
    "ret_mean": ("a finite number", math.isfinite),
    "ret_var": ("a finite number >= 0", lambda v: math.isfinite(v) and v >= 0),
    "ret_count": ("a finite number > 0", lambda v: math.isfinite(v) and v > 0),
    "clip_obs": ("a finite number > 0", lambda v: math.isfinite(v) and v > 0),
    "clip_reward": ("a finite number > 0", lambda v: math.isfinite(v) and v > 0),
    "epsilon": ("a finite number > 0", lambda v: math.isfinite(v) and v > 0),
    "gamma": ("a number in [0, 1]", lambda v: 0.0 <= v <= 1.0),
}


def _read(path: str | Path) -> dict[str, np.ndarray]:
    """The arrays of the ``.npz``; one-line ``ValueError`` for a missing, truncated or
    corrupt file, a pickled entry or a missing key."""
    try:
        data = np.load(path, allow_pickle=False)
        if not hasattr(data, "files"):  # a plain .npy, not an archive
            raise ValueError(f"{path}: not a normalization statistics file (not a .npz)")
        with data:
            missing = [k for k in _KEYS if k not in data.files]
            if missing:
                raise ValueError(f"{path}: not a normalization statistics file (lacks {missing})")
            return {k: data[k] for k in _KEYS}
    except ValueError as exc:
        if str(exc).startswith(f"{path}: "):
            raise
        text = " ".join(str(exc).split())
        raise ValueError(
            f"{path}: cannot read the normalization statistics (not a .npz of plain arrays): {text}"
        ) from None
    except (OSError, EOFError, zipfile.BadZipFile, zlib.error, KeyError) as exc:
        text = " ".join(str(exc).split()) or type(exc).__name__
        raise ValueError(
            f"{path}: cannot read the normalization statistics (truncated or not a .npz): {text}"
        ) from None


def load_stats(path: str | Path) -> dict[str, Any]:
    """The statistics written by :func:`save_stats` (``allow_pickle=False``), checked.

    Statistics that no ``VecNormalize`` can have are refused: ``obs_mean`` and
    ``obs_var`` must be non-empty float vectors of one length, finite, the variances
    ``>= 0``; the scalars finite (counts, clips and ``epsilon`` ``> 0``, ``ret_var >= 0``,
    ``gamma`` in ``[0, 1]``); ``norm_obs`` and ``norm_reward`` bools.

    Raises
    ------
    ValueError
        One line naming the file and the entry: not such a statistics file (missing,
        truncated, corrupt, another format) or statistics that cannot be valid.
    """
    out = _read(path)

    def bad(key: str, text: str) -> ValueError:
        return ValueError(f"{path}: {key} {text}")

    if out["format"].shape != () or out["format"].dtype.kind != "U":
        raise bad("format", f"must be the string {FORMAT!r}")
    if str(out["format"]) != FORMAT:
        raise ValueError(f"{path}: unknown statistics format {str(out['format'])!r}")
    stats: dict[str, Any] = {}
    for key in ("obs_mean", "obs_var"):
        arr = out[key]
        if arr.dtype.kind not in "fiu" or arr.ndim != 1 or arr.size == 0:
            raise bad(key, f"must be a non-empty vector of numbers, got {arr.dtype} {arr.shape}")
        arr = arr.astype(np.float64)
        if not np.isfinite(arr).all():
            i = int(np.flatnonzero(~np.isfinite(arr))[0])
            raise bad(key, f"must be finite, got {arr[i]} at index {i}")
        stats[key] = arr
    if stats["obs_mean"].shape != stats["obs_var"].shape:
        raise ValueError(
            f"{path}: obs_mean and obs_var must be vectors of one length, got "
            f"{stats['obs_mean'].shape[0]} and {stats['obs_var'].shape[0]}"
        )
    if (stats["obs_var"] < 0).any():
        i = int(np.flatnonzero(stats["obs_var"] < 0)[0])
        raise bad("obs_var", f"must be >= 0 (a variance), got {stats['obs_var'][i]} at index {i}")
    for key, (words, ok) in _SCALARS.items():
        arr = out[key]
        if arr.shape != () or arr.dtype.kind not in "fiu":
            raise bad(key, f"must be one number, got {arr.dtype} {arr.shape}")
        value = float(arr)
        if not ok(value):
            raise bad(key, f"must be {words}, got {value}")
        stats[key] = value
    for key in ("norm_obs", "norm_reward"):
        arr = out[key]
        if arr.shape != () or arr.dtype.kind != "b":
            raise bad(key, f"must be one bool, got {arr.dtype} {arr.shape}")
        stats[key] = bool(arr)
    return stats


def restore(vec_normalize: Any, stats: dict[str, Any]) -> None:
    """Put statistics into a ``VecNormalize`` (same observation length)."""
    vn = vec_normalize
    if np.shape(vn.obs_rms.mean) != stats["obs_mean"].shape:
        raise ValueError(
            f"normalization statistics for observations of length {stats['obs_mean'].shape[0]}, "
            f"the env's have {np.shape(vn.obs_rms.mean)[0]}"
        )
    vn.obs_rms.mean = stats["obs_mean"].copy()
    vn.obs_rms.var = stats["obs_var"].copy()
    vn.obs_rms.count = stats["obs_count"]
    vn.ret_rms.mean = np.float64(stats["ret_mean"])
    vn.ret_rms.var = np.float64(stats["ret_var"])
    vn.ret_rms.count = stats["ret_count"]
    vn.clip_obs = stats["clip_obs"]
    vn.clip_reward = stats["clip_reward"]
    vn.epsilon = stats["epsilon"]
    vn.gamma = stats["gamma"]
    vn.norm_obs = stats["norm_obs"]
    vn.norm_reward = stats["norm_reward"]


class ObsNormalizer:
    """``VecNormalize.normalize_obs`` with frozen statistics (identity if ``norm_obs`` is off).

    Parameters
    ----------
    stats : dict or None
        :func:`load_stats`' result; None: the identity.
    """

    def __init__(self, stats: dict[str, Any] | None) -> None:
        self.enabled = bool(stats is not None and stats["norm_obs"])
        if self.enabled:
            self.mean = np.asarray(stats["obs_mean"], dtype=np.float64)
            self.std = np.sqrt(np.asarray(stats["obs_var"], dtype=np.float64) + stats["epsilon"])
            self.clip = float(stats["clip_obs"])
        self.stats = stats

    @classmethod
    def from_vec_normalize(cls, vec_normalize: Any) -> ObsNormalizer:
        """A frozen copy of a ``VecNormalize``'s current statistics."""
        vn = vec_normalize
        return cls(
            {
                "obs_mean": np.array(vn.obs_rms.mean, dtype=np.float64),
                "obs_var": np.array(vn.obs_rms.var, dtype=np.float64),
                "epsilon": float(vn.epsilon),
                "clip_obs": float(vn.clip_obs),
                "norm_obs": bool(vn.norm_obs),
            }
        )

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """Normalized float32 observations of the shape of ``obs`` (``(..., D)``)."""
        if not self.enabled:
            return np.asarray(obs, dtype=np.float32)
        z = np.clip((obs - self.mean) / self.std, -self.clip, self.clip)
        return z.astype(np.float32)
