"""``docs/cli.md`` is generated from the typer app: it must equal what the generator writes now."""

from __future__ import annotations

from pathlib import Path

from rawfield.cli._docs import cli_markdown

ROOT = Path(__file__).resolve().parents[2]


def test_cli_reference_is_current():
    doc = (ROOT / "docs" / "cli.md").read_text()
    assert doc == cli_markdown(), "docs/cli.md is stale: python -m rawfield.cli._docs > docs/cli.md"


def test_cli_reference_names_every_command():
    import typer

    from rawfield.cli import app

    root = typer.main.get_command(app)
    doc = cli_markdown()
    for name in root.commands:
        assert f"## `rawfield {name}" in doc, name
