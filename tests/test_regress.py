"""rowbag regress: expectations round trip, a deliberately changed NMPC weight is detected."""

from __future__ import annotations

import json
import subprocess
import sys

from rowbag.regress import compare, default_tolerance, expectation, key_figures
from tests.conftest import validate_against
from tests.test_replay import write_row_bag


def rowbag_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "rowbag", *args], capture_output=True, text=True, timeout=300)


SUMMARY = {"frames": 100, "row_status": {"ok": 90, "empty": 10}, "events": {"start": 1},
           "command": {"v_mean": 0.4, "w_mean": 0.01},
           "command_error": {"w": {"vs_odom": {"mae": 0.1, "rmse": 0.2, "bias": None}}}}


def test_compare_tolerances_and_hash():
    exp = expectation(SUMMARY, "a" * 16, None)
    validate_against(exp, "expected.schema.json")
    assert compare("x", exp, SUMMARY, "a" * 16) == []
    moved = json.loads(json.dumps(SUMMARY))
    moved["row_status"] = {"ok": 89, "empty": 11}  # within 2 % of the frames
    moved["command"]["w_mean"] = 0.05  # beyond 5e-3
    diffs = {d.figure: d for d in compare("x", exp, moved, "b" * 16)}
    assert diffs["config_hash"].failed
    assert not diffs["row_status.ok"].failed and diffs["command.w_mean"].failed
    moved["row_status"]["too_narrow"] = 5  # a status that never happened before
    assert compare("x", exp, moved, "a" * 16)[-1].figure in {d.figure for d in compare("x", exp, moved, "a" * 16)}
    assert any(d.figure == "row_status.too_narrow" and d.failed for d in compare("x", exp, moved, "a" * 16))
    # --update keeps hand-tuned tolerances
    exp["figures"]["command.w_mean"]["tolerance"] = 0.5
    assert expectation(moved, "a" * 16, None, exp)["figures"]["command.w_mean"]["tolerance"] == 0.5
    assert default_tolerance("frames", 100) == 0.0 and default_tolerance("row_status.ok", 100) == 2.0
    assert key_figures(SUMMARY)["command_error.w.vs_odom.bias"] is None


def test_regress_detects_changed_weight(tmp_path):
    d = tmp_path / "bags"
    d.mkdir()
    write_row_bag(d / "run.mcap", offset=0.3, seconds=2.0)
    (d / "run.config.yaml").write_text("nmpc:\n  k_lane: 4.0\n")
    (d / "run.expected.json").write_text(json.dumps({"schema_version": 1, "rowbag_version": "0", "config_hash": "0" * 16,
                                                     "config": "run.config.yaml", "figures": {}}))
    r = rowbag_cli("regress", str(d), "--update")
    assert r.returncode == 0, r.stderr
    exp = json.loads((d / "run.expected.json").read_text())
    validate_against(exp, "expected.schema.json")
    assert exp["config"] == "run.config.yaml" and exp["figures"]["frames"]["value"] == 20
    r = rowbag_cli("regress", str(d))
    assert r.returncode == 0, r.stdout + r.stderr
    assert "1 of 1 bags match" in r.stdout

    # a deliberately changed weight: the hash changes and so does the steering
    (d / "run.config.yaml").write_text("nmpc:\n  k_lane: 0.2\n")
    r = rowbag_cli("regress", str(d))
    assert r.returncode == 1
    assert "config_hash" in r.stdout and "FAIL" in r.stdout and "regression in 1 of 1 bags" in r.stderr
    # the figures alone also catch it (expectation re-stamped with the new hash)
    from rowbag.config import load_config

    exp["config_hash"] = load_config(d / "run.config.yaml").hash()
    (d / "run.expected.json").write_text(json.dumps(exp))
    r = rowbag_cli("regress", str(d))
    assert r.returncode == 1 and "command.w_mean" in r.stdout


def test_regress_without_expectations_is_an_input_error(tmp_path):
    write_row_bag(tmp_path / "a.mcap", seconds=0.5)
    r = rowbag_cli("regress", str(tmp_path))
    assert r.returncode == 2 and "expectation" in r.stderr
