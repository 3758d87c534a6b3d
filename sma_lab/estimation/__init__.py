"""Estimation: the paper's EKF on filterpy, its noise specs, runners over records, consistency.

- ``ekf``: NoiseSpec, the SGPIEKF filter (predict / update / step), default_P0;
- ``filtering``: the paper's excitation, simulate_truth (via sma_lab.plants.paper), run_ekf,
  run_ukf;
- ``consistency``: mse_table, chi2_band, scalar_steady_state;
- ``scalar``: GHFilter and ScalarKF, the one-state filters of notebook 05's on-ramp, and run_scalar;
- ``thermal``: ThermalLagKF, the spring's temperature behind a lagged thermocouple (the
  feedforward's, where an EKF-MPC has its lag state).

The paper's studies built on this filter (Tables 3-4, Figures 10-11) are in
sma_lab.studies.estimation.
"""

from .consistency import chi2_band, mse_table, scalar_steady_state
from .ekf import PAPER_Q_STD, R_READINGS, SGPIEKF, NoiseSpec, check_covariance, default_P0
from .filtering import EKFRun, Record, paper_excitation, run_ekf, run_ukf, simulate_truth
from .scalar import GHFilter, ScalarKF, run_scalar
from .thermal import ThermalLagKF

__all__ = ["chi2_band", "mse_table", "scalar_steady_state", "PAPER_Q_STD", "R_READINGS", "SGPIEKF",
           "NoiseSpec", "check_covariance", "default_P0", "EKFRun", "Record", "paper_excitation", "run_ekf",
           "run_ukf", "simulate_truth", "GHFilter", "ScalarKF", "run_scalar", "ThermalLagKF"]
