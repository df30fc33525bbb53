"""smoothid: flight-test data consistency checks by nonlinear smoothing identification."""

import jax

# Every numerical kernel runs in float64 (see docs/decisions.md).
jax.config.update("jax_enable_x64", True)

__version__ = "0.1.0"


__all__ = ["batch", "check", "CheckResult", "__version__"]


def __getattr__(name):
    # The application API is imported on first use, so that `import smoothid.io` stays light.
    # `smoothid.check` is the package smoothid/check/, which is callable: smoothid.check(...)
    # runs smoothid.check.check(...); smoothid.batch likewise.
    if name == "check":
        import importlib

        return importlib.import_module("smoothid.check")
    if name == "batch":
        import importlib

        return importlib.import_module("smoothid.batch")
    if name == "CheckResult":
        from smoothid.check import CheckResult

        return CheckResult
    raise AttributeError(f"module 'smoothid' has no attribute {name!r}")
