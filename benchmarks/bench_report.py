"""The printing half of `make bench` (benchmarks/bench.py): the tables on the terminal,
the targets met or missed, and the markdown speed table of docs/performance.md
(``python benchmarks/bench.py --markdown results/bench.json``)."""

from __future__ import annotations

from benchmarks.bench_core import TARGET_CORE_OVER_BARE, TARGET_ENV_OVER_CORE
from benchmarks.bench_growth import explain

#: The batch of the memory and param_spread rows (item 1 of benchmarks/bench.py).
MEMORY_BATCH = 4096
#: Issue 16: 64 randomized seeds of the reference on the vector env in at most this many
#: times the wall time of one seed on the single env.
REFERENCE_TARGET = 4.0


def _met(ok: bool, short_by: float | None = None) -> str:
    """``met``, or ``missed`` with the factor by which the measurement falls short."""
    if ok:
        return "met"
    return "**missed**" + (f" ({short_by:.1f}x short)" if short_by else "")


def _sci(x: float) -> str:
    m, e = f"{x:.2e}".split("e")
    return f"{m} x 10^{int(e)}"


# ------------------------------------------------------------------ printing
def _g(x: float) -> str:
    return f"{x:.3g}"


def print_throughput(rows: list[dict], targets: dict, title: str) -> None:
    print(f"\n{title}")
    head = (
        f"{'B':>5} {'spread':>6} {'bare µs':>9} {'core µs/step':>13} {'core agent-steps/s':>19} "
        f"{'env µs/step':>12} {'env agent-steps/s':>18} {'core/bare':>10} {'env/core':>9} "
        f"{'CPU/wall':>9}"
    )
    print(head)
    for r in rows:
        print(
            f"{r['batch_size']:>5} {r['param_spread']:>6g} {r['bare_us_per_step']:>9.1f} "
            f"{r['core_us_per_step']:>13.1f} {_g(r['core_agent_steps_per_s']):>19} "
            f"{r['env_us_per_step']:>12.1f} {_g(r['env_agent_steps_per_s']):>18} "
            f"{r['core_over_bare']:>10.2f} {r['env_over_core']:>9.2f} "
            f"{r['env_cpu_over_wall']:>9.2f}"
        )
    for B, t in targets.items():
        print(
            f"   B = {B}: env/core {t['env_over_core']:.2f} (target >= {TARGET_ENV_OVER_CORE}: "
            f"{_met(t['env_over_core_met']).replace('*', '')}), core/bare "
            f"{t['core_over_bare']:.2f} (target >= {TARGET_CORE_OVER_BARE}: "
            f"{_met(t['core_over_bare_met']).replace('*', '')})"
        )


def print_configs(rows: list[dict]) -> None:
    print(f"\n1./5. B = {MEMORY_BATCH}, a fresh process per configuration")
    print(
        f"{'spread':>6} {'first reset s':>14} {'reset same seeds s':>19} "
        f"{'peak RSS MB':>12} {'after imports MB':>17} {'increase MB':>12}"
    )
    for r in rows:
        print(
            f"{r['param_spread']:>6g} {r['reset_first_s']:>14.2f} {r['reset_same_seeds_s']:>19.2f} "
            f"{r['maxrss_peak_mb']:>12.0f} {r['maxrss_after_imports_mb']:>17.0f} "
            f"{r['peak_increase_mb']:>12.0f}"
        )


def print_env(r: dict) -> None:
    ok = _met(r["meets_target"]).replace("*", "")
    print("\n1. Single env, PettingZoo parallel API, dict actions (random, pre-sampled)")
    print(
        f"   {r['env_steps_per_s']:.4g} steps/s ({r['us_per_step']:.1f} µs/step, median "
        f"{r['us_per_step_median']:.1f}, CPU {r['cpu_us_per_step']:.1f}); its simulator alone "
        f"{r['physics_us_per_step']:.1f} µs: {r['over_simulator']:.2f} times (target <= "
        f"{r['target_over_simulator']:g}: {ok})"
    )
    if "floor_us_per_step" in r:
        ok = _met(r["meets_floor_target"]).replace("*", "")
        print(
            f"   a do-nothing ParallelEnv building the same five dicts {r['floor_us_per_step']:.1f}"
            f" µs/step: the env's own work beyond it {r['beyond_floor_over_simulator']:.2f} "
            f"simulator steps (target <= {r['target_beyond_floor']:g}: {ok})"
        )


