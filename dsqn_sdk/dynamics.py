"""The neuron dynamics of a .qsnn network (op ``lif`` v1), stated once.

The normative text, with the float32 operation order every backend must keep, is the format
specification, section "Neuron dynamics (normative)". In short, per spiking neuron with decay β,
threshold θ, synaptic current I[t] = Σ_i W[j, i]·x[t]_i + b and membrane v (0 before tick 0)::

    timing mode "snntorch"  (snnTorch Leaky; T_sim ticks; every layer in the same tick)
        r = [v > θ]                         reset flag from the stored membrane
        u = (β·v + I) − r·θ                 reset "subtract"
        u = β·((1 − r)·v) + I               reset "zero"
        s = [u > θ]                         the spike (strict)
        v ← u                               reset_delay = true (snnTorch's default)
        v ← u − (s − r)·θ  |  u − (s − r)·u reset_delay = false, "subtract" | "zero"

    timing mode "spinnaker2"  (py-spinnaker2 lif_no_delay; T_sim + L ticks; one tick per projection)
        u = β·v + I ;  s = [u > θ]
        v ← u − s·θ  |  (0 if s else u)     reset "subtract" | "zero", in the same tick

    readout (never spikes, no reset):  v ← β_out·v + I ;  Q = v at the final tick

The enumerations are those of the format core: :data:`TIMING_MODES`, :data:`RESET_KINDS` (the
readout's reset is "none") and :data:`HIDDEN_RESET_KINDS`. Implementations (the emulator's two
engines, the torch backend, the training fast path, the float references of the converter, the
example backend) cite this module and the specification instead of restating the equations; the
conformance suite (``qsnn conformance``) is what holds them to it.
"""

from __future__ import annotations

from .format.model import (
    HIDDEN_RESET_KINDS,
    RESET_KINDS,
    TIMING_MODES,
    HiddenResetKind,
    ResetKind,
    TimingMode,
)

__all__ = ["HIDDEN_RESET_KINDS", "RESET_KINDS", "TIMING_MODES", "HiddenResetKind", "ResetKind", "TimingMode"]
