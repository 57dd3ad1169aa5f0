"""NIR bridge: .qsnn -> NIR graph and NIR graph -> .qsnn, with declared conventions.

NIR describes neurons as continuous-time ODEs and has no dt, tick count, reset
mode, encoding, decoding or quantisation scale. This bridge therefore:

* **declares its discrete-time convention** (snnTorch's, forward Euler with step
  ``dt``): a layer with decay beta is a NIR ``LIF``/``LI`` with
  ``tau = dt / (1 - beta)``, ``r = tau / dt``, ``v_leak = 0`` (so one Euler step is
  ``v <- beta v + I``); beta = 1 is ``IF``/``I`` with ``r = 1 / dt``. The default
  ``dt = 1e-4`` is the value snnTorch's exporter and importer hard-code.
* **keeps what NIR cannot express** under the graph's ``metadata["qsnn"]``:
  ``json`` holds the complete .qsnn metadata (quantisation with lambda and scales,
  timing mode, T_sim, tick, reset kinds, reset_delay, encoding with feature
  scales, decoding, task, provenance) plus the convention; a few readable keys
  sit next to it. Import restores all of it, so .qsnn -> NIR -> .qsnn is exact.
* **reports what is lost** for readers that ignore that metadata (every NIR
  reader: NIR calls metadata non-normative) instead of dropping it silently.

Weights are exported in the float domain by default (W_int / scale_k, threshold
and bias likewise), or as the int8 integer-domain arrays with ``weights='integer'``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dsqn_sdk.format.build import build_model
from dsqn_sdk.format.model import Metadata, QSNNModel, Quantization

from .float_network import ConversionError, FloatLayer, FloatNetwork
from .quantize import CONVERTER_NAME, quantize_network

SNNTORCH_DT = 1e-4
"""the dt snnTorch's NIR export and import assume (snntorch/export_nir.py, import_nir.py)"""
BRIDGE_FORMAT = "qsnn-nir-bridge"
BRIDGE_VERSION = 1
READOUT_NEVER_FIRES = 1e30
"""v_threshold given to a readout exported as LIF (for importers without LI/I); it never fires"""
INTEGRATOR_TAU_FACTOR = 1e12
"""readout 'lif' mode: beta = 1 is exported as tau = dt * 1e12 (beta = 1 - 1e-12), as LIF cannot hold tau = inf"""


@dataclass
class NIRExportReport:
    """What an export did and what a reader that ignores metadata['qsnn'] loses."""

    convention: dict[str, Any]
    lost: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return {"convention": self.convention, "lost": list(self.lost)}


@dataclass
class NIRImportReport:
    """What an import took from the file's metadata, from options, or assumed; and what it dropped."""

    restored_from_metadata: bool
    source: dict[str, str] = field(default_factory=dict)
    """field -> 'metadata' | 'option' | 'assumed' | 'graph'"""
    notes: list[str] = field(default_factory=list)
    lost: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return {"restored_from_metadata": self.restored_from_metadata, "source": dict(self.source),
                "notes": list(self.notes), "lost": list(self.lost)}


def convention(dt: float) -> dict[str, Any]:
    return {"name": "snntorch-forward-euler", "dt": float(dt), "tau": "dt / (1 - beta)", "r": "tau / dt",
            "v_leak": 0.0, "step": "v <- (1 - dt/tau) v + (dt/tau) r I  (= beta v + I)",
            "beta_1": "IF / I with r = 1 / dt", "spike": "v > v_threshold (strict)"}


# ----------------------------------------------------------------------------- export
def _per_neuron(value: np.ndarray, n: int) -> np.ndarray:
    return np.broadcast_to(np.asarray(value, dtype=np.float32), (n,)).astype(np.float32).copy()


