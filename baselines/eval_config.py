"""``flexmas-eval``'s configuration: the parsed arguments checked and resolved into a
:class:`Config` (the env options of every policy, its sampling, the seeds), and the
tasks of a configuration (:func:`plan`). Everything is checked before anything runs."""

from __future__ import annotations

import argparse
import inspect
import json
import math
import os
import re
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from baselines.cli import (
    UsageError,
    critical,
)
from baselines.eval_args import SCENARIO_DESTS, build_parser, build_table1_parser, n_seeds
from baselines.metrics import (
    DEFLECTION_AFTER,
    json_safe,
    scenario_info,
)
from baselines.policies import acts_on_batches, check_policy, native_frame_skip
from baselines.policy_builtins import REFERENCE_FRAME_SKIP, REFERENCE_POLICIES, policy_names_help
from baselines.policy_specs import PolicyError, PolicySpec, parse_policy, unique_labels
from baselines.ray_backend import MISSING, available
from baselines.reports import sample_text
from baselines.settings import (
    DEFAULT_BATCH,
    EVAL_DEFAULTS,
    MANIFEST,
    MAX_PROFILES,
    PROG,
)
from baselines.table1 import TABLE1_TRIGGERS, policy_for, table1_tasks
from baselines.tasks import Task, make_env
from flexmas_env.analysis.memory import MemoryEstimate, check_memory, estimate_memory
from flexmas_env.core.env_config import make_config


@dataclass
class Config:
    """Everything a run needs, validated."""

    policies: list[PolicySpec]
    seeds: list[int]
    env_kwargs: dict[str, Any]
    out: Path | None
    fmt: str
    quiet: bool
    figures: bool
    jobs: int
    profile_every: int
    table1: bool
    argv: list[str]
    notes: list[str] = field(default_factory=list)
    scenario: dict[str, Any] = field(default_factory=dict)
    sampling: str = "native"
    batch: int = DEFAULT_BATCH
    deflection_after: float = DEFLECTION_AFTER
    #: per policy: the sampling block of metrics.json (its env kwargs included)
    policy_sampling: list[dict[str, Any]] = field(default_factory=list)
    #: per policy: whether it acts on a batch
    batched: list[bool] = field(default_factory=list)
    #: Table 1's env kwargs (the reference controllers' sampling) and scenario block
    table1_env_kwargs: dict[str, Any] = field(default_factory=dict)
    table1_scenario: dict[str, Any] = field(default_factory=dict)
    #: ``--backend`` and ``--address``
    backend: str = "local"
    address: str | None = None

    def policy_env_kwargs(self, k: int) -> dict[str, Any]:
        """The env kwargs of policy ``k``'s episodes."""
        if not self.policy_sampling:
            return dict(self.env_kwargs)
        return dict(self.policy_sampling[k]["env_kwargs"])


def _explicit_kwargs(args: argparse.Namespace) -> dict[str, Any]:
    return {k: getattr(args, k) for k in SCENARIO_DESTS if getattr(args, k, None) is not None}


