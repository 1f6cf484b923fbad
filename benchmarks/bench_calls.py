"""What the compiled calls of one paper-run sample cost at ``B = 1``, against issue 25's budgets.

At ``B = 1`` a compiled kernel does almost no work. Most of its time goes to numba's call:
typing each operand, and unboxing it (turning the Python object into the compiled code's
view of it). This script records the calls that one sample of the paper run makes:
``rollout(parallel_env(), PaperETCController(env))``, with the engine's step, the
controller's ``act`` and the recording. Each call is recorded with its operands, copied
before the call. Then it replays each call on those copies, with nothing else around it,
in two ways:

* through numba's dispatcher, the way the package calls it;
* through the overload's compiled entry point. This skips the typing but still unboxes
  each operand. The package does not call kernels this way, because the entry point does
  not check its operands' types.

The sums of these calls are compared with the simulator's own step, the unit of both of
issue 25's single-env targets:

* **the dict front**: the env's own work beyond a do-nothing ``ParallelEnv`` is at most
  1.5 simulator steps. The physics is one step of that, so everything else gets half a
  step. This script compares that half step with the calls the engine makes beyond the
  physics (``check_actions``, ``hold_actions``, ``finish``). It counts no Python, no
  output array and no dict.
* **the paper run**: at most 4 simulator steps. This script adds up one simulator step,
  the engine's calls beyond it, the controller's two kernels and its three NumPy
  transcendental functions, and the recording's call. What the target leaves beside them
  is for all the Python of the engine, the controller, the front and the loop.

Such a design would also move the physics' product into the call. ``--product`` checks
that on the sample's rows (:func:`product_check`): NumPy's ``matmul`` (today's product)
against numba's ``np.dot`` inside a kernel (SciPy's BLAS) and against a compiled loop over
the same sums, their bits and their time.

A design with the constants in one compiled record would pay other costs.
``--records`` measures them with :mod:`benchmarks.record_probe` in two fresh processes
(:func:`record_costs`): building the first record, and a call with the record against one
with the same arrays as a tuple.

Run: ``OMP_NUM_THREADS=1 python benchmarks/bench_calls.py [--product | --records]``.
"""

from __future__ import annotations

import importlib
import json
import os
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from numba import njit

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import flexmas_env  # noqa: E402
from benchmarks.bench_controller import TARGET_PAPER_RUN_RATIO  # noqa: E402
from benchmarks.bench_env import TARGET_BEYOND_FLOOR  # noqa: E402
from flexmas_env.analysis.rollout import rollout  # noqa: E402
from flexmas_env.reference import PaperETCController  # noqa: E402

#: The compiled kernels one sample calls, by the module whose attribute the caller looks
#: up at each call (the engine and the simulator: ``passes``; the controller and its law:
#: ``compiled``; the recorder: ``rollout``), and who calls them.
KERNELS: dict[str, dict[str, str]] = {
    "flexmas_env.core.passes": {
        "check_actions": "engine",
        "hold_actions": "engine",
        "drive": "physics",
        "finish": "engine",
    },
    "flexmas_env.reference.compiled": {
        "law_front": "controller",
        "paper_controller_tail": "controller",
    },
    "flexmas_env.analysis.rollout": {"_record_step": "recording"},
}


