"""Per-agent observation layout of ``flexmas_v0``: names, units, scales, bounds.

Every agent observes one float32 vector. Its entries, their units, the scale
that brings them to numbers of order one and the (finite) bounds of the
observation space are fixed by :func:`build_layout`. The engine's compiled pass
(:func:`flexmas_env.core.observation_pass.observe`, the one implementation) computes the
*unscaled* entries (SI units) from the simulator's boundary signals and the protocol
terms of docs/model.md sections 4-5;
:func:`flexmas_env.core.formulas.raw_observations` states them readably (the tests'
oracle). The environment returns ``scaled = raw / scale`` as float32;
``raw = scaled * scale`` gives them back (:meth:`ObservationLayout.unscale`).

Entries (raw units), in order (``l`` is the agent's link length, ``a`` its gauge):

=========  =========  ==========================================================
name       unit       meaning
=========  =========  ==========================================================
theta      rad        hub angle
thetad     rad/s      hub angular velocity
y_tip      m          tip deflection y(l)
yd_tip     m/s        tip deflection rate
x_tip      m          tip displacement x(l) = l theta + y(l)
xd_tip     m/s        its rate
dy_tip     -          tip slope y'(l)
ddy_root   1/m        root curvature y''(0)
dddy_tip   1/m^2      tip shear / EI, y'''(l)
alpha1     m          tracking error (6): l alpha2 + y(l)
alpha2     rad        tracking error (6): theta - a theta_d
alphad1    m/s        l thetad + yd(l)
alphad2    rad/s      thetad
beta1      m          (Hbar alpha1)_i, protocol (7)
beta2      rad        (Hbar alpha2)_i
betad1     m/s        (Hbar alphad1)_i
betad2     rad/s      (Hbar alphad2)_i
hbeta1     m          (Hbar beta1)_i, the barrier term of (26)
hbeta2     rad        (Hbar beta2)_i
ref_theta  rad        a theta_d (the agent's reference angle)
ref_tip    m          a l theta_d (its reference tip position)
cmd1       N          last transmitted tip-force command
cmd2       N m        last transmitted hub-torque command
since1     s          time since input 1's last trigger (elapsed time before the first)
since2     s          time since input 2's last trigger
time       s          elapsed time
y_1..y_n   m          (profile mode only) deflection at grid nodes 1..n (clamp excluded)
=========  =========  ==========================================================

The protocol entries use the whole network's alphas (that is what the
interaction protocol (7) delivers), each agent receiving its own row.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from flexmas_env.physics.beam import SIGNAL_NAMES, SIGNAL_UNITS

__all__ = [
    "OBS_LIMIT",
    "TIME_SCALE",
    "MAX_HORIZON",
    "BOUNDARY_NAMES",
    "BOUNDARY_UNITS",
    "OBSERVATION_MODES",
    "ObservationLayout",
    "ProtocolConstants",
    "build_layout",
]

#: Scaled bound of every entry without a physical bound: ``|raw / scale| <= OBS_LIMIT``.
OBS_LIMIT = 1000.0

#: Scale of the elapsed time and the times since the last triggers [s]: the paper's 20 s
#: episode, fixed (not the horizon), so a policy trained on short episodes (or from staggered
#: starts) sees the same time entries as in a 20 s evaluation.
TIME_SCALE = 20.0
#: The longest horizon whose times stay inside their bounds: ``OBS_LIMIT * TIME_SCALE`` [s].
MAX_HORIZON = OBS_LIMIT * TIME_SCALE

#: Observation modes: boundary signals only, or also the sampled deflection profile.
OBSERVATION_MODES = ("boundary", "profile")

_PROTOCOL_NAMES = (
    "alpha1",
    "alpha2",
    "alphad1",
    "alphad2",
    "beta1",
    "beta2",
    "betad1",
    "betad2",
    "hbeta1",
    "hbeta2",
    "ref_theta",
    "ref_tip",
    "cmd1",
    "cmd2",
    "since1",
    "since2",
    "time",
)
_PROTOCOL_UNITS = (
    "m",
    "rad",
    "m/s",
    "rad/s",
    "m",
    "rad",
    "m/s",
    "rad/s",
    "m",
    "rad",
    "rad",
    "m",
    "N",
    "N m",
    "s",
    "s",
    "s",
)

#: The per-agent entries of the boundary observation mode, in order.
BOUNDARY_NAMES: tuple[str, ...] = tuple(SIGNAL_NAMES) + _PROTOCOL_NAMES
#: Their raw units.
BOUNDARY_UNITS: tuple[str, ...] = tuple(SIGNAL_UNITS) + _PROTOCOL_UNITS

_IDX = {name: k for k, name in enumerate(BOUNDARY_NAMES)}
N_SIG = len(SIGNAL_NAMES)
# column slices of the raw observation
SL_SIGNALS = slice(0, N_SIG)
SL_ALPHA = slice(_IDX["alpha1"], _IDX["alpha2"] + 1)
SL_ALPHAD = slice(_IDX["alphad1"], _IDX["alphad2"] + 1)
SL_BETA = slice(_IDX["beta1"], _IDX["beta2"] + 1)
SL_BETAD = slice(_IDX["betad1"], _IDX["betad2"] + 1)
SL_HBETA = slice(_IDX["hbeta1"], _IDX["hbeta2"] + 1)
SL_REF = slice(_IDX["ref_theta"], _IDX["ref_tip"] + 1)
SL_CMD = slice(_IDX["cmd1"], _IDX["cmd2"] + 1)
SL_SINCE = slice(_IDX["since1"], _IDX["since2"] + 1)
I_TIME = _IDX["time"]
N_BOUNDARY = len(BOUNDARY_NAMES)


@dataclass(frozen=True)
class ProtocolConstants:
    """What the protocol needs of the scenario, as arrays (precomputed once).

    Attributes
    ----------
    Hbar : ndarray, shape (N, N)
        ``H^T D + D H`` (docs/model.md section 3).
    gauge : ndarray, shape (N,)
        ``a_i = +-1``.
    l : ndarray, shape (N,)
        Link lengths [m].
    theta_d : float
        Leader angle [rad].
    references : ndarray, shape (N, 2)
        ``[a theta_d, a l theta_d]`` per agent [rad, m] (derived).
    """

    Hbar: np.ndarray
    gauge: np.ndarray
    l: np.ndarray
    theta_d: float
    references: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        ref = np.asarray(self.gauge, dtype=np.float64) * self.theta_d
        refs = np.stack([ref, ref * np.asarray(self.l, dtype=np.float64)], axis=1)
        refs.flags.writeable = False
        object.__setattr__(self, "references", refs)

    @classmethod
    def from_scenario(cls, scenario) -> ProtocolConstants:
        """Take ``Hbar``, the gauge, the lengths and ``theta_d`` from a scenario."""
        g = scenario.graph
        Hbar = np.array(g.Hbar, dtype=np.float64)
        gauge = np.array(g.gauge, dtype=np.float64)
        l = np.array([p.l for p in scenario.manipulators], dtype=np.float64)
        for a in (Hbar, gauge, l):
            a.flags.writeable = False
        return cls(Hbar=Hbar, gauge=gauge, l=l, theta_d=float(scenario.theta_d))


@dataclass(frozen=True)
class ObservationLayout:
    """Names, units, scales and bounds of one agent's observation vector.

    Attributes
    ----------
    names, units : tuple of str
        Entry names and their raw units, in order.
    scale : ndarray float64, shape (n_obs,)
        ``scaled = raw / scale`` (read-only).
    low, high : ndarray float32, shape (n_obs,)
        Bounds of the (scaled) observation space (read-only).
    mode : str
        ``"boundary"`` or ``"profile"``.
    n_profile : int
        Number of appended profile entries (0 in boundary mode).
    """

    names: tuple[str, ...]
    units: tuple[str, ...]
    scale: np.ndarray
    low: np.ndarray
    high: np.ndarray
    mode: str
    n_profile: int

    @property
    def n_obs(self) -> int:
        """Length of the observation vector."""
        return len(self.names)

    @property
    def index(self) -> dict[str, int]:
        """Entry name -> position."""
        return {name: k for k, name in enumerate(self.names)}

    def unscale(self, obs: np.ndarray) -> np.ndarray:
        """Raw float64 values (SI units) of scaled observations ``(..., n_obs)``."""
        arr = np.asarray(obs, dtype=np.float64)
        if arr.ndim == 0 or arr.shape[-1] != self.n_obs:
            raise ValueError(
                f"observation: last axis must have length {self.n_obs} (the entries "
                f"{self.names[0]}..{self.names[-1]}), got shape {arr.shape}"
            )
        return arr * self.scale

    def table(self) -> str:
        """A plain-text table of the entries: name, unit, scale, raw bounds."""
        rows = [f"{'name':<10} {'unit':<6} {'scale':>10} {'raw low':>12} {'raw high':>12}"]
        for k, name in enumerate(self.names):
            s = self.scale[k]
            rows.append(
                f"{name:<10} {self.units[k]:<6} {s:>10.4g} {self.low[k] * s:>12.4g} "
                f"{self.high[k] * s:>12.4g}"
            )
        return "\n".join(rows)


def default_scales(scenario, action_scale: np.ndarray, time_scale: float) -> dict[str, float]:
    """The scale of every boundary entry (raw units per unit of scaled observation).

    Fixed physical scales for the beam signals (chosen from the paper scenario's
    uncontrolled, random-action and PD-controlled runs, where they peak at
    about 1 to 6 scale units); the scenario's constraint magnitudes for beta,
    ``lambda_max(Hbar)`` for betad and ``lambda_max(Hbar) h`` for ``Hbar beta``;
    the largest action scale for the commands; ``time_scale`` (the env passes
    :data:`TIME_SCALE`, 20 s, whatever its horizon) for the elapsed time and the times
    since the last triggers (``since <= time``, so any episode up to ``OBS_LIMIT``
    time scales, :data:`MAX_HORIZON`, keeps them inside their bounds).
    """
    l = max(p.l for p in scenario.manipulators)
    lam = float(np.max(np.linalg.eigvalsh(np.asarray(scenario.graph.Hbar, dtype=float))))
    h = [max(scenario.h_lo[m], scenario.h_hi[m]) for m in range(2)]
    cmd = np.max(np.asarray(action_scale, dtype=float), axis=0)
    return {
        "theta": 1.0,
        "thetad": 1.0,
        "y_tip": 0.1,
        "yd_tip": 1.0,
        "x_tip": l,
        "xd_tip": l,
        "dy_tip": 0.1,
        "ddy_root": 1.0,
        "dddy_tip": 1.0,
        "alpha1": l,
        "alpha2": 1.0,
        "alphad1": l,
        "alphad2": 1.0,
        "beta1": h[0],
        "beta2": h[1],
        "betad1": lam * l,
        "betad2": lam,
        "hbeta1": lam * h[0],
        "hbeta2": lam * h[1],
        "ref_theta": 1.0,
        "ref_tip": l,
        "cmd1": float(cmd[0]),
        "cmd2": float(cmd[1]),
        "since1": float(time_scale),  # since <= time: the same scale keeps both in bounds
        "since2": float(time_scale),
        "time": float(time_scale),
    }


def build_layout(
    scenario,
    n_segments: int,
    action_scale: np.ndarray,
    time_scale: float,
    mode: str = "boundary",
) -> ObservationLayout:
    """The observation layout of a scenario.

    Parameters
    ----------
    scenario : NetworkScenario
        Gives the lengths, ``Hbar`` and the constraint magnitudes.
    n_segments : int
        Grid segments (the profile mode appends ``n_segments`` entries).
    action_scale : ndarray, shape (N, 2)
        Command scale per agent and input [N, N m]; the command entries are
        scaled by its largest value per input, so they lie in [-1, 1].
    time_scale : float
        Scale of the elapsed time [s] (the environment passes :data:`TIME_SCALE`).
    mode : str
        ``"boundary"`` or ``"profile"``.

    Bounds (scaled): ``[-OBS_LIMIT, OBS_LIMIT]`` for every entry without a
    physical bound; ``[-1, 1]`` for the commands; ``[0, OBS_LIMIT]`` for the
    times.
    """
    if mode not in OBSERVATION_MODES:
        raise ValueError(f"observation_mode must be one of {OBSERVATION_MODES}, got {mode!r}")
    scales = default_scales(scenario, action_scale, time_scale)
    names = list(BOUNDARY_NAMES)
    units = list(BOUNDARY_UNITS)
    scale = [scales[name] for name in names]
    n_profile = 0
    if mode == "profile":
        n_profile = int(n_segments)
        names += [f"y_{j}" for j in range(1, n_profile + 1)]
        units += ["m"] * n_profile
        scale += [scales["y_tip"]] * n_profile
    scale_arr = np.array(scale, dtype=np.float64)
    if not (np.all(np.isfinite(scale_arr)) and np.all(scale_arr > 0)):
        bad = names[int(np.flatnonzero(~(np.isfinite(scale_arr) & (scale_arr > 0)))[0])]
        raise ValueError(f"observation: the scale of {bad!r} must be finite and > 0")
    low = np.full(len(names), -OBS_LIMIT, dtype=np.float32)
    high = np.full(len(names), OBS_LIMIT, dtype=np.float32)
    low[SL_CMD], high[SL_CMD] = -1.0, 1.0
    low[SL_SINCE] = 0.0
    low[I_TIME] = 0.0
    for a in (scale_arr, low, high):
        a.flags.writeable = False
    return ObservationLayout(
        names=tuple(names),
        units=tuple(units),
        scale=scale_arr,
        low=low,
        high=high,
        mode=mode,
        n_profile=n_profile,
    )
