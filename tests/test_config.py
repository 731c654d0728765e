"""Configuration: thesis defaults, YAML round trip, unknown keys rejected, schema up to date."""

from __future__ import annotations

import json

import jsonschema
import pytest
import yaml
from typer.testing import CliRunner

from rowbag.cli import app
from rowbag.config import Config, config_schema, load_config
from rowbag.errors import ConfigError
from tests.conftest import SCHEMAS


def test_thesis_defaults() -> None:
    cfg = Config()
    assert cfg.rows.voxel_size == pytest.approx(0.05)  # thesis 5.2.1: 5 cm
    assert cfg.rows.min_border_points == 5  # thesis: "e.g., 5"
    assert cfg.nmpc.v_max == pytest.approx(0.4)  # thesis 6.3
    assert cfg.rows.lane == "middle"


def test_yaml_round_trip(tmp_path) -> None:
    cfg = Config().replace(nmpc={"v_max": 0.5}, rows={"lane": "right"})
    path = tmp_path / "c.yaml"
    path.write_text(cfg.to_yaml())
    again = load_config(path)
    assert again == cfg
    assert again.hash() == cfg.hash() != Config().hash()


def test_partial_yaml_overlays_defaults(tmp_path) -> None:
    path = tmp_path / "c.yaml"
    path.write_text("nmpc:\n  horizon: 12\n")
    cfg = load_config(path)
    assert cfg.nmpc.horizon == 12
    assert cfg.nmpc.dt == Config().nmpc.dt


@pytest.mark.parametrize(
    "text, message",
    [
        ("nmpc:\n  vmax: 1\n", "unknown config key 'nmpc.vmax'"),
        ("nope: {}\n", "unknown config key 'nope'"),
        ("nmpc:\n  horizon: fast\n", "'nmpc.horizon' must be an integer"),
        ("rows:\n  lane: up\n", "'rows.lane' must be one of"),
        ("- 1\n- 2\n", "must hold a mapping"),
        ("nmpc: [1\n", "not valid YAML"),
    ],
)
def test_bad_config_is_rejected_clearly(tmp_path, text, message) -> None:
    path = tmp_path / "c.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=message.replace("[", r"\[")):
        load_config(path)


def test_schema_file_is_up_to_date_and_validates_defaults() -> None:
    committed = json.loads((SCHEMAS / "config.schema.json").read_text())
    assert committed == config_schema(), "regenerate with: rowbag config --schema > schemas/config.schema.json"
    jsonschema.validate(Config().to_dict(), committed)
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate({"nmpc": {"vmax": 1}}, committed)


def test_cli_config_dump_is_loadable(tmp_path) -> None:
    result = CliRunner().invoke(app, ["config"])
    assert result.exit_code == 0
    assert Config.from_dict(yaml.safe_load(result.stdout)) == Config()


@pytest.mark.parametrize(
    "text, message",
    [
        ("frames:\n  sensor_rpy: [1, 2]\n", "'frames.sensor_rpy' must have 3 values"),
        ("rows:\n  max_range: .nan\n", "'rows.max_range' must be a finite number"),
        ("rows:\n  morph_close: -1\n", "'rows.morph_close' must be >= 0"),
        ("targets:\n  hsv_lower: [1, 2, 3, 4]\n", "'targets.hsv_lower' must have 3 values"),
    ],
)
def test_out_of_range_values_are_rejected(tmp_path, text, message) -> None:
    path = tmp_path / "c.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=message):
        load_config(path)


def test_signed_status_threshold_is_allowed(tmp_path) -> None:
    path = tmp_path / "c.yaml"
    path.write_text("evaluate:\n  min_fix_status: -1\n")
    assert load_config(path).evaluate.min_fix_status == -1


def test_every_key_has_a_one_line_help_with_unit_and_source():
    from rowbag.config import Config, config_schema
    from rowbag.config_help import HELP, commented_yaml, explain, leaf_keys

    keys = leaf_keys(Config())
    missing = [k for k in keys if k not in HELP]
    stale = [k for k in HELP if k not in keys]
    assert not missing and not stale, (missing, stale)
    assert all(d and "\n" not in d and len(d) <= 160 and s for d, _, s in HELP.values())
    schema = config_schema()
    assert schema["properties"]["nmpc"]["properties"]["horizon"]["description"].startswith("Prediction horizon T_H [steps]")
    text = commented_yaml(Config())
    assert "  safety_margin: 0.3  # Safety margin R_m" in text and "[m]" in text
    import yaml

    assert Config.from_dict(yaml.safe_load(text)).to_dict() == Config().to_dict()  # the comments load back
    assert "source:  thesis eq. 5.4" in explain("rows.safety_margin", Config())
