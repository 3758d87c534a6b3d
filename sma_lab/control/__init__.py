"""Controllers (base: the Controller protocol, reset() and step(reading, y_ref) -> (u, info)):
the MPC optimisers (mpc: IPOPT, rti: real-time iteration), the EKF-MPC controller (ekf_mpc), the
PID (pid) and its tuning (tuning: relay, Ziegler-Nichols, margins, fine-tune), and the inverse-model
feedforward with MRAC (feedforward). Two diagnostics that read the plant's truth, which no bench
gives: the Oracle (oracle) and the true-state MPC (true_state)."""