def _merge_env_kwargs(
    explicit: Mapping[str, Any], policies: Sequence[PolicySpec], sampling: str = "common"
) -> tuple[dict[str, Any], list[str]]:
    """Defaults < the SB3 models' config.json env_kwargs < explicit options.

    With ``sampling="native"`` a model's ``frame_skip`` is its own sampling
    (:func:`_sampling`), not a kwarg of the run.
    """
    kwargs = dict(EVAL_DEFAULTS)
    notes: list[str] = []
    from_model: dict[str, tuple[Any, str]] = {}
    for sp in policies:
        for key, val in _model_kwargs(sp, sampling).items():
            if sampling == "native" and key == "frame_skip":
                continue
            if key in explicit or (
                key in ("horizon", "max_cycles")
                and ("horizon" in explicit or "max_cycles" in explicit)
            ):
                continue
            if key in from_model and from_model[key][0] != val:
                other = from_model[key][1]
                opt = "--" + key.replace("_", "-")
                raise UsageError(
                    f"policies {other!r} and {sp.spec!r} were trained with different "
                    f"{key} ({from_model[key][0]!r} vs {val!r}); give {opt} explicitly"
                )
            from_model[key] = (val, sp.spec)
    if from_model:
        kwargs.update({k: v for k, (v, _) in from_model.items()})
        shown = ", ".join(f"{k}={v!r}" for k, (v, _) in sorted(from_model.items()))
        notes.append(f"env kwargs from the models' config.json, applied to every policy: {shown}")
    for sp in policies:
        for key, val in (sp.model_env_kwargs or {}).items():
            if sampling == "native" and key == "frame_skip":
                continue
            if key in explicit and explicit[key] != val:
                notes.append(
                    f"{sp.spec}: trained with {key}={val!r}, evaluated with {explicit[key]!r}"
                )
        if sp.model_env_kwargs is None:  # no config.json: what it was trained with is unknown
            continue
        for key, val in explicit.items():  # an option the run left at the env's default
            if key in sp.model_env_kwargs or key in ("horizon", "max_cycles"):
                continue
            if sampling == "native" and key == "frame_skip":
                continue
            default = _ENV_DEFAULTS.get(key, val)
            if val != default:
                notes.append(
                    f"{sp.spec}: trained with {key}={default!r} (the env's default), "
                    f"evaluated with {val!r}"
                )
    if "horizon" in explicit or "max_cycles" in explicit:
        kwargs.pop("horizon", None)
        kwargs.pop("max_cycles", None)
    kwargs.update(explicit)
    if "horizon" in kwargs and "max_cycles" in kwargs:
        raise UsageError("give --horizon or --max-cycles, not both")
    return kwargs, notes


def _env_defaults() -> dict[str, Any]:
    params = inspect.signature(make_config).parameters
    return {k: p.default for k, p in params.items() if p.default is not inspect.Parameter.empty}


#: The env's defaults (``flexmas_env.core.env_config.make_config``): what a run that did not set
#: an option was trained with.
_ENV_DEFAULTS = _env_defaults()


def _model_kwargs(sp: PolicySpec, sampling: str) -> dict[str, Any]:
    """A model's config.json env_kwargs as the run takes them.

    With native sampling the model's ``frame_skip`` is its own, not the run's: a
    ``max_cycles`` (steps at that frame_skip) becomes the horizon it means in seconds.
    """
    kw = dict(sp.model_env_kwargs or {})
    if sampling == "native" and "max_cycles" in kw and "horizon" not in kw:
        try:
            fs = int(kw.get("frame_skip", 1))
            kw["horizon"] = int(kw.pop("max_cycles")) * float(kw.get("dt", 1e-3)) * fs
        except (TypeError, ValueError):
            pass  # left as it is: the env names the bad value
    return kw


def _sampled_kwargs(
    env_kwargs: Mapping[str, Any], frame_skip: int, run_frame_skip: int, dt: float
) -> dict[str, Any]:
    """``env_kwargs`` at ``frame_skip``, the same horizon in seconds.

    ``--max-cycles N`` counts steps at the run's frame_skip: at another frame_skip it
    becomes the horizon ``N * dt * run_frame_skip`` (seconds).
    """
    out = dict(env_kwargs)
    if frame_skip == run_frame_skip:
        return out
    if frame_skip == 1:
        out.pop("frame_skip", None)  # the env's default
    else:
        out["frame_skip"] = int(frame_skip)
    if "max_cycles" in out:
        out["horizon"] = int(out.pop("max_cycles")) * dt * run_frame_skip
    return out


