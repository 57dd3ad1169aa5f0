"""Quantisation of a float network into the .qsnn integer-weight domain (spec: 'Quantization').

For layer k with spread factor lambda_k:

* per-layer max:  scale_k = lambda_k * 127 / max|W_k|
* global max:     scale_k = lambda_k * 127 / max_j max|W_j|
* w_q = clip(R(w * scale_k), -128, 127), R = floor (the paper's formula) or
  round-half-to-even ('nearest'); a product within GRID_TOLERANCE of an integer
  counts as that integer, so weights already on the grid (quantisation-aware
  fine-tuning stores W_int / scale in float32) convert back to themselves;
* threshold and bias of layer k are stored as theta * scale_k and b * scale_k
  (float32, not rounded), so with lambda = 1 the integer network reproduces the
  float one up to the weight rounding: every membrane is the float membrane
  times scale_k.

A weight is *clipped* when R(w * scale_k) lies outside [-128, 127]; the
fraction of clipped and of zero weights per layer is recorded in the file and
in the report.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from importlib.metadata import PackageNotFoundError, version
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict

from dsqn_sdk.format.build import build_model
from dsqn_sdk.format.model import Provenance, QSNNModel, Quantization

from .float_network import ConversionError, FloatNetwork

CLIP_MIN, CLIP_MAX = -128, 127
TARGET_CLIP_MIN = {"spinnaker2": -127}
"""lowest weight per target: SpiNNaker2's lif_no_delay synapses hold sign and 7-bit magnitude, [-127, 127]"""
FINE_TUNED_FOR_KEY = "quantization_aware"
"""checkpoint key (and safetensors sidecar key) of the conversion settings a quantisation-aware
fine-tuning run trained the weights for: {"lam": 1.0, "max_mode": ..., "rounding": ...}"""
DEFAULT_SETTINGS = {"lam": 1.0, "max_mode": "per-layer", "rounding": "floor"}
GRID_TOLERANCE = 1e-3
"""|w * scale - n| below this (in LSB) is taken as n before rounding; float32 storage of n / scale
is off by at most ~1e-5 LSB for |n| <= 128, a random weight lands this close with probability 0.2 %"""
CLIP_WARN_FRACTION = 0.05
"""warn when more than this fraction of a layer's weights is clipped"""
CONVERTER_NAME = "dsqn_converters"


class QuantAwareSettings(BaseModel):
    """The conversion a network was fine-tuned for (quantisation-aware): its ``FINE_TUNED_FOR_KEY`` record."""

    model_config = ConfigDict(extra="forbid")

    lam: float = 1.0
    max_mode: Literal["per-layer", "global"] = "per-layer"
    rounding: Literal["floor", "nearest"] = "nearest"


def converter_version() -> str:
    try:
        return version("dsqn-sdk")
    except PackageNotFoundError:
        return "0.0.0+unknown"


@dataclass
class LayerQuantStats:
    """What quantisation did to one layer (one row of the conversion report)."""

    name: str
    shape: tuple[int, int]
    lam: float
    max_abs_weight: float
    """this layer's own max|w| (float domain)"""
    max_used: float
    """the max|w| the scale was computed from (the global max in 'global' mode)"""
    scale: float
    clipped_fraction: float
    zero_fraction: float
    threshold_float: list[float] | float | None
    threshold_int: list[float] | float | None
    spiking: bool

    def to_dict(self) -> dict:
        d = asdict(self)
        d["shape"] = list(self.shape)
        d["lambda"] = d.pop("lam")
        return d


def parse_lambda(text: str | float | Sequence[float], n_layers: int, names: Sequence[str] | None = None
                 ) -> list[float]:
    """'3' -> [3]*n; '3,3,1' -> per layer; raises ConversionError when invalid or <= 0."""
    if isinstance(text, (int, float)):
        values = [float(text)]
    elif isinstance(text, str):
        try:
            values = [float(v) for v in text.split(",") if v.strip() != ""]
        except ValueError:
            raise ConversionError(f"--lambda {text!r} is not a number or a comma-separated list of numbers") \
                from None
    else:
        values = [float(v) for v in text]
    if not values:
        raise ConversionError("lambda is empty")
    if len(values) == 1:
        values = values * n_layers
    if len(values) != n_layers:
        raise ConversionError(f"lambda has {len(values)} values but the network has {n_layers} layers")
    for k, v in enumerate(values):
        if not math.isfinite(v) or v <= 0:
            raise ConversionError(f"lambda must be finite and > 0, got {v:g}",
                                  layer=names[k] if names is not None else str(k))
    return values


