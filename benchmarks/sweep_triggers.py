"""A trigger-parameter sweep with Ray Tune: events against tracking for the reference controller.

Each trial runs the reference controller (:class:`flexmas_env.reference.PaperETCController`)
with one value of one trigger parameter on a batch of seeds in one vector env
(:func:`flexmas_env.vector_env`, one copy per seed), and reports the events and the
tracking integral. Ray Tune runs the trials (one CPU each) over a grid; a trial that
fails or whose process is killed is reported as such in the table while the others
complete.

Usage (in the Ray virtualenv, ``make test-ray`` builds one: ``.venv-ray``)::

    OMP_NUM_THREADS=1 .venv-ray/bin/python benchmarks/sweep_triggers.py \\
        --trigger paper --param gamma --factors 0.25,0.5,1,2,4,8 --seeds 4 --horizon 20 \\
        --out results/sweep_gamma

    # the omega of etc-39 (the relative threshold), absolute values for both inputs:
    ... --trigger etc-39 --param omega --values 0.05,0.1,0.2,0.3,0.5,0.8

Outputs in ``--out``: ``sweep.md`` (the table, also printed), ``sweep.json`` (every
trial's numbers and the settings) and ``sweep.png`` (events against the tracking
integral, one point per value, the paper's value marked).

What is measured, per trial (means over the seeds and the agents)
-----------------------------------------------------------------
``events_1``, ``events_2``
    Transmissions of input 1 (tip force) and input 2 (hub torque) per agent over the
    episode (the first sample counts, as in the paper's Table 1).
``event_rate``
    ``(events_1 + events_2) / (2 * samples)`` [%].
``iae_alpha1``, ``iae_alpha2``
    ``int_0^T |alpha_m,i| dt`` (trapezoid on the env's samples): the tip-position
    [m s] and angle [rad s] tracking errors of the paper's (26).
``final_alpha2``
    ``|alpha_2,i|`` at the end [rad].
``terminated``
    Copies that ended early (a constraint violation).

The values are either factors of the paper's value of the parameter (``--factors``:
both inputs scaled, their ratio kept) or absolute values set on both inputs
(``--values``). The trigger parameter sets are those of
:mod:`flexmas_env.reference.gains`.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import signal
import sys
import tempfile
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "TRIGGERS",
    "trigger_parameters",
    "run_trial",
    "run_sweep",
    "markdown_table",
    "plot_front",
    "main",
]

#: Sweepable triggers -> (parameter set factory, trigger class name), from flexmas_env.reference.
TRIGGERS = ("paper", "paper-alt", "etc-39", "etc-43")
METRICS = (
    "events_1",
    "events_2",
    "event_rate",
    "iae_alpha1",
    "iae_alpha2",
    "final_alpha2",
    "terminated",
)


def _base_params(trigger: str, n_agents: int):
    from flexmas_env.reference import gains

    table = {
        "paper": gains.paper_trigger_params,
        "paper-alt": gains.paper_alt_trigger_params,
        "etc-39": gains.paper_etc39_params,
        "etc-43": gains.paper_etc43_params,
    }
    if trigger not in table:
        raise ValueError(f"trigger: must be one of {TRIGGERS}, got {trigger!r}")
    return table[trigger](n_agents)


def trigger_parameters(trigger: str) -> tuple[str, ...]:
    """The parameter names of ``trigger``'s parameter set (e.g. ``gamma`` for ``paper``)."""
    return tuple(f.name for f in dataclasses.fields(_base_params(trigger, 1)))


def _make_trigger(trigger: str, param: str, value: float, mode: str, n_agents: int):
    """The trigger object with ``param`` scaled by ``value`` (mode "factor") or set to it."""
    from flexmas_env.reference.triggers import (
        PaperDynamicETC,
        RelativeThresholdETC,
        StaticDecayingETC,
    )

    base = _base_params(trigger, n_agents)
    names = trigger_parameters(trigger)
    if param not in names:
        raise ValueError(f"param: {trigger!r} has the parameters {list(names)}, got {param!r}")
    old = np.asarray(getattr(base, param), dtype=float)
    new = old * value if mode == "factor" else np.full_like(old, value)
    params = dataclasses.replace(base, **{param: new})
    cls = {
        "paper": PaperDynamicETC,
        "paper-alt": PaperDynamicETC,
        "etc-39": RelativeThresholdETC,
        "etc-43": StaticDecayingETC,
    }[trigger]
    return cls(params), np.asarray(getattr(params, param))[0].tolist()