def _sampling(
    mode: str,
    explicit: Mapping[str, Any],
    env_kwargs: Mapping[str, Any],
    specs: Sequence[PolicySpec],
    dt: float,
) -> tuple[list[tuple[int, int | None, str, dict[str, Any]]], list[str]]:
    """Each policy's frame_skip, native frame_skip, reason (text) and env kwargs; notes."""
    run_fs = int(env_kwargs.get("frame_skip", 1))
    if "frame_skip" in explicit:
        common_why = f"--frame-skip {run_fs}"
    elif any("frame_skip" in (sp.model_env_kwargs or {}) for sp in specs) and mode == "common":
        common_why = "the models' config.json"
    else:
        common_why = "the env's default"
    out = []
    notes: list[str] = []
    for sp in specs:
        nat = native_frame_skip(sp)
        if mode == "common":
            fs = run_fs
            why = f"common (--sampling common): frame_skip {fs} from {common_why}"
            if nat is not None and nat != fs:
                notes.append(
                    f"{sp.spec} runs at frame_skip {fs} ({sample_text(fs * dt)}), not at its "
                    f"{'design' if sp.kind == 'builtin' else 'training'} sampling {nat} "
                    f"({sample_text(nat * dt)}): --sampling common"
                )
        elif nat is not None:
            fs = nat
            why = (
                "native: the reference controller's design rate, every physics step"
                if sp.kind == "builtin"
                else "native: the model's training frame_skip (config.json)"
            )
        else:
            fs = run_fs
            if sp.kind == "sb3":
                why = (
                    f"the run's frame_skip ({common_why}): the model has no config.json, "
                    "so its training sampling is unknown"
                )
            else:
                why = f"the run's frame_skip ({common_why}): no sampling of its own"
        out.append((fs, nat, why, _sampled_kwargs(env_kwargs, fs, run_fs, dt)))
    if mode == "native" and len({o[0] for o in out}) > 1:
        shown = ", ".join(
            f"{sp.spec} frame_skip {o[0]} ({sample_text(o[0] * dt)})"
            for sp, o in zip(specs, out, strict=True)
        )
        notes.append(
            f"each policy runs at its own sampling (--sampling native; --sampling common "
            f"forces one): {shown}"
        )
    if mode == "native" and "frame_skip" in explicit:
        ignored = [sp.spec for sp, o in zip(specs, out, strict=True) if o[0] != run_fs]
        if ignored:
            notes.append(
                f"--frame-skip {run_fs} does not apply to {', '.join(ignored)} "
                "(--sampling native: they run at their own sampling)"
            )
    return out, notes


def _option_text(key: str, val: Any) -> str:
    opt = "--" + key.replace("_", "-")
    if isinstance(val, bool):
        return opt if val else opt.replace("--", "--no-", 1)
    return f"{opt} {val!r}"


#: env kwargs that shape the initial state (named when the first reset fails).
_INITIAL_STATE_KWARGS = ("init_angle", "init_deflection", "param_spread")


def _scenario_error(exc: BaseException, env_kwargs: Mapping[str, Any], when: str) -> UsageError:
    """One line naming the options the env's message names (or, for a failed reset,
    the options that shape the initial state)."""
    msg = " ".join(str(exc).split()) or type(exc).__name__
    named = [k for k in env_kwargs if re.search(rf"\b{re.escape(k)}\b", msg)]
    if not named and when:
        named = [k for k in _INITIAL_STATE_KWARGS if env_kwargs.get(k)]
    opts = ", ".join(_option_text(k, env_kwargs[k]) for k in named)
    return UsageError(f"bad scenario{f' ({opts})' if opts else ''}: {when}{msg}")


def _check_env(env_kwargs: Mapping[str, Any], first_seed: int) -> Any:
    """Build the env and reset it once with the first seed: what it refuses is a UsageError."""
    try:
        env = make_env(env_kwargs)
    except (ValueError, TypeError, ArithmeticError) as exc:
        raise _scenario_error(exc, env_kwargs, "") from None
    try:
        env.reset(seed=first_seed)
    except (ValueError, TypeError, ArithmeticError) as exc:
        env.close()
        raise _scenario_error(
            exc, env_kwargs, f"the env refuses its first reset (seed {first_seed}): "
        ) from None
    return env


def _check_out(out: Path | None) -> None:
    """Refuse an ``--out`` we could not (or must not) replace, before any episode runs."""
    if out is None:
        return
    if out.is_symlink():
        raise UsageError(
            f"--out {out}: a symbolic link (to {os.readlink(out)}); give a real folder, "
            "e.g. the link's target (the output folder is replaced, never a link)"
        )
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out}: exists and is not a directory")
    if out.is_dir():
        try:
            non_empty = any(out.iterdir())
        except OSError as exc:
            raise UsageError(f"--out {out}: cannot read it ({exc.strerror or exc})") from None
        if non_empty and not (out / MANIFEST).is_file():
            raise UsageError(
                f"--out {out}: a non-empty directory that is not a {PROG} output "
                f"(no {MANIFEST}); choose a new or empty directory"
            )
    anc = out.absolute().parent
    while not os.path.lexists(anc):
        anc = anc.parent
    if not anc.is_dir():
        raise UsageError(f"--out {out}: {anc} is not a directory")
    # the only sure test of writability: create (and remove) a folder where ours will go
    try:
        with critical():
            probe = tempfile.mkdtemp(prefix=f".{out.name or 'out'}.probe-", dir=anc)
            os.rmdir(probe)
    except OSError as exc:
        raise UsageError(
            f"--out {out}: cannot create folders in {anc} ({exc.strerror or exc})"
        ) from None


