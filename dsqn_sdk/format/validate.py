"""Consistency checks of a parsed model (the 'semantics' layer of the checker)."""

from __future__ import annotations

import numpy as np

from .errors import FormatIssue
from .model import QSNNModel


def _finite(arr: np.ndarray) -> bool:
    return bool(np.all(np.isfinite(arr)))


def _per_neuron_ok(arr: np.ndarray, n_out: int) -> bool:
    return arr.shape == () or arr.shape == (n_out,)


def validate_model(model: QSNNModel, *, verify_hash: bool = True) -> list[FormatIssue]:
    """Return every consistency problem of ``model`` (empty when valid)."""
    issues: list[FormatIssue] = []
    md = model.metadata
    n_layers = len(model.layers)
    if n_layers == 0:
        return [FormatIssue("QSNN-E012", "/network/layers", "no layers", "add at least one layer")]
    prev_out: int | None = None
    for i, layer in enumerate(model.layers):
        p = f"/network/layers/{i}"
        w = np.asarray(layer.weight)
        if w.dtype != np.int8:
            issues.append(FormatIssue("QSNN-E014", f"{p}/weight", f"weight dtype is {w.dtype}, must be int8",
                                      "quantise the weights with `qsnn convert`"))
        if w.ndim != 2:
            issues.append(FormatIssue("QSNN-E021", f"{p}/weight", f"weight has shape {w.shape}, must be 2-D "
                                      "(n_out, n_in)", "store the matrix in torch.nn.Linear orientation"))
            continue
        n_out, n_in = w.shape
        if prev_out is not None and n_in != prev_out:
            issues.append(FormatIssue("QSNN-E015", f"{p}/weight", f"layer takes {n_in} inputs but layer "
                                      f"{i - 1} has {prev_out} outputs", "fix the layer sizes so they chain"))
        prev_out = n_out
        last = i == n_layers - 1
        meta = layer.meta
        if meta.op != "lif" or meta.op_version != 1:
            issues.append(FormatIssue("QSNN-E022", f"{p}@op", f"op {meta.op} v{meta.op_version} is unknown",
                                      "this reader knows op 'lif' version 1"))
        if last and (meta.spiking or meta.reset != "none"):
            issues.append(FormatIssue("QSNN-E025", p, "the last layer must be the non-spiking readout "
                                      "(spiking=false, reset='none')", "set spiking=false and reset='none'"))
        if not last and (not meta.spiking or meta.reset == "none"):
            issues.append(FormatIssue("QSNN-E025", p, "only the last layer may be non-spiking",
                                      "set spiking=true and reset subtract|zero on hidden layers"))
        thr = np.asarray(layer.threshold)
        beta = np.asarray(layer.beta)
        for name, arr in (("threshold", thr), ("beta", beta)):
            if arr.dtype.kind != "f":
                issues.append(FormatIssue("QSNN-E013", f"{p}/{name}", f"{name} dtype is {arr.dtype}",
                                          f"store {name} as float32"))
            elif not _per_neuron_ok(arr, n_out):
                issues.append(FormatIssue("QSNN-E021", f"{p}/{name}", f"{name} has shape {arr.shape}, must be "
                                          f"() or ({n_out},)", f"store one {name} or one per neuron"))
        if thr.dtype.kind == "f" and _per_neuron_ok(thr, n_out) and meta.spiking:
            if not _finite(thr) or np.any(thr <= 0):
                issues.append(FormatIssue("QSNN-E016", f"{p}/threshold", "threshold must be finite and > 0",
                                          "re-run `qsnn convert` or tune the threshold"))
        if beta.dtype.kind == "f" and _per_neuron_ok(beta, n_out):
            if not _finite(beta) or np.any(beta < 0) or np.any(beta > 1):
                issues.append(FormatIssue("QSNN-E017", f"{p}/beta", "beta must be finite and in [0, 1]",
                                          "use a decay factor between 0 and 1"))
        if layer.bias is not None:
            b = np.asarray(layer.bias)
            if b.dtype.kind != "f" or b.shape != (n_out,):
                issues.append(FormatIssue("QSNN-E021", f"{p}/bias", f"bias must be float32 ({n_out},), found "
                                          f"{b.dtype} {b.shape}", "store one bias per neuron"))
            elif not _finite(b):
                issues.append(FormatIssue("QSNN-E024", f"{p}/bias", "bias holds NaN or inf",
                                          "re-run the conversion from finite weights"))
    timing = md.timing
    if timing.T_sim < 1 or not (np.isfinite(timing.tick_s) and timing.tick_s > 0):
        issues.append(FormatIssue("QSNN-E018", "/timing@T_sim", f"T_sim={timing.T_sim}, tick_s={timing.tick_s}",
                                  "T_sim must be >= 1 and tick_s > 0"))
    task = md.task
    if model.input_size != 2 * task.observation_size:
        issues.append(FormatIssue("QSNN-E019", "/network/layers/0/weight",
                                  f"input size {model.input_size} != 2 x observation size {task.observation_size}",
                                  "the signed two-neuron split needs two inputs per observation feature"))
    if model.output_size != task.n_actions:
        issues.append(FormatIssue("QSNN-E020", f"/network/layers/{n_layers - 1}/weight",
                                  f"output size {model.output_size} != n_actions {task.n_actions}",
                                  "the readout needs one neuron per action"))
    fs = np.asarray(model.feature_scale)
    if fs.dtype.kind != "f" or fs.shape != (task.observation_size,):
        issues.append(FormatIssue("QSNN-E021", "/encoding/feature_scale",
                                  f"feature_scale must be float ({task.observation_size},), found {fs.dtype} "
                                  f"{fs.shape}", "store one scale per observation feature"))
    elif not _finite(fs) or np.any(fs <= 0):
        issues.append(FormatIssue("QSNN-E024", "/encoding/feature_scale", "feature scales must be finite and > 0",
                                  "use positive per-feature scales"))
    q = md.quantization
    for name in ("lam", "scale", "max_abs_weight", "clipped_fraction", "zero_fraction"):
        values = getattr(q, name)
        attr = "lambda" if name == "lam" else name
        if len(values) != n_layers:
            issues.append(FormatIssue("QSNN-E026", f"/quantization@{attr}",
                                      f"{attr} has {len(values)} entries for {n_layers} layers",
                                      "give one entry per layer"))
        elif not all(np.isfinite(values)):
            issues.append(FormatIssue("QSNN-E024", f"/quantization@{attr}", f"{attr} holds NaN or inf",
                                      "re-run the conversion"))
    if verify_hash and md.root.content_sha256 is not None and not issues:
        from .io import content_sha256

        if content_sha256(model) != md.root.content_sha256:
            issues.append(FormatIssue("QSNN-E023", "/@content_sha256", "arrays do not match the stored hash",
                                      "the file was modified after writing; rewrite it with write_qsnn"))
    return issues
