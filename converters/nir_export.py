"""NIR export: a .qsnn model -> a NIR graph, in the convention of :mod:`dsqn_converters.nir_common`.

Weights are exported in the float domain by default (W_int / scale_k, threshold
and bias likewise), or as the int8 integer-domain arrays with ``weights='integer'``.
What a reader that ignores ``metadata['qsnn']`` loses is reported (:class:`NIRExportReport`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dsqn_sdk.format.model import QSNNModel

from .float_network import ConversionError
from .nir_common import BRIDGE_FORMAT, BRIDGE_VERSION, INTEGRATOR_TAU_FACTOR, SNNTORCH_DT, convention

READOUT_NEVER_FIRES = 1e30
"""v_threshold given to a readout exported as LIF (for importers without LI/I); it never fires"""


@dataclass
class NIRExportReport:
    """What an export did and what a reader that ignores metadata['qsnn'] loses."""

    convention: dict[str, Any]
    lost: list[str] = field(default_factory=list)
    corrections: list[str] = field(default_factory=list)
    """reader-specific changes applied to the graph (export_nir's ``reader``)"""

    def to_dict(self) -> dict[str, Any]:
        return {"convention": self.convention, "lost": list(self.lost), "corrections": list(self.corrections)}



def _per_neuron(value: np.ndarray, n: int) -> np.ndarray:
    return np.broadcast_to(np.asarray(value, dtype=np.float32), (n,)).astype(np.float32).copy()


READERS = ("snntorch", "spikingjelly", "norse", "spyx", "rockpool")
"""libraries with a reader-specific correction (export_nir's ``reader``); see docs/nir.md"""


def _spyx_problems(model: QSNNModel) -> list[str]:
    """spyx reads every LIF as snnTorch's subtract reset with the one-tick reset delay, whatever v_reset says."""
    problems = []
    zero = [str(k) for k, layer in enumerate(model.layers) if layer.meta.reset == "zero"]
    if zero:
        problems.append(f"reset 'zero' (layers {', '.join(zero)}): spyx always subtracts the threshold")
    if not model.metadata.timing.reset_delay:
        problems.append("reset_delay=False: spyx resets from the previous tick's membrane (reset_delay=True)")
    if model.metadata.timing.mode == "spinnaker2":
        problems.append("timing mode 'spinnaker2' has no NIR reading")
    return problems


def portability_problems(model: QSNNModel, reader: str | None = None) -> list[str]:
    """What in ``model`` the NIR readers do not share (empty: the model exports portably).

    snnTorch, spikingjelly and norse run NIR's LIF as reset-to-zero at once, one tick per
    step, with one threshold and one decay per layer. ``reader='spyx'``: what spyx cannot
    run (it reads every LIF as subtract reset with a one-tick delay); ``reader='rockpool'``:
    what rockpool cannot (it runs the spinnaker2 timing's subtract-reset neuron).
    """
    if reader == "spyx":
        return _spyx_problems(model)
    if reader == "rockpool":
        from .nir_rockpool import rockpool_problems

        return rockpool_problems(model)
    problems = []
    subtract = [str(k) for k, layer in enumerate(model.layers) if layer.meta.reset == "subtract"]
    if subtract:
        problems.append(f"reset 'subtract' (layers {', '.join(subtract)}): NIR's LIF resets to v_reset")
    if model.metadata.timing.reset_delay:
        problems.append("reset_delay=True (the reset lands one tick after the spike): NIR resets at once")
    if model.metadata.timing.mode == "spinnaker2":
        problems.append("timing mode 'spinnaker2' (one tick of delay per projection) has no NIR reading")
    for k, layer in enumerate(model.layers):
        for name, value in (("beta", layer.beta), ("threshold", layer.threshold if layer.meta.spiking else None)):
            if value is not None and np.unique(np.asarray(value)).size > 1:
                problems.append(f"layer {k}: per-neuron {name} (snnTorch's and spikingjelly's readers take one "
                                "value per layer)")
    return problems


def export_nir(model: QSNNModel, *, dt: float = SNNTORCH_DT, weights: str = "float", readout: str = "li",
               portable: bool = False, reader: str | None = None):
    """(nir.NIRGraph, NIRExportReport) for ``model``.

    ``weights``: 'float' (W_int / scale, the trained domain) or 'integer' (int8 as stored).
    ``readout``: 'li' (NIR ``LI``, or ``I`` for beta = 1: exact) or 'lif' (a ``LIF`` that never
    fires, for importers such as snnTorch's that read no LI/I node).
    ``portable``: write only what every tested NIR reader runs the same (float weights, LIF
    readout, beta = 1 as a LIF with a huge tau); refuse a model that needs more
    (:func:`portability_problems`) with a ConversionError naming each problem.
    ``reader``: one of :data:`READERS` (implies ``portable``): also apply that library's
    documented correction (norse: the input gain r folded into the weights, since it ignores
    ``r``; spikingjelly: thresholds one float32 step up, since it fires on ``>=``; rockpool:
    every LIF as a CubaLIF its from_nir reads, see :mod:`dsqn_converters.nir_rockpool`).
    """
    import nir

    _check_export_options(dt, weights, readout, reader)
    portable = portable or reader is not None
    if portable:
        _refuse_unportable(model, reader)
        weights, readout = "float", "lif"
    scales = [float(s) for s in model.metadata.quantization.scale]
    nodes: dict[str, Any] = {"input": nir.Input(input_type={"input": np.array([model.input_size])})}
    edges: list[tuple[str, str]] = []
    prev = "input"
    report = NIRExportReport(convention=convention(dt))
    for k, layer in enumerate(model.layers):
        scale = np.float32(scales[k]) if weights == "float" else np.float32(1.0)
        synapse, neuron = f"fc{k}", f"lif{k}" if layer.meta.spiking else "readout"
        nodes[synapse] = _synapse_node(layer, weights, scale)
        if layer.meta.spiking:
            nodes[neuron] = _spiking_node(layer, k, dt, scale, portable)
        else:
            nodes[neuron] = _readout_node(layer, dt, readout, report)
        edges += [(prev, synapse), (synapse, neuron)]
        prev = neuron
    nodes["output"] = nir.Output(output_type={"output": np.array([model.output_size])})
    edges.append((prev, "output"))
    graph = nir.NIRGraph(nodes=nodes, edges=edges,
                         metadata={"qsnn": _bridge_metadata(model, dt, weights, readout, portable)})
    if reader is not None:
        report.corrections = _apply_reader_correction(graph, reader, dt)
    report.lost += _export_losses(model, dt, weights)
    report.lost = [f"{item} (kept in metadata['qsnn'])" for item in report.lost]
    return graph, report


def _check_export_options(dt: float, weights: str, readout: str, reader: str | None) -> None:
    if not dt > 0:
        raise ConversionError(f"dt must be > 0, got {dt}")
    if weights not in ("float", "integer"):
        raise ConversionError(f"weights must be 'float' or 'integer', got {weights!r}")
    if readout not in ("li", "lif"):
        raise ConversionError(f"readout must be 'li' or 'lif', got {readout!r}")
    if reader is not None and reader not in READERS:
        raise ConversionError(f"reader must be one of {', '.join(READERS)}, got {reader!r}")


def _refuse_unportable(model: QSNNModel, reader: str | None) -> None:
    """A ConversionError naming every :func:`portability_problems` of ``model`` and how to avoid them."""
    problems = portability_problems(model, reader)
    if problems:
        fix = _PORTABLE_FIX.get(reader, "convert the checkpoint with qsnn convert --reset zero "
                                "--no-reset-delay --timing snntorch")
        raise ConversionError(f"not portable to {reader or 'NIR readers'}: {'; '.join(problems)}. To fix, "
                              f"{fix}, or export without --portable (the loss is then reported)")


def _synapse_node(layer, weights: str, scale: np.float32):
    """The layer's NIR ``Linear`` (``Affine`` with a bias): weights and bias divided by ``scale``."""
    import nir

    if weights == "float":
        w = (layer.weight.astype(np.float32) / scale).astype(np.float32)
    else:
        w = layer.weight.astype(np.int8).copy()
    if layer.bias is not None:
        return nir.Affine(weight=w, bias=(layer.bias / scale).astype(np.float32))
    return nir.Linear(weight=w)


def _spiking_node(layer, k: int, dt: float, scale: np.float32, portable: bool):
    """A spiking layer's NIR ``IF`` (beta = 1, unless ``portable``) or ``LIF``, thresholds divided by
    ``scale``."""
    import nir

    n = layer.n_out
    beta = _per_neuron(layer.beta, n).astype(np.float64)
    thr = (_per_neuron(layer.threshold, n) / scale).astype(np.float32)
    if np.all(beta == 1.0) and not portable:
        return nir.IF(r=np.full(n, 1.0 / dt, np.float32), v_threshold=thr, v_reset=np.zeros(n, np.float32))
    if np.any(beta == 1.0) and not np.all(beta == 1.0):
        raise ConversionError("a layer mixing beta = 1 and beta < 1 neurons has no NIR node", layer=str(k))
    tau = _tau(beta, dt)
    return nir.LIF(tau=tau.astype(np.float32), r=(tau / dt).astype(np.float32), v_leak=np.zeros(n, np.float32),
                   v_threshold=thr, v_reset=np.zeros(n, np.float32))


def _readout_node(layer, dt: float, readout: str, report: NIRExportReport):
    """The readout's NIR ``I`` (beta = 1) or ``LI``, or, for ``readout='lif'``, a ``LIF`` that never fires
    (what that costs goes to ``report.lost``)."""
    import nir

    n = layer.n_out
    beta = _per_neuron(layer.beta, n).astype(np.float64)
    if readout == "li":
        if np.all(beta == 1.0):
            return nir.I(r=np.full(n, 1.0 / dt, np.float32))
        tau = dt / (1.0 - beta)
        return nir.LI(tau=tau.astype(np.float32), r=(tau / dt).astype(np.float32), v_leak=np.zeros(n, np.float32))
    tau = _tau(beta, dt)
    report.lost.append(f"readout exported as a LIF with v_threshold={READOUT_NEVER_FIRES:g} (it never fires) "
                       "for importers without LI/I nodes; the readout potential is that LIF's membrane")
    if np.any(beta >= 1.0):
        report.lost.append(f"readout beta = 1 (integrator) exported as tau = dt x {INTEGRATOR_TAU_FACTOR:g} "
                           "(beta = 1 - 1e-12 in float64, 1.0 in float32), since LIF cannot hold tau = inf")
    return nir.LIF(tau=tau, r=tau / dt, v_leak=np.zeros(n), v_threshold=np.full(n, READOUT_NEVER_FIRES),
                   v_reset=np.zeros(n))


def _tau(beta: np.ndarray, dt: float) -> np.ndarray:
    """NIR time constants (float64) of the decay factors ``beta``: dt / (1 - beta), and for beta = 1 (an
    integrator, which a LIF cannot hold) dt x INTEGRATOR_TAU_FACTOR."""
    one = beta >= 1.0
    return np.where(one, dt * INTEGRATOR_TAU_FACTOR, dt / np.where(one, 1.0, 1.0 - beta))


def _bridge_metadata(model: QSNNModel, dt: float, weights: str, readout: str, portable: bool) -> dict[str, Any]:
    """The graph's metadata['qsnn']: the whole .qsnn metadata as JSON (what
    :func:`dsqn_converters.nir_import.import_nir` restores exactly) and its main fields as NIR-readable values."""
    meta = model.metadata
    record = {
        "format": BRIDGE_FORMAT, "version": BRIDGE_VERSION, "convention": convention(dt), "weights_domain": weights,
        "readout_node": readout, "portable": portable, "qsnn_metadata": json.loads(meta.model_dump_json(by_alias=True)),
        "feature_scale": [float(v) for v in model.feature_scale],
        "layers": [{"name": layer.meta.name, "reset": layer.meta.reset, "spiking": layer.meta.spiking,
                    "op": layer.meta.op, "op_version": layer.meta.op_version,
                    "beta": np.asarray(layer.beta, np.float64).tolist(),
                    "threshold": np.asarray(layer.threshold, np.float64).tolist() if layer.meta.spiking else None,
                    "bias": None if layer.bias is None else np.asarray(layer.bias, np.float64).tolist()}
                   for layer in model.layers],
    }
    return {
        "json": json.dumps(record, sort_keys=True), "format": BRIDGE_FORMAT, "version": BRIDGE_VERSION,
        "dt": float(dt), "weights_domain": weights, "T_sim": int(meta.timing.T_sim),
        "tick_s": float(meta.timing.tick_s), "timing_mode": meta.timing.mode,
        "reset": ",".join(layer.meta.reset for layer in model.layers),
        "reset_delay": bool(meta.timing.reset_delay), "env_id": meta.task.env_id,
        "generator": meta.encoding.generator, "lambda": np.asarray(meta.quantization.lam, dtype=np.float64),
        "scale": np.asarray([float(s) for s in meta.quantization.scale], dtype=np.float64),
    }


def _export_losses(model: QSNNModel, dt: float, weights: str) -> list[str]:
    """What of ``model`` NIR's nodes cannot express (all of it is kept in metadata['qsnn'])."""
    meta = model.metadata
    lost = []
    subtract = [str(k) for k, layer in enumerate(model.layers) if layer.meta.reset == "subtract"]
    if subtract:
        lost.append(f"reset 'subtract' (layers {', '.join(subtract)}) has no NIR field: NIR's LIF resets to "
                    "v_reset, exported as 0, so a reader that ignores metadata['qsnn'] runs reset-to-zero")
    if meta.timing.reset_delay:
        lost.append("reset timing: reset_delay=True (snnTorch resets one tick after the spike) has no NIR "
                    "field; NIR's LIF resets at once")
    if meta.timing.mode == "spinnaker2":
        lost.append("timing mode 'spinnaker2' (one tick of delay per projection, T_sim + n_layers ticks) is "
                    "not expressed as NIR Delay nodes")
    lost.append(f"T_sim={meta.timing.T_sim} and tick_s={meta.timing.tick_s:g}: NIR has no tick count or "
                f"tick; the dynamics use dt={dt:g} as declared")
    lost.append(f"encoding (signed two-neuron split, {meta.encoding.generator} generator, feature_scale, "
                f"clip_max={meta.encoding.clip_max:g}) and decoding (argmax of the final readout membrane) "
                "have no NIR node; NIR's Input holds only a shape")
    lost.append("quantisation (lambda, scale per layer, rounding, clipping) is not NIR: "
                + ("weights are float W_int/scale" if weights == "float" else
                   "weights are the int8 values, thresholds in the integer domain"))
    lost.append(f"task ({meta.task.env_id}, action labels) and provenance have no NIR field")
    return lost


_PORTABLE_FIX = {
    "spyx": "convert the checkpoint with the default subtract reset and reset delay",
    "rockpool": "convert the checkpoint with qsnn convert --timing spinnaker2 (the default subtract reset)",
}


def _apply_reader_correction(graph, reader: str, dt: float) -> list[str]:
    """Change ``graph`` in place for one reader's documented deviation from NIR; what was changed."""
    import nir

    if reader == "rockpool":
        from .nir_rockpool import write_for_rockpool

        return write_for_rockpool(graph, dt)

    pairs = [(a, b) for a, b in graph.edges if isinstance(graph.nodes[b], nir.LIF)]
    if reader == "norse":  # norse ignores r: an NIR-equivalent graph with r = 1 and r folded into the weights
        for lin_key, lif_key in pairs:
            lin, lif = graph.nodes[lin_key], graph.nodes[lif_key]
            r = np.asarray(lif.r, dtype=np.float64)
            lin.weight = (np.asarray(lin.weight, np.float64) * r[:, None]).astype(np.float32)
            if isinstance(lin, nir.Affine):
                lin.bias = (np.asarray(lin.bias, np.float64) * r).astype(np.float32)
            lif.r = np.ones_like(np.asarray(lif.r))
        return ["norse ignores r: r folded into the weights (W' = r W, r = 1; the same NIR equations); "
                "run with norse.torch.from_nir(graph, dt=<the export's dt>)"]
    if reader == "spyx":
        return ["spyx subtracts the threshold whatever v_reset says, from the previous tick's membrane (the .qsnn "
                "subtract reset with reset_delay), and its spikes leave each layer one tick late: run "
                "spyx.nir.from_nir(graph, x, dt=<the export's dt>) on T_sim + (spiking layers) ticks, the last "
                "ones empty, and read the readout at the end"]
    if reader == "spikingjelly":  # fires on v >= threshold where NIR says v > threshold
        for _, lif_key in pairs:
            lif = graph.nodes[lif_key]
            if np.all(np.asarray(lif.v_threshold) < READOUT_NEVER_FIRES):
                lif.v_threshold = np.nextafter(np.asarray(lif.v_threshold, np.float32), np.float32(np.inf))
        return ["spikingjelly fires on v >= threshold: thresholds raised by one float32 step so that it fires "
                "exactly when v > threshold"]
    return []


def write_nir_atomic(graph, path: str) -> None:
    """``nir.write`` into memory, then one atomic write (:mod:`dsqn_sdk.atomic_write`): no half-written file,
    and a full disk is one clean error with the old file intact."""
    import nir

    from dsqn_sdk.atomic_write import write_via_buffer

    write_via_buffer(path, lambda buffer: nir.write(buffer, graph))
