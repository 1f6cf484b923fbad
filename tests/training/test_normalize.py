"""training.normalize: the VecNormalize statistics file, refused when it cannot be valid."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MPLBACKEND", "Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from training.normalize import FORMAT, load_stats  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
RUN = ROOT / "results" / "learning" / "ppo_threshold_s100000"  # a committed run (D = 30)


def _arrays() -> dict[str, np.ndarray]:
    with np.load(RUN / "vecnormalize.npz", allow_pickle=False) as data:
        return {k: data[k] for k in data.files}


def _write(path: Path, **change) -> Path:
    arrays = _arrays()
    for k, v in change.items():
        if v is None:
            arrays.pop(k)
        else:
            arrays[k] = np.asarray(v)
    with open(path, "wb") as fh:
        np.savez(fh, **arrays)
    return path


D = _arrays()["obs_mean"].shape[0]
VAR = _arrays()["obs_var"]

BAD = [
    (
        {"obs_var": np.r_[-0.5, VAR[1:]]},
        r"obs_var must be >= 0 \(a variance\), got -0.5 at index 0",
    ),
    ({"obs_var": np.r_[VAR[:3], np.inf, VAR[4:]]}, r"obs_var must be finite, got inf at index 3"),
    ({"obs_mean": np.full(D, np.nan)}, r"obs_mean must be finite, got nan at index 0"),
    ({"obs_mean": np.zeros((D, 1))}, r"obs_mean must be a non-empty vector of numbers"),
    ({"obs_mean": np.zeros(0), "obs_var": np.zeros(0)}, r"obs_mean must be a non-empty vector"),
    ({"obs_var": np.ones(D + 1)}, r"obs_mean and obs_var must be vectors of one length"),
    ({"obs_mean": np.array(["a"] * D)}, r"obs_mean must be a non-empty vector of numbers"),
    ({"obs_count": np.float64(np.nan)}, r"obs_count must be a finite number > 0, got nan"),
    ({"ret_var": np.float64(-1.0)}, r"ret_var must be a finite number >= 0, got -1.0"),
    ({"epsilon": np.float64(0.0)}, r"epsilon must be a finite number > 0, got 0.0"),
    ({"clip_obs": np.float64(-10.0)}, r"clip_obs must be a finite number > 0, got -10.0"),
    ({"gamma": np.float64(2.0)}, r"gamma must be a number in \[0, 1\], got 2.0"),
    ({"gamma": np.ones(2)}, r"gamma must be one number, got float64 \(2,\)"),
    ({"norm_obs": np.float64(1.0)}, r"norm_obs must be one bool, got float64"),
    ({"format": np.str_("other")}, r"unknown statistics format 'other'"),
    ({"ret_count": None}, r"not a normalization statistics file \(lacks \['ret_count'\]\)"),
]


@pytest.mark.parametrize(("change", "match"), BAD)
def test_statistics_that_cannot_be_valid_are_refused_in_one_line(tmp_path, change, match):
    path = _write(tmp_path / "vecnormalize.npz", **change)
    with pytest.raises(ValueError, match=f"^{path}: " + match) as info:
        load_stats(path)
    assert "\n" not in str(info.value)


def test_the_committed_statistics_load():
    stats = load_stats(RUN / "vecnormalize.npz")
    assert stats["obs_mean"].shape == (D,) and (stats["obs_var"] >= 0).all()
    assert stats["norm_obs"] is True and 0 < stats["epsilon"] < 1e-3
    assert str(_arrays()["format"]) == FORMAT


KEEP = {"10 bytes": lambda n: 10, "half": lambda n: n // 2, "all but 30": lambda n: n - 30}
KEEP["all but 1"] = lambda n: n - 1


@pytest.mark.parametrize("keep", list(KEEP))
def test_a_truncated_or_foreign_file_is_one_line(tmp_path, keep):
    raw = (RUN / "vecnormalize.npz").read_bytes()
    n = KEEP[keep](len(raw))
    path = tmp_path / "vecnormalize.npz"
    path.write_bytes(raw[:n])
    with pytest.raises(ValueError, match=f"^{path}: cannot read the normalization statistics"):
        load_stats(path)
    path.write_text("not an archive\n")
    with pytest.raises(ValueError, match=f"^{path}: cannot read the normalization statistics"):
        load_stats(path)
    np.save(tmp_path / "plain.npy", np.zeros(3))
    with pytest.raises(ValueError, match=r"not a normalization statistics file \(not a .npz\)"):
        load_stats(tmp_path / "plain.npy")


# ------------------------------------------------------------- load_trained, flexmas-eval
@pytest.fixture
def run_copy(tmp_path):
    pytest.importorskip("stable_baselines3")
    out = tmp_path / "run"
    out.mkdir()
    for name in ("config.json", "model.zip", "vecnormalize.npz"):
        shutil.copy(RUN / name, out / name)
    return out


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"obs_var": np.r_[-0.5, VAR[1:]]}, r"obs_var must be >= 0"),
        ({"obs_mean": np.zeros(D - 2), "obs_var": np.ones(D - 2)}, r"statistics for observ"),
        ("truncate", r"cannot read the normalization statistics \(truncated or not a .npz\)"),
    ],
)
def test_load_trained_refuses_bad_statistics_in_one_line(run_copy, change, match):
    from training.policy import load_trained

    path = run_copy / "vecnormalize.npz"
    if change == "truncate":
        raw = path.read_bytes()
        path.write_bytes(raw[: len(raw) // 2])
    else:
        _write(path, **change)
    with pytest.raises(ValueError, match=f"^{path}: {match}") as info:
        load_trained(run_copy)
    assert "\n" not in str(info.value)


def test_flexmas_eval_refuses_bad_statistics_before_any_work(run_copy, tmp_path, capsys):
    from baselines.evaluate import main

    _write(run_copy / "vecnormalize.npz", obs_var=np.r_[-0.5, VAR[1:]])
    out = tmp_path / "eval"
    code = main(["--policy", f"sb3:{run_copy}", "--horizon", "0.05", "--quiet", "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "\n" not in err, err
    assert "obs_var must be >= 0" in err and "vecnormalize.npz" in err
    assert not out.exists()
