"""Controllers: MPC (CasADi), PID, inverse-model feedforward."""
