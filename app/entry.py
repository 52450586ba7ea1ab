"""The console script's first frame: catches a Ctrl-C that lands while the CLI still imports.

Importing :mod:`app.cli` pulls in numpy, pydantic and the command modules, which takes a
noticeable fraction of a second on a Pi. A Ctrl-C in that window would otherwise escape
as a traceback (or a bare SIGINT status) before :func:`app.cli.main` can handle it, so
this module imports nothing heavy and wraps the import itself.
"""

from __future__ import annotations

import sys

EXIT_INTERRUPTED = 130  # as app.errors; not imported from there, which would defeat the point


def main() -> int:
    """Import the CLI and run it; an interrupt at any point is one line and status 130."""
    try:
        from app.cli import main as cli_main
    except KeyboardInterrupt:
        sys.stderr.write("tof-tracker: interrupted\n")
        return EXIT_INTERRUPTED
    return cli_main()
