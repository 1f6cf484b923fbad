"""The base class of the sampled event triggers: :class:`Trigger`.

``B`` batch copies, ``N`` agents, 2 inputs (column ``m - 1`` = input ``m``).
Parameters have shape ``(N, 2)`` and broadcast over the batch.

Sampled order (docs/model.md section 6.1; the paper (29)-(32) is continuous-time)
---------------------------------------------------------------------------------
At sample ``k`` (time ``t_k``), the controller has produced its raw command
``v_k`` and sliding variable ``s_k``. The caller passes

* ``e = vartheta_{k-1} - v_k``: the measurement error *before* the decision
  (held command minus raw command),
* ``s = s_k``,
* ``vartheta = vartheta_{k-1}``: the held command *before* the decision,
* ``t = t_k`` and the sample period ``dt``.

:meth:`Trigger.should_trigger` then

1. decides with the *pre-decision* values ``e``, ``s``, ``vartheta`` and the
   *current* internal variable (``g_k`` or ``n_k``) and time ``t_k``; the
   first call after :meth:`Trigger.reset` triggers every input (``t_1 = 0``);
2. forms the *post-decision* values: where an input triggers, the held command
   becomes ``v_k = vartheta - e`` and the error becomes 0; elsewhere both keep
   their pre-decision values;
3. advances the internal variable from ``t_k`` to ``t_k + dt`` with the
   post-decision values held constant over the sample (zero-order hold) and
   ``s_k``, ``t_k``.

It returns the boolean transmit flags, shape ``(B, N, 2)``. Applying the
flags (``vartheta_k = where(flags, v_k, vartheta_{k-1})``) and counting events
is the caller's job.

Batch copies with their own clocks
----------------------------------
The ``B`` copies may be at different times (a vector env restarts each copy
on its own): ``t`` is a float (every copy at ``t_k``) or an array of shape
``(B,)`` (copy ``b`` at ``t[b]``). :meth:`Trigger.reset_copies` (or
``reset(B, N, mask=...)``) re-initializes the internal variables of the
masked copies and makes their next call a first sample (every input of those
copies transmits) while the other copies continue. Each copy's flags and
internal variable are bit-identical to running that copy alone, with its own
scalar ``t`` and its own resets: the time-dependent terms are evaluated per
copy by the same scalar code (``math.exp``), and a restarted copy takes the
first-sample update.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any

import numpy as np

from flexmas_env.validation import check_int

__all__ = ["Trigger"]


def _uniform_or_array(a: np.ndarray) -> float | np.ndarray:
    """A Python float if every entry of ``a`` is equal (cheaper to broadcast), else ``a``."""
    flat = a.ravel()
    return float(flat[0]) if np.all(flat == flat[0]) else a


class Trigger(ABC):
    """A sampled event trigger for ``B`` batch copies of ``N`` agents with 2 inputs.

    Subclasses implement :meth:`_step` (decide with the pre-decision values,
    then advance the internal variable with the post-decision values; see the
    module docstring for the order of operations) and, if they have an
    internal variable, :meth:`_advance` (used on the first sample, which always
    transmits), :meth:`_reset_internal_copies` and :meth:`_step_forced` (for
    :meth:`reset_copies`: a step in which the restarted copies transmit every
    input and advance as on a first sample). The hot path works in
    preallocated ``(B, N, 2)`` buffers: at ``B = 1, N = 6`` one call costs a
    few microseconds; a scalar ``t`` (or per-copy times that are all equal)
    takes it without any extra allocation.
    """

    #: The name under which :func:`make_trigger` builds it.
    name: str = ""

    def __init__(self) -> None:
        self._shape: tuple[int, int, int] | None = None
        self._first = True
        # (B, 1, 1) bool: copies whose next call is a first sample (masked reset), or None
        self._first_copies: np.ndarray | None = None

    # -- interface ---------------------------------------------------------------------
    def reset(self, batch_size: int, n_agents: int, mask: np.ndarray | None = None) -> None:
        """Set the internal variables to their initial values; the next call is the first sample.

        Parameters
        ----------
        batch_size : int
            ``B`` >= 1.
        n_agents : int
            ``N`` >= 1; must match the parameters' ``N`` if they have one.
        mask : array of bool, shape (B,), optional
            Reset only these copies (:meth:`reset_copies`); ``batch_size`` and
            ``n_agents`` must then be the current ones. None (default) resets all.
        """
        b = check_int(batch_size, "batch_size", low=1)
        n = check_int(n_agents, "n_agents", low=1)
        if mask is not None:
            if self._shape != (b, n, 2):
                raise ValueError(
                    f"a masked reset keeps the shape {self._shape}; got batch_size={b}, "
                    f"n_agents={n} (reset without a mask to change it)"
                )
            self.reset_copies(mask)
            return
        self._shape = (b, n, 2)
        self._first = True
        self._first_copies = None
        self._bufs = tuple(np.zeros((b, n, 2)) for _ in range(3))
        self._reset_internal(b, n)

    @property
    def _batch_shape(self) -> tuple[int, int, int]:
        """``(B, N, 2)`` of the last :meth:`reset` (RuntimeError before the first)."""
        shape = self._shape
        if shape is None:
            raise RuntimeError(f"{type(self).__name__}: call reset() first")
        return shape

    def reset_copies(self, mask: np.ndarray) -> None:
        """Restart the masked batch copies; the others continue undisturbed.

        The masked copies' internal variables go back to their initial values
        and their next call is a first sample (all their inputs transmit), as
        after :meth:`reset` for a trigger of their own.

        Parameters
        ----------
        mask : array of bool, shape (B,)
            True for the copies to restart.
        """
        shape = self._shape
        if shape is None:
            raise RuntimeError(f"{type(self).__name__}: call reset() before reset_copies()")
        m = np.asarray(mask)
        if m.shape != (shape[0],) or m.dtype != bool:
            raise ValueError(
                f"mask must be a bool array of shape ({shape[0]},), got {m.dtype} {m.shape}"
            )
        if not m.any():
            return
        self._reset_internal_copies(m)
        if self._first:
            return  # every copy's next call is a first sample already
        if m.all():
            self._first = True
            self._first_copies = None
            return
        m3 = m[:, None, None]
        fc = self._first_copies
        self._first_copies = m3.copy() if fc is None else (fc | m3)

    def should_trigger(
        self,
        e: np.ndarray,
        s: np.ndarray,
        vartheta: np.ndarray,
        t: float | np.ndarray,
        dt: float,
    ) -> np.ndarray:
        """Decide which inputs transmit at this sample, then advance the internal variable.

        Parameters
        ----------
        e : ndarray, shape (B, N, 2)
            Pre-decision measurement error ``vartheta_{k-1} - v_k`` (units of ``v``).
        s : ndarray, shape (B, N, 2)
            The controller's sliding variables ``s_m`` at this sample.
        vartheta : ndarray, shape (B, N, 2)
            Held command ``vartheta_{k-1}`` before the decision (units of ``v``).
        t : float or ndarray, shape (B,)
            Sample time ``t_k`` [s]: one for every copy, or one per copy.
        dt : float
            Sample period [s], > 0: the internal variable goes to ``t_k + dt``.

        Returns
        -------
        ndarray of bool, shape (B, N, 2)
            True where the input transmits (``vartheta_k = v_k``, one event). A
            new array at every call (the caller may keep it).
        """
        shape = self._shape
        if shape is None:
            raise RuntimeError(f"{type(self).__name__}: call reset() before should_trigger()")
        if not isinstance(t, float):
            t = self._sample_times(t)
        if not dt > 0:
            raise ValueError(f"dt must be > 0, got {dt!r}")
        if (
            getattr(e, "shape", None) != shape
            or getattr(s, "shape", None) != shape
            or getattr(vartheta, "shape", None) != shape
        ):
            raise ValueError(
                f"e, s and vartheta must have shape {shape}, got {np.shape(e)}, "
                f"{np.shape(s)} and {np.shape(vartheta)}"
            )
        return self._decide(e, s, vartheta, t, dt)

    def _decide(
        self,
        e: np.ndarray,
        s: np.ndarray,
        vartheta: np.ndarray,
        t: float | np.ndarray,
        dt: float,
    ) -> np.ndarray:
        """:meth:`should_trigger` without its checks, for a caller whose arguments are right
        by construction (the controller): ``(B, N, 2)`` float64 arrays, ``t`` a float
        or an array (B,) of times that differ, ``dt > 0``."""
        if self._first:
            self._first = False
            self._first_copies = None
            trig = np.ones(self._batch_shape, dtype=bool)
            self._advance(trig, e, s, vartheta, t, dt)
            return trig
        fc = self._first_copies
        if fc is None:
            return self._step(e, s, vartheta, t, dt)
        self._first_copies = None
        return self._step_forced(fc, e, s, vartheta, t, dt)

    def _sample_times(self, t: Any) -> float | np.ndarray:
        """``t`` as a float, or as a float64 array (B,) when the copies' times differ."""
        a = np.asarray(t, dtype=float)
        if a.ndim == 0:
            return float(a)
        b = self._batch_shape[0]
        if a.shape != (b,):
            raise ValueError(f"t must be a float or an array of shape ({b},), got shape {a.shape}")
        t0 = a[0]
        if np.all(a == t0):
            return float(t0)  # one clock: the scalar path (bit-identical)
        return a

    @property
    def internal(self) -> np.ndarray | None:
        """The internal variable, shape (B, N, 2) (read-only view), or None if there is none.

        After :meth:`should_trigger` at ``t_k`` it holds the value for ``t_k + dt``.
        """
        return None

    # -- hooks ---------------------------------------------------------------------------
    def _reset_internal(self, batch_size: int, n_agents: int) -> None:  # noqa: B027
        """Reset the internal variables (default: nothing)."""

    def _reset_internal_copies(self, mask: np.ndarray) -> None:
        """Reset the internal variables of the copies ``mask`` (B,) (default: nothing).

        A subclass with an internal variable must override it and
        :meth:`_step_forced` (the default refuses, rather than restart a copy wrongly).
        """
        if self.internal is not None:
            raise NotImplementedError(
                f"{type(self).__name__} has an internal variable but does not implement "
                "_reset_internal_copies(); it cannot restart single copies"
            )

    def _step_forced(
        self,
        force: np.ndarray,
        e: np.ndarray,
        s: np.ndarray,
        vartheta: np.ndarray,
        t: float | np.ndarray,
        dt: float,
    ) -> np.ndarray:
        """:meth:`_step` with every input of the copies ``force`` (B, 1, 1) transmitting.

        Those copies are at their first sample after :meth:`reset_copies`; the
        internal variable must advance with their forced decision. The default
        (right for a trigger without an internal variable) ors the flags.
        """
        return np.logical_or(self._step(e, s, vartheta, t, dt), force)

    @abstractmethod
    def _step(
        self,
        e: np.ndarray,
        s: np.ndarray,
        vartheta: np.ndarray,
        t: float | np.ndarray,
        dt: float,
    ) -> np.ndarray:
        """Decide (pre-decision values), advance (post-decision values); bool (B, N, 2).

        ``t`` is a float, or an array (B,) of per-copy times when they differ.
        """

    def _advance(  # noqa: B027
        self,
        trig: np.ndarray,
        e: np.ndarray,
        s: np.ndarray,
        vartheta: np.ndarray,
        t: float | np.ndarray,
        dt: float,
    ) -> None:
        """Advance the internal variable with post-decision values (default: nothing)."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r}, shape={self._shape})"
