"""Experiments: the paper's sweeps, result store, figures and report; GPR hyperparameter fit."""