def _check_backend(args: argparse.Namespace) -> None:
    """``--backend ray`` needs Ray (checked without importing it); ``--address`` needs it."""
    if args.address is not None and args.backend != "ray":
        raise UsageError("--address is the Ray cluster of --backend ray; add --backend ray")
    if args.address is not None and not args.address.strip():
        raise UsageError("--address: give the cluster's address, e.g. 10.0.0.1:6379 or auto")
    if args.backend == "ray":
        if args.jobs != 1:
            raise UsageError("--jobs is for --backend local; Ray runs one task per chunk")
        if not available():
            raise UsageError(MISSING)


def _profile_every(args: argparse.Namespace, env: Any) -> int:
    if args.profile_every is not None:
        return int(args.profile_every)
    return max(1, math.ceil(int(env.max_cycles) / MAX_PROFILES))


#: The memory one episode of one policy holds until the run ends (its seed, its task, its
#: metrics and their JSON), measured with tracemalloc: 68 kB (the peak over 1,000 and
#: 2,000 seeds of two policies at 0.002 s, per episode and policy), with a margin of 1.4.
EPISODE_BYTES = 96e3


def episodes_memory(n_episodes: int, n_policies: int) -> MemoryEstimate:
    """What ``n_episodes`` per policy hold besides the engines (:data:`EPISODE_BYTES`)."""
    return MemoryEstimate(
        (
            (
                "episodes",
                float(n_episodes) * n_policies * EPISODE_BYTES,
                f"{n_episodes} x {n_policies} policies",
            ),
        )
    )


def _seed_list(args: argparse.Namespace) -> list[int]:
    """The seeds of the main command, refused beyond ``--max-episodes`` before listing."""
    if args.seeds is not None and (args.seed is not None or args.episodes is not None):
        raise UsageError("give --seeds, or --seed and --episodes, not both")
    limit = int(args.max_episodes)
    if args.seeds is not None:
        n, what = n_seeds(args.seeds), "--seeds"
    else:
        n, what = (args.episodes or 1), "--episodes"
    if n > limit:
        raise UsageError(
            f"{what}: {n} episodes per policy, more than --max-episodes {limit} allows "
            f"(give --max-episodes N to raise the bound)"
        )
    try:
        check_memory(episodes_memory(n, len(getattr(args, "policy", None) or ()) or 1))
    except ValueError as exc:
        raise UsageError(f"{what}: {exc}") from None
    if args.seeds is not None:
        seeds = [s for r in args.seeds for s in r]
        seen: set[int] = set()
        for s in seeds:
            if s in seen:
                raise UsageError(
                    f"--seeds: seed {s} is given twice (its episode would count twice in "
                    "the metrics); give each seed once"
                )
            seen.add(s)
        return seeds
    first = 0 if args.seed is None else args.seed
    return list(range(first, first + n))


