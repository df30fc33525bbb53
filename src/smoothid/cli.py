"""The ``smoothid`` command line: parse, call the Python API, print. No logic of its own.

Exit codes: 0 success; 2 bad input (one line on stderr naming the file, column or key); 3 the
identification did not converge (the outputs and the report are still written).
"""

from __future__ import annotations

import sys
import time
from enum import Enum
from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.progress import Progress, SpinnerColumn, TextColumn, TimeElapsedColumn
from rich.table import Table

from smoothid.errors import InputError
from smoothid.methods import METHODS

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="Flight-test data consistency checks by nonlinear smoothing identification.",
)
err_console = Console(stderr=True)
console = Console()


#: --method choices, from the one registry of methods.
MethodName = Enum("MethodName", {name.replace("-", "_"): name for name in METHODS}, type=str)


class Strategy(str, Enum):
    joint = "joint"
    nested = "nested"


class Case(str, Enum):
    vsra = "vsra"
    north_crossing = "north-crossing"


def _fail(message: str, code: int = 2):
    err_console.print(f"smoothid: error: {message}", markup=False, highlight=False, soft_wrap=True)
    raise typer.Exit(code)


def _run_check(flight, config, estimate, out, fmt, t_from, t_to, method, quiet=False, max_iterations=None,
               allow_truncated=False, strategy=None):
    from dataclasses import replace

    from smoothid.check import CheckOptions, check
    from smoothid.report.outputs import check_output_dir, write_outputs

    out = check_output_dir(out, inputs=[flight, config])  # before any computation
    options = CheckOptions()
    ident = options.identify
    if max_iterations is not None:
        ident = replace(ident, bfgs=replace(ident.bfgs, max_iterations=max_iterations))
    if strategy is not None:
        ident = replace(ident, strategy=strategy)
    options = replace(options, identify=ident)

    start = time.perf_counter()
    with Progress(
        SpinnerColumn(), TextColumn("{task.description}"), TimeElapsedColumn(),
        console=err_console, transient=True, disable=quiet,
    ) as bar:
        task = bar.add_task("reading data", total=None)

        def progress(stage, iteration, cost):
            bar.update(task, description=f"{stage} {iteration}: cost {cost:.6g}")

        result = check(flight, config, estimate=estimate, format=fmt, t_from=t_from, t_to=t_to,
                       method=method, allow_truncated=allow_truncated, options=options, progress=progress)
        bar.update(task, description="writing report")
        paths = write_outputs(result, out)
    elapsed = time.perf_counter() - start
    return result, paths, elapsed


def _print_parameters(result, truth: dict | None = None):
    table = Table(title="Identified measurement errors (Eq. 12: measured = scale * true + bias)")
    table.add_column("parameter")
    table.add_column("estimate", justify="right")
    table.add_column("std. error", justify="right")
    table.add_column("unit")
    if truth is not None:
        table.add_column("true", justify="right")
        table.add_column("(est - true) / s.e.", justify="right")
    for row in result.parameters.itertuples():
        ok = bool(getattr(row, "identifiable", True))
        cells = [row.name, f"{row.display_value:.5g}", f"{row.display_stderr:.2g}" if ok else "not identifiable",
                 row.display_unit]
        if truth is not None:
            t_si = truth.get(row.name, 1.0 if row.kind == "scale" else 0.0)
            factor = row.display_value / row.value if row.value else 1.0
            cells += [f"{t_si * factor:.5g}", f"{(row.value - t_si) / row.stderr:+.2f}" if ok else "-"]
        table.add_row(*cells)
    console.print(table)


def _print_verdict(result):
    if result.consistency is None or not len(result.consistency):
        return
    table = Table(title="Consistency verdict (residual against the channel's noise floor)")
    for col, just in (("channel", "left"), ("RMS", "right"), ("noise floor", "right"), ("ratio", "right"),
                      ("whiteness p", "right"), ("verdict", "left")):
        table.add_column(col, justify=just)
    for r in result.consistency.itertuples():
        verdict = "consistent" if r.consistent else f"INCONSISTENT{': ' + r.cause if isinstance(r.cause, str) else ''}"
        table.add_row(r.channel, f"{r.display_rms:.3g} {r.display_unit}", f"{r.display_noise_floor:.3g}",
                      f"{r.ratio:.2f}", f"{r.whiteness_p:.2g}", verdict,
                      style=None if r.consistent else "bold red")
    console.print(table)


