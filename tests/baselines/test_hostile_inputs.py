"""``flexmas-eval`` against hostile use: signals, closed pipes, bad arguments, policy code.

One test (or one parametrized test) per item of the hardening issue: SIGTERM and
SIGHUP clean up like SIGINT; a symbolic-link ``--out`` is refused; a closed stdout
exits 141 without a traceback; bad seeds, initial states and output locations are
refused with one line before any episode; ``SystemExit`` from policy code is a
failed policy; the episodes per run are bounded; an SB3 model (a pickle) is loaded
only once every other argument has passed.
"""

from __future__ import annotations

import base64
import json
import os
import pickle
import re
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MPLBACKEND", "Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from baselines import (  # noqa: E402
    runner,
    tasks,
)
from baselines.cli import AtomicOutputDir  # noqa: E402
from baselines.evaluate import main  # noqa: E402
from baselines.settings import MAX_EPISODES  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
TINY = ["--horizon", "0.05", "--quiet", "--no-figures"]
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "MPLBACKEND": "Agg"}


# ------------------------------------------------------------------- helpers
def exiting_factory(env):
    """A module:callable factory that exits (the probe of item 5)."""
    raise SystemExit(0)


class ExitingPolicy:
    """A policy that raises SystemExit(0) in the middle of an episode."""

    def __init__(self, env):
        self.agents, self.n = env.possible_agents, 0

    def __call__(self, obs):
        self.n += 1
        if self.n > 5:
            raise SystemExit(0)
        return {a: np.array([0, 0, -1, -1], np.float32) for a in self.agents}


def run(capsys, *args):
    code = main(list(args))
    out, err = capsys.readouterr()
    return code, out, err


def one_error_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("flexmas-eval: error: "), err
    return lines[0]


def siblings(folder: Path) -> list[str]:
    if not folder.parent.exists():
        return []
    return sorted(p.name for p in folder.parent.iterdir() if p.name.startswith(f".{folder.name}"))


def snapshot(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def _default_signals() -> None:
    """In the child: the default SIGINT/SIGTERM/SIGHUP dispositions, whatever pytest
    inherited (under ``nohup`` SIGHUP is ignored, and an ignored signal stays ignored)."""
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, signal.SIG_DFL)


def cli(*args: str, **kw) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "baselines.evaluate", *args], cwd=ROOT, env=ENV,
        preexec_fn=_default_signals, **kw,
    )  # fmt: skip


def wait_for(predicate, proc: subprocess.Popen, timeout: float = 60.0) -> None:
    """Poll until ``predicate()``; fail if the process ended first."""
    t_end = time.monotonic() + timeout
    while not predicate():
        if proc.poll() is not None:
            pytest.fail(f"the run ended (status {proc.returncode}) before it could be signalled")
        if time.monotonic() > t_end:
            proc.kill()
            pytest.fail("timed out waiting for the run to start writing")
        time.sleep(0.01)


def tmp_dirs(parent: Path, name: str) -> list[Path]:
    return list(parent.glob(f".{name}.tmp-*")) if parent.is_dir() else []


@pytest.fixture
def no_episodes(monkeypatch):
    """Fail the test if an episode starts."""

    def refuse(*a, **k):
        raise AssertionError("an episode ran although an argument was bad")

    monkeypatch.setattr(runner, "run_tasks", refuse)
    monkeypatch.setattr(tasks, "run_task", refuse)


# ------------------------------------------------- item 1: SIGTERM and SIGHUP
def test_a_signal_raised_inside_a_finalizer_is_not_lost():
    """Python ignores an exception raised in ``__del__``: a signal whose handler runs inside
    a finalizer (llvmlite's, while numba compiles) must still interrupt the run (it was
    lost once in a fresh clone's CI run: the SIGHUP test's run went on to exit 0)."""
    from baselines.cli import Interrupted, handle_signals

    class Finalized:
        def __del__(self):
            signal.raise_signal(signal.SIGTERM)  # the handler runs inside this finalizer
            sum(range(1000))

    before = sys.unraisablehook
    with pytest.raises(Interrupted) as info:
        with handle_signals():
            obj = Finalized()
            del obj
            t_end = time.monotonic() + 5.0
            while time.monotonic() < t_end:  # the re-sent signal interrupts here
                pass
    assert info.value.signum == signal.SIGTERM
    assert sys.unraisablehook is before  # restored after the block