def _copied_array(x: np.ndarray) -> np.ndarray:
    """A copy of ``x`` with its strides, its alignment and its writeable flag: the same
    numba type (a view's copy by ``x.copy()`` would be contiguous, another type)."""
    if x.flags.c_contiguous:
        y = x.copy(order="C")
    elif x.flags.f_contiguous:
        y = x.copy(order="F")
    else:  # a strided view: a buffer as wide as its strides reach, then the same view on it
        reach = [s * (n - 1) for s, n in zip(x.strides, x.shape, strict=True)]
        lo = -sum(r for r in reach if r < 0)
        size = lo + sum(r for r in reach if r > 0) + x.itemsize
        buf = np.empty(size // x.itemsize + 1, dtype=x.dtype)
        y = np.ndarray(x.shape, x.dtype, buffer=buf, offset=lo, strides=x.strides)
        y[...] = x
    y.flags.writeable = x.flags.writeable
    return y


def _copied(x: Any, memo: dict[int, np.ndarray] | None = None) -> Any:
    """``x`` with every array copied (:func:`_copied_array`), tuples and lists walked (the
    other values as they are). An array met twice is copied once: a call that gets one
    array as two operands (a pass reading and writing the same sums) gets one copy."""
    memo = {} if memo is None else memo
    if isinstance(x, np.ndarray):
        if id(x) not in memo:
            memo[id(x)] = _copied_array(x)
        return memo[id(x)]
    if isinstance(x, tuple | list):
        return type(x)(_copied(v, memo) for v in x)
    return x


def _operands(x: Any) -> int:
    """The number of values numba types and unboxes for ``x`` (a tuple's items each)."""
    if isinstance(x, tuple | list):
        return sum(_operands(v) for v in x)
    return 1


def _types(fn: Any, args: tuple) -> tuple:
    """numba's types of ``args`` for the dispatcher ``fn``: the key of its overloads."""
    return tuple(fn.typeof_pyval(a) for a in args)


class Sample(NamedTuple):
    """What :func:`capture_sample` recorded, and the run it recorded it in."""

    #: Per kernel name: ``fn`` (the dispatcher), ``role`` (:data:`KERNELS`), ``types``
    #: (numba's types of the operands it was called with), ``before`` (the operands copied
    #: before the call) and ``after`` (copied after it).
    calls: dict[str, dict[str, Any]]
    env: Any
    controller: PaperETCController


def capture_sample(steps: int = 50) -> Sample:
    """Run the paper run's first ``steps`` samples and record the last call of each kernel
    (:class:`Sample`). Each kernel is put back, even if the run fails."""
    env = flexmas_env.parallel_env(max_cycles=steps)
    ctl = PaperETCController(env)
    rollout(env, ctl, seed=0)  # the kernels loaded or compiled before they are wrapped
    calls: dict[str, dict[str, Any]] = {}

    def recorded(name: str, role: str, fn: Callable) -> Callable:
        def call(*args):
            before, types = _copied(args), _types(fn, args)
            out = fn(*args)
            calls[name] = {
                "fn": fn, "role": role, "types": types, "before": before, "after": _copied(args),
            }  # fmt: skip
            return out

        return call

    modules = {m: importlib.import_module(m) for m in KERNELS}
    originals = {(m, n): getattr(modules[m], n) for m, names in KERNELS.items() for n in names}
    try:
        for (m, n), fn in originals.items():
            setattr(modules[m], n, recorded(n, KERNELS[m][n], fn))
        rollout(env, ctl, seed=0)
    finally:
        for (m, n), fn in originals.items():
            setattr(modules[m], n, fn)
    missing = {n for _, n in originals} - set(calls)
    if missing:
        raise RuntimeError(f"the paper run's sample did not call {sorted(missing)}")
    return Sample(calls, env, ctl)


def entry_point(fn: Any, args: tuple) -> Callable | None:
    """The compiled entry point of the overload numba's dispatcher picks for ``args``
    (None if no overload has exactly these types)."""
    cres = fn.overloads.get(_types(fn, args))
    return None if cres is None else cres.entry_point


def _best_us(fns: dict[str, Callable[[], Any]], n: int, repeats: int) -> dict[str, float]:
    """Each of ``fns`` called ``n`` times in a loop, the loops in turn ``repeats`` times (the
    same disturbances for all on a shared machine): the best loop of each, µs per call."""
    best = dict.fromkeys(fns, np.inf)
    for _ in range(repeats):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            for _ in range(n):
                fn()
            best[name] = min(best[name], time.perf_counter() - t0)
    return {name: 1e6 * t / n for name, t in best.items()}


def call_costs(n: int = 5000, repeats: int = 7, steps: int = 50) -> dict[str, Any]:
    """Each recorded call replayed alone, through the dispatcher and through its entry point.

    Parameters
    ----------
    n : int
        Calls per timed loop.
    repeats : int
        Timed loops of each; the best is reported.
    steps : int
        Samples of the paper run before the recorded one (:func:`capture_sample`).

    Returns
    -------
    dict
        ``calls`` (per kernel: ``role``, ``operands``, ``dispatch_us``, ``entry_us``),
        ``transcendental_us`` (the controller's NumPy ``cos``, ``exp`` and ``expm1`` on
        its law's arrays), ``simulator_us`` (``NetworkSimulator.step`` of the run's env,
        zero commands), ``engine_beyond_physics_us`` and ``..._entry_us``, their
        ``*_over_simulator``, ``dict_budget_beyond_physics_us`` (what the dict target
        leaves beside the physics), ``paper_run_calls_over_simulator`` and
        ``..._entry_...`` (a simulator step and every other call of a sample, over the
        simulator step), ``paper_run_budget_left_us`` (what the target leaves for the
        Python, calls through the dispatcher), the targets and the ``steps``.
    """
    calls, env, ctl = capture_sample(steps)
    timed: dict[str, Callable[[], Any]] = {}
    rows: dict[str, dict[str, Any]] = {}
    for name, c in calls.items():
        fn, args = c["fn"], _copied(c["before"])
        ep = entry_point(fn, args)
        rows[name] = {"role": c["role"], "operands": _operands(args), "entry_us": np.nan}
        timed[f"{name}/dispatch"] = lambda fn=fn, a=args: fn(*a)
        if ep is not None:
            timed[f"{name}/entry"] = lambda ep=ep, a=args: ep(*a)
    law = ctl.law
    arg, d2, z = law._arg.copy(), law._d2.copy(), law._z.copy()
    feat, em1 = np.empty_like(d2), np.empty_like(z)

    def transcendental() -> None:  # the law's NumPy functions between its two kernels
        np.cos(arg, out=arg)
        np.exp(d2, out=feat)
        np.expm1(z, out=em1)

    sim = env.simulator
    held = np.zeros(sim.actuator.shape)
    sim.reset()
    timed["transcendental"] = transcendental
    timed["simulator"] = lambda: sim.step(held)
    best = _best_us(timed, n, repeats)
    for key, us in best.items():
        name, _, how = key.partition("/")
        if how:
            rows[name][f"{how}_us"] = us
    trans, simulator = best["transcendental"], best["simulator"]

    def total(role: str, key: str) -> float:
        return sum(r[key] for r in rows.values() if r["role"] == role)

    out: dict[str, Any] = {"calls": rows, "transcendental_us": trans, "simulator_us": simulator}
    for key, tag in (("dispatch_us", ""), ("entry_us", "_entry")):
        engine = total("engine", key)
        sample = simulator + engine + total("controller", key) + trans + total("recording", key)
        out[f"engine_beyond_physics{tag}_us"] = engine
        out[f"engine_beyond_physics{tag}_over_simulator"] = engine / simulator
        out[f"paper_run_calls{tag}_over_simulator"] = sample / simulator
    out["dict_budget_beyond_physics_us"] = (TARGET_BEYOND_FLOOR - 1.0) * simulator
    out["paper_run_budget_left_us"] = (
        TARGET_PAPER_RUN_RATIO - out["paper_run_calls_over_simulator"]
    ) * simulator
    out["target_beyond_floor"] = TARGET_BEYOND_FLOOR
    out["target_paper_run_ratio"] = TARGET_PAPER_RUN_RATIO
    out["steps"] = steps
    return out


def print_calls(r: dict[str, Any]) -> None:
    """The table of :func:`call_costs` on the terminal."""
    print(
        "\nThe compiled calls of one paper-run sample at B = 1, replayed alone (µs a call; "
        "entry: numba's typing skipped)"
    )
    print(f"   {'kernel':24s} {'role':10s} {'operands':>8s} {'dispatch':>9s} {'entry':>7s}")
    for name, c in r["calls"].items():
        print(
            f"   {name:24s} {c['role']:10s} {c['operands']:8d} {c['dispatch_us']:9.2f} "
            f"{c['entry_us']:7.2f}"
        )
    sim = r["simulator_us"]
    print(
        f"   the law's cos, exp and expm1 {r['transcendental_us']:.2f} µs; simulator step "
        f"{sim:.2f} µs"
    )
    print(
        f"   engine's calls beyond the physics: {r['engine_beyond_physics_us']:.2f} µs "
        f"({r['engine_beyond_physics_entry_us']:.2f} through the entry points) against the "
        f"dict target's {r['dict_budget_beyond_physics_us']:.2f} µs beside the physics"
    )
    print(
        f"   a sample's calls with its physics: {r['paper_run_calls_over_simulator']:.2f} "
        f"simulator steps ({r['paper_run_calls_entry_over_simulator']:.2f} through the entry "
        f"points) against the paper run's {r['target_paper_run_ratio']:g}; left for the "
        f"Python: {r['paper_run_budget_left_us']:.1f} µs a step"
    )


@njit(cache=True)
def _product_blas(rows: np.ndarray, G: np.ndarray, out: np.ndarray) -> None:
    """``out[i] = rows[i] @ G[i]`` agent by agent with numba's ``np.dot`` (SciPy's BLAS)."""
    for i in range(rows.shape[0]):
        out[i] = np.dot(np.ascontiguousarray(rows[i]), G[i])


@njit(cache=True)
def _product_loop(rows: np.ndarray, G: np.ndarray, out: np.ndarray) -> None:
    """``out[i] = rows[i] @ G[i]`` as a compiled loop, each sum in index order."""
    for i in range(rows.shape[0]):
        for b in range(rows.shape[1]):
            for j in range(G.shape[2]):
                acc = 0.0
                for k in range(rows.shape[2]):
                    acc += rows[i, b, k] * G[i, k, j]
                out[i, b, j] = acc


@njit(cache=True)
def _product_none(rows: np.ndarray, G: np.ndarray, out: np.ndarray) -> None:
    """Nothing, with the products' operands: what the call alone costs."""


def product_check(n: int = 5000, repeats: int = 7, steps: int = 50) -> dict[str, Any]:
    """The physics' product at ``B = 1`` on the rows after ``steps`` samples of the paper
    run, three ways: NumPy's ``matmul`` (the simulator's), numba's ``np.dot`` inside a
    kernel, a compiled loop.

    Returns
    -------
    dict
        ``entries``, ``shapes`` (the rows' and the blocks'); ``blas_differs`` and
        ``loop_differs`` (the fraction of entries whose bits differ from ``matmul``'s),
        ``blas_max_rel`` and ``loop_max_rel`` (the largest relative differences);
        ``matmul_us``, ``blas_us``, ``loop_us`` (a call, best loop) and ``empty_call_us``
        (a kernel with the same operands doing nothing).
    """
    env = flexmas_env.parallel_env(max_cycles=steps)
    rollout(env, PaperETCController(env), seed=0)
    sim = env.simulator
    S = sim.n_state
    rows = np.ascontiguousarray(sim._buf[..., : S + 2])
    G = sim._G
    want = np.matmul(rows, G)
    blas, loop, out = np.empty_like(want), np.empty_like(want), np.empty_like(want)
    _product_blas(rows, G, blas)
    _product_loop(rows, G, loop)
    _product_none(rows, G, out)
    best = _best_us(
        {
            "matmul": lambda: np.matmul(rows, G, out=out),
            "blas": lambda: _product_blas(rows, G, blas),
            "loop": lambda: _product_loop(rows, G, loop),
            "empty": lambda: _product_none(rows, G, out),
        },
        n,
        repeats,
    )
    scale = np.maximum(np.abs(want), np.finfo(float).tiny)
    return {
        "entries": int(want.size),
        "shapes": [list(rows.shape), list(G.shape)],
        "blas_differs": float(np.mean(blas != want)),
        "loop_differs": float(np.mean(loop != want)),
        "blas_max_rel": float((np.abs(blas - want) / scale).max()),
        "loop_max_rel": float((np.abs(loop - want) / scale).max()),
        "matmul_us": best["matmul"],
        "blas_us": best["blas"],
        "loop_us": best["loop"],
        "empty_call_us": best["empty"],
    }


def print_product(r: dict[str, Any]) -> None:
    """The table of :func:`product_check` on the terminal."""
    rows, G = r["shapes"]
    print(
        f"\nThe physics' product at B = 1 ({rows[0]} x {rows[1:]} @ {G[1:]}, {r['entries']} "
        "entries) against NumPy's matmul"
    )
    print(f"   matmul {r['matmul_us']:.2f} µs; a kernel doing nothing {r['empty_call_us']:.2f} µs")
    print(
        f"   numba's np.dot in a kernel {r['blas_us']:.2f} µs, "
        f"{100 * r['blas_differs']:.1f} % of the entries differ"
    )
    print(
        f"   a compiled loop {r['loop_us']:.2f} µs, {100 * r['loop_differs']:.1f} % differ "
        f"(at most {r['loop_max_rel']:.1e} relative)"
    )


def record_costs(processes: int = 2) -> list[dict[str, float]]:
    """:func:`benchmarks.record_probe.probe` in ``processes`` fresh processes, one after
    another (the first may compile its kernels into numba's cache, the next load them):
    per process the probe's ``first_record_s``, ``first_calls_s``, ``record_call_us``,
    ``tuple_call_us`` and ``flat_call_us``. Each process imports the probe by its module
    name (not as a script: the record module's docstring says why)."""
    root = Path(__file__).resolve().parent.parent
    code = "import json; from benchmarks.record_probe import probe; print(json.dumps(probe()))"
    env = {**os.environ, "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", "1")}
    out = []
    for _ in range(processes):
        done = subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=root
        )
        if done.returncode != 0:
            raise RuntimeError(f"benchmarks.record_probe failed:\n{done.stderr[-3000:]}")
        out.append(json.loads(done.stdout.strip().splitlines()[-1]))
    return out


def print_records(rows: list[dict[str, float]]) -> None:
    """The table of :func:`record_costs` on the terminal."""
    print(
        f"\nThe constants as one compiled record (benchmarks/record_probe.py, "
        f"{rows[0]['fields']} arrays, fresh processes)"
    )
    for k, r in enumerate(rows, 1):
        print(
            f"   process {k}: first record {r['first_record_s']:.2f} s, first calls "
            f"{r['first_calls_s']:.2f} s; a call with the record {r['record_call_us']:.2f} µs, "
            f"with the arrays as a tuple {r['tuple_call_us']:.2f} µs, cut from a flat array "
            f"{r['flat_call_us']:.2f} µs"
        )


if __name__ == "__main__":
    if sys.argv[1:] == ["--product"]:
        product = product_check()
        print_product(product)
        print(json.dumps(product, indent=2))
    elif sys.argv[1:] == ["--records"]:
        records = record_costs()
        print_records(records)
        print(json.dumps(records, indent=2))
    else:
        result = call_costs()
        print_calls(result)
        print(json.dumps(result, indent=2))
