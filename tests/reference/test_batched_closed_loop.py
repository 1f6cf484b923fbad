"""The reference controller on a vector env against single-env runs, closed loop.

The batch layout changes the last bits of some matrix products; the closed loop
can amplify them. docs/environment.md documents the tolerances measured by
``benchmarks/closed_loop_tolerance.py`` (20 s runs, largest over 8 seeds): for the
faithful controller the tracking integrals move by up to 1.3e-3 and the event
counts by up to 0.44 % under a one-ulp perturbation, and no more between layouts;
the practical controller does not move measurably (relative 1e-14). This test runs
shorter episodes and asserts the documented bounds, and that a batched run is
bit-identical to itself on rerun.
"""

from __future__ import annotations

import pytest

from benchmarks.closed_loop_tolerance import RANDOMIZED, batched_run, rel, single_run

#: Documented tolerances (docs/environment.md, "Equality, stated precisely"), per variant.
TOLERANCE = {
    "faithful": {"iae_alpha1": 2e-3, "iae_alpha2": 2e-3, "events": 5e-3, "min_margin": 1e-9},
    "practical": {"iae_alpha1": 1e-12, "iae_alpha2": 1e-12, "events": 0.0, "min_margin": 1e-12},
}
SEEDS = [100, 101, 102]


@pytest.mark.parametrize("variant", ["practical", "faithful"])
def test_batched_controller_run_matches_single_runs_within_the_documented_tolerance(variant):
    kwargs = {**RANDOMIZED, "horizon": 1.5}
    batch = batched_run(SEEDS, kwargs, variant)
    again = batched_run(SEEDS, kwargs, variant)
    assert batch == again  # bit-identical to itself with the same layout
    for seed, got in zip(SEEDS, batch, strict=True):
        ref = single_run(seed, kwargs, variant)
        for metric, tol in TOLERANCE[variant].items():
            assert rel(got[metric], ref[metric]) <= tol, (seed, metric, got[metric], ref[metric])
