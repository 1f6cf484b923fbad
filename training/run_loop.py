"""The run loop of ``flexmas-train``: one run trained (or resumed) into its folder, its
checkpoints, signals and final evaluation (:func:`run`, :func:`train`)."""

from __future__ import annotations

import contextlib
import datetime as _dt
import math
import platform
import signal
import sys
import time
import zipfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy
import numpy as np

from baselines.cli import StopFlag, handle_signals
from training import builders
from training.errors import PROG, ConfigError
from training.evaluation import final_evaluation, plot_learning_curve, truncate_csv
from training.normalize import ObsNormalizer, load_stats, restore
from training.policy import TrainedPolicy, load_trained
from training.run_config import DEFAULT_N_ENVS, merge, resolve
from training.run_dir import RunDir, RunDirError, load_replay_buffer, write_json

#: What the first signal does, by phase of the command (:class:`baselines.cli.StopFlag`):
#: nothing is raised, whatever the phase: before the run folder exists the command stops
#: after its checks (nothing written), while the model is built or trained the run stops
#: at the next env step and saves a checkpoint, in the final evaluation it stops at the
#: next env step (the trained model is saved).
SIGNAL_MESSAGES = {
    "setup": "stopping before the run starts",
    "run": "stopping at the next step and saving a checkpoint",
    "final": "stopping the final evaluation (the trained model is saved)",
}


def signal_handler() -> StopFlag:
    """``flexmas-train``'s handler of SIGINT, SIGTERM and SIGHUP, in its ``setup`` phase."""
    return StopFlag(PROG, SIGNAL_MESSAGES, "setup")


class _Interrupted(Exception):
    """The final evaluation saw the stop flag (raised between two env steps)."""


class _StoppablePolicy:
    """A policy that raises :class:`_Interrupted` at its next batched step once a signal
    came (the final evaluation then stops between two env steps); else the policy."""

    def __init__(self, policy: Any, signals: StopFlag) -> None:
        self._policy = policy
        self._signals = signals

    def __getattr__(self, name: str) -> Any:
        return getattr(self._policy, name)

    def act(self, observations: Any) -> Any:
        if self._signals.requested:
            raise _Interrupted
        return self._policy.act(observations)


def _versions() -> dict[str, str]:
    import stable_baselines3
    import torch

    return {
        "python": platform.python_version(),
        "numpy": numpy.__version__,
        "torch": torch.__version__,
        "stable_baselines3": stable_baselines3.__version__,
    }


def _check_features(cfg: Mapping[str, Any]) -> None:
    if cfg["output"]["tensorboard"]:
        try:
            import torch.utils.tensorboard  # noqa: F401
        except ImportError:
            raise ConfigError(
                "output.tensorboard needs the tensorboard package (pip install -e '.[train]'), "
                "or set it false"
            ) from None
    if cfg["output"]["progress_bar"]:
        try:
            import rich  # noqa: F401
            import tqdm  # noqa: F401
        except ImportError:
            raise ConfigError(
                "the progress bar needs tqdm and rich (pip install -e '.[train]')"
            ) from None


def _resume_seed(seed: int, done: int) -> int:
    if done == 0:
        return seed
    s = int(np.random.SeedSequence([seed, done]).generate_state(1)[0])
    return 2**20 + s % (2**31 - 2**21)  # away from small (evaluation) seeds


class RunResult:
    """What :func:`run` did: ``status`` (finished / interrupted / complete), the exit code,
    and for an interruption the line that says what was saved (``message``)."""

    def __init__(
        self,
        status: str,
        code: int,
        num_timesteps: int,
        out: Path,
        signum=None,
        message: str | None = None,
    ):
        self.status = status
        self.code = code
        self.num_timesteps = num_timesteps
        self.out = out
        self.signum = signum
        self.message = message

    def __repr__(self) -> str:
        return f"RunResult({self.status!r}, code={self.code}, num_timesteps={self.num_timesteps})"


def _count(value: Any) -> int:
    """An agent-step count of ``run_state.json`` (0 if missing or of another type)."""
    return int(value) if isinstance(value, int) and not isinstance(value, bool) else 0


