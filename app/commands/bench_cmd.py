"""``tof-tracker bench``: named performance figures as one JSON object."""

from __future__ import annotations

import argparse
import json
import platform
import sys
from typing import Any

from app import __version__
from app.benchmarks.framework import BenchOptions, registry, run
from app.console.progress import progress
from app.errors import CliError


def register(sub: Any) -> None:
    parser = sub.add_parser(
        "bench", help="measure performance figures (decode, estimators, end-to-end latency)",
        description="Run benchmarks; each figure is measured after warm-up with repeats "
        "(median and p95).")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--only", action="append", metavar="NAME",
                        help="run only this benchmark (repeatable); see --list")
    parser.add_argument("--list", action="store_true", help="list the benchmarks and exit")
    parser.add_argument("--quick", action="store_true", help="fewer repeats (smoke run)")
    parser.add_argument("--seconds", type=float, metavar="S",
                        help="duration of soak-style benchmarks (end-to-end load)")
    parser.set_defaults(func=_bench)


def _bench(args: argparse.Namespace) -> int:
    if args.list:
        for name, bench in registry().items():
            print(f"{name:20s} {bench.doc}")
        return 0
    if args.seconds is not None and args.seconds <= 0:
        raise CliError(f"--seconds {args.seconds}: must be positive")
    try:
        with progress("benchmarks", len(args.only or registry()), redraw=False) as bar:
            def starting(index: int, count: int, name: str) -> None:
                bar.update(index, description=f"bench {name}")

            figures = run(args.only, BenchOptions(quick=args.quick, seconds=args.seconds),
                          on_start=starting)
    except KeyError as exc:
        raise CliError(str(exc.args[0])) from None
    result = {"version": __version__, "python": platform.python_version(),
              "machine": platform.machine(), "figures": figures}
    if args.json:
        json.dump(result, sys.stdout)
        print()
    else:
        for name, values in figures.items():
            print(f"{name}:")
            for key, value in values.items():
                print(f"  {key}: {value}")
    return 0
