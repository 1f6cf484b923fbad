"""The run loop of ``flexmas-train``: one run trained (or resumed) into its folder, its
checkpoints, signals and final evaluation (:func:`run`, :func:`train`).

A run holds its folder's lock (:mod:`training.run_dir`) to its end, whatever the end.
A run that diverges (:mod:`training.divergence`) stops there: the newest periodic
checkpoint or the model as it was before the diverging rollout, whichever is newer, is
kept as the last good checkpoint; the state says ``failed`` (:mod:`training.train`).
"""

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
from training.algo_options import make_schedule
from training.divergence import GoodState, divergence, good_state_callback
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


#: The ``algo_kwargs`` that ``--resume --set`` may change: settings of the updates only
#: (not of the model's shape, its buffers or the env, which the checkpoint fixes).
RESUME_KEYS = {
    "ppo": (
        "learning_rate",
        "max_grad_norm",
        "clip_range",
        "clip_range_vf",
        "ent_coef",
        "vf_coef",
        "n_epochs",
        "batch_size",
        "target_kl",
        "normalize_advantage",
    ),
    "sac": ("learning_rate", "batch_size", "tau", "gradient_steps", "target_update_interval"),
}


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
    """What :func:`run` did: ``status`` (finished / interrupted / complete / failed), the
    exit code, and for an interruption or a divergence (failed) the line that says what
    was saved (``message``)."""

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
    changed: Mapping[str, Any] | None = None,
) -> RunResult:
    """Train (or resume) one run into ``out``; ``cfg`` is resolved already (:func:`resolve`).

    ``signals``: the handler of a caller that installed one (``flexmas-train`` does, for
    the whole command); without it the run installs its own for its duration.
    ``changed``: with ``resume``, the ``algo_kwargs`` of ``cfg`` that differ from the
    run's saved config (:data:`RESUME_KEYS`): they replace the checkpoint's, and ``cfg``
    becomes the run's ``config.json``.

    Raises
    ------
    ConfigError, RunDirError
        Before any training.
    """
    job = _Run(cfg, RunDir(out), signals or signal_handler(), log, resume)
    job.changed = dict(changed or {}) if resume else {}
    if signals is None:
        with handle_signals(job.signals):
            return _run(job, force, argv)
    return _run(job, force, argv)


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
        self.changed: dict[str, Any] = {}
        self.total = int(cfg["total_timesteps"])
        self.title = f"{cfg['algo'].upper()} / {cfg['mode']} ({rd.path.name})"

    def interrupted(self, n: int, message: str, **fields: Any) -> RunResult:
        """Record the interruption by the first signal in ``run_state.json``; its result."""
        signum = int(self.signals.signum or signal.SIGINT)
        name = signal.Signals(signum).name
        self.rd.write_state(status="interrupted", num_timesteps=n, signal=name, **fields)
        return RunResult("interrupted", 128 + signum, n, self.rd.path, signum, message)

    def checkpoint(self) -> Mapping[str, Any] | None:
        """The checkpoint a ``--resume`` continues from (None: start over, nothing was done).

        Raises
        ------
        RunDirError
            One line: ``latest.json`` is refused, or the state counts agent-steps done
            but ``checkpoints/`` holds no checkpoint (removed): never a silent restart.
        """
        rd = self.rd
        try:
            ckpt = rd.latest_checkpoint()
        except RunDirError as exc:
            raise RunDirError(f"--resume: {exc}") from None
        n = _count(self.state.get("num_timesteps"))
        if ckpt is None and n > 0:
            what = "holds no checkpoint" if rd.checkpoints.is_dir() else "is missing"
            status = self.state.get("status")
            said = f"{status} at" if isinstance(status, str) else "at"
            raise RunDirError(
                f"--resume: {rd.checkpoints} {what}, but {rd.state.name} says {said} {n} "
                "agent-steps: restore the checkpoints to continue, or start over with --force"
            )
        return ckpt

    def build(self, ckpt: Mapping[str, Any] | None) -> tuple[Any, Any]:
        """``(venv, model)``: the training env and a new model or the checkpoint's (a new
        run's empty folder is removed again when this fails)."""
        cfg = self.cfg
        try:
            venv = builders.make_training_env(cfg)
            tb = str(self.rd.tensorboard) if cfg["output"]["tensorboard"] else None
            if ckpt:
                return venv, _load_checkpoint(cfg, ckpt, venv, tb, self.changed)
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

    def callbacks(self, n_slots: int, wall0: float, ckpt: Mapping[str, Any] | None) -> list[Any]:
        """SB3's callbacks: the stop flag, progress, checkpoints, the held-out evaluation."""
        from training.callbacks import Checkpoints, HeldOutEval, Progress, StopOnSignal

        cfg, rd = self.cfg, self.rd
        interval = (
            int(cfg["algo_kwargs"]["n_steps"]) * n_slots if cfg["algo"] == "ppo" else 64 * n_slots
        )
        self.good = GoodState(interval)
        callbacks = [
            StopOnSignal(self.signals),
            Progress(rd.progress, interval, wall_offset=wall0),
            good_state_callback(self.good),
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
        failure: BaseException | None = None
        if remaining > 0 and not signals.requested:
            try:
                model.learn(
                    total_timesteps=remaining,
                    callback=callbacks,
                    reset_num_timesteps=ckpt is None,
                    tb_log_name=cfg["algo"],
                    progress_bar=cfg["output"]["progress_bar"],
                )
            except (ValueError, RuntimeError) as exc:
                failure = exc
        wall = wall0 + time.perf_counter() - t0
        reason = divergence(model, failure)
        if reason is not None:
            return self.diverged(venv, model, reason, wall)
        if failure is not None:
            raise failure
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

    def diverged(self, venv: Any, model: Any, reason: str, wall: float) -> RunResult:
        """The run failed by divergence: the last good state kept as the newest checkpoint
        (module docstring), the state ``failed``; the result says so in one line."""
        cfg, rd = self.cfg, self.rd
        n = int(model.num_timesteps)
        try:
            on_disk = rd.latest_checkpoint()
        except RunDirError:
            on_disk = None
        good = int(on_disk["num_timesteps"]) if on_disk else -1
        if self.good.n is not None and self.good.n > good:
            good = self.good.restore(model)
            rd.save_checkpoint(
                model, venv, keep=cfg["checkpoint"]["keep"], replay_buffer=cfg["algo"] == "sac"
            )
        plot_learning_curve(rd.progress, rd.evaluations, rd.curve, self.title)
        venv.close()
        error = f"diverged at step {n}: {reason}"
        rd.write_state(
            status="failed",
            num_timesteps=max(good, 0),
            error=error,
            train_wall_time=wall,
            failed_at=_now(),
        )
        lr = cfg["algo_kwargs"].get("learning_rate")
        smaller = f"{min(lr / 10, 3e-4):g}" if isinstance(lr, (int, float)) else "<smaller>"
        kept = (
            f"the last good checkpoint ({good} agent-steps) is kept in {rd.checkpoints}: "
            "continue it with other settings, e.g."
            if good >= 0
            else "no good state of the model was seen to keep; start over with other settings, e.g."
        )
        return RunResult(
            "failed",
            1,
            n,
            rd.path,
            message=f"{error}; {kept} flexmas-train --resume --out {rd.path} "
            f"--set algo_kwargs.learning_rate={smaller}",
        )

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
        if trained and self.changed:
            raise RunDirError(
                f"--resume --set: {rd.path} is trained already ({n_state} of {total} "
                "agent-steps); there are no more updates to change"
            )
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
        if not resume or self.changed:
            rd.write_config(dict(self.cfg))
        extra: dict[str, Any] = {} if resume else {"started_at": _now()}
        if self.changed:  # the settings changed by this resume, after the earlier ones
            history = self.state.get("changed_on_resume")
            history = list(history) if isinstance(history, list) else []
            extra["changed_on_resume"] = [*history, {"at": done, "algo_kwargs": self.changed}]
        rd.write_state(
            drop=("error", "failed_at"),
            status="running",
            total_timesteps=total,
            num_timesteps=n_state if trained else done,
            resumed_from=done if resume else None,
            argv=list(argv) if argv is not None else None,
            versions=_versions(),
            **extra,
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


def _run(job: _Run, force: bool, argv: Sequence[str] | None) -> RunResult:
    """:func:`run` with its signal flag installed: the folder prepared and locked, then
    :class:`_Run`'s steps; a second signal stops at once, a failure is recorded in
    ``run_state.json``; the lock is released whatever the end."""
    import torch

    torch.set_num_threads(1)
    rd, signals = job.rd, job.signals
    _check_features(job.cfg)
    rd.prepare(force=force, resume=job.resume, lock=True)
    try:
        if rd.lock_note:
            print(f"{PROG}: note: {rd.lock_note}", file=sys.stderr, flush=True)
        signals.phase = "run"
        job.state = rd.read_state() if job.resume else {}
        return _steps(job, argv)
    finally:
        rd.unlock()


def _steps(job: _Run, argv: Sequence[str] | None) -> RunResult:
    rd, signals = job.rd, job.signals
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
    if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v):
        return float(v)
    return -math.inf


#: The ``algo_kwargs`` that may be schedules (:func:`training.algo_options.make_schedule`).
_SCHEDULES = ("learning_rate", "clip_range")


def _load_checkpoint(
    cfg: Mapping[str, Any],
    ckpt: Mapping[str, Any],
    venv: Any,
    tb: str | None,
    changed: Mapping[str, Any] | None = None,
) -> Any:
    """The model of one of our checkpoints (written by this run, so SB3's ordinary load is
    fine), its statistics restored into ``venv`` and (SAC) its replay buffer; the
    ``changed`` algo_kwargs (:data:`RESUME_KEYS`) replace the checkpoint's.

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
    cls: Any = {"ppo": PPO, "sac": SAC}[cfg["algo"]]
    kw = {k: make_schedule(v, k) if k in _SCHEDULES else v for k, v in (changed or {}).items()}
    try:
        model = cls.load(
            str(path),
            env=venv,
            device="cpu",
            tensorboard_log=tb,
            verbose=cfg["output"]["verbose"],
            **kw,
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
    if res.status == "failed":
        raise RuntimeError(f"train: {res.message}")
    return Path(out) / "model.zip"
