"""Interchangeable sampled event triggers, vectorized over ``(B, N, 2)`` arrays.

``B`` batch copies, ``N`` agents, 2 inputs (column ``m - 1`` = input ``m``).
Parameters have shape ``(N, 2)`` and broadcast over the batch.

The base class, the sampled order of operations every trigger follows and the
per-copy clocks: :mod:`.trigger_base` (:class:`Trigger`, exported here too).

Integration of the internal variables
-------------------------------------
* Paper (32): ``g_{k+1} = g_k + dt * deltabar * (gamma s_k^2 - e_post^2 + phibar(t_k))``,
  the forward-Euler step docs/model.md section 6.1 specifies. Since the right side of
  (32) does not contain ``g``, this step is also the exact solution with the
  inputs held over the sample.
* [39]: ``n' = -pibar n + epsbar (omega |vartheta| - |e|)`` is integrated
  exactly with the inputs held over the sample:
  ``n_{k+1} = a n_k + (1 - a) / pibar * epsbar * (omega |vartheta_post| - |e_post|)``,
  ``a = exp(-pibar dt)``. At ``dt = 1 ms`` ``pibar dt = 0.02`` and forward Euler
  would be as good; the exact update is the same zero-order-hold convention as
  for ``g`` (and as the plant's simulator), is stable for every ``dt`` and
  keeps ``n > 0`` (see :class:`RelativeThresholdETC`).
"""

from __future__ import annotations

import math
from typing import Any, TypeVar

import numpy as np

from flexmas_env.validation import check_real, readonly

from .compiled import paper_trigger_step
from .gains import (
    Etc39Params,
    Etc43Params,
    PaperDynamicETCParams,
    SendOnDeltaParams,
    paper_alt_trigger_params,
    paper_etc39_params,
    paper_etc43_params,
    paper_trigger_params,
    tuned_send_on_delta_params,
)
from .trigger_base import Trigger, _uniform_or_array

#: np.copyto without its ``__array_function__`` dispatcher (the same C function, ~0.5 us less)
_copyto = getattr(np.copyto, "_implementation", np.copyto)

#: The kernels' "no input is forced" and "every input is forced" (broadcast over every
#: copy, agent and input).
_NO_FORCE = np.zeros((1, 1, 1), dtype=bool)
_ALL_FORCED = np.ones((1, 1, 1), dtype=bool)
#: The kernel's phibar array when it computes phibar itself.
_NO_PHIBAR = np.zeros((1, 1, 1))
#: The operands of :func:`~flexmas_env.reference.compiled.paper_trigger_step` after ``e`` and
#: ``s``, in the order of :class:`~flexmas_env.reference.compiled.TriggerInputs` (a plain
#: tuple: the compiled controller takes it as one record).
_KernelInputs = tuple[
    np.ndarray, np.ndarray, np.ndarray, float, float, np.ndarray, np.ndarray, float, np.ndarray
]


def _forced(force: np.ndarray | None) -> np.ndarray:
    """A trigger kernel's ``force`` argument: 3-D bool, C-contiguous."""
    return _NO_FORCE if force is None else np.ascontiguousarray(force, dtype=bool)


__all__ = [
    "PaperDynamicETC",
    "RelativeThresholdETC",
    "StaticDecayingETC",
    "TimeTriggered",
    "SendOnDeltaETC",
    "send_on_delta",
    "make_trigger",
    "TRIGGER_NAMES",
]


_P = TypeVar("_P", PaperDynamicETCParams, Etc39Params, Etc43Params, SendOnDeltaParams)


def _params_for(params: _P, n_agents: int) -> _P:
    """The parameters broadcast to ``(N, 2)`` arrays (ValueError if another ``N`` is fixed)."""
    return params.broadcast(n_agents)


