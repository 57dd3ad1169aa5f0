"""The documents ``qsnn check --json`` and ``qsnn inspect --json`` print."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field


class ReportModel(BaseModel):
    """The base of every ``--json`` document: its top-level fields are closed (``extra="forbid"``), so a
    renamed or removed field fails the test that loads each command's output into its model."""

    model_config = ConfigDict(extra="forbid")


class Issue(ReportModel):
    """One problem found in a .qsnn file."""

    code: str = Field(description="error code, QSNN-E001 ... QSNN-E026 (see the format specification)")
    path: str = Field(description="HDF5 path of the offending item, e.g. /network/layers/0/threshold")
    message: str
    hint: str = Field(description="what to do about it")


class CheckReport(ReportModel):
    """``qsnn check --json`` (and ``qsnn inspect --json`` for an invalid file)."""

    file: str
    valid: bool
    issues: list[Issue]


class InspectReport(ReportModel):
    """``qsnn inspect --json`` for a valid file: the file's summary (``dsqn_sdk.format.summary.summarize``)."""

    file: str
    format_version: str
    producer: dict[str, Any]
    created_utc: str | None
    model: dict[str, Any]
    content_sha256: str | None
    task: dict[str, Any]
    layer_sizes: list[int]
    layers: list[dict[str, Any]] = Field(description="per layer: index, name, op, shapes, reset, lambda, scale, "
                                                     "thresholds (integer and float domain), beta, bias, weight "
                                                     "statistics")
    quantization: dict[str, Any]
    timing: dict[str, Any]
    encoding: dict[str, Any]
    decoding: dict[str, Any]
    provenance: dict[str, Any]
    unknown_items: list[str] = Field(description="optional items this reader does not know (kept on rewrite)")
