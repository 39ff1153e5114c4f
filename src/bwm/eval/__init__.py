"""Evaluation as in paper 4.1: splits, metrics, full-length sim-to-sim rollouts, reports."""
