"""Training: sequence-level PPO with the world-model losses of Eq. (2)."""