@app.command("check")
def check_command(
    flight: str = typer.Argument(..., help="Flight record: CSV, Parquet, MAT, ULog (.ulg), DataFlash (.bin, .px4log)."),
    config: Optional[str] = typer.Option(None, "--config", "-c", help="TOML configuration."),
    estimate: Optional[str] = typer.Option(None, "--estimate", "-e", help="Parameters to estimate, e.g. p.bias,phi.scale."),
    out: str = typer.Option("smoothid-out", "--out", "-o", help="Output folder (smoothid's own: replaced as a whole)."),
    fmt: Optional[str] = typer.Option(None, "--format", help="csv, parquet, mat, ulog or dataflash."),
    t_from: Optional[float] = typer.Option(None, "--from", help="Start of the segment, s."),
    t_to: Optional[float] = typer.Option(None, "--to", help="End of the segment, s."),
    method: MethodName = typer.Option(
        "smoothing", "--method",
        help="; ".join(f"{m.name}: {m.summary}" for m in METHODS.values()) + ".",
    ),
    max_iterations: Optional[int] = typer.Option(None, "--max-iterations", min=0, help="Quasi-Newton iterations at most."),
    allow_truncated: bool = typer.Option(False, "--allow-truncated", help="Read a damaged log up to the damage."),
    strategy: Optional[Strategy] = typer.Option(
        None, "--strategy", help="smoothing method: joint (default, one sweep per update) or nested (Sec. II as printed, BFGS)."
    ),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar or table."),
):
    """Identify sensor errors, reconstruct the flight path, write parameters.json, smoothed.csv, report.html."""
    from smoothid.report.outputs import OutputDirError, write_status

    try:
        result, paths, elapsed = _run_check(flight, config, estimate, out, fmt, t_from, t_to, method.value, quiet,
                                            max_iterations, allow_truncated, strategy.value if strategy else None)
    except OutputDirError as exc:  # nothing may be written there
        _fail(str(exc))
    except InputError as exc:
        write_status(out, "failed", str(exc), 2, flight)
        _fail(str(exc))
    except OSError as exc:  # the disk refused the outputs; the folder keeps its earlier set
        write_status(out, "failed", f"writing the outputs failed: {exc}", 2, flight)
        _fail(f"--out {out}: cannot write the outputs ({exc.strerror or exc}); the folder keeps what it held")
    except KeyboardInterrupt as exc:
        code = getattr(exc, "exit_code", 130)
        write_status(out, "interrupted", f"interrupted (exit {code}) before the outputs were written", code, flight)
        err_console.print("smoothid: interrupted; no outputs written", markup=False)
        raise typer.Exit(code)
    if not quiet:
        _print_parameters(result)
        _print_verdict(result)
        for w in result.warnings:
            err_console.print(f"warning: {w}", markup=False)
        console.print(f"outputs in {out} ({elapsed:.1f} s)", markup=False)
    if not result.converged:
        err_console.print(f"smoothid: the identification did not converge: {result.engine.message}", markup=False)
        raise typer.Exit(3)


@app.command("simulate")
def simulate_command(
    case: Case = typer.Argument(Case.vsra, help="vsra (the paper's Sec. IV manoeuvre) or north-crossing."),
    out: Path = typer.Option(Path("smoothid-sim"), "--out", "-o", help="Output folder."),
    seed: int = typer.Option(0, "--seed", help="Noise seed."),
):
    """Write flight.csv, config.toml and truth.json of a simulated flight test."""
    from smoothid.aircraft.simulate import north_crossing_case, vsra_case

    sim = vsra_case(seed=seed) if case is Case.vsra else north_crossing_case(seed=seed)
    paths = sim.write(out)
    for p in paths.values():
        console.print(str(p), markup=False)


@app.command("demo")
def demo_command(
    out: Path = typer.Option(Path("smoothid-out"), "--out", "-o", help="Output folder."),
    seed: int = typer.Option(0, "--seed", help="Noise seed of the simulated flight."),
    case: Optional[Path] = typer.Option(None, "--case", help="Folder of the simulated flight (default: OUT-case)."),
):
    """Simulate the paper's VSRA flight, check it, write the report, compare with the truth."""
    import json

    from smoothid.aircraft.simulate import vsra_case

    sim = vsra_case(seed=seed)
    case_dir = case if case is not None else Path(f"{out}-case")  # beside: --out holds only the outputs
    files = sim.write(case_dir)
    console.print(f"simulated the VSRA manoeuvre of Sec. IV into {case_dir}", markup=False)
    try:
        result, paths, elapsed = _run_check(str(files["flight.csv"]), str(files["config.toml"]), None, out,
                                            None, None, None, "smoothing")
    except InputError as exc:  # pragma: no cover - the simulated case is valid input
        _fail(str(exc))
    truth = json.loads(Path(files["truth.json"]).read_text())["parameters"]
    _print_parameters(result, truth)
    _print_verdict(result)
    for w in result.warnings:
        err_console.print(f"warning: {w}", markup=False)
    console.print(f"report: {paths['report']} ({elapsed:.1f} s)", markup=False)
    if not result.converged:
        raise typer.Exit(3)


def _enable_compilation_cache():
    """Keep compiled kernels between runs (``$XDG_CACHE_HOME/smoothid/jax``); a second check of
    the same kind of record then skips most of the compilation. ``SMOOTHID_NO_CACHE=1`` opts out."""
    import os

    if os.environ.get("SMOOTHID_NO_CACHE"):
        return
    import jax

    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    try:
        jax.config.update("jax_compilation_cache_dir", os.path.join(base, "smoothid", "jax"))
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    except Exception:  # pragma: no cover - an old JAX without the option: run uncached
        pass


class _Terminated(KeyboardInterrupt):
    """SIGTERM, handled like Ctrl-C so that the outputs stay one set (exit 143)."""

    exit_code = 143


def _on_sigterm(signum, frame):  # pragma: no cover - measured by hand, docs/reliability.md
    raise _Terminated()


def main(argv: list[str] | None = None) -> int:
    """Console-script entry point."""
    import signal
    import threading

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _on_sigterm)
    _enable_compilation_cache()
    try:
        app(args=argv, standalone_mode=True)
    except SystemExit as exc:
        return int(exc.code or 0) if not isinstance(exc.code, str) else 2
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
