"""A network scenario: the agents' plants, actuators, graph, leader and constraints.

:func:`paper_scenario` builds the paper's section-4 network. The scenario is a
frozen dataclass: ``dataclasses.replace`` on it (and on its per-agent
parameters) gives variants, validated again on construction.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np

from flexmas_env.network.graph import SignedDigraph, agent_name, paper_graph
from flexmas_env.physics.disturbances import (
    Disturbance,
    Uncertainty,
    paper_disturbance,
    paper_uncertainty,
)
from flexmas_env.physics.parameters import ActuatorParams, ManipulatorParams
from flexmas_env.validation import check_real, field_of

__all__ = [
    "NetworkScenario",
    "paper_scenario",
]


@dataclass(frozen=True)
class NetworkScenario:
    """N follower manipulators, their actuators, the signed digraph and the leader.

    Every field is checked on construction (and on ``dataclasses.replace``): a value
    of the wrong type or out of range raises a ``ValueError`` naming the field.

    Parameters
    ----------
    manipulators : tuple of ManipulatorParams
        One per agent, in agent order.
    actuators : tuple of ActuatorParams
        One per agent.
    graph : SignedDigraph
        Who receives from whom, and who is pinned to the leader.
    theta_d : float
        Constant leader reference angle ``theta_0 = theta_d`` [rad].
    h_lo, h_hi : tuple of float
        Output-constraint magnitudes of (8) for m = 1, 2: the constraint is
        ``-h_lo[m] < beta_m,i < h_hi[m]`` (both > 0).
    disturbance : Disturbance or None
        ``d(t)``; None for none.
    uncertainty : Uncertainty or None
        ``f(state)``; None for none.
    name : str
        A label for reports.
    """

    manipulators: tuple[ManipulatorParams, ...]
    actuators: tuple[ActuatorParams, ...]
    graph: SignedDigraph
    theta_d: float = 0.5
    h_lo: tuple[float, float] = (25.0, 26.0)
    h_hi: tuple[float, float] = (25.0, 26.0)
    disturbance: Disturbance | None = None
    uncertainty: Uncertainty | None = None
    name: str = "custom"

    def __post_init__(self) -> None:
        # Every field is checked for its type first, so that a wrong value raises a
        # ValueError naming the field (never an AttributeError or TypeError from inside).
        if not isinstance(self.graph, SignedDigraph):
            hint = (
                " (a signed adjacency matrix W and the pinning b make one: "
                "flexmas_env.network.graph.SignedDigraph(W, pinned))"
                if isinstance(self.graph, (np.ndarray, list, tuple))
                else ""
            )
            raise ValueError(
                "scenario: field 'graph' must be a flexmas_env.network.graph.SignedDigraph (e.g. "
                f"flexmas_env.network.graph.paper_graph()), got {type(self.graph).__name__}{hint}"
            )
        n = self.graph.n_agents
        for fld, cls in (("manipulators", ManipulatorParams), ("actuators", ActuatorParams)):
            seq = getattr(self, fld)
            if isinstance(seq, (str, bytes, Mapping)) or not isinstance(seq, Iterable):
                raise ValueError(
                    f"scenario: field {fld!r} must be a tuple of {cls.__name__}, one per agent "
                    f"of the graph ({n}), got {type(seq).__name__}"
                )
            seq = tuple(seq)
            object.__setattr__(self, fld, seq)
            if len(seq) != n:
                raise ValueError(
                    f"scenario: field {fld!r} needs one entry per agent of the graph ({n}), "
                    f"got {len(seq)}"
                )
            for i, item in enumerate(seq):
                if not isinstance(item, cls):
                    raise ValueError(
                        f"{agent_name(i)}: field {fld!r} must hold {cls.__name__} "
                        f"instances, got {type(item).__name__} at index {i}"
                    )
        theta_d = check_real(self.theta_d, field_of("scenario", "theta_d"), unit="rad")
        object.__setattr__(self, "theta_d", theta_d)
        for fld in ("h_lo", "h_hi"):
            pair = getattr(self, fld)
            if isinstance(pair, (str, bytes)) or not isinstance(pair, Iterable):
                raise ValueError(
                    f"scenario: field {fld!r} must be a pair of numbers > 0 (m = 1, 2), "
                    f"got {pair!r}"
                )
            pair = tuple(pair)
            if len(pair) != 2:
                raise ValueError(f"scenario: field {fld!r} needs 2 values (m = 1, 2), got {pair!r}")
            pair = tuple(
                check_real(v, field_of("scenario", f"{fld}[{k}]"), low=0.0, low_open=True)
                for k, v in enumerate(pair)
            )
            object.__setattr__(self, fld, pair)
        if self.disturbance is not None and not callable(self.disturbance):
            raise ValueError(
                "scenario: field 'disturbance' must be None or a callable d(t) -> (N, 2) "
                "array (e.g. a flexmas_env.physics.disturbances.SinusoidalDisturbance), got "
                f"{type(self.disturbance).__name__}"
            )
        if self.uncertainty is not None and not isinstance(self.uncertainty, Uncertainty):
            raise ValueError(
                "scenario: field 'uncertainty' must be None or an Uncertainty (with "
                "'linear_gain' and 'nonlinear(signals, t)', e.g. a "
                "flexmas_env.physics.disturbances.FunctionUncertainty), got "
                f"{type(self.uncertainty).__name__}"
            )
        if not isinstance(self.name, str):
            raise ValueError(f"scenario: field 'name' must be a str, got {self.name!r}")

    @property
    def n_agents(self) -> int:
        """Number of follower agents N."""
        return self.graph.n_agents

    @property
    def agent_names(self) -> tuple[str, ...]:
        """``manipulator_1 .. manipulator_N``."""
        return tuple(agent_name(i) for i in range(self.n_agents))


def paper_scenario() -> NetworkScenario:
    """The paper's section-4 network: 6 agents on the default signed digraph.

    All numbers from the paper's section 4 (docs/model.md sections 1-4), agent
    ``i = 1..6``; the graph is docs/model.md section 3's default (the paper's
    Figure 3 did not survive).
    """
    manipulators = tuple(
        ManipulatorParams(
            l=1.0,  # l = 1.0 m                       (section 4)
            EI=2.0 + 0.01 * i,  # E_i I_i = 2.0 + 0.01 i N m^2  (section 4)
            T=10.0 + 0.02 * i,  # T_i = 10.0 + 0.02 i N         (section 4)
            Ih=0.10 + 0.01 * i,  # I_hi = 0.10 + 0.01 i kg m^2   (section 4)
            m=2.5 + 0.1 * i,  # m_i = 2.5 + 0.1 i kg          (section 4)
            rho=0.1 + 0.01 * i,  # rho_i = 0.1 + 0.01 i kg/m     (section 4)
            c=20.0,  # c_i = 20 N s/m                (section 4)
            name=agent_name(i - 1),
        )
        for i in range(1, 7)
    )
    actuators = tuple(
        ActuatorParams(
            p=(0.6, 0.5),  # p_1i = 0.6, p_2i = 0.5            (section 4, (3))
            Br=(0.2, 0.2),  # B_r1i = B_r2i = 0.2              (section 4, (3))
            Bl=(-0.1, -0.1),  # B_l1i = B_l2i = -0.1           (section 4, (3))
            uL=(-10.0, -10.0),  # u_Lmi = -10                  (section 4, (2))
            uR=(10.0, 10.0),  # u_Rmi = 10                     (section 4, (2))
            name=agent_name(i - 1),
        )
        for i in range(1, 7)
    )
    return NetworkScenario(
        manipulators=manipulators,
        actuators=actuators,
        graph=paper_graph(),  # docs/model.md section 3
        theta_d=0.5,  # theta_d = 0.5 rad                         (section 4)
        h_lo=(25.0, 26.0),  # |underline h_1| = 25, |underline h_2| = 26 (section 4, (8))
        h_hi=(25.0, 26.0),  # bar h_1 = 25, bar h_2 = 26           (section 4, (8))
        disturbance=paper_disturbance(6),  # d1, d2                 (section 4)
        uncertainty=paper_uncertainty(6),  # f1, f2                 (section 4)
        name="paper",
    )
