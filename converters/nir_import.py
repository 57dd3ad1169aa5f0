"""NIR import: a NIR graph -> a .qsnn model, in the convention of :mod:`dsqn_converters.nir_common`.

A graph written by :func:`dsqn_converters.nir_export.export_nir` carries ``metadata['qsnn']``, from which
everything NIR lacks is restored exactly; any other graph is read with documented defaults, each one
reported (:class:`NIRImportReport`). Files are read safely by :func:`read_nir`
(:mod:`dsqn_converters.nir_reading`).
"""

from __future__ import annotations

import copy
import functools
import json
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from dsqn_sdk.format.build import build_model
from dsqn_sdk.format.model import Metadata, QSNNModel, Quantization
from dsqn_sdk.format.safety import check_json_text

from .float_network import ConversionError, FloatLayer, FloatNetwork
from .nir_common import BRIDGE_FORMAT, BRIDGE_VERSION, INTEGRATOR_TAU_FACTOR, SNNTORCH_DT
from .nir_reading import DEFAULT_TIMEOUT_S, NIRReadError, nir_error, read_nir_file
from .quantize import CONVERTER_NAME, quantize_network

WRITERS = ("rockpool", "spyx")
"""libraries whose own NIR files import_nir reads in their own convention (``writer``); see docs/nir.md"""


@dataclass
class NIRImportReport:
    """What an import took from the file's metadata, from options, or assumed; and what it dropped."""

    restored_from_metadata: bool
    source: dict[str, str] = field(default_factory=dict)
    """field -> 'metadata' | 'option' | 'assumed' | 'graph' | 'writer LIB' (import_nir's ``writer``)"""
    notes: list[str] = field(default_factory=list)
    lost: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return {"restored_from_metadata": self.restored_from_metadata, "source": dict(self.source),
                "notes": list(self.notes), "lost": list(self.lost)}


_LINEAR = ("Linear", "Affine")
_NEURON = ("LIF", "IF", "LI", "I")


def _chain(graph) -> list[tuple[str, str]]:
    """The graph as an ordered list of (linear node, neuron node) pairs; ConversionError otherwise."""
    import nir

    nodes, edges = graph.nodes, list(graph.edges)
    inputs = [k for k, v in nodes.items() if isinstance(v, nir.Input)]
    if len(inputs) != 1:
        raise nir_error("NIR-E104", f"the NIR graph must have exactly one Input node, found {len(inputs)}")
    succ: dict[str, list[str]] = {}
    for a, b in edges:
        succ.setdefault(a, []).append(b)
    order, cur, seen = [], inputs[0], {inputs[0]}
    while True:
        nxt = succ.get(cur, [])
        if len(nxt) != 1:
            if not nxt:
                raise nir_error("NIR-E104", "no outgoing edge; the chain never reaches an Output", layer=cur)
            raise nir_error("NIR-E104", f"branches to {nxt}; only a feed-forward chain converts", layer=cur)
        cur = nxt[0]
        if cur in seen:
            raise nir_error("NIR-E104", "a recurrent edge closes a cycle here; only feed-forward dense networks "
                                "convert", layer=cur)
        seen.add(cur)
        node = nodes.get(cur)
        if node is None:
            raise nir_error("NIR-E104", "an edge leads to this node, which the graph does not define", layer=cur)
        if isinstance(node, nir.Output):
            break
        order.append(cur)
    if len(seen) - 1 != sum(1 for v in nodes.values() if not isinstance(v, nir.Input)):
        extra = sorted(set(nodes) - seen)
        raise nir_error("NIR-E104", f"NIR nodes {extra} are not on the Input -> Output chain")
    pairs = []
    i = 0
    while i < len(order):
        a = nodes[order[i]]
        if type(a).__name__ not in _LINEAR:
            raise nir_error("NIR-E103", f"unsupported node type {type(a).__name__} here; expected Linear or Affine "
                                "(supported chain: (Linear|Affine) -> (LIF|IF|LI|I), repeated)", layer=order[i])
        if i + 1 >= len(order):
            raise nir_error("NIR-E103", f"{type(a).__name__} is not followed by a neuron node", layer=order[i])
        b = nodes[order[i + 1]]
        if type(b).__name__ not in _NEURON:
            raise nir_error("NIR-E103", f"unsupported node type {type(b).__name__}; supported neuron nodes: "
                                f"{', '.join(_NEURON)}", layer=order[i + 1])
        pairs.append((order[i], order[i + 1]))
        i += 2
    return pairs


