"""Exact zero-order-hold stepping of a batch of manipulator networks.

The semi-discrete system of each agent (:mod:`flexmas_env.beam`) is linear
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
  ``omega_max dt < 2``, which fails beyond 10 segments at 1 ms (MODEL.md section 1).

The matrices are computed once per distinct (parameters, n, dt, linear gain)
and cached. One step of ``B`` copies of ``N`` agents is a single batched
matrix product that also returns the boundary signals of the new state;
there is no Python loop over copies, agents or grid points.

State layout: ``z`` has shape ``(B, N, 2 n + 2)`` with
``z = [theta, y_1..y_n, thetad, yd_1..yd_n]`` (the clamp node ``y_0 = 0`` is not
stored; :meth:`NetworkSimulator.profiles` puts it back).
"""

from __future__ import annotations

import functools

import numpy as np
from scipy.linalg import expm

from flexmas_env.actuator import Actuator
from flexmas_env.beam import MIN_SEGMENTS, SIGNAL_NAMES, BeamModel, discretize
from flexmas_env.parameters import ManipulatorParams, check_int, check_range
from flexmas_env.scenario import NetworkScenario

__all__ = ["NetworkSimulator", "zoh_step_matrices", "DEFAULT_SEGMENTS"]

#: Default number of segments; see the convergence table in the README.
DEFAULT_SEGMENTS = 20

N_SIGNALS = len(SIGNAL_NAMES)
_SIG = {name: k for k, name in enumerate(SIGNAL_NAMES)}


