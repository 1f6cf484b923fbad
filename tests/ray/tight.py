"""Scenarios whose episodes end on the first step (``{"factory": "tests.ray.tight:scenario"}``)."""

from __future__ import annotations

import dataclasses

import flexmas_env


def scenario(h: float = 1.0) -> flexmas_env.NetworkScenario:
    """The paper's network with the output constraint (8) tightened to ``|beta_m,i| < h``.

    ``h = 1`` is violated on the first step from rest (every copy terminates); with
    ``h = 4`` and ``init_angle = 0.1`` only some initial states violate it at once.
    """
    return dataclasses.replace(flexmas_env.paper_scenario(), h_lo=(h, h), h_hi=(h, h))
