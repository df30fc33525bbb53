"""smoothid: flight-test data consistency checks by nonlinear smoothing identification."""

import jax

# Every numerical kernel runs in float64 (see docs/decisions.md).
jax.config.update("jax_enable_x64", True)

__version__ = "0.1.0"


__all__ = ["check", "CheckResult", "__version__"]


def __getattr__(name):
    # The application API is imported on first use, so that `import smoothid.io` stays light.
    if name in ("check", "CheckResult"):
        from smoothid import consistency

        return getattr(consistency, name)
    raise AttributeError(f"module 'smoothid' has no attribute {name!r}")