def _seconds(value: Any) -> float:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    return float(value) if ok else 0.0


def run(
    cfg: Mapping[str, Any],
    out: str | Path,
    *,
    resume: bool = False,
    force: bool = False,
    argv: Sequence[str] | None = None,
    log: Any = None,
    signals: StopFlag | None = None,
) -> RunResult:
    """Train (or resume) one run into ``out``; ``cfg`` is resolved already (:func:`resolve`).

    ``signals``: the handler of a caller that installed one (``flexmas-train`` does, for
    the whole command); without it the run installs its own for its duration.

    Raises
    ------
    ConfigError, RunDirError
        Before any training.
    """
    if signals is None:
        signals = signal_handler()
        with handle_signals(signals):
            return _run(cfg, out, resume, force, argv, log, signals)
    return _run(cfg, out, resume, force, argv, log, signals)


class _Run:
    """One run in progress: its config, folder, signal flag and log, and the steps of
    :func:`_run` (each a method, in the order they happen)."""

    def __init__(
        self, cfg: Mapping[str, Any], rd: RunDir, signals: StopFlag, log: Any, resume: bool
    ) -> None:
        self.cfg = cfg
        self.rd = rd
        self.signals = signals
        self.say = log if log is not None else (lambda *a: None)
        self.resume = resume
        self.state: dict[str, Any] = {}
        self.total = int(cfg["total_timesteps"])
        self.title = f"{cfg['algo'].upper()} / {cfg['mode']} ({rd.path.name})"

    def interrupted(self, n: int, message: str, **fields: Any) -> RunResult:
        """Record the interruption by the first signal in ``run_state.json``; its result."""
        signum = int(self.signals.signum or signal.SIGINT)
        name = signal.Signals(signum).name
        self.rd.write_state(status="interrupted", num_timesteps=n, signal=name, **fields)
        return RunResult("interrupted", 128 + signum, n, self.rd.path, signum, message)

    def checkpoint(self) -> Mapping[str, Any] | None:
        """The checkpoint a ``--resume`` continues from (None: start, or trained already)."""
        try:
            return self.rd.latest_checkpoint()
        except RunDirError as exc:
            raise RunDirError(f"--resume: {exc}") from None

    def build(self, ckpt: Mapping[str, Any] | None) -> tuple[Any, Any]:
        """``(venv, model)``: the training env and a new model or the checkpoint's (a new
        run's empty folder is removed again when this fails)."""
        cfg = self.cfg
        try:
            venv = builders.make_training_env(cfg)
            tb = str(self.rd.tensorboard) if cfg["output"]["tensorboard"] else None
            if ckpt:
                return venv, _load_checkpoint(cfg, ckpt, venv, tb)
            return venv, builders.build_model(cfg, venv, tb)
        except (ConfigError, RunDirError):
            if not self.resume:
                self.rd.discard_if_empty()
            raise

    def prepare_logs(self, model: Any, ckpt: Mapping[str, Any] | None, done: int) -> None:
        """Resumed: the seed advanced and the logs cut at the checkpoint; resumed without a
        checkpoint: the logs started over."""
        rd = self.rd
        if ckpt:
            if ckpt.get("note"):
                print(f"{PROG}: note: {ckpt['note']}", file=sys.stderr, flush=True)
            model.set_random_seed(_resume_seed(self.cfg["seed"], done))
            for p in (rd.progress, rd.evaluations):
                truncate_csv(p, done)
            self.say(f"{PROG}: resuming {rd.path} at {done} of {self.total} agent-steps")
        elif self.resume:
            for p in (rd.progress, rd.evaluations):
                p.unlink(missing_ok=True)
            self.say(f"{PROG}: {rd.path} has no checkpoint; starting it over")

    def callbacks(
        self, n_slots: int, wall0: float, ckpt: Mapping[str, Any] | None
    ) -> list[Any]:
        """SB3's callbacks: the stop flag, progress, checkpoints, the held-out evaluation."""
        from training.callbacks import Checkpoints, HeldOutEval, Progress, StopOnSignal

        cfg, rd = self.cfg, self.rd
        interval = (
            int(cfg["algo_kwargs"]["n_steps"]) * n_slots if cfg["algo"] == "ppo" else 64 * n_slots
        )
        callbacks = [
            StopOnSignal(self.signals),
            Progress(rd.progress, interval, wall_offset=wall0),
        ]
        if cfg["checkpoint"]["every"]:
            callbacks.append(
                Checkpoints(
                    rd,
                    cfg["checkpoint"]["every"],
                    cfg["checkpoint"]["keep"],
                    replay_buffer=cfg["algo"] == "sac",
                )
            )
        ev = cfg["eval"]
        if ev["every"]:
            ekw = dict(cfg["env_kwargs"])
            if ev["horizon"] is not None:
                ekw["horizon"] = ev["horizon"]
            callbacks.append(
                HeldOutEval(
                    rd,
                    dict(cfg),
                    ev["every"],
                    ev["seeds"],
                    ekw,
                    flag=self.signals,
                    wall_offset=wall0,
                    best=_best(self.state) if ckpt else -math.inf,
                )
            )
        return callbacks

    def learn(
        self, venv: Any, model: Any, ckpt: Mapping[str, Any] | None, wall0: float
    ) -> RunResult | tuple[Any, int]:
        """Train to ``total_timesteps``; then the model saved and its policy with the run's
        normalization, ``(policy, agent-steps)``, or (a signal) a checkpoint and the
        interrupted result."""
        cfg, rd, signals = self.cfg, self.rd, self.signals
        n_slots = venv.num_envs
        callbacks = self.callbacks(n_slots, wall0, ckpt)
        self.say(
            f"{PROG}: {cfg['algo'].upper()} mode {cfg['mode']}, {n_slots} slots "
            f"({cfg['num_envs']} copies x {n_slots // cfg['num_envs']} agents), "
            f"{self.total} agent-steps -> {rd.path}"
        )
        t0 = time.perf_counter()
        remaining = max(0, self.total - int(model.num_timesteps))
        if remaining > 0 and not signals.requested:
            model.learn(
                total_timesteps=remaining,
                callback=callbacks,
                reset_num_timesteps=ckpt is None,
                tb_log_name=cfg["algo"],
                progress_bar=cfg["output"]["progress_bar"],
            )
        wall = wall0 + time.perf_counter() - t0
        n = int(model.num_timesteps)
        if signals.requested:
            rd.save_checkpoint(
                model, venv, keep=cfg["checkpoint"]["keep"], replay_buffer=cfg["algo"] == "sac"
            )
            plot_learning_curve(rd.progress, rd.evaluations, rd.curve, self.title)
            venv.close()
            return self.interrupted(
                n,
                f"interrupted at {n} of {self.total} agent-steps; checkpoint in "
                f"{rd.checkpoints} (continue with --resume --out {rd.path})",
                train_wall_time=wall,
            )
        signals.phase = "final"
        rd.save_model(model, venv, rd.model)
        rd.save_checkpoint(model, venv, keep=cfg["checkpoint"]["keep"], replay_buffer=False)
        rd.write_state(status="trained", num_timesteps=n, train_wall_time=wall)
        plot_learning_curve(rd.progress, rd.evaluations, rd.curve, self.title)
        normalizer = ObsNormalizer.from_vec_normalize(venv)
        policy = TrainedPolicy(model, dict(self.cfg), normalizer)
        venv.close()
        return policy, n

    def finish(self, policy: Any, n: int) -> RunResult:
        """The final evaluation (if any seeds), then the run marked finished."""
        cfg, rd, signals = self.cfg, self.rd, self.signals
        if cfg["final_eval"]["seeds"]:
            self.say(f"{PROG}: evaluating on seeds {_seed_text(cfg['final_eval']['seeds'])}")
            try:
                if signals.requested:
                    raise _Interrupted
                doc = final_evaluation(_StoppablePolicy(policy, signals), cfg)
            except _Interrupted:
                return self.interrupted(
                    n,
                    f"interrupted in the final evaluation; the trained model is saved "
                    f"({rd.model}; --resume --out {rd.path} runs the evaluation)",
                )
            doc["num_timesteps"] = n
            write_json(rd.evaluation, doc)
            self.say(f"{PROG}: mean return per agent {doc['mean_return']:.6g} -> {rd.evaluation}")
        signals.phase = "done"
        rd.write_state(status="finished", num_timesteps=n, finished_at=_now())
        self.say(f"{PROG}: saved {rd.model}")
        return RunResult("finished", 0, n, rd.path)

    def steps(self, argv: Sequence[str] | None) -> RunResult:
        """The run from its state: complete already, trained (only the final evaluation
        left), or trained from the start or a checkpoint."""
        rd, resume, total = self.rd, self.resume, self.total
        n_state = _count(self.state.get("num_timesteps"))
        trained = resume and rd.model.is_file() and n_state >= total
        if trained and rd.evaluation.is_file():
            self.say(
                f"{PROG}: {rd.path}: the run is complete ({n_state} of {total} agent-steps); "
                "nothing to resume"
            )
            return RunResult("complete", 0, n_state, rd.path)
        ckpt = self.checkpoint() if resume and not trained else None
        done = int(ckpt["num_timesteps"]) if ckpt else 0
        wall0 = _seconds(self.state.get("train_wall_time")) if ckpt else 0.0
        if not trained:
            venv, model = self.build(ckpt)
        if not resume:
            rd.write_config(dict(self.cfg))
        rd.write_state(
            status="running",
            total_timesteps=total,
            num_timesteps=n_state if trained else done,
            resumed_from=done if resume else None,
            argv=list(argv) if argv is not None else None,
            versions=_versions(),
            **({} if resume else {"started_at": _now()}),
        )
        if trained:
            self.signals.phase = "final"
            try:
                policy = load_trained(rd.path)
            except ValueError as exc:
                raise RunDirError(f"--resume: {str(exc).splitlines()[0]}") from None
            return self.finish(policy, n_state)
        self.prepare_logs(model, ckpt, done)
        learned = self.learn(venv, model, ckpt, wall0)
        if isinstance(learned, RunResult):
            return learned
        return self.finish(*learned)


