"""Controllers (base: the Controller protocol, reset() and step(reading, y_ref) -> (u, info)):
the MPC optimisers (mpc: IPOPT, rti: real-time iteration), the EKF-MPC controller (ekf_mpc), the
PID (pid) and its tuning (tuning: relay, Ziegler-Nichols, margins, fine-tune; fopdt: step tests,
FOPDT fits and PI rules), notebook 01b's temperature loop (lab), and the inverse-model feedforward
with MRAC (feedforward). Four diagnostics that read the plant's truth, which no bench gives: the
Oracle (oracle), the true-state MPC (true_state), the full-information input (full_information)
and the receding-horizon NLP on the true state (preview)."""
