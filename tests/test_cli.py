"""The command line: help, version, and one-line errors with non-zero exit."""

from __future__ import annotations

import subprocess
import sys

from app import __version__
from app.cli import build_parser, main


def run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "app", *args], capture_output=True, text=True,
                          timeout=60)


def test_version_prints_the_package_version():
    out = run_cli("--version")
    assert out.returncode == 0 and out.stdout.strip() == f"tof-tracker {__version__}"


def test_every_subcommand_has_help():
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    names = sorted(sub.choices)  # type: ignore[union-attr]
    assert "config" in names and "bench" in names
    for name in names:
        out = run_cli(name, "--help")
        assert out.returncode == 0, (name, out.stderr)
        assert "usage: tof-tracker" in out.stdout


def test_unknown_command_is_one_line_and_exit_2():
    out = run_cli("frobnicate")
    assert out.returncode == 2
    assert "invalid choice: 'frobnicate'" in out.stderr and "Traceback" not in out.stderr


def test_no_command_prints_help_and_fails(capsys):
    assert main([]) == 2
    assert "COMMAND" in capsys.readouterr().out


def test_bench_json_is_one_object_with_median_and_p95():
    import json

    out = run_cli("bench", "--json", "--quick", "--only", "geometry")
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    fig = data["figures"]["geometry"]["zone_points_8x8"]
    assert fig["median_us"] > 0 and fig["p95_us"] >= fig["median_us"]


def test_bench_unknown_name_is_refused():
    out = run_cli("bench", "--only", "nope")
    assert out.returncode == 2 and "unknown benchmark 'nope'" in out.stderr


def test_verbose_flag_works_after_the_sub_command_too():
    out = run_cli("config", "show", "-v")
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("# config file:")
