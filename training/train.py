"""``flexmas-train``: train a parameter-shared SB3 policy (PPO or SAC) on flexmas_env.

Usage (``python -m training.train`` is the same command)::

    flexmas-train --config training/configs/ppo_trigger.toml --out runs/ppo_trigger
    flexmas-train --algo ppo --mode full --timesteps 200000 --num-envs 16 --out runs/ppo
    flexmas-train --resume --out runs/ppo_trigger          # after Ctrl-C / SIGTERM
    flexmas-train --config training/configs/ppo_full.toml --set algo_kwargs.n_epochs=8 --out DIR

Configuration: :mod:`training.config` (a TOML file, ``--config``, holding every env
option, hyperparameter, seed and budget; ``training/configs/`` has one per
experiment). Command-line options override the file (``--set KEY=VALUE`` any key),
and the resolved config is what ``DIR/config.json`` saves. ``--print-config``
shows it and exits.

One policy acts for every agent of every copy (parameter sharing): the env is
:class:`training.sb3_vec.VectorEnvVecEnv` over the mode env
(:func:`flexmas_env.modes.make_mode_env`, ``B = num_envs`` copies in one batched
engine, ``B * N`` SB3 slots), then ``VecMonitor`` and ``VecNormalize``. PPO's
defaults here are not SB3's small-batch ones but :data:`PPO_DEFAULTS`
(``n_steps=64``, ``batch_size=4096``, ``n_epochs=4``, SB3's default network):
24576 agent-steps per rollout at ``B = 64`` in 6 minibatches, which keeps the
trainer's per-batch overhead small (``benchmarks/bench_ppo.py``); ``batch_size`` is
capped at the rollout size. SAC keeps SB3's defaults. torch runs with one thread
(on 2 cores more threads make PPO 25-70x slower).

Seeds: ``seed`` seeds torch, NumPy, Python's ``random``, the action space and the
envs (copy ``k`` starts from ``seed + k``), so two runs with one config and seed
make identical updates. The training seeds must not overlap the evaluation seeds
(checked). A resumed run re-seeds from ``(seed, agent-steps done)``: it continues
the budget and the schedules, not the bit-exact random stream.

The output folder (:mod:`training.run_dir` documents it): ``model.zip``,
``vecnormalize.npz`` (the normalization statistics, a ``.npz`` of arrays, no
pickle), ``config.json``, ``run_state.json``, ``tb/`` (TensorBoard),
``progress.csv`` / ``evaluations.csv`` / ``learning_curve.png``,
``checkpoints/`` every ``checkpoint.every`` agent-steps, ``best_model.zip`` (the
evaluation callback's best, ``eval.every > 0``) and ``evaluation.json`` (the final
policy on the held-out ``final_eval.seeds`` with the episode metrics of
``flexmas-eval``). :func:`training.policy.load_trained` loads a run for evaluation.

Reliability: ``--out`` is created and proven writable before anything is built,
and marked as a run folder (``flexmas_run.json``); an existing non-empty folder is
refused (``--force`` replaces a previous run: only in a folder holding that marker,
and only what a run writes is removed; ``--resume`` continues a run, marked or
not). SIGINT, SIGTERM and SIGHUP are handled from the start of the command to its
end, and the first one never interrupts a write: during the checks (before the
folder exists) the command stops after them, writing nothing; while the model is
built or trained the run stops at the next env step, saves a checkpoint and the
state and draws the curve; in the final evaluation it stops at the next env step
(the trained model is saved). The exit status is ``128 + signal`` with one line
saying what was saved; a second signal stops at once. A signal that was ignored when
the command started (``nohup``, a background job of a non-interactive shell) stays
ignored. ``--resume`` then continues from the newest complete checkpoint to the same
total budget (an incomplete newest one, its model or statistics missing, is skipped
with a note; and if only the final evaluation was missing, it runs just that). A
checkpoint that does not load (truncated), a ``latest.json`` of the wrong types or
naming a file outside ``checkpoints/`` is refused with one line naming the file
(exit 2, the run's state left as it was); nothing outside the run is loaded.

``--backend rllib`` trains the same config with RLlib's PPO instead (one shared module,
every agent mapped to it by ``policy_mapping_fn``; :func:`run_rllib`, needs the
``.[ray]`` extra): the env options, seed and budget of the config, plus an ``[rllib]``
table (:data:`RLLIB_KEYS`); the folder holds ``config.json`` (the resolved config of
both), ``checkpoint/`` (``flexmas-eval --policy rllib:DIR`` evaluates it),
``progress.json`` and ``evaluation.json`` (the same document as above). Ray is
imported only then; without Ray installed ``--backend rllib`` exits 2.

Exit status: 0 done; 2 a bad option, config key or value, or output folder (one
line on stderr, before any training); 1 a failure at run time; 130 / 143 / 129
interrupted by SIGINT / SIGTERM / SIGHUP (checkpoint saved).
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import platform
import signal
import sys
import threading
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")

from training.config import ALGOS, MODES, ConfigError  # noqa: E402

PROG = "flexmas-train"
#: Network copies of the vector env by default (``DEFAULT_N_ENVS * N`` slots).
DEFAULT_N_ENVS = 64
#: PPO's training defaults (SB3's default network); ``batch_size`` is capped at the rollout.
PPO_DEFAULTS: dict[str, Any] = {"n_steps": 64, "batch_size": 4096, "n_epochs": 4}
#: Keys of the ``[rllib]`` table (``--backend rllib``; the SB3 backend ignores the table):
#: ``variant`` ("batched", default, or "parallel", :mod:`training.rllib_env`),
#: ``num_copies`` (copies of the batched variant; default ``num_envs``),
#: ``num_env_runners`` (default 0: sampling in the driver), ``num_envs_per_env_runner``,
#: ``num_cpus`` (of a local Ray), ``address`` (a Ray cluster to connect to),
#: ``iterations`` (default: ``total_timesteps`` over the agent-steps of one iteration),
#: ``model`` and ``ppo`` (over the ones mapped from ``policy_kwargs`` / ``algo_kwargs``).
RLLIB_KEYS = (
    "variant",
    "num_copies",
    "num_env_runners",
    "num_envs_per_env_runner",
    "num_cpus",
    "address",
    "iterations",
    "model",
    "ppo",
)
#: SB3 PPO keyword -> RLlib ``PPOConfig.training`` keyword (numbers only; schedules stay SB3's).
_PPO_TO_RLLIB = {
    "learning_rate": "lr",
    "gamma": "gamma",
    "gae_lambda": "lambda_",
    "clip_range": "clip_param",
    "ent_coef": "entropy_coeff",
    "vf_coef": "vf_loss_coeff",
    "n_epochs": "num_epochs",
}

__all__ = [
    "ALGOS",
    "MODES",
    "DEFAULT_N_ENVS",
    "PPO_DEFAULTS",
    "make_vec_env",
    "make_training_env",
    "default_algo_kwargs",
    "build_model",
    "run",
    "train",
    "main",
]


def make_vec_env(
    env_kwargs: dict[str, Any],
    n_envs: int = DEFAULT_N_ENVS,
    mode: str = "full",
    mode_options: Mapping[str, Any] | None = None,
):
    """A :class:`training.sb3_vec.VectorEnvVecEnv` of ``n_envs`` copies of the mode env."""
    from flexmas_env.modes import make_mode_env
    from training.sb3_vec import VectorEnvVecEnv

    if mode == "full" and not mode_options:
        return VectorEnvVecEnv(n_envs, **env_kwargs)
    env = make_mode_env(mode, n_envs, "same_step", dict(mode_options or {}), **env_kwargs)
    return VectorEnvVecEnv(env=env)


def default_algo_kwargs(algo: str, num_slots: int, algo_kwargs: dict[str, Any] | None = None):
    """The keyword arguments of the SB3 algorithm: the defaults, then ``algo_kwargs``.

    For PPO, :data:`PPO_DEFAULTS` with ``batch_size`` capped at the rollout size
    ``n_steps * num_slots`` (when ``batch_size`` is not given).
    """
    given = dict(algo_kwargs or {})
    if algo != "ppo":
        return given
    kw = {**PPO_DEFAULTS, **given}
    if "batch_size" not in given:
        kw["batch_size"] = min(PPO_DEFAULTS["batch_size"], int(kw["n_steps"]) * num_slots)
    return kw


def make_training_env(cfg: Mapping[str, Any]):
    """``VecNormalize(VecMonitor(VectorEnvVecEnv(mode env)))`` of a resolved config."""
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    venv = make_vec_env(cfg["env_kwargs"], cfg["num_envs"], cfg["mode"], cfg["mode_options"])
    nz = cfg["normalize"]
    return VecNormalize(
        VecMonitor(venv),
        norm_obs=nz["norm_obs"],
        norm_reward=nz["norm_reward"],
        clip_obs=nz["clip_obs"],
        clip_reward=nz["clip_reward"],
        gamma=float(cfg["algo_kwargs"].get("gamma", 0.99)),
    )


def _algo_kwargs_for_sb3(cfg: Mapping[str, Any]) -> dict[str, Any]:
    from training.config import make_schedule

    kw = dict(cfg["algo_kwargs"])
    for key in ("learning_rate", "clip_range"):
        if key in kw:
            kw[key] = make_schedule(kw[key], f"algo_kwargs.{key}")
    if isinstance(kw.get("train_freq"), list):
        kw["train_freq"] = tuple(kw["train_freq"])
    return kw


def build_model(cfg: Mapping[str, Any], venv: Any, tensorboard_log: str | None = None):
    """A new SB3 model of a resolved config on ``venv`` (``ConfigError`` if SB3 refuses a value)."""
    import torch
    from stable_baselines3 import PPO, SAC

    from training.policy import translate_policy_kwargs

    torch.set_num_threads(1)
    cls = {"ppo": PPO, "sac": SAC}[cfg["algo"]]
    try:
        model = cls(
            "MlpPolicy",
            venv,
            seed=cfg["seed"],
            verbose=cfg["output"]["verbose"],
            device="cpu",
            tensorboard_log=tensorboard_log,
            policy_kwargs=translate_policy_kwargs(cfg["policy_kwargs"]) or None,
            **_algo_kwargs_for_sb3(cfg),
        )
    except (TypeError, ValueError, AssertionError) as exc:
        msg = str(exc).splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ConfigError(f"{cfg['algo'].upper()} refused the config: {msg}") from None
    init_flag_bias(model, cfg.get("policy_init", {}).get("flag_bias"))
    return model


def init_flag_bias(model: Any, bias: float | None) -> None:
    """Set the initial bias of the flag outputs' means (the last two action entries):
    PPO's ``action_net``, SAC's ``actor.mu`` (then squashed by tanh). None: unchanged."""
    if bias is None:
        return
    import torch

    layer = model.policy.action_net if hasattr(model.policy, "action_net") else model.actor.mu
    with torch.no_grad():
        layer.bias[-2:] = float(bias)


# ------------------------------------------------------------------------- signals
class _Signals:
    """SIGINT/SIGTERM/SIGHUP for the whole command: the first one asks the run to stop at
    the next safe point (``requested``: the flag the callbacks and the run read), a second
    one raises KeyboardInterrupt at once.

    Nothing is raised on the first signal, whatever the phase: before the run folder
    exists the command stops after its checks (nothing written), while the model is
    built or trained the run stops at the next env step and saves a checkpoint, in the
    final evaluation it stops at the next env step (the trained model is saved). The
    message is written with ``os.write`` (a ``print`` from a handler can hit the stream
    in the middle of another write: "reentrant call").
    """

    _SAY = {
        "setup": "stopping before the run starts",
        "run": "stopping at the next step and saving a checkpoint",
        "final": "stopping the final evaluation (the trained model is saved)",
    }

    def __init__(self) -> None:
        self.signum: int | None = None
        self.last: int | None = None
        self.phase = "setup"

    @property
    def requested(self) -> bool:
        return self.signum is not None

    def __call__(self, signum: int, frame: Any) -> None:
        self.last = signum
        if self.requested:
            raise KeyboardInterrupt(signum)
        self.signum = signum
        what = self._SAY.get(self.phase)
        if what:
            name = signal.Signals(signum).name
            line = f"{PROG}: {name}: {what} (send it again to stop at once)\n"
            with contextlib.suppress(OSError):
                os.write(2, line.encode())


@contextlib.contextmanager
def _handle_signals(handler: _Signals):
    old: dict[int, Any] = {}
    if threading.current_thread() is threading.main_thread():
        for name in ("SIGINT", "SIGTERM", "SIGHUP"):
            sig = getattr(signal, name, None)
            if sig is None:
                continue
            prev = signal.getsignal(sig)
            if prev is signal.SIG_IGN:  # nohup & co.: stay ignored
                continue
            old[sig] = prev
            signal.signal(sig, handler)
    try:
        yield handler
    finally:
        for sig, prev in old.items():
            signal.signal(sig, prev)


class _Interrupted(Exception):
    """The final evaluation saw the stop flag (raised between two env steps)."""


class _StoppablePolicy:
    """A policy that raises :class:`_Interrupted` at its next batched step once a signal
    came (the final evaluation then stops between two env steps); else the policy."""

    def __init__(self, policy: Any, signals: _Signals) -> None:
        self._policy = policy
        self._signals = signals

    def __getattr__(self, name: str) -> Any:
        return getattr(self._policy, name)

    def act(self, observations: Any) -> Any:
        if self._signals.requested:
            raise _Interrupted
        return self._policy.act(observations)


# ----------------------------------------------------------------------------- run
def _versions() -> dict[str, str]:
    import numpy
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
    import numpy as np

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
    signals: _Signals | None = None,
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
        signals = _Signals()
        with _handle_signals(signals):
            return _run(cfg, out, resume, force, argv, log, signals)
    return _run(cfg, out, resume, force, argv, log, signals)


def _run(
    cfg: Mapping[str, Any],
    out: str | Path,
    resume: bool,
    force: bool,
    argv: Sequence[str] | None,
    log: Any,
    signals: _Signals,
) -> RunResult:
    import torch

    from training.callbacks import Checkpoints, HeldOutEval, Progress, StopOnSignal
    from training.evaluation import final_evaluation, plot_learning_curve, truncate_csv
    from training.normalize import ObsNormalizer
    from training.policy import TrainedPolicy
    from training.run_dir import RunDir, RunDirError, write_json

    torch.set_num_threads(1)
    say = log if log is not None else (lambda *a: None)
    rd = RunDir(out)
    _check_features(cfg)
    rd.prepare(force=force, resume=resume)
    signals.phase = "run"
    state = rd.read_state() if resume else {}
    total = int(cfg["total_timesteps"])
    title = f"{cfg['algo'].upper()} / {cfg['mode']} ({rd.path.name})"

    def interrupted(n: int, message: str, **fields: Any) -> RunResult:
        signum = int(signals.signum or signal.SIGINT)
        name = signal.Signals(signum).name
        rd.write_state(status="interrupted", num_timesteps=n, signal=name, **fields)
        return RunResult("interrupted", 128 + signum, n, rd.path, signum, message)

    try:
        n_state = _count(state.get("num_timesteps"))
        trained = resume and rd.model.is_file() and n_state >= total
        if trained and rd.evaluation.is_file():
            say(
                f"{PROG}: {rd.path}: the run is complete ({n_state} of {total} agent-steps); "
                "nothing to resume"
            )
            return RunResult("complete", 0, n_state, rd.path)
        ckpt = None
        if resume and not trained:
            try:
                ckpt = rd.latest_checkpoint()
            except RunDirError as exc:
                raise RunDirError(f"--resume: {exc}") from None
        done = int(ckpt["num_timesteps"]) if ckpt else 0
        wall0 = _seconds(state.get("train_wall_time")) if ckpt else 0.0
        if not trained:
            try:
                venv = make_training_env(cfg)
                tb = str(rd.tensorboard) if cfg["output"]["tensorboard"] else None
                if ckpt:
                    model = _load_checkpoint(cfg, ckpt, venv, tb)
                else:
                    model = build_model(cfg, venv, tb)
            except (ConfigError, RunDirError):
                if not resume:
                    rd.discard_if_empty()
                raise
        if not resume:
            rd.write_config(dict(cfg))
        rd.write_state(
            status="running",
            total_timesteps=total,
            num_timesteps=n_state if trained else done,
            resumed_from=done if resume else None,
            argv=list(argv) if argv is not None else None,
            versions=_versions(),
            **({} if resume else {"started_at": _now()}),
        )
        if not trained:
            if ckpt:
                if ckpt.get("note"):
                    print(f"{PROG}: note: {ckpt['note']}", file=sys.stderr, flush=True)
                model.set_random_seed(_resume_seed(cfg["seed"], done))
                for p in (rd.progress, rd.evaluations):
                    truncate_csv(p, done)
                say(f"{PROG}: resuming {rd.path} at {done} of {total} agent-steps")
            elif resume:
                for p in (rd.progress, rd.evaluations):
                    p.unlink(missing_ok=True)
                say(f"{PROG}: {rd.path} has no checkpoint; starting it over")
            n_slots = venv.num_envs
            interval = (
                int(cfg["algo_kwargs"]["n_steps"]) * n_slots
                if cfg["algo"] == "ppo"
                else 64 * n_slots
            )
            callbacks = [
                StopOnSignal(signals),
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
                        flag=signals,
                        wall_offset=wall0,
                        best=_best(state) if ckpt else -math.inf,
                    )
                )
            say(
                f"{PROG}: {cfg['algo'].upper()} mode {cfg['mode']}, {n_slots} slots "
                f"({cfg['num_envs']} copies x {n_slots // cfg['num_envs']} agents), "
                f"{total} agent-steps -> {rd.path}"
            )
            t0 = time.perf_counter()
            remaining = max(0, total - int(model.num_timesteps))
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
                    model,
                    venv,
                    keep=cfg["checkpoint"]["keep"],
                    replay_buffer=cfg["algo"] == "sac",
                )
                plot_learning_curve(rd.progress, rd.evaluations, rd.curve, title)
                venv.close()
                return interrupted(
                    n,
                    f"interrupted at {n} of {total} agent-steps; checkpoint in "
                    f"{rd.checkpoints} (continue with --resume --out {rd.path})",
                    train_wall_time=wall,
                )
            signals.phase = "final"
            rd.save_model(model, venv, rd.model)
            rd.save_checkpoint(model, venv, keep=cfg["checkpoint"]["keep"], replay_buffer=False)
            rd.write_state(status="trained", num_timesteps=n, train_wall_time=wall)
            plot_learning_curve(rd.progress, rd.evaluations, rd.curve, title)
            normalizer = ObsNormalizer.from_vec_normalize(venv)
            policy = TrainedPolicy(model, dict(cfg), normalizer)
            venv.close()
        else:
            from training.policy import load_trained

            signals.phase = "final"
            try:
                policy = load_trained(rd.path)
            except ValueError as exc:
                raise RunDirError(f"--resume: {str(exc).splitlines()[0]}") from None
            n = n_state
        if cfg["final_eval"]["seeds"]:
            say(f"{PROG}: evaluating on seeds {_seed_text(cfg['final_eval']['seeds'])}")
            try:
                if signals.requested:
                    raise _Interrupted
                doc = final_evaluation(_StoppablePolicy(policy, signals), cfg)
            except _Interrupted:
                return interrupted(
                    n,
                    f"interrupted in the final evaluation; the trained model is saved "
                    f"({rd.model}; --resume --out {rd.path} runs the evaluation)",
                )
            doc["num_timesteps"] = n
            write_json(rd.evaluation, doc)
            say(f"{PROG}: mean return per agent {doc['mean_return']:.6g} -> {rd.evaluation}")
        signals.phase = "done"
        rd.write_state(status="finished", num_timesteps=n, finished_at=_now())
        say(f"{PROG}: saved {rd.model}")
        return RunResult("finished", 0, n, rd.path)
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

    from training.normalize import load_stats, restore
    from training.run_dir import load_replay_buffer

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
    import zipfile

    from training.run_dir import RunDirError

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
    import datetime as _dt

    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


# ----------------------------------------------------------------- Python API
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
        The control mode (:mod:`flexmas_env.modes`).
    config : mapping, optional
        Further config keys (:mod:`training.config`), under the arguments above.
        Without it the final evaluation is off (``final_eval.seeds = []``) and the
        TensorBoard log too.

    Raises
    ------
    ValueError
        A bad argument (:class:`~training.config.ConfigError`) or output folder.
    RuntimeError
        The run was interrupted (the checkpoint is saved).
    """
    from training.config import merge, resolve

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


