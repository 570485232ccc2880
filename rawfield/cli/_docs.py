"""``docs/cli.md`` generated from the typer app, so the CLI reference cannot drift from the code.

``python -m rawfield.cli._docs > docs/cli.md`` rewrites it; ``tests/cli/test_docs.py`` checks it is current.
The markdown is built from click's parameter objects (names, types, defaults, help), not from the rich help
screen, so it does not depend on the terminal's width.
"""

from __future__ import annotations

import click

HEADER = """# rawfield command-line reference

Generated from the typer app by `python -m rawfield.cli._docs > docs/cli.md` (a test checks it is current).
Every command also answers `--help`. Recipes: the [README](../README.md).
"""


def _param_row(p: click.Parameter) -> str:
    if isinstance(p, click.Argument):
        name = f"`{p.human_readable_name}`"
    else:
        names = ", ".join(f"`{o}`" for o in [*p.opts, *p.secondary_opts])
        name = names
    kind = "flag" if getattr(p, "is_flag", False) else (p.type.name if p.type is not None else "")
    if getattr(p, "multiple", False) or (isinstance(p, click.Argument) and p.nargs == -1):
        kind += " (repeatable)"
    default = p.default
    if callable(default) or default is None or (isinstance(default, list | tuple) and not default):
        dflt = ""
    else:
        dflt = f"`{default}`"
    if getattr(p, "required", False):
        dflt = "required"
    help_ = " ".join((getattr(p, "help", None) or "").split()).replace("|", "\\|")
    return f"| {name} | {kind} | {dflt} | {help_} |"


def _command(path: str, cmd: click.Command) -> list[str]:
    out = [f"## `{path}`", ""]
    doc = (cmd.help or "").strip()
    if doc:
        out += [" ".join(para.split()) + "\n" for para in doc.split("\n\n")]
    params = [p for p in cmd.params if p.name != "help" and not getattr(p, "hidden", False)]
    if params:
        out += ["| argument / option | type | default | what it does |", "|---|---|---|---|"]
        out += [_param_row(p) for p in params]
        out.append("")
    return out


def cli_markdown() -> str:
    """The CLI reference of every command and sub-command, in the app's order."""
    import typer

    from rawfield.cli import app

    root = typer.main.get_command(app)
    lines = [HEADER]
    ctx = click.Context(root, info_name="rawfield")
    for name in root.list_commands(ctx):
        cmd = root.get_command(ctx, name)
        if isinstance(cmd, click.Group):
            lines += [f"## `rawfield {name}`", "", " ".join((cmd.help or "").split()), ""]
            sub_ctx = click.Context(cmd, info_name=name, parent=ctx)
            for sub in cmd.list_commands(sub_ctx):
                lines += _command(f"rawfield {name} {sub}", cmd.get_command(sub_ctx, sub))
        else:
            lines += _command(f"rawfield {name}", cmd)
    return "\n".join(lines).rstrip() + "\n"


if __name__ == "__main__":
    print(cli_markdown(), end="")
