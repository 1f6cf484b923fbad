"""The ``schedule`` mode's knobs: a policy that schedules the co-design's law and thresholds.

Per agent the policy's action is ``[b1, b2, b_phi, a1, a2]`` in ``[-1, 1]`` (clipped), held
for a decision interval (``decision_interval``, default
:data:`~flexmas_env.learning.decisions.DEFAULT_DECISION_INTERVAL`, 10 ms, as ``threshold``):

* ``a_m`` (the last two, as in ``threshold`` and ``residual``): the send-on-delta thresholds
  of input ``m``, ``c_m S_m + r_m |vartheta|``, times ``10**a_m``, around the co-design's
  (:func:`flexmas_env.reference.gains.codesign_send_on_delta_params`);
* ``b_m``: the derivative gain of (26), ``k_m = k_paper,m * k_scale_m`` with
  ``k_scale_m = CODESIGN.k_scale_m * K_RANGE**b_m`` (``exp(b log K_RANGE)``), clipped to
  :data:`flexmas_env.reference.interface.LAW_KNOBS` ``["k_scale"]`` (``K_RANGE = 2.5``:
  0.1 to 0.625 around the co-design's 0.25; 0.1 is the knob's lower bound);
* ``b_phi``: the boundary layer's floor of the agent's rows,
  ``phi_floor = CODESIGN.phi_floor * PHI_RANGE**b_phi`` (``PHI_RANGE = 10``: 0.1 to 10
  around the co-design's 1), clipped to ``LAW_KNOBS["phi_floor"]``; ``phi`` is one number per
  agent-copy (both inputs share it), so this knob is per agent, not per input.

Action 0 is ``send-on-delta-codesign`` (its law :data:`~flexmas_env.reference.interface.
CODESIGN_OPTIONS`, its thresholds) bit for bit: ``K_RANGE**0`` is 1.0 exactly, so the knobs
are the co-design's to the last bit. The knobs reach the law
(:meth:`flexmas_env.reference.law.CommandLaw.set_copy_knobs`) at the decision's first sample,
before its decision: when they change, ``v_k`` is computed again with them.

Which knobs are free (``free_knobs``, a mode option; default all of :data:`SCHEDULE_KNOBS`):
a fixed knob's action entries are ignored, held at 0 (the co-design's value) whatever the
policy gives, and observed as 0. The action keeps its five entries, so a fixed knob changes
neither the spaces nor the loader, and action 0 is still ``send-on-delta-codesign`` bit for
bit: the fixed entries are set to +0.0 (``np.where``), action 0's own value, before the law
or the trigger reads them (:meth:`Schedule.apply`, whose :attr:`Schedule.exponents` are what
:func:`~flexmas_env.learning.decisions.decide` gets).

:class:`Schedule` holds the knobs and the channels' filtered event rates
(``rate_m = sum of the events' impulses 1/dt`` filtered with time constant
:data:`RATE_TAU`, 0.1 s, per sample ``rate <- d rate + (1 - d) flag / dt`` with
``d = exp(-dt / RATE_TAU)``) for :class:`~flexmas_env.learning.decisions.ModeLogic`.
"""

from __future__ import annotations

import math

import numpy as np

from flexmas_env.reference.gains import CODESIGN, paper_gains
from flexmas_env.reference.interface import LAW_KNOBS
from flexmas_env.reference.law import CommandLaw

__all__ = [
    "K_RANGE",
    "PHI_RANGE",
    "RATE_TAU",
    "RATE_SCALE",
    "SCHEDULE_ACTION",
    "SCHEDULE_KNOBS",
    "SCHEDULE_EXTRAS",
    "free_mask",
    "schedule_extra_scale",
    "Schedule",
]

#: The derivative-gain scale's range: ``k_scale = CODESIGN.k_scale * K_RANGE**b``.
K_RANGE = 2.5
#: The boundary-layer floor's range: ``phi_floor = CODESIGN.phi_floor * PHI_RANGE**b_phi``.
PHI_RANGE = 10.0
#: Time constant of the channels' filtered event rates [s].
RATE_TAU = 0.1
#: Scale of the event rates in the observation [events/s] (one event per 1 ms sample).
RATE_SCALE = 1000.0
#: The action's entries per agent.
SCHEDULE_ACTION: tuple[str, ...] = ("b1", "b2", "b_phi", "a1", "a2")
#: The knobs a ``schedule`` policy may be given (``free_knobs``) and their action entries.
SCHEDULE_KNOBS: dict[str, tuple[str, ...]] = {
    "k": ("b1", "b2"),
    "phi": ("b_phi",),
    "thresholds": ("a1", "a2"),
}
#: The mode's extra observation entries after ``err1, err2, s1, s2``: the held action
#: (the knobs' exponents, scale 1) and the channels' event rates (scale :data:`RATE_SCALE`).
SCHEDULE_EXTRAS: tuple[str, ...] = ("kd1", "kd2", "phif", "thr1", "thr2", "rate1", "rate2")


def free_mask(free_knobs: tuple[str, ...]) -> np.ndarray:
    """``(5,)`` bool over :data:`SCHEDULE_ACTION`: the entries of the knobs ``free_knobs``
    (names of :data:`SCHEDULE_KNOBS`, checked by
    :func:`~flexmas_env.learning.mode_setup.check_free_knobs`)."""
    free = {e for name in free_knobs for e in SCHEDULE_KNOBS[name]}
    return np.array([e in free for e in SCHEDULE_ACTION])


def schedule_extra_scale() -> np.ndarray:
    """The scales of :data:`SCHEDULE_EXTRAS`, shape (7,)."""
    return np.array([1.0] * 5 + [RATE_SCALE] * 2)


class Schedule:
    """The ``schedule`` mode's state: the knobs in force and the channels' event rates.

    Parameters
    ----------
    law : CommandLaw
        The mode's law (the co-design's options); its per-copy knobs are set here.
    n_agents : int
    sample_time : float
        ``dt`` [s].
    free_knobs : tuple of str, optional
        The knobs the action sets (names of :data:`SCHEDULE_KNOBS`; default all); the
        others' entries are held at 0.

    Attributes
    ----------
    exponents : ndarray, shape (B, N, 5)
        The held action, clipped, the fixed knobs' entries 0 (the knobs' exponents).
    free : ndarray of bool, shape (5,)
        The free entries of the action (:func:`free_mask`).
    rate : ndarray, shape (B, N, 2)
        Filtered event rates [events/s].
    """

    def __init__(
        self,
        law: CommandLaw,
        n_agents: int,
        sample_time: float,
        free_knobs: tuple[str, ...] = tuple(SCHEDULE_KNOBS),
    ) -> None:
        self.law = law
        self.free = free_mask(free_knobs)
        self._all_free = bool(self.free.all())
        self.n_agents = N = n_agents
        self._k_paper = paper_gains(N, generic=True).k  # the law's unscaled k, (N, 2)
        self._decay = math.exp(-sample_time / RATE_TAU)
        self._gain = (1.0 - self._decay) / sample_time
        self.alloc(0)

    def alloc(self, B: int) -> None:
        """Zero state for ``B`` copies (the co-design's knobs, no events)."""
        N = self.n_agents
        self.exponents = np.zeros((B, N, 5))
        self.rate = np.zeros((B, N, 2))
        self._k = np.zeros((B, N, 2))
        self._phi = np.zeros((B, N))

    def knobs(self, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``k`` ``(..., N, 2)`` and ``phi_floor`` ``(..., N)`` of the exponents ``b``
        ``(..., N, 3)`` (clipped); ``b = 0`` gives the co-design's bit for bit."""
        kk, pk = LAW_KNOBS["k_scale"], LAW_KNOBS["phi_floor"]
        k_scale = np.asarray(CODESIGN.k_scale) * np.exp(b[..., :2] * math.log(K_RANGE))
        np.clip(k_scale, kk.low, kk.high, out=k_scale)
        phi = CODESIGN.phi_floor * np.exp(b[..., 2] * math.log(PHI_RANGE))
        np.clip(phi, pk.low, pk.high, out=phi)
        return self._k_paper * k_scale, phi

    def reset(self, B: int) -> None:
        """Every copy at an episode's start: the co-design's knobs on the law (after its
        reset with ``B`` copies), rates 0."""
        self.alloc(B)
        self._k, self._phi = self.knobs(self.exponents[..., :3])
        self.law.set_copy_knobs(self._k, self._phi)

    def restart(self, mask: np.ndarray) -> None:
        """The copies ``mask`` start an episode: the co-design's knobs, rates 0."""
        self.exponents[mask] = 0.0
        self.rate[mask] = 0.0
        k, phi = self.knobs(self.exponents[..., :3])
        self._k[mask] = k[mask]
        self._phi[mask] = phi[mask]
        self.law.set_copy_knobs(self._k, self._phi)

    def apply(self, action: np.ndarray) -> bool:
        """The knobs of the action ``(B, N, 5)``: clipped, the fixed knobs' entries 0, held in
        :attr:`exponents` (whose last two, the thresholds' exponents, are :func:`.decide`'s);
        True when the law's knobs changed (then ``v_k`` must be computed again)."""
        b = np.clip(action, -1.0, 1.0, dtype=np.float64)
        if not self._all_free:
            b = np.where(self.free, b, 0.0)
        self.exponents = b
        k, phi = self.knobs(b[..., :3])
        if np.array_equal(k, self._k) and np.array_equal(phi, self._phi):
            return False
        self._k, self._phi = k, phi
        self.law.set_copy_knobs(k, phi)
        return True

    def count(self, flags: np.ndarray) -> None:
        """One sample's transmissions ``(B, N, 2)`` bool into the filtered rates."""
        self.rate *= self._decay
        self.rate += flags * self._gain

    def extras(self) -> np.ndarray:
        """The raw extra entries after ``err, s``: ``(B, N, 7)`` (:data:`SCHEDULE_EXTRAS`)."""
        return np.concatenate([self.exponents, self.rate], axis=-1)
