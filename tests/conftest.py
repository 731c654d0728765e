"""Shared fixtures. Tests that need ``../shared`` (the surveyed Riseholme vineyard) skip cleanly
when it is absent, as it is on a user's machine."""

from __future__ import annotations

import os
import signal
from pathlib import Path

import pytest

# no compiled NMPC (rowbag.control.compiled) in tests, nor in the commands they start: no
# background compiles, nothing written to the user's cache (test_nmpc_compiled sets its own)
os.environ["ROWBAG_CACHE_DIR"] = "none"

# the Ctrl-C tests need SIGINT as a terminal delivers it: a background job of a script (`cmd &`)
# starts with SIGINT ignored, and the commands the tests start would inherit that
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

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
