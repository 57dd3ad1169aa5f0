"""JSON Schema of the .qsnn metadata, generated from the pydantic models the reader uses.

The checked-in copy lives at spec/schema/qsnn-metadata.schema.json; a test
fails when it drifts from the models. Regenerate it with::

    python -m dsqn_sdk.format.schema --write

The schema describes the metadata as one JSON object with a member per HDF5
group (``root`` = the root group's attributes); the arrays are described in
spec/qsnn-format.md. ``provenance.tuning`` is stored in the file as the JSON
string attribute ``/provenance@tuning_json``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from pydantic import BaseModel

from ..atomic_write import write_bytes_atomic
from .model import FORMAT_VERSION, Metadata

SCHEMA_ID = "https://dsqn-sdk.invalid/spec/schema/qsnn-metadata.schema.json"
SCHEMA_PATH = Path(__file__).resolve().parents[2] / "spec" / "schema" / "qsnn-metadata.schema.json"
"""Where the checked-in schema lives in a source checkout."""


def generate_schema(model: type[BaseModel] = Metadata) -> dict:
    """The JSON Schema (draft 2020-12) of ``model``, with HDF5 attribute names (aliases)."""
    schema = _open_objects(model.model_json_schema(by_alias=True, mode="validation"))
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$id": SCHEMA_ID,
        "title": f"qsnn format {FORMAT_VERSION} metadata",
        **schema,
    }


def _open_objects(node):
    """Drop ``additionalProperties: false``: a 1.x reader ignores unknown optional items (spec: Compatibility)."""
    if isinstance(node, dict):
        return {k: _open_objects(v) for k, v in node.items()
                if not (k == "additionalProperties" and v is False)}
    if isinstance(node, list):
        return [_open_objects(v) for v in node]
    return node


def schema_text(model: type[BaseModel] = Metadata) -> str:
    """The schema as the exact text that is checked in (sorted keys, 2-space indent, final newline)."""
    return json.dumps(generate_schema(model), indent=2, sort_keys=True) + "\n"


def schema_drift(checked_in: str, model: type[BaseModel] = Metadata) -> list[str]:
    """Top-level definitions that differ between ``checked_in`` text and ``model`` (empty when in sync)."""
    want = json.loads(schema_text(model))
    have = json.loads(checked_in)
    if want == have:
        return []
    names = set(want.get("$defs", {})) | set(have.get("$defs", {}))
    drift = [f"$defs/{n}" for n in sorted(names) if want.get("$defs", {}).get(n) != have.get("$defs", {}).get(n)]
    rest = {k for k in set(want) | set(have) if k != "$defs" and want.get(k) != have.get(k)}
    return drift + sorted(rest)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", action="store_true", help=f"write {SCHEMA_PATH}")
    parser.add_argument("--check", action="store_true", help="exit 1 if the checked-in schema is stale")
    args = parser.parse_args(argv)
    if args.write:
        SCHEMA_PATH.parent.mkdir(parents=True, exist_ok=True)
        write_bytes_atomic(SCHEMA_PATH, schema_text().encode("utf-8"))
        print(f"wrote {SCHEMA_PATH}")
        return 0
    if args.check:
        drift = schema_drift(SCHEMA_PATH.read_text())
        if drift:
            print("schema is stale; differs in: " + ", ".join(drift), file=sys.stderr)
            return 1
        print("schema up to date")
        return 0
    sys.stdout.write(schema_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
