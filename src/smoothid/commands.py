"""The commands of ``smoothid``: parse, call the Python API, print. No logic of its own.

:func:`smoothid.cli.main` is the entry point: it handles signals, broken pipes and anything
that escapes from here (``docs/reliability.md``) and imports this module only when a command
needs it (``smoothid --version`` never does).

Exit codes: 0 success; 2 bad input (one line on stderr naming the file, column or key and
the fix); 3 the identification did not converge (the outputs and the report are still
written); for ``smoothid batch``, 3 when any flight failed or did not converge (the fleet
files are still written); 130 / 143 interrupted (SIGINT / SIGTERM; finished flights are
kept); 1 an internal error (a bug: one line asking for a report, the traceback saved).

Output: results (tables) on stdout; progress, warnings and errors on stderr, each message one
line that is never wrapped. On a terminal, tables are drawn with rich and progress is a
spinner (the current pass, iteration and cost) under one kept line per identification pass;
piped, tables are plain aligned text and progress is one plain line per step and per pass
(what the pass was and why, its iterations and final cost); ``-v`` adds every iteration. A
stream whose reader has gone (``| head``) is silenced and the command carries on to its own
exit code.
"""

from __future__ import annotations

import errno
import functools
import math
import os
import shlex
import sys
import time
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import Optional

import typer
from typer.core import TyperArgument, TyperCommand

from smoothid import _signals
from smoothid.errors import InputError
from smoothid.methods import METHODS

class _Argument(TyperArgument):
    """A positional argument in the help as its metavar alone (``FLIGHT...``): no Python type
    beside it (``<list[str]>``), only the choices of an enumeration."""

    def display_type_rich(self, ctx):
        return super().display_type_rich(ctx) if self.type_descriptor.is_choice else None

    def _usage_display_name(self) -> str:
        # the metavar says "..." itself where the argument repeats
        name = self.display_name_raw
        if self.metavar is None and self.nargs != 1:
            name += "..."
        return name if self.required else f"[{name}]"


class _Command(TyperCommand):
    """Every command of smoothid: its positional arguments helped as :class:`_Argument`."""

    def __init__(self, *args, params=None, **kwargs):
        for p in params or ():
            if type(p) is TyperArgument:
                p.__class__ = _Argument
        super().__init__(*args, params=params, **kwargs)


app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    rich_markup_mode=None,  # plain help: flags without value placeholders, choices as {a|b}
    help="Flight-test data consistency checks by nonlinear smoothing identification.",
)



@dataclass
class Run:
    """What the running command has reached, for :func:`smoothid.cli.main`, which handles
    whatever ends it (a signal, a broken pipe, a bug).

    Attributes:
        argv: the arguments main() was called with (the report's run details); None when
            the app is invoked by a test runner.
        out: the check's ``--out`` once it has been validated (``status.json`` goes there).
        source: what the check reads, for ``status.json``.
        paths: the output set, once it has been swapped in.
        code: the exit code of the work, once it is known.
    """

    argv: list[str] | None = None
    out: str | None = None
    source: str | None = None
    paths: dict = field(default_factory=dict)
    code: int | None = None


RUN = Run()


#: --method choices, from the one registry of methods.
MethodName = Enum("MethodName", {name.replace("-", "_"): name for name in METHODS}, type=str)


class Strategy(str, Enum):
    joint = "joint"
    nested = "nested"


class Case(str, Enum):
    vsra = "vsra"
    north_crossing = "north-crossing"


def _format_names():
    from smoothid.io.formats import READERS

    return {n: n for r in READERS.values() for n in (r.name, *r.aliases)}


#: --format choices, from the one registry of readers.
FormatName = Enum("FormatName", _format_names(), type=str)


# ------------------------------------------------------------------------------------------
# Output


def _tty(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


#: File descriptors whose reader has gone (a broken pipe); nothing more is written to them.
_GONE: set[int] = set()


def _is_broken_pipe(exc: BaseException) -> bool:
    return isinstance(exc, BrokenPipeError) or (isinstance(exc, OSError) and exc.errno == errno.EPIPE)


def _silence(stream) -> None:
    """The reader of ``stream`` has gone: point its descriptor at /dev/null, so that neither
    this process's later writes nor the interpreter's last flush fail on it."""
    try:
        fd = stream.fileno()
    except (AttributeError, OSError, ValueError):
        return
    _GONE.add(fd)
    try:
        null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, fd)
        os.close(null)
    except OSError:  # pragma: no cover - /dev/null missing
        pass


def _write(stream, text: str) -> None:
    """Write and flush; a broken pipe silences the stream instead of ending the command."""
    try:
        stream.write(text)
        stream.flush()
    except OSError as exc:
        if not _is_broken_pipe(exc):
            raise
        _silence(stream)