# ------------------------------------------------------------------------- CLI
class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (exit 2)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message}\n")


def _positive_int(text: str) -> int:
    try:
        v = int(text.replace("_", ""))
    except ValueError:
        v = None
    if v is None:
        try:
            f = float(text)
            v = int(f) if f.is_integer() else None
        except ValueError:
            v = None
    if v is None or v < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text!r}")
    return v


def _nonneg_int(text: str) -> int:
    if text.strip() == "0":
        return 0
    try:
        return _positive_int(text)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {text!r}") from None


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog=PROG,
        description="Train a parameter-shared PPO or SAC policy on flexmas_env.",
        epilog="Exit status: 0 done, 2 bad option/config/output folder (before training), "
        "1 failure, 128+N interrupted by signal N (checkpoint saved; continue with --resume).",
    )
    p.add_argument("--config", metavar="FILE", help="TOML config (training/configs/*.toml)")
    p.add_argument("--out", metavar="DIR", help="output folder (default runs/<algo>_<mode>)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out")
    p.add_argument(
        "--force",
        action="store_true",
        help="replace a previous run in --out (only a folder flexmas-train marked: only what "
        "a run writes is removed)",
    )
    p.add_argument(
        "--backend",
        choices=("sb3", "rllib"),
        default="sb3",
        help="sb3 (default) or rllib: RLlib's PPO with one shared module, the config's "
        "[rllib] table (num_env_runners, ...); needs the .[ray] extra",
    )
    p.add_argument("--algo", choices=ALGOS)
    p.add_argument("--mode", choices=MODES)
    p.add_argument(
        "--num-envs",
        "--n-envs",
        dest="num_envs",
        type=_positive_int,
        metavar="B",
        help="network copies in the batched engine (B * N SB3 slots)",
    )
    p.add_argument("--seed", type=_nonneg_int, help="training seed (copy k starts from seed + k)")
    p.add_argument(
        "--timesteps", type=_positive_int, metavar="N", help="total budget in agent-steps"
    )
    p.add_argument("--horizon", type=float, metavar="S", help="env_kwargs.horizon [s]")
    p.add_argument("--frame-skip", type=_positive_int, metavar="K", help="env_kwargs.frame_skip")
    p.add_argument("--checkpoint-every", type=_nonneg_int, metavar="N", help="agent-steps")
    p.add_argument("--eval-every", type=_nonneg_int, metavar="N", help="agent-steps (0: off)")
    p.add_argument(
        "--progress-bar",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="SB3's progress bar (tqdm + rich)",
    )
    p.add_argument("--verbose", type=int, choices=(0, 1, 2), help="SB3's verbosity")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="any config key, dotted (e.g. algo_kwargs.learning_rate=1e-4); VALUE is TOML",
    )
    p.add_argument("--print-config", action="store_true", help="print the resolved config, exit")
    return p


