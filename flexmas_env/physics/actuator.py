"""Actuator nonlinearity: backlash (a discrete play operator), then saturation.

Specification: ``docs/model.md`` section 2 (the paper's (2)-(3)). For each agent ``i``
and input ``m`` (1: tip force [N], 2: hub torque [N m]) the command ``v`` (the
event-held ``vartheta``) passes a backlash with slope ``p > 0`` and offsets
``Br > 0 > Bl``, then a saturation to ``[uL, uR]``::

    tau_k = clip(tau_{k-1}, p*(v_k - Br), p*(v_k - Bl))      backlash
    u_k   = min(max(tau_k, uL), uR)                          saturation

``tau`` follows the right line ``p*(v - Br)`` while a rising ``v`` pushes it, the
left line ``p*(v - Bl)`` while a falling ``v`` pushes it, and otherwise keeps its
value: reversing ``v`` crosses a dead band of width ``Br - Bl`` (in command units)
during which the output holds.

The simulator uses arrays of shape ``(B, N, 2)`` (batch, agent, input). ``v`` is in the
units of ``tau / p``; ``tau`` and ``u`` are in N (input 1) and N m (input 2).

:class:`Actuator` runs the one compiled implementation of the step,
:func:`flexmas_env.physics.pointwise.backlash` (through
:func:`~flexmas_env.physics.pointwise.actuate`); the readable element-wise NumPy formulas
the tests check it against are :func:`flexmas_env.physics.formulas.backlash` and
:func:`~flexmas_env.physics.formulas.saturate`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from flexmas_env.physics import pointwise as _kernels
from flexmas_env.physics.parameters import ActuatorParams

__all__ = ["Actuator"]

_FIELDS = ("p", "Br", "Bl", "uL", "uR")
_RULES = {"p": ">0", "Br": ">0", "Bl": "<0", "uL": "<0", "uR": ">0"}


def _check_rule(name: str, values: np.ndarray, rule: str) -> None:
    ok = {">0": values > 0, "<0": values < 0}[rule]
    ok &= np.isfinite(values)
    if not ok.all():
        agent, inp = (int(k) for k in np.argwhere(~ok)[0])
        words = {">0": "> 0", "<0": "< 0"}[rule]
        raise ValueError(
            f"Actuator: field {name!r} must be finite and {words}; got {values[agent, inp]} "
            f"for manipulator_{agent + 1}, input {inp + 1}"
        )


class Actuator:
    """Stateful backlash + saturation for a batch of agents with two inputs each.

    Parameters
    ----------
    p, Br, Bl, uL, uR : array_like
        Slope (> 0), right (> 0) and left (< 0) backlash offsets, lower (< 0) and
        upper (> 0) saturation bounds, each broadcastable to the common shape
        ``(N, 2)`` (per agent, per input). Without ``n_agents``, their broadcast
        shape must itself be ``(N, 2)``.
    batch_size : int, default 1
        Number ``B`` of independent copies (environments) simulated together.
    nonlinear : bool, default True
        ``False`` gives the ideal actuator: ``u = tau = v`` (no backlash, no
        saturation); the parameters are still validated and stored.
    n_agents : int, optional
        Number of agents ``N``; lets all parameters be scalars or per-input pairs.

    Attributes
    ----------
    shape : tuple of int
        ``(B, N, 2)``, the shape of ``v``, ``tau`` and ``u``.
    p, Br, Bl, uL, uR : ndarray, shape (N, 2)
        The parameters (read-only).

    Notes
    -----
    Call once per physics step: ``u = actuator(v)``. The call does no Python loop
    and no temporary allocation beyond the returned array (or none with ``out=``);
    it costs about 4 us for ``(B, N, 2) = (1, 6, 2)``. ``v`` is not checked for
    NaN per call (for speed): a NaN command makes ``u`` NaN and leaves ``tau`` NaN
    until :meth:`reset`. Infinite commands are harmless (the output saturates and
    ``tau`` returns to a finite value at the next finite command).
    """

    def __init__(
        self,
        p: np.ndarray | Sequence[Sequence[float]] | float,
        Br: np.ndarray | Sequence[Sequence[float]] | float,
        Bl: np.ndarray | Sequence[Sequence[float]] | float,
        uL: np.ndarray | Sequence[Sequence[float]] | float,
        uR: np.ndarray | Sequence[Sequence[float]] | float,
        batch_size: int = 1,
        nonlinear: bool = True,
        n_agents: int | None = None,
    ) -> None:
        raw = {"p": p, "Br": Br, "Bl": Bl, "uL": uL, "uR": uR}
        arrays: dict[str, np.ndarray] = {}
        for name, value in raw.items():
            try:
                arrays[name] = np.asarray(value, dtype=np.float64)
            except (TypeError, ValueError) as exc:
                raise ValueError(
                    f"Actuator: field {name!r} must be an array of real numbers, got {value!r}"
                ) from exc
        if n_agents is not None:
            if isinstance(n_agents, bool) or not isinstance(n_agents, (int, np.integer)):
                raise ValueError(f"Actuator: n_agents must be an integer, got {n_agents!r}")
            if n_agents < 1:
                raise ValueError(f"Actuator: n_agents must be >= 1, got {n_agents}")
            target: tuple[int, ...] = (int(n_agents), 2)
        else:
            try:
                target = np.broadcast_shapes(*(a.shape for a in arrays.values()))
            except ValueError as exc:
                shapes = ", ".join(f"{k}: {a.shape}" for k, a in arrays.items())
                raise ValueError(
                    f"Actuator: parameter shapes are not broadcastable ({shapes})"
                ) from exc
            if len(target) != 2 or target[1] != 2 or target[0] < 1:
                shapes = ", ".join(f"{k}: {a.shape}" for k, a in arrays.items())
                raise ValueError(
                    "Actuator: parameters must broadcast to shape (N, 2) (agent, input), "
                    f"got {target} ({shapes}); pass n_agents= to broadcast scalars or pairs"
                )
        for name, arr in arrays.items():
            try:
                full = np.array(np.broadcast_to(arr, target), dtype=np.float64)
            except ValueError as exc:
                raise ValueError(
                    f"Actuator: field {name!r} of shape {arr.shape} does not broadcast to "
                    f"{target} (agent, input)"
                ) from exc
            _check_rule(name, full, _RULES[name])
            full.flags.writeable = False
            arrays[name] = full

        if isinstance(batch_size, bool) or not isinstance(batch_size, (int, np.integer)):
            raise ValueError(f"Actuator: batch_size must be an integer, got {batch_size!r}")
        if batch_size < 1:
            raise ValueError(f"Actuator: batch_size must be >= 1, got {batch_size}")

        self.p: np.ndarray = arrays["p"]
        self.Br: np.ndarray = arrays["Br"]
        self.Bl: np.ndarray = arrays["Bl"]
        self.uL: np.ndarray = arrays["uL"]
        self.uR: np.ndarray = arrays["uR"]
        self.nonlinear = bool(nonlinear)
        self.batch_size = int(batch_size)
        self.n_agents = int(target[0])
        self.shape: tuple[int, int, int] = (self.batch_size, self.n_agents, 2)
        self._tau = np.zeros(self.shape)
        #: ``p, Br, Bl, uL, uR`` stacked, ``(5, N, 2)`` (the compiled step's operand; writeable:
        #: numba checks a read-only array more slowly at each call).
        self.stacked = np.ascontiguousarray(
            np.stack([self.p, self.Br, self.Bl, self.uL, self.uR])
        )

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(
            {k: v.copy() if isinstance(v, np.ndarray) else v for k, v in state.items()}
        )

    @classmethod
    def from_params(
        cls,
        actuator_params_seq: Sequence[ActuatorParams],
        batch_size: int = 1,
        nonlinear: bool = True,
    ) -> Actuator:
        """Build from one :class:`~flexmas_env.physics.parameters.ActuatorParams` per agent.

        Parameters
        ----------
        actuator_params_seq : sequence of ActuatorParams
            Agent ``i``'s parameters at position ``i`` (``N >= 1`` entries).
        batch_size : int, default 1
        nonlinear : bool, default True

        Returns
        -------
        Actuator
        """
        seq = list(actuator_params_seq)
        if not seq:
            raise ValueError("Actuator.from_params: need at least one ActuatorParams")
        for k, ap in enumerate(seq):
            if not isinstance(ap, ActuatorParams):
                raise ValueError(
                    f"Actuator.from_params: entry {k} must be an ActuatorParams, got {ap!r}"
                )
        p, Br, Bl, uL, uR = (np.array([getattr(ap, name) for ap in seq]) for name in _FIELDS)
        return cls(p, Br, Bl, uL, uR, batch_size=batch_size, nonlinear=nonlinear)

    # ------------------------------------------------------------------ state
    @property
    def tau(self) -> np.ndarray:
        """Backlash output state, shape ``(B, N, 2)`` (a read-only view) [N or N m]."""
        view = self._tau.view()
        view.flags.writeable = False
        return view

    def reset(self, tau0: np.ndarray | float | None = None, mask: np.ndarray | None = None) -> None:
        """Reset the backlash state of all copies, or of the copies selected by ``mask``.

        Parameters
        ----------
        tau0 : array_like, optional
            Initial backlash output, broadcastable to ``(B, N, 2)`` (with a mask: to
            ``(M, N, 2)``, ``M`` the number of selected copies); default 0
            (docs/model.md section 2).
        mask : ndarray of bool, shape (B,), optional
            The copies to reset; the others keep their state.
        """
        if mask is None:
            idx: slice | np.ndarray = slice(None)
            shape = self.shape
        else:
            m = np.asarray(mask)
            if m.dtype != bool or m.shape != (self.batch_size,):
                raise ValueError(
                    f"Actuator.reset: mask must be a boolean array of shape ({self.batch_size},)"
                )
            idx = np.flatnonzero(m)
            shape = (idx.size, self.n_agents, 2)
        if tau0 is None:
            self._tau[idx] = 0.0
            return
        try:
            arr = np.asarray(tau0, dtype=np.float64)
            full = np.broadcast_to(arr, shape)
        except (TypeError, ValueError) as exc:
            raise ValueError(
                f"Actuator.reset: tau0 must be real and broadcastable to {shape}, got {tau0!r}"
            ) from exc
        if not np.isfinite(full).all():
            raise ValueError("Actuator.reset: tau0 must be finite")
        self._tau[idx] = full

    def __call__(self, v: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Advance the backlash one step with command ``v`` and return ``u``.

        Parameters
        ----------
        v : ndarray
            Command, shape ``(B, N, 2)`` (or broadcastable to it) [units of ``tau / p``].
        out : ndarray, shape (B, N, 2), optional
            Where to write ``u``; a new array otherwise.

        Returns
        -------
        ndarray, shape (B, N, 2)
            Actuator output ``u`` [N or N m], in ``[uL, uR]`` when ``nonlinear``.
            With ``nonlinear=False``: ``u = v`` (and ``tau = v``).
        """
        if type(v) is not np.ndarray or v.shape != self.shape:
            v = self._coerce(v)
        if out is None:
            out = np.empty(self.shape)
        _kernels.actuate(v, self._tau, self.stacked, self.nonlinear, out)
        return out

    def _coerce(self, v: ArrayLike) -> np.ndarray:
        try:
            arr = np.asarray(v, dtype=np.float64)
            return np.broadcast_to(arr, self.shape)
        except (TypeError, ValueError) as exc:
            raise ValueError(
                f"Actuator: v of shape {np.shape(v)} does not broadcast to {self.shape} "
                "(batch, agent, input)"
            ) from exc

    # ------------------------------------------------------------ derived
    @property
    def unsaturated_command_range(self) -> tuple[np.ndarray, np.ndarray]:
        """Commands ``v`` for which an unsaturated output is reachable, per agent and input.

        Returns ``(v_min, v_max) = (uL/p + Bl, uR/p + Br)``, each of shape ``(N, 2)``.

        Derivation: after a step with command ``v`` the backlash output lies in
        ``[p*(v - Br), p*(v - Bl)]`` (which point depends on the history). For
        ``v >= uR/p + Br`` the lower end ``p*(v - Br) >= uR``: the output is
        saturated at ``uR`` whatever the history (the rising branch reaches ``uR``
        exactly there); for ``v <= uL/p + Bl`` the upper end ``p*(v - Bl) <= uL``:
        saturated at ``uL`` (the falling branch reaches ``uL`` there). Strictly
        inside the interval some backlash state gives an output in ``(uL, uR)``.
        Commands beyond it are wasted; it is also the smallest interval a command
        must sweep to drive the output to both bounds. Paper values
        (``docs/model.md`` section 2): ``[-16.77, 16.87]`` (input 1), ``[-20.1, 20.2]``
        (input 2).

        With ``nonlinear=False`` there is no saturation: ``(-inf, +inf)``.
        """
        if not self.nonlinear:
            inf = np.full((self.n_agents, 2), np.inf)
            return -inf, inf.copy()
        return self.uL / self.p + self.Bl, self.uR / self.p + self.Br

    @property
    def always_unsaturated_command_range(self) -> tuple[np.ndarray, np.ndarray]:
        """Commands ``v`` whose output is unsaturated whatever the history.

        Returns ``(uL/p + Br, uR/p + Bl)``, each of shape ``(N, 2)``: there
        ``uL < p*(v - Br)`` and ``p*(v - Bl) < uR``, so the whole interval of
        possible backlash outputs lies inside ``(uL, uR)`` (open interval; empty
        if ``(uR - uL)/p <= Br - Bl``). With ``nonlinear=False``: ``(-inf, +inf)``.
        """
        if not self.nonlinear:
            inf = np.full((self.n_agents, 2), np.inf)
            return -inf, inf.copy()
        return self.uL / self.p + self.Br, self.uR / self.p + self.Bl

    def __repr__(self) -> str:
        return (
            f"Actuator(n_agents={self.n_agents}, batch_size={self.batch_size}, "
            f"nonlinear={self.nonlinear})"
        )