def print_passes(r: dict, B: int, in_step: dict | None = None) -> None:
    print(f"\n1. Each compiled pass alone on the whole batch, B = {B} (µs per call)")
    print("   " + ", ".join(f"{k} {v:.0f}" for k, v in r.items()))
    env_own = r["check_actions"] + r["hold_actions"] + r["finish"]
    print(
        f"   the env's passes beside the physics (check + hold + finish): {env_own:.0f} µs = "
        f"{env_own / r['physics_step']:.2f} of the physics step (env / core >= 0.7 needs <= 0.43)"
    )
    if in_step is None:
        return
    print(f"   inside the vector env's step (bench_core.py --in-step), µs per step at B = {B}:")
    print("   " + ", ".join(f"{k} {v:.0f}" for k, v in in_step.items()))
    physics = in_step["drive"] + in_step["product"]
    own = in_step["step"] - physics
    print(
        f"   the env's own work there: {own:.0f} µs = {own / physics:.2f} of the step's physics"
        " (drive + product)"
    )


def print_spread(r: dict) -> None:
    print(
        f"\n6. param_spread = {r['param_spread']:g}, B = {r['batch_size']} "
        f"({r['blocks']} step blocks; benchmarks/bench_param_spread.py, a fresh process)"
    )
    print(
        f"   construction + first reset {r['construct_reset_s']:.2f} s (CPU "
        f"{r['construct_reset_cpu_s']:.2f} s) against the bare expm of its blocks "
        f"{r['bare_expm_s']:.2f} s (CPU {r['bare_expm_cpu_s']:.2f} s): {r['ratio']:.2f} "
        f"(CPU {r['ratio_cpu']:.2f}; target <= {r['ratio_target']:g}: "
        f"{_met(r['ratio_met']).replace('*', '')})"
    )
    print(
        f"   peak RSS {r['maxrss_peak_mb']:.0f} MB: {r['peak_over_warmup_mb']:.0f} MB over a B = 1 "
        f"warm-up, {r['peak_over_imports_mb']:.0f} MB over the imports, block store "
        f"{r['store_mb']:.0f} MB: {r['memory_ratio']:.2f} (target <= "
        f"{r['memory_ratio_target']:g}: {_met(r['memory_ratio_met']).replace('*', '')}); "
        f"{r['peak_over_imports_mb'] / r['store_mb']:.2f} over the imports"
    )


def print_controller(r: dict) -> None:
    pr, ct = r["paper_run"], r["controller"]
    print("\n2. The paper run and the controller's own cost (benchmarks/bench_controller.py)")
    print(
        f"   paper run {pr['paper_run_s']:.2f} s against its simulator's {pr['steps']} steps "
        f"{pr['simulator_s']:.2f} s: {pr['ratio']:.2f} (target <= {pr['target_ratio']:g}: "
        f"{_met(pr['meets_target']).replace('*', '')})"
    )
    print(
        f"   controller per copy-step: B = 1 {ct['b1_dict_us']:.1f} µs (dict call), "
        f"{ct['b1_act_us']:.1f} µs (act); B = {ct['batch']} {ct['bB_us_per_copy']:.2f} µs"
    )