def layer_scales(weights: Sequence[np.ndarray], lam: Sequence[float], max_mode: str,
                 names: Sequence[str] | None = None) -> tuple[list[float], list[float]]:
    """(scale_k, max used_k) per layer; raises ConversionError for an all-zero layer."""
    names = list(names) if names is not None else [str(k) for k in range(len(weights))]
    own = [float(np.max(np.abs(w), initial=0.0)) for w in weights]
    for name, m in zip(names, own):
        if not m > 0:
            raise ConversionError("all weights are zero (max|w| = 0), so the scale lambda*127/max|w| is undefined; "
                                  "this layer carries no signal", layer=name)
    if max_mode == "per-layer":
        used = own
    elif max_mode == "global":
        used = [max(own)] * len(own)
    else:
        raise ConversionError(f"max mode must be 'per-layer' or 'global', got {max_mode!r}")
    return [float(l_k) * 127.0 / m for l_k, m in zip(lam, used)], used


def _integer_units(values: np.ndarray, scale: float, lam: float, what: str, layer: str) -> np.ndarray:
    """``values`` (float domain) times the layer's scale, as float32; a ConversionError naming lambda when finite
    values do not fit in float32 once scaled (values that are not finite are left to the file check)."""
    scaled = values * scale
    if np.all(np.isfinite(values)) and not np.all(np.abs(scaled) <= np.finfo(np.float32).max):
        raise ConversionError(f"the {what} in integer units, {float(np.max(np.abs(values))):.3g} times the scale "
                              f"{scale:.3g} (lambda {lam:g} x 127 / max|w|), does not fit in float32; use a smaller "
                              f"lambda or {what}", layer=layer)
    return scaled.astype(np.float32)


def matches_fine_tuning(net: FloatNetwork, lams: Sequence[float], max_mode: str) -> bool:
    """Whether ``net`` was fine-tuned quantisation-aware for this lambda per layer and max mode.

    Grid weights give the same integers under either rounding, so the rounding does not matter.
    """
    tuned = net.fine_tuned_for
    return bool(tuned) and max_mode == tuned["max_mode"] and all(v == float(tuned["lam"]) for v in lams)


def resolve_settings(net: FloatNetwork, lam, max_mode: str | None, rounding: str | None
                     ) -> tuple[list[float], str, str, str | None]:
    """(lambda per layer, max_mode, rounding, mismatch): unset ones from what ``net`` was fine-tuned for, else
    the defaults; ``mismatch`` is a warning when ``net`` was fine-tuned for another lambda or max mode."""
    tuned = net.fine_tuned_for or {}
    base = {**DEFAULT_SETTINGS, **tuned}
    lams = parse_lambda(base["lam"] if lam is None else lam, len(net.layers), [layer.name for layer in net.layers])
    max_mode = base["max_mode"] if max_mode is None else max_mode
    rounding = base["rounding"] if rounding is None else rounding
    mismatch = None
    if tuned and not matches_fine_tuning(net, lams, max_mode):
        mismatch = (f"the weights were fine-tuned quantisation-aware for lambda {tuned['lam']:g}, "
                    f"max {tuned['max_mode']}; these settings give other integers than the ones it was "
                    "tuned on (check the fidelity report)")
    return lams, max_mode, rounding, mismatch


def quantize_matrix(w: np.ndarray, scale: float, rounding: str, clip_min: int = CLIP_MIN
                    ) -> tuple[np.ndarray, float, float]:
    """(int8 weights, clipped fraction, zero fraction) of one matrix at ``scale``, clipped to [clip_min, 127]."""
    x = np.asarray(w, dtype=np.float64) * scale
    nearest = np.rint(x)
    x = np.where(np.abs(x - nearest) < GRID_TOLERANCE, nearest, x)
    if rounding == "floor":
        r = np.floor(x)
    elif rounding == "nearest":
        r = np.rint(x)  # round half to even
    else:
        raise ConversionError(f"rounding must be 'floor' or 'nearest', got {rounding!r}")
    clipped = float(np.mean((r < clip_min) | (r > CLIP_MAX))) if r.size else 0.0
    q = np.clip(r, clip_min, CLIP_MAX).astype(np.int8)
    zero = float(np.mean(q == 0)) if q.size else 0.0
    return q, clipped, zero


def _as_list(arr: np.ndarray | None) -> list[float] | float | None:
    if arr is None:
        return None
    a = np.asarray(arr, dtype=np.float64)
    return float(a) if a.ndim == 0 else [float(v) for v in a]


