"""Physics: one flexible manipulator, its actuator and what acts on it.

The lowest layer of ``flexmas_env``. It imports nothing of the package above it
(only :mod:`flexmas_env.validation`), knows no network, no episode and no API.

* :mod:`.parameters`: the physical parameters of a manipulator and of its actuator.
* :mod:`.beam`: the finite-difference discretization of the Euler-Bernoulli beam on
  its hub, with the textbook results it is checked against.
* :mod:`.step_blocks`: the exact zero-order-hold step matrices built from it, and their cache.
* :mod:`.actuator`: backlash and saturation, :class:`~.actuator.Actuator`.
* :mod:`.disturbances`: the external disturbances and modelling uncertainties.
* :mod:`.pointwise`: the scalar compiled pieces (numba) the engine's passes use, the one
  implementation of each; :mod:`.formulas` the readable oracles the tests check them
  (and the step blocks) against, which nothing in the runtime path calls.
* :mod:`.energies`, :mod:`.arrays`: the energies of a state and aligned arrays.
"""

from flexmas_env.physics.actuator import Actuator
from flexmas_env.physics.beam import (
    BeamModel,
    cantilever_beta_l,
    clamped_frequencies,
    discretize,
    static_tip_deflection,
)
from flexmas_env.physics.disturbances import (
    Disturbance,
    FunctionUncertainty,
    PaperUncertainty,
    SinusoidalDisturbance,
    Uncertainty,
    paper_disturbance,
    paper_uncertainty,
)
from flexmas_env.physics.parameters import ActuatorParams, ManipulatorParams

__all__ = [
    "Actuator",
    "ActuatorParams",
    "BeamModel",
    "Disturbance",
    "FunctionUncertainty",
    "ManipulatorParams",
    "PaperUncertainty",
    "SinusoidalDisturbance",
    "Uncertainty",
    "cantilever_beta_l",
    "clamped_frequencies",
    "discretize",
    "paper_disturbance",
    "paper_uncertainty",
    "static_tip_deflection",
]