def run_trial(config: Mapping[str, Any]) -> dict[str, Any]:
    """One trial without Ray: the reference controller on one vector env of ``len(seeds)`` copies.

    ``config``: ``trigger``, ``param``, ``value``, ``mode`` (``"factor"`` or ``"value"``),
    ``seeds`` (list of int), ``env`` (plain data of :mod:`flexmas_env.core.plain_data`),
    ``variant`` (``"faithful"`` or ``"practical"``). Returns the metrics (module docstring).
    """
    import flexmas_env
    from flexmas_env.core.plain_data import env_kwargs_from_data
    from flexmas_env.reference import PaperETCController

    seeds = [int(s) for s in config["seeds"]]
    kwargs = env_kwargs_from_data(dict(config.get("env", {})))
    venv = flexmas_env.vector_env(num_envs=len(seeds), autoreset_mode="next_step", **kwargs)
    B, N = venv.num_envs, venv.n_agents
    trig, per_input = _make_trigger(
        config["trigger"], config["param"], float(config["value"]), config["mode"], N
    )
    ctl = PaperETCController(venv, trigger=trig, variant=config.get("variant", "faithful"))
    t0 = time.perf_counter()
    obs, info = venv.reset_arrays(seed=seeds)
    ctl.reset_batch(B)
    dt = venv.sample_time
    T = venv.max_cycles
    active = np.ones(B, dtype=bool)
    events = np.zeros((B, N, 2))
    iae = np.zeros((B, N, 2))
    samples = np.zeros(B)
    last = np.abs(np.asarray(info["alpha"], dtype=float))
    final = last.copy()
    idle = np.array([0.0, 0.0, -1.0, -1.0], dtype=np.float32)
    for _ in range(T):
        act = np.asarray(ctl.act(obs), dtype=np.float32)
        if not active.all():
            act = act.copy()
            act[~active] = idle
        obs, _, term, trunc, info = venv.step_arrays(act)
        a = np.abs(np.asarray(info["alpha"], dtype=float))
        m = active[:, None, None]
        events += np.where(m, info["triggered"], 0)
        iae += np.where(m, 0.5 * (a + last) * dt, 0.0)
        final = np.where(m, a, final)
        samples += active
        last = a
        active &= ~(term | trunc)
        if not active.any():
            break
    terminated = int(np.sum(samples < T))
    ev = events.mean(axis=(0, 1))
    out = {
        "events_1": float(ev[0]),
        "events_2": float(ev[1]),
        "event_rate": float(100.0 * events.sum() / (2 * N * samples.sum())),
        "iae_alpha1": float(iae[..., 0].mean()),
        "iae_alpha2": float(iae[..., 1].mean()),
        "final_alpha2": float(final[..., 1].mean()),
        "terminated": terminated,
        "per_input": per_input,
        "copies": B,
        "samples": int(T),
        "seconds": time.perf_counter() - t0,
    }
    venv.close()
    return out


def _tune_trial(config: dict[str, Any]) -> None:
    """The Tune trainable: :func:`run_trial`, with a test hook that kills the process."""
    from ray import tune

    if float(config["value"]) in config.get("kill_values", ()):  # tests: a process that dies
        os.kill(os.getpid(), signal.SIGKILL)
    tune.report(run_trial(config))


