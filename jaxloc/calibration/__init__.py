"""Fitting model parameters with optax; losses; the classical EM baseline."""