_CONFIG_OPTIONS = (
    "config",
    "algo",
    "mode",
    "num_envs",
    "seed",
    "timesteps",
    "horizon",
    "frame_skip",
    "checkpoint_every",
    "eval_every",
    "set",
)


def configure(args: argparse.Namespace) -> dict[str, Any]:
    """The resolved config of the command line (``ConfigError`` on a bad key or value)."""
    return _configure(args)[0]


def _configure(args: argparse.Namespace) -> tuple[dict[str, Any], dict[str, Any]]:
    """The resolved config and the ``[rllib]`` table (unchecked) of the command line.

    With ``--backend rllib`` the ``algo_kwargs`` are not SB3's to check (SB3 need not be
    installed): only the keys :func:`rllib_config` maps are accepted.
    """
    from training.config import apply_override, load_toml, parse_override, resolve

    cfg: dict[str, Any] = load_toml(args.config) if args.config else {}
    cli: list[tuple[list[str], Any]] = []
    for dest, key in (
        ("algo", ["algo"]),
        ("mode", ["mode"]),
        ("num_envs", ["num_envs"]),
        ("seed", ["seed"]),
        ("timesteps", ["total_timesteps"]),
        ("horizon", ["env_kwargs", "horizon"]),
        ("frame_skip", ["env_kwargs", "frame_skip"]),
        ("checkpoint_every", ["checkpoint", "every"]),
        ("eval_every", ["eval", "every"]),
        ("progress_bar", ["output", "progress_bar"]),
        ("verbose", ["output", "verbose"]),
    ):
        val = getattr(args, dest)
        if val is not None:
            cli.append((key, val))
    cli += [parse_override(s) for s in args.set]
    for key, val in cli:
        apply_override(cfg, key, val)
    rllib = cfg.pop("rllib", {})
    if not isinstance(rllib, Mapping):
        raise ConfigError(f"rllib: must be a table, got {type(rllib).__name__}")
    if getattr(args, "backend", "sb3") != "rllib":
        return resolve(cfg), dict(rllib)
    ak = cfg.pop("algo_kwargs", {})
    if not isinstance(ak, Mapping):
        raise ConfigError("algo_kwargs: must be a table")
    from training.config import check_algo_option

    known = {*_PPO_TO_RLLIB, "n_steps", "batch_size"}
    for key, val in ak.items():
        if key not in known:
            raise ConfigError(
                f"algo_kwargs.{key}: --backend rllib maps only {sorted(known)}; set RLlib's "
                "PPO options in [rllib.ppo]"
            )
        if not isinstance(val, (int, float)) or isinstance(val, bool):
            raise ConfigError(f"algo_kwargs.{key}: --backend rllib takes a number, got {val!r}")
    ak = {key: check_algo_option("ppo", key, val) for key, val in ak.items()}
    out = resolve(cfg)  # its algo_kwargs are empty here: SB3 is not needed
    out["algo_kwargs"] = {**PPO_DEFAULTS, **ak}
    return out, dict(rllib)