def _vec(x: Any, n: int) -> np.ndarray:
    return np.broadcast_to(np.asarray(x, dtype=np.float64).reshape(-1) if np.size(x) > 1
                           else np.asarray(x, dtype=np.float64).reshape(()), (n,)).copy()


def _numeric(value: Any, node: str, name: str) -> np.ndarray:
    try:
        return np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise nir_error("NIR-E106", f"{name} is not numeric", layer=node) from None


def _finite_array(value: Any, node: str, name: str) -> np.ndarray:
    arr = _numeric(value, node, name)
    if not np.all(np.isfinite(arr)):
        raise nir_error("NIR-E106", f"{name} holds NaN or infinite values", layer=node)
    return arr


def _finite_vec(value: Any, n: int, node: str, name: str) -> np.ndarray:
    return _vec(_finite_array(value, node, name), n)


def _param_size(node: Any, name: str) -> int | None:
    value = getattr(node, name, None)
    return None if value is None else int(np.asarray(value).size)  # np.size misreads a torch tensor's .size


def _check_shapes(graph, pairs: list[tuple[str, str]]) -> None:
    """Shapes chain from Input to Output; nir's own type check is off (files of other libraries fail it)."""
    import nir

    nodes = graph.nodes
    inp = next(v for v in nodes.values() if isinstance(v, nir.Input))
    out = next((v for v in nodes.values() if isinstance(v, nir.Output)), None)
    width = int(np.prod(np.asarray(inp.input_type.get("input", []), dtype=np.int64).reshape(-1))) or None
    for lin_key, neu_key in pairs:
        w = np.asarray(nodes[lin_key].weight)
        if w.ndim != 2 or 0 in w.shape:
            raise nir_error("NIR-E105", f"weight has shape {w.shape}; only dense 2-D weights convert", layer=lin_key)
        n_out, n_in = w.shape
        if width is not None and n_in != width:
            raise nir_error("NIR-E105", f"weight has {n_in} inputs but the layer before gives {width}", layer=lin_key)
        bias_n = _param_size(nodes[lin_key], "bias")
        if bias_n is not None and bias_n != n_out:
            raise nir_error("NIR-E105", f"bias has {bias_n} entries for {n_out} outputs", layer=lin_key)
        for name in ("tau", "r", "v_leak", "v_threshold", "v_reset"):
            size = _param_size(nodes[neu_key], name)
            if size is not None and size not in (1, n_out):
                raise nir_error("NIR-E105", f"{name} has {size} entries; {lin_key} gives {n_out} neurons",
                                layer=neu_key)
        width = n_out
    if out is not None:
        shape = np.asarray(out.output_type.get("output", []), dtype=np.int64).reshape(-1)
        if shape.size and int(np.prod(shape)) != width:
            raise nir_error("NIR-E105", f"Output shape {shape.tolist()} does not match the last layer's {width} "
                            "neurons")