def export_nir(model: QSNNModel, *, dt: float = SNNTORCH_DT, weights: str = "float", readout: str = "li"):
    """(nir.NIRGraph, NIRExportReport) for ``model``.

    ``weights``: 'float' (W_int / scale, the trained domain) or 'integer' (int8 as stored).
    ``readout``: 'li' (NIR ``LI``, or ``I`` for beta = 1: exact) or 'lif' (a ``LIF`` that never
    fires, for importers such as snnTorch's that read no LI/I node).
    """
    import nir

    if not dt > 0:
        raise ConversionError(f"dt must be > 0, got {dt}")
    if weights not in ("float", "integer"):
        raise ConversionError(f"weights must be 'float' or 'integer', got {weights!r}")
    if readout not in ("li", "lif"):
        raise ConversionError(f"readout must be 'li' or 'lif', got {readout!r}")
    meta = model.metadata
    scales = [float(s) for s in meta.quantization.scale]
    nodes: dict[str, Any] = {"input": nir.Input(input_type={"input": np.array([model.input_size])})}
    edges: list[tuple[str, str]] = []
    prev = "input"
    report = NIRExportReport(convention=convention(dt))
    for k, layer in enumerate(model.layers):
        n = layer.n_out
        div = np.float32(scales[k]) if weights == "float" else np.float32(1.0)
        if weights == "float":
            w = (layer.weight.astype(np.float32) / div).astype(np.float32)
        else:
            w = layer.weight.astype(np.int8).copy()
        fc = f"fc{k}"
        if layer.bias is not None:
            nodes[fc] = nir.Affine(weight=w, bias=(layer.bias / div).astype(np.float32))
        else:
            nodes[fc] = nir.Linear(weight=w)
        beta = _per_neuron(layer.beta, n).astype(np.float64)
        neuron = f"lif{k}" if layer.meta.spiking else "readout"
        if layer.meta.spiking:
            thr = (_per_neuron(layer.threshold, n) / div).astype(np.float32)
            if np.all(beta == 1.0):
                nodes[neuron] = nir.IF(r=np.full(n, 1.0 / dt, np.float32), v_threshold=thr,
                                       v_reset=np.zeros(n, np.float32))
            elif np.any(beta == 1.0):
                raise ConversionError("a layer mixing beta = 1 and beta < 1 neurons has no NIR node", layer=str(k))
            else:
                tau = dt / (1.0 - beta)
                nodes[neuron] = nir.LIF(tau=tau.astype(np.float32), r=(tau / dt).astype(np.float32),
                                        v_leak=np.zeros(n, np.float32), v_threshold=thr,
                                        v_reset=np.zeros(n, np.float32))
        elif readout == "li":
            if np.all(beta == 1.0):
                nodes[neuron] = nir.I(r=np.full(n, 1.0 / dt, np.float32))
            else:
                tau = dt / (1.0 - beta)
                nodes[neuron] = nir.LI(tau=tau.astype(np.float32), r=(tau / dt).astype(np.float32),
                                       v_leak=np.zeros(n, np.float32))
        else:
            one = beta >= 1.0
            tau = np.where(one, dt * INTEGRATOR_TAU_FACTOR, dt / np.where(one, 1.0, 1.0 - beta))
            nodes[neuron] = nir.LIF(tau=tau, r=tau / dt, v_leak=np.zeros(n), v_threshold=np.full(n, READOUT_NEVER_FIRES),
                                    v_reset=np.zeros(n))
            report.lost.append(f"readout exported as a LIF with v_threshold={READOUT_NEVER_FIRES:g} (it never fires) "
                               "for importers without LI/I nodes; the readout potential is that LIF's membrane")
            if np.any(one):
                report.lost.append(f"readout beta = 1 (integrator) exported as tau = dt x {INTEGRATOR_TAU_FACTOR:g} "
                                   "(beta = 1 - 1e-12 in float64, 1.0 in float32), since LIF cannot hold tau = inf")
        edges += [(prev, fc), (fc, neuron)]
        prev = neuron
    nodes["output"] = nir.Output(output_type={"output": np.array([model.output_size])})
    edges.append((prev, "output"))

    resets = [layer.meta.reset for layer in model.layers]
    record = {
        "format": BRIDGE_FORMAT, "version": BRIDGE_VERSION, "convention": convention(dt), "weights_domain": weights,
        "readout_node": readout, "qsnn_metadata": json.loads(meta.model_dump_json(by_alias=True)),
        "feature_scale": [float(v) for v in model.feature_scale],
        "layers": [{"name": layer.meta.name, "reset": layer.meta.reset, "spiking": layer.meta.spiking,
                    "op": layer.meta.op, "op_version": layer.meta.op_version,
                    "beta": np.asarray(layer.beta, np.float64).tolist(),
                    "threshold": np.asarray(layer.threshold, np.float64).tolist() if layer.meta.spiking else None,
                    "bias": None if layer.bias is None else np.asarray(layer.bias, np.float64).tolist()}
                   for layer in model.layers],
    }
    graph_meta = {"qsnn": {
        "json": json.dumps(record, sort_keys=True), "format": BRIDGE_FORMAT, "version": BRIDGE_VERSION,
        "dt": float(dt), "weights_domain": weights, "T_sim": int(meta.timing.T_sim), "tick_s": float(meta.timing.tick_s),
        "timing_mode": meta.timing.mode, "reset": ",".join(resets), "reset_delay": bool(meta.timing.reset_delay),
        "env_id": meta.task.env_id, "generator": meta.encoding.generator,
        "lambda": np.asarray(meta.quantization.lam, dtype=np.float64),
        "scale": np.asarray(scales, dtype=np.float64),
    }}
    graph = nir.NIRGraph(nodes=nodes, edges=edges, metadata=graph_meta)

    subtract = [str(k) for k, r in enumerate(resets) if r == "subtract"]
    if subtract:
        report.lost.append(f"reset 'subtract' (layers {', '.join(subtract)}) has no NIR field: NIR's LIF resets to "
                           "v_reset, exported as 0, so a reader that ignores metadata['qsnn'] runs reset-to-zero")
    report.lost.append(f"reset timing: reset_delay={meta.timing.reset_delay} (snnTorch subtracts one tick after the "
                       "spike when true) has no NIR field")
    if meta.timing.mode == "spinnaker2":
        report.lost.append("timing mode 'spinnaker2' (one tick of delay per projection, T_sim + n_layers ticks) is "
                           "not expressed as NIR Delay nodes")
    report.lost.append(f"T_sim={meta.timing.T_sim} and tick_s={meta.timing.tick_s:g}: NIR has no tick count or "
                       f"tick; the dynamics use dt={dt:g} as declared")
    report.lost.append(f"encoding (signed two-neuron split, {meta.encoding.generator} generator, feature_scale, "
                       f"clip_max={meta.encoding.clip_max:g}) and decoding (argmax of the final readout membrane) "
                       "have no NIR node; NIR's Input holds only a shape")
    report.lost.append("quantisation (lambda, scale per layer, rounding, clipping) is not NIR: "
                       + ("weights are float W_int/scale" if weights == "float" else
                          "weights are the int8 values, thresholds in the integer domain"))
    report.lost.append(f"task ({meta.task.env_id}, action labels) and provenance have no NIR field")
    report.lost = [f"{item} (kept in metadata['qsnn'])" for item in report.lost]
    return graph, report


