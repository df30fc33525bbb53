"""Writing a check's outputs: parameters.json, smoothed.csv and report.html, atomically."""

from __future__ import annotations

import json
from pathlib import Path

from smoothid.files import atomic_write_text

__all__ = ["write_outputs"]


def write_outputs(result, out_dir, report: bool = True) -> dict[str, Path]:
    """Write the outputs of a :class:`~smoothid.check.CheckResult` into ``out_dir``."""
    out = Path(out_dir)
    paths = {
        "parameters": atomic_write_text(out / "parameters.json", json.dumps(result.to_json(), indent=2) + "\n"),
        "smoothed": atomic_write_text(out / "smoothed.csv", result.smoothed.to_csv(index=False, float_format="%.10g")),
    }
    if report:
        from smoothid.report.html import render_report

        paths["report"] = atomic_write_text(out / "report.html", render_report(result))
    return paths
