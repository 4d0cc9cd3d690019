"""jaxloc: vectorised, jit-compiled, differentiable robot localization in JAX."""

__version__ = "0.1.0"