# ----------------------------------------------------------------- RLlib backend
def rllib_config(cfg: Mapping[str, Any], table: Mapping[str, Any]) -> tuple[dict[str, Any], int]:
    """``(train_rllib config, iterations)`` of a resolved config and its ``[rllib]`` table.

    The env is ``env_kwargs`` (plain data) in the ``batched`` variant with ``num_envs``
    copies (``rllib.num_copies``); one iteration samples ``algo_kwargs.n_steps`` steps
    of that env (``n_steps * B * N`` agent-steps, SB3's rollout), minibatches of
    about ``batch_size`` agent-steps (in env steps, capped), ``n_epochs``; the numeric
    PPO settings are mapped by :data:`_PPO_TO_RLLIB`, ``policy_kwargs.net_arch`` (a list
    of ints) and ``activation_fn`` to the model. ``iterations`` defaults to ``total_timesteps``
    over one iteration's agent-steps (at least 1).

    Raises
    ------
    ConfigError
        A bad key or value (naming it).
    """
    import flexmas_env
    from flexmas_env.plain import env_kwargs_from_data

    unknown = sorted(set(table) - set(RLLIB_KEYS))
    if unknown:
        raise ConfigError(f"rllib: unknown key(s) {unknown}; allowed: {list(RLLIB_KEYS)}")
    if cfg["algo"] != "ppo":
        raise ConfigError(f"algo: --backend rllib trains PPO only, got {cfg['algo']!r}")
    if cfg["mode"] != "full":
        raise ConfigError(f"mode: --backend rllib trains mode 'full' only, got {cfg['mode']!r}")
    variant = table.get("variant", "batched")
    env: dict[str, Any] = {**cfg["env_kwargs"], "variant": variant}
    copies = 1
    if variant == "batched":
        copies = table.get("num_copies", cfg["num_envs"])
        env["num_copies"] = copies
    elif "num_copies" in table:
        raise ConfigError("rllib.num_copies: only the 'batched' variant takes it")
    ak = dict(cfg["algo_kwargs"])
    try:
        n_agents = len(
            flexmas_env.parallel_env(**env_kwargs_from_data(cfg["env_kwargs"])).possible_agents
        )
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"env_kwargs: {exc}") from None
    n_steps = int(ak.get("n_steps", PPO_DEFAULTS["n_steps"]))
    per_iter = n_steps * int(copies if isinstance(copies, int) else 1) * n_agents
    ppo: dict[str, Any] = {
        "train_batch_size_per_learner": n_steps,
        # RLlib counts both in steps of the (batched) env: B * N agent-steps each
        "minibatch_size": max(
            1,
            min(
                n_steps,
                int(ak.get("batch_size", PPO_DEFAULTS["batch_size"])) * n_steps // max(1, per_iter),
            ),
        ),
    }
    for sb3_key, rl_key in _PPO_TO_RLLIB.items():
        v = ak.get(sb3_key)
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            ppo[rl_key] = int(v) if rl_key == "num_epochs" else float(v)
    ppo.update(table.get("ppo", {}))
    model: dict[str, Any] = {}
    pk = cfg["policy_kwargs"]
    arch = pk.get("net_arch")
    if isinstance(arch, list) and arch and all(isinstance(h, int) for h in arch):
        model["fcnet_hiddens"] = list(arch)
    if isinstance(pk.get("activation_fn"), str):
        model["fcnet_activation"] = pk["activation_fn"]
    model.update(table.get("model", {}))
    out: dict[str, Any] = {"env": env, "seed": cfg["seed"], "ppo": ppo}
    if model:
        out["model"] = model
    for key in ("num_env_runners", "num_envs_per_env_runner", "num_cpus"):
        if key in table:
            out[key] = table[key]
    iterations = table.get("iterations")
    if iterations is None:
        iterations = max(1, math.ceil(int(cfg["total_timesteps"]) / max(1, per_iter)))
    if not isinstance(iterations, int) or isinstance(iterations, bool) or iterations < 1:
        raise ConfigError(f"rllib.iterations: must be an integer >= 1, got {iterations!r}")
    address = table.get("address")
    if address is not None and (not isinstance(address, str) or not address.strip()):
        raise ConfigError(f"rllib.address: must be a Ray address string, got {address!r}")
    from training.rllib_train import resolve_rllib_config

    try:
        resolved = resolve_rllib_config(out)
    except ValueError as exc:
        raise ConfigError(f"rllib: {exc}") from None
    return resolved, iterations


