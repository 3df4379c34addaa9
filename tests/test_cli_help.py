"""The command lines: ``--version`` on both commands (the installed distribution's
version, the same as the packages' ``__version__``), every subcommand's ``--help`` works and
shows each option's default (or says it is a flag or required), and ``fly`` offers none of the
options that only apply to a vehicle the ground station starts itself."""

from __future__ import annotations

import argparse
import importlib.metadata
import subprocess
import sys

import pytest

import gcs_planner
import sitl_aircraft
from gcs_planner.cli import _parser as gcs_parser
from gcs_planner.cli import main as gcs_main
from sitl_aircraft.cli import _parser as vehicle_parser

VERSION = importlib.metadata.version("hale-gcs")


def _subparsers(ap: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    (sub,) = [a for a in ap._actions if isinstance(a, argparse._SubParsersAction)]
    return dict(sub.choices)


SUBCOMMANDS = sorted(_subparsers(gcs_parser()))


def _undocumented_defaults(ap: argparse.ArgumentParser) -> list[str]:
    """The options whose help, as printed, neither shows a default nor says required; flags
    (no value) and ``--help``/``--version`` are exempt."""
    fmt = ap._get_formatter()
    bad = []
    for a in ap._actions:
        if not a.option_strings or a.nargs == 0 or isinstance(a, (argparse._HelpAction, argparse._VersionAction)):
            continue
        text = fmt._expand_help(a)
        if "default" not in text.lower() and "(required)" not in text:
            bad.append(f"{a.option_strings[0]}: {text!r}")
    return bad


def test_both_commands_print_the_installed_version():
    assert gcs_planner.__version__ == sitl_aircraft.__version__ == VERSION
    for module, prog in (("gcs_planner.cli", "gcs-planner"), ("sitl_aircraft.cli", "sitl-aircraft")):
        r = subprocess.run(
            [sys.executable, "-m", module, "--version"], capture_output=True, text=True, timeout=60, check=False
        )
        assert r.returncode == 0, r.stderr
        assert r.stdout.strip() == f"{prog} {VERSION}"


@pytest.mark.parametrize("name", SUBCOMMANDS)
def test_every_subcommand_help_exits_0_and_shows_every_default(name, capsys):
    with pytest.raises(SystemExit) as ei:
        gcs_main([name, "--help"])
    assert ei.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith(f"usage: gcs-planner {name}")
    assert _undocumented_defaults(_subparsers(gcs_parser())[name]) == []


def test_vehicle_help_shows_every_default(capsys):
    ap = vehicle_parser()
    with pytest.raises(SystemExit) as ei:
        ap.parse_args(["--help"])
    assert ei.value.code == 0 and "--version" in capsys.readouterr().out
    assert _undocumented_defaults(ap) == []


def test_the_checker_finds_an_option_without_a_default():
    """The check above can fail: a bare option without a default would be caught (the
    formatter adds ``(default: ...)``, a plain argparse parser does not)."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--x", type=float, default=None, help="a length, m")
    assert _undocumented_defaults(ap) == ["--x: 'a length, m'"]


#: Options of a vehicle the ground station starts (its clock, pace and configuration).
VEHICLE_ONLY = (
    "--season",
    "--date",
    "--start",
    "--start-hours",
    "--speedup",
    "--lockstep",
    "--vehicle-config",
    "--like",
)


def test_fly_offers_no_option_of_a_vehicle_it_did_not_start(capsys):
    subs = _subparsers(gcs_parser())
    fly = {o for a in subs["fly"]._actions for o in a.option_strings}
    rehearse = {o for a in subs["rehearse"]._actions for o in a.option_strings}
    assert set(VEHICLE_ONLY) <= rehearse
    assert not fly & set(VEHICLE_ONLY)
    assert {"--connect", "--signing-key", "--site", "--radius", "--planner", "--hours"} <= fly
    with pytest.raises(SystemExit) as ei:
        gcs_main(["fly", "--speedup", "10"])
    assert ei.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unrecognized arguments: --speedup 10" in err[0]
