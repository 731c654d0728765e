"""``rowbag config``: print the full configuration (defaults, or a file overlaid on them)."""

from __future__ import annotations

import json

import typer

from rowbag.commands.options import ConfigOption
from rowbag.config import config_schema, load_config


def register(app: typer.Typer) -> None:
    @app.command("config")
    def config_cmd(
        config: ConfigOption = None,
        schema: bool = typer.Option(False, "--schema", help="Print the JSON Schema of the configuration instead."),
    ) -> None:
        """Print the configuration as YAML (the thesis' defaults unless --config is given)."""
        if schema:
            typer.echo(json.dumps(config_schema(), indent=2))
            return
        typer.echo(load_config(config).to_yaml(), nl=False)
