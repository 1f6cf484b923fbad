"""The paper's adaptive event-triggered boundary controller (26)-(32) as a policy of ``flexmas_v0``.

:class:`PaperETCController` reads only the agents' observations (unscaled with
the env's documented scales) and static knowledge: the gains
(:mod:`.gains`), the output bounds of the scenario (``env.scenario.h_lo`` /
``h_hi``, the one place they live), the sample time and the action scale. It
returns actions in the env's action space.

Pieces
------
* :class:`InterfaceSpec` (:mod:`.interface`): that static knowledge as plain
  data (frozen, picklable, a JSON-ready dict round trip), built from an env
  (:meth:`InterfaceSpec.from_env`, a single or a vector env) or a dict, so a
  worker process or a learner can build a controller without an env; the
  options and variants (:class:`ControllerOptions`) live there too.
* :class:`CommandLaw` (:mod:`.law`): the command law (26) and the adaptive laws (27)-(28),
  batched over ``(B, N, 2)``: ``v, s = law(obs)`` (steps 1-2 below), then
  ``law.advance()`` (step 4). A policy that chooses the transmissions itself
  (a learned trigger) decides between the two, where the trigger does.
* :class:`PaperETCController` (this module): ``CommandLaw`` + a trigger (:mod:`.triggers`)
  + the hold of the transmitted command. The dict API (one env) as a
  ``flexmas_v0`` policy; :meth:`PaperETCController.act` on ``(B, N, D)``
  arrays (a vector env: every copy has its own clock, the ``time`` entry of
  its observation, and :meth:`PaperETCController.reset_copies` restarts single
  copies on autoreset). Each copy's actions are bit-identical to a controller
  of its own fed that copy's observations.

The control law is also written as
pure functions on raw arrays (:mod:`.formulas`, with the equations and the
decisions taken where the paper is open) (:func:`sliding_variable`, :func:`barrier_gain`,
:func:`robust_term`, :func:`control_law`, :func:`leaky_step`,
:func:`network_inputs`), the readable reference that the unit tests check by
hand and against which they check the controller sample by sample. The
controller itself runs compiled kernels (:mod:`.compiled`: one loop over the
``B * N`` agent-copies per step, with NumPy's ``cos``, ``exp`` and ``expm1``
between them, and every sum in the order NumPy's matrix product, ``einsum`` and
``add.reduce`` used before, so that the published runs are unchanged bit for bit);
with the paper's trigger the steps after the transcendental functions are one
kernel call (:func:`.compiled.paper_controller_tail`).

Order of operations at sample ``k`` (docs/model.md section 6.2)
---------------------------------------------------------------
1. Read the observation: boundary signals, ``beta``, ``betad``, ``Hbar beta``, ``t_k``.
2. ``s_k``, ``blf_k``, ``Phi_k = Phi(Xbar_k)`` with ``v_{k-1}``, and ``v_k`` from
   ``What_k``, ``Dhat_k``, ``phi(t_k)``.
3. ``e_k = vartheta_{k-1} - v_k``; the trigger decides with ``e_k``, ``s_k``,
   ``vartheta_{k-1}``, ``t_k`` (the first sample always transmits);
   ``vartheta_k = v_k`` where it fires, else ``vartheta_{k-1}``; the trigger's
   internal variable advances with the post-decision error.
4. ``What_{k+1}``, ``Dhat_{k+1}`` from ``s_k``, ``Phi_k`` (exact exponential above).
5. Action: ``clip(vartheta_k / action_scale, -1, 1)`` and the transmit flags (+1 / -1).

Variants
--------
``variant="faithful"`` (default) is the paper as specified. ``variant="practical"``
switches on :data:`PRACTICAL_OPTIONS`: a floor ``phi >= 0.01`` on the boundary
layer of the robust term, which stops it from becoming a relay that chatters
(the cause of most of the faithful variant's events). Every candidate change
is a keyword option that can be given on its own (:class:`ControllerOptions`);
``docs/reference_controller.md`` has the measured effect of each. The command law's
tunable knobs (``k_scale`` and ``kappa_scale`` on the gains ``k`` and ``kappa`` of (26),
``phi_floor``) are declared with their bounds in :data:`~.interface.LAW_KNOBS`;
``options=CODESIGN_OPTIONS`` is the law of the co-tuned ``send-on-delta-codesign``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from . import compiled as _k
from .gains import ControllerGains
from .interface import (
    ControllerOptions,
    _copy_mask,
    _resolve_options,
    as_interface_spec,
)
from .law import CommandLaw
from .trigger_base import Trigger
from .triggers import TRIGGER_NAMES, PaperDynamicETC, make_trigger

__all__ = [
    "PaperETCController",
]

# --------------------------------------------------------------------------------------
# the policy
# --------------------------------------------------------------------------------------


class PaperETCController:
    """The paper's event-triggered boundary controller as a ``flexmas_v0`` policy.

    :class:`CommandLaw` (the command and adaptive laws) + a :class:`Trigger` +
    the hold of the transmitted command, for one env (the dict API
    :meth:`__call__`) or ``B`` copies of it (:meth:`act` on ``(B, N, D)``
    arrays, e.g. a vector env's observations).

    Parameters
    ----------
    env : env, InterfaceSpec or mapping
        The static knowledge (:class:`InterfaceSpec`; from an env,
        :meth:`InterfaceSpec.from_env` reads ``possible_agents``,
        ``observation_names``, ``observation_scale``, ``action_scale`` (N, 2),
        ``sample_time`` and ``scenario.h_lo`` / ``h_hi``). The controller never
        reads the simulator and keeps no reference to the env.
    trigger : str or Trigger
        One of :data:`flexmas_env.reference.triggers.TRIGGER_NAMES` (``"paper"``,
        ``"paper-alt"``, ``"etc-39"``, ``"etc-43"``, ``"time"``), or a trigger object.
    variant : str
        ``"faithful"`` (default, the paper) or ``"practical"`` (:data:`PRACTICAL_OPTIONS`).
    gains : ControllerGains, optional
        Default :func:`flexmas_env.reference.gains.paper_gains` for the env's
        number of agents (the generic rule for ``N != 6``).
    options : ControllerOptions, optional
        The options in force (default: those of ``variant``), e.g.
        :data:`~.interface.CODESIGN_OPTIONS`; ``variant`` is then only a label.
    **overrides
        Fields of :class:`ControllerOptions`, overriding single values of ``options``
        (or of the variant's) one at a time (e.g. ``phi_floor=0.05``,
        ``k_scale=(0.35, 0.35)``).

    Attributes
    ----------
    spec : InterfaceSpec
    law : CommandLaw
    options : ControllerOptions
        What is in force.
    gains : ControllerGains
        The gains in force (``k``, ``kappa`` scaled by ``options.k_scale``,
        ``options.kappa_scale``; the floors applied).
    trigger : Trigger
        The trigger object; :attr:`trigger_internal` its variable.
    event_counts : ndarray of int, shape (N, 2) (after :meth:`reset`) or (B, N, 2)
        Events since the copy's last reset (the first sample counts).

    Notes
    -----
    Two modes. After :meth:`reset` (and on construction): one env, ``B = 1``;
    the dict API and every diagnostic property have the shapes of a single
    env, ``(N, ...)``. After :meth:`reset_batch`: ``B`` copies, diagnostics
    ``(B, N, ...)``, :meth:`reset_copies` restarts single copies (a vector
    env's autoreset). :meth:`act` works in both. Every copy gives bit for bit
    the actions of a controller of its own fed that copy's observations
    (per-copy clocks included).

    ``__call__`` expects the observation dict of every possible agent (the env
    ends all agents at once). It is vectorized over agents: no Python loop
    over agents except packing the result dict.

    Pickles as plain data (arrays, tuples, dataclasses; no env).
    """

    def __init__(
        self,
        env: Any,
        trigger: str | Trigger = "paper",
        variant: str = "faithful",
        gains: ControllerGains | None = None,
        *,
        options: ControllerOptions | None = None,
        **overrides: Any,
    ) -> None:
        opt = _resolve_options(variant, options, overrides)
        self.variant = variant
        self.options: ControllerOptions = opt
        self.spec = spec = as_interface_spec(env)
        self.law = law = CommandLaw(spec, gains=gains, options=opt)
        self.agents: tuple[str, ...] = spec.agents
        N = self.n_agents = spec.n_agents
        self.gains = law.gains
        self.sample_time = spec.sample_time
        self.action_scale = np.array(spec.action_scale)  # (N, 2)
        self.h_lo = law.h_lo  # (2,): the scenario is the one source
        self.h_hi = law.h_hi
        self._inv_action_scale = 1.0 / self.action_scale

        # --------------------------------------------------------------- trigger
        if isinstance(trigger, Trigger):
            if opt.g_max is not None:
                raise ValueError("g_max applies to a trigger built by name, not to an object")
            self.trigger = trigger
            self.trigger_name = trigger.name
        else:
            if trigger not in TRIGGER_NAMES:
                raise ValueError(
                    f"unknown trigger {trigger!r}; allowed: {', '.join(map(repr, TRIGGER_NAMES))}"
                )
            kw: dict[str, Any] = {}
            if trigger == "send-on-delta":
                kw["scale"] = self.action_scale
            if opt.g_max is not None:
                if trigger not in ("paper", "paper-alt"):
                    raise ValueError(f"g_max applies to the paper trigger only, not {trigger!r}")
                kw["g_max"] = opt.g_max
            self.trigger = make_trigger(trigger, N, **kw)
            self.trigger_name = trigger
        # the paper's trigger runs inside the controller's fused kernel (exactly this class:
        # a subclass may change its rule)
        trig_obj = self.trigger
        self._paper = trig_obj if type(trig_obj) is PaperDynamicETC else None
        self._fused = self._paper is not None
        self.reset()

    # ---------------------------------------------------------------- state
    def _reset(self, batch_size: int, batched: bool) -> None:
        law = self.law
        law.reset(batch_size)
        B, N = law.batch_size, self.n_agents
        self.trigger.reset(B, N)
        self._batched = batched
        self._held = np.zeros((B, N, 2))  # raw vartheta
        self._e = np.zeros((B, N, 2))  # vartheta_{k-1} - v_k
        self._trig = np.zeros((B, N, 2), dtype=bool)
        self._counts = np.zeros((B, N, 2), dtype=np.int64)
        self._shape_act = (B, N, 4)
        self._views()
        self.n_calls = 0

    def _views(self) -> None:
        """Row views (M, 2) of the held commands and the counts (the kernels' layout), and
        the fused kernel's record of the hold (:class:`~.compiled.HoldArrays`, packed)."""
        self._held_rows = self._held.reshape(-1, 2)
        self._counts_rows = self._counts.reshape(-1, 2)
        hold = _k.HoldArrays(self._held, self._e, self._counts_rows, self._inv_action_scale)
        self._hold: _k.Packed = tuple(hold)

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        for key in ("_held_rows", "_counts_rows", "_hold"):
            state.pop(key, None)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._views()

    def reset(self, seed: int | None = None) -> None:
        """One env (``B = 1``): initial adaptive estimates (0), held commands (0), trigger.

        The controller is deterministic; ``seed`` is accepted for the policy protocol.
        """
        self._reset(1, batched=False)

    def reset_batch(self, batch_size: int) -> None:
        """``B`` copies, all at their initial state; diagnostics get a leading ``B`` axis."""
        self._reset(batch_size, batched=True)

    def reset_copies(self, mask: np.ndarray) -> None:
        """Restart the copies ``mask`` (B,) bool; the others continue.

        A restarted copy's next :meth:`act` is a first sample (every input
        transmits) and it continues exactly as a fresh controller would: its
        estimates, held commands, ``v_{k-1}``, trigger variable and event counts
        are back at their initial values.
        """
        m = _copy_mask(mask, self.law.batch_size)
        self.law.reset(mask=m)
        self.trigger.reset_copies(m)
        self._held[m] = 0.0
        self._counts[m] = 0

    @property
    def batch_size(self) -> int:
        """``B`` (1 after :meth:`reset`)."""
        return self.law.batch_size

    def _out(self, a: np.ndarray) -> np.ndarray:
        return a.copy() if self._batched else a[0].copy()

    @property
    def event_counts(self) -> np.ndarray:
        """Events since the last reset, shape (N, 2) (or (B, N, 2) after :meth:`reset_batch`)."""
        return self._counts if self._batched else self._counts[0]

    @property
    def continuous_command(self) -> np.ndarray:
        """Raw ``v`` of the last call, shape (N, 2) [N, N m] (what time-triggering would send)."""
        return self._out(self.law._v3)

    @property
    def held_command(self) -> np.ndarray:
        """Raw held command ``vartheta`` after the last call, shape (N, 2) [N, N m] (unclipped)."""
        return self._out(self._held)

    @property
    def last_s(self) -> np.ndarray:
        """Sliding variables ``s_m`` of the last call, shape (N, 2)."""
        return self._out(self.law._s3)

    @property
    def last_triggered(self) -> np.ndarray:
        """Transmit flags of the last call, shape (N, 2) bool."""
        return self._out(self._trig)

    @property
    def weights(self) -> np.ndarray:
        """``What_m,i``, shape (N, 2, P) (padded nodes are 0), for the next sample."""
        return self._out(self.law._bn(self.law._W))

    @property
    def dhat(self) -> np.ndarray:
        """``Dhat_m,i``, shape (N, 2), for the next sample."""
        return self._out(self.law._bn(self.law._D))

    @property
    def trigger_internal(self) -> np.ndarray | None:
        """The trigger's internal variable (``g`` or ``n``), shape (N, 2), or None."""
        x = self.trigger.internal
        return None if x is None else self._out(x)

    @property
    def _Xs(self) -> np.ndarray:
        """The last call's scaled network input, shape (N, 2, 5) (diagnostics)."""
        law = self.law
        Xs = np.zeros((law._M, 2, 5)) if law._Xs is None else law._Xs
        return law._bn(Xs) if self._batched else Xs

    def network_command_gain(self) -> np.ndarray:
        """``|d(What . Phi) / d v_{k-1}|`` at the last sample's network input, shape (N, 2).

        See :meth:`CommandLaw.network_command_gain`; 0 before the first call.
        """
        gain = self.law.network_command_gain()
        return gain if self._batched else gain[0]

    # ------------------------------------------------------------------ call
    def raw_inputs(self, observations: Any) -> np.ndarray:
        """The raw observations, float64, SI units.

        ``raw = scaled * observation_scale`` (the env's ``unscale_observation``),
        shape (N, n_obs) for a dict, (B, N, n_obs) for an array.
        """
        raw = self.law.raw_inputs(observations)
        return raw[0] if isinstance(observations, Mapping) else raw

    def _decide(self, obs: np.ndarray, scaled: bool) -> np.ndarray:
        """Steps 1-5 on observation rows (M, D): actions (B, N, 4) float32 (a new array).

        With the paper's trigger (:class:`~.triggers.PaperDynamicETC`) steps 2-5 run
        in one kernel (:func:`.compiled.paper_controller_tail`); with any other
        trigger the law, the trigger object and the hold are called in turn. The
        two give the same numbers (the fused kernel is made of the same functions).
        """
        law = self.law
        self.n_calls += 1
        act = np.empty(self._shape_act, dtype=np.float32)
        paper = self._paper
        if paper is not None:
            law._front(obs, scaled)
            trig = self._trig = np.empty(self._e.shape, dtype=bool)
            _k.paper_controller_tail(
                law._buffers,
                *law._update_consts,
                self._hold,
                paper._fused_inputs(law._t_copy, self.sample_time),  # a TriggerInputs
                trig,
                act.reshape(law._M, 4),
            )
            law._called = True
            return act
        law._compute(obs, scaled)  # 1.-2. into law._v, law._s

        # 3. trigger: e = vartheta_{k-1} - v_k (raw values everywhere)
        held = self._held
        e = np.subtract(held, law._v3, out=self._e)
        trig = self.trigger._decide(e, law._s3, held, law.clock(), self.sample_time)

        # 4. adaptive laws (27)-(28) over one sample: exact exponential, forcing held
        law.advance()

        # 3. (the hold) and 5.: vartheta_k, the events, the actions (clipped, flags +-1)
        self._trig = trig
        _k.hold_and_act(
            self._held_rows,
            law._v,
            trig.reshape(law._M, 2),
            self._counts_rows,
            self._inv_action_scale,
            self.n_agents,
            act.reshape(law._M, 4),
        )
        return act

    def __call__(self, observations: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """One sample of the controller: observations in, float32 actions (4,) per agent out.

        Parameters
        ----------
        observations : dict agent -> ndarray (n_obs,)
            The env's scaled observations of every agent (batch size 1).

        Returns
        -------
        dict agent -> ndarray float32 (4,)
            ``[clip(vartheta_1 / scale_1), clip(vartheta_2 / scale_2), +-1, +-1]``:
            the held commands (clipped to ``[-1, 1]``) and the transmit flags (+1 transmit).
        """
        law = self.law
        if law._B != 1:
            raise RuntimeError(
                f"the dict API drives one env; the controller has {law._B} "
                "copies (use act(), or reset() for one)"
            )
        act = self._decide(law._stack(observations), True)
        return dict(zip(self.agents, act[0], strict=True))

    def act(self, observations: np.ndarray, *, scaled: bool = True) -> np.ndarray:
        """One sample for ``B`` copies: observations (B, N, D) in, actions (B, N, 4) float32 out.

        Parameters
        ----------
        observations : ndarray, shape (B, N, D)
            Copy ``b``, agent ``i``: the agent's observation vector (scaled, the
            env's layout; raw SI values with ``scaled=False``). Each copy's time
            is its own ``time`` entry.
        scaled : bool
            Whether the observations are scaled (default) or raw.

        Returns
        -------
        ndarray float32, shape (B, N, 4)
            Per copy and agent the action of :meth:`__call__`: clipped held
            commands and transmit flags (+1 transmit, -1 hold).
        """
        return self._decide(self.law._rows_of(observations), scaled)

    def __repr__(self) -> str:
        ch = self.options.changes()
        return (
            f"PaperETCController(trigger={self.trigger_name!r}, variant={self.variant!r}, "
            f"n_agents={self.n_agents}, batch_size={self.batch_size}, changes={ch})"
        )