class _RLlibEvalPolicy:
    """An RLlib policy with what :func:`training.evaluation.final_evaluation` reads."""

    algo = "ppo"
    mode = "full"
    mode_options: dict[str, Any] = {}

    def __init__(self, policy: Any, env_kwargs: Mapping[str, Any]) -> None:
        import flexmas_env

        self.policy = policy
        self.env_kwargs = dict(env_kwargs)
        env = flexmas_env.parallel_env(**self._kwargs({}))
        self.frame_skip = int(env.frame_skip) if hasattr(env, "frame_skip") else None
        self.sample_time = float(env.sample_time)
        env.close()

    def _kwargs(self, over: Mapping[str, Any]) -> dict[str, Any]:
        from flexmas_env.plain import env_kwargs_from_data

        return env_kwargs_from_data({**self.env_kwargs, **over})

    def make_vector_env(self, num_envs: int, autoreset_mode: str, **over: Any) -> Any:
        import flexmas_env

        return flexmas_env.vector_env(
            num_envs=num_envs, autoreset_mode=autoreset_mode, **self._kwargs(over)
        )

    def check_env(self, env: Any) -> None:
        """Nothing to check: the module was trained on these env options."""

    def reset_batch(self, batch_size: int, seeds: Any = None) -> None:
        self.policy.reset_batch(batch_size, seeds)

    def act(self, observations: Any) -> Any:
        return self.policy.act(observations)