def continuous_system(
    model: BeamModel, linear_gain: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """First-order matrices ``(A, Bz)`` of one agent, ``zd = A z + Bz F``.

    Parameters
    ----------
    model : BeamModel
        Semi-discrete matrices.
    linear_gain : ndarray, shape (2, n_signals), optional
        Linear state feedback ``F += linear_gain @ (signals @ z)`` folded into ``A``.

    Returns
    -------
    A : ndarray, shape (2 n + 2, 2 n + 2)
    Bz : ndarray, shape (2 n + 2, 2)
    """
    nq = model.n_dof
    Minv_K = np.linalg.solve(model.M, model.K)
    Minv_C = np.linalg.solve(model.M, model.C)
    Minv_B = np.linalg.solve(model.M, model.B)
    A = np.zeros((2 * nq, 2 * nq))
    A[:nq, nq:] = np.eye(nq)
    A[nq:, :nq] = -Minv_K
    A[nq:, nq:] = -Minv_C
    Bz = np.zeros((2 * nq, 2))
    Bz[nq:] = Minv_B
    if linear_gain is not None:
        A = A + Bz @ (np.asarray(linear_gain) @ model.signals)
    return A, Bz


@functools.lru_cache(maxsize=128)
def _cached_step(
    phys: tuple[float, ...], n: int, dt: float, gain: tuple[float, ...]
) -> tuple[np.ndarray, np.ndarray]:
    p = ManipulatorParams(*phys)
    model = discretize(p, n)
    gain_arr = np.array(gain).reshape(2, N_SIGNALS)
    A, Bz = continuous_system(model, gain_arr if np.any(gain_arr) else None)
    ns = A.shape[0]
    aug = np.zeros((ns + 2, ns + 2))
    aug[:ns, :ns] = A * dt
    aug[:ns, ns:] = Bz * dt
    E = expm(aug)
    Phi, Gamma = E[:ns, :ns].copy(), E[:ns, ns:].copy()
    Phi.flags.writeable = False
    Gamma.flags.writeable = False
    return Phi, Gamma


def zoh_step_matrices(
    p: ManipulatorParams, n: int, dt: float, linear_gain: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH matrices ``(Phi, Gamma)`` of one agent (cached by value).

    ``z(t + dt) = Phi z(t) + Gamma F`` for ``F`` held over the step.
    """
    phys = (p.l, p.EI, p.T, p.Ih, p.m, p.rho, p.c)
    gain = np.zeros((2, N_SIGNALS)) if linear_gain is None else np.asarray(linear_gain, float)
    return _cached_step(phys, int(n), float(dt), tuple(gain.ravel().tolist()))


class NetworkSimulator:
    """``B`` independent copies of an ``N``-agent network, stepped exactly.

    Parameters
    ----------
    scenario : NetworkScenario
        Plants, actuators, disturbance and uncertainty.
    n_segments : int
        Finite-difference segments per beam (>= 4).
    dt : float
        Step [s], > 0.
    batch_size : int
        Number of independent copies ``B`` (>= 1).
    actuator_nonlinearity : bool
        Backlash and saturation on (True) or an ideal actuator ``u = v``.
    disturbances, uncertainties : bool
        Switch the scenario's ``d`` and ``f`` on or off.

    Notes
    -----
    Arrays use the layout ``(B, N, ...)``. :meth:`step` takes the held commands
    ``v`` ``(B, N, 2)`` and returns the actuator outputs ``u``.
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
    ) -> None:
        n_segments = check_int("simulator", "n_segments", n_segments, MIN_SEGMENTS)
        batch_size = check_int("simulator", "batch_size", batch_size, 1)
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
        # G maps the row [z, F] to the row [z+, F-slot (zeros), signals(z+)]
        G = np.zeros((N, S + 2, S + 2 + N_SIGNALS))
        for i, (p, model) in enumerate(zip(scenario.manipulators, self.models, strict=True)):
            Phi, Gamma = zoh_step_matrices(p, n, self.dt, gains[i])
            step = np.hstack([Phi, Gamma])  # (S, S + 2)
            G[i, :, :S] = step.T
            G[i, :, S + 2 :] = (model.signals @ step).T
        self._G = G
        self._signal_maps = np.stack([m.signals for m in self.models])  # (N, nsig, S)
        self._M = np.stack([m.M for m in self.models])
        self._K = np.stack([m.K for m in self.models])
        self._C = np.stack([m.C for m in self.models])
        self._Kvib = np.stack([m.kinetic_vib for m in self.models])
        self._grid = np.stack([m.s for m in self.models])  # (N, n + 1)

        self.actuator = Actuator.from_params(
            scenario.actuators, batch_size=B, nonlinear=actuator_nonlinearity
        )
        # ping-pong buffers in the (N, B, .) layout for the batched product
        self._buf = np.zeros((N, B, S + 2 + N_SIGNALS))
        self._nxt = np.zeros_like(self._buf)
        self._k = 0
        self.reset()

    # ------------------------------------------------------------------ state
    @property
    def t(self) -> float:
        """Current time [s] (``k dt``, without accumulated rounding)."""
        return self._k * self.dt

    @property
    def step_count(self) -> int:
        """Steps taken since the last reset."""
        return self._k

    @property
    def z(self) -> np.ndarray:
        """State, shape ``(B, N, 2 n + 2)`` (a read-only view)."""
        v = self._buf[..., : self.n_state].transpose(1, 0, 2)
        v.flags.writeable = False
        return v

    @property
    def signals(self) -> np.ndarray:
        """Boundary signals of the current state, ``(B, N, n_signals)`` (view, read-only).

        Order: :data:`flexmas_env.beam.SIGNAL_NAMES`.
        """
        v = self._buf[..., self.n_state + 2 :].transpose(1, 0, 2)
        v.flags.writeable = False
        return v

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

    def reset(self, z0: np.ndarray | None = None) -> None:
        """Set the state (default: all zero), the actuators and the clock.

        Parameters
        ----------
        z0 : ndarray, shape (B, N, 2 n + 2) or (N, 2 n + 2), optional
        """
        S = self.n_state
        if z0 is None:
            z = np.zeros((self.batch_size, self.n_agents, S))
        else:
            z = np.broadcast_to(np.asarray(z0, float), (self.batch_size, self.n_agents, S))
            if not np.all(np.isfinite(z)):
                raise ValueError("simulator: field 'z0' must be finite")
        self._buf[..., :S] = z.transpose(1, 0, 2)
        self._buf[..., S : S + 2] = 0.0
        self._buf[..., S + 2 :] = np.einsum("nks,nbs->nbk", self._signal_maps, self._buf[..., :S])
        self._nxt[...] = 0.0
        self._dchunk: list[np.ndarray] = []
        self._dchunk_start = 0
        self.actuator.reset()
        self._k = 0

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

        Parameters
        ----------
        v : ndarray, shape (B, N, 2)
            Commands into the actuators (tip force [N], hub torque [N m]).

        Returns
        -------
        u : ndarray, shape (B, N, 2)
            Actuator outputs applied over the step (after backlash and saturation).
        """
        S = self.n_state
        u = self.actuator(v)
        F = self._buf[..., S : S + 2]  # (N, B, 2) view
        F[...] = u.transpose(1, 0, 2)
        if self.disturbance is not None:
            F += self._disturbance_now()
        if self.uncertainty is not None:
            F += self.uncertainty.nonlinear(self.signals, self.t).transpose(1, 0, 2)
        np.matmul(self._buf[..., : S + 2], self._G, out=self._nxt)
        # keep the applied force in the new row's F-slot (see last_force), then swap
        self._nxt[..., S : S + 2] = F
        self._buf, self._nxt = self._nxt, self._buf
        self._k += 1
        return u

    def _disturbance_now(self) -> np.ndarray:
        """``d`` at the midpoint of the current step, in the (N, B, 2) layout.

        A disturbance with ``at_times`` (e.g. :class:`SinusoidalDisturbance`) is
        evaluated for a chunk of steps at once; it depends on time only.
        """
        k = self._k
        if not hasattr(self.disturbance, "at_times"):
            return self._as_nb2(np.asarray(self.disturbance(self.t + 0.5 * self.dt), float))
        if not (self._dchunk_start <= k < self._dchunk_start + len(self._dchunk)):
            ks = np.arange(k, k + self._DCHUNK)
            table = np.asarray(self.disturbance.at_times((ks + 0.5) * self.dt), float)
            self._dchunk = [self._as_nb2(row) for row in table]
            self._dchunk_start = k
        return self._dchunk[k - self._dchunk_start]

    _DCHUNK = 1000

    def _as_nb2(self, d: np.ndarray) -> np.ndarray:
        """A disturbance value ``(N, 2)`` or ``(B, N, 2)`` in the (N, B, 2) layout."""
        if d.ndim == 2:
            return d[:, None, :]
        return d.transpose(1, 0, 2)

    def is_finite(self) -> np.ndarray:
        """Per copy, whether the state is finite, shape ``(B,)``."""
        return np.all(np.isfinite(self._buf[..., : self.n_state]), axis=(0, 2))

    # --------------------------------------------------------------- energies
    def _split(self) -> tuple[np.ndarray, np.ndarray]:
        nq = self.n_segments + 1
        z = self._buf[..., : self.n_state]
        return z[..., :nq], z[..., nq:]

    def energy(self) -> np.ndarray:
        """Discrete total energy per agent [J], ``(B, N)``.

        ``1/2 qd' M qd + 1/2 q' K q``: the discrete form of MODEL.md section 1's E.
        """
        q, qd = self._split()
        kin = np.einsum("nbi,nij,nbj->nb", qd, self._M, qd)
        pot = np.einsum("nbi,nij,nbj->nb", q, self._K, q)
        return (0.5 * (kin + pot)).T

    def vibration_energy(self) -> np.ndarray:
        """Elastic plus vibrational kinetic energy per agent [J], ``(B, N)``.

        ``1/2 int (T y'^2 + EI y''^2) + 1/2 int rho yd^2`` (discrete).
        """
        q, qd = self._split()
        kin = np.einsum("nbi,nij,nbj->nb", qd, self._Kvib, qd)
        pot = np.einsum("nbi,nij,nbj->nb", q, self._K, q)
        return (0.5 * (kin + pot)).T

    def dissipation_rate(self) -> np.ndarray:
        """``c int xd^2`` per agent [W], ``(B, N)``."""
        _, qd = self._split()
        return np.einsum("nbi,nij,nbj->nb", qd, self._C, qd).T

    def input_power(self, force: np.ndarray) -> np.ndarray:
        """``xd(l) F1 + thetad F2`` per agent [W] for a force ``(B, N, 2)``."""
        sig = self.signals
        return sig[..., _SIG["xd_tip"]] * force[..., 0] + sig[..., _SIG["thetad"]] * force[..., 1]

    def profiles(self) -> tuple[np.ndarray, np.ndarray]:
        """Deflection and velocity on the grid, clamp node included, each ``(B, N, n + 1)``."""
        q, qd = self._split()
        y = np.concatenate([np.zeros(q.shape[:-1] + (1,)), q[..., 1:]], axis=-1)
        yd = np.concatenate([np.zeros(qd.shape[:-1] + (1,)), qd[..., 1:]], axis=-1)
        return y.transpose(1, 0, 2), yd.transpose(1, 0, 2)
