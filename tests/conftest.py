"""Shared fixtures. Tests that need ``../shared`` (the surveyed Riseholme vineyard) skip cleanly
when it is absent, as it is on a user's machine."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

# no compiled NMPC (rowbag.control.compiled) in tests, nor in the commands they start: no
# background compiles, nothing written to the user's cache (test_nmpc_compiled sets its own)
os.environ["ROWBAG_CACHE_DIR"] = "none"

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
SCHEMAS = REPO / "schemas"
SAMPLE_DATA = REPO / "sample_data"


@pytest.fixture(scope="session")
def riseholme_dir() -> Path:
    d = SHARED / "field" / "riseholme"
    if not (d / "vines_latlon.csv").is_file():
        pytest.skip("../shared/field/riseholme not available")
    return d


@pytest.fixture(scope="session")
def schemas_dir() -> Path:
    return SCHEMAS


def load_schema(name: str) -> dict:
    import json

    return json.loads((SCHEMAS / name).read_text())


def validate_against(instance: object, schema_name: str) -> None:
    """Validate ``instance`` against ``schemas/<schema_name>`` (raises on mismatch)."""
    import jsonschema

    jsonschema.validate(instance, load_schema(schema_name))