def run_sweep(
    trigger: str,
    param: str,
    values: Sequence[float],
    *,
    mode: str = "factor",
    seeds: Sequence[int] = (0, 1, 2, 3),
    env: Mapping[str, Any] | None = None,
    variant: str = "faithful",
    num_cpus: int | None = None,
    kill: Sequence[float] = (),
    storage: str | Path | None = None,
) -> list[dict[str, Any]]:
    """Run the grid with Ray Tune; one row per value, in the order of ``values``.

    A row holds ``value``, ``per_input`` (the parameter per input), ``status``
    (``"ok"`` or ``"error: ..."``) and the metrics (None where the trial failed).
    ``kill`` lists values whose trial process kills itself (for tests). Starts a
    local Ray with ``num_cpus`` (default: all) unless one runs, and stops it after.
    """
    import ray
    from ray import tune

    if mode not in ("factor", "value"):
        raise ValueError(f"mode: must be 'factor' or 'value', got {mode!r}")
    values = [float(v) for v in values]
    if not values or len(set(values)) != len(values):
        raise ValueError(f"values: need distinct values, got {values}")
    if not all(math.isfinite(v) and v > 0 for v in values):
        raise ValueError(f"values: must be finite and > 0, got {values}")
    env = {"horizon": 10.0} if env is None else dict(env)
    base = {
        "trigger": trigger,
        "param": param,
        "mode": mode,
        "seeds": [int(s) for s in seeds],
        "env": env,
        "variant": variant,
    }
    _make_trigger(trigger, param, values[0], mode, 1)  # check the names before starting Ray
    from flexmas_env.core.plain_data import env_kwargs_from_data

    env_kwargs_from_data(env)
    started = False
    if not ray.is_initialized():
        ray.init(
            num_cpus=num_cpus or os.cpu_count() or 1,
            include_dashboard=False,
            configure_logging=False,
            log_to_driver=False,
        )
        started = True
    if __name__ != "__main__":  # ship this module by value: workers need not import it
        from ray import cloudpickle

        cloudpickle.register_pickle_by_value(sys.modules[__name__])
    space = {**base, "value": tune.grid_search(values), "kill_values": [float(k) for k in kill]}
    own_tmp = None
    if storage is None:
        own_tmp = tempfile.TemporaryDirectory(prefix="flexmas-sweep-")
        storage = own_tmp.name
    try:
        tuner = tune.Tuner(
            tune.with_resources(_tune_trial, {"cpu": 1}),
            param_space=space,
            tune_config=tune.TuneConfig(reuse_actors=False),
            run_config=tune.RunConfig(
                name="sweep_triggers",
                storage_path=str(Path(storage).resolve()),
                verbose=0,
                failure_config=tune.FailureConfig(max_failures=0),
            ),
        )
        grid = tuner.fit()
        by_value: dict[float, dict[str, Any]] = {}
        for res in grid:
            # a trial whose actor died before its first report has no config in its result:
            # Tune's params.json in the trial folder has it (written when the trial starts)
            config = res.config or json.loads((Path(res.path) / "params.json").read_text())
            v = float(config["value"])
            row: dict[str, Any] = {"value": v}
            if res.error is not None:
                msg = str(res.error).strip().splitlines()
                row["status"] = "error: " + (msg[0][:120] if msg else type(res.error).__name__)
                row.update(dict.fromkeys(METRICS))
                row["per_input"] = _make_trigger(trigger, param, v, mode, 1)[1]
            else:
                m = res.metrics
                row["status"] = "ok"
                row.update({k: m.get(k) for k in (*METRICS, "per_input", "seconds")})
            by_value[v] = row
        return [by_value[v] for v in values]
    finally:
        if started:
            ray.shutdown()
        if own_tmp is not None:
            own_tmp.cleanup()


# ==================================================================== outputs
def _fmt(x: Any, digits: int = 4) -> str:
    if x is None:
        return "-"
    if isinstance(x, (list, tuple)):
        return "(" + ", ".join(_fmt(v, digits) for v in x) + ")"
    if isinstance(x, int) and not isinstance(x, bool):
        return str(x)
    return f"{float(x):.{digits}g}"


def markdown_table(rows: Sequence[Mapping[str, Any]], trigger: str, param: str, mode: str) -> str:
    """The sweep as a markdown table, one line per value."""
    head = "factor" if mode == "factor" else "value"
    lines = [
        f"| {head} | {param} (input 1, 2) | events 1 | events 2 | event rate [%] | "
        "IAE alpha1 [m s] | IAE alpha2 [rad s] | final alpha2 [rad] | terminated | status |",
        "|---:|---|---:|---:|---:|---:|---:|---:|---:|---|",
    ]
    for r in rows:
        lines.append(
            f"| {_fmt(r['value'])} | {_fmt(r.get('per_input'))} | {_fmt(r.get('events_1'))} | "
            f"{_fmt(r.get('events_2'))} | {_fmt(r.get('event_rate'))} | "
            f"{_fmt(r.get('iae_alpha1'))} | {_fmt(r.get('iae_alpha2'))} | "
            f"{_fmt(r.get('final_alpha2'))} | {_fmt(r.get('terminated'))} | {r['status']} |"
        )
    return f"Trigger {trigger!r}, parameter {param!r}:\n\n" + "\n".join(lines) + "\n"


