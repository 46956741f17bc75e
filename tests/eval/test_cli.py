"""The `trajcheck` command's surface: subcommands, help text, exit codes."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from trajcheck.eval.cli import EXIT_NOT_AVAILABLE, app

PLANNED = ("simulate", "ingest", "fit", "score", "report", "demo")
runner = CliRunner()


def test_help_lists_every_planned_subcommand() -> None:
    result = runner.invoke(app, ["--help"])
    assert result.exit_code == 0
    for name in PLANNED:
        assert name in result.output


@pytest.mark.parametrize("name", PLANNED)
def test_every_subcommand_has_help_text(name: str) -> None:
    result = runner.invoke(app, [name, "--help"])
    assert result.exit_code == 0
    assert "Usage" in result.output
    assert len(result.output.splitlines()) > 3


def test_unbuilt_subcommand_says_so_and_exits_2() -> None:
    import typer

    from trajcheck.eval.cli.support import not_available

    with pytest.raises(typer.Exit) as info:
        not_available("report")
    assert info.value.exit_code == EXIT_NOT_AVAILABLE
