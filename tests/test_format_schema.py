"""The checked-in JSON Schema is generated from the reader's pydantic models and must not drift."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from pydantic import Field, create_model

from dsqn_sdk.format import Metadata, Timing
from dsqn_sdk.format.schema import SCHEMA_PATH, main, schema_drift, schema_text

SPEC = Path(__file__).parents[1] / "spec" / "qsnn-format.md"


def test_checked_in_schema_matches_the_models():
    drift = schema_drift(SCHEMA_PATH.read_text())
    assert drift == [], f"schema drifted in {drift}: run `python -m dsqn_sdk.format.schema --write`"
    assert SCHEMA_PATH.read_text() == schema_text()
    assert main(["--check"]) == 0


def _metadata_with_changed_timing(**fields):
    timing = create_model("Timing", __base__=Timing, __doc__=Timing.__doc__, **fields)
    return create_model("Metadata", __base__=Metadata, __doc__=Metadata.__doc__, timing=(timing, ...))


@pytest.mark.parametrize("fields", [
    {"T_sim": (float, Field(description="ticks per environment step (>= 1)"))},      # type changed
    {"tick_s": (float, Field(2e-3, description="duration of one tick in seconds"))},  # default changed
    {"jitter_s": (float, 0.0)},                                                        # field added
])
def test_drift_test_detects_a_changed_model_field(fields):
    """A model whose Timing differs from the real one must be reported as drift in $defs/Timing only."""
    assert schema_drift(SCHEMA_PATH.read_text(), _metadata_with_changed_timing(**fields)) == ["$defs/Timing"]


def test_schema_uses_hdf5_attribute_names_and_allows_unknown_items():
    schema = json.loads(SCHEMA_PATH.read_text())
    quant = schema["$defs"]["Quantization"]["properties"]
    assert "lambda" in quant and "lam" not in quant
    assert "additionalProperties" not in json.dumps(schema)
    assert schema["$schema"].endswith("2020-12/schema")


def _attribute_names() -> set[str]:
    schema = json.loads(SCHEMA_PATH.read_text())
    names = set()
    for name, d in schema["$defs"].items():
        if name != "TuningRecord":
            names |= set(d.get("properties", {}))
    return (names - {"tuning"}) | {"tuning_json"}


def test_spec_documents_every_metadata_attribute():
    text = SPEC.read_text()
    missing = sorted(n for n in _attribute_names() if not re.search(rf"`{re.escape(n)}`", text))
    assert missing == [], f"spec/qsnn-format.md does not document {missing}"


def test_spec_documents_every_error_code():
    from dsqn_sdk.format import ERROR_CODES

    table = SPEC.read_text().split("## Error codes", 1)[1]
    assert [c for c in ERROR_CODES if f"`{c}`" not in table] == []
