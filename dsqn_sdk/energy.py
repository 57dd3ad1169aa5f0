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


# ----------------------------------------------------------------------------- SpiNNaker2 energy model
# Named, documented constants. Sources and grades are in spec/qsnn-format.md ("Energy model")
# and ../shared/reference/energy-anchors.md; every one is uncertain and stated as such.
E_SYN_J = 0.45e-9
"""Energy per synaptic event on SpiNNaker2, 0.45 nJ: constant of a public SpiNNaker2 energy-model
file (secondary source, origin unverified); a cycle estimate (~40 M4F cycles x ~10 pJ) agrees
within 2x. Relative uncertainty taken as +-100 %."""
E_NEURON_J = 2.19e-9
"""Energy per neuron update on SpiNNaker2, 2.19 nJ: same secondary source, +-100 %."""
P_STATIC_W = 0.075
"""Chip power with all PEs power-gated, 0.075 W (summary of Scholze et al., 'The SpiNNaker2 chip',
2026; secondary source). Used as the static term over chip time; +-50 %."""
P_DYN_PAPER_W = 0.334
"""Dynamic power of the paper's SpiNNaker2 runs, ~0.334 W (mean of 0.335 W CartPole-v0 and 0.333 W
Acrobot-v1, Arfa et al. 2025, table of latency/power/energy)."""


def spinnaker2_model_energy(synaptic_events: int, neuron_updates: int, chip_time_s: float) -> list[EnergyEstimate]:
    """The two modelled SpiNNaker2 figures for one inference, each labelled.

    ``chip_time_s`` is ticks simulated x tick duration.
    """
    ops = synaptic_events * E_SYN_J + neuron_updates * E_NEURON_J + P_STATIC_W * chip_time_s
    return [
        EnergyEstimate(
            value=ops, kind="modelled", method="spinnaker2-ops: events*e_syn + updates*e_neuron + P_static*t_chip",
            source=f"e_syn={E_SYN_J:g} J, e_neuron={E_NEURON_J:g} J (public SpiNNaker2 energy-model constants, "
                   f"secondary, +-100%); P_static={P_STATIC_W} W (SpiNNaker2 chip paper summary, +-50%)",
            uncertainty=1.0),
        EnergyEstimate(
            value=P_DYN_PAPER_W * chip_time_s, kind="modelled", method="spinnaker2-paper-calibrated: P_dyn*t_chip",
            source=f"P_dyn={P_DYN_PAPER_W} W from Arfa, Vogginger, Mayr 2025 (SpiNNaker2 DSQN table)",
            uncertainty=0.15),
    ]
