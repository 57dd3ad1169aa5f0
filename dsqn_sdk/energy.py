"""Labelled energy figures. A figure is measured, modelled or unavailable; never a bare 0."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, model_validator

EnergyKind = Literal["measured", "modelled", "unavailable"]


class EnergyEstimate(BaseModel):
    """One energy figure with its provenance.

    ``value`` is None exactly when ``kind`` is 'unavailable'; ``method`` says
    how it was obtained and ``source`` where its constants come from (or why
    it is unavailable).
    """

    model_config = ConfigDict(frozen=True)

    value: float | None
    unit: Literal["J"] = "J"
    kind: EnergyKind
    method: str
    source: str
    uncertainty: float | None = None
    """relative uncertainty (e.g. 1.0 = +-100 %), when known"""

    @model_validator(mode="after")
    def _value_matches_kind(self) -> "EnergyEstimate":
        if (self.value is None) != (self.kind == "unavailable"):
            raise ValueError("value must be None exactly when kind is 'unavailable'")
        return self

    @classmethod
    def unavailable(cls, method: str, reason: str) -> "EnergyEstimate":
        return cls(value=None, kind="unavailable", method=method, source=reason)