class _PipeSafe:
    """A stream for other writers (the batch's progress lines): a broken pipe silences it."""

    def __init__(self, stream):
        self._stream = stream

    def write(self, text: str) -> None:
        _write(self._stream, text)

    def flush(self) -> None:
        _write(self._stream, "")

    def isatty(self) -> bool:
        return _tty(self._stream)


def _line(stream, text: str) -> None:
    """One message, one line: never wrapped, newlines inside a message flattened."""
    _write(stream, " ".join(str(text).split("\n")) + "\n")


def _fail(message: str, code: int = 2):
    _line(sys.stderr, f"smoothid: error: {message}")
    raise typer.Exit(code)


def _warn(message: str) -> None:
    _line(sys.stderr, f"smoothid: warning: {message}")


def _print_table(title: str, header: list[str], rows: list[list[str]], left: int = 1, bad_rows=()):
    """A table on stdout: rich on a terminal, plain aligned text when piped."""
    if not rows:
        return
    if _tty(sys.stdout):
        from rich.console import Console
        from rich.table import Table

        from smoothid.report.text import _numeric

        table = Table(title=title)
        last = len(header) - 1
        words_last = not all(_numeric(r[last]) for r in rows)
        for i, h in enumerate(header):
            table.add_column(h, justify="left" if i < left or (i == last and words_last) else "right",
                             overflow="fold")
        for i, r in enumerate(rows):
            table.add_row(*r, style="bold red" if i in bad_rows else None)
        try:
            Console().print(table)
        except OSError as exc:
            if not _is_broken_pipe(exc):
                raise
            _silence(sys.stdout)
    else:
        from smoothid.report.text import plain_table

        _line(sys.stdout, "")
        _write(sys.stdout, plain_table(header, rows, left=left, title=title) + "\n")


class _Progress:
    """Progress of a check or an identification on stderr (module docstring).

    Piped (a file or a pipe), plain lines: each step once it is done, and one line per
    identification *pass* when it ends (what it was and why, its iterations, its final cost);
    on a terminal, a Rich spinner with the current pass, iteration and cost, and the same pass
    lines kept above it. ``verbose`` adds every stage of the method (each iteration) as a line.

    Passes follow the protocol of :func:`smoothid.check.pipeline.identify_check` (and
    :func:`smoothid.identify.identify`): ``progress(label, iteration, cost)`` once before each
    continued pass, ``label`` a key of the ``PASSES`` tables, the stages of that pass then
    called ``"<stage> (<label>)"``. A pass's iterations are the highest iteration number its
    ``"iteration"`` stages reached (the method numbers its start 0), its cost the last one
    reported: the entries of the solution's cost history for that pass.
    """

    def __init__(self, quiet: bool, verbose: bool = False):
        self.quiet = quiet
        self.verbose = verbose and not quiet
        self.live = not quiet and _tty(sys.stderr)
        self.bar = None
        self.task = None
        self.pending: str | None = None  # said with the first step that follows it
        self.t0 = time.perf_counter()
        self.passes = 0  # passes begun
        self.current: _Pass | None = None

    def __enter__(self):
        if self.live:
            from rich.console import Console
            from rich.progress import Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

            self.bar = Progress(SpinnerColumn(), TextColumn("{task.description}"), TimeElapsedColumn(),
                                console=Console(stderr=True), transient=True)
            self.bar.__enter__()
            self.task = self.bar.add_task("starting", total=None)
        return self

    def __exit__(self, kind, exc, tb):
        if kind is None:
            self.end_pass()
        if self.bar is not None:
            self.bar.__exit__(kind, exc, tb)

    def _keep(self, text: str) -> None:
        """A line that stays: above the spinner on a terminal, on stderr otherwise."""
        if self.bar is not None:
            try:
                self.bar.console.print(text, markup=False, highlight=False, soft_wrap=True)
            except OSError as exc:
                if not _is_broken_pipe(exc):
                    raise
                _silence(sys.stderr)
            return
        self._said()
        _line(sys.stderr, f"smoothid: {text}")

    def _said(self) -> None:
        """The step said ``later`` is done: its line, with the time it took (piped)."""
        if self.pending:
            _line(sys.stderr, f"smoothid: {self.pending} ({time.perf_counter() - self.t0:.1f} s)")
            self.pending = None

    def _show(self, text: str) -> None:
        """The spinner's text on a terminal (nothing piped)."""
        if self.bar is not None:
            self.bar.update(self.task, description=text)

    def say(self, text: str) -> None:
        """A step of the command (it ends the pass that ran before it)."""
        if self.quiet:
            return
        self.end_pass()
        if self.bar is not None:
            self._show(text)
        else:
            self._keep(text)

    def later(self, doing: str, done: str) -> None:
        """A step shown at once on a terminal (``doing``) but, piped, printed (``done``) only
        when the next step starts, so that a bad input leaves one line on stderr: the error."""
        if self.quiet:
            return
        if self.bar is not None:
            self.say(doing)
        else:
            self.pending = done

    def end_pass(self) -> None:
        """Say the pass that is running, if any, as ended (its line)."""
        p, self.current = self.current, None
        if p is None or self.quiet:
            return
        why = _pass_reason(p.label)
        self._keep(f"pass {p.number}, {p.label}: {p.iterations} iteration{'s' if p.iterations != 1 else ''}, final "
                   f"cost {p.cost:.6g} ({p.last - p.start:.1f} s)" + (f"; {why}" if why else ""))

    def __call__(self, stage, iteration, cost):
        _signals.checkpoint()  # a signal swallowed on its way (a C callback, a destructor) ends the run here
        _signals.test_point("iteration")
        if self.quiet:
            return
        self._said()  # the identification has begun: reading and building are done
        now = time.perf_counter()
        if _pass_reason(stage) is not None:  # a continued pass begins: the last one ends
            self.end_pass()
            self.passes += 1
            # a kind nested in another pass ("marginal likelihood (noise relaxation)") by its kind,
            # as the solution's records label it
            self.current = _Pass(self.passes, stage.split(" (", 1)[0], now)
            self._show(f"pass {self.passes}, {self.current.label}")
            return
        if self.current is None:  # the first stage of the first pass
            self.passes += 1
            self.current = _Pass(self.passes, "identification", now)
        p = self.current
        base = stage.split(" (", 1)[0]
        if base == "iteration":
            p.iterations = max(p.iterations, int(iteration))
        if _finite_number(cost):
            p.cost = float(cost)
        p.last = now
        text = f"{stage} {iteration}: cost {cost:.6g}"
        if self.verbose:
            self._keep(text)
        self._show(f"pass {p.number}, {p.label}: {base} {iteration}, cost {cost:.6g}")


