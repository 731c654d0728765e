"""``rowbag -h`` and every command's ``-h``: they run, list every command, and each option of
each command has help text; options shared between commands read the same everywhere."""

from __future__ import annotations

import pytest
import typer
from typer.testing import CliRunner

from rowbag import __version__
from rowbag.cli import COMMANDS, app


def commands() -> dict:
    return typer.main.get_command(app).commands


def test_root_help_lists_every_command_and_exit_codes():
    res = CliRunner().invoke(app, ["-h"], env={"COLUMNS": "200"})
    assert res.exit_code == 0
    for name in COMMANDS:
        assert f" {name} " in res.output
    assert "Exit codes: 0 ok, 1 failure, 2 usage or input error" in res.output
    assert CliRunner().invoke(app, ["--version"]).output.strip() == f"rowbag {__version__}"


@pytest.mark.parametrize("name", COMMANDS)
def test_command_help_runs_and_every_option_is_explained(name):
    res = CliRunner().invoke(app, [name, "-h"], env={"COLUMNS": "200"})
    assert res.exit_code == 0 and "Usage: rowbag " + name in res.output, res.output
    cmd = commands()[name]
    assert cmd.help and cmd.help.strip()[-1] == "."  # one sentence shown in `rowbag -h`
    for p in cmd.params:
        assert (p.help or "").strip(), f"{name}: {p.name} has no help"
        assert p.help.strip()[-1] in ".)]", f"{name}: {p.name} help does not end a sentence: {p.help!r}"


def test_shared_options_read_the_same_in_every_command():
    seen: dict[str, set[str]] = {}
    for name, cmd in commands().items():
        for p in cmd.params:
            if isinstance(p, typer.core.TyperOption) and p.name != "help":
                seen.setdefault("/".join(p.opts), set()).add(p.help)
    shared = ["--config/-c", "--start", "--end", "--cloud-topic", "--gps-topic", "--odom-topic", "--rgb-topic",
              "--depth-topic", "--camera-info-topic", "--cmd-vel-topic"]
    for flag in shared:
        assert flag in seen and len(seen[flag]) == 1, (flag, seen.get(flag))
    assert not any(k.startswith("--output") for k in seen)  # every command spells it --out / -o
