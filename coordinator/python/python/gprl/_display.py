"""What :func:`gprl.train` shows while it runs: the command's messages as they come, and its status (the latest
generation's line) as one line redrawn in place — ``\\r`` on a terminal, an updating output in Jupyter — instead of
a line per generation. Where neither can redraw (a log file, a pipe), the status is left out; the messages and
the summary still print."""

from __future__ import annotations

import sys
from typing import Any

#: Stream codes of ``_core.Training.poll``.
OUT, ERR, STATUS = 0, 1, 2


def _in_notebook() -> bool:
    try:
        from IPython import get_ipython
    except ImportError:
        return False
    shell = get_ipython()
    return shell is not None and shell.__class__.__name__ == "ZMQInteractiveShell"


class Display:
    """Shows a training's console lines; :meth:`close` leaves the last status in place."""

    def __init__(self, enabled: bool = True) -> None:
        self._enabled = enabled
        self._notebook = enabled and _in_notebook()
        self._tty = enabled and not self._notebook and sys.stdout.isatty()
        self._status = ""
        self._handle: Any = None

    def _clear(self) -> None:
        if self._tty and self._status:
            sys.stdout.write("\r\x1b[K")

    def _redraw(self) -> None:
        if self._tty and self._status:
            sys.stdout.write(self._status)
            sys.stdout.flush()

    def show(self, lines: list[tuple[int, str]]) -> None:
        """Prints messages (stdout and stderr lines as they were meant) and redraws the status."""
        for stream, text in lines:
            if stream == STATUS:
                self._set_status(text)
                continue
            self._clear()
            (sys.stderr if stream == ERR else sys.stdout).write(text)
            (sys.stderr if stream == ERR else sys.stdout).flush()
            self._redraw()

    def note(self, text: str) -> None:
        """A line of the package's own (an interrupt)."""
        self.show([(ERR, text + "\n")])

    def _set_status(self, text: str) -> None:
        if not self._enabled:
            return
        if self._notebook:
            from IPython.display import display

            if self._handle is None:
                self._handle = display({"text/plain": text}, raw=True, display_id=True)
            else:
                self._handle.update({"text/plain": text}, raw=True)
        elif self._tty:
            self._clear()
            self._status = text[: 200]
            self._redraw()

    def close(self) -> None:
        """Ends the status line (a terminal's cursor moves past it)."""
        if self._tty and self._status:
            sys.stdout.write("\n")
            sys.stdout.flush()
            self._status = ""
