"""flexmas-train's run folder (issue 24): a resume whose checkpoints are gone, the lock of
a run folder, a diverging run, a missing run folder, and the messages of a model that
does not load (another mode, truncated).

Tiny runs as in ``test_train_cli.py`` (one network copy = 6 SB3 slots, 30-step
episodes, a few hundred agent-steps), reusing its fixtures.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")

import torch  # noqa: E402

from tests.training import test_train_cli as cli  # noqa: E402
from tests.training.test_train_cli import (  # noqa: E402
    _HOLD_CHILD,
    ROLLOUT,
    ROOT,
    args_for,
    copy_run,
    one_line_error,
    tiny_config,
)
from training.policy import load_trained  # noqa: E402
from training.run_dir import LOCK_NAME  # noqa: E402
from training.train import main  # noqa: E402

torch.set_num_threads(1)
ppo_run = cli.ppo_run  # the fixtures: a finished tiny PPO run (trigger), and one stopped
stopped_run = cli.stopped_run  # at 198 agent-steps with checkpoints at 96, 192 and 198
HOST = socket.gethostname()
#: A child that takes the lock of the run folder argv[1], says LOCKED and holds it until
#: its standard input closes (or it is killed).
_LOCK_CHILD = """
import sys
from pathlib import Path
from training.run_dir import RunDir
Path(sys.argv[1]).mkdir(exist_ok=True)
rd = RunDir(sys.argv[1])
rd.lock()
print("LOCKED", flush=True)
sys.stdin.read()
rd.unlock()
"""


def snapshot(folder: Path) -> dict[str, tuple[bytes, int]]:
    """Every file under ``folder``: its bytes and mtime (what "nothing written" compares)."""
    return {
        p.relative_to(folder).as_posix(): (p.read_bytes(), p.stat().st_mtime_ns)
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def short_args(tmp_path: Path, out: Path, mode: str = "full", *more: str) -> list[str]:
    """A 96-agent-step PPO run: no evaluation, no TensorBoard."""
    argv = args_for(tiny_config(tmp_path), out, "ppo", mode, "--timesteps", "96", *more)
    argv += ["--eval-every", "0", "--set", "final_eval.seeds=[]"]
    return argv + ["--set", "output.tensorboard=false"]


def child_env() -> dict[str, str]:
    return dict(os.environ, OMP_NUM_THREADS="1", PYTHONPATH=str(ROOT))


def lock_holder(run: Path) -> subprocess.Popen:
    """A second process holding the lock of ``run`` (after it said LOCKED)."""
    proc = subprocess.Popen(
        [sys.executable, "-c", _LOCK_CHILD, str(run)],
        cwd=ROOT,
        env=child_env(),
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout is not None and proc.stdout.readline().strip() == "LOCKED"
    return proc


# ------------------------------------------------- 1. resume without checkpoints
@pytest.mark.parametrize("how", ["removed", "emptied"])
def test_resume_refuses_a_run_whose_checkpoints_are_gone(stopped_run, tmp_path, capsys, how):
    """Interrupted at 198 agent-steps, checkpoints/ gone: one line naming it, exit 2,
    nothing written (it used to start over from 0, overwriting progress.csv)."""
    run = copy_run(stopped_run, tmp_path)
    shutil.rmtree(run / "checkpoints")
    if how == "emptied":
        (run / "checkpoints").mkdir()
    before, entries = snapshot(run), sorted(p.name for p in run.iterdir())
    assert main(["--resume", "--out", str(run)]) == 2
    err = one_line_error(capsys)
    assert str(run / "checkpoints") in err and "198 agent-steps" in err, err
    assert snapshot(run) == before
    assert sorted(p.name for p in run.iterdir()) == entries


# ------------------------------------------------------------- 4. no run folder
def test_resume_of_a_missing_or_empty_folder_says_so(tmp_path, capsys):
    nope = tmp_path / "nope"
    assert main(["--resume", "--out", str(nope)]) == 2
    assert one_line_error(capsys) == f"flexmas-train: error: --resume: no run folder {nope}"
    assert not nope.exists()
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["--resume", "--out", str(empty)]) == 2
    err = one_line_error(capsys)
    assert err == f"flexmas-train: error: --resume: {empty} holds no run (no config.json)", err
    afile = tmp_path / "afile"
    afile.write_text("x")
    assert main(["--resume", "--out", str(afile)]) == 2
    assert "is a file, not a run folder" in one_line_error(capsys)
    assert list(empty.iterdir()) == []


# ------------------------------------------------------------------- 2. the lock
def test_a_folder_in_use_is_refused_naming_the_process(stopped_run, tmp_path, capsys):
    """Another process holds the lock: --resume and --force are refused in one line
    naming its pid and host, and nothing in the folder changes; once it is gone, the
    resume goes ahead (and leaves no lock behind)."""
    run = copy_run(stopped_run, tmp_path)
    assert (run / "flexmas_run.json").is_file()  # so --force would replace it
    holder = lock_holder(run)
    try:
        before = snapshot(run)
        assert main(["--resume", "--out", str(run)]) == 2
        err = one_line_error(capsys)
        assert "in use" in err and f"process {holder.pid} on {HOST}" in err, err
        assert main(short_args(tmp_path, run, "full", "--force")) == 2
        err = one_line_error(capsys)
        assert "in use" in err and f"process {holder.pid} on {HOST}" in err, err
        assert snapshot(run) == before
    finally:
        holder.communicate("", timeout=60)
    assert not (run / LOCK_NAME).exists()
    assert main(["--resume", "--out", str(run)]) == 0
    assert json.loads((run / "run_state.json").read_text())["status"] == "finished"
    assert not (run / LOCK_NAME).exists()


def test_two_runs_in_one_folder_at_once(stopped_run, tmp_path, capsys):
    """A flexmas-train --resume training in a child: a second --resume of the folder is
    refused (progress.csv untouched); the child, stopped by SIGINT, releases the lock."""
    run = copy_run(stopped_run, tmp_path)
    err_path = tmp_path / "child_stderr.txt"
    with open(err_path, "w") as err_file:
        child = subprocess.Popen(
            [sys.executable, "-c", _HOLD_CHILD, "train", str(3 * ROLLOUT), "--resume",
             "--out", str(run)],
            cwd=ROOT, env=child_env(), stdout=subprocess.PIPE, stderr=err_file, text=True,
        )  # fmt: skip
        try:
            lines = []
            assert child.stdout is not None
            for line in child.stdout:
                lines.append(line)
                if line.startswith("HOLD"):
                    break
            assert lines and lines[-1].strip() == "HOLD train", (lines, err_path.read_text())
            progress = (run / "progress.csv").read_bytes()
            assert main(["--resume", "--out", str(run)]) == 2
            err = one_line_error(capsys)
            assert f"process {child.pid} on {HOST}" in err, err
            assert (run / "progress.csv").read_bytes() == progress
        finally:
            child.send_signal(signal.SIGINT)
            child.communicate(timeout=120)
    assert child.returncode == 130, err_path.read_text()
    assert not (run / LOCK_NAME).exists()


def test_a_stale_lock_of_a_killed_process_is_taken_over_with_a_note(stopped_run, tmp_path, capsys):
    run = copy_run(stopped_run, tmp_path)
    holder = lock_holder(run)
    holder.kill()  # SIGKILL: no exit path of its own runs
    holder.wait(timeout=60)
    assert str(holder.pid) in (run / LOCK_NAME).read_text()  # left behind
    assert main(["--resume", "--out", str(run)]) == 0
    err = capsys.readouterr().err
    notes = [x for x in err.splitlines() if "lock" in x]
    assert len(notes) == 1 and notes[0].startswith("flexmas-train: note: "), err
    assert "stale" in notes[0] and f"process {holder.pid} on {HOST}" in notes[0], err
    assert not (run / LOCK_NAME).exists()
    # a stale lock alone does not make a folder "not empty"
    new = tmp_path / "new"
    holder = lock_holder(new)
    holder.kill()
    holder.wait(timeout=60)
    assert main(short_args(tmp_path, new)) == 0
    assert "stale" in capsys.readouterr().err
    assert not (new / LOCK_NAME).exists()


def test_the_lock_is_released_when_the_run_is_refused(stopped_run, tmp_path, capsys):
    run = copy_run(stopped_run, tmp_path)
    latest = run / "checkpoints" / "latest.json"
    good = latest.read_text()
    latest.write_text("[1, 2]\n")
    assert main(["--resume", "--out", str(run)]) == 2
    assert str(latest) in one_line_error(capsys)
    assert not (run / LOCK_NAME).exists()
    latest.write_text(good)
    assert main(["--resume", "--out", str(run)]) == 0


# ----------------------------------------------------------- 3. a diverging run
DIVERGE = ["--set", "algo_kwargs.learning_rate=1e6", "--set", "algo_kwargs.max_grad_norm=1e30"]


def finite_model(path: Path) -> bool:
    pol = load_trained(path)
    return all(bool(torch.isfinite(p).all()) for p in pol.model.policy.parameters())


@pytest.mark.parametrize("every, good", [(96, 96), (0, 0)])
def test_a_diverging_run_fails_in_one_line_and_keeps_the_last_good_checkpoint(
    tmp_path, capsys, every, good
):
    """learning_rate 1e6: the first update makes the weights NaN and torch's Normal refuses
    them. One line, exit 1, state failed with the reason, the last good checkpoint kept
    (the periodic one at 96, or with checkpoints off the state before the update at 0);
    then a resume with other settings finishes the run."""
    out = tmp_path / "run"
    argv = args_for(tiny_config(tmp_path), out, "ppo", "threshold", "--timesteps", "288")
    argv += ["--eval-every", "0", "--checkpoint-every", str(every), *DIVERGE]
    argv += ["--set", "output.tensorboard=false", "--set", "final_eval.seeds=[]"]
    assert main(argv) == 1
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and err.startswith("flexmas-train: error: diverged at step 96: "), err
    assert "tensor(" not in err and f"--resume --out {out}" in err, err
    state = json.loads((out / "run_state.json").read_text())
    assert state["status"] == "failed" and state["num_timesteps"] == good, state
    assert state["error"].startswith("diverged at step 96: "), state
    ckpt = json.loads((out / "checkpoints" / "latest.json").read_text())
    assert ckpt["num_timesteps"] == good
    assert finite_model(out / "checkpoints" / ckpt["model"])
    names = sorted(p.name for p in (out / "checkpoints").glob("step_*_model.zip"))
    assert names == [f"step_{good:012d}_model.zip"]
    assert not (out / "model.zip").exists() and not (out / LOCK_NAME).exists()
    # resuming with the same settings is allowed; with other ones it finishes
    resume = ["--resume", "--out", str(out), "--set", "algo_kwargs.learning_rate=3e-4"]
    assert main([*resume, "--set", "algo_kwargs.max_grad_norm=0.5"]) == 0
    state = json.loads((out / "run_state.json").read_text())
    assert state["status"] == "finished" and state["resumed_from"] == good
    assert state["num_timesteps"] >= 288 and "error" not in state
    assert state["changed_on_resume"] == [
        {"at": good, "algo_kwargs": {"learning_rate": 3e-4, "max_grad_norm": 0.5}}
    ]
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["algo_kwargs"]["learning_rate"] == 3e-4
    assert cfg["algo_kwargs"]["max_grad_norm"] == 0.5
    pol = load_trained(out, trust_pickles=True)
    assert pol.model.learning_rate == 3e-4 and pol.model.max_grad_norm == 0.5
    assert finite_model(out)


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_a_run_diverging_later_keeps_its_checkpoints(tmp_path, capsys, monkeypatch, algo):
    """The weights turn NaN after 192 agent-steps (checkpoints at 96 and 192): the run
    fails at the next step, the checkpoint at 192 is the last one, and no checkpoint of
    the diverged model is written."""
    import training.callbacks as cb

    step = cb.StopOnSignal._on_step

    def on_step(self):
        if self.model.num_timesteps > 2 * ROLLOUT and not getattr(self, "poisoned", False):
            self.poisoned = True
            with torch.no_grad():
                for p in self.model.policy.parameters():
                    p.fill_(float("nan"))
        return step(self)

    monkeypatch.setattr(cb.StopOnSignal, "_on_step", on_step)
    out = tmp_path / "run"
    argv = args_for(tiny_config(tmp_path), out, algo, "full", "--timesteps", "480")
    argv += ["--eval-every", "0", "--set", "output.tensorboard=false"]
    argv += ["--set", "final_eval.seeds=[]"]
    assert main(argv) == 1
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "diverged at step 198: " in err, err
    names = sorted(p.name for p in (out / "checkpoints").glob("step_*_model.zip"))
    assert names == [f"step_{n:012d}_model.zip" for n in (96, 192)]
    assert json.loads((out / "checkpoints" / "latest.json").read_text())["num_timesteps"] == 192
    state = json.loads((out / "run_state.json").read_text())
    assert state["status"] == "failed" and state["num_timesteps"] == 192
    monkeypatch.undo()
    assert main(["--resume", "--out", str(out)]) == 0
    state = json.loads((out / "run_state.json").read_text())
    assert state["status"] == "finished" and state["resumed_from"] == 192


@pytest.mark.parametrize(
    "more, match",
    [
        (["--set", "env_kwargs.horizon=0.02"], "--resume: only algo_kwargs"),
        (["--set", "algo_kwargs.n_steps=32"], "algo_kwargs.n_steps cannot be changed"),
        (["--set", "algo_kwargs.learning_rate=-1"], "algo_kwargs.learning_rate"),
        (["--seed", "3"], "drop --seed"),
    ],
)
def test_resume_changes_only_the_update_settings(stopped_run, tmp_path, capsys, more, match):
    run = copy_run(stopped_run, tmp_path)
    before = snapshot(run)
    assert main(["--resume", "--out", str(run), *more]) == 2
    assert match in one_line_error(capsys)
    assert snapshot(run) == before


# ---------------------------------------------------------- 5. loading messages
@pytest.fixture(scope="module")
def full_run(tmp_path_factory):
    """A finished 96-agent-step PPO run in mode full."""
    tmp = tmp_path_factory.mktemp("full_run")
    out = tmp / "run"
    assert main(short_args(tmp, out)) == 0
    return out


def test_a_model_of_another_mode_says_so_with_the_shapes(ppo_run, full_run, tmp_path, capsys):
    """A trigger run's model.zip in a run folder of mode full: the shapes that differ and
    "another mode", in one line; flexmas-eval says the same."""
    from baselines.evaluate import main as eval_main

    run = tmp_path / "run"
    shutil.copytree(full_run, run)
    shutil.copy(ppo_run / "model.zip", run / "model.zip")
    d_trigger = load_trained(ppo_run).mode_obs_dim
    d_full = load_trained(full_run).mode_obs_dim
    assert d_trigger != d_full
    with pytest.raises(ValueError) as exc:
        load_trained(run)
    msg = str(exc.value)
    assert "\n" not in msg and "Error(s) in loading" not in msg, msg
    assert "another mode" in msg and "mode 'full'" in msg, msg
    assert f"observations of shape ({d_trigger},)" in msg and f"({d_full},)" in msg, msg
    assert "actions of shape (2,)" in msg and "(4,)" in msg, msg
    code = eval_main(["--policy", f"sb3:{run}", "--seeds", "0", "--horizon", "0.01",
                      "--no-figures", "--quiet", "--out", str(tmp_path / "eval")])  # fmt: skip
    err = capsys.readouterr().err.strip()
    assert code == 2 and "\n" not in err and "another mode" in err, err


def test_a_model_of_another_network_names_the_first_weight_that_differs(tmp_path):
    """Saved with policy_kwargs (pickled, so the config's replace them) of 16 units, the
    config says 8: the first weight whose shape differs, not SB3's cut-off message."""
    out = tmp_path / "run"
    argv = short_args(tmp_path, out, "full", "--set", "policy_kwargs.net_arch=[16]")
    assert main([*argv, "--set", "policy_kwargs.activation_fn='tanh'"]) == 0
    cfg = json.loads((out / "config.json").read_text())
    cfg["policy_kwargs"]["net_arch"] = [8]
    (out / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(ValueError) as exc:
        load_trained(out)
    msg = str(exc.value)
    assert "\n" not in msg and "Error(s) in loading" not in msg, msg
    assert "mlp_extractor.policy_net.0.weight is [16, " in msg and "[8, " in msg, msg


@pytest.mark.parametrize("trust", [False, True])
def test_a_truncated_model_is_called_truncated(ppo_run, tmp_path, trust):
    run = copy_run(ppo_run, tmp_path)
    model = run / "model.zip"
    size = model.stat().st_size
    model.write_bytes(model.read_bytes()[: size // 2])
    with pytest.raises(ValueError) as exc:
        load_trained(run, trust_pickles=trust)
    msg = str(exc.value)
    assert "\n" not in msg and str(model) in msg, msg
    assert "truncated" in msg and f"{size // 2} bytes" in msg, msg
    assert "not a stable-baselines3 model" not in msg, msg
    model.write_bytes(b"")
    with pytest.raises(ValueError, match="empty"):
        load_trained(run, trust_pickles=trust)
    model.write_text("not a zip at all\n")
    with pytest.raises(ValueError, match="not a zip archive"):
        load_trained(run, trust_pickles=trust)


def damage_policy_pth(model: Path) -> None:
    """Flip one byte inside ``policy.pth`` of an SB3 zip (its directory stays intact)."""
    import zipfile

    with zipfile.ZipFile(model) as zf:
        info = zf.getinfo("policy.pth")
    data = bytearray(model.read_bytes())
    data[info.header_offset + 30 + len(info.filename) + info.compress_size // 2] ^= 0xFF
    model.write_bytes(bytes(data))


@pytest.mark.parametrize("trust", [False, True])
def test_a_damaged_model_is_called_damaged(ppo_run, tmp_path, trust):
    run = copy_run(ppo_run, tmp_path)
    damage_policy_pth(run / "model.zip")
    with pytest.raises(ValueError) as exc:
        load_trained(run, trust_pickles=trust)
    msg = str(exc.value)
    assert "\n" not in msg and "damaged zip archive" in msg and "Bad CRC-32" in msg, msg
    assert "wasn't a zip-file" not in msg, msg


def test_flexmas_eval_calls_a_damaged_plain_model_damaged(ppo_run, tmp_path, capsys):
    """A plain SB3 model (no config.json beside it) whose policy.pth is damaged: SB3's
    "the file <_io.BufferedReader ...> wasn't a zip-file" becomes the size and the reason."""
    from baselines.evaluate import main as eval_main

    model = tmp_path / "plain" / "model.zip"
    model.parent.mkdir()
    shutil.copy(ppo_run / "model.zip", model)
    damage_policy_pth(model)
    code = eval_main(["--policy", f"sb3:{model}", "--seeds", "0", "--horizon", "0.01",
                      "--no-figures", "--quiet", "--out", str(tmp_path / "eval")])  # fmt: skip
    err = capsys.readouterr().err.strip()
    assert code == 2 and "\n" not in err, err
    assert f"damaged or truncated ({model.stat().st_size} bytes: Bad CRC-32" in err, err
    assert "BufferedReader" not in err, err


def test_flexmas_eval_calls_a_truncated_plain_model_truncated(ppo_run, tmp_path, capsys):
    """A plain SB3 model cut in half: ``flexmas-eval`` says truncated, with the size, where
    it used to say "not a stable-baselines3 model" (its spec is read before any loader)."""
    from baselines.evaluate import main as eval_main

    model = tmp_path / "plain" / "model.zip"
    model.parent.mkdir()
    data = (ppo_run / "model.zip").read_bytes()
    model.write_bytes(data[: len(data) // 2])
    code = eval_main(["--policy", f"sb3:{model}", "--seeds", "0", "--horizon", "0.01",
                      "--no-figures", "--quiet", "--out", str(tmp_path / "eval")])  # fmt: skip
    err = capsys.readouterr().err.strip()
    assert code == 2 and "\n" not in err, err
    assert f"is truncated ({len(data) // 2} bytes" in err, err
    assert "not a stable-baselines3 model" not in err, err
