"""``flexmas-train``: train a parameter-shared SB3 policy (PPO or SAC) on flexmas_env.

Usage (``python -m training.train`` is the same command)::

    flexmas-train --config training/configs/ppo_trigger.toml --out runs/ppo_trigger
    flexmas-train --algo ppo --mode full --timesteps 200000 --num-envs 16 --out runs/ppo
    flexmas-train --resume --out runs/ppo_trigger          # after Ctrl-C / SIGTERM
    flexmas-train --resume --out runs/ppo_trigger --set algo_kwargs.learning_rate=1e-4
    flexmas-train --config training/configs/ppo_full.toml --set algo_kwargs.n_epochs=8 --out DIR

Configuration: :mod:`training.run_config` (a TOML file, ``--config``, holding every env
option, hyperparameter, seed and budget; ``training/configs/`` has one per
experiment). Command-line options override the file (``--set KEY=VALUE`` any key),
and the resolved config is what ``DIR/config.json`` saves. ``--print-config``
shows it and exits.

One policy acts for every agent of every copy (parameter sharing): the env is
:class:`training.sb3_vec.VectorEnvVecEnv` over the mode env
(:func:`flexmas_env.learning.modes.make_mode_env`, ``B = num_envs`` copies in one batched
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

Resume rules: ``--resume --out DIR`` needs the run folder (else "no run folder DIR")
with its ``config.json``; it takes no config option but ``--set algo_kwargs.KEY=VALUE``
for the settings of the updates (:data:`training.run_loop.RESUME_KEYS`: PPO's
``learning_rate``, ``max_grad_norm``, ``clip_range``, ``clip_range_vf``, ``ent_coef``,
``vf_coef``, ``n_epochs``, ``batch_size``, ``target_kl``, ``normalize_advantage``; SAC's
``learning_rate``, ``batch_size``, ``tau``, ``gradient_steps``,
``target_update_interval``), which replace the checkpoint's from there on: the new
values are saved in ``config.json`` and each change in ``run_state.json``
(``changed_on_resume``: the agent-steps it applies from and the values). A run whose
state counts agent-steps done but whose ``checkpoints/`` is gone (removed, emptied) is
refused in one line naming it (exit 2, nothing written): it is never started over
silently; a run that saved no checkpoint yet (0 agent-steps) starts over.

The lock: a run holds ``DIR/flexmas_run.lock`` (an exclusive ``flock``; the file names
the process and host) from before the folder is checked or cleared to its end, and
releases it on every exit (done, refused, failed, interrupted). A second
``flexmas-train`` on the folder (``--resume``, ``--force`` or a new run) is refused in
one line naming the holder's pid and host (exit 2, nothing touched). A lock left by a
killed process (its pid no longer runs on this host) is taken over with a one-line
note; one of another host is not (remove it once that process is gone).

Divergence: when an update leaves the policy's weights NaN or infinite (or torch refuses
the action distribution they give, as ``learning_rate=1e6`` does), the run stops with
one line ``diverged at step N: ...`` (exit 1): ``run_state.json`` says ``failed``, its
``error`` the reason and its ``num_timesteps`` those of the last good checkpoint, which
is kept (the newest periodic checkpoint, or the model as it was before the rollout
whose update diverged, whichever is newer; the diverged model is never saved).
Continue it with other settings: ``--resume --out DIR --set
algo_kwargs.learning_rate=...``.

``--backend rllib`` trains the same config with RLlib's PPO instead (one shared module,
every agent mapped to it by ``policy_mapping_fn``; :func:`run_rllib`, needs the
``.[ray]`` extra): the env options, seed and budget of the config, plus an ``[rllib]``
table (:data:`RLLIB_KEYS`); the folder holds ``config.json`` (the resolved config of
both), ``checkpoint/`` (``flexmas-eval --policy rllib:DIR`` evaluates it),
``progress.json`` and ``evaluation.json`` (the same document as above). Ray is
imported only then; without Ray installed ``--backend rllib`` exits 2.

Exit status: 0 done; 2 a bad option, config key or value, or output folder, or a
folder in use by another flexmas-train (one line on stderr, before any training); 1 a
failure at run time (a diverged run: one line, the last good checkpoint kept); 130 /
143 / 129 interrupted by SIGINT / SIGTERM / SIGHUP (checkpoint saved).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import signal
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")

from baselines.cli import Parser, UsageError, add_env_arguments, handle_signals  # noqa: E402
from flexmas_env.analysis.memory import check_memory, estimate_memory  # noqa: E402
from flexmas_env.learning.decisions import MODES
from training import run_config  # noqa: E402
from training.algo_options import check_algo_option
from training.errors import (
    PROG,  # noqa: E402
    ConfigError,
)
from training.policy import read_config  # noqa: E402
from training.rllib_backend import _PPO_TO_RLLIB, rllib_config, run_rllib  # noqa: E402
from training.run_config import (
    ALGOS,
    PPO_DEFAULTS,
    apply_override,
    load_toml,
    parse_override,
)
from training.run_dir import RunDirError  # noqa: E402
from training.run_loop import RESUME_KEYS, run, signal_handler  # noqa: E402

__all__ = [
    "main",
]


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
    p = Parser(
        prog=PROG,
        see_help=False,
        checked_help=False,
        description="Train a parameter-shared PPO or SAC policy on flexmas_env.",
        epilog="Resume: --resume --out DIR continues the run in DIR from its newest "
        "checkpoint with its saved config; only --set algo_kwargs.KEY=VALUE for the updates' "
        "settings (e.g. learning_rate, max_grad_norm) may change it. A run whose checkpoints/ "
        "is gone is refused, never restarted. Lock: DIR/flexmas_run.lock is held while a "
        "run works in DIR; a second flexmas-train there is refused (pid and host named); "
        "the lock of a killed process is taken over with a note. Failed: a run whose "
        "weights diverge (NaN/inf) stops with one line 'diverged at step N', state "
        "'failed', the last good checkpoint kept: resume it with other settings. "
        "Exit status: 0 done, 2 bad option/config/output folder or folder in use (before "
        "training), 1 failure (diverged), 128+N interrupted by signal N (checkpoint saved; "
        "continue with --resume).",
    )
    p.add_argument("--config", metavar="FILE", help="TOML config (training/configs/*.toml)")
    p.add_argument("--out", metavar="DIR", help="output folder (default runs/<algo>_<mode>)")
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue the run in --out (its config; --set algo_kwargs.KEY=VALUE may change "
        "the updates' settings)",
    )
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
    add_env_arguments(p, ("horizon", "frame_skip"), help_prefix="env_kwargs: ")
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
        return run_config.resolve(cfg), dict(rllib)
    ak = cfg.pop("algo_kwargs", {})
    if not isinstance(ak, Mapping):
        raise ConfigError("algo_kwargs: must be a table")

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
    out = run_config.resolve(cfg)  # its algo_kwargs are empty here: SB3 is not needed
    out["algo_kwargs"] = {**PPO_DEFAULTS, **ak}
    return out, dict(rllib)


def _main(argv: list[str]) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except UsageError as exc:  # a bad option: one line on stderr
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2
    except SystemExit as exc:  # --help (0)
        return int(exc.code or 0)

    def fail(msg: str) -> int:
        print(f"{PROG}: error: {msg}", file=sys.stderr)
        return 2

    if args.backend == "rllib":
        return _main_rllib(args, fail)
    signals = signal_handler()
    with handle_signals(signals):
        try:
            return _main_sb3(args, argv, fail, signals)
        except KeyboardInterrupt:  # a second signal before the run started
            signum = int(signals.last or signal.SIGINT)
            print(f"{PROG}: interrupted before the run started", file=sys.stderr)
            return 128 + signum


def _main_sb3(args: argparse.Namespace, argv: list[str], fail: Any, signals: Any) -> int:

    try:
        if args.resume:
            given = [
                o for o in _CONFIG_OPTIONS if o != "set" and getattr(args, o) not in (None, False)
            ]
            if given:
                opt = "--" + given[0].replace("_", "-")
                return fail(f"--resume continues the run with its saved config; drop {opt}")
            if not args.out:
                return fail("--resume needs --out DIR (the run to continue)")
            problem = _not_a_run(Path(args.out))
            if problem:
                return fail(f"--resume: {problem}")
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
                cfg = run_config.resolve(saved)
            except ConfigError as exc:
                where = Path(args.out) / "config.json"
                return fail(f"--resume: {where}: {str(exc).splitlines()[0]}")
            cfg, changed = _resume_changes(cfg, args.set)
        else:
            cfg, changed = configure(args), {}
        if args.print_config:
            print(json.dumps(cfg, indent=2))
            return 0
        out = args.out or f"runs/{cfg['algo']}_{cfg['mode'].replace('-', '_')}"
        try:  # before the run folder is made: a run that cannot fit is one line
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
            changed=changed,
        )
    except (ConfigError, RunDirError) as exc:
        return fail(str(exc).splitlines()[0])
    if res.status == "interrupted":
        print(f"{PROG}: {res.message or 'interrupted'}", file=sys.stderr, flush=True)
    elif res.status == "failed":
        print(f"{PROG}: error: {res.message}", file=sys.stderr, flush=True)
    elif not verbose:
        print(f"{PROG}: {res.status}: {Path(out) / 'model.zip'}", flush=True)
    return res.code


def _not_a_run(out: Path) -> str | None:
    """Why ``--resume --out`` cannot name a run (one phrase), or None."""
    if out.exists() and not out.is_dir():
        return f"{out} is a file, not a run folder"
    if not out.is_dir():
        return f"no run folder {out}"
    if not (out / "config.json").is_file():
        return f"{out} holds no run (no config.json)"
    return None


def _resume_changes(cfg: dict[str, Any], sets: Sequence[str]) -> tuple[dict[str, Any], dict]:
    """The resolved config of ``--resume --set`` and the ``algo_kwargs`` it changes.

    Only the keys of :data:`training.run_loop.RESUME_KEYS` may be set (``ConfigError``).
    """
    if not sets:
        return cfg, {}
    allowed = RESUME_KEYS[cfg["algo"]]
    new = json.loads(json.dumps(cfg))
    for text in sets:
        key, val = parse_override(text)
        name = ".".join(key)
        if len(key) != 2 or key[0] != "algo_kwargs":
            raise ConfigError(
                f"--resume: only algo_kwargs.KEY can be set ({', '.join(allowed)}), not {name}"
            )
        if key[1] not in allowed:
            raise ConfigError(
                f"--resume: {name} cannot be changed in a run (the checkpoint fixes it); "
                f"only {', '.join(allowed)}"
            )
        apply_override(new, key, val)
    try:
        new = run_config.resolve(new)
    except ConfigError as exc:
        raise ConfigError(f"--resume --set: {str(exc).splitlines()[0]}") from None
    old, ak = cfg["algo_kwargs"], new["algo_kwargs"]
    return new, {k: ak[k] for k in allowed if k in ak and (k not in old or old[k] != ak[k])}


def _main_rllib(args: argparse.Namespace, fail: Any) -> int:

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
