"""Op ``lif`` v1: the step functions of a layer of leaky integrate-and-fire neurons.

Pure functions of one tick, after Norse's ``lif_feed_forward_step(input, state, params)``: they take
the membrane stored after the previous tick and this tick's synaptic current and return the new
membrane (and the spikes), changing nothing in place. An engine keeps the state, computes the
currents and calls them (the emulator's NumPy engine, the torch backend, the float reference of the
converter, the example backend).

Array-generic: the same function serves NumPy arrays (or NumPy scalars) of float32 or float64 and
torch tensors. ``v`` and ``current`` share one shape (any, e.g. (B, n) or (n,)); ``threshold`` and
``beta`` broadcast against it (per neuron (n,) or a scalar). Only arithmetic and comparisons are used,
evaluated in the order the specification writes them, each rounded on its own in the dtype of ``v``:
float32 state gives the normative float32 results bit for bit. The two operations that need the
array library (a boolean mask as 0/1 numbers, the zeroing of spiking neurons) take it from the inputs;
torch is never imported here. Spikes are returned as boolean arrays.

``reset`` is one of the format's reset kinds, :data:`dsqn_sdk.format.model.RESET_KINDS`:
``"subtract"``, ``"zero"`` or ``"none"``.
"""

from __future__ import annotations

from typing import TypeVar

import numpy as np

from ..format.model import ResetKind

Array = TypeVar("Array")
"""a NumPy array or scalar, or a torch tensor"""

__all__ = ["lif_step_snntorch", "lif_step_spinnaker2", "readout_step"]


_NUMPY_TYPES = (np.ndarray, np.generic)
"""what NumPy's own operations handle; anything else is taken for a torch tensor"""


def _as_numbers(mask, like):
    """A boolean mask as 0/1 in the dtype of ``like`` (NumPy ``astype``, torch ``to``)."""
    return mask.astype(like.dtype) if isinstance(mask, _NUMPY_TYPES) else mask.to(like.dtype)


def _zeroed_where(mask, u):
    """``u`` with the entries where ``mask`` is set replaced by +0 (a select, not ``u·(1 − s)``, which
    would give NaN for an infinite ``u`` and −0 for a negative one)."""
    if isinstance(u, _NUMPY_TYPES):
        return np.where(mask, u.dtype.type(0), u)
    return u.masked_fill(mask, 0)


def _unknown_reset(reset: object) -> ValueError:
    return ValueError(f"unknown reset {reset!r}; the format's reset kinds are 'subtract', 'zero' and 'none'")


def lif_step_snntorch(v: Array, current: Array, threshold, beta, reset: ResetKind,
                      reset_delay: bool) -> tuple[Array, Array]:
    """One tick of a spiking layer in timing mode ``snntorch`` (snnTorch ``Leaky``): ``(v_new, spikes)``.

    With v = v[t−1], I = current, θ = threshold, β = beta::

        r = [v > θ]                         the reset flag, from the stored membrane
        u = (β·v + I) − r·θ                 reset "subtract"
        u = β·((1 − r)·v) + I               reset "zero"
        u = β·v + I                         reset "none"
        s = [u > θ]                         the spikes (strict)
        v[t] = u                            reset_delay = True (snnTorch's default), or reset "none"
        v[t] = u − (s − r)·θ                reset_delay = False, "subtract"
        v[t] = u − (s − r)·u                reset_delay = False, "zero"
    """
    r = _as_numbers(v > threshold, v)
    if reset == "subtract":
        u = beta * v + current - r * threshold
    elif reset == "zero":
        u = beta * ((1.0 - r) * v) + current
    elif reset == "none":
        u = beta * v + current
    else:
        raise _unknown_reset(reset)
    s = u > threshold
    if not reset_delay and reset != "none":
        d = _as_numbers(s, u) - r  # snnTorch: do_reset = spk - reset
        u = u - d * threshold if reset == "subtract" else u - d * u
    return u, s


def lif_step_spinnaker2(v: Array, current: Array, threshold, beta, reset: ResetKind) -> tuple[Array, Array]:
    """One tick of a spiking layer in timing mode ``spinnaker2`` (py-spinnaker2 ``lif_no_delay``):
    ``(v_new, spikes)``.

    With v = v[t−1], I = current (the arriving weights plus ``i_offset``), θ = threshold,
    β = beta (``alpha_decay``)::

        u = β·v + I
        s = [u > θ]                         the spikes (strict)
        v[t] = u − θ if s else u            reset "subtract" (reset_by_subtraction), in the same tick
        v[t] = 0     if s else u            reset "zero" (reset_to_v_reset, v_reset = 0)
        v[t] = u                            reset "none"
    """
    u = beta * v + current
    s = u > threshold
    if reset == "subtract":
        u = u - _as_numbers(s, u) * threshold
    elif reset == "zero":
        u = _zeroed_where(s, u)
    elif reset != "none":
        raise _unknown_reset(reset)
    return u, s


def readout_step(v: Array, current: Array, beta) -> Array:
    """One tick of the non-spiking readout, in either timing mode: ``v[t] = β·v[t−1] + I`` (no
    threshold, no reset; β = 1 is a pure integrator). The Q-values are ``v`` after the final tick."""
    return beta * v + current
