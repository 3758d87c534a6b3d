"""The models: thermal (current -> temperature), hysteresis (temperature -> stiffness: GPI, SGPI)
and the 12-state SGPI state-space model (numpy and CasADi from one definition).

Verbs: a model steps with ``step(x, u)`` (the state-space and thermal models); the hysteresis
models keep the contract ``initial_state(T0)``, ``step(T, w)``, ``output(w)``, ``simulate(T)``.
``compiled_loops()`` says whether the simulation's time loops run compiled (numba, the ``fast``
extra) or in numpy: the same numbers either way.
"""

from ._compiled import available as compiled_loops
from .hysteresis import GPI, SGPI, model_for, triangle_loop
from .statespace import StateSpaceModel
from .thermal import ContinuousThermal, DiscreteThermal

__all__ = ["compiled_loops", "GPI", "SGPI", "model_for", "triangle_loop", "StateSpaceModel",
           "ContinuousThermal", "DiscreteThermal"]