def run_rllib(
    cfg: Mapping[str, Any],
    table: Mapping[str, Any],
    out: str | Path,
    *,
    force: bool = False,
    log: Any = None,
) -> Path:
    """Train with RLlib (``--backend rllib``) into ``out``; returns the checkpoint folder.

    ``out/config.json`` is :func:`training.rllib_train.train_rllib`'s record with the
    resolved flexmas-train config (``train_config``), the ``[rllib]`` table and
    ``backend: "rllib"`` added; ``out/evaluation.json`` is
    :func:`training.evaluation.final_evaluation` of the trained module on
    ``final_eval.seeds`` (none when empty).
    """
    import json

    from training.evaluation import final_evaluation
    from training.rllib_train import CONFIG_FILE, load_rllib_policy, train_rllib
    from training.run_dir import RunDir, write_json

    say = log if log is not None else (lambda *a: None)
    resolved, iterations = rllib_config(cfg, table)
    rd = RunDir(out)
    rd.prepare(force=force)
    import ray

    address = table.get("address")
    started = False
    if address and not ray.is_initialized():
        ray.init(address=address, configure_logging=False, log_to_driver=False)
        started = True
    try:
        say(f"{PROG}: RLlib PPO, {iterations} iteration(s), env {resolved['env']}")
        ckpt = train_rllib(resolved, rd.path, iterations)
    finally:
        if started:
            ray.shutdown()
    record_path = rd.path / CONFIG_FILE
    record = json.loads(record_path.read_text())
    record.update({"backend": "rllib", "train_config": dict(cfg), "rllib": dict(table)})
    record_path.write_text(json.dumps(record, indent=2) + "\n")
    progress = [
        json.loads(line) for line in (rd.path / "progress.json").read_text().splitlines() if line
    ]
    steps = progress[-1].get("agent_steps") if progress else None
    if cfg["final_eval"]["seeds"]:
        say(f"{PROG}: evaluating on seeds {_seed_text(cfg['final_eval']['seeds'])}")
        policy = _RLlibEvalPolicy(load_rllib_policy(rd.path), cfg["env_kwargs"])
        doc = final_evaluation(policy, cfg)
        doc["num_timesteps"] = None if steps is None else int(steps)
        doc["backend"] = "rllib"
        write_json(rd.evaluation, doc)
        say(f"{PROG}: mean return per agent {doc['mean_return']:.6g} -> {rd.evaluation}")
    return ckpt