@dataclass
class _Pass:
    """A pass as the console follows it."""

    number: int
    label: str
    start: float
    iterations: int = 0
    cost: float = float("nan")
    last: float = 0.0

    def __post_init__(self):
        self.last = self.start


def _finite_number(x) -> bool:
    try:
        return math.isfinite(float(x))
    except (TypeError, ValueError):
        return False


def _pass_reason(label: str) -> str | None:
    """Why a pass labelled ``label`` ran (the ``PASSES`` tables of the check and of
    :func:`smoothid.identify.identify`; ``"<kind> (<pass>)"``, a kind nested in another pass,
    by its kind): ``""`` for the first identification, None for a label of neither table."""
    table = _pass_table()
    kind = label.split(" (", 1)[0]
    if kind not in table:
        return None
    return "" if kind == "identification" else table[kind]


@functools.cache
def _pass_table() -> dict[str, str]:
    from smoothid.check.pipeline import PASSES as CHECK_PASSES
    from smoothid.identify.run import PASSES as IDENTIFY_PASSES

    return {**IDENTIFY_PASSES, **CHECK_PASSES}


def _command_line(ctx: typer.Context) -> str:
    if RUN.argv is not None:
        return "smoothid " + shlex.join(RUN.argv)
    parts = [ctx.command_path]
    for k, v in ctx.params.items():
        if v is None or v is False:
            continue
        v = v.value if isinstance(v, Enum) else v
        if k == "inputs":  # smoothid batch's positional arguments
            parts.extend(shlex.quote(str(i)) for i in v)
            continue
        parts.append(str(v) if k == "flight" else (f"--{k.replace('_', '-')}" if v is True else
                                                   f"--{k.replace('_', '-')} {shlex.quote(str(v))}"))
    return " ".join(parts)


# ------------------------------------------------------------------------------------------
# Commands


def _version(value: bool):
    if value:
        import smoothid

        _line(sys.stdout, f"smoothid {smoothid.__version__}")
        raise typer.Exit(0)


@app.callback()
def _main_options(
    version: bool = typer.Option(False, "--version", help="Print the version and exit.", callback=_version,
                                 is_eager=True),
):
    """Flight-test data consistency checks by nonlinear smoothing identification."""