def quantize_network(net: FloatNetwork, *, lam: str | float | Sequence[float] | None = None,
                     max_mode: str | None = None, rounding: str | None = None, timing_mode: str | None = None,
                     generator: str | None = None, converter: str = CONVERTER_NAME, model_name: str | None = None,
                     target: str | None = None) -> tuple[QSNNModel, list[LayerQuantStats], list[str]]:
    """Quantise ``net``; returns (model, per-layer stats, warnings). Raises ConversionError.

    ``lam``, ``max_mode`` and ``rounding`` left None are what ``net`` was fine-tuned for
    (``net.fine_tuned_for``), else lambda 1, per-layer max, floor. ``target`` 'spinnaker2' clips the
    weights to that chip's range [-127, 127]; without it, weights of -128 are kept and warned about.
    """
    if target is not None and target not in TARGET_CLIP_MIN:
        raise ConversionError(f"unknown target {target!r}; known: {', '.join(sorted(TARGET_CLIP_MIN))}")
    clip_min = TARGET_CLIP_MIN.get(target, CLIP_MIN)
    net.check()
    lams, max_mode, rounding, mismatch = resolve_settings(net, lam, max_mode, rounding)
    warnings = [mismatch] if mismatch else []
    tuned_here = matches_fine_tuning(net, lams, max_mode)
    names = [layer.name for layer in net.layers]
    weights = [np.asarray(layer.weight, dtype=np.float64) for layer in net.layers]
    scales, used = layer_scales(weights, lams, max_mode, names)
    q_weights, thresholds, biases, stats = [], [], [], []
    for k, layer in enumerate(net.layers):
        q, clipped, zero = quantize_matrix(weights[k], scales[k], rounding, clip_min)
        q_weights.append(q)
        at_min = int(np.count_nonzero(q == CLIP_MIN))
        if at_min:
            warnings.append(f"layer {layer.name}: {at_min} weights of {CLIP_MIN}, outside SpiNNaker2's [-127, 127]: "
                            "the spinnaker2 backend refuses this file; convert with --target spinnaker2 to clip "
                            "them to -127")
        thr_f = np.asarray(layer.threshold, dtype=np.float64)
        thr_q = _integer_units(thr_f, scales[k], lams[k], "threshold", layer.name)
        if layer.spiking:
            thresholds.append(thr_q)
        biases.append(None if layer.bias is None
                      else _integer_units(np.asarray(layer.bias, dtype=np.float64), scales[k], lams[k], "bias",
                                          layer.name))
        stats.append(LayerQuantStats(
            name=layer.name, shape=(layer.n_out, layer.n_in), lam=lams[k],
            max_abs_weight=float(np.max(np.abs(weights[k]))), max_used=used[k], scale=scales[k],
            clipped_fraction=clipped, zero_fraction=zero,
            threshold_float=_as_list(thr_f) if layer.spiking else None,
            threshold_int=_as_list(thr_q) if layer.spiking else None, spiking=layer.spiking))
        if clipped > CLIP_WARN_FRACTION:
            role = "readout (Q) layer" if not layer.spiking else "layer"
            warnings.append(f"{role} {layer.name}: {clipped:.1%} of weights clipped to [{clip_min}, {CLIP_MAX}] "
                            f"(lambda={lams[k]:g}, {max_mode} max); "
                            + ("clipping the readout distorts the Q-values and often breaks the policy; "
                               "use --max global or lambda 1 on the readout" if not layer.spiking
                               else "check the fidelity report"))
        if rounding == "floor" and layer.spiking and not tuned_here:
            # floor lowers every weight by 0.5 LSB on average: a drive bias that grows with the fan-in
            shift = 0.5 * layer.n_in
            thr_min = float(np.min(thr_q))
            if shift > 0.5 * thr_min:
                warnings.append(f"layer {layer.name}: floor rounding lowers each weight by 0.5 on average; with all "
                                f"{layer.n_in} inputs active that is -{shift:g} against a threshold of "
                                f"{thr_min:.4g}; --rounding nearest has no such bias")
        if zero > 0.5:
            warnings.append(f"layer {layer.name}: {zero:.1%} of weights quantised to 0")
    quant = Quantization(lam=lams, max_mode=max_mode, rounding=rounding, clip_min=clip_min, clip_max=CLIP_MAX,
                         scale=scales, max_abs_weight=used,
                         clipped_fraction=[s.clipped_fraction for s in stats],
                         zero_fraction=[s.zero_fraction for s in stats])
    prov = Provenance(source_file=net.source_file, source_sha256=net.source_sha256,
                      converter_name=converter, converter_version=converter_version())
    model = build_model(
        q_weights, thresholds, env_id=net.env_id, feature_scale=net.feature_scale,
        betas=[np.asarray(layer.beta, dtype=np.float32) for layer in net.layers], biases=biases,
        resets=[layer.reset for layer in net.layers], T_sim=net.T_sim, tick_s=net.tick_s,
        timing_mode=timing_mode or net.timing_mode, reset_delay=net.reset_delay,
        generator=generator or net.generator, clip_max=net.clip_max, quantization=quant, provenance=prov,
        action_labels=net.action_labels, model_name=model_name)
    for k, layer in enumerate(net.layers):
        model.layers[k].meta.name = layer.name
    return model, stats, warnings
