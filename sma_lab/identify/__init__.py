"""Identification of the GPI / SGPI models from a temperature -> output record (paper Section 2.4).

The objective is eq. 17, the mean square error J(X) = mean((y0 - y(X))^2) between the measured
output y0 and the simulated one, over the parameter vector X = [a0..a3, b0..b3, rho, tau, c].

- ``objective``: search coordinates, the bounds preset, the scaling degeneracy and ``Objective``.
- ``pso``: a global-best particle swarm optimiser (with differential moves) vectorised over the
  swarm. The whole swarm is one (P, 11) parameter stack, simulated by sma_lab.models.hysteresis in a
  single pass over time.
- ``refine``: scipy.optimize.least_squares on the smooth SGPI, with the exact Jacobian of the
  simulated output obtained by propagating forward sensitivities through the recursion
  (``sgpi_sensitivity``).
- ``fit``: PSO then refinement (``fit``, ``HysteresisRegressor``, ``fit_table`` for a user's
  file), returning a ``FitResult``.

Above this core: Table 2 on the rig and the NiTi Flexinol study for ``sma-lab reproduce`` live in
sma_lab.reproduce.identification, the identifiability studies (the scaling valley, the spread of
fits over seeds) in sma_lab.studies.identification, the notebook's panel in sma_lab.widgets.identify.

See sma_lab.identify.objective for the two modelling choices every fit makes: the search
coordinates (transition centres instead of a2, b2) and the fixed rho that removes the scaling
degeneracy of docs/paper_notes.md section 2.
"""

from .fit import EXTEND_ROUNDS, HEADLINE_RESTARTS, FitResult, HysteresisRegressor, fit, fit_table
from .objective import (
           MIN_SAMPLES,
           MODELS,
           PAPER_FIXED,
           SEARCH_NAMES,
           Bounds,
           Objective,
           bounds_preset,
           from_search,
           normalised_rho,
           to_search,
)
from .pso import PSOOptions, PSOResult, pso
from .refine import RefineResult, refine, scaled_params, sgpi_sensitivity

__all__ = ["EXTEND_ROUNDS", "HEADLINE_RESTARTS", "FitResult", "HysteresisRegressor", "fit", "fit_table",
           "MIN_SAMPLES", "MODELS", "PAPER_FIXED",
           "SEARCH_NAMES", "Bounds", "Objective", "bounds_preset", "from_search", "normalised_rho",
           "to_search",
           "PSOOptions", "PSOResult", "pso", "RefineResult", "refine", "scaled_params", "sgpi_sensitivity"]