def print_compile(r: dict) -> None:
    print("\n7. The compiled passes' first call (benchmarks/bench_compile.py, fresh processes)")
    for name in ("cold", "installed", "warm"):
        x = r[name]
        print(
            f"   {name:>9} cache: import {x['import_s']:.2f} s, first resets and steps "
            f"{x['first_steps_s']:.2f} s, then a first reference rollout "
            f"{x['first_rollout_s']:.2f} s, whole process {x['process_s']:.2f} s"
        )
    t = r["target"]
    print(
        f"   installed / cold (first resets and steps): {t['installed_over_cold']:.3f} <= "
        f"{t['target']}: {'met' if t['met'] else 'NOT met'}; the warm-up at install "
        f"(python -m flexmas_env.analysis.warmup) {r['warmup_s']:.1f} s once"
    )
    print("   cold compile per kernel (s; a kernel includes what it compiles inside):")
    for name, sec in list(r["kernels"].items())[:12]:
        print(f"     {sec:6.2f}  {name}")


def print_reference(r: dict) -> None:
    ok = "met" if r["ratio_vector_over_single"] <= REFERENCE_TARGET else "MISSED"
    print(f"\n2. Reference controller (faithful, paper trigger), {r['scenario']}")
    print(
        f"   {r['n_seeds']} seeds on the vector env: {r['vector_wall_s']:.1f} s "
        f"(controller {r['vector_controller_s']:.1f} s, env {r['vector_env_s']:.1f} s, "
        f"reset {r['vector_reset_s']:.2f} s; {r['vector_copies_ended_early']} copies ended early,"
        f" {r['vector_distinct_final_observations']} distinct final states)"
    )
    print(
        f"   1 seed on the single env: {r['single_wall_s']:.2f} s (controller "
        f"{r['single_controller_s']:.2f} s, env {r['single_env_s']:.2f} s, "
        f"{r['single_steps']} steps)"
    )
    print(
        f"   ratio {r['ratio_vector_over_single']:.2f} ({r['seeds_per_single_seed_time']:.1f} "
        f"seeds in one seed's time); target <= {REFERENCE_TARGET:g}: {ok}"
    )


def print_profile(p: dict) -> None:
    print(
        f"\nProfile: one vector-env step at B = {p['batch_size']} "
        f"({p['us_per_step_profiled']:.0f} µs/step under cProfile), top by own time"
    )
    for r in p["top"]:
        print(
            f"   {r['own_us_per_step']:>9.1f} µs {100 * r['own_fraction']:>5.1f} %  {r['function']}"
        )


def _first_use_and_thread_rows(results: dict) -> list[tuple[str, str, str, bool | None]]:
    """Issue 25's first-use and threads targets as :func:`target_rows` rows."""
    rows: list[tuple[str, str, str, bool | None]] = []
    cp = results.get("compile")
    if cp and "target" in cp:
        rows.append(
            (
                "first resets and steps: fresh clone after make install / cold cache "
                f"({cp['installed']['first_steps_s']:.2f} s / {cp['cold']['first_steps_s']:.2f} s"
                f"; warm-up at install {cp['warmup_s']:.1f} s once)",
                f"{cp['target']['installed_over_cold']:.3f}",
                f"<= {cp['target']['target']:g}",
                cp["target"]["met"],
            )
        )
    th = results.get("threads")
    for key, t in (th or {}).get("targets", {}).items():
        rows.append(
            (
                f"vector env, two threads / one thread at B = {key.rsplit('B', 1)[1]}",
                f"{t['value']:.2f}",
                f">= {t['target']:g}",
                t["met"],
            )
        )
    return rows