def _input_paths(flight, config) -> list:
    """Every file a check reads: the records given, the configuration and the records of its
    ``[[segments]]`` (relative to it). A configuration that does not load adds none: the check
    reports it."""
    paths = ([] if flight is None else [flight] if isinstance(flight, str) else list(flight)) + [config]
    if config is not None:
        from smoothid.io import load_config

        try:
            cfg = load_config(config)
        except InputError:
            return paths
        base = Path(config).parent
        paths += [e.file if Path(e.file).is_absolute() else str(base / e.file) for e in cfg.segments]
    return paths


class OutputWriteError(OSError):
    """The disk refused the output set (the folder keeps what it held): exit 2."""


def _compilation_cache(quiet: bool) -> None:
    """The persistent JAX compilation cache (:func:`smoothid.engine.cache.enable_compilation_cache`,
    the one switch shared with the Python API and the batch workers), before the numerical
    stack compiles anything; an unusable cache folder is one warning (none under -q)."""
    from smoothid.engine.cache import enable_compilation_cache

    state = enable_compilation_cache()
    if state.problem and not quiet:
        _warn(state.problem)


def _run_check(flight, config, estimate, out, fmt, t_from, t_to, method, quiet=False, max_iterations=None,
               allow_truncated=False, strategy=None, truth=None, command=None, truth_named=True, verbose=False):
    from dataclasses import replace

    from smoothid.report.outputs import check_output_dir

    out = check_output_dir(out, inputs=_input_paths(flight, config))  # before any computation
    RUN.out = str(out)
    _signals.test_point("numerics")  # the numerical stack is imported from here on
    from smoothid.check import CheckOptions, check

    _compilation_cache(quiet)
    options = CheckOptions()
    ident = options.identify
    if max_iterations is not None:
        ident = replace(ident, bfgs=replace(ident.bfgs, max_iterations=max_iterations))
    if strategy is not None:
        ident = replace(ident, strategy=strategy)
    options = replace(options, identify=ident)

    start = time.perf_counter()
    with _Progress(quiet, verbose) as progress:
        what = flight if isinstance(flight, str) else (", ".join(flight) if flight else "the [[segments]]")
        progress.later(f"reading {what}", f"read {what} and built the problem")
        _compile_marker()
        result = check(flight, config, estimate=estimate, format=fmt, t_from=t_from, t_to=t_to,
                       method=method, allow_truncated=allow_truncated, options=options, progress=progress)
        progress.end_pass()
        if truth is not None:
            try:
                result = result.with_truth(truth)
            except InputError as exc:
                if truth_named:
                    raise
                # a file nobody named never stops a check (issue 22): only --truth is binding
                _warn(f"{exc}; ignored (it lies beside the record, but give --truth to use a truth file)")
        if command:
            result = result.with_command(command)
        _signals.checkpoint()
        paths = _write_output_set(result, out, progress)
    elapsed = time.perf_counter() - start
    return result, paths, elapsed


def _write_output_set(result, out, progress) -> dict:
    """``result``'s output set written into ``out`` (a check's or an identification's): an
    operating-system failure to write is an output error (exit 2), never a traceback."""
    progress.say(f"writing parameters.json, smoothed.csv and report.html into {out}")
    try:
        paths = result.write_outputs(out)
    except OSError as exc:
        if isinstance(exc, InputError):
            raise
        raise OutputWriteError(exc.errno, exc.strerror or str(exc), exc.filename) from exc
    RUN.paths = dict(paths)
    return paths


def _compile_marker() -> None:
    """``SMOOTHID_TEST_POINT=compile``: say when JAX first asks for a compilation (the
    persistent cache's request event), so that a test can signal during compilation."""
    if not os.environ.get("SMOOTHID_TEST_POINT", "").startswith("compile"):
        return
    import jax.monitoring

    said = []

    def on_event(event, **_):
        if event == "/jax/compilation_cache/compile_requests_use_cache" and not said:
            said.append(event)
            _signals.test_point("compile")

    jax.monitoring.register_event_listener(on_event)


def _print_results(result):
    from smoothid.report.text import parameter_table_rows, verdict_table_rows

    for group, title in (("sensor", "Identified measurement errors (Eq. 12: measured = scale * true + bias)"),
                         ("datum", "Datum offsets (reference heights, not sensor errors)"),
                         ("other", "Other estimated parameters")):
        header, rows = parameter_table_rows(result, group)
        _print_table(title, header, rows)
    header, rows = verdict_table_rows(result)
    bad = {i for i, r in enumerate(rows) if not r[-1].startswith("consistent")}
    _print_table("Consistency verdict (residual against the channel's noise floor)", header, rows, left=2,
                 bad_rows=bad)


#: The exit code of a converged check whose verdict is "not consistent", with --fail-on-inconsistent.
EXIT_INCONSISTENT = 4


