"""Errors the CLI turns into a one-line message and a non-zero exit, never a traceback."""

from __future__ import annotations

EXIT_INTERRUPTED = 130
"""128 + SIGINT, what a shell reports for a command stopped with Ctrl-C."""
EXIT_BROKEN_PIPE = 141
"""128 + SIGPIPE, what a shell reports for ``yes | head``: the reader stopped reading."""


class CliError(Exception):
    """Bad input on the command line: the message says what is wrong and what to do."""

    def __init__(self, message: str, exit_code: int = 2) -> None:
        super().__init__(message)
        self.exit_code = exit_code