def target_rows(results: dict) -> list[tuple[str, str, str, bool | None]]:
    """Issue 16's targets: ``(what, measured, target, met)`` rows (``met`` None: no target)."""
    rows: list[tuple[str, str, str, bool | None]] = []
    for B, t in results["throughput_targets"].items():
        rows.append(
            (
                f"vector env / core, B = {B} (same run)",
                f"{t['env_over_core']:.2f}",
                f">= {TARGET_ENV_OVER_CORE}",
                t["env_over_core_met"],
            )
        )
        rows.append(
            (
                f"core / its bare batched product, B = {B}",
                f"{t['core_over_bare']:.2f}",
                f">= {TARGET_CORE_OVER_BARE}",
                t["core_over_bare_met"],
            )
        )
    e = results["single_env"]
    rows.append(
        (
            "single env dict step / `NetworkSimulator(batch_size=1).step`",
            f"{e['us_per_step']:.1f} µs / {e['physics_us_per_step']:.1f} µs = "
            f"{e['over_simulator']:.2f} ({e['calls_per_step']:.0f} Python calls a step)",
            f"<= {e['target_over_simulator']:g}",
            e["meets_target"],
        )
    )
    if "floor_us_per_step" in e:
        rows.append(
            (
                "single env dict step minus a do-nothing `ParallelEnv` with the same five "
                "dicts, over a simulator step",
                f"({e['us_per_step']:.1f} - {e['floor_us_per_step']:.1f}) µs / "
                f"{e['physics_us_per_step']:.1f} µs = {e['beyond_floor_over_simulator']:.2f}",
                f"<= {e['target_beyond_floor']:g}",
                e["meets_floor_target"],
            )
        )
    c = results.get("controller")
    if c:
        pr, ct = c["paper_run"], c["controller"]
        rows.append(
            (
                "paper run (`rollout(parallel_env(), PaperETCController(env), seed=0)`, 20 s) / "
                "that env's simulator's 20,000 steps",
                f"{pr['paper_run_s']:.2f} s / {pr['simulator_s']:.2f} s = {pr['ratio']:.2f} "
                f"({pr['paper_run_us_per_step']:.0f} µs / {pr['simulator_us_per_step']:.1f} µs "
                "per step)",
                f"<= {pr['target_ratio']:g}",
                pr["meets_target"],
            )
        )
        rows.append(
            (
                "the reference controller's own cost per copy-step (`bench_controller.py`)",
                f"B = 1: {ct['b1_dict_us']:.1f} µs (dict call), {ct['b1_act_us']:.1f} µs "
                f"(`act`); B = {ct['batch']}: {ct['bB_us_per_copy']:.2f} µs",
                "",
                None,
            )
        )
    k = results.get("calls")
    if k:
        rows.append(
            (
                "the engine's compiled calls beyond its physics in a B = 1 step, each replayed "
                "alone (`bench_calls.py`)",
                f"{k['engine_beyond_physics_us']:.1f} µs "
                f"({k['engine_beyond_physics_entry_us']:.1f} µs without numba's typing)",
                f"the dict target leaves {k['dict_budget_beyond_physics_us']:.1f} µs beside the "
                "physics",
                None,
            )
        )
        rows.append(
            (
                "a paper-run sample's compiled calls (engine, controller, recording) and a "
                "simulator step, over a simulator step",
                f"{k['paper_run_calls_over_simulator']:.2f} "
                f"({k['paper_run_calls_entry_over_simulator']:.2f} without numba's typing)",
                f"the paper run's {k['target_paper_run_ratio']:g} leaves "
                f"{k['paper_run_budget_left_us']:.1f} µs a step for all the Python",
                None,
            )
        )
    ref = results["reference"]
    rows.append(
        (
            f"{ref['n_seeds']} randomized seeds of the reference on the vector env / one seed "
            "on the single env",
            f"{ref['vector_wall_s']:.1f} s / {ref['single_wall_s']:.2f} s = "
            f"{ref['ratio_vector_over_single']:.2f}",
            f"<= {REFERENCE_TARGET:g}",
            ref["ratio_vector_over_single"] <= REFERENCE_TARGET,
        )
    )
    sp = results.get("param_spread")
    if sp:
        rows.append(
            (
                f"param_spread = {sp['param_spread']:g}, B = {sp['batch_size']}: construction "
                "and first reset / the bare expm of its blocks",
                f"{sp['construct_reset_s']:.2f} s / {sp['bare_expm_s']:.2f} s = "
                f"{sp['ratio']:.2f} (CPU {sp['ratio_cpu']:.2f})",
                f"<= {sp['ratio_target']:g}",
                sp["ratio_met"],
            )
        )
        rows.append(
            (
                f"param_spread = {sp['param_spread']:g}, B = {sp['batch_size']}: peak RSS over a "
                "B = 1 warm-up / the block store",
                f"{sp['peak_over_warmup_mb']:.0f} MB / {sp['store_mb']:.0f} MB = "
                f"{sp['memory_ratio']:.2f} ({sp['peak_over_imports_mb'] / sp['store_mb']:.2f} "
                "over the imports, numba's loaded kernels included)",
                f"<= {sp['memory_ratio_target']:g}",
                sp["memory_ratio_met"],
            )
        )
    p = results.get("ppo")
    if p and "ratios" in p:
        r = p["ratios"]["cpu"]
        t = p["targets"]
        rows.append(
            (
                "PPO end to end / the do-nothing ceiling (`bench_ppo.py`, CPU clock)",
                f"{r['vector_over_null']:.2f}",
                f">= {t['vector_over_null']:g}",
                r["vector_over_null"] >= t["vector_over_null"],
            )
        )
        rows.append(
            (
                "PPO end to end with staggered starts / its do-nothing ceiling",
                f"{r['staggered_over_null']:.2f}",
                f">= {t['staggered_over_null']:g}",
                r["staggered_over_null"] >= t["staggered_over_null"],
            )
        )
    rows += _first_use_and_thread_rows(results)
    return rows


