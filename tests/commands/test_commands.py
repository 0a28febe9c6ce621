"""The command layer: every command registers, a missing input file is exit 2 with its name,
`fieldbci bench` refuses to hide a bench that does not import, `demo` and `fly` share one options type."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import pytest

from fieldbci import bench as bench_pkg
from fieldbci.cli import COMMAND_MODULES, build_parser, main
from fieldbci.commands import bench as bench_cmd
from fieldbci.commands.fly import FlyOptions, add_fly_arguments, options_from_args

ROOT = Path(__file__).resolve().parents[2]


def _subcommands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:  # argparse has no public accessor for subparsers
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    raise AssertionError("no subcommands")


def test_every_command_module_registers_its_command() -> None:
    subs = _subcommands(build_parser())
    assert list(subs) == list(COMMAND_MODULES)
    benches = _subcommands(subs["bench"])
    assert list(benches) == list(bench_pkg.BENCHES)


def test_a_bench_that_does_not_import_fails_loudly(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(bench_cmd, "BENCHES", (*bench_pkg.BENCHES, "no_such_bench"))
    with pytest.raises(ImportError, match="no_such_bench"):
        build_parser()


@pytest.mark.parametrize("argv", [
    ["validate", "missing.yaml"],
    ["sim", "missing.yaml", "--no-log"],
    ["sitl", "missing.yaml"],
    ["fly", "missing.yaml"],
    ["eval", "missing.yaml", "--policy", "expert"],
    ["score", "missing.mcap"],
    ["log", "info", "missing.mcap"],
])
def test_a_missing_input_file_is_exit_2_naming_it(argv: list[str], tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str],
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "missing." in err and "Traceback" not in err, err


def test_fly_options_cover_every_fly_flag() -> None:
    """`fieldbci demo` calls `fly(FlyOptions(...))`: the options are exactly the CLI's flags."""
    p = argparse.ArgumentParser()
    add_fly_arguments(p)
    dests = {a.dest for a in p._actions if a.dest != "help"}
    assert dests == {f.name for f in dataclasses.fields(FlyOptions)}
    args = p.parse_args(["missions/tiny.yaml", "--speed", "3", "--base-port", "0", "--seed", "7", "--json"])
    assert options_from_args(args) == FlyOptions(mission="missions/tiny.yaml", speed=3.0, base_port=0, seed=7,
                                                 json=True)
    assert options_from_args(p.parse_args(["m.yaml"])) == FlyOptions(mission="m.yaml")  # same defaults
