"""A progress bar for long seeks: rich, on stderr, only on a terminal and only after 2 s."""

from __future__ import annotations

__all__ = ["Progress"]

import sys
import time
from typing import Any


class Progress:
    """Shows a rich status line on stderr once a solve has run longer than ``delay`` s.

    Parameters
    ----------
    enabled : bool or None
        ``None``: on when stderr is a terminal; ``False``: never (``--json``,
        tests, library calls that ask for silence).
    delay : float
        Seconds before anything is shown.
    label : str
        Text in front of the step description.

    Examples
    --------
    >>> p = Progress(False)
    >>> p.tick("k*=10: feasible")
    >>> p.close()
    """

    def __init__(self, enabled: bool | None = None, *, delay: float = 2.0, label: str = "seek"):
        if enabled is None:
            isatty = getattr(sys.stderr, "isatty", None)
            enabled = bool(isatty and isatty())
        self.enabled = enabled
        self.delay = delay
        self.label = label
        self.t0 = time.perf_counter()
        self.steps = 0
        self._bar: Any = None
        self._task: Any = None

    def tick(self, text: str) -> None:
        """Count one solver step; after ``delay`` s show ``text`` with the count and time."""
        self.steps += 1
        if not self.enabled:
            return
        if self._bar is None:
            if time.perf_counter() - self.t0 < self.delay:
                return
            from rich.console import Console
            from rich.progress import Progress as RichProgress
            from rich.progress import SpinnerColumn, TextColumn, TimeElapsedColumn

            self._bar = RichProgress(
                SpinnerColumn(),
                TextColumn("[bold]{task.fields[label]}[/bold] {task.description}"),
                TextColumn("{task.completed} solves"),
                TimeElapsedColumn(),
                console=Console(stderr=True),
                transient=True,
            )
            self._bar.start()
            self._task = self._bar.add_task(text, total=None, label=self.label)
        self._bar.update(self._task, description=text, completed=self.steps)

    def close(self) -> None:
        """Remove the bar (if it was shown)."""
        if self._bar is not None:
            self._bar.stop()
            self._bar = None