def _finish(result, paths, elapsed, quiet: bool, fail_on_inconsistent: bool = False):
    from smoothid.report.html import report_warnings, verdict_state

    code = 0 if result.converged else 3
    if code == 0 and fail_on_inconsistent and result.consistent is False:
        code = EXIT_INCONSISTENT
    RUN.code = code  # the work's exit code, whatever happens to the printing
    if not quiet:
        _print_results(result)
        for w in report_warnings(result):
            _warn(w)
        verdict = {True: "consistent", False: "NOT consistent", None: "no verdict"}[result.consistent]
        _line(sys.stdout, f"{verdict}; report: {paths.get('report', paths.get('parameters'))} ({elapsed:.1f} s)")
    if code == EXIT_INCONSISTENT:
        bad = [str(c) for c, ok in zip(result.consistency["channel"], result.consistency["consistent"])
               if verdict_state(ok) is False]
        _line(sys.stderr, f"smoothid: not consistent: {', '.join(dict.fromkeys(bad))} (exit {code}, "
                          "--fail-on-inconsistent; the outputs are written)")
        raise typer.Exit(code)
    if code:
        _line(sys.stderr, f"smoothid: the identification did not converge: {result.engine.message} (the outputs are "
                          "written; raise --max-iterations or check the warnings)")
        raise typer.Exit(code)


def _truth_beside(flight: str) -> str | None:
    """``truth.json`` written by ``smoothid simulate`` beside ``flight``, if any."""
    p = Path(flight)
    t = p.parent / "truth.json"
    return str(t) if p.suffix.lower() == ".csv" and t.is_file() else None


