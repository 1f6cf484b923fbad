"""The benchmarks' ``--seeds`` argument: ``"A-B"`` (inclusive), ``"A"`` or ``"A,B,..."``,
read by the project's one seed parser (:func:`training.run_config.parse_seeds`: integers in
``[0, 2**32)``, no repeats) with an optional least seed (the tuning scripts take training
seeds only, ``>= 100000``, disjoint from the evaluation seeds)."""

from __future__ import annotations

import argparse
from collections.abc import Callable

from training.errors import ConfigError
from training.run_config import parse_seeds

__all__ = ["seeds_arg"]


def seeds_arg(minimum: int = 0) -> Callable[[str], list[int]]:
    """An argparse ``type`` reading ``--seeds`` into a list of seeds ``>= minimum``."""

    def read(text: str) -> list[int]:
        value: object = [int(t) for t in text.split(",")] if "," in text else text
        try:
            seeds = parse_seeds(value, "--seeds")
        except (ConfigError, ValueError) as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
        if min(seeds) < minimum:
            raise argparse.ArgumentTypeError(
                f"--seeds: seeds >= {minimum} only (training seeds), got {text!r}"
            )
        return seeds

    return read