# ----------------------------------------------------------------------------- import
_LINEAR = ("Linear", "Affine")
_NEURON = ("LIF", "IF", "LI", "I")


def _chain(graph) -> list[tuple[str, str]]:
    """The graph as an ordered list of (linear node, neuron node) pairs; ConversionError otherwise."""
    import nir

    nodes, edges = graph.nodes, list(graph.edges)
    inputs = [k for k, v in nodes.items() if isinstance(v, nir.Input)]
    if len(inputs) != 1:
        raise ConversionError(f"the NIR graph must have exactly one Input node, found {len(inputs)}")
    succ: dict[str, list[str]] = {}
    for a, b in edges:
        succ.setdefault(a, []).append(b)
    order, cur, seen = [], inputs[0], {inputs[0]}
    while True:
        nxt = succ.get(cur, [])
        if len(nxt) != 1:
            if not nxt:
                raise ConversionError(f"NIR node '{cur}' has no outgoing edge; the chain never reaches an Output")
            raise ConversionError(f"NIR node '{cur}' branches to {nxt}; only a feed-forward chain converts")
        cur = nxt[0]
        if cur in seen:
            raise ConversionError(f"NIR node '{cur}' is part of a cycle (a recurrent layer); only feed-forward "
                                  "dense networks convert")
        seen.add(cur)
        node = nodes.get(cur)
        if node is None:
            raise ConversionError(f"edge to unknown NIR node '{cur}'")
        if isinstance(node, nir.Output):
            break
        order.append(cur)
    if len(seen) - 1 != sum(1 for v in nodes.values() if not isinstance(v, nir.Input)):
        extra = sorted(set(nodes) - seen)
        raise ConversionError(f"NIR nodes {extra} are not on the Input -> Output chain")
    pairs = []
    i = 0
    while i < len(order):
        a = nodes[order[i]]
        if type(a).__name__ not in _LINEAR:
            raise ConversionError(f"NIR node '{order[i]}' is {type(a).__name__}; expected Linear or Affine here "
                                  "(supported chain: (Linear|Affine) -> (LIF|IF|LI|I), repeated)")
        if i + 1 >= len(order):
            raise ConversionError(f"NIR node '{order[i]}' ({type(a).__name__}) is not followed by a neuron node")
        b = nodes[order[i + 1]]
        if type(b).__name__ not in _NEURON:
            raise ConversionError(f"NIR node '{order[i + 1]}' is {type(b).__name__}; supported neuron nodes: "
                                  f"{', '.join(_NEURON)}")
        pairs.append((order[i], order[i + 1]))
        i += 2
    return pairs