class PaperDynamicETC(Trigger):
    """The paper's dynamic event trigger (29)-(32).

    Transmit when ``e^2 - gamma s^2 - g - phibar(t) >= 0``, with
    ``d/dt g = deltabar (gamma s^2 - e^2 + phibar)``, ``g(0) = g0``,
    ``phibar(t) = phibar_amplitude exp(-phibar_decay t)``.

    Sampled: ``g_{k+1} = g_k + dt deltabar (gamma s_k^2 - e_post^2 + phibar(t_k))``,
    ``e_post = 0`` where the input transmitted at ``t_k``, else ``e_k``.

    Positivity of ``g``. In continuous time the paper shows (after (32))
    ``g >= g(0) exp(-deltabar t) > 0``. The sampled update keeps that property
    without any clamp: on a hold the rule did not fire, so
    ``e_k^2 - gamma s_k^2 - phibar_k < g_k`` and
    ``g_{k+1} > (1 - dt deltabar) g_k``; on a transmission ``e_post = 0`` and
    ``g_{k+1} >= g_k``. Hence ``g_k >= g0 (1 - dt deltabar)^k > 0`` whenever
    ``dt * deltabar < 1`` (``0.005`` at the paper's ``deltabar1 = 5``, 1 ms).
    The faithful trigger therefore never alters the paper's rule: no clamp at
    0, and :meth:`should_trigger` raises ``ValueError`` if ``dt * deltabar >= 1``
    (where forward Euler of (32) would lose this property).

    Parameters
    ----------
    params : PaperDynamicETCParams
        ``(2,)`` or ``(N, 2)`` arrays.
    g_max : float or None
        Optional upper bound on ``g`` (units of ``v^2``) for the "practical"
        variant: after each update ``g = min(g, g_max)``. ``None`` (default) is
        the paper: ``g`` unbounded.
    """

    name = "paper"

    def __init__(self, params: PaperDynamicETCParams, g_max: float | None = None) -> None:
        super().__init__()
        if not isinstance(params, PaperDynamicETCParams):
            raise TypeError(f"params must be PaperDynamicETCParams, got {type(params).__name__}")
        self.g_max = check_real(g_max, "g_max", low=0.0, low_open=True, optional=True)
        self.params = params
        self._g = np.zeros((0, 0, 2))  # (B, N, 2) from reset()
        self._max_deltabar = float(np.max(params.deltabar))
        self._dt_cached: float | None = None

    def _reset_internal(self, batch_size: int, n_agents: int) -> None:
        p = _params_for(self.params, n_agents)
        self._gamma = p.gamma
        self._deltabar = p.deltabar
        self._amp = p.phibar_amplitude
        self._decay = p.phibar_decay
        self._amp_u = _uniform_or_array(p.phibar_amplitude)
        self._decay_u = _uniform_or_array(p.phibar_decay)
        g0 = np.array(np.broadcast_to(p.g0, (n_agents, 2)), dtype=float)
        if self.g_max is not None:
            np.minimum(g0, self.g_max, out=g0)
        self._g0 = g0
        self._g = np.array(np.broadcast_to(g0, (batch_size, n_agents, 2)))
        self._phibar_t: float | None = None
        self._phibar_v: float | np.ndarray = 0.0
        self._dt_cached = None
        self._t1 = np.zeros(1)  # t_k when it is one number
        self._uniform_phibar = isinstance(self._amp_u, float) and isinstance(self._decay_u, float)
        # the kernel's phibar amplitude and decay when they are uniform (else unused)
        self._amp_f = self._amp_u if isinstance(self._amp_u, float) else math.nan
        self._decay_f = self._decay_u if isinstance(self._decay_u, float) else 0.0
        self._g_cap = math.inf if self.g_max is None else self.g_max

    def _reset_internal_copies(self, mask: np.ndarray) -> None:
        self._g[mask] = self._g0

    def phibar(self, t: float) -> np.ndarray:
        """``phibar(t) = phibar_amplitude exp(-phibar_decay t)``, shape (N, 2)."""
        return self._amp * np.exp(-self._decay * t)

    def _phibar_at(self, t: float | np.ndarray) -> float | np.ndarray:
        # phibar(t_k) is needed by the decision and by the update: compute it once per sample;
        # a Python float when the parameters are the same for every agent and input
        if isinstance(t, np.ndarray):  # per-copy times: the scalar code for each copy
            if isinstance(self._amp_u, float) and isinstance(self._decay_u, float):
                amp, dec = self._amp_u, self._decay_u
                return np.array([amp * math.exp(-dec * tb) for tb in t.tolist()])[:, None, None]
            return np.stack([self.phibar(tb) for tb in t.tolist()])
        if self._phibar_t != t:
            if isinstance(self._amp_u, float) and isinstance(self._decay_u, float):
                self._phibar_v = self._amp_u * math.exp(-self._decay_u * t)
            else:
                self._phibar_v = self.phibar(t)
            self._phibar_t = t
        return self._phibar_v

    def _dt_deltabar(self, dt: float) -> np.ndarray:
        if self._dt_cached != dt:
            if dt * self._max_deltabar >= 1.0:
                raise ValueError(
                    f"dt * deltabar = {dt * self._max_deltabar} >= 1: the sampled update of "
                    "(32) would no longer keep g > 0; use a smaller dt"
                )
            self._dtdb = dt * self._deltabar
            self._dt_cached = dt
        return self._dtdb

    def should_trigger(
        self,
        e: np.ndarray,
        s: np.ndarray,
        vartheta: np.ndarray,
        t: float | np.ndarray,
        dt: float,
    ) -> np.ndarray:
        if dt * self._max_deltabar >= 1.0:
            self._dt_deltabar(dt)  # raises the ValueError
        return Trigger.should_trigger(self, e, s, vartheta, t, dt)

    def _step_forced(
        self,
        force: np.ndarray,
        e: np.ndarray,
        s: np.ndarray,
        vartheta: np.ndarray,
        t: float | np.ndarray,
        dt: float,
    ) -> np.ndarray:
        return self._step(e, s, vartheta, t, dt, force)

    def _kernel_inputs(
        self, t: float | np.ndarray, dt: float, force: np.ndarray | None
    ) -> _KernelInputs:
        """The arguments of :func:`~flexmas_env.reference.compiled.paper_trigger_step` after
        ``e`` and ``s``: ``g``, ``gamma``, the times (B,) or (1,), ``phibar``'s amplitude
        and decay (NaN when they differ between agents or inputs) or its values
        (3-D), ``dt deltabar``, the bound of ``g`` and the forced inputs (3-D bool)."""
        dtdb = self._dtdb if self._dt_cached == dt else self._dt_deltabar(dt)
        if isinstance(t, float):
            self._t1[0] = t
            t_arr = self._t1
        else:
            t_arr = np.ascontiguousarray(t, dtype=float)
        pb: np.ndarray
        if self._uniform_phibar:
            amp, dec, pb = self._amp_f, self._decay_f, _NO_PHIBAR
        else:
            amp, dec = math.nan, 0.0
            values = np.asarray(self._phibar_at(t))
            pb = np.ascontiguousarray(values.reshape((-1,) * (3 - values.ndim) + values.shape))
        g_cap = self._g_cap
        return self._g, self._gamma, t_arr, amp, dec, pb, dtdb, g_cap, _forced(force)

    def _fused_inputs(self, t: np.ndarray, dt: float) -> _KernelInputs:
        """:meth:`_kernel_inputs` for a caller that runs the kernel itself (the
        controller's fused step; ``t`` the copies' times (B,)), with :meth:`_decide`'s
        first-sample bookkeeping: on a first sample every input is forced, after
        :meth:`reset_copies` the restarted copies'."""
        if self._first:
            self._first = False
            self._first_copies = None
            return self._kernel_inputs(t, dt, _ALL_FORCED)
        fc = self._first_copies
        self._first_copies = None
        return self._kernel_inputs(t, dt, fc)

    def _step(
        self,
        e: np.ndarray,
        s: np.ndarray,
        vartheta: np.ndarray,
        t: float | np.ndarray,
        dt: float,
        force: np.ndarray | None = None,
    ) -> np.ndarray:
        # q = gamma s^2 + phibar; w = q - e^2 is the right side of (32) / deltabar with the
        # pre-decision error. The rule (31) fires where e^2 - gamma s^2 - g - phibar >= 0,
        # i.e. where w + g <= 0; there the post-decision error is 0 and the forcing is q.
        # One kernel (flexmas_env.reference.compiled.paper_trigger_step).
        trig = np.empty(self._batch_shape, dtype=bool)
        paper_trigger_step(e, s, *self._kernel_inputs(t, dt, force), trig)
        return trig

    def _advance(
        self,
        trig: np.ndarray,
        e: np.ndarray,
        s: np.ndarray,
        vartheta: np.ndarray,
        t: float | np.ndarray,
        dt: float,
    ) -> None:
        # the transmitted inputs (all of them on a first sample) advance with e_post = 0,
        # which is the kernel's forced decision
        self._step(e, s, vartheta, t, dt, trig)

    @property
    def g(self) -> np.ndarray:
        """Internal variable ``g``, shape (B, N, 2) (read-only view)."""
        if self._shape is None:
            raise RuntimeError("call reset() first")
        return readonly(self._g)

    @property
    def internal(self) -> np.ndarray | None:
        return None if self._shape is None else self.g


