"""Convergence study behind the default ``n_segments`` (printed as a markdown table).

For agent 1 of the paper scenario: relative errors of the first three locked-hub
natural frequencies (T = 0 so that the textbook tip-mass formula applies) and of
the static tip response to a tip force (T = 10.02 N, closed form in
:func:`flexmas_env.physics.beam.static_tip_deflection`), and the cost of one network step.

Run: ``python benchmarks/convergence.py``.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from flexmas_env import NetworkSimulator, paper_scenario  # noqa: E402
from flexmas_env.physics.beam import (  # noqa: E402
    SIGNAL_NAMES,
    cantilever_beta_l,
    clamped_frequencies,
    discretize,
    static_tip_deflection,
    static_tip_solution,
)

SIG = {name: k for k, name in enumerate(SIGNAL_NAMES)}


def study(ns=(10, 20, 40, 80)) -> list[dict]:
    sc = paper_scenario()
    p = sc.manipulators[0]
    p0 = dataclasses.replace(p, T=0.0)
    beta_l = cantilever_beta_l(3, p0.m / (p0.rho * p0.l))
    exact_w = beta_l**2 * np.sqrt(p0.EI / (p0.rho * p0.l**4))
    exact_s = static_tip_deflection(p, 1.0)
    rows = []
    for n in ns:
        w = clamped_frequencies(p0, n)
        model = discretize(p, n)
        y = static_tip_solution(p, n, 1.0)
        sig = model.signals @ np.concatenate([[0.0], y[1:], np.zeros(n + 1)])
        sim = NetworkSimulator(sc, n_segments=n)
        v = np.zeros((1, 6, 2))
        t0 = time.perf_counter()
        for _ in range(2000):
            sim.step(v)
        us = (time.perf_counter() - t0) / 2000 * 1e6
        row = {"n": n, "us_per_step": us}
        for k in range(3):
            row[f"omega{k + 1}"] = w[k] / exact_w[k] - 1
        for name in ("y_tip", "dy_tip", "ddy_root", "dddy_tip"):
            row[name] = sig[SIG[name]] / exact_s[name] - 1
        rows.append(row)
    return rows


def energy_drift(n: int = 20, seconds: float = 2.0) -> float:
    """Largest relative energy drift with c = 0, no input, no d or f, from a deflected start."""
    sc = paper_scenario()
    undamped = tuple(dataclasses.replace(p, c=0.0) for p in sc.manipulators)
    sim = NetworkSimulator(
        dataclasses.replace(sc, manipulators=undamped),
        n_segments=n,
        actuator_nonlinearity=False,
        disturbances=False,
        uncertainties=False,
    )
    s = sim.grid / sim.grid[:, -1:]
    shape = 0.5 * (3 * s**2 - s**3)
    sim.reset(sim.state_from_profile(0.1, 0.05 * shape[None], thetad=0.2, yd=0.3 * shape[None]))
    e0 = sim.energy()
    v = np.zeros((1, sim.n_agents, 2))
    drift = 0.0
    for _ in range(round(seconds / sim.dt)):
        sim.step(v)
        drift = max(drift, float(np.abs(sim.energy() / e0 - 1).max()))
    return drift


def main() -> None:
    rows = study()
    keys = ["omega1", "omega2", "omega3", "y_tip", "dy_tip", "ddy_root", "dddy_tip"]
    heads = ["ω1", "ω2", "ω3", "y(l)", "y'(l)", "y''(0)", "y'''(l)"]
    print("| n | " + " | ".join(heads) + " | µs/step (6 agents) |")
    print("|---" * (len(keys) + 2) + "|")
    for r in rows:
        cells = " | ".join(f"{100 * r[k]:+.3f} %" for k in keys)
        print(f"| {r['n']} | {cells} | {r['us_per_step']:.1f} |")
    print(f"\nrelative energy drift, c = 0, 2 s, n = 20: {energy_drift():.1e}")


if __name__ == "__main__":
    main()