def _decay_and_gain(neu: Any, key: str, n: int, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(beta, input gain) per neuron of a LIF/LI/IF/I node in the forward-Euler convention at step dt."""
    kind = type(neu).__name__
    r = _vec(_numeric(neu.r, key, "r"), n)
    if kind in ("LIF", "LI"):
        tau = _vec(_numeric(neu.tau, key, "tau"), n)
        if np.any(np.isnan(tau)) or np.any(np.isnan(r)):
            raise nir_error("NIR-E106", "tau or r is NaN", layer=key)
        if not np.allclose(_finite_vec(neu.v_leak, n, key, "v_leak"), 0.0):
            raise nir_error("NIR-E106", "v_leak != 0 has no .qsnn equivalent (the membrane decays to 0)", layer=key)
        if not np.all(tau > 0):
            raise nir_error("NIR-E106", "tau must be > 0", layer=key)
        if np.any(np.isinf(tau)) or np.any(np.isinf(r)):
            raise nir_error("NIR-E106", "infinite tau or r (a beta = 1 neuron exported as tau = r = inf, as snnTorch "
                            "does): the input gain r*dt/tau is undefined; write it as an I/IF node, or as a finite "
                            f"tau = dt x {INTEGRATOR_TAU_FACTOR:g} with r = tau / dt", layer=key)
        beta = np.where(tau >= dt * INTEGRATOR_TAU_FACTOR, 1.0, 1.0 - dt / tau)
        gain = r * dt / tau
    else:  # IF, I: dv/dt = R I
        if not np.all(np.isfinite(r)):
            raise nir_error("NIR-E106", "r is NaN or infinite: the input gain r*dt is undefined", layer=key)
        beta = np.ones(n)
        gain = r * dt
    if np.any(beta < 0):
        raise nir_error("NIR-E106", f"tau < dt ({dt:g}) gives beta < 0 in the declared forward-Euler convention",
                        layer=key)
    if not np.all(np.isfinite(gain)) or np.any(gain == 0):
        raise nir_error("NIR-E106", f"input gain r*dt/tau is {float(np.min(gain)):g} (r or tau out of range)",
                        layer=key)
    return beta, gain


def _squeeze(v: np.ndarray) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    return np.asarray(v.reshape(-1)[0]) if v.size and np.all(v == v.reshape(-1)[0]) else v


class _BridgeLayer(BaseModel):
    model_config = ConfigDict(extra="forbid")

    name: str | None = None
    reset: Literal["subtract", "zero", "none"]
    spiking: bool
    op: str
    op_version: int
    beta: float | list[float]
    threshold: float | list[float] | None = None
    bias: list[float] | None = None


class _BridgeRecord(BaseModel):
    """The JSON record nir_export.export_nir writes under metadata['qsnn']['json'], validated before any use."""

    model_config = ConfigDict(extra="forbid")

    format: Literal["qsnn-nir-bridge"]
    version: int = Field(ge=1, le=BRIDGE_VERSION)
    convention: dict[str, Any]
    weights_domain: Literal["float", "integer"]
    readout_node: Literal["li", "lif"]
    portable: bool = False
    qsnn_metadata: Metadata
    feature_scale: list[float]
    layers: list[_BridgeLayer]


def _record_issues(exc: ValidationError) -> NIRReadError:
    """The first validation error of metadata['qsnn'] as a one-line QSNN-E012/E013 error, as .qsnn files get."""
    err = exc.errors()[0]
    where = ".".join(str(p) for p in err["loc"])
    code = "QSNN-E012" if err["type"] == "missing" else "QSNN-E013"
    found = "" if err["type"] == "missing" else f" (found {str(err.get('input'))[:60]!r})"
    more = f" (+{exc.error_count() - 1} more)" if exc.error_count() > 1 else ""
    return NIRReadError(code, f"metadata['qsnn'] record at {where}: {err['msg']}{found}{more}")


def _bridge_record(graph) -> dict[str, Any] | None:
    meta = getattr(graph, "metadata", None) or {}
    q = meta.get("qsnn") if isinstance(meta, dict) else None
    if not isinstance(q, dict) or "json" not in q:
        return None
    text = str(q["json"])
    too_big = check_json_text(text, "metadata['qsnn']['json']")  # size and nesting, before parsing
    if too_big is not None:
        raise NIRReadError(too_big.code, f"{too_big.path}: {too_big.message}")
    try:
        rec = json.loads(text)
    except (ValueError, RecursionError):
        raise nir_error("NIR-E107", "metadata['qsnn']['json'] is not valid JSON") from None
    if not isinstance(rec, dict):
        raise nir_error("NIR-E107", "metadata['qsnn']['json'] is not a JSON object")
    if rec.get("format") != BRIDGE_FORMAT or not isinstance(rec.get("version"), int) \
            or rec["version"] > BRIDGE_VERSION:
        raise nir_error("NIR-E107", f"metadata['qsnn'] is {str(rec.get('format'))[:40]!r} "
                        f"v{str(rec.get('version'))[:10]}; this reader knows {BRIDGE_FORMAT} v{BRIDGE_VERSION}")
    try:
        checked = _BridgeRecord.model_validate(rec)
    except ValidationError as exc:
        raise _record_issues(exc) from None
    dt = checked.convention.get("dt")
    if not isinstance(dt, (int, float)) or not np.isfinite(dt) or dt <= 0:
        raise NIRReadError("QSNN-E013", f"metadata['qsnn'] record at convention.dt: must be a number > 0 "
                           f"(found {str(dt)[:40]!r})")
    return rec


def _checked_import(convert):
    """Wrap the conversion: unexpected value errors become NIR-E106, and the result is validated as a .qsnn."""

    @functools.wraps(convert)
    def wrapper(graph, **options) -> tuple[QSNNModel, NIRImportReport]:
        from dsqn_sdk.format.errors import QSNNFormatError
        from dsqn_sdk.format.validate import validate_model

        try:
            model, report = convert(graph, **options)
        except (ConversionError, QSNNFormatError):
            raise
        except (TypeError, ValueError, KeyError, IndexError, AttributeError, ValidationError) as exc:
            raise nir_error("NIR-E106", f"a value the graph or metadata['qsnn'] holds cannot be converted: "
                            f"{type(exc).__name__}: {' '.join(str(exc).split())[:160]}") from None
        problems = validate_model(model, verify_hash=False)
        if problems:
            raise QSNNFormatError(problems, "the imported model")
        return model, report

    return wrapper


@_checked_import
def import_nir(graph, *, T_sim: int | None = None, tick_s: float | None = None, generator: str | None = None,
               lam: str | float | None = None, max_mode: str | None = None, rounding: str | None = None,
               env_id: str | None = None, feature_scale: list[float] | None = None, dt: float | None = None,
               reset: str | None = None, reset_delay: bool | None = None, timing_mode: str | None = None,
               source_file: str | None = None, source_sha256: str | None = None, fires_on: str | None = None,
               writer: str | None = None) -> tuple[QSNNModel, NIRImportReport]:
    """A NIR graph -> (QSNNModel, NIRImportReport).

    With ``metadata['qsnn']`` (written by :func:`dsqn_converters.nir_export.export_nir`) everything NIR lacks is
    restored and the integer weights are recovered exactly; options given here
    override it (and are reported). Without it, ``T_sim`` and ``env_id`` are
    required; the rest takes the documented defaults, each listed as 'assumed'
    in the report: dt 1e-4 (snnTorch), reset 'zero' with no delay (NIR's LIF
    resets to v_reset at once, as snnTorch's import_from_nir does), generator
    'regular', feature scale 1, timing 'snntorch', tick 1 ms, lambda 1 per layer.

    ``fires_on='>='`` reads a graph from a library that fires on ``v >= threshold``
    (spikingjelly) where NIR says ``>``: thresholds go one float32 step down (default ``>``).
    ``writer='rockpool'`` reads a file from rockpool's ``to_nir`` as rockpool computes it
    (:mod:`dsqn_converters.nir_rockpool`): its exact decay at the dt its ``r`` implies (or
    ``dt``, which must match), and unless given otherwise reset 'subtract', fires on ``>=``,
    timing 'spinnaker2'. ``writer='spyx'`` reads a file from spyx's ``to_nir``
    (:mod:`dsqn_converters.nir_spyx`): decay ``r`` at the dt ``tau (1 - r)`` gives, input unscaled,
    and unless given otherwise reset 'subtract' with the reset delay.
    Every failure is one line with a code (NIRReadError, or QSNNFormatError when the
    result breaks a .qsnn rule).
    """
    if fires_on not in (None, ">", ">="):
        raise ConversionError(f"fires_on must be '>' (NIR) or '>=', got {fires_on!r}")
    if writer not in (None, *WRITERS):
        raise ConversionError(f"writer must be one of {', '.join(WRITERS)}, got {writer!r}")
    rec = _bridge_record(graph)
    report = NIRImportReport(restored_from_metadata=rec is not None)
    qmeta: dict[str, Any] = rec["qsnn_metadata"] if rec else {}
    graph, dt, reading = _read_as_writer(graph, writer, dt, report)
    settings = _Settings(report, reading, writer)
    tm, enc, task = qmeta.get("timing", {}), qmeta.get("encoding", {}), qmeta.get("task", {})
    if writer is None:  # a writer's reading has set dt
        dt = settings.choose("dt", dt, rec["convention"]["dt"] if rec else None, SNNTORCH_DT)
    T_sim = settings.choose("T_sim", T_sim, tm.get("T_sim"), None, required=True)
    env_id = settings.choose("env_id", env_id, task.get("env_id"), None, required=True)
    tick_s = settings.choose("tick_s", tick_s, tm.get("tick_s"), 1e-3)
    timing_mode = settings.choose("timing_mode", timing_mode, tm.get("mode"), "snntorch")
    reset_delay = settings.choose("reset_delay", reset_delay, tm.get("reset_delay"), False)
    if fires_on is None and "fires_on" in reading:
        report.source["fires_on"] = f"writer {writer}"
    fires_on = fires_on or reading.get("fires_on", ">")
    generator = settings.choose("generator", generator, enc.get("generator"), "regular")
    layers = _float_layers(graph, rec, dt, fires_on, reset, settings)
    _note_writer_reading(layers, timing_mode, settings)
    fs = settings.choose("feature_scale", feature_scale, rec["feature_scale"] if rec else None,
                         [1.0] * (layers[0].n_in // 2))
    net = FloatNetwork(layers=layers, env_id=env_id, feature_scale=np.asarray(fs, dtype=np.float64), T_sim=int(T_sim),
                       tick_s=float(tick_s), timing_mode=timing_mode, reset_delay=bool(reset_delay),
                       generator=generator, clip_max=float(enc.get("clip_max", 1.0)),
                       action_labels=task.get("action_labels"), source_file=source_file, source_sha256=source_sha256)
    return _quantised_import(net, rec, lam, max_mode, rounding, settings), report


@dataclass
class _Settings:
    """Chooses each import setting from an option, metadata['qsnn'], the writer's reading or a default, and
    records in the report where it came from."""

    report: NIRImportReport
    reading: dict[str, Any]
    writer: str | None

    def choose(self, name: str, option: Any, from_meta: Any, default: Any, required: bool = False) -> Any:
        report = self.report
        if option is not None:
            if from_meta is not None and option != from_meta:
                report.notes.append(f"{name}: option {option!r} overrides {from_meta!r} from metadata['qsnn']")
            report.source[name] = "option"
            return option
        if from_meta is not None:
            report.source[name] = "metadata"
            return from_meta
        by_writer = self.reading.get(name.split("[")[0])
        if by_writer is not None:
            report.source[name] = f"writer {self.writer}"
            return by_writer
        if required:
            raise nir_error("NIR-E108", f"the NIR file does not say {name} (NIR has no such field and the file has "
                            "no metadata['qsnn']); give it as an option")
        report.source[name] = "assumed"
        return default


def _float_layers(graph, rec: dict[str, Any] | None, dt: float, fires_on: str, reset: str | None,
                  settings: _Settings) -> list[FloatLayer]:
    """The float layers of the graph's Linear/Affine -> neuron chain (the last one the readout)."""
    pairs = _chain(graph)
    _check_shapes(graph, pairs)
    layer_meta = rec["layers"] if rec else None
    if layer_meta is not None and len(layer_meta) != len(pairs):
        raise NIRReadError("QSNN-E026", f"metadata['qsnn'] record lists {len(layer_meta)} layers, the graph has "
                           f"{len(pairs)}")
    layers = []
    for k, (lin_key, neu_key) in enumerate(pairs):
        layer = _float_layer(graph, lin_key, neu_key, k, readout=k == len(pairs) - 1, dt=dt, fires_on=fires_on,
                             reset=reset, meta=layer_meta[k] if layer_meta else None, settings=settings)
        layers.append(layer)
    return layers


def _float_layer(graph, lin_key: str, neu_key: str, k: int, *, readout: bool, dt: float, fires_on: str,
                 reset: str | None, meta: dict[str, Any] | None, settings: _Settings) -> FloatLayer:
    """Layer k from its synapse node ``lin_key`` and neuron node ``neu_key``; the neuron's input gain is
    folded into the weights, and ``meta`` is the layer's record in metadata['qsnn'] (None without one)."""
    report = settings.report
    lin, neu = graph.nodes[lin_key], graph.nodes[neu_key]
    kind = type(neu).__name__
    w = _finite_array(lin.weight, lin_key, "weight")
    n = w.shape[0]
    bias = _finite_array(lin.bias, lin_key, "bias").reshape(-1) if type(lin).__name__ == "Affine" else None
    beta, gain = _decay_and_gain(neu, neu_key, n, dt)
    if not np.allclose(gain, 1.0, rtol=1e-5):
        report.notes.append(f"{neu_key}: input gain r*dt/tau = {float(np.mean(gain)):.6g} folded into the "
                            f"weights of {lin_key}")
        w = w * gain[:, None]
        if bias is not None:
            bias = bias * gain
    name = (meta.get("name") if meta else None) or lin_key
    if readout:
        if kind in ("LIF", "IF") and not report.restored_from_metadata:
            report.lost.append(f"readout node '{neu_key}' is {kind}: imported as the non-spiking readout "
                               f"(Q = final membrane, no reset); its v_threshold and v_reset are dropped")
        return FloatLayer(name=name, weight=w, threshold=np.asarray(1.0), beta=_squeeze(beta), reset="none",
                          spiking=False, bias=bias)
    if kind in ("LI", "I"):
        raise nir_error("NIR-E103", f"{kind} node is non-spiking but is not the last layer", layer=neu_key)
    threshold = _finite_vec(neu.v_threshold, n, neu_key, "v_threshold")
    if fires_on == ">=":  # the writer fires on v >= threshold: the same spikes as v > (threshold - 1 step)
        threshold = np.nextafter(threshold.astype(np.float32), np.float32(-np.inf)).astype(np.float64)
    if not np.allclose(_finite_vec(neu.v_reset, n, neu_key, "v_reset"), 0.0):
        raise nir_error("NIR-E106", "v_reset != 0 has no .qsnn equivalent (reset 'zero' sets the membrane "
                        "to 0)", layer=neu_key)
    layer_reset = settings.choose(f"reset[{k}]", reset, meta["reset"] if meta else None, "zero")
    return FloatLayer(name=name, weight=w, threshold=_squeeze(threshold), beta=_squeeze(beta), reset=layer_reset,
                      spiking=True, bias=bias)


def _note_writer_reading(layers: list[FloatLayer], timing_mode: str, settings: _Settings) -> None:
    """Report the settings the writer's reading gave, and what the spinnaker2 timing changes for it."""
    writer, report = settings.writer, settings.report
    by_writer = sorted({k.split("[")[0] for k, v in report.source.items() if v == f"writer {writer}"})
    if by_writer:
        report.notes.append(f"{writer}'s reading: " + ", ".join(f"{k} {settings.reading[k]}" for k in by_writer))
    if writer is not None and timing_mode == "spinnaker2" and any(layer.bias is not None for layer in layers):
        report.lost.append(f"biases: the spinnaker2 timing adds them in the leading ticks too, {writer} does not "
                           "(outputs differ from it)")


def _quantised_import(net: FloatNetwork, rec: dict[str, Any] | None, lam: str | float | None, max_mode: str | None,
                      rounding: str | None, settings: _Settings) -> QSNNModel:
    """The .qsnn model of an imported float network: the exact integer model recorded in metadata['qsnn'] when
    the graph still holds it and no quantisation option is given, else ``net`` quantised."""
    report = settings.report
    quant_meta = rec["qsnn_metadata"].get("quantization") if rec else None
    if quant_meta and lam is None and max_mode is None and rounding is None:
        model = _restore_integer_model(net, rec, rec["weights_domain"], report)
        if model is not None:
            _refuse_invalid(model)  # NaN/inf values, bad T_sim ...: refused on the exact-restore path too
            return model
        report.notes.append("the weights are not integer multiples of 1/scale any more: re-quantised with the "
                            "recorded lambda and max mode")
    net.check()  # NaN/inf weights, bad thresholds
    q = Quantization.model_validate(quant_meta) if quant_meta else None
    lam_v = settings.choose("lambda", lam, q.lam if q else None, 1.0)
    if rec is not None and rec["weights_domain"] == "integer":
        for layer, s in zip(net.layers, rec["qsnn_metadata"]["quantization"]["scale"]):
            layer.weight = layer.weight / s
            layer.threshold = np.asarray(layer.threshold) / s
            if layer.bias is not None:
                layer.bias = layer.bias / s
    model, _stats, warnings = quantize_network(
        net, lam=lam_v, max_mode=settings.choose("max_mode", max_mode, q.max_mode if q else None, "per-layer"),
        rounding=settings.choose("rounding", rounding, q.rounding if q else None, "nearest"),
        converter=f"{CONVERTER_NAME}.nir")
    report.notes.extend(warnings)
    return model


def _read_as_writer(graph, writer: str | None, dt: float | None,
                    report: NIRImportReport) -> tuple[Any, float | None, dict[str, Any]]:
    """(graph, dt, the writer's defaults) for a file ``writer`` wrote in its own convention (a rewritten copy)."""
    if writer is None:
        return graph, dt, {}
    from . import nir_rockpool, nir_spyx

    read_graph, reading = {"rockpool": (nir_rockpool.read_rockpool_graph, nir_rockpool.READING),
                           "spyx": (nir_spyx.read_spyx_graph, nir_spyx.READING)}[writer]
    graph = copy.deepcopy(graph)
    report.source["dt"] = "option" if dt is not None else "graph"
    dt, notes = read_graph(graph, dt)
    report.notes.extend(notes)
    return graph, dt, reading


def _close_or(stored: Any, computed: np.ndarray, what: str, report: NIRImportReport) -> np.ndarray:
    """The exact value kept in metadata['qsnn'] when the graph's value still agrees with it, else the graph's."""
    if stored is not None:
        st = np.asarray(stored, dtype=np.float32)
        if st.shape == np.shape(computed) and np.allclose(st, computed, rtol=1e-5, atol=1e-6):
            return st
        report.notes.append(f"{what} in the graph differs from metadata['qsnn']: the graph's value is used")
    return np.asarray(computed, dtype=np.float32)


def _refuse_invalid(model: QSNNModel) -> None:
    """NIRReadError with the .qsnn code of the first problem of a restored model (the record's values)."""
    from dsqn_sdk.format.validate import validate_model

    issues = validate_model(model, verify_hash=False)
    if issues:
        first = issues[0]
        raise NIRReadError(first.code, f"metadata['qsnn'] record: at {first.path}: {first.message}")


def _restore_integer_model(net: FloatNetwork, rec: dict[str, Any], weights_domain: str,
                           report: NIRImportReport) -> QSNNModel | None:
    """Rebuild the exported model exactly (int weights, thresholds, metadata) or None if the weights changed."""
    meta = Metadata.model_validate(rec["qsnn_metadata"])
    scales = [float(s) for s in meta.quantization.scale]
    if len(scales) != len(net.layers) or len(rec["layers"]) != len(net.layers):
        return None
    ints, thresholds, biases, betas = [], [], [], []
    for k, (layer, s, lm) in enumerate(zip(net.layers, scales, rec["layers"])):
        f = np.float32(1.0) if weights_domain == "integer" else np.float32(s)
        x = layer.weight.astype(np.float32) * f
        q = np.rint(x)
        if np.max(np.abs(x - q), initial=0.0) > 1e-3 or q.min(initial=0) < -128 or q.max(initial=0) > 127:
            return None
        ints.append(q.astype(np.int8))
        if layer.spiking:
            thresholds.append(_close_or(lm.get("threshold"), np.asarray(layer.threshold, np.float32) * f,
                                        f"layer {k} threshold", report))
        biases.append(None if layer.bias is None else
                      _close_or(lm.get("bias"), layer.bias.astype(np.float32) * f, f"layer {k} bias", report))
        betas.append(_close_or(lm.get("beta"), np.asarray(layer.beta, np.float32), f"layer {k} beta", report))
    model = build_model(
        ints, thresholds, env_id=net.env_id, feature_scale=net.feature_scale, betas=betas, biases=biases,
        resets=[layer.reset for layer in net.layers], T_sim=net.T_sim, tick_s=net.tick_s,
        timing_mode=net.timing_mode, reset_delay=net.reset_delay, generator=net.generator, clip_max=net.clip_max,
        quantization=meta.quantization, provenance=meta.provenance.model_copy(deep=True),
        action_labels=net.action_labels, control_interval_s=meta.task.control_interval_s,
        model_name=meta.root.model_name)
    model.metadata.root.model_version = meta.root.model_version
    model.metadata.encoding = model.metadata.encoding.model_copy(update={"seed_rule": meta.encoding.seed_rule})
    model.metadata.decoding = meta.decoding
    for layer_q, lm in zip(model.layers, rec["layers"]):
        layer_q.meta.name = lm.get("name")
    report.notes.append("integer weights, thresholds and all .qsnn metadata restored from metadata['qsnn']")
    return model



def read_nir(path: str, *, timeout_s: float | None = DEFAULT_TIMEOUT_S):
    """The NIR graph in ``path``, read safely (container scan, then a time-limited child process).

    See :mod:`dsqn_converters.nir_reading`; every failure is a NIRReadError with a code.
    """
    return read_nir_file(path, timeout_s=timeout_s)
