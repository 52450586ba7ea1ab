"""``tof-tracker``: the command line. Each sub-command lives in ``app/commands/<name>.py``.

A command module exposes ``register(subparsers)``, which adds its parser and sets
``func(args) -> int``. Bad input raises :class:`app.errors.CliError` or
:class:`app.config.ConfigError`; :func:`main` prints one line and exits non-zero. Ctrl-C
and a reader that closes the pipe early (``| head``) end the command quietly, with the
exit statuses a shell expects (130 and 141), never with a traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import logging
import os
import pkgutil
import sys
from collections.abc import Iterator, Sequence

from app import __version__, commands
from app.config import ConfigError
from app.errors import EXIT_BROKEN_PIPE, EXIT_INTERRUPTED, CliError
from app.logging_setup import configure_logging, raised_level

log = logging.getLogger("tof_tracker")

class _Parser(argparse.ArgumentParser):
    """argparse with the one-line ``tof-tracker: error: ...`` form and exit status 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.print_usage(sys.stderr)
        self.exit(2, f"{self.prog}: error: {message}\n")


VERBOSE_HELP = "more log output (-v info, -vv debug)"


def _add_verbose(parser: argparse.ArgumentParser, default: object) -> None:
    parser.add_argument("-v", "--verbose", action="count", default=default, help=VERBOSE_HELP)


def _subparsers(parser: argparse.ArgumentParser) -> Iterator[argparse.ArgumentParser]:
    """Every parser below ``parser`` (sub-commands and their actions)."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for child in dict.fromkeys(action.choices.values()):
                yield child
                yield from _subparsers(child)


def build_parser() -> argparse.ArgumentParser:
    """The full parser with every command module registered."""
    parser = _Parser(
        prog="tof-tracker",
        description="Track a target with two VL53L7CX time-of-flight sensors; serve a live "
        "dashboard, record, replay, evaluate and calibrate.",
    )
    parser.add_argument("--version", action="version", version=f"tof-tracker {__version__}")
    _add_verbose(parser, 0)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        module = importlib.import_module(f"{commands.__name__}.{info.name}")
        module.register(sub)
    for child in _subparsers(parser):  # `tof-tracker serve --sim -v` works as well
        if not any("-v" in a.option_strings for a in child._actions):
            _add_verbose(child, argparse.SUPPRESS)
    return parser


def _run(argv: Sequence[str] | None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    configure_logging(raised_level("warning", int(args.verbose or 0)))
    try:
        return int(args.func(args) or 0)
    except ConfigError as exc:
        for problem in exc.problems:
            _say(f"tof-tracker: config error: {problem}")
        return 2
    except CliError as exc:
        _say(f"tof-tracker: error: {exc}")
        return exc.exit_code


def _say(line: str) -> None:
    """One line on stderr; a closed stderr is not worth a traceback either."""
    with contextlib.suppress(OSError, ValueError):
        print(line, file=sys.stderr, flush=True)


def _silence_stdout() -> None:
    """Point stdout at /dev/null so the interpreter's last flush cannot fail again."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError):
        pass


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the console script."""
    try:
        try:
            return _run(argv)
        finally:  # a broken pipe shows here, not in the interpreter's last flush
            sys.stdout.flush()
    except KeyboardInterrupt:
        _say("tof-tracker: interrupted")
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        _silence_stdout()
        return EXIT_BROKEN_PIPE


if __name__ == "__main__":
    sys.exit(main())