def _main(argv: list[str]) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help (0) or a bad option (2, one line on stderr)
        return int(exc.code or 0)

    def fail(msg: str) -> int:
        print(f"{PROG}: error: {msg}", file=sys.stderr)
        return 2

    if args.backend == "rllib":
        return _main_rllib(args, fail)
    signals = _Signals()
    with _handle_signals(signals):
        try:
            return _main_sb3(args, argv, fail, signals)
        except KeyboardInterrupt:  # a second signal before the run started
            signum = int(signals.last or signal.SIGINT)
            print(f"{PROG}: interrupted before the run started", file=sys.stderr)
            return 128 + signum


def _main_sb3(args: argparse.Namespace, argv: list[str], fail: Any, signals: _Signals) -> int:
    from training.run_dir import RunDirError

    try:
        if args.resume:
            given = [o for o in _CONFIG_OPTIONS if getattr(args, o) not in (None, [], False)]
            if given:
                opt = "--" + given[0].replace("_", "-")
                return fail(f"--resume continues the run with its saved config; drop {opt}")
            if not args.out:
                return fail("--resume needs --out DIR (the run to continue)")
            from training.config import resolve
            from training.policy import read_config

            try:
                saved = read_config(args.out)
            except ValueError as exc:
                return fail(f"--resume: {exc}")
            output = saved.setdefault("output", {})
            if isinstance(output, dict):
                if args.progress_bar is not None:
                    output["progress_bar"] = args.progress_bar
                if args.verbose is not None:
                    output["verbose"] = args.verbose
            try:
                cfg = resolve(saved)
            except ConfigError as exc:
                where = Path(args.out) / "config.json"
                return fail(f"--resume: {where}: {str(exc).splitlines()[0]}")
        else:
            cfg = configure(args)
        if args.print_config:
            import json

            print(json.dumps(cfg, indent=2))
            return 0
        out = args.out or f"runs/{cfg['algo']}_{cfg['mode'].replace('-', '_')}"
        try:  # before the run folder is made: a run that cannot fit is one line
            from flexmas_env.memory import check_memory, estimate_memory

            ak, fe = cfg["algo_kwargs"], cfg["final_eval"]
            size = ak.get("n_steps" if cfg["algo"] == "ppo" else "buffer_size")
            check_memory(
                estimate_memory(
                    cfg["env_kwargs"], cfg["num_envs"], learner=cfg["algo"], learner_size=size
                ),
                estimate_memory(
                    {**cfg["env_kwargs"], **fe["env_kwargs"]},
                    recorded_copies=min(fe["batch"], len(fe["seeds"])),
                ),
            )
        except ValueError as exc:
            return fail(str(exc))
        if signals.requested:  # during the checks: nothing was written
            print(f"{PROG}: interrupted before the run started; nothing written", file=sys.stderr)
            return 128 + int(signals.signum)
        verbose = cfg["output"]["verbose"]
        res = run(
            cfg,
            out,
            resume=args.resume,
            force=args.force,
            argv=[PROG, *argv],
            log=(lambda m: print(m, flush=True)) if verbose else None,
            signals=signals,
        )
    except (ConfigError, RunDirError) as exc:
        return fail(str(exc).splitlines()[0])
    if res.status == "interrupted":
        print(f"{PROG}: {res.message or 'interrupted'}", file=sys.stderr, flush=True)
    elif not verbose:
        print(f"{PROG}: {res.status}: {Path(out) / 'model.zip'}", flush=True)
    return res.code