def _summary(results: dict) -> str:
    """The targets met and missed."""
    rows = target_rows(results)
    met = [w for w, _, _, ok in rows if ok is True]
    missed = [f"{w} ({m}; {t})" for w, m, t, ok in rows if ok is False]
    return (
        f"**Targets** (this `make bench` took {results['total_s'] / 60:.1f} min): "
        f"{len(met)} met, {len(missed)} missed"
        + (": " + "; ".join(missed) if missed else "")
        + ". Runs on this shared machine vary by up to 2x (the CPU / wall column shows when "
        "the best repeat still waited for a core)."
    )


def markdown(results: dict) -> str:
    """The speed table of docs/performance.md from a results dict (``results/bench.json``)."""
    m = results["machine"]
    lines = [
        f"`make bench` (`python benchmarks/bench.py`, `OMP_NUM_THREADS=1`) on {m['cpu_model']}, "
        f"{m['cores']} cores, Python {m['python']}, NumPy {m['numpy']}, {m['blas']} with "
        f"{m['blas_threads']} BLAS thread; wall time, best of repeats; load average "
        f"{m['load_average_start'][0]:g} at the start and "
        f"{m.get('load_average_end', ['?'])[0]} at the end (shared machine); commit "
        f"{m.get('git_commit', '?')}. "
        f"`python benchmarks/bench.py --markdown results/bench.json` prints this table.",
        "",
        "Core (`NetworkSimulator.step`), vector env (`vector_env(num_envs=B).step_arrays`) "
        "and the bare batched product of the core's shapes (`np.matmul` of the rows with the "
        "step blocks, nothing else), paper network (6 agents, n = 20, dt = 1 ms, frame_skip "
        "1, all physics on), random actions sampled outside the timed loop, the three timed "
        "in alternating repeats:",
        "",
        "| B | param_spread | bare µs | core µs/step | core agent-steps/s | env µs/step "
        "| env agent-steps/s | core / bare | env / core | env CPU / wall |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    rows = list(results["throughput"])
    rows += [r for r in results.get("batch_4096", []) if r["param_spread"] > 0]
    for r in rows:
        lines.append(
            f"| {r['batch_size']} | {r['param_spread']:g} | {r['bare_us_per_step']:.1f} "
            f"| {r['core_us_per_step']:.1f} "
            f"| {_sci(r['core_agent_steps_per_s'])} | {r['env_us_per_step']:.1f} "
            f"| {_sci(r['env_agent_steps_per_s'])} | {r['core_over_bare']:.2f} "
            f"| {r['env_over_core']:.2f} | {r['env_cpu_over_wall']:.2f} |"
        )
    lines += ["", "| what | measured | target |", "|---|---|---|"]
    for what, meas, target, ok in target_rows(results):
        verdict = "" if ok is None else (" met" if ok else " **missed**")
        lines.append(f"| {what} | {meas} | {target}{':' if ok is not None else ''}{verdict} |")
    for r in results.get("batch_4096", []):
        lines.append(
            f"| B = {r['batch_size']}, param_spread = {r['param_spread']:g}: first reset; "
            f"peak memory | {r['reset_first_s']:.2f} s (same seeds again: "
            f"{r['reset_same_seeds_s']:.2f} s); peak RSS {r['maxrss_peak_mb']:.0f} MB "
            f"({r['peak_increase_mb']:.0f} MB over the imports) | |"
        )
    p = results.get("ppo")
    if p and "agent_steps_per_s" in p:
        rows_p, c = p["agent_steps_per_s"], p["config"]
        shown = "; ".join(
            f"{name} {rows_p[name]['cpu']['end_to_end']:,.0f} (wall "
            f"{rows_p[name]['wall']['end_to_end']:,.0f})"
            for name in rows_p
        )
        rat = p["ratios"]["cpu"]
        lines.append(
            f"| PPO end to end (`benchmarks/bench_ppo.py`, {c['slots']} slots, CPU clock, "
            f"agent-steps/s) | {shown}; vector / parallel {rat['vector_over_parallel']:.2f} "
            f"| >= 3: {_met(rat['vector_over_parallel'] >= 3.0)} |"
        )
    elif p:
        lines.append(f"| PPO end to end (`benchmarks/bench_ppo.py`) | {p.get('error')} | |")
    g = results["growth"]
    lines += [
        "",
        f"Growth (`benchmarks/bench_growth.py`, B = {g['batch_size']}, ns per agent-step; "
        "the plot is `results/bench_growth.png`):",
        "",
        "| n_segments | " + " | ".join(str(r["n_segments"]) for r in g["by_segments"]) + " |",
        "|---|" + "---:|" * len(g["by_segments"]),
        "| env | "
        + " | ".join(f"{r['env_ns_per_agent_step']:.0f}" for r in g["by_segments"])
        + " |",
        "| core | "
        + " | ".join(f"{r['core_ns_per_agent_step']:.0f}" for r in g["by_segments"])
        + " |",
        "",
        "| N agents | " + " | ".join(str(r["n_agents"]) for r in g["by_agents"]) + " |",
        "|---|" + "---:|" * len(g["by_agents"]),
        "| env | " + " | ".join(f"{r['env_ns_per_agent_step']:.0f}" for r in g["by_agents"]) + " |",
        "| core | "
        + " | ".join(f"{r['core_ns_per_agent_step']:.0f}" for r in g["by_agents"])
        + " |",
        "",
        explain(g["by_segments"], g["by_agents"]),
    ]
    lines += ["", _summary(results)]
    alone, inside = results.get("passes"), results.get("passes_in_step")
    if alone and inside:
        lines += [
            "",
            "The compiled passes at B = 1024, µs: alone on the whole batch (`bench_core.py "
            "--passes`) and inside the vector env's step (`bench_core.py --in-step`; `product` "
            "is the physics' product, `rest` the step's Python, output arrays and infos):",
            "",
            "| | " + " | ".join(inside) + " |",
            "|---|" + "---:|" * len(inside),
            "| alone | "
            + " | ".join(f"{alone[k]:.0f}" if k in alone else "" for k in inside)
            + " |",
            "| in the step | " + " | ".join(f"{v:.0f}" for v in inside.values()) + " |",
        ]
    for prof in results.get("profile", []):
        top = ", ".join(
            f"`{r['function'].split('/')[-1]}` {100 * r['own_fraction']:.0f} %"
            for r in prof["top"][:6]
        )
        lines += [
            "",
            f"Where a B = {prof['batch_size']} vector-env step goes (cProfile, own time): {top}.",
        ]
    return "\n".join(lines) + "\n"
