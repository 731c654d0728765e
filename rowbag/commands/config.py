"""``rowbag config``: print the full configuration (defaults, or a file overlaid on them)."""

from __future__ import annotations

import json
from typing import Optional

import typer

from rowbag.commands.options import ConfigOption
from rowbag.config import config_schema, load_config


def register(app: typer.Typer) -> None:
    @app.command("config")
    def config_cmd(
        config: ConfigOption = None,
        schema: bool = typer.Option(False, "--schema", help="Print the JSON Schema of the configuration instead."),
        explain: Optional[str] = typer.Option(None, "--explain", metavar="KEY", help="Explain one key (e.g. nmpc.horizon): description, unit, value, source of the default."),
    ) -> None:
        """Print the configuration as YAML with a comment per key (the thesis' defaults unless --config is given)."""
        from rowbag.config_help import commented_yaml
        from rowbag.config_help import explain as explain_key

        if schema:
            typer.echo(json.dumps(config_schema(), indent=2))
            return
        cfg = load_config(config)
        if explain:
            typer.echo(explain_key(explain, cfg), nl=False)
            return
        typer.echo(commented_yaml(cfg), nl=False)