def configure(argv: Sequence[str]) -> Config:
    """Parse and validate the arguments of the main command or of ``table1``.

    Everything is checked before anything runs: the options, the seeds (at most
    ``--max-episodes``), the policies (without loading SB3 models), ``--out``,
    the env (built, and reset once with the first seed). The SB3 models are
    loaded last, once everything else has passed: loading one runs the code
    its pickles carry.

    Raises
    ------
    UsageError
        Any bad argument (the message is one line).
    """
    argv = list(argv)
    args, is_table1, seeds, specs = _parse(argv)
    _check_backend(args)
    _check_out(args.out)
    explicit = _explicit_kwargs(args)
    if "horizon" in explicit and "max_cycles" in explicit:
        raise UsageError("give --horizon or --max-cycles, not both")
    mode = args.sampling or ("common" if "frame_skip" in explicit else "native")
    env_kwargs, notes = _merge_env_kwargs(explicit, specs, mode)
    env = _check_env(env_kwargs, seeds[0])
    dt = float(env.dt)
    run_fs = int(env_kwargs.get("frame_skip", 1))
    per_policy, sampling_notes = _sampling(mode, explicit, env_kwargs, specs, dt)
    notes += sampling_notes
    t1_fs = REFERENCE_FRAME_SKIP if mode == "native" else run_fs
    t1_kwargs = _sampled_kwargs(env_kwargs, t1_fs, run_fs, dt)
    checked: dict[str, Any] = {json.dumps(json_safe(env_kwargs), sort_keys=True): env}
    envs: list[Any] = []
    try:
        for kw in [o[3] for o in per_policy] + ([t1_kwargs] if is_table1 or args.table1 else []):
            key = json.dumps(json_safe(kw), sort_keys=True)
            if key not in checked:
                checked[key] = _check_env(kw, seeds[0])
            envs.append(checked[key])
        policy_sampling = _policy_sampling(per_policy, envs, dt)
        t1_env = (
            checked[json.dumps(json_safe(t1_kwargs), sort_keys=True)]
            if (is_table1 or args.table1)
            else None
        )
        cfg = Config(
            policies=specs,
            seeds=seeds,
            env_kwargs=env_kwargs,
            out=args.out,
            fmt=args.format,
            quiet=bool(args.quiet),
            figures=not args.no_figures,
            jobs=int(args.jobs),
            profile_every=_profile_every(args, env),
            table1=is_table1 or bool(getattr(args, "table1", False)),
            argv=[PROG, *argv],
            notes=notes,
            scenario=scenario_info(env, env_kwargs),
            sampling=mode,
            batch=int(args.batch),
            deflection_after=float(getattr(args, "deflection_after", DEFLECTION_AFTER)),
            policy_sampling=policy_sampling,
            batched=[acts_on_batches(sp) for sp in specs],
            table1_env_kwargs=t1_kwargs,
            table1_scenario=scenario_info(t1_env, t1_kwargs) if t1_env is not None else {},
            backend=args.backend,
            address=args.address,
        )
        if cfg.backend == "local":  # a Ray cluster's memory is not this machine's
            _check_memory(cfg)
        # Last, once every other argument has passed: loading an SB3 model runs its pickles.
        for sp, penv in zip(specs, envs, strict=False):
            try:
                check_policy(sp, penv)
            except PolicyError as exc:
                raise UsageError(str(exc)) from None
    finally:
        for e in checked.values():
            e.close()
    return cfg


def _parse(argv: list[str]) -> tuple[argparse.Namespace, bool, list[int], list[PolicySpec]]:
    """``(args, is_table1, seeds, policies)``: the main command's or ``table1``'s arguments
    parsed, then the seeds and the policies checked (in this order; no model loaded).

    Raises
    ------
    UsageError
        Bad seeds, no ``--policy``, or a policy that :func:`parse_policy` refuses.
    """
    is_table1 = bool(argv) and argv[0] == "table1"
    if is_table1:
        args = build_table1_parser().parse_args(argv[1:])
        return args, True, [0 if args.seed is None else args.seed], []
    args = build_parser().parse_args(argv)
    seeds = _seed_list(args)
    if not args.policy:
        raise UsageError(f"give at least one --policy ({policy_names_help()})")
    try:
        specs = unique_labels([parse_policy(s) for s in args.policy])
    except PolicyError as exc:
        raise UsageError(str(exc)) from None
    return args, False, seeds, specs


def _policy_sampling(
    per_policy: Sequence[tuple[Any, ...]], envs: Sequence[Any], dt: float
) -> list[dict[str, Any]]:
    """Each policy's ``sampling`` block of metrics.json (``per_policy``: the
    ``(frame_skip, native_frame_skip, source, env_kwargs)`` of :func:`_sampling`, ``envs``
    the checked env of each)."""
    out = []
    for (fs, nat, why, kw), penv in zip(per_policy, envs, strict=False):
        out.append(
            json_safe(
                {
                    "frame_skip": fs,
                    "dt": dt,
                    "sample_time": float(penv.sample_time),
                    "n_steps": int(penv.max_cycles),
                    "horizon": float(penv.max_cycles * penv.sample_time),
                    "native_frame_skip": nat,
                    "source": why,
                    "env_kwargs": kw,
                }
            )
        )
    return out