@app.command(cls=_Command, name="check")
def check_command(
    ctx: typer.Context,
    flights: Optional[list[str]] = typer.Argument(
        None, metavar="FLIGHT...", show_default=False,
        help="Flight record(s): CSV, Parquet, MAT, ULog (.ulg), DataFlash (.bin, .px4log). Several: manoeuvres "
             "flown with the same sensors, identified together (or list them as [[segments]] in the TOML)."),
    config: Optional[str] = typer.Option(None, "--config", "-c", metavar="TOML", help="TOML configuration."),
    estimate: Optional[str] = typer.Option(None, "--estimate", "-e", metavar="NAMES",
                                           help="Parameters to estimate, e.g. p.bias,phi.scale "
                                                "(see smoothid inspect FLIGHT)."),
    out: str = typer.Option("smoothid-out", "--out", "-o", metavar="DIR",
                            help="Output folder (smoothid's own: replaced as a whole)."),
    fmt: Optional[FormatName] = typer.Option(None, "--format", help="Input format (default: from the file name)."),
    t_from: Optional[float] = typer.Option(None, "--from", metavar="SECONDS", help="Start of the segment, s."),
    t_to: Optional[float] = typer.Option(None, "--to", metavar="SECONDS", help="End of the segment, s."),
    method: MethodName = typer.Option(
        "smoothing", "--method",
        help="; ".join(f"{m.name}: {m.summary}" for m in METHODS.values()) + ".",
    ),
    strategy: Optional[Strategy] = typer.Option(
        None, "--strategy", help="Of the smoothing method: joint (default, one sweep per update) or nested "
                                 "(Sec. II as printed, BFGS)."
    ),
    max_iterations: Optional[int] = typer.Option(None, "--max-iterations", min=0, metavar="N",
                                                 help="Parameter updates at most."),
    allow_truncated: bool = typer.Option(False, "--allow-truncated", help="Read a damaged log up to the damage."),
    truth: Optional[str] = typer.Option(None, "--truth", metavar="JSON",
                                        help="truth.json of a simulated flight: true values beside the estimates "
                                             "(default: truth.json beside a CSV FLIGHT, if present)."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress, tables or warnings; errors only."),
    verbose: bool = typer.Option(False, "--verbose", "-v", help="Every iteration of every pass (default: one line "
                                                                "per pass)."),
    fail_on_inconsistent: bool = typer.Option(False, "--fail-on-inconsistent",
                                              help=f"Exit {EXIT_INCONSISTENT} when the identification converged "
                                                   "but the verdict is not consistent (for scripts)."),
):
    """Identify sensor errors, reconstruct the flight path, write parameters.json, smoothed.csv, report.html."""
    flights = list(flights or [])
    if not flights and config is None:
        _fail("no FLIGHT given (give one or more records, or a --config whose [[segments]] lists them)")
    truth_named = truth is not None
    truth = truth or (_truth_beside(flights[0]) if flights else None)
    flight = flights[0] if len(flights) == 1 else (flights or None)
    RUN.source = ", ".join(flights) if flights else f"the [[segments]] of {config}"
    with _check_errors(out):
        result, paths, elapsed = _run_check(flight, config, estimate, out, fmt.value if fmt else None, t_from, t_to,
                                            method.value, quiet, max_iterations, allow_truncated,
                                            strategy.value if strategy else None, truth, _command_line(ctx),
                                            truth_named, verbose)
    _finish(result, paths, elapsed, quiet, fail_on_inconsistent)


def _best_effort(write, *args) -> None:
    """Write a status on the error path: if even that fails, the error itself is still the one
    line the user gets (a test injects this failure)."""
    try:
        write(*args)
    except Exception:  # noqa: BLE001
        pass


class _check_errors:
    """The expected ways a check ends early, each one line and an exit code; a failed run's
    ``status.json`` says what failed (a signal or a bug is :func:`smoothid.cli.main`'s)."""

    def __init__(self, out):
        self.out = out

    def __enter__(self):
        return self

    def __exit__(self, kind, exc, tb):
        from smoothid.report.outputs import OutputDirError, write_status

        if exc is None or not isinstance(exc, Exception):
            return False
        if isinstance(exc, OutputDirError):  # nothing may be written there
            _fail(str(exc))
        if isinstance(exc, InputError):
            _best_effort(write_status, self.out, "failed", str(exc), 2, RUN.source)
            _fail(str(exc))
        if isinstance(exc, OutputWriteError):  # the disk refused the outputs; the folder keeps its earlier set
            _best_effort(write_status, self.out, "failed", f"writing the outputs failed: {exc.__cause__ or exc}", 2,
                         RUN.source)
            _fail(f"--out {self.out}: cannot write the outputs ({exc.strerror or exc}); the folder keeps what it held")
        return False


class IdentifyMethod(str, Enum):
    smoothing = "smoothing"
    filter_error = "filter-error"
    output_error = "output-error"


class Likelihood(str, Enum):
    marginal = "marginal"
    joint = "joint"


def _run_identify(model, files, config, out, method, estimate, max_iterations, likelihood, quiet, command,
                  verbose=False):
    from smoothid.report.outputs import check_output_dir

    out = check_output_dir(out, inputs=[model, config, *files])  # before any computation
    RUN.out = str(out)
    _signals.test_point("numerics")
    from smoothid.identify.files import identify_files

    _compilation_cache(quiet)
    start = time.perf_counter()
    with _Progress(quiet, verbose) as progress:
        progress.later(f"reading {model} and the data", f"read {model} and the data")
        result = identify_files(model, files, config, method=method, estimate=estimate,
                                max_iterations=max_iterations, likelihood=likelihood,
                                progress=progress).with_command(command)
        progress.end_pass()
        _signals.checkpoint()
        paths = _write_output_set(result, out, progress)
    return result, paths, time.perf_counter() - start


@app.command(cls=_Command, name="identify")
def identify_command(
    ctx: typer.Context,
    model: str = typer.Argument(..., metavar="MODEL",
                                help="MODEL.py defining `model = smoothid.Model(...)` (or a function model() returning "
                                     "one), or MODEL.toml, a linear state-space model (docs/identify.md)."),
    data: Optional[list[str]] = typer.Argument(None, metavar="DATA...",
                                               help="CSV (or Parquet) files: time, the model's inputs and outputs by "
                                                    "name; several are segments sharing their parameters."),
    config: Optional[str] = typer.Option(None, "--config", "-c", metavar="TOML", help="TOML configuration."),
    estimate: Optional[str] = typer.Option(None, "--estimate", "-e", metavar="NAMES",
                                           help="Parameters to estimate, e.g. Za,Ma,az.bias (default: every free one)."),
    method: Optional[IdentifyMethod] = typer.Option(None, "--method", help="smoothing (default), filter-error or "
                                                                          "output-error."),
    likelihood: Optional[Likelihood] = typer.Option(None, "--likelihood",
                                                    help="Of the smoothing: marginal (default, the process noise "
                                                         "integrated out: filter error's likelihood) or joint (the "
                                                         "paper's J, Eq. 3)."),
    out: str = typer.Option("smoothid-identify", "--out", "-o", metavar="DIR",
                            help="Output folder (smoothid's own: replaced as a whole)."),
    max_iterations: Optional[int] = typer.Option(None, "--max-iterations", min=0, metavar="N",
                                                 help="Parameter updates per pass at most."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress or tables; errors only."),
    verbose: bool = typer.Option(False, "--verbose", "-v", help="Every iteration of every pass (default: one line "
                                                                "per pass)."),
):
    """Identify the parameters of a user model; write parameters.json, smoothed.csv, report.html."""
    files = list(data or [])
    RUN.source = ", ".join(files) if files else f"the [[segments]] of {config}"
    with _check_errors(out):
        result, paths, elapsed = _run_identify(model, files, config, out, method.value if method else None, estimate,
                                               max_iterations, likelihood.value if likelihood else None, quiet,
                                               _command_line(ctx), verbose)
    code = RUN.code = 0 if result.converged else 3
    if not quiet:
        from smoothid.report.html import format_estimate

        rows = [[name, *format_estimate(r["value"], r["stderr"]), r["unit"],
                 "on its bound" if r["at_bound"] else ("" if r["identifiable"] else "not identifiable")]
                for name, r in result.parameters.iterrows() if r["estimated"]]
        _print_table(f"{result.model.name}: estimated parameters ({result.method})",
                     ["parameter", "value", "std. error", "unit", "note"], rows)
        for w in result.warnings:
            _warn(w)
        _line(sys.stdout, f"{result.status.replace('_', ' ')}; report: {paths.get('report')} ({elapsed:.1f} s)")
    if code:
        _line(sys.stderr, f"smoothid: the identification did not converge: {result.message} (the outputs are written)")
        raise typer.Exit(code)


@app.command(cls=_Command, name="inspect")
def inspect_command(
    flight: str = typer.Argument(..., metavar="FLIGHT", help="Flight record (any format smoothid check reads)."),
    config: Optional[str] = typer.Option(None, "--config", "-c", metavar="TOML", help="TOML configuration."),
    estimate: Optional[str] = typer.Option(None, "--estimate", "-e", metavar="NAMES",
                                           help="Parameters a check would estimate, e.g. p.bias,phi.scale."),
    fmt: Optional[FormatName] = typer.Option(None, "--format", help="Input format (default: from the file name)."),
    t_from: Optional[float] = typer.Option(None, "--from", metavar="SECONDS", help="Start of the segment, s."),
    t_to: Optional[float] = typer.Option(None, "--to", metavar="SECONDS", help="End of the segment, s."),
    allow_truncated: bool = typer.Option(False, "--allow-truncated", help="Read a damaged log up to the damage."),
    as_json: bool = typer.Option(False, "--json", help="Print JSON (SI units) instead of tables."),
):
    """List what a flight record offers: channels, rates, units, time span, gaps, presets, and the parameters one may estimate."""
    import json

    from smoothid.check.inspection import inspect

    try:
        info = inspect(flight, config, format=fmt.value if fmt else None, t_from=t_from, t_to=t_to,
                       allow_truncated=allow_truncated, estimate=estimate)
    except InputError as exc:
        _fail(str(exc))
    RUN.code = 0
    if as_json:
        _write(sys.stdout, json.dumps(info.to_json(), indent=2) + "\n")
        return
    t0, t1 = info.time_span
    _line(sys.stdout, f"{info.source} ({info.format}): {info.samples} samples, {t0:.3f} s to {t1:.3f} s "
                      f"({t1 - t0:.3f} s), {info.rate_hz:.4g} Hz; configuration {info.config_source}")
    header, rows = info.flight_rows()
    if rows:
        _print_table("Flights (log s; since take-off in brackets)", header, rows, left=2)
    header, rows = info.channel_rows()
    _print_table("Channels", header, rows, left=4)
    header, rows = info.parameter_rows()
    _print_table("Parameters one may estimate (--estimate, [estimate])", header, rows, left=4)
    if info.problem_error:
        _warn(f"a check would fail: {info.problem_error}")
    for n in info.notes:
        if n in info.caveats:
            _warn(n)
        else:
            _line(sys.stdout, f"note: {n}")


@app.command(cls=_Command, name="batch")
def batch_command(
    ctx: typer.Context,
    inputs: list[str] = typer.Argument(..., metavar="INPUTS...",
                                       help="Flight records, or folders searched recursively for every supported format."),
    config: Optional[str] = typer.Option(None, "--config", "-c", metavar="TOML",
                                         help="TOML configuration, the same for every flight."),
    out: Path = typer.Option(Path("smoothid-fleet"), "--out", "-o", metavar="DIR",
                             help="Output folder: <name>/ per flight, fleet.parquet, fleet.csv, fleet.html."),
    scheduler: Optional[str] = typer.Option(None, "--scheduler", metavar="ADDRESS",
                                            help="Dask scheduler address (tcp://host:port); default: a local cluster."),
    workers: Optional[int] = typer.Option(None, "--workers", "-w", min=1, metavar="N",
                                          help="Local worker processes (default: one per core); with --scheduler, "
                                               "wait for that many."),
    force: bool = typer.Option(False, "--force",
                               help="Run every flight, even those whose outputs are newer than input and configuration."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress or summary; errors only."),
):
    """Check a fleet of flights on Dask; per-flight outputs plus fleet.parquet, fleet.csv, fleet.html."""
    from smoothid.batch import BatchInterrupted, batch
    from smoothid.batch.progress import PlainProgress, RichProgress

    if _tty(sys.stderr):
        from rich.console import Console

        bar = RichProgress(Console(stderr=True), disable=quiet)
    else:
        bar = PlainProgress(_PipeSafe(sys.stderr), disable=quiet)
    try:
        with bar:
            res = batch(inputs, config, out, scheduler=scheduler, workers=workers, force=force, progress=bar.update,
                        command=_command_line(ctx))
    except InputError as exc:
        _fail(str(exc))
    except BatchInterrupted as exc:
        _signals.handled()
        _line(sys.stderr, f"smoothid: interrupted ({exc.signal_name}); {len(exc.result.ran)} flights finished this "
                          f"run are kept, fleet files in {out}; rerun to do the rest")
        raise typer.Exit(exc.exit_code)
    failed, not_converged = res.failed, res.not_converged
    if not quiet:
        flights = res.fleet.drop_duplicates("flight")
        for row in flights[flights["status"] == "error"].itertuples():
            _line(sys.stderr, f"smoothid: failed: {row.flight}: {row.error}")
        for name in not_converged:
            _line(sys.stderr, f"smoothid: not converged: {name}")
        departing = res.fleet.loc[res.fleet["departs"], "flight"].nunique()
        _line(sys.stdout, f"{len(res.flights)} flights ({len(res.ran)} checked, {len(res.kept)} kept): "
                          f"{len(res.flights) - len(failed) - len(not_converged)} ok, {len(not_converged)} not "
                          f"converged, {len(failed)} failed, {departing} departing from the fleet; "
                          f"{res.paths['html']} ({res.wall_s:.1f} s)")
    if failed or not_converged:
        raise typer.Exit(3)


@app.command(cls=_Command, name="simulate")
def simulate_command(
    case: Case = typer.Argument(Case.vsra, metavar="CASE", help="vsra (the paper's Sec. IV manoeuvre) or north-crossing."),
    out: Path = typer.Option(Path("smoothid-sim"), "--out", "-o", metavar="DIR", help="Output folder."),
    seed: int = typer.Option(0, "--seed", metavar="N", help="Noise seed."),
    heading: Optional[float] = typer.Option(
        None, "--heading", metavar="DEG",
        help="vsra: initial heading (default 300, the paper's); another heading with the same errors makes a "
             "second manoeuvre of the same flight."),
):
    """Write flight.csv, config.toml and truth.json of a simulated flight test."""
    from smoothid.aircraft.simulate import north_crossing_case, vsra_case

    if heading is not None and case is not Case.vsra:
        _fail("--heading: only the vsra case takes an initial heading")
    if case is Case.vsra:
        sim = vsra_case(seed=seed) if heading is None else vsra_case(seed=seed, heading_deg=float(heading))
    else:
        sim = north_crossing_case(seed=seed)
    paths = sim.write(out)
    for p in paths.values():
        _line(sys.stdout, str(p))


@app.command(cls=_Command, name="demo")
def demo_command(
    ctx: typer.Context,
    out: Path = typer.Option(Path("smoothid-out"), "--out", "-o", metavar="DIR", help="Output folder."),
    seed: int = typer.Option(0, "--seed", metavar="N", help="Noise seed of the simulated flight."),
    case: Optional[Path] = typer.Option(None, "--case", metavar="DIR",
                                        help="Folder of the simulated flight (default: OUT-case)."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress, tables or warnings; errors only."),
    verbose: bool = typer.Option(False, "--verbose", "-v", help="Every iteration of every pass (default: one line "
                                                                "per pass)."),
):
    """Simulate the paper's VSRA flight, check it, write the report with the true values beside the estimates."""
    from smoothid.aircraft.simulate import vsra_case

    sim = vsra_case(seed=seed)
    case_dir = case if case is not None else Path(f"{out}-case")  # beside: --out holds only the outputs
    files = sim.write(case_dir)
    if not quiet:
        _line(sys.stderr, f"smoothid: simulated the VSRA manoeuvre of Sec. IV into {case_dir}")
    RUN.source = str(files["flight.csv"])
    with _check_errors(out):
        result, paths, elapsed = _run_check(str(files["flight.csv"]), str(files["config.toml"]), None, out,
                                            None, None, None, "smoothing", quiet, truth=str(files["truth.json"]),
                                            command=_command_line(ctx), verbose=verbose)
    _finish(result, paths, elapsed, quiet)


