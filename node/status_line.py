"""A transient one-line status on stderr (rich spinner, text, elapsed time) for long replays, or nothing."""

from __future__ import annotations

from rich.console import Console
from rich.progress import Progress, SpinnerColumn, TextColumn, TimeElapsedColumn


class StatusLine:
    """``with StatusLine(shown) as status: status.show("…")``; does nothing when not ``shown``."""

    def __init__(self, shown: bool) -> None:
        self.shown = shown
        self._bar = (
            Progress(SpinnerColumn(), TextColumn("{task.description}"), TimeElapsedColumn(), console=Console(stderr=True), transient=True)
            if shown
            else None
        )
        self._task = None

    def __enter__(self) -> StatusLine:
        if self._bar is not None:
            self._bar.__enter__()
            self._task = self._bar.add_task("reading", total=None)
        return self

    def __exit__(self, *exc) -> None:
        if self._bar is not None:
            self._bar.__exit__(*exc)

    def show(self, text: str) -> None:
        if self._bar is not None:
            self._bar.update(self._task, description=text)