def _check_memory(cfg: Config) -> None:
    """Refuse a run whose largest chunk (times the ``--jobs`` running at once) cannot fit
    in the available memory (:func:`flexmas_env.analysis.memory.check_memory`), before any work."""
    tasks, _ = plan(cfg)
    worst = None
    for t in tasks:
        copies = len(t.seeds) if (t.batched and len(t.seeds) > 1) else 1
        est = estimate_memory(t.env_kwargs, copies, recorded_copies=copies)
        if worst is None or est.total > worst[0].total:
            worst = (est, t)
    if worst is None:
        return
    est, task = worst
    at_once = min(cfg.jobs, len(tasks))
    try:
        check_memory(est.times(at_once, "--jobs"))
    except ValueError as exc:
        raise UsageError(f"{task.title}: {exc}") from None


def chunks(seeds: Sequence[int], batch: int) -> list[tuple[int, ...]]:
    """The seeds cut into consecutive chunks of ``batch`` (the last may be shorter)."""
    return [tuple(seeds[i : i + batch]) for i in range(0, len(seeds), batch)]


def _sampling_label(cfg: Config, k: int) -> str:
    st = cfg.policy_sampling[k]
    return f"{cfg.policies[k].spec}, sampled every {sample_text(st['sample_time'])}"


def plan(
    cfg: Config, figures_dir: Path | None = None
) -> tuple[list[Task], dict[tuple[str, str], tuple[Any, ...]]]:
    """The tasks (chunks) of a run, and for each Table 1 entry the key of the task it reads.

    A policy that acts on a batch gets chunks of ``cfg.batch`` seeds, in order; any
    other one chunk per seed (so ``--jobs`` spreads its episodes). The chunk holding
    a policy's first seed draws its figures into ``figures_dir`` (if given) and, when
    the policy is one of Table 1's on Table 1's sampling, gives Table 1 its cell.
    """
    tasks: list[Task] = []
    first = cfg.seeds[0]
    table_src: dict[tuple[str, str], tuple[Any, ...]] = {}
    reuse: dict[str, tuple[Any, ...]] = {}
    for k, sp in enumerate(cfg.policies):
        batched = bool(cfg.batched[k]) if cfg.batched else False
        env_kwargs = cfg.policy_env_kwargs(k)
        in_table = (
            cfg.table1
            and sp.kind == "builtin"
            and sp.spec not in reuse
            and sp.spec in REFERENCE_POLICIES
            and REFERENCE_POLICIES[sp.spec][0] in TABLE1_TRIGGERS
            and env_kwargs == cfg.table1_env_kwargs
        )
        parts = chunks(cfg.seeds, cfg.batch if batched else 1)
        for c, part in enumerate(parts):
            key = ("policy", k, c)
            if in_table and c == 0:
                reuse[sp.spec] = key
            tasks.append(
                Task(
                    key,
                    part,
                    env_kwargs,
                    cfg.profile_every,
                    spec=sp,
                    figures_dir=str(figures_dir) if (c == 0 and figures_dir) else None,
                    figures_name=_sampling_label(cfg, k) if cfg.policy_sampling else None,
                    want_table1=bool(in_table and c == 0),
                    batched=batched,
                    chunk=c,
                    deflection_after=cfg.deflection_after,
                )
            )
    if cfg.table1:
        for variant, trigger in table1_tasks():
            name = policy_for(variant, trigger)
            if name is not None and name in reuse:
                table_src[(variant, trigger)] = reuse[name]
                continue
            key = ("table1", variant, trigger)
            table_src[(variant, trigger)] = key
            tasks.append(
                Task(
                    key,
                    (first,),
                    cfg.table1_env_kwargs or cfg.env_kwargs,
                    cfg.profile_every,
                    controller=(variant, trigger),
                    want_metrics=False,
                    want_table1=True,
                )
            )
    return tasks, table_src
