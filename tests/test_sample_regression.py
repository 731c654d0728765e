"""CI regression on the stored bags: `rowbag regress sample_data` must find no regression.

The expectations (`sample_data/*.expected.json`) hold key figures of each replay with tolerances
and the exact config hash; after a deliberate behaviour change, record new ones with
`rowbag regress sample_data --update` and review the diff."""

from __future__ import annotations

import subprocess
import sys

from tests.conftest import SAMPLE_DATA


def test_every_sample_bag_has_an_expectation() -> None:
    bags = sorted(p.name[: -len(".mcap")] for p in SAMPLE_DATA.glob("*.mcap"))
    expected = sorted(p.name[: -len(".expected.json")] for p in SAMPLE_DATA.glob("*.expected.json"))
    assert bags and bags == expected


def test_regress_over_sample_data_passes(tmp_path) -> None:
    proc = subprocess.run([sys.executable, "-m", "rowbag", "regress", str(SAMPLE_DATA), "-o", str(tmp_path)],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr
