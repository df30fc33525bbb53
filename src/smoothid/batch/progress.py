"""Progress of a batch: a Rich bar of flights done, failed and running, and the time left, on a
terminal; one plain line per finished flight when piped."""

from __future__ import annotations

from rich.progress import (BarColumn, MofNCompleteColumn, Progress, SpinnerColumn, TextColumn, TimeElapsedColumn,
                           TimeRemainingColumn)

__all__ = ["PlainProgress", "RichProgress"]


class RichProgress:
    """``with RichProgress(console) as bar: batch(..., progress=bar.update)``.

    The bar counts the flights to run this time; flights kept from an earlier run are said
    beside it. The estimate of the time left is Rich's, from the rate of finished flights.
    """

    def __init__(self, console=None, disable: bool = False):
        self._progress = Progress(
            SpinnerColumn(),
            TextColumn("{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("[green]{task.fields[ok]} ok[/] [red]{task.fields[failed]} failed[/] "
                       "{task.fields[running]} running{task.fields[kept]}"),
            TimeElapsedColumn(),
            TextColumn("left"),
            TimeRemainingColumn(),
            console=console,
            disable=disable,
            transient=False,
        )
        self._task = None

    def __enter__(self):
        self._progress.__enter__()
        self._task = self._progress.add_task("flights", total=None, ok=0, failed=0, running=0, kept="")
        return self

    def __exit__(self, *exc):
        return self._progress.__exit__(*exc)

    def update(self, p) -> None:
        """Take a :class:`~smoothid.batch.run.BatchProgress`."""
        kept = f", {p.kept} kept" if p.kept else ""
        workers = f" on {p.workers} workers" if p.workers else ""
        self._progress.update(self._task, total=p.total, completed=p.done + p.failed, ok=p.done, failed=p.failed,
                              running=p.running, kept=kept, description=f"flights{workers}")


class PlainProgress:
    """Piped progress: one line on ``stream`` each time a flight finishes (never wrapped)."""

    def __init__(self, stream, disable: bool = False):
        self._stream = stream
        self._disable = disable
        self._finished = 0

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def update(self, p) -> None:
        """Take a :class:`~smoothid.batch.run.BatchProgress`."""
        finished = p.done + p.failed
        if self._disable or finished == self._finished:
            return
        self._finished = finished
        kept = f", {p.kept} kept" if p.kept else ""
        self._stream.write(f"smoothid: {finished}/{p.total} flights ({p.done} done, {p.failed} failed, "
                           f"{p.running} running{kept}); last: {p.last}\n")
        self._stream.flush()
