"""The numbers the paper prints for its results: event counts, Table 1, the Theorem-1 check.

The paper's section 4 (the paper is cited in ``docs/model.md``, References), as
``docs/model.md`` section 7 reads them. What the reference controller runs with (gains and
trigger parameters) is :mod:`flexmas_env.reference.gains`; these are what the paper reports
for it, for the comparisons (:mod:`baselines.table1`, :mod:`flexmas_env.reference.theorem`,
``benchmarks/reference_report.py``). Read-only mappings.
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType

__all__ = [
    "PAPER_N_SAMPLES",
    "PAPER_EVENT_COUNTS",
    "PAPER_MAX_RATES",
    "PAPER_TABLE1",
    "PAPER_THEOREM_NUMBERS",
]

#: Samples the paper's rates refer to (paper section 4: "209/20000"): 20 s at 1 ms.
PAPER_N_SAMPLES: int = 20000

#: Events per agent (agents 1..6) over PAPER_N_SAMPLES samples, paper section 4.
PAPER_EVENT_COUNTS: Mapping[str, tuple[int, ...]] = MappingProxyType(
    {
        "input1": (112, 209, 138, 132, 110, 183),
        "input2": (200, 216, 159, 161, 135, 195),
    }
)

#: Maximum event rate over agents [%], paper section 4: 209/20000 and 216/20000.
PAPER_MAX_RATES: Mapping[str, float] = MappingProxyType({"input1": 1.045, "input2": 1.08})

#: Table 1 (agent 1): (events of input 1, events of input 2, max rate [%]), keyed by the
#: trigger names of :func:`flexmas_env.reference.triggers.make_trigger`. The rate is
#: agent 1's larger count over 20000 (287/20000 = 1.435 %, 271/20000 = 1.355 %, 200/20000 = 1 %).
PAPER_TABLE1: Mapping[str, tuple[int, int, float]] = MappingProxyType(
    {
        "etc-39": (217, 287, 1.435),
        "etc-43": (143, 271, 1.355),
        "paper": (112, 200, 1.00),
    }
)

#: The check numbers the paper prints for Theorem 1 (section 4), by condition. Our
#: computation (flexmas_env.reference.theorem) does not reproduce most of them: see its
#: module docstring.
PAPER_THEOREM_NUMBERS: Mapping[str, float | tuple[float, float]] = MappingProxyType(
    {
        "varsigma": 12.5,  # varsigma_1i = varsigma_2i = varsigma_3i = 12.5
        "Xi": 0.9762,  # printed as "kappa = 0.9762"; Xi of (39)-(40)
        "54a": 18.7550,  # lambda_m(mu c) - lambda_M(mu rho Hbar)
        "54b": 24.0,  # lambda_m(nu k1 - mu m)
        "55a": 2.8,  # lambda_m(nu k2 - mu Ih)
        "55b": (4.5, 3.7),  # min{kappa_mi - deltabar_mi gamma_mi - 1/2} = min{4.5, 3.7}
        "55b_min": 3.7,
        "55c": (1.5, 0.5),  # min{deltabar_mi - 1/2} = min{1.5, 0.5}
        "55c_min": 0.5,
    }
)
