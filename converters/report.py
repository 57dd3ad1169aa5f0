"""The documents ``qsnn convert``, ``qsnn export-nir`` and ``qsnn import-nir`` print with ``--json``."""

from __future__ import annotations

from typing import Any

from pydantic import Field

from dsqn_sdk.format.report import ReportModel


class ConvertReport(ReportModel):
    """``qsnn convert --json``."""

    source: str
    output: str | None
    settings: dict[str, Any] = Field(description="lambda, max_mode, rounding, timing_mode, generator, T_sim, "
                                                 "env_id, layer_sizes")
    layers: list[dict[str, Any]] = Field(description="per layer: name, shape, max_abs_weight, max_used, scale, "
                                                     "clipped_fraction, zero_fraction, threshold_float, "
                                                     "threshold_int, spiking, lambda")
    warnings: list[str]
    notes: list[str]
    fidelity: dict[str, Any] | None = Field(description="the fidelity check (status, action_agreement, "
                                                        "potential_error_max, ...); None with "
                                                        "--check-observations 0")
    plots: list[str] | None = Field(None, description="with --plot: the figure files written")


class ExportNirReport(ReportModel):
    """``qsnn export-nir --json``."""

    source: str
    output: str
    convention: dict[str, Any] = Field(description="the declared NIR convention: name, dt, tau, r, v_leak, ...")
    lost: list[str] = Field(description="what NIR cannot express (kept in the graph's metadata['qsnn'])")
    portable: bool = Field(description="written with --portable or --reader: only what the tested NIR readers share")
    corrections: list[str] = Field(description="the --reader library's documented corrections applied to the graph")


class ImportNirReport(ReportModel):
    """``qsnn import-nir --json``."""

    source: str
    output: str
    value_sources: dict[str, str] = Field(description="per setting: where its value came from (metadata, "
                                                      "option, graph, 'writer LIB' for --writer, or assumed)")
    restored_from_metadata: bool
    notes: list[str]
    lost: list[str] = Field(description="what the graph held that the .qsnn file cannot")
