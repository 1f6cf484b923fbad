"""Exact zero-order-hold stepping of a batch of manipulator networks.

The semi-discrete system of each agent (:mod:`flexmas_env.physics.beam`) is linear
apart from the nonlinear part of the modelling uncertainties:

    zd = A z + Bz F,   F = u + d(t) + f_lin(z) + f_nl(z, t)

* ``f_lin`` (the paper's ``0.1 y'''(l)`` and ``0.2 y''(0)``) is a linear map of the
  boundary signals, so it is folded into ``A`` exactly.
* Over one step of length ``dt`` the actuator output ``u`` is held (it is what a
  sampled controller applies), the disturbance is taken at the step's midpoint
  ``d(t + dt/2)`` (the midpoint rule: second order in ``dt`` for a smooth ``d``)
  and ``f_nl`` at the step's start (its terms are small and bounded:
  ``0.2 sin(x) xd`` and ``0.1 i sin(theta thetad)``; first order in ``dt``).
* The step is then the exact ZOH discretization ``z+ = Phi z + Gamma F`` with
  ``[[Phi, Gamma], [0, I]] = expm([[A, Bz], [0, 0]] dt)``. It is exact for the
  linear part at any ``n`` and ``dt``: explicit schemes would need
  ``omega_max dt < 2``, which fails beyond 10 segments at 1 ms (docs/model.md section 1).

The matrices shared by the copies are computed once per distinct (parameters, n,
dt, linear gain) and cached (:data:`STEP_CACHE`). One step of ``B`` copies of ``N``
agents is a batched matrix product that also returns the boundary signals of the new state,
one per span of :data:`~flexmas_env.core.threads.SPAN` copies (the spans run on the
engine's threads, :mod:`flexmas_env.core.threads`); there is no Python loop over
agents or grid points.

Copies are independent
----------------------
* **Clocks**: every copy has its own step count (:attr:`NetworkSimulator.step_counts`,
  :attr:`NetworkSimulator.times`); :meth:`NetworkSimulator.reset` with a
  ``mask`` restarts some copies while the others go on (autoreset).
* **Parameters**: :meth:`NetworkSimulator.set_parameters` gives copies their own
  manipulator parameters (e.g. a randomized spread; :mod:`flexmas_env.core.copy_parameters`).
  Their step blocks are built in batches by
  :func:`~flexmas_env.physics.step_blocks.write_step_blocks` (the one construction of every
  block: the matrices
  of all sets assembled at once, one ``scipy.linalg.expm`` per set) and held once, in
  the simulator's per-copy store (no cache keeps a second copy; a copy whose
  parameters do not change keeps its blocks). The step is then one batched
  matrix-vector product per agent-copy instead of one matrix product per agent
  (slower: see the benchmark). The simulator is never rebuilt.
* **Disturbance phases**: :meth:`NetworkSimulator.set_disturbance_phase` gives each
  copy its own phases of a :class:`~flexmas_env.physics.disturbances.SinusoidalDisturbance`.
* **Time-dependent forces** take each copy's own time. A sinusoidal disturbance and
  the paper's uncertainty are evaluated for all copies at once; a user's
  disturbance ``d(t)`` or uncertainty ``fn(signals, t)`` of a scalar time is called
  once per distinct time among the copies (the documented slower path; once per
  step while all clocks agree).

State layout: ``z`` has shape ``(B, N, 2 n + 2)`` with
``z = [theta, y_1..y_n, thetad, yd_1..yd_n]`` (the clamp node ``y_0 = 0`` is not
stored; :meth:`NetworkSimulator.profiles` puts it back).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Protocol, cast

import numpy as np

from flexmas_env.core import passes as _k
from flexmas_env.core.copy_parameters import CopyParametersMixin
from flexmas_env.core.threads import CopySpans, resolve_threads
from flexmas_env.network.scenario import NetworkScenario
from flexmas_env.physics.actuator import Actuator
from flexmas_env.physics.arrays import aligned, fresh_arrays
from flexmas_env.physics.beam import MIN_SEGMENTS, SIGNAL_NAMES, discretize
from flexmas_env.physics.energies import EnergyMixin
from flexmas_env.physics.parameters import check_int, check_range
from flexmas_env.physics.step_blocks import N_SIGNALS, step_block

_SIG = {name: k for k, name in enumerate(SIGNAL_NAMES)}


class _Sinusoid(Protocol):
    """What the simulator reads of a sinusoidal disturbance (any disturbance with
    ``at_times`` and ``phase``, e.g. :class:`~flexmas_env.physics.disturbances.
    SinusoidalDisturbance`): ``offset + sum_k amplitude sin(omega t + phase)``."""

    offset: np.ndarray
    amplitude: np.ndarray
    omega: np.ndarray
    phase: np.ndarray

    def at_times(self, t: np.ndarray) -> np.ndarray: ...

__all__ = [
    "NetworkSimulator",
    "DEFAULT_SEGMENTS",
    "MAX_SEGMENTS",
]

#: Default number of segments; see the convergence table in the README.
DEFAULT_SEGMENTS = 20
#: Largest number of segments: the step matrix of one agent is ``(2 n + 2)^2``
#: (about 2 MB at n = 500) and its exponential costs ``O(n^3)``; the convergence study
#: shows n = 160 resolving every quantity to 0.01 %.
MAX_SEGMENTS = 500


class NetworkSimulator(CopyParametersMixin, EnergyMixin):
    """``B`` independent copies of an ``N``-agent network, stepped exactly.

    Parameters
    ----------
    scenario : NetworkScenario
        Plants, actuators, disturbance and uncertainty.
    n_segments : int
        Finite-difference segments per beam (``MIN_SEGMENTS`` to ``MAX_SEGMENTS``).
    dt : float
        Step [s], > 0.
    batch_size : int
        Number of independent copies ``B`` (>= 1).
    actuator_nonlinearity : bool
        Backlash and saturation on (True) or an ideal actuator ``u = v``.
    disturbances, uncertainties : bool
        Switch the scenario's ``d`` and ``f`` on or off.
    num_threads : int, optional
        Threads that step the copies (:mod:`flexmas_env.core.threads`: every result is
        the same for any number); default :func:`~flexmas_env.core.threads.resolve_threads`'s
        (``FLEXMAS_NUM_THREADS``, else 1).

    Notes
    -----
    Arrays use the layout ``(B, N, ...)``. :meth:`step` takes the held commands
    ``v`` ``(B, N, 2)`` and returns the actuator outputs ``u``. Internally the
    state lives in the ``(N, B, ...)`` layout of the batched product;
    :attr:`z_nb` and :attr:`signals_nb` expose it without a transpose.
    """

    def __init__(
        self,
        scenario: NetworkScenario,
        n_segments: int = DEFAULT_SEGMENTS,
        dt: float = 1e-3,
        batch_size: int = 1,
        *,
        actuator_nonlinearity: bool = True,
        disturbances: bool = True,
        uncertainties: bool = True,
        num_threads: int | None = None,
    ) -> None:
        """Long for what a simulator holds: the models, the step blocks, the actuators, the buffers
        and the forces, each set up once."""
        n_segments = check_int("simulator", "n_segments", n_segments, MIN_SEGMENTS)
        if n_segments > MAX_SEGMENTS:
            raise ValueError(
                f"simulator: field 'n_segments' must be an integer in [{MIN_SEGMENTS}, "
                f"{MAX_SEGMENTS}], got {n_segments}"
            )
        batch_size = check_int("simulator", "batch_size", batch_size, 1)
        if num_threads is not None:
            num_threads = check_int("simulator", "num_threads", num_threads, 1)
        dt = check_range("simulator", "dt", dt, ">0")
        self.scenario = scenario
        self.n_segments = n = int(n_segments)
        self.dt = float(dt)
        self.batch_size = B = int(batch_size)
        self.n_agents = N = scenario.n_agents
        self.disturbance = scenario.disturbance if disturbances else None
        self.uncertainty = scenario.uncertainty if uncertainties else None

        self.models = tuple(discretize(p, n) for p in scenario.manipulators)
        S = self.models[0].n_state
        self.n_state = S
        gains = (
            np.asarray(self.uncertainty.linear_gain, float)
            if self.uncertainty is not None
            else np.zeros((N, 2, N_SIGNALS))
        )
        if gains.shape != (N, 2, N_SIGNALS):
            raise ValueError(
                f"uncertainty: field 'linear_gain' must have shape {(N, 2, N_SIGNALS)}, "
                f"got {gains.shape}"
            )
        self._gains = gains
        # G maps the row [z, F] to the row [z+, F-slot (zeros), signals(z+)]
        self._G = aligned(
            np.stack(
                [step_block(p, n, self.dt, gains[i]) for i, p in enumerate(scenario.manipulators)]
            )
        )
        self._Gc = None  # per-copy blocks (N, B, S + 2, X) once needed (.copy_parameters)
        self._coef = None  # per-copy (N, B, 6): PARAMETER_FIELDS
        self._names = {}  # (agent, copy): a name not the scenario's
        self._signal_maps = np.stack([m.signals for m in self.models])  # (N, nsig, S)
        self._M = np.stack([m.M for m in self.models])
        self._K = np.stack([m.K for m in self.models])
        self._C = np.stack([m.C for m in self.models])
        self._kv_diag = np.stack([np.diag(m.kinetic_vib) for m in self.models])[:, None, :]
        self._grid = np.stack([m.s for m in self.models])  # (N, n + 1)
        self._basis = None
        # the vibration energy's operands (see vibration_operands), built on first use
        self._vib_shared = None
        self._vib_per_copy = None

        self.actuator = Actuator.from_params(
            scenario.actuators, batch_size=B, nonlinear=actuator_nonlinearity
        )
        # ping-pong buffers in the (N, B, .) layout for the batched product
        self._buf = aligned(np.zeros((N, B, S + 2 + N_SIGNALS)))
        self._nxt = aligned(np.zeros_like(self._buf))
        self._k = np.zeros(B, dtype=np.int64)
        self._k_uniform = True
        #: The copies' spans and the threads that step them (:mod:`flexmas_env.core.threads`).
        self.spans = CopySpans(B, resolve_threads(num_threads))
        d = self.disturbance
        self._sinusoidal = hasattr(d, "at_times") and hasattr(d, "phase")
        #: The disturbance when it is sinusoidal (tabulated; per-copy phases), else None.
        self._sinusoid = cast(_Sinusoid, d) if self._sinusoidal else None
        # per-copy disturbance phases (B, N, 2, K), or None while the scenario's are shared
        self._phase: np.ndarray | None = None
        if self._sinusoid is not None and np.ndim(self._sinusoid.phase) == 4:
            ph = self._sinusoid.phase
            self._phase = np.array(np.broadcast_to(ph, (B, *ph.shape[-3:])))
        self._time_invariant_f = bool(getattr(self.uncertainty, "time_invariant", False))
        # the paper's uncertainty is evaluated inside the step's pass; any other is called
        coef = getattr(self.uncertainty, "kernel_coef", None)
        self._f_coef = np.zeros((0, 2)) if coef is None else np.ascontiguousarray(coef, float)
        self._f_sig = np.array([_SIG[k] for k in ("x_tip", "xd_tip", "theta", "thetad")])
        self._no_force = np.zeros((N, 0, 2))
        self.reset()

    # ------------------------------------------------------------------ state
    @property
    def t(self) -> float:
        """Current time [s] of every copy (``k dt``), while all copies share one clock.

        Raises ``RuntimeError`` once copies have their own clocks (after a masked
        reset); use :attr:`times` then.
        """
        if not self._k_uniform:
            raise RuntimeError(
                "simulator: the copies have their own clocks (a masked reset); use .times"
            )
        return int(self._k[0]) * self.dt

    @property
    def times(self) -> np.ndarray:
        """Current time of each copy [s], shape ``(B,)`` (``k_b dt``)."""
        return self._k * self.dt

    @property
    def step_count(self) -> int:
        """Steps taken since the last reset, while all copies share one clock."""
        if not self._k_uniform:
            raise RuntimeError(
                "simulator: the copies have their own clocks (a masked reset); use .step_counts"
            )
        return int(self._k[0])

    @property
    def step_counts(self) -> np.ndarray:
        """Steps taken by each copy since its last reset, shape ``(B,)`` int (a copy)."""
        return self._k.copy()

    @property
    def z(self) -> np.ndarray:
        """State, shape ``(B, N, 2 n + 2)`` (a read-only view)."""
        v = self._buf[..., : self.n_state].transpose(1, 0, 2)
        v.flags.writeable = False
        return v

    @property
    def z_nb(self) -> np.ndarray:
        """State in the internal ``(N, B, 2 n + 2)`` layout (read-only view)."""
        v = self._buf[..., : self.n_state]
        v.flags.writeable = False
        return v

    @property
    def signals_nb(self) -> np.ndarray:
        """Boundary signals in the internal ``(N, B, n_signals)`` layout (read-only view)."""
        v = self._buf[..., self.n_state + 2 :]
        v.flags.writeable = False
        return v

    # ------------------------------------------- the interface of the compiled passes
    @property
    def rows(self) -> np.ndarray:
        """The current rows ``(N, B, S + 2 + n_signals)``, ``[z (S), F (2), signals (z)]``.

        The array itself, not a copy: the engine's compiled passes
        (:mod:`flexmas_env.core.passes`) read the state and the signals from it in place
        and :func:`~flexmas_env.core.passes.drive` writes the force slot. It is the
        current buffer until the next :meth:`step` (which swaps two buffers): read it
        again after each step. Use :attr:`z`, :attr:`signals` for read-only views.
        """
        return self._buf

    @property
    def clocks(self) -> np.ndarray:
        """Each copy's step count ``(B,)`` int64 (time ``clocks * dt``): the array itself,
        which the compiled passes read (use :attr:`step_counts` for a copy)."""
        return self._k

    @property
    def force_slot(self) -> int:
        """Where the force ``F`` sits in a row of :attr:`rows` (``S``)."""
        return self.n_state

    @property
    def signal_slot(self) -> int:
        """Where the signals start in a row of :attr:`rows` (``S + 2``)."""
        return self.n_state + 2

    @property
    def kinetic_diagonal(self) -> np.ndarray:
        """The diagonal of each agent's vibrational kinetic matrix ``(N, n + 1)`` [kg]
        (the scenario's parameters; ``1/2 sum_j kv_j yd_j^2`` is the kinetic part)."""
        return self._kv_diag[:, 0, :]

    @property
    def signal_maps(self) -> np.ndarray:
        """The linear maps ``(N, n_signals, S)`` from an agent's state to its boundary
        signals (:attr:`flexmas_env.physics.beam.BeamModel.signals`)."""
        return self._signal_maps

    @property
    def last_force(self) -> np.ndarray:
        """Total boundary force ``F = u + d + f_nl`` applied in the last step, ``(B, N, 2)``.

        The linear uncertainty part is inside the step matrix and not included.
        """
        return self._buf[..., self.n_state : self.n_state + 2].transpose(1, 0, 2)

    @property
    def grid(self) -> np.ndarray:
        """Grid of each agent, ``(N, n + 1)`` [m], clamp node included."""
        return self._grid

    def reset(self, z0: np.ndarray | None = None, mask: np.ndarray | None = None) -> None:
        """Set the state (default: all zero), the actuators and the clock of some copies.

        Parameters
        ----------
        z0 : ndarray, shape (N, 2 n + 2), (M, N, 2 n + 2) or (B, N, 2 n + 2), optional
            ``M`` = the number of selected copies; with a full ``(B, ...)`` array
            and a mask, the rows of the selected copies are used.
        mask : ndarray of bool, shape (B,), optional
            The copies to reset (default: all); the others continue untouched.
        """
        S = self.n_state
        idx = self._copies(mask)
        M = self.batch_size if isinstance(idx, slice) else idx.size
        if isinstance(idx, np.ndarray) and M == 0:
            return
        if z0 is None:
            z = np.zeros((M, self.n_agents, S))
        else:
            z = np.asarray(z0, float)
            if z.ndim == 3 and z.shape[0] == self.batch_size and M != self.batch_size:
                z = z[idx]
            try:
                z = np.broadcast_to(z, (M, self.n_agents, S))
            except ValueError:
                raise ValueError(
                    f"simulator: field 'z0' must have shape ({M}, {self.n_agents}, {S}) or "
                    f"({self.n_agents}, {S}), got {np.shape(z0)}"
                ) from None
            if not np.all(np.isfinite(z)):
                raise ValueError("simulator: field 'z0' must be finite")
        buf = self._buf
        buf[:, idx, :S] = z.transpose(1, 0, 2)
        buf[:, idx, S : S + 2] = 0.0
        buf[:, idx, S + 2 :] = np.einsum("nks,nbs->nbk", self._signal_maps, buf[:, idx, :S])
        self._nxt[:, idx] = 0.0
        if isinstance(idx, slice):
            self._dchunk: list[np.ndarray] = []
            self._dchunk_start = 0
        self.actuator.reset(mask=mask)
        self._k[idx] = 0
        self._k_uniform = bool(np.all(self._k == self._k[0]))

    def get_rows(self, rows: np.ndarray) -> dict[str, Any]:
        """The whole state of the copies ``rows`` (indices), for :meth:`set_rows`.

        The beams' state with the held force slot and the signals, the clocks, the
        actuators' play, the copies' parameters and disturbance phases (None where the
        copies share the scenario's).
        """
        rows = np.asarray(rows, dtype=np.int64)
        return {
            "buf": self._buf[:, rows].transpose(1, 0, 2).copy(),
            "k": self._k[rows].copy(),
            "tau": self.actuator._tau[rows].copy(),
            "params": None
            if self._coef is None
            else [self.copy_parameters(b) for b in rows.tolist()],
            "phase": None if self._phase is None else self._phase[rows].copy(),
        }

    def set_rows(self, rows: np.ndarray, state: Mapping[str, Any]) -> None:
        """Put the copies ``rows`` (increasing indices) into ``state`` (:meth:`get_rows`
        of this or another simulator of the same scenario and grid, any copies)."""
        rows = np.asarray(rows, dtype=np.int64)
        if rows.size == 0:
            return
        if np.any(np.diff(rows) <= 0):
            raise ValueError("simulator: set_rows needs increasing copy indices")
        if state["buf"].shape != (rows.size, self.n_agents, self._buf.shape[2]):
            raise ValueError("simulator: set_rows: the state has another shape")
        mask = np.zeros(self.batch_size, dtype=bool)
        mask[rows] = True
        if state["params"] is not None:
            self.set_parameters(mask, state["params"])
        elif self._coef is not None:
            self.set_parameters(mask, None)
        if state["phase"] is not None:
            self.set_disturbance_phase(mask, state["phase"])
        self._buf[:, rows] = state["buf"].transpose(1, 0, 2)
        self._k[rows] = state["k"]
        self._k_uniform = bool(np.all(self._k == self._k[0]))
        self.actuator._tau[rows] = state["tau"]

    def set_disturbance_phase(self, mask: np.ndarray | None, phase: np.ndarray) -> None:
        """Give the selected copies their own phases of the sinusoidal disturbance.

        Parameters
        ----------
        mask : ndarray of bool, shape (B,), or None (all copies)
        phase : ndarray, shape (M, N, 2, K) or (N, 2, K)
            Phases [rad] of the selected copies (``K`` components per input).
        """
        d = self._sinusoid
        if self.disturbance is None:
            return
        if d is None:
            raise ValueError(
                "simulator: disturbance phases need a SinusoidalDisturbance, got "
                f"{type(self.disturbance).__name__}"
            )
        idx = self._copies(mask)
        shape = d.amplitude.shape
        if self._phase is None:
            self._phase = np.array(np.broadcast_to(d.phase, (self.batch_size, *shape)))
        self._phase[idx] = np.asarray(phase, dtype=float)

    def state_from_profile(
        self,
        theta: np.ndarray,
        y: np.ndarray,
        thetad: np.ndarray | float = 0.0,
        yd: np.ndarray | float = 0.0,
    ) -> np.ndarray:
        """Build a state ``(B, N, 2 n + 2)`` from angles and nodal deflections.

        Parameters
        ----------
        theta, thetad : array_like, broadcastable to (B, N)
            Hub angle [rad] and rate [rad/s].
        y, yd : array_like, broadcastable to (B, N, n + 1)
            Deflection [m] and velocity [m/s] on the grid, clamp node included
            (its value must be 0).
        """
        B, N, n = self.batch_size, self.n_agents, self.n_segments
        y = np.broadcast_to(np.asarray(y, float), (B, N, n + 1))
        yd = np.broadcast_to(np.asarray(yd, float), (B, N, n + 1))
        if np.any(y[..., 0] != 0) or np.any(yd[..., 0] != 0):
            raise ValueError("simulator: the clamp node y(0) must be 0 (boundary condition (1b))")
        z = np.empty((B, N, 2 * (n + 1)))
        z[..., 0] = np.broadcast_to(theta, (B, N))
        z[..., 1 : n + 1] = y[..., 1:]
        z[..., n + 1] = np.broadcast_to(thetad, (B, N))
        z[..., n + 2 :] = yd[..., 1:]
        return z

    # ------------------------------------------------------------------ step
    def step(self, v: np.ndarray) -> np.ndarray:
        """Advance every copy by one ``dt`` with the held commands ``v``.

        The forces of the step are evaluated for all copies (:meth:`forcing`), then each
        span of copies is advanced (:meth:`advance`, on the threads of :attr:`spans`), then
        the new rows become the current ones (:meth:`swap`).

        Parameters
        ----------
        v : ndarray, shape (B, N, 2)
            Commands into the actuators (tip force [N], hub torque [N m]).

        Returns
        -------
        u : ndarray, shape (B, N, 2)
            Actuator outputs applied over the step (after backlash and saturation).
        """
        force = self.forcing(v)
        self.spans.run(lambda b0, b1: self.advance(force, b0, b1))
        self.swap()
        return force[1]

    def forcing(self, v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """What one step of every copy needs besides its own row: ``(v, u, d, extra)``.

        ``v`` the held commands as a float array ``(B, N, 2)``, ``u`` the actuator outputs
        to fill ``(B, N, 2)``, ``d`` the disturbance at the step's midpoint (``(N, B or 1
        or 0, 2)``) and ``extra`` a nonlinear uncertainty that is not the paper's, evaluated
        at the step's start (``(N, B or 0, 2)``): the whole batch at once, on the caller's
        thread (they call the scenario's functions).
        """
        act = self.actuator
        if type(v) is not np.ndarray or v.shape != act.shape:
            v = act._coerce(v)
        u = np.empty(act.shape)
        d = self._no_force if self.disturbance is None else self._disturbance_now()
        extra = self._no_force
        if self.uncertainty is not None and self._f_coef.shape[0] == 0:
            extra = self._nonlinear_now().transpose(1, 0, 2)
        return v, u, d, extra

    def advance(self, force: tuple, b0: int, b1: int) -> None:
        """One step of the copies ``b0 <= b < b1`` into the next rows (:attr:`next_rows`).

        The actuators and the boundary force ``F = u + d + f`` in one compiled pass
        (:func:`flexmas_env.core.passes.drive`; the copies' clocks advance), then the span's
        batched product ``[z, F] G -> [z+, ., signals(z+)]``, one BLAS call per agent (or
        one product per agent-copy with per-copy blocks); the applied force stays in the
        new row's F-slot (:attr:`last_force`). ``force`` is :meth:`forcing`'s.
        """
        v, u, d, extra = force
        S = self.n_state
        act = self.actuator
        _k.drive(
            v, act._tau, act.stacked, act.nonlinear, d, self._f_coef, extra, self._buf, S,
            self._f_sig, u, self._k, b0, b1,
        )
        buf, nxt = self._buf[:, b0:b1], self._nxt[:, b0:b1]
        if self._Gc is None:
            np.matmul(buf[..., : S + 2], self._G, out=nxt)
        else:
            np.matmul(buf[..., None, : S + 2], self._Gc[:, b0:b1], out=nxt[..., None, :])
        nxt[..., S : S + 2] = buf[..., S : S + 2]

    def swap(self) -> None:
        """The next rows (written by :meth:`advance`) become the current ones."""
        self._buf, self._nxt = self._nxt, self._buf

    @property
    def next_rows(self) -> np.ndarray:
        """The rows :meth:`advance` writes, ``(N, B, W)``, before :meth:`swap` (live)."""
        return self._nxt

    def _nonlinear_now(self) -> np.ndarray:
        """The nonlinear uncertainty at each copy's current time, ``(B, N, 2)``."""
        unc = self.uncertainty
        assert unc is not None  # called only with an uncertainty
        sig = self.signals
        if self._time_invariant_f or self._k_uniform:
            return unc.nonlinear(sig, int(self._k[0]) * self.dt)
        out = np.empty(sig.shape[:-1] + (2,))
        ks, inv = np.unique(self._k, return_inverse=True)
        for j, k in enumerate(ks):  # the slower path: one call per distinct time
            rows = inv == j
            out[rows] = unc.nonlinear(sig[rows], int(k) * self.dt)
        return out

    def _disturbance_now(self) -> np.ndarray:
        """``d`` at the midpoint of each copy's current step, in the (N, B, 2) layout.

        A sinusoidal disturbance with shared phases is tabulated for a chunk of steps
        while the clocks agree; with per-copy phases or clocks it is evaluated per
        copy; any other callable ``d(t)`` is called once per distinct time.
        """
        sd = self._sinusoid
        if sd is not None:  # per-copy phases need a sinusoid
            if self._phase is not None:
                t = (self._k + 0.5) * self.dt
                arg = sd.omega * t[:, None, None, None] + self._phase
                val = sd.offset + np.sum(sd.amplitude * np.sin(arg), axis=-1)
                return val.transpose(1, 0, 2)
            if self._k_uniform:
                k = int(self._k[0])
                if not (self._dchunk_start <= k < self._dchunk_start + len(self._dchunk)):
                    ks = np.arange(k, k + self._DCHUNK)
                    table = np.asarray(sd.at_times((ks + 0.5) * self.dt), dtype=np.float64)
                    self._dchunk = [self._as_nb2(row) for row in table]
                    self._dchunk_start = k
                return self._dchunk[k - self._dchunk_start]
            ks, inv = np.unique(self._k, return_inverse=True)
            table = np.asarray(sd.at_times((ks + 0.5) * self.dt), dtype=np.float64)  # (U, N, 2)
            return table[inv].transpose(1, 0, 2)
        d = self.disturbance
        assert d is not None  # called only with a disturbance
        if self._k_uniform:
            return self._as_nb2(np.asarray(d(self.t + 0.5 * self.dt), dtype=np.float64))
        out = np.empty((self.n_agents, self.batch_size, 2))
        ks, inv = np.unique(self._k, return_inverse=True)
        for j, kj in enumerate(ks.tolist()):  # the slower path: one call per distinct time
            rows = np.flatnonzero(inv == j)
            val = np.asarray(d(int(kj) * self.dt + 0.5 * self.dt), dtype=np.float64)
            full = np.broadcast_to(self._as_nb2(val), out.shape)
            out[:, rows] = full[:, rows]
        return out

    _DCHUNK = 1000

    def _as_nb2(self, d: np.ndarray) -> np.ndarray:
        """A disturbance value (broadcastable to ``(N, 2)``, or ``(B, N, 2)``) as (N, B, 2)."""
        if d.ndim < 2:
            d = np.broadcast_to(d, (self.n_agents, 2))
        if d.ndim == 2:
            return d[:, None, :]
        return d.transpose(1, 0, 2)

    def is_finite(self) -> np.ndarray:
        """Per copy, whether the state is finite, shape ``(B,)``."""
        return np.all(np.isfinite(self._buf[..., : self.n_state]), axis=(0, 2))

    def profiles(self) -> tuple[np.ndarray, np.ndarray]:
        """Deflection and velocity on the grid, clamp node included, each ``(B, N, n + 1)``."""
        q, qd = self._split()
        y = np.concatenate([np.zeros(q.shape[:-1] + (1,)), q[..., 1:]], axis=-1)
        yd = np.concatenate([np.zeros(qd.shape[:-1] + (1,)), qd[..., 1:]], axis=-1)
        return y.transpose(1, 0, 2), yd.transpose(1, 0, 2)

    # ---------------------------------------------------------------- copying
    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_dchunk"] = []  # a cache: rebuilt on demand
        state["_dchunk_start"] = 0
        state["_vib_per_copy"] = None  # copies of the coefficients: rebuilt on demand
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(fresh_arrays(state))
        self._vib_per_copy = None  # rebuilt on demand from the fresh coefficients