def test_a_signal_while_the_kernels_load_waits_until_they_are_in(monkeypatch):
    """numba's loading of a cached kernel is not safe against an exception raised inside
    it (it crashed the process with SIGSEGV): the kernels load with the signals held back,
    and the signal is raised once they are in."""
    from baselines import evaluate
    from baselines.cli import Interrupted, handle_signals

    done = []

    def loading():
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(0.05)  # the handler has run by now: held back, not raised here
        done.append(True)

    monkeypatch.setattr(evaluate, "warm", loading)
    monkeypatch.setattr(evaluate, "_KERNELS_LOADED", False)
    with handle_signals(), pytest.raises(Interrupted) as info:
        evaluate.load_kernels()
    assert done == [True] and info.value.signum == signal.SIGTERM
    assert evaluate._KERNELS_LOADED is False  # interrupted: loaded again next time


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP], ids=["SIGTERM", "SIGHUP"])
def test_sigterm_and_sighup_clean_up_like_sigint(tmp_path, sig):
    out = tmp_path / "new" / "deeper" / "out"
    proc = cli(
        "--policy", "zero", "--horizon", "60", "--quiet", "--out", str(out),
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    wait_for(lambda: tmp_dirs(out.parent, out.name), proc)  # the episode is running
    proc.send_signal(sig)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 128 + sig, stderr
    assert f"interrupted by {signal.Signals(sig).name}" in stderr and "Traceback" not in stderr
    assert stdout == ""
    assert not (tmp_path / "new").exists()  # no tmp folder, no parent folders left


def test_sigterm_while_writing_figures_leaves_out_unchanged(tmp_path, capsys):
    out = tmp_path / "res"
    code, _, err = run(capsys, "--policy", "zero", *TINY, "--out", str(out))
    assert code == 0, err
    before = snapshot(out)
    policies = [x for p in ("zero", "random", "paper-etc", "time-triggered") for x in ("-p", p)]
    proc = cli(
        *policies, "--horizon", "0.05", "--quiet", "--out", str(out),
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    wait_for(lambda: any(d.glob("*.png") for d in tmp_dirs(tmp_path, "res")), proc)
    proc.send_signal(signal.SIGTERM)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 143, stderr
    assert snapshot(out) == before and siblings(out) == []


def test_sigterm_stops_the_worker_processes_too(tmp_path):
    out = tmp_path / "new" / "out"
    proc = cli(
        "-p", "zero", "-p", "random", "--jobs", "2", "--horizon", "300", "--quiet",
        "--out", str(out), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    wait_for(lambda: tmp_dirs(out.parent, out.name), proc)
    time.sleep(1.0)  # let the pool start its episodes (each takes about 40 s)
    t0 = time.monotonic()
    proc.send_signal(signal.SIGTERM)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 143, stderr
    assert time.monotonic() - t0 < 20  # not after the workers' episodes
    assert not (tmp_path / "new").exists()


# --------------------------------------------------- item 2: a symbolic-link --out
def test_out_that_is_a_symlink_is_refused(tmp_path, capsys, no_episodes):
    target = tmp_path / "real"
    target.mkdir()
    (target / "precious.txt").write_text("keep me")
    link = tmp_path / "link"
    link.symlink_to(target, target_is_directory=True)
    dangling = tmp_path / "dangling"
    dangling.symlink_to(tmp_path / "nowhere")
    for path in (link, dangling):
        code, stdout, err = run(capsys, "--policy", "zero", *TINY, "--out", str(path))
        assert code == 2 and stdout == ""
        line = one_error_line(err)
        assert f"--out {path}" in line and "symbolic link" in line
        assert path.is_symlink() and siblings(path) == []
    assert os.readlink(link) == str(target) and os.readlink(dangling) == str(tmp_path / "nowhere")
    assert sorted(p.name for p in target.iterdir()) == ["precious.txt"]
    assert not (tmp_path / "nowhere").exists()
    with pytest.raises(ValueError, match="symbolic link"), AtomicOutputDir(link):
        pass
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dangling", "link", "real"]


# ------------------------------------------------------ item 3: a closed stdout
@pytest.mark.parametrize(
    "args",
    [
        ["--policy", "zero", *TINY, "--format", "json"],
        ["--list-policies"],
        ["--help"],
    ],
    ids=["run", "list-policies", "help"],
)
def test_a_closed_stdout_exits_141_without_a_traceback(tmp_path, args):
    out = tmp_path / "out"
    extra = ["--out", str(out)] if "--policy" in args else []
    proc = cli(*args, *extra, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    proc.stdout.close()  # the reader is gone before anything is written (| head -c 0)
    stderr = proc.stderr.read()
    assert proc.wait(timeout=60) == 141, stderr
    assert stderr == ""  # no BrokenPipeError traceback, no 'Exception ignored'
    if extra:  # the results were written before stdout: they are complete
        assert json.loads((out / "manifest.json").read_text())["files"]


@pytest.mark.parametrize("n", ["0", "10"])
def test_piped_into_head_the_run_exits_quietly(n):
    args = ["-p", "zero", "-p", "random", "--seeds", "0-9", *TINY, "--format", "json"]
    cmd = [sys.executable, "-m", "baselines.evaluate", *args]
    proc = subprocess.run(
        ["bash", "-c", f'"$@" | head -c {n}; echo " ${{PIPESTATUS[0]}}" >&2', "bash", *cmd],
        cwd=ROOT,
        env=ENV,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.stdout == '{\n  "schem'[: int(n)]
    if n == "0":  # head is gone before anything is written: the write meets a closed pipe
        assert proc.stderr.strip() == "141", proc.stderr  # and nothing else: no traceback
    else:  # a write cut short by the reader leaving is not reported by Python: 0, or 141
        assert proc.stderr.strip() in ("0", "141"), proc.stderr


# ------------------------------------------ item 4: bad arguments, before any episode
@pytest.mark.parametrize(
    ("args", "names", "allowed"),
    [
        (["--policy", "zero", "--seed", "-1"], "--seed", "integer >= 0"),
        (["--policy", "zero", "--seeds", "-1"], "--seeds", "integers >= 0"),
        (["--policy", "zero", "--seeds", "3,-2"], "--seeds", "integers >= 0"),
        (["table1", "--seed", "-5"], "--seed", "integer >= 0"),
        (["--policy", "zero", "--seeds", "+1"], "--seeds", "integers >= 0"),
        (["--policy", "zero", "--seeds", "\uff11"], "--seeds", "integers >= 0"),
        (["--policy", "zero", "--seed", "+1"], "--seed", "integer >= 0"),
        (["--policy", "zero", "--episodes", "1_0"], "--episodes", "integer >= 1"),
        (["--policy", "zero", "--init-angle", "1e6"], "init", "bound"),
        (["--policy", "zero", "--out", "{tmp}/afile/sub"], "--out", "is not a directory"),
        (["--policy", "zero", "--out", "{tmp}/afile/a/b"], "--out", "is not a directory"),
        (["--policy", "zero", "--out", "/proc/x"], "--out /proc/x", "cannot create folders"),
    ],
    ids=[
        "seed-1",
        "seeds-1",
        "seeds-list",
        "table1-seed",
        "seeds-plus",
        "seeds-fullwidth",
        "seed-plus",
        "episodes-underscore",
        "init-angle",
        "out-under-file",
        "out-deep-under-file",
        "out-proc",
    ],
)
def test_bad_arguments_are_one_line_exit_2_before_any_episode(
    tmp_path, capsys, no_episodes, args, names, allowed
):
    if "/proc/x" in args and not Path("/proc").is_dir():
        pytest.skip("no /proc")
    (tmp_path / "afile").write_text("a regular file")
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    code, stdout, err = run(capsys, *args, "--horizon", "0.05", "--quiet")
    assert code == 2 and stdout == ""
    line = one_error_line(err)
    if names == "init":  # ours or the env's spelling of the option
        assert "--init-angle" in line or "init_angle" in line, line
    else:
        assert names in line, line
    assert allowed in line, line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]


def test_bad_arguments_in_a_real_process_give_no_traceback(tmp_path):
    for args in (["--seed", "-1"], ["--init-angle", "1e6"], ["--out", "/proc/x"]):
        proc = subprocess.run(
            [sys.executable, "-m", "baselines.evaluate", "--policy", "zero", *args],
            cwd=ROOT,
            env=ENV,
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert proc.returncode == 2, proc.stderr
        one_error_line(proc.stderr)


# --------------------------------------------- item 5: SystemExit from policy code
@pytest.mark.parametrize("jobs", ["1", "2"])
def test_a_factory_raising_systemexit_is_a_failed_policy(tmp_path, capsys, jobs):
    out = tmp_path / "out"
    spec = "tests.baselines.test_hostile_inputs:exiting_factory"
    args = ["-p", "zero", "-p", spec, *TINY, "--jobs", jobs, "--out", str(out)]
    code, stdout, err = run(capsys, *args)
    assert code == 1, err
    last = err.strip().splitlines()[-1]
    assert last.startswith("flexmas-eval: error: ") and spec in last and "SystemExit" in last
    assert stdout == "" and not out.exists() and siblings(out) == []


def test_a_policy_raising_systemexit_midway_is_a_failed_policy(tmp_path, capsys):
    out = tmp_path / "out"
    spec = "tests.baselines.test_hostile_inputs:ExitingPolicy"
    code, stdout, err = run(capsys, "-p", spec, *TINY, "--out", str(out))
    assert code == 1, err
    last = err.strip().splitlines()[-1]
    assert spec in last and "SystemExit" in last and "left unchanged" in last
    assert stdout == "" and not out.exists() and siblings(out) == []


def test_a_module_raising_systemexit_on_import_is_refused(tmp_path, capsys, monkeypatch):
    (tmp_path / "flexmas_exits_on_import.py").write_text("raise SystemExit(0)\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    spec = "flexmas_exits_on_import:make"
    code, stdout, err = run(capsys, "-p", spec, *TINY)
    assert code == 2 and stdout == ""
    line = one_error_line(err)
    assert spec in line and "SystemExit" in line


# -------------------------------------------------- item 6: the episodes of a run
def test_the_number_of_episodes_is_bounded_before_listing_them(capsys, no_episodes):
    for args, n in (
        (["--seeds", "0-1000000000"], "1000000001"),
        (["--seeds", f"0-{10**30}"], str(10**30 + 1)),  # could never be listed
        (["--seeds", "0-5,7-20000"], "20000"),
        (["--episodes", str(MAX_EPISODES + 1)], str(MAX_EPISODES + 1)),
        (["--seeds", "0-3", "--max-episodes", "3"], "4"),
    ):
        t0 = time.perf_counter()
        code, stdout, err = run(capsys, "--policy", "zero", *TINY, *args)
        assert time.perf_counter() - t0 < 5
        assert code == 2 and stdout == ""
        line = one_error_line(err)
        assert f"{n} episodes per policy" in line and "--max-episodes" in line, line


def test_max_episodes_raises_the_bound(capsys):
    code, stdout, err = run(
        capsys, "--policy", "zero", *TINY, "--seeds", "3-4", "--max-episodes", "2",
        "--format", "json",
    )  # fmt: skip
    assert code == 0, err
    assert json.loads(stdout)["seeds"] == [3, 4]
    code, _, err = run(capsys, "--policy", "zero", *TINY, "--max-episodes", "0")
    assert code == 2 and "argument --max-episodes" in one_error_line(err)


def test_episodes_beyond_the_memory_are_refused_before_listing_them(capsys, no_episodes):
    """``--max-episodes`` raised past what memory holds: refused up front with the estimate
    (it used to list 1e11 seeds and grow to 12.6 GB in 44 s)."""
    t0 = time.perf_counter()
    code, stdout, err = run(
        capsys, "--policy", "zero", "-p", "random", *TINY, "--seeds", "0-99999999999",
        "--max-episodes", "1000000000000",
    )  # fmt: skip
    assert time.perf_counter() - t0 < 5
    assert code == 2 and stdout == ""
    line = one_error_line(err)
    assert line.startswith("flexmas-eval: error: --seeds: this run would need about"), line
    assert "episodes: 100000000000 x 2 policies" in line and "give fewer seeds" in line


def test_the_episode_memory_estimate_covers_what_a_run_holds():
    """:data:`EPISODE_BYTES` is at least what one more episode of a policy holds
    (tracemalloc's peak of 400 against 40 seeds of two policies), and within 2x of it."""
    import contextlib
    import io
    import tempfile
    import tracemalloc

    from baselines.eval_config import EPISODE_BYTES

    def peak(n: int) -> int:
        tracemalloc.start()
        with tempfile.TemporaryDirectory() as d, contextlib.redirect_stdout(io.StringIO()):
            main(["-p", "zero", "-p", "random", "--seeds", f"0-{n - 1}", "--horizon", "0.002",
                  "--quiet", "--no-figures", "--out", f"{d}/o", "--batch", "64"])  # fmt: skip
        out = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        return out

    peak(2)  # imports, compilation and caches first: they are not the episodes
    small = peak(40)
    per_episode = (peak(400) - small) / 360 / 2
    assert per_episode <= EPISODE_BYTES <= 2 * per_episode, per_episode


# ------------------------------------ item 7: SB3 models are loaded last, and said so
def crafted_model(folder: Path, marker: Path) -> Path:
    """A zip that parse_policy takes for a PPO model; loading it creates ``marker``."""

    class Payload:
        def __reduce__(self):
            return (os.mkdir, (str(marker),))

    blob = base64.b64encode(pickle.dumps(Payload())).decode()
    data = {
        "observation_space": {":type:": "<class 'gymnasium.spaces.box.Box'>", ":serialized:": blob},
        "clip_range": 0.2,
        "n_epochs": 1,
        "gae_lambda": 0.95,
    }
    folder.mkdir()
    path = folder / "model.zip"
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("data", json.dumps(data))
        zf.writestr("policy.pth", b"")
    return path


@pytest.mark.parametrize(
    "later",
    [
        ["--init-angle", "1e6"],
        ["--out", "{tmp}/afile/sub"],
        ["--seeds", "0-20000"],
        ["--policy", "nope"],
        ["--policy", "sb3:{tmp}/missing.zip"],
    ],
    ids=["init-angle", "out", "seeds", "second-policy", "second-model"],
)
def test_an_sb3_model_is_not_loaded_before_the_other_arguments_pass(
    tmp_path, capsys, no_episodes, later
):
    marker = tmp_path / "payload-ran"
    model = crafted_model(tmp_path / "evil", marker)
    (tmp_path / "afile").write_text("a regular file")
    later = [a.replace("{tmp}", str(tmp_path)) for a in later]
    code, stdout, err = run(capsys, "--policy", f"sb3:{model}", *TINY, *later)
    assert code == 2 and stdout == ""
    one_error_line(err)
    assert not marker.exists()


def test_the_crafted_model_does_run_its_code_when_loaded(tmp_path, capsys):
    """The control of the test above: with good arguments the payload runs (so it is real)."""
    pytest.importorskip("stable_baselines3")
    marker = tmp_path / "payload-ran"
    model = crafted_model(tmp_path / "evil", marker)
    code, _, err = run(capsys, "--policy", f"sb3:{model}", *TINY)
    assert marker.is_dir()
    assert code == 2 and "cannot load the PPO model" in one_error_line(err)


def test_help_warns_that_sb3_models_run_code(capsys):
    code, out, _ = run(capsys, "--help")
    assert code == 0
    text = " ".join(out.split())
    assert "SECURITY" in text and "loading it runs any code" in text
    docs = " ".join((ROOT / "docs" / "evaluation.md").read_text().split())
    assert "runs any code" in docs


# ============================================================== issue 15
class KillsItsWorker:
    """A policy whose episode of seed 5 kills the --jobs worker process running it."""

    def __init__(self, env):
        self.agents, self.n, self.seed = env.possible_agents, 0, None

    def reset(self, seed):
        self.seed = seed

    def __call__(self, obs):
        import multiprocessing

        self.n += 1
        if self.seed == 5 and self.n == 3 and multiprocessing.parent_process() is not None:
            os.kill(os.getpid(), signal.SIGKILL)
        return {a: np.array([0, 0, -1, -1], np.float32) for a in self.agents}


def test_a_killed_jobs_worker_is_named_with_its_policy_and_seeds(tmp_path, capsys):
    out = tmp_path / "out"
    code, _, err = run(
        capsys, "--policy", f"{__name__}:KillsItsWorker", "--seeds", "3-6", "--jobs", "2",
        *TINY, "--out", str(out),
    )  # fmt: skip
    assert code == 1, err
    last = err.strip().splitlines()[-1]
    assert last == (
        f"flexmas-eval: error: {__name__}:KillsItsWorker (seed 5): its worker process died "
        "(killed by SIGKILL) (a worker killed by the system may have run out of memory); "
        f"{out} left unchanged"
    ), last
    assert "BrokenProcessPool" not in err and not out.exists()
    assert not list(Path(tempfile_dir()).glob(".flexmas-eval-workers-*"))


def tempfile_dir() -> str:
    import tempfile

    return tempfile.gettempdir()


@pytest.mark.parametrize("seeds", ["1,1", "0-5,3-8", "4,2-6"])
def test_a_repeated_seed_is_refused(capsys, no_episodes, seeds):
    code, _, err = run(capsys, "--policy", "zero", "--seeds", seeds, *TINY)
    line = one_error_line(err)
    assert code == 2 and re.search(r"--seeds: seed \d is given twice", line), line


def test_a_repeated_prefix_is_said_once(tmp_path, capsys):
    from baselines.policy_specs import PolicyError, one_prefix

    assert one_prefix("policy 'a:b': policy 'a:b': x: y") == "policy 'a:b': x: y"
    assert one_prefix("zero (seed 0): zero (seed 0): m") == "zero (seed 0): m"
    assert one_prefix("a: b: c") == "a: b: c"
    assert str(PolicyError("policy 'p': policy 'p': policy 'p': gone")) == "policy 'p': gone"
    # the probe: a run folder whose statistics are refused when it is loaded
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    src = ROOT / "results" / "learning" / "ppo_threshold_s100000"
    for name in ("config.json", "model.zip"):
        (run_dir / name).write_bytes((src / name).read_bytes())
    with np.load(src / "vecnormalize.npz") as data:
        arrays = {k: data[k] for k in data.files}
    arrays["obs_var"] = -arrays["obs_var"]
    np.savez(run_dir / "vecnormalize.npz", **arrays)
    code, _, err = run(capsys, "--policy", f"sb3:{run_dir}", *TINY)
    line = one_error_line(err)
    assert code == 2 and line.count(f"policy 'sb3:{run_dir}'") == 1, line


def test_a_model_evaluated_on_another_grid_gets_the_note(capsys):
    pytest.importorskip("stable_baselines3")
    src = ROOT / "results" / "learning" / "ppo_threshold_s100000"
    loud = ["--horizon", "0.05", "--no-figures", "--format", "csv"]  # notes: not --quiet
    code, _, err = run(capsys, "--policy", f"sb3:{src}", "--n-segments", "10", *loud)
    assert code == 0, err
    assert (
        f"note: sb3:{src}: trained with n_segments=20 (the env's default), evaluated with 10"
    ) in err
    assert f"note: sb3:{src}: trained with horizon=4.0, evaluated with 0.05" in err
    code, _, err = run(capsys, "--policy", f"sb3:{src}", "--n-segments", "20", *loud)
    assert code == 0 and "n_segments" not in err  # the default itself: no note


BIG = ["-p", "zero", "--seeds", "0-199", "--horizon", "0.02", "--quiet", "--format", "csv"]


@pytest.mark.parametrize("unbuffered", ["", "1"])
def test_piped_into_head_a_large_output_exits_141_whatever_the_buffering(unbuffered):
    # far more than a pipe holds (64 KiB): the writes after head left meet a closed pipe;
    # an unbuffered stdout's short raw write no longer hides it
    cmd = [sys.executable, "-m", "baselines.evaluate", *BIG]
    env = {**ENV, "PYTHONUNBUFFERED": unbuffered} if unbuffered else ENV
    proc = subprocess.run(
        ["bash", "-c", '"$@" | head -c 10; echo " ${PIPESTATUS[0]}" >&2', "bash", *cmd],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert proc.stdout == "policy,see"
    assert proc.stderr.strip() == "141", proc.stderr  # and nothing else: no traceback


@pytest.mark.parametrize("unbuffered", ["", "1"])
@pytest.mark.parametrize("args", [["--policy", "zero", *TINY], ["--help"], ["--list-policies"]])
def test_a_full_stdout_is_one_line_and_exit_1(tmp_path, args, unbuffered):
    if not Path("/dev/full").exists():
        pytest.skip("no /dev/full here")
    out = tmp_path / "out"
    extra = ["--out", str(out)] if "--policy" in args else []
    env = {**ENV, "PYTHONUNBUFFERED": unbuffered} if unbuffered else ENV
    with open("/dev/full", "w") as full:
        proc = subprocess.run(
            [sys.executable, "-m", "baselines.evaluate", *args, *extra],
            cwd=ROOT, env=env, stdout=full, stderr=subprocess.PIPE, text=True, timeout=120,
        )  # fmt: skip
    assert proc.returncode == 1, proc.stderr
    assert proc.stderr.strip().splitlines()[-1] == (
        "flexmas-eval: error: cannot write to stdout: No space left on device"
    ), proc.stderr
    assert "Traceback" not in proc.stderr and "Exception ignored" not in proc.stderr
    if extra:  # the results were written before stdout: they are complete
        assert json.loads((out / "manifest.json").read_text())["files"]


def test_a_full_disk_under_out_is_one_line(tmp_path, capsys, monkeypatch):
    """The disk fills while the figures are written: one line (it used to follow a 62-line
    PIL traceback), exit 1, and the output folder left as it was (not created)."""
    import errno

    import matplotlib.figure

    def full(self, *args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", full)
    out = tmp_path / "out"
    args = ["--policy", "zero", "--horizon", "0.05", "--quiet", "--out", str(out)]
    code, stdout, err = run(capsys, *args)
    assert code == 1 and stdout == ""
    line = one_error_line(err)
    assert "No space left on device" in line and "left unchanged" in line, line
    assert not out.exists()