def _run(
    cfg: Mapping[str, Any],
    out: str | Path,
    resume: bool,
    force: bool,
    argv: Sequence[str] | None,
    log: Any,
    signals: StopFlag,
) -> RunResult:
    """:func:`run` with its signal flag installed: the folder prepared, then :class:`_Run`'s
    steps; a second signal stops at once, a failure is recorded in ``run_state.json``."""
    import torch

    torch.set_num_threads(1)
    rd = RunDir(out)
    _check_features(cfg)
    rd.prepare(force=force, resume=resume)
    signals.phase = "run"
    job = _Run(cfg, rd, signals, log, resume)
    job.state = rd.read_state() if resume else {}
    try:
        return job.steps(argv)
    except KeyboardInterrupt:  # a second signal: at once
        signum = signals.last or signal.SIGINT
        with contextlib.suppress(Exception):
            rd.write_state(status="interrupted", signal=signal.Signals(signum).name)
        return RunResult(
            "interrupted",
            128 + int(signum),
            -1,
            rd.path,
            signum,
            f"stopped at once; the newest checkpoint in {rd.checkpoints} is what was saved",
        )
    except (ConfigError, OSError, ValueError):
        raise
    except Exception as exc:
        with contextlib.suppress(Exception):
            rd.write_state(status="failed", error=f"{type(exc).__name__}: {exc}")
        raise


