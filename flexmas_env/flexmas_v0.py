"""``flexmas_v0``: the versioned PettingZoo module (as PettingZoo's own environments have).

It exports :func:`env` (the AEC form), :func:`parallel_env` (the parallel form, the
native one) and :data:`raw_env` (the unwrapped parallel class). The implementation,
with its documentation (spaces, rewards, starting state, episode end, arguments,
examples), is :class:`flexmas_env.envs.parallel.FlexMASParallelEnv`; ``docs/environment.md``
is the same text for readers of the repository.

Importing it registers ``flexmas_env/flexmas-v0`` in PettingZoo's registries.
"""

from __future__ import annotations

from pettingzoo.utils.conversions import (  # type: ignore[import-untyped]  # no types
    parallel_to_aec,
)

from flexmas_env.envs.parallel import ENV_ID, FlexMASParallelEnv

__all__ = ["env", "parallel_env", "raw_env"]

#: The unwrapped parallel environment class (PettingZoo's own environments make
#: ``raw_env`` the AEC class; here it is the parallel class, ``env()`` the AEC form).
raw_env = FlexMASParallelEnv


def parallel_env(**kwargs) -> FlexMASParallelEnv:
    """The ``flexmas_v0`` parallel environment; keyword arguments in
    :class:`~flexmas_env.envs.parallel.FlexMASParallelEnv`'s documentation."""
    return FlexMASParallelEnv(**kwargs)


def env(**kwargs):
    """The AEC form of ``flexmas_v0`` (``parallel_to_aec``, order-enforced)."""
    return parallel_to_aec(FlexMASParallelEnv(**kwargs))


def _register() -> None:
    """Register ``flexmas_env/flexmas-v0`` in PettingZoo's registries (once)."""
    try:
        from pettingzoo import (  # type: ignore[import-untyped]  # PettingZoo has no types
            aec_registry,
            parallel_registry,
            register,
        )
    except ImportError:  # PettingZoo without a registry
        return
    if ENV_ID not in parallel_registry:
        register("parallel", ENV_ID, entry_point="flexmas_env.flexmas_v0:parallel_env")
    if ENV_ID not in aec_registry:
        register("aec", ENV_ID, entry_point="flexmas_env.flexmas_v0:env")


_register()
