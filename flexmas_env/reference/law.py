"""The command law (26) and the adaptive laws (27)-(28), batched: :class:`CommandLaw`.

``v, s = law(obs)`` gives this sample's raw command and sliding variables
(steps 1-2 of the order of operations, :mod:`.controller`), ``law.advance()``
moves the adaptive estimates to the next sample (step 4). Whatever decides the
transmissions (a trigger, a learned policy) goes in between. The equations and
the decisions taken where the paper is open are in :mod:`.formulas`; the
arithmetic runs in the compiled kernels of :mod:`.compiled`, over the ``M = B * N``
agent-copies as rows, with NumPy's ``cos``, ``exp`` and ``expm1`` between them.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Mapping
from typing import Any

import numpy as np

from . import compiled as _k
from .formulas import _BLF_ARG_MAX, _NETWORK_OBS
from .gains import ControllerGains, paper_gains
from .interface import (
    OBSERVATION_INPUTS,
    ControllerOptions,
    KScale,
    _copy_mask,
    _resolve_options,
    as_interface_spec,
)

__all__ = ["CommandLaw"]

# --------------------------------------------------------------------------------------
# the command law, batched
# --------------------------------------------------------------------------------------


def _linear_maps(g: ControllerGains, p: Mapping[str, int], N: int, K: int) -> np.ndarray:
    """The per-agent linear maps of the raw observation, shape (N, 16, K).

    One map gives, per agent (:func:`.compiled.linear_map` evaluates it):

    * rows 0-1: ``s_m = mu beta_m + nu vel_m``;
    * rows 2-3: ``-(k_m betad_m + kappa_m s_m + kappabar_m beta_m)``;
    * rows 4-8: ``Xbar_1 / S_1`` (row 8, the command slot, is set to ``v1_{k-1} / S``
      afterwards); rows 9-13: ``Xbar_2 / S_2`` (row 13 likewise);
    * rows 14-15: ``-(Hbar beta_m)_i / nu`` (the barrier term before its ``sec^2``).
    """
    S = np.stack(g.rbf_scales)  # (2, 5)
    Mlin = np.zeros((N, 16, K))
    for m, (b, bd, vel) in enumerate(
        (("beta1", "betad1", "xd_tip"), ("beta2", "betad2", "thetad"))
    ):
        Mlin[:, m, p[b]] = g.mu
        Mlin[:, m, p[vel]] = g.nu
        Mlin[:, 2 + m, p[b]] = -(g.kappa[:, m] * g.mu + g.kappabar[:, m])
        Mlin[:, 2 + m, p[vel]] = -g.kappa[:, m] * g.nu
        Mlin[:, 2 + m, p[bd]] = -g.k[:, m]
        for j, nm in enumerate(_NETWORK_OBS[m]):
            if nm is not None:  # y''(l) stays 0
                Mlin[:, 4 + 5 * m + j, p[nm]] = 1.0 / S[m, j]
        Mlin[:, 14 + m, p[("hbeta1", "hbeta2")[m]]] = -1.0 / g.nu
    return Mlin


def _scaled(gain: np.ndarray, scale: KScale, name: str) -> np.ndarray:
    """A gain of (26) in force: ``gain * scale``, shape (N, 2) (``k`` by ``k_scale``,
    ``kappa`` by ``kappa_scale``).

    ``scale`` (an option of :class:`ControllerOptions`) is a pair or ``N`` pairs; its
    default ``(1.0, 1.0)`` gives ``gain`` bit for bit (a product with 1.0 is exact).
    """
    a = np.array(scale)
    if a.ndim == 2 and a.shape[0] != gain.shape[0]:
        raise ValueError(f"{name} is for {a.shape[0]} agents, the gains for {gain.shape[0]}")
    return gain * a


class CommandLaw:
    """The command law (26) and the adaptive laws (27)-(28), batched over ``(B, N, 2)``.

    Steps 1-2 and 4 of the order of operations (module docstring): calling the
    law on an observation gives ``v_k`` and ``s_k`` (:meth:`__call__`);
    :meth:`advance` then moves ``What``, ``Dhat`` to the next sample with this
    sample's ``s_k`` and ``Phi_k`` and makes ``v_k`` the next network input.
    Whatever decides the transmissions (a trigger, a learned policy) goes in
    between, exactly where :class:`PaperETCController` calls its trigger;
    :meth:`step` does both at once.

    Every copy ``b`` has its own clock (the ``time`` entry of its observation;
    ``phi(t)``, ``varrho(t)`` per copy) and its own state; each copy's results
    are bit-identical to a law with ``B = 1`` fed that copy alone (elementwise
    NumPy, and a per-agent matrix product that NumPy evaluates copy by copy).

    Parameters
    ----------
    spec : InterfaceSpec, mapping or env
        The interface (:func:`as_interface_spec`).
    gains : ControllerGains, optional
        Default :func:`flexmas_env.reference.gains.paper_gains` for ``N`` agents
        (the generic rule for ``N != 6``).
    options : ControllerOptions, optional
        Default: those of ``variant``. ``g_max`` (a trigger option) is ignored here;
        ``k_scale`` and ``kappa_scale`` scale ``gains.k`` and ``gains.kappa``
        (:attr:`gains` holds the gains in force).
    variant : str
        ``"faithful"`` (default) or ``"practical"``, when ``options`` is not given.
    **overrides
        Fields of :class:`ControllerOptions` replacing single values.
    """

    def __init__(
        self,
        spec: Any,
        gains: ControllerGains | None = None,
        options: ControllerOptions | None = None,
        *,
        variant: str = "faithful",
        **overrides: Any,
    ) -> None:
        self.spec = spec = as_interface_spec(spec)
        self.options = opt = _resolve_options(variant, options, overrides)
        self.agents: tuple[str, ...] = spec.agents
        N = self.n_agents = spec.n_agents
        if gains is None:
            gains = paper_gains(N, generic=True)
        if not isinstance(gains, ControllerGains):
            raise TypeError(f"gains must be a ControllerGains, got {type(gains).__name__}")
        if gains.n_agents != N:
            raise ValueError(f"gains are for {gains.n_agents} agents, the env has {N}")
        gains = gains.replace(
            k=_scaled(gains.k, opt.k_scale, "k_scale"),
            kappa=_scaled(gains.kappa, opt.kappa_scale, "kappa_scale"),
            phi_floor=max(gains.phi_floor, opt.phi_floor),
            varrho_floor=max(gains.varrho_floor, opt.varrho_floor),
        )
        self.gains = gains
        self.sample_time = spec.sample_time
        self.action_scale = np.array(spec.action_scale)  # (N, 2): command = action * scale
        self.h_lo = np.array(spec.h_lo)  # (2,)
        self.h_hi = np.array(spec.h_hi)
        p = self._observation_map(spec)
        self._rbf_constants(gains, opt)
        self._Mlin = _linear_maps(gains, p, N, self._n_obs)
        self._plan = _k.linear_plan(self._Mlin)
        # The estimates live in one array E = [What (P nodes), Dhat] of shape (M, 2, P + 1),
        # multiplied by the "features" F = [Phi(Xbar), s / (|s| + phi)]: E . F is the
        # network term plus the robust term of (26). (27)-(28) are then one leaky update
        # E+ = exp(-rate T) E + T rate E(rate T) s F with rate = [sigma]*P + [varpi]
        # (times varrho(t)); the two distinct rates per agent and input, times -T:
        self._neg_rate_dt = -(np.stack([gains.sigma, gains.varpi], axis=2) * self.sample_time)
        c_hi = (0.5 * math.pi) / self.h_hi**2
        c_lo = (0.5 * math.pi) / self.h_lo**2
        self._c_hi = np.broadcast_to(c_hi, (N, 2)).copy()
        self._c_lo = np.broadcast_to(c_lo, (N, 2)).copy()
        self._base_consts: _k.Packed = tuple(self._law_constants())  # the kernels' record
        self._consts = self._base_consts  # or the per-copy knobs' (set_copy_knobs)
        self._i_betad = (p["betad1"], p["betad2"])
        # what the later steps read of the constants (the fused controller's tail takes them):
        # the RBF node mask, whether it masks anything, -[sigma, varpi] T
        self._update_consts = (self._node_mask_arr, self._node_mask is not None, self._neg_rate_dt)
        self._B = 0
        self.reset(1)

    def _law_constants(self) -> _k.LawConstants:
        """The kernels' :class:`~.compiled.LawConstants` (built once: nothing in it changes)."""
        g = self.gains
        return _k.LawConstants(
            obs_scale=self._obs_scale,
            n_agents=self.n_agents,
            Mlin=self._Mlin,
            plan=self._plan,
            i_beta=self._i_beta,
            i_time=self._i_time,
            c_hi=self._c_hi,
            c_lo=self._c_lo,
            arg_max=_BLF_ARG_MAX,
            vfac=self._vfac,
            CsT=np.ascontiguousarray(self._Cs.transpose(0, 2, 1)),
            neg_inv_b2=self._neg_inv_b2,
            neg_rate_dt=self._neg_rate_dt,
            decay_rate=g.decay_rate,
            phi_floor=g.phi_floor,
            varrho_floor=g.varrho_floor,
        )

    def _observation_map(self, spec: Any) -> dict[str, int]:
        """The columns of :data:`OBSERVATION_INPUTS` in the observation (checked), and the
        observation's length, scale, ``beta`` and ``time`` columns."""
        names = spec.observation_names
        missing = [nm for nm in OBSERVATION_INPUTS if nm not in names]
        if missing:
            raise ValueError(f"the env's observation lacks {missing} (the control law needs them)")
        self._n_obs = len(names)
        self._obs_scale = np.array(spec.observation_scale)
        p = {nm: names.index(nm) for nm in OBSERVATION_INPUTS}
        for a, b in (("beta1", "beta2"), ("hbeta1", "hbeta2")):
            if p[b] != p[a] + 1:
                raise ValueError(f"the observation must hold {a} and {b} side by side")
        self._sl_beta = slice(p["beta1"], p["beta2"] + 1)
        self._i_beta = p["beta1"]
        self._i_time = p["time"]
        return p

    def _rbf_constants(self, g: ControllerGains, opt: ControllerOptions) -> None:
        """Scaled RBF centres, ``-1 / b^2`` and the node mask, padded to a common node
        count (padded nodes have feature 0), and the command input's ``1 / S``."""
        S = np.stack(g.rbf_scales)  # (2, 5)
        self._vfac = (1.0 / S[:, 4]) if opt.network_command_input else np.zeros(2)
        P = self._P = max(g.n_nodes)
        Cs = np.zeros((2, P, 5))
        inv_b2 = np.zeros((2, P))
        node_mask = np.zeros((2, P))
        for m in range(2):
            pm = g.n_nodes[m]
            Cs[m, :pm] = g.rbf_centres[m] / S[m]
            inv_b2[m, :pm] = 1.0 / g.rbf_widths[m] ** 2
            node_mask[m, :pm] = 1.0
        self._Cs = Cs
        self._neg_inv_b2 = -inv_b2
        self._node_mask = None if np.all(node_mask == 1.0) else node_mask
        self._node_mask_arr = node_mask

    # ---------------------------------------------------------------- state
    # Internally the B copies of the N agents are M = B * N rows: every array is (M, 2, ...),
    # and (B, N, ...) views of them for the outside.
    #: The buffers (the rest of the state is Python scalars and constants).
    _BUFFERS = (
        *("_E", "_v_prev", "_F", "_v", "_s"),  # state and the last call's results
        *("_lin", "_arg", "_d2", "_z", "_em1", "_t_copy", "_phi_row"),  # the last call's work
    )

    def _alloc(self, batch_size: int) -> None:
        """The buffers of ``B`` copies, at their initial values (zeros), and their views."""
        B, N, P = batch_size, self.n_agents, self._P
        M = B * N
        self._B = B
        self._M = M
        self._E = np.zeros((M, 2, P + 1))  # [What_m,i (27), Dhat_m,i (28)]; both 0 at t = 0
        self._v_prev = np.zeros((M, 2))  # v_{k-1}, the network's command input
        self._F = np.zeros((M, 2, P + 1))  # [Phi, s / (|s| + phi)] of the last call
        self._v = np.zeros((M, 2))
        self._s = np.zeros((M, 2))
        self._lin = np.zeros((M, 16))  # the linear map: rows 4-13 are Xbar / S
        self._arg = np.zeros((M, 2))  # the barrier's argument, then its cosine
        self._d2 = np.zeros((M, 2, P))  # the RBF exponents
        self._z = np.zeros((M, 2, 2))  # -[sigma, varpi] T varrho(t)
        self._em1 = np.zeros((M, 2, 2))  # expm1 of it
        self._t_copy = np.zeros(B)  # each copy's time
        self._phi_row = np.zeros(M)
        self._consts = self._base_consts  # a new batch starts without per-copy knobs
        self._Mlin_rows: np.ndarray | None = None
        self._phi_floor_rows: np.ndarray | None = None
        self._views()

    def _views(self) -> None:
        P, M = self._P, self._M
        self._phi_feat = self._F[:, :, :P]
        self._W = self._E[:, :, :P]
        self._D = self._E[:, :, P]
        self._Xs_rows = self._lin[:, 4:14].reshape(M, 2, 5)  # a view
        shape3 = (self._B, self.n_agents, 2)
        self._v3 = self._v.reshape(shape3)
        self._s3 = self._s.reshape(shape3)
        self._kernel_args()
        get = operator.itemgetter(*self.agents)  # a mapping's values in agent order
        self._per_agent = get if len(self.agents) > 1 else (lambda obs: (get(obs),))

    def _rows(self, mask: Any) -> np.ndarray:
        """A copy mask (B,) as a row mask (M,)."""
        return np.repeat(_copy_mask(mask, self._B), self.n_agents)

    def reset(self, batch_size: int = 1, mask: np.ndarray | None = None) -> None:
        """Initial state: ``What = 0``, ``Dhat = 0``, ``v_{-1} = 0`` for ``B`` copies.

        Parameters
        ----------
        batch_size : int
            ``B`` >= 1 (ignored with ``mask``).
        mask : array of bool, shape (B,), optional
            Reset only these copies (a vector env's autoreset); the others keep
            their state. None (default) resets every copy.

        A reset discards a sample computed by :meth:`__call__` and not yet
        advanced (:meth:`advance` then needs a new call).
        """
        if mask is not None:
            rows = self._rows(mask)
            self._pending = False
            self._E[rows] = 0.0
            self._v_prev[rows] = 0.0
            return
        B = int(batch_size)
        if B != batch_size or B < 1:
            raise ValueError(f"batch_size must be a positive integer, got {batch_size!r}")
        self._pending = False
        self._called = False
        self._alloc(B)

    def get_rows(self, mask: np.ndarray) -> dict[str, np.ndarray]:
        """The adaptive estimates and ``v_{k-1}`` of the copies ``mask`` (B,), per copy."""
        rows = self._rows(mask)
        n = self.n_agents
        return {
            "E": self._E[rows].reshape(-1, n, *self._E.shape[1:]),
            "v_prev": self._v_prev[rows].reshape(-1, n, 2),
        }

    def set_rows(self, mask: np.ndarray, state: Mapping[str, np.ndarray]) -> None:
        """Put the copies ``mask`` (B,) into ``state`` (:meth:`get_rows` of a law of the
        same interface, any copies, in copy order); like a masked reset, it discards a
        computed sample not yet advanced."""
        rows = self._rows(mask)
        E = np.asarray(state["E"]).reshape(-1, *self._E.shape[1:])
        if E.shape[0] != rows.sum():
            raise ValueError("CommandLaw.set_rows: the state holds another number of copies")
        self._pending = False
        self._E[rows] = E
        self._v_prev[rows] = np.asarray(state["v_prev"]).reshape(-1, 2)

    # ------------------------------------------------------- per-copy knobs
    def set_copy_knobs(
        self, k: np.ndarray | None = None, phi_floor: np.ndarray | None = None
    ) -> None:
        """Per-copy values of the knobs ``k`` and ``phi_floor`` from the next call on.

        The default (none set, and after :meth:`reset` with a batch size) is the law's own
        :attr:`gains` for every copy. A masked reset keeps them.

        Parameters
        ----------
        k : ndarray, shape (B, N, 2), optional
            The derivative gains ``k_m`` of (26) per copy and agent (the gains in force, not
            a scale); finite, > 0 where :attr:`gains` ``.k`` is > 0 and 0 where it is 0 (the
            linear map's evaluation order stays the same). A copy with ``k`` equal to
            ``gains.k`` computes bit for bit what the law without it does, and a copy with
            ``gains.k * s`` what a law with ``k_scale = s`` does.
        phi_floor : ndarray, shape (B, N), optional
            The floor of ``phi(t) = max(e^{-decay_rate t}, phi_floor)`` per copy and agent
            (it replaces ``gains.phi_floor``), in ``[0, 10]`` (:data:`.interface.LAW_KNOBS`).
        """
        B, N = self._B, self.n_agents
        if k is not None:
            k = np.asarray(k, dtype=np.float64)
            base = self.gains.k
            if k.shape != (B, N, 2) or not np.all(np.isfinite(k)):
                raise ValueError(f"k must be finite, of shape {(B, N, 2)}, got {k.shape}")
            if np.any((k > 0.0) != (base > 0.0)) or np.any(k < 0.0):
                raise ValueError("k must be > 0 where the law's gains.k are > 0, else 0")
            if self._Mlin_rows is None:
                self._Mlin_rows = np.tile(self._Mlin, (B, 1, 1))  # row r = b N + i
                packed = _k.LawConstants(*self._base_consts)._replace(Mlin=self._Mlin_rows)
                self._consts = tuple(packed)
            rows = self._Mlin_rows.reshape(B, N, *self._Mlin.shape[1:])
            for m in range(2):
                rows[:, :, 2 + m, self._i_betad[m]] = -k[..., m]
        if phi_floor is not None:
            f = np.asarray(phi_floor, dtype=np.float64)
            if f.shape != (B, N) or not np.all((f >= 0.0) & (f <= 10.0)):
                raise ValueError(f"phi_floor must be in [0, 10], of shape {(B, N)}, got {f}")
            self._phi_floor_rows = f.reshape(self._M).copy()

    def _copy_phi(self) -> None:
        """``phi`` of the rows with their own floor (:func:`.compiled.copy_phi`: the
        kernel's own ``max(exp(-rate t), floor)``)."""
        assert self._phi_floor_rows is not None  # _front calls it only with per-copy floors
        _k.copy_phi(self.gains.decay_rate, self._t_copy, self._phi_floor_rows, self._phi_row)

    @property
    def batch_size(self) -> int:
        """``B``."""
        return self._B

    def _bn(self, a: np.ndarray) -> np.ndarray:
        """Rows (M, ...) as (B, N, ...) (a view)."""
        return a.reshape((self._B, self.n_agents) + a.shape[1:])

    @property
    def weights(self) -> np.ndarray:
        """``What_m,i``, shape (B, N, 2, P) (padded nodes are 0), for the next sample."""
        return self._bn(self._W).copy()

    @property
    def dhat(self) -> np.ndarray:
        """``Dhat_m,i``, shape (B, N, 2), for the next sample."""
        return self._bn(self._D).copy()

    @property
    def previous_command(self) -> np.ndarray:
        """``v_{k-1}``, shape (B, N, 2): the command input of the next call's network."""
        return self._bn(self._v_prev).copy()

    @property
    def _Xs(self) -> np.ndarray | None:
        """The last call's scaled network inputs, rows (M, 2, 5) (a view), or None."""
        return self._Xs_rows if self._called else None

    @property
    def network_input(self) -> np.ndarray | None:
        """The last call's scaled network inputs ``Xbar / S``, shape (B, N, 2, 5), or None."""
        return None if not self._called else self._bn(self._Xs_rows).copy()

    # ------------------------------------------------------------------ call
    def raw_inputs(self, observations: Any) -> np.ndarray:
        """Raw observations (SI units), float64, shape (B, N, D).

        ``observations`` is an array (B, N, D) of scaled observations, or a dict
        agent -> (D,) (then ``B = 1``). ``raw = scaled * observation_scale``.
        """
        if isinstance(observations, Mapping):
            self._one_env()
            obs = self._stack(observations)
            return np.multiply(obs, self._obs_scale, dtype=np.float64)[None]
        return np.multiply(self._check_obs(observations), self._obs_scale, dtype=np.float64)

    def _rows_of(self, observations: Any) -> np.ndarray:
        """Observation rows (M, D), C-contiguous float32 or float64, as the kernels take them."""
        if isinstance(observations, Mapping):
            self._one_env()
            return self._stack(observations)
        obs = self._check_obs(observations).reshape(self._M, self._n_obs)
        if obs.dtype != np.float32 and obs.dtype != np.float64:
            obs = obs.astype(np.float64)
        return np.ascontiguousarray(obs)

    def _stack(self, observations: Mapping[str, Any]) -> np.ndarray:
        """The agents' observation vectors as a new array (N, D), float32 or float64."""
        try:
            obs = np.array(self._per_agent(observations))
        except KeyError as exc:
            raise ValueError(
                f"observations lack agent {exc.args[0]!r}; the controller needs every agent"
            ) from None
        if obs.shape != (self.n_agents, self._n_obs):
            raise ValueError(
                f"observations must have shape ({self._n_obs},) per agent, got {obs.shape[1:]}"
            )
        if obs.dtype != np.float32 and obs.dtype != np.float64:
            obs = obs.astype(np.float64)
        return obs

    def _one_env(self) -> None:
        if self._B != 1:
            raise ValueError(f"a dict of observations is one env; the law has {self._B} copies")

    def _check_obs(self, obs: Any) -> np.ndarray:
        obs = np.asarray(obs)
        shape = (self._B, self.n_agents, self._n_obs)
        if obs.shape != shape:
            raise ValueError(f"observations must have shape {shape} (B, N, D), got {obs.shape}")
        return obs

    def sample_times(self, raw: np.ndarray) -> float | np.ndarray:
        """The copies' times ``t_k`` from raw observations (B, N, D) or rows (M, D).

        A float when every copy is at the same time, else a float64 array (B,).
        Agent 1's entry is each copy's clock.
        """
        t = raw[:, 0, self._i_time] if raw.ndim == 3 else raw[:: self.n_agents, self._i_time]
        return _one_clock(t)

    def clock(self) -> float | np.ndarray:
        """The last call's time: a float when every copy is at the same time, else (B,)."""
        return _one_clock(self._t_copy)

    def __call__(self, observations: Any, *, scaled: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Steps 1-2 at sample ``k``: the raw command ``v_k`` and the sliding variable ``s_k``.

        Parameters
        ----------
        observations : ndarray (B, N, D) or dict agent -> ndarray (D,)
            Scaled observations (the env's), or raw ones (SI units) with ``scaled=False``.
        scaled : bool
            Whether ``observations`` are scaled (default) or raw.

        Returns
        -------
        v, s : ndarray, shape (B, N, 2)
            Raw (unclipped) commands [N, N m] and sliding variables (fresh arrays).
            The state does not change until :meth:`advance`.
        """
        self._compute(self._rows_of(observations), scaled)
        return self._v3.copy(), self._s3.copy()

    def step(self, observations: Any, *, scaled: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`__call__` then :meth:`advance` (no decision in between)."""
        out = self(observations, scaled=scaled)
        self.advance()
        return out

    def _compute(self, obs: np.ndarray, scaled: bool) -> None:
        """Steps 1-2 on observation rows (M, D) into the buffers ``_v``, ``_s`` (and ``_F``).

        Two kernels (:mod:`.compiled`) with NumPy's ``cos``, ``exp`` and ``expm1``
        between them (why: the kernels' module docstring).
        """
        self._front(obs, scaled)
        _k.law_finish(*self._finish_args)
        self._pending = True
        self._called = True

    def _front(self, obs: np.ndarray, scaled: bool) -> None:
        """:func:`.compiled.law_front` and the transcendental functions after it."""
        _k.law_front(obs, scaled, self._consts, self._front_bufs)
        if self._phi_floor_rows is not None:
            self._copy_phi()
        np.cos(self._arg, out=self._arg)
        np.exp(self._d2, out=self._phi_feat)
        np.expm1(self._z, out=self._em1)  # for advance(): it depends on the time only

    def _kernel_args(self) -> None:
        """The kernels' records of this allocation's buffers (:class:`~.compiled.FrontBuffers`,
        :class:`~.compiled.LawBuffers`, packed) and the flat arguments of
        :func:`~.compiled.law_finish` and :func:`~.compiled.law_advance`, built once per
        allocation: a call passes a tuple instead of looking up its arrays."""
        front = _k.FrontBuffers(
            v_prev=self._v_prev,
            lin=self._lin,
            arg=self._arg,
            d2=self._d2,
            z=self._z,
            t_copy=self._t_copy,
            phi_row=self._phi_row,
        )
        self._front_bufs: _k.Packed = tuple(front)
        self._buffers: _k.Packed = tuple(
            _k.LawBuffers(
                E=self._E,
                v_prev=self._v_prev,
                F=self._F,
                v=self._v,
                s=self._s,
                lin=self._lin,
                arg=self._arg,
                z=self._z,
                em1=self._em1,
                phi_row=self._phi_row,
            )
        )
        self._finish_args = (
            self._lin,
            self._arg,
            self._phi_row,
            self._node_mask_arr,
            self._node_mask is not None,
            self._E,
            self._F,
            self._v,
            self._s,
        )
        self._advance_args = (
            self._E,
            self._F,
            self._s,
            self._z,
            self._em1,
            self._neg_rate_dt,
            self.n_agents,
            self._v,
            self._v_prev,
        )

    def features(self, Xs: np.ndarray) -> np.ndarray:
        """RBF features of scaled network inputs ``Xs`` (..., 2, 5) -> (..., 2, P) (a new array)."""
        Xs = np.asarray(Xs, dtype=float)
        dx = Xs[..., None, :] - self._Cs
        out = np.exp(np.einsum("...pk,...pk->...p", dx, dx) * self._neg_inv_b2)
        return out if self._node_mask is None else out * self._node_mask

    def advance(self) -> None:
        """Step 4: ``What``, ``Dhat`` to the next sample; ``v_k`` becomes the next ``v_{k-1}``.

        (27)-(28) over one sample with ``s_k``, ``Phi_k``, ``varrho(t_k)``, ``phi(t_k)``
        of the last :meth:`__call__` held: the exact exponential of the module docstring.
        """
        if not self._pending:
            raise RuntimeError("advance() needs a sample: call the law on an observation first")
        _k.law_advance(*self._advance_args)
        self._pending = False

    def network_command_gain(self) -> np.ndarray:
        """``|d(What . Phi) / d v_{k-1}|`` at the last call's network input, shape (B, N, 2).

        The gain of the network term's feedback from the previous command into
        the next one (with the weights after the last update). A value >= 1 lets
        ``v`` flip sign from sample to sample through the network alone; 0 when
        the command is not a network input (option ``network_command_input=False``)
        or before the first call.
        """
        if not self.options.network_command_input or not self._called:
            return np.zeros((self._B, self.n_agents, 2))
        Xs = self._Xs_rows
        dx_all = Xs[:, :, None, :] - self._Cs
        Phi = np.exp(np.einsum("nmpk,nmpk->nmp", dx_all, dx_all) * self._neg_inv_b2)
        if self._node_mask is not None:
            Phi = Phi * self._node_mask
        # dPhi_j/dv = Phi_j * (-2 (Xs_v - Cs_jv) / B_j^2) / S_v
        dx = Xs[:, :, None, 4] - self._Cs[None, :, :, 4]
        dphi = Phi * (2.0 * self._neg_inv_b2) * dx * self._vfac[None, :, None]
        return self._bn(np.abs(np.add.reduce(self._W * dphi, axis=-1)))

    # --------------------------------------------------------------- pickling
    _VIEWS = (
        *("_phi_feat", "_W", "_D", "_Xs_rows", "_v3", "_s3"),
        *("_front_bufs", "_buffers", "_finish_args", "_advance_args", "_per_agent"),
    )

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        for key in self._VIEWS:
            state.pop(key, None)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._views()

    def __repr__(self) -> str:
        return (
            f"CommandLaw(n_agents={self.n_agents}, batch_size={self._B}, "
            f"changes={self.options.changes()})"
        )


def _one_clock(t: np.ndarray) -> float | np.ndarray:
    """Copy times (B,): a float when they are all equal, else a copy of the array."""
    t0 = t[0]
    if t.shape[0] == 1 or np.all(t == t0):
        return float(t0)
    return t.copy()