def _vec(x: Any, n: int) -> np.ndarray:
    return np.broadcast_to(np.asarray(x, dtype=np.float64).reshape(-1) if np.size(x) > 1
                           else np.asarray(x, dtype=np.float64).reshape(()), (n,)).copy()


def _squeeze(v: np.ndarray) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    return np.asarray(v.reshape(-1)[0]) if v.size and np.all(v == v.reshape(-1)[0]) else v


def _bridge_record(graph) -> dict[str, Any] | None:
    meta = getattr(graph, "metadata", None) or {}
    q = meta.get("qsnn") if isinstance(meta, dict) else None
    if not isinstance(q, dict) or "json" not in q:
        return None
    try:
        rec = json.loads(str(q["json"]))
    except ValueError:
        raise ConversionError("metadata['qsnn']['json'] is not valid JSON") from None
    if rec.get("format") != BRIDGE_FORMAT or int(rec.get("version", 0)) > BRIDGE_VERSION:
        raise ConversionError(f"metadata['qsnn'] is {rec.get('format')!r} v{rec.get('version')}; this reader "
                              f"knows {BRIDGE_FORMAT} v{BRIDGE_VERSION}")
    return rec


def import_nir(graph, *, T_sim: int | None = None, tick_s: float | None = None, generator: str | None = None,
               lam: str | float | None = None, max_mode: str | None = None, rounding: str | None = None,
               env_id: str | None = None, feature_scale: list[float] | None = None, dt: float | None = None,
               reset: str | None = None, reset_delay: bool | None = None, timing_mode: str | None = None,
               source_file: str | None = None, source_sha256: str | None = None
               ) -> tuple[QSNNModel, NIRImportReport]:
    """A NIR graph -> (QSNNModel, NIRImportReport).

    With ``metadata['qsnn']`` (written by :func:`export_nir`) everything NIR lacks is
    restored and the integer weights are recovered exactly; options given here
    override it (and are reported). Without it, ``T_sim`` and ``env_id`` are
    required; the rest takes the documented defaults, each listed as 'assumed'
    in the report: dt 1e-4 (snnTorch), reset 'zero' with no delay (NIR's LIF
    resets to v_reset at once, as snnTorch's import_from_nir does), generator
    'regular', feature scale 1, timing 'snntorch', tick 1 ms, lambda 1 per layer.
    """
    rec = _bridge_record(graph)
    report = NIRImportReport(restored_from_metadata=rec is not None)
    qmeta: dict[str, Any] = rec["qsnn_metadata"] if rec else {}

    def pick(name: str, option: Any, from_meta: Any, default: Any, required: bool = False) -> Any:
        if option is not None:
            if from_meta is not None and option != from_meta:
                report.notes.append(f"{name}: option {option!r} overrides {from_meta!r} from metadata['qsnn']")
            report.source[name] = "option"
            return option
        if from_meta is not None:
            report.source[name] = "metadata"
            return from_meta
        if required:
            raise ConversionError(f"the NIR file does not say {name} (NIR has no such field and the file has no "
                                  f"metadata['qsnn']); give it as an option")
        report.source[name] = "assumed"
        return default

    tm, enc, task = qmeta.get("timing", {}), qmeta.get("encoding", {}), qmeta.get("task", {})
    dt = pick("dt", dt, rec["convention"]["dt"] if rec else None, SNNTORCH_DT)
    T_sim = pick("T_sim", T_sim, tm.get("T_sim"), None, required=True)
    env_id = pick("env_id", env_id, task.get("env_id"), None, required=True)
    tick_s = pick("tick_s", tick_s, tm.get("tick_s"), 1e-3)
    timing_mode = pick("timing_mode", timing_mode, tm.get("mode"), "snntorch")
    reset_delay = pick("reset_delay", reset_delay, tm.get("reset_delay"), False)
    generator = pick("generator", generator, enc.get("generator"), "regular")
    layer_meta = rec["layers"] if rec else None

    pairs = _chain(graph)
    nodes = graph.nodes
    weights_domain = rec["weights_domain"] if rec else "float"
    layers: list[FloatLayer] = []
    for k, (lin_key, neu_key) in enumerate(pairs):
        lin, neu = nodes[lin_key], nodes[neu_key]
        readout = k == len(pairs) - 1
        kind = type(neu).__name__
        w = np.asarray(lin.weight, dtype=np.float64)
        if w.ndim != 2:
            raise ConversionError(f"weight has shape {w.shape}; only dense 2-D weights convert", layer=lin_key)
        n = w.shape[0]
        bias = np.asarray(lin.bias, dtype=np.float64).reshape(-1) if type(lin).__name__ == "Affine" else None
        r = _vec(neu.r, n)
        if kind in ("LIF", "LI"):
            tau = _vec(neu.tau, n)
            if not np.allclose(_vec(neu.v_leak, n), 0.0):
                raise ConversionError("v_leak != 0 has no .qsnn equivalent (the membrane decays to 0)", layer=neu_key)
            if not np.all(tau > 0):
                raise ConversionError("tau must be > 0", layer=neu_key)
            beta = np.where(tau >= dt * INTEGRATOR_TAU_FACTOR, 1.0, 1.0 - dt / tau)
            gain = r * dt / tau
        else:  # IF, I: dv/dt = R I
            beta = np.ones(n)
            gain = r * dt
        if np.any(beta < 0):
            raise ConversionError(f"tau < dt ({dt:g}) gives beta < 0 in the declared forward-Euler convention",
                                  layer=neu_key)
        if not np.allclose(gain, 1.0, rtol=1e-5):
            report.notes.append(f"{neu_key}: input gain r*dt/tau = {float(np.mean(gain)):.6g} folded into the "
                                f"weights of {lin_key}")
            w = w * gain[:, None]
            if bias is not None:
                bias = bias * gain
        spiking = not readout
        if readout:
            threshold = np.asarray(1.0)
            layer_reset = "none"
            if kind in ("LIF", "IF") and rec is None:
                report.lost.append(f"readout node '{neu_key}' is {kind}: imported as the non-spiking readout "
                                   f"(Q = final membrane, no reset); its v_threshold and v_reset are dropped")
        else:
            if kind in ("LI", "I"):
                raise ConversionError(f"{kind} node is non-spiking but is not the last layer", layer=neu_key)
            threshold = _squeeze(_vec(neu.v_threshold, n))
            if not np.allclose(_vec(neu.v_reset, n), 0.0):
                raise ConversionError("v_reset != 0 has no .qsnn equivalent (reset 'zero' sets the membrane to 0)",
                                      layer=neu_key)
            meta_reset = layer_meta[k]["reset"] if layer_meta else None
            layer_reset = pick(f"reset[{k}]", reset, meta_reset, "zero")
        name = (layer_meta[k].get("name") if layer_meta else None) or lin_key
        layers.append(FloatLayer(name=name, weight=w, threshold=threshold, beta=_squeeze(beta), reset=layer_reset,
                                 spiking=spiking, bias=bias))
    n_obs = layers[0].n_in // 2
    fs_meta = rec["feature_scale"] if rec else None
    fs = pick("feature_scale", feature_scale, fs_meta, [1.0] * n_obs)
    net = FloatNetwork(layers=layers, env_id=env_id, feature_scale=np.asarray(fs, dtype=np.float64), T_sim=int(T_sim),
                       tick_s=float(tick_s), timing_mode=timing_mode, reset_delay=bool(reset_delay),
                       generator=generator, clip_max=float(enc.get("clip_max", 1.0)),
                       action_labels=task.get("action_labels"), source_file=source_file, source_sha256=source_sha256)
    net.check()  # NaN/inf weights, bad thresholds: refused on every path, the exact-restore one included
    quant_meta = qmeta.get("quantization")
    if quant_meta and lam is None and max_mode is None and rounding is None:
        model = _restore_integer_model(net, rec, weights_domain, report)
        if model is not None:
            return model, report
        report.notes.append("the weights are not integer multiples of 1/scale any more: re-quantised with the "
                            "recorded lambda and max mode")
    q = Quantization.model_validate(quant_meta) if quant_meta else None
    lam_v = pick("lambda", lam, q.lam if q else None, 1.0)
    if weights_domain == "integer" and rec is not None:
        for layer, s in zip(net.layers, rec["qsnn_metadata"]["quantization"]["scale"]):
            layer.weight = layer.weight / s
            layer.threshold = np.asarray(layer.threshold) / s
            if layer.bias is not None:
                layer.bias = layer.bias / s
    model, _stats, warnings = quantize_network(
        net, lam=lam_v, max_mode=pick("max_mode", max_mode, q.max_mode if q else None, "per-layer"),
        rounding=pick("rounding", rounding, q.rounding if q else None, "nearest"), converter=f"{CONVERTER_NAME}.nir")
    report.notes.extend(warnings)
    return model, report