class RelativeThresholdETC(Trigger):
    """The relative-threshold dynamic trigger of the paper's ref. [39].

    Transmit when ``pi (|e| - omega |vartheta|) - n >= 0``, with
    ``d/dt n = -pibar n + epsbar (omega |vartheta| - |e|)``, ``n(0) = n0``.

    Sampled (exact for the linear decay, inputs held over the sample):
    ``n_{k+1} = a n_k + (1 - a)/pibar * epsbar (omega |vartheta_post| - |e_post|)``,
    ``a = exp(-pibar dt)``; where the input transmitted ``vartheta_post = v_k =
    vartheta - e`` and ``e_post = 0``, else both are the pre-decision values.

    ``n`` stays positive: on a hold ``omega |vartheta| - |e| > -n_k / pi`` so
    ``n_{k+1} > (a - (1 - a) epsbar / (pibar pi)) n_k`` (``> 0.98 n_k`` with the
    paper's numbers at 1 ms); on a transmission the forcing is ``>= 0``.

    Parameters
    ----------
    params : Etc39Params
        ``(2,)`` or ``(N, 2)`` arrays.
    """

    name = "etc-39"

    def __init__(self, params: Etc39Params) -> None:
        super().__init__()
        if not isinstance(params, Etc39Params):
            raise TypeError(f"params must be Etc39Params, got {type(params).__name__}")
        self.params = params
        self._n = np.zeros((0, 0, 2))  # (B, N, 2) from reset()
        self._dt_cached: float | None = None

    def _reset_internal(self, batch_size: int, n_agents: int) -> None:
        p = _params_for(self.params, n_agents)
        self._pi = p.pi
        self._pibar = p.pibar
        self._omega = p.omega
        self._epsbar = p.epsbar
        self._n0 = np.array(np.broadcast_to(p.n0, (n_agents, 2)), dtype=float)
        self._n = np.array(np.broadcast_to(self._n0, (batch_size, n_agents, 2)))
        self._dt_cached = None

    def _reset_internal_copies(self, mask: np.ndarray) -> None:
        self._n[mask] = self._n0

    def _coefficients(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        if self._dt_cached != dt:
            self._a = np.exp(-self._pibar * dt)
            self._b = (-np.expm1(-self._pibar * dt) / self._pibar) * self._epsbar
            self._dt_cached = dt
        return self._a, self._b

    def _step_forced(
        self,
        force: np.ndarray,
        e: np.ndarray,
        s: np.ndarray,
        vartheta: np.ndarray,
        t: float | np.ndarray,
        dt: float,
    ) -> np.ndarray:
        return self._step(e, s, vartheta, t, dt, force)

    def _step(
        self,
        e: np.ndarray,
        s: np.ndarray,
        vartheta: np.ndarray,
        t: float | np.ndarray,
        dt: float,
        force: np.ndarray | None = None,
    ) -> np.ndarray:
        ae, av, w = self._bufs
        np.abs(e, out=ae)
        np.abs(vartheta, out=av)
        # decision: pi (|e| - omega |vartheta|) - n >= 0
        np.multiply(self._omega, av, out=w)
        np.subtract(ae, w, out=w)
        w *= self._pi
        w -= self._n
        trig = w >= 0.0
        if force is not None:  # restarted copies: a first sample
            trig |= force
        if trig.any():
            # post-decision: vartheta_post = v = vartheta - e, e_post = 0 where transmitted
            np.subtract(vartheta, e, out=w)
            np.abs(w, out=av, where=trig)
            _copyto(ae, 0.0, where=trig)
        self._update_n(ae, av, dt)
        return trig

    def _update_n(self, ae_post: np.ndarray, av_post: np.ndarray, dt: float) -> None:
        a, b = self._coefficients(dt)
        w = self._bufs[2]
        np.multiply(self._omega, av_post, out=w)
        w -= ae_post  # forcing omega |vartheta_post| - |e_post|
        w *= b
        self._n *= a
        self._n += w

    def _advance(
        self,
        trig: np.ndarray,
        e: np.ndarray,
        s: np.ndarray,
        vartheta: np.ndarray,
        t: float | np.ndarray,
        dt: float,
    ) -> None:
        ae, av, _ = self._bufs
        vartheta_post = np.where(trig, vartheta - e, vartheta)
        np.abs(vartheta_post, out=av)
        np.abs(e, out=ae)
        _copyto(ae, 0.0, where=trig)
        self._update_n(ae, av, dt)

    @property
    def n(self) -> np.ndarray:
        """Internal variable ``n``, shape (B, N, 2) (read-only view)."""
        if self._shape is None:
            raise RuntimeError("call reset() first")
        return readonly(self._n)

    @property
    def internal(self) -> np.ndarray | None:
        return None if self._shape is None else self.n


class StaticDecayingETC(Trigger):
    """The static trigger with a decaying threshold of the paper's ref. [43].

    Transmit when ``e^2 - o s^2 - eps exp(-epsdecay t) >= 0``. No internal variable.

    Parameters
    ----------
    params : Etc43Params
        ``(2,)`` or ``(N, 2)`` arrays.
    """

    name = "etc-43"

    def __init__(self, params: Etc43Params) -> None:
        super().__init__()
        if not isinstance(params, Etc43Params):
            raise TypeError(f"params must be Etc43Params, got {type(params).__name__}")
        self.params = params

    def _reset_internal(self, batch_size: int, n_agents: int) -> None:
        p = _params_for(self.params, n_agents)
        self._o = p.o
        self._eps = p.eps
        self._epsdecay = p.epsdecay
        self._decay_u = _uniform_or_array(p.epsdecay)

    def threshold_offset(self, t: float) -> np.ndarray:
        """The decaying part ``eps exp(-epsdecay t)``, shape (N, 2)."""
        return self._eps * np.exp(-self._epsdecay * t)

    def _offset(self, t: float) -> np.ndarray:
        if isinstance(self._decay_u, float):
            return self._eps * math.exp(-self._decay_u * t)
        return self.threshold_offset(t)

    def _step(
        self,
        e: np.ndarray,
        s: np.ndarray,
        vartheta: np.ndarray,
        t: float | np.ndarray,
        dt: float,
    ) -> np.ndarray:
        e2, os2, _ = self._bufs
        if isinstance(t, np.ndarray):  # per-copy times: the scalar code for each copy
            offset = np.stack([self._offset(tb) for tb in t.tolist()])
        else:
            offset = self._offset(t)
        np.multiply(e, e, out=e2)
        np.multiply(s, s, out=os2)
        os2 *= self._o
        e2 -= os2
        e2 -= offset
        return e2 >= 0.0


def send_on_delta(
    e: np.ndarray, vartheta: np.ndarray, c_abs: np.ndarray, r: np.ndarray
) -> np.ndarray:
    """The mixed send-on-delta decision ``|e| >= c_abs + r |vartheta|``, bool.

    Parameters
    ----------
    e : ndarray, shape (B, N, 2)
        Pre-decision error ``vartheta_{k-1} - v_k`` (raw, unclipped) [N, N m].
    vartheta : ndarray, shape (B, N, 2)
        Held command ``vartheta_{k-1}`` before the decision (raw) [N, N m].
    c_abs : ndarray, broadcastable to (B, N, 2)
        Absolute threshold ``c_m S_m`` [N, N m].
    r : ndarray, broadcastable to (B, N, 2)
        Relative threshold ``r_m`` (dimensionless).
    """
    return np.abs(e) >= c_abs + r * np.abs(vartheta)


class SendOnDeltaETC(Trigger):
    """The mixed send-on-delta trigger: ``|vartheta_{k-1} - v_k| >= c S + r |vartheta_{k-1}|``.

    A classic rule, not the paper's (the strongest hand-tuned reference, see
    :data:`flexmas_env.reference.gains.TUNED_SEND_ON_DELTA`). No internal variable.

    Parameters
    ----------
    params : SendOnDeltaParams
        ``c`` (a fraction of the action scale) and ``r``, ``(2,)`` or ``(N, 2)``.
    scale : array_like, shape (N, 2)
        ``S``: the env's action scale per agent and input [N, N m].
    """

    name = "send-on-delta"

    def __init__(self, params: SendOnDeltaParams, scale: np.ndarray) -> None:
        super().__init__()
        if not isinstance(params, SendOnDeltaParams):
            raise TypeError(f"params must be SendOnDeltaParams, got {type(params).__name__}")
        S = np.asarray(scale, dtype=float)
        if S.ndim != 2 or S.shape[1] != 2 or not np.all(np.isfinite(S) & (S > 0)):
            raise ValueError(f"scale must be a finite positive (N, 2) array, got {scale!r}")
        self.params = params
        self.scale = S

    def _reset_internal(self, batch_size: int, n_agents: int) -> None:
        if self.scale.shape != (n_agents, 2):
            raise ValueError(f"scale is for {self.scale.shape[0]} agents, not {n_agents}")
        p = _params_for(self.params, n_agents)
        self.c_abs = p.c * self.scale  # (N, 2) [N, N m]
        self.r = p.r

    def set_thresholds(self, c: np.ndarray, r: np.ndarray) -> None:
        """Per-copy parameters (a sweep): ``c``, ``r`` broadcastable to ``(B, N, 2)``.

        Call after :meth:`reset`; ``c`` is a fraction of the action scale as in
        :class:`SendOnDeltaParams`. The next :meth:`reset` restores :attr:`params`.
        """
        if self._shape is None:
            raise RuntimeError("SendOnDeltaETC: call reset() before set_thresholds()")
        c = np.broadcast_to(np.asarray(c, dtype=float), self._shape)
        r = np.broadcast_to(np.asarray(r, dtype=float), self._shape)
        if not (np.all(np.isfinite(c) & (c > 0)) and np.all(np.isfinite(r) & (r >= 0))):
            raise ValueError("SendOnDeltaETC: c must be finite and > 0, r finite and >= 0")
        self.c_abs = c * self.scale
        self.r = r

    def _step(
        self,
        e: np.ndarray,
        s: np.ndarray,
        vartheta: np.ndarray,
        t: float | np.ndarray,
        dt: float,
    ) -> np.ndarray:
        return send_on_delta(e, vartheta, self.c_abs, self.r)


class TimeTriggered(Trigger):
    """Transmit at every sample (the time-triggered controller)."""

    name = "time"

    def _step(
        self,
        e: np.ndarray,
        s: np.ndarray,
        vartheta: np.ndarray,
        t: float | np.ndarray,
        dt: float,
    ) -> np.ndarray:
        return np.ones(self._batch_shape, dtype=bool)

    def _step_forced(
        self,
        force: np.ndarray,
        e: np.ndarray,
        s: np.ndarray,
        vartheta: np.ndarray,
        t: float | np.ndarray,
        dt: float,
    ) -> np.ndarray:
        return self._step(e, s, vartheta, t, dt)


#: The names :func:`make_trigger` accepts.
TRIGGER_NAMES: tuple[str, ...] = (
    "paper",
    "paper-alt",
    "etc-39",
    "etc-43",
    "time",
    "send-on-delta",
)


def make_trigger(name: str, n_agents: int = 6, **options: Any) -> Trigger:
    """Build a trigger with the paper's parameters (docs/model.md section 6).

    Parameters
    ----------
    name : str
        ``"paper"`` (29)-(32) with the default set, ``"paper-alt"`` the same rule
        with the second set of section 4, ``"etc-39"``, ``"etc-43"``, ``"time"``,
        ``"send-on-delta"`` (the tuned mixed rule; needs ``scale=``, the action scale).
    n_agents : int
        ``N``; the parameters are broadcast to ``(N, 2)``.
    **options
        Passed to the trigger's constructor (e.g. ``g_max`` for the paper rule).

    Returns
    -------
    Trigger
        Not yet reset: call ``reset(batch_size, n_agents)`` before use.
    """
    if name == "paper":
        trig: Trigger = PaperDynamicETC(paper_trigger_params(n_agents), **options)
    elif name == "paper-alt":
        trig = PaperDynamicETC(paper_alt_trigger_params(n_agents), **options)
        trig.name = "paper-alt"
    elif name == "etc-39":
        trig = RelativeThresholdETC(paper_etc39_params(n_agents), **options)
    elif name == "etc-43":
        trig = StaticDecayingETC(paper_etc43_params(n_agents), **options)
    elif name == "time":
        trig = TimeTriggered(**options)
    elif name == "send-on-delta":
        if "scale" not in options:
            raise ValueError("the send-on-delta trigger needs scale= (the env's action scale)")
        trig = SendOnDeltaETC(tuned_send_on_delta_params(n_agents), **options)
    else:
        raise ValueError(
            f"unknown trigger {name!r}; allowed names: {', '.join(repr(n) for n in TRIGGER_NAMES)}"
        )
    return trig
