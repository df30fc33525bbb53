"""smoothid: flight-test data consistency checks by nonlinear smoothing identification."""

import jax

# Every numerical kernel runs in float64 (see docs/decisions.md).
jax.config.update("jax_enable_x64", True)

__version__ = "0.1.0"