def _close_or(stored: Any, computed: np.ndarray, what: str, report: NIRImportReport) -> np.ndarray:
    """The exact value kept in metadata['qsnn'] when the graph's value still agrees with it, else the graph's."""
    if stored is not None:
        st = np.asarray(stored, dtype=np.float32)
        if st.shape == np.shape(computed) and np.allclose(st, computed, rtol=1e-5, atol=1e-6):
            return st
        report.notes.append(f"{what} in the graph differs from metadata['qsnn']: the graph's value is used")
    return np.asarray(computed, dtype=np.float32)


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


# ----------------------------------------------------------------------------- files
def read_nir(path: str):
    """``nir.read`` with its raw errors turned into ConversionError naming the file."""
    import nir

    try:
        return nir.read(path)
    except FileNotFoundError:
        raise ConversionError(f"{path}: no such file") from None
    except Exception as exc:  # nir raises bare AssertionError/TypeError/KeyError for bad files
        raise ConversionError(f"{path} is not a readable NIR file: {type(exc).__name__}: {exc}") from None


def write_nir_atomic(graph, path: str) -> None:
    """``nir.write`` into memory, then one atomic write (:mod:`dsqn_sdk.atomic_write`): no half-written file,
    and a full disk is one clean error with the old file intact."""
    import nir

    from dsqn_sdk.atomic_write import write_via_buffer

    write_via_buffer(path, lambda buffer: nir.write(buffer, graph))