def plot_front(
    rows: Sequence[Mapping[str, Any]], path: Path, trigger: str, param: str, mode: str
) -> None:
    """Events per agent (both inputs) against the angle tracking integral, one point per value."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = [r for r in rows if r["status"] == "ok"]
    fig, ax = plt.subplots(figsize=(6.0, 4.2), dpi=110)
    if ok:
        x = [r["events_1"] + r["events_2"] for r in ok]
        y = [r["iae_alpha2"] for r in ok]
        ax.plot(x, y, "-o", color="tab:blue")
        for r, xi, yi in zip(ok, x, y, strict=True):
            paper = mode == "factor" and r["value"] == 1.0
            label = ("x" if mode == "factor" else "") + f"{r['value']:g}"
            label += " (paper)" if paper else ""
            ax.annotate(label, (xi, yi), textcoords="offset points", xytext=(5, 4), fontsize=8)
            if paper:
                ax.plot([xi], [yi], "s", color="tab:red", ms=8, mfc="none")
    failed = [r for r in rows if r["status"] != "ok"]
    if mode == "factor":
        title = f"trigger {trigger!r}: {param} = factor x the paper's value"
    else:
        title = f"trigger {trigger!r}: {param} = value (both inputs)"
    if failed:
        names = ", ".join(f"{r['value']:g}" for r in failed)
        title += f"  ({len(failed)} failed: {names})"
    ax.set_title(title, fontsize=10)
    ax.set_xlabel("events per agent (input 1 + input 2)")
    ax.set_ylabel(r"IAE of $\alpha_2$ [rad s] (mean over agents, seeds)")
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _floats(text: str) -> list[float]:
    try:
        return [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        msg = f"a comma-separated list of numbers, got {text!r}"
        raise argparse.ArgumentTypeError(msg) from None


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="sweep_triggers.py",
        description="Ray Tune sweep of one trigger parameter of the reference controller.",
    )
    parser.add_argument("--trigger", default="paper", choices=TRIGGERS)
    parser.add_argument("--param", default="gamma", help="a field of the trigger's parameters")
    grid = parser.add_mutually_exclusive_group()
    grid.add_argument("--factors", type=_floats, help="factors of the paper's value")
    grid.add_argument("--values", type=_floats, help="absolute values (both inputs)")
    parser.add_argument("--seeds", type=int, default=4, help="seeds 0..S-1 (copies per trial)")
    parser.add_argument("--horizon", type=float, default=20.0, help="episode length [s]")
    parser.add_argument(
        "--env",
        type=json.loads,
        default={},
        help='further env options as JSON, e.g. \'{"scenario": "paper"}\'',
    )
    parser.add_argument("--variant", default="faithful", choices=("faithful", "practical"))
    parser.add_argument("--num-cpus", type=int, default=None)
    parser.add_argument("--out", type=Path, default=Path("results/sweep_triggers"))
    parser.add_argument("--kill", type=_floats, default=[], help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    mode = "value" if args.values is not None else "factor"
    values = (
        args.values
        if args.values is not None
        else (args.factors or [0.25, 0.5, 1.0, 2.0, 4.0, 8.0])
    )
    if args.seeds < 1:
        parser.error("--seeds: must be >= 1")
    env = {"horizon": args.horizon, **args.env}
    try:
        rows = run_sweep(
            args.trigger,
            args.param,
            values,
            mode=mode,
            seeds=range(args.seeds),
            env=env,
            variant=args.variant,
            num_cpus=args.num_cpus,
            kill=args.kill,
        )
    except ValueError as exc:
        parser.error(str(exc))
    args.out.mkdir(parents=True, exist_ok=True)
    table = markdown_table(rows, args.trigger, args.param, mode)
    (args.out / "sweep.md").write_text(table)
    doc = {
        "trigger": args.trigger,
        "param": args.param,
        "mode": mode,
        "seeds": list(range(args.seeds)),
        "env": env,
        "variant": args.variant,
        "rows": rows,
    }
    (args.out / "sweep.json").write_text(json.dumps(doc, indent=2) + "\n")
    plot_front(rows, args.out / "sweep.png", args.trigger, args.param, mode)
    print(table)
    print(f"wrote {args.out / 'sweep.md'}, sweep.json, sweep.png")
    return 0 if all(r["status"] == "ok" for r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