def _main_rllib(args: argparse.Namespace, fail: Any) -> int:
    import importlib.util

    from training.run_dir import RunDirError

    if importlib.util.find_spec("ray") is None:
        return fail(
            "--backend rllib needs Ray, which is not installed here (pip install -e '.[ray]' "
            "in a virtualenv of its own, as `make test-ray` builds .venv-ray)"
        )
    if args.resume:
        return fail("--resume: an RLlib run cannot be resumed; train again with --force")
    try:
        cfg, table = _configure(args)
        resolved, iterations = rllib_config(cfg, table)
        if args.print_config:
            import json

            print(
                json.dumps(
                    {**cfg, "rllib": {**table, "resolved": resolved, "iterations": iterations}},
                    indent=2,
                )
            )
            return 0
        out = args.out or "runs/ppo_rllib"
        verbose = cfg["output"]["verbose"]
        ckpt = run_rllib(
            cfg,
            table,
            out,
            force=args.force,
            log=(lambda m: print(m, flush=True)) if verbose else None,
        )
    except (ConfigError, RunDirError) as exc:
        return fail(str(exc).splitlines()[0])
    except KeyboardInterrupt:
        print(
            f"{PROG}: interrupted (an RLlib run keeps no checkpoint before its end)",
            file=sys.stderr,
        )
        return 130
    print(f"{PROG}: finished: {ckpt}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """The ``flexmas-train`` command; returns the exit status."""
    return _main(list(sys.argv[1:] if argv is None else argv))


if __name__ == "__main__":
    raise SystemExit(main())
