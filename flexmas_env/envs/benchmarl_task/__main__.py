"""``python -m flexmas_env.envs.benchmarl_task algorithm=mappo task=flexmas/paper [overrides]``.

BenchMARL's own Hydra entry point (``benchmarl.run.hydra_experiment``: the same config groups,
overrides and outputs) with the flexmas tasks registered and their YAML on Hydra's search
path (``hydra.searchpath``, put first on the command line). Outputs go where BenchMARL's go:
Hydra's run folder (``outputs/<date>/<time>/`` under the working directory, or
``hydra.run.dir=...``), or ``experiment.save_folder``.
"""

from __future__ import annotations

import sys

from flexmas_env.envs.benchmarl_task import SEARCH_PATH


def main(argv: list[str] | None = None) -> None:
    """Run BenchMARL's Hydra entry point with the flexmas tasks on the search path."""
    args = list(sys.argv[1:] if argv is None else argv)
    if any(a.lstrip("+~").startswith("hydra.searchpath") for a in args):
        raise SystemExit(
            "flexmas_env.envs.benchmarl_task: hydra.searchpath is set by this entry point "
            f"({SEARCH_PATH}); add folders with a config's defaults instead"
        )
    sys.argv = [sys.argv[0], f"hydra.searchpath=[{SEARCH_PATH}]", *args]
    from benchmarl.run import hydra_experiment

    hydra_experiment()


if __name__ == "__main__":
    main()
