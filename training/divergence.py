"""A diverging ``flexmas-train`` run: how it is recognized (:func:`divergence`) and the last
good state of its model, kept in memory to be checkpointed (:class:`GoodState`,
:func:`good_state_callback`). :mod:`training.run_loop` documents what a run does then.

A run diverges when an update leaves a weight of the policy NaN or infinite (a NaN loss
does: its gradients are NaN), or torch's action distribution refuses the mean or the
standard deviation the weights give (``ValueError: Expected parameter loc ... to
satisfy the constraint Real(), but found invalid values``), which SB3 raises in the
next update's minibatch or at the next env step.
"""

from __future__ import annotations

import copy
from typing import Any

__all__ = ["divergence", "GoodState", "good_state_callback"]


def divergence(model: Any, exc: BaseException | None = None) -> str | None:
    """Why ``model`` diverged (a phrase), or None: a parameter of its policy is NaN or
    infinite, or ``exc`` is torch's refusal of an action distribution's parameters."""
    import torch

    for name, p in model.policy.named_parameters():
        if not bool(torch.isfinite(p).all()):
            bad = p[~torch.isfinite(p)]
            kind = "NaN" if bool(torch.isnan(bad).any()) else f"{float(bad[0]):g}"
            return (
                f"the policy's parameter {name} is {kind} after an update ({bad.numel()} of "
                f"{p.numel()} entries not finite)"
            )
    text = str(exc) if isinstance(exc, ValueError) else ""
    if "to satisfy the constraint" in text and "found invalid values" in text:
        head = text.splitlines()[0].split(", but found")[0]
        return f"torch refused the action distribution ({head.removeprefix('Expected ')})"
    return None


class GoodState:
    """The newest state of a model whose weights were all finite, taken at the start of a
    rollout at most every ``interval`` agent-steps: the weights and optimizers' states,
    the normalization statistics, ``num_timesteps`` (:meth:`restore` puts it back)."""

    def __init__(self, interval: int) -> None:
        self.interval = int(interval)
        self.n: int | None = None
        self._params: dict[str, Any] = {}
        self._tensors: dict[str, Any] = {}
        self._stats: tuple[Any, Any] | None = None

    def offer(self, model: Any) -> None:
        n = int(model.num_timesteps)
        if (self.n is not None and n - self.n < self.interval) or divergence(model) is not None:
            return
        self.n = n
        self._params = copy.deepcopy(model.get_parameters())
        names = model._get_torch_save_params()[1]
        self._tensors = {k: _attr(model, k).detach().clone() for k in names}
        vn = model.get_vec_normalize_env()
        self._stats = None if vn is None else copy.deepcopy((vn.obs_rms, vn.ret_rms))

    def restore(self, model: Any) -> int:
        """Put the state back into ``model``; its agent-steps."""
        assert self.n is not None
        model.set_parameters(copy.deepcopy(self._params), exact_match=True, device="cpu")
        for k, t in self._tensors.items():
            _attr(model, k).data.copy_(t)
        vn = model.get_vec_normalize_env()
        if vn is not None and self._stats is not None:
            vn.obs_rms, vn.ret_rms = copy.deepcopy(self._stats)
        model.num_timesteps = self.n
        return self.n


def _attr(obj: Any, dotted: str) -> Any:
    for part in dotted.split("."):
        obj = getattr(obj, part)
    return obj


def good_state_callback(good: GoodState) -> Any:
    """The SB3 callback that offers the model to ``good`` at the start of each rollout."""
    from stable_baselines3.common.callbacks import BaseCallback

    class TakeGoodState(BaseCallback):
        def _on_rollout_start(self) -> None:
            good.offer(self.model)

        def _on_step(self) -> bool:
            return True

    return TakeGoodState()