def _best(state: Mapping[str, Any]) -> float:
    v = state.get("best_mean_return")
    ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
    return float(v) if ok else -math.inf


def _load_checkpoint(
    cfg: Mapping[str, Any], ckpt: Mapping[str, Any], venv: Any, tb: str | None
) -> Any:
    """The model of one of our checkpoints (written by this run, so SB3's ordinary load is
    fine), its statistics restored into ``venv`` and (SAC) its replay buffer.

    Raises
    ------
    RunDirError
        One line naming the file that cannot be loaded (truncated, not ours).
    """
    from stable_baselines3 import PPO, SAC

    path = Path(ckpt["normalization"])
    try:
        restore(venv, load_stats(path))
    except Exception as exc:
        raise _unloadable(path, "the normalization statistics", exc) from None
    path = Path(ckpt["model"])
    cls = {"ppo": PPO, "sac": SAC}[cfg["algo"]]
    try:
        model = cls.load(
            str(path), env=venv, device="cpu", tensorboard_log=tb, verbose=cfg["output"]["verbose"]
        )
    except Exception as exc:
        raise _unloadable(path, "the model", exc) from None
    rb = ckpt.get("replay_buffer")
    if cfg["algo"] == "sac" and rb is not None and Path(rb).is_file():
        try:
            load_replay_buffer(model.replay_buffer, Path(rb))
        except Exception as exc:
            raise _unloadable(Path(rb), "the replay buffer", exc) from None
    return model


def _unloadable(path: Path, what: str, exc: BaseException) -> Exception:
    """The one-line RunDirError of a checkpoint file that does not load."""
    if isinstance(exc, zipfile.BadZipFile) or isinstance(exc.__cause__, zipfile.BadZipFile):
        detail = "not a complete zip archive: truncated?"
    else:
        text = str(exc).strip()
        msg = text.splitlines()[0] if text else ""
        for name in (f"{path}: ", f"{path.name}: "):
            while msg.startswith(name):
                msg = msg[len(name) :]
        detail = f"{type(exc).__name__}: {msg}" if msg else type(exc).__name__
        detail = f"truncated, or not one of this run's checkpoints? {detail}"
    return RunDirError(
        f"--resume: {path}: cannot load {what} of the checkpoint ({detail}); move it away to "
        "resume from an older checkpoint, or start over with --force"
    )


def _seed_text(seeds: Sequence[int]) -> str:
    s = list(seeds)
    if len(s) > 2 and s == list(range(s[0], s[0] + len(s))):
        return f"{s[0]}-{s[-1]}"
    return ", ".join(map(str, s))


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def train(
    algo: str = "ppo",
    timesteps: int = 100_000,
    out: str | Path = "runs/ppo",
    env_kwargs: dict[str, Any] | None = None,
    n_envs: int = DEFAULT_N_ENVS,
    seed: int = 0,
    algo_kwargs: dict[str, Any] | None = None,
    verbose: int = 0,
    *,
    mode: str = "full",
    mode_options: dict[str, Any] | None = None,
    config: Mapping[str, Any] | None = None,
    force: bool = False,
    resume: bool = False,
) -> Path:
    """Train and save; returns the path of ``model.zip`` (the Python face of ``flexmas-train``).

    Parameters
    ----------
    algo : {"ppo", "sac"}
    timesteps : int
        Total agent-steps (SB3 counts each slot of the vector env).
    out : path
        Output folder (new or empty, or a previous run with ``force``).
    env_kwargs : dict
        Keyword arguments of :func:`flexmas_env.parallel_env`.
    n_envs : int
        Network copies (``n_envs * N`` slots).
    algo_kwargs : dict
        Keyword arguments of the SB3 algorithm, over the defaults
        (:func:`default_algo_kwargs`).
    mode, mode_options
        The control mode (:mod:`flexmas_env.learning.modes`).
    config : mapping, optional
        Further config keys (:mod:`training.run_config`), under the arguments above.
        Without it the final evaluation is off (``final_eval.seeds = []``) and the
        TensorBoard log too.

    Raises
    ------
    ValueError
        A bad argument (:class:`~training.run_config.ConfigError`) or output folder.
    RuntimeError
        The run was interrupted (the checkpoint is saved).
    """
    base = {"final_eval": {"seeds": []}, "output": {"tensorboard": False}}
    given = {
        "algo": algo,
        "mode": mode,
        "seed": seed,
        "total_timesteps": timesteps,
        "num_envs": n_envs,
        "env_kwargs": dict(env_kwargs or {}),
        "mode_options": dict(mode_options or {}),
        "algo_kwargs": dict(algo_kwargs or {}),
        "output": {"verbose": verbose},
    }
    cfg = resolve(merge(merge(base, dict(config or {})), given))
    res = run(cfg, out, resume=resume, force=force)
    if res.status == "interrupted":
        raise RuntimeError(
            f"train: interrupted at {res.num_timesteps} agent-steps (checkpoint saved)"
        )
    return Path(out) / "model.zip"
