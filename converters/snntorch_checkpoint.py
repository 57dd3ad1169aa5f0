"""Load snnTorch DSQN weights safely into a :class:`FloatNetwork`.

Accepted inputs:

* a ``qsnn train`` checkpoint (``model.pt``: a dict with ``format = 'dsqn-checkpoint'``,
  a ``config`` and a ``state_dict``);
* a plain snnTorch ``state_dict`` (``nn.Linear`` weights such as ``fc1.weight`` or
  Sequential ``0.weight``; ``snn.Leaky`` buffers ``beta``/``threshold``/
  ``reset_mechanism_val`` are used when present), or a dict holding one under
  ``state_dict``/``model_state_dict``, plus an architecture description;
* ``.safetensors`` tensors plus a JSON config (a sidecar ``<stem>.json`` or ``--architecture``).

torch files are read with ``torch.load(weights_only=True)``: a file holding pickled
Python objects (a whole ``nn.Module``) is refused unless ``trust_pickle`` is set,
because unpickling it would run code from the file.
"""

from __future__ import annotations

import json
import pickle
import re
import struct
import zipfile
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import tomllib
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from dsqn_sdk.format.errors import validation_summary
from dsqn_sdk.format.model import Generator
from dsqn_sdk.format.safety import MODEL_FILE_KINDS, check_json_text, model_file_kind
from dsqn_sdk.format.validate import MAX_T_SIM
from dsqn_sdk.input_files import (
    MAX_SOURCE_BYTES,
    MAX_TENSOR_ELEMENTS,
    UnsafeInputError,
    check_tensor,
    check_zip_members,
    file_sha256,
    torch_container_problem,
)
from dsqn_sdk.input_files import regular_file as _regular_file
from dsqn_sdk.neurons import HiddenResetKind, TimingMode

from .float_network import ConversionError, FloatLayer, FloatNetwork
from .quantize import FINE_TUNED_FOR_KEY, QuantAwareSettings

_RESET_BY_VAL = {0: "subtract", 1: "zero", 2: "none"}
DEFAULT_BETA, DEFAULT_THRESHOLD = 0.8, 0.5
MAX_DESCRIPTION_BYTES = 1024 * 1024
"""Cap on a JSON/TOML architecture file or sidecar."""
MAX_LAYER_SIZE = 4096
"""Cap on one layer's neuron count (the largest layer a .qsnn file holds)."""
_SAFETENSORS_DTYPES = {"F64": 8, "F32": 4, "F16": 2, "I64": 8, "I32": 4, "I16": 2, "I8": 1, "U8": 1, "BOOL": 1}
_Finite = Annotated[float, Field(allow_inf_nan=False)]
_Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
_Unit = Annotated[float, Field(ge=0, le=1, allow_inf_nan=False)]


class Architecture(BaseModel):
    """What a state_dict lacks; the same field names as ``dsqn_sdk.torch_dsqn.DSQNConfig``.

    ``None`` means 'take it from the state_dict, else the default'. ``layers``
    optionally names the weight prefixes in order (e.g. ["fc1", "fc2", "fc3"]).
    """

    model_config = ConfigDict(extra="forbid")

    env_id: Annotated[str, Field(max_length=256)] | None = None
    layer_sizes: Annotated[list[Annotated[int, Field(ge=1, le=MAX_LAYER_SIZE)]], Field(min_length=2, max_length=64)] \
        | None = None
    layers: Annotated[list[Annotated[str, Field(max_length=256)]], Field(max_length=64)] | None = None
    T_sim: Annotated[int, Field(ge=1, le=MAX_T_SIM)] | None = None
    beta: _Unit | None = None
    threshold: _Positive | None = None
    reset: HiddenResetKind | None = None
    reset_delay: bool | None = None
    beta_out: _Unit | None = None
    bias: bool | None = None
    generator: Generator | None = None
    feature_scale: Annotated[list[_Positive], Field(max_length=MAX_LAYER_SIZE)] | None = None
    clip_max: _Positive | None = None
    timing_mode: TimingMode | None = None
    tick_s: _Positive | None = None
    action_labels: Annotated[list[Annotated[str, Field(max_length=256)]], Field(max_length=MAX_LAYER_SIZE)] | None \
        = None

    def merged(self, override: "Architecture") -> "Architecture":
        """This description with every field set in ``override`` replaced."""
        data = self.model_dump()
        data.update(override.model_dump(exclude_none=True))
        return Architecture.model_validate(data)


def regular_file(path: str | Path, what: str, limit: int = MAX_SOURCE_BYTES) -> Path:
    """:func:`dsqn_sdk.input_files.regular_file`, as a ConversionError."""
    try:
        return _regular_file(path, what, limit)
    except UnsafeInputError as exc:
        raise ConversionError(str(exc)) from None


def load_architecture(path: str | Path, *, lenient: bool = False) -> Architecture:
    """Read an architecture description from a JSON or TOML file (a DSQNConfig dict also works)."""
    return _architecture_in(_read_description(Path(path)), str(path), lenient=lenient)


def _read_description(path: Path) -> Any:
    """The parsed contents of a JSON or TOML description file (ConversionError when unreadable).

    The file must be regular and at most :data:`MAX_DESCRIPTION_BYTES`; its nesting is checked before parsing.
    """
    regular_file(path, "architecture file", MAX_DESCRIPTION_BYTES)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ConversionError(f"cannot read architecture file {path}: {exc.strerror}") from None
    try:
        text = raw.decode("utf-8")
        problem = check_json_text(text, str(path), max_bytes=MAX_DESCRIPTION_BYTES)
        if problem is not None:
            raise ConversionError(f"architecture file {path}: {problem.message}")
        data = tomllib.loads(text) if path.suffix.lower() == ".toml" else json.loads(text)
    except (ValueError, UnicodeDecodeError, RecursionError) as exc:
        raise ConversionError(f"architecture file {path} is not valid {path.suffix.lstrip('.') or 'JSON'}: "
                              f"{exc}") from None
    return data


def _architecture_in(data: Any, where: str, *, lenient: bool = False) -> Architecture:
    """The architecture in a description: the dict itself, or its ``config`` (a checkpoint's JSON sidecar)."""
    if isinstance(data, dict) and isinstance(data.get("config"), dict):
        data = data["config"]
    return _validate_arch(data, where, lenient=lenient)


def _validate_arch(data: Any, where: str, *, lenient: bool = False) -> Architecture:
    """Validate a description; ``lenient`` drops unknown keys (a training config carries more fields)."""
    if lenient and isinstance(data, dict):
        data = {k: v for k, v in data.items() if k in Architecture.model_fields}
    try:
        return Architecture.model_validate(data)
    except ValidationError as exc:
        raise ConversionError(f"architecture in {where}: {validation_summary(exc)}") from None


# ----------------------------------------------------------------------------- reading files
def _tensor_dict(obj: Any) -> dict[str, np.ndarray]:
    import torch

    out = {}
    for k, v in obj.items():
        if isinstance(v, torch.Tensor):
            try:
                check_tensor(str(k), v)
            except UnsafeInputError as exc:
                raise ConversionError(str(exc)) from None
            out[str(k)] = v.detach().cpu().to(torch.float64).numpy() if v.is_floating_point() \
                else v.detach().cpu().numpy()
    return out


def _torch_load(path: Path, trust_pickle: bool) -> Any:
    import torch

    problem = torch_container_problem(path)
    if problem is not None:
        raise ConversionError(f"{path} {problem}")
    if zipfile.is_zipfile(path):
        try:
            check_zip_members(path)
        except UnsafeInputError as exc:
            raise ConversionError(str(exc)) from None
    else:
        with open(path, "rb") as fh:
            head = fh.read(2)
        if head[:1] != b"\x80":
            kind = model_file_kind(path)
            raise ConversionError(f"{path} is neither a torch checkpoint nor a .safetensors file"
                                  + (f": it is {MODEL_FILE_KINDS[kind]}" if kind else ""))
    try:
        return torch.load(path, map_location="cpu", weights_only=not trust_pickle)
    except pickle.UnpicklingError as exc:
        if trust_pickle:
            raise ConversionError(f"{path} cannot be unpickled: {exc}") from None
        found = re.search(r"GLOBAL ([\w.]+)", str(exc))
        what = f" (it references {found.group(1)})" if found else ""
        raise ConversionError(
            f"{path} holds pickled Python objects{what}, e.g. a whole nn.Module saved with torch.save(model). "
            "Loading it would run code from the file, so it is refused. Save the weights instead: "
            "torch.save(model.state_dict(), 'model.pt') (plus an architecture file), or pass --trust-pickle "
            "only if you trust where the file came from.") from None
    except (RuntimeError, EOFError, OSError, ValueError, MemoryError, RecursionError, KeyError, TypeError,
            AttributeError, IndexError, struct.error, zipfile.BadZipFile) as exc:
        # torch.load raises these for damaged files (its own code, not ours: the payload is checked after)
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        raise ConversionError(f"{path} cannot be read as a torch checkpoint: {type(exc).__name__}: {first}") \
            from None


def _fine_tuned_for(container: Any, where: str) -> dict | None:
    record = container.get(FINE_TUNED_FOR_KEY) if isinstance(container, dict) else None
    if record is None:
        return None
    try:
        return QuantAwareSettings.model_validate(record).model_dump()
    except ValidationError as exc:
        raise ConversionError(f"{where}: '{FINE_TUNED_FOR_KEY}' record is invalid: {validation_summary(exc)}") \
            from None


def _check_safetensors_header(path: Path) -> None:
    """The header of a .safetensors file: dtypes, shapes and offsets checked before any tensor is loaded."""
    size = path.stat().st_size
    with open(path, "rb") as fh:
        head = fh.read(8)
        if len(head) < 8:
            raise ConversionError(f"{path} is not a valid .safetensors file: shorter than its header length")
        n = struct.unpack("<Q", head)[0]
        if n > min(MAX_DESCRIPTION_BYTES, size - 8):
            raise ConversionError(f"{path} is not a valid .safetensors file: header of {n} bytes")
        text = fh.read(n).decode("utf-8", "replace")
    problem = check_json_text(text, str(path), max_bytes=MAX_DESCRIPTION_BYTES)
    if problem is not None:
        raise ConversionError(f"{path}: safetensors header: {problem.message}")
    try:
        header = json.loads(text)
    except ValueError as exc:
        raise ConversionError(f"{path} is not a valid .safetensors file: header is not JSON: {exc}") from None
    if not isinstance(header, dict):
        raise ConversionError(f"{path} is not a valid .safetensors file: header is not a JSON object")
    for name, info in header.items():
        if name == "__metadata__":
            continue
        if not isinstance(info, dict):
            raise ConversionError(f"{path}: safetensors entry '{name}' is not an object")
        dtype, shape, offsets = info.get("dtype"), info.get("shape"), info.get("data_offsets")
        if dtype not in _SAFETENSORS_DTYPES:
            raise ConversionError(f"tensor '{name}' in {path} has dtype {dtype}; supported: "
                                  f"{', '.join(_SAFETENSORS_DTYPES)} (convert it with tensor.float() before saving)")
        if (not isinstance(shape, list) or not all(isinstance(d, int) and d >= 0 for d in shape)
                or not isinstance(offsets, list) or len(offsets) != 2):
            raise ConversionError(f"{path}: safetensors entry '{name}' has a malformed shape or offsets")
        numel = int(np.prod(shape, dtype=np.float64)) if shape else 1
        if numel > MAX_TENSOR_ELEMENTS:
            raise ConversionError(f"tensor '{name}' in {path} has {numel} elements, over the cap of "
                                  f"{MAX_TENSOR_ELEMENTS}")
        if offsets[1] - offsets[0] != numel * _SAFETENSORS_DTYPES[dtype] or offsets[1] > size - 8 - n:
            raise ConversionError(f"tensor '{name}' in {path}: its data size does not match shape {shape}")


def read_source(path: str | Path, *, arch: Architecture | None = None, trust_pickle: bool = False
                ) -> tuple[dict[str, np.ndarray], Architecture, str, dict | None]:
    """(tensors, architecture from the file merged with ``arch``, kind, fine-tuned-for record) for any input."""
    path = regular_file(path, "checkpoint")
    arch = arch or Architecture()
    if path.suffix == ".safetensors":
        from safetensors import SafetensorError
        from safetensors.numpy import load_file

        _check_safetensors_header(path)
        try:
            tensors = {k: np.asarray(v) for k, v in load_file(str(path)).items()}
        except (SafetensorError, OSError, ValueError) as exc:
            raise ConversionError(f"{path} is not a valid .safetensors file: {exc}") from None
        tensors = {k: v.astype(np.float64) if np.issubdtype(v.dtype, np.floating) else v for k, v in tensors.items()}
        sidecar = path.with_suffix(".json")
        base, tuned = Architecture(), None
        if sidecar.exists():
            description = _read_description(sidecar)
            base = _architecture_in(description, str(sidecar), lenient=True)
            tuned = _fine_tuned_for(description, str(sidecar))
        return tensors, base.merged(arch), "safetensors", tuned
    payload = _torch_load(path, trust_pickle)
    import torch

    if isinstance(payload, torch.nn.Module):  # only reachable with trust_pickle
        cfg = getattr(payload, "cfg", None)
        base = (_validate_arch(cfg.model_dump(), str(path), lenient=True) if isinstance(cfg, BaseModel)
                else Architecture())
        return _tensor_dict(payload.state_dict()), base.merged(arch), "pickled module", None
    if not isinstance(payload, dict):
        raise ConversionError(f"{path} holds a {type(payload).__name__}, not a state_dict or checkpoint dict")
    if payload.get("format") == "dsqn-checkpoint":
        base = _validate_arch(payload.get("config"), f"{path} (config)", lenient=True)
        sd = payload.get("state_dict")
        if not isinstance(sd, dict):
            raise ConversionError(f"{path}: dsqn checkpoint without a state_dict")
        base = base.merged(Architecture(layers=[f"fcs.{k}" for k in range(len(base.layer_sizes or []) - 1)] or None))
        return _tensor_dict(sd), base.merged(arch), "dsqn checkpoint", _fine_tuned_for(payload, str(path))
    for key in ("state_dict", "model_state_dict", "model"):
        if isinstance(payload.get(key), dict):
            base = Architecture()
            if isinstance(payload.get("config"), dict):
                base = _validate_arch(payload["config"], f"{path} (config)", lenient=True)
            return _tensor_dict(payload[key]), base.merged(arch), "state_dict", _fine_tuned_for(payload, str(path))
    return _tensor_dict(payload), arch, "state_dict", None


# ----------------------------------------------------------------------------- state_dict -> layers
def _natural_key(text: str) -> list[Any]:
    return [int(p) if p.isdigit() else p for p in re.split(r"(\d+)", text)]


def _prefixes(tensors: dict[str, np.ndarray], suffix: str, ndim: int | None = None) -> list[str]:
    out = [k[: -len(suffix)] for k, v in tensors.items()
           if k.endswith(suffix) and (ndim is None or np.ndim(v) == ndim)]
    return sorted(out, key=_natural_key)


def _scalar_or_vector(v: np.ndarray, n: int, what: str, layer: str) -> np.ndarray:
    a = np.asarray(v, dtype=np.float64)
    if a.size == 1:
        return a.reshape(())
    if a.shape == (n,):
        return a
    raise ConversionError(f"{what} has shape {a.shape}, expected a scalar or ({n},)", layer=layer)


def network_from_tensors(tensors: dict[str, np.ndarray], arch: Architecture, *, source: Path | None = None,
                         fine_tuned_for: dict | None = None) -> FloatNetwork:
    """Match the tensors to the architecture and build the float network (ConversionError on mismatch)."""
    notes: list[str] = []
    prefixes = _weight_prefixes(tensors, arch)
    weights = [np.asarray(tensors[f"{p}.weight"], dtype=np.float64) for p in prefixes]
    sizes = _layer_sizes(prefixes, weights, arch)
    # snn.Leaky buffers, paired with the linear layers in order
    leaky = _prefixes(tensors, ".beta")
    n = len(weights)
    if leaky and len(leaky) not in (n, n - 1):
        raise ConversionError(f"found {len(leaky)} snn.Leaky modules ({', '.join(leaky)}) for {n} linear layers; "
                              "expected one per layer or one per hidden layer")
    if arch.env_id is None:
        raise ConversionError("the task is unknown: give --env (or env_id in the architecture file)")
    if arch.feature_scale is None:
        fs = np.ones(sizes[0] // 2)
        notes.append("feature_scale not given: assumed 1.0 per observation feature")
    else:
        fs = np.asarray(arch.feature_scale, dtype=np.float64)
    layers = [_float_layer(tensors, arch, p, w, leaky[k] if k < len(leaky) else None, readout=k == n - 1,
                           notes=notes)
              for k, (p, w) in enumerate(zip(prefixes, weights))]
    net = FloatNetwork(
        layers=layers, env_id=arch.env_id, feature_scale=fs, T_sim=arch.T_sim or 10, tick_s=arch.tick_s or 1e-3,
        timing_mode=arch.timing_mode or "snntorch",
        reset_delay=True if arch.reset_delay is None else arch.reset_delay,
        generator=arch.generator or "regular", clip_max=1.0 if arch.clip_max is None else arch.clip_max,
        action_labels=arch.action_labels, notes=notes, fine_tuned_for=fine_tuned_for)
    if source is not None:
        net.source_file, net.source_sha256 = source.name, file_sha256(source)
    net.check()
    return net


def _weight_prefixes(tensors: dict[str, np.ndarray], arch: Architecture) -> list[str]:
    """The layers' names in order: the architecture's (each with its ``<name>.weight``, and no other weight),
    else every 2-D ``<name>.weight`` of the checkpoint."""
    if not arch.layers:
        prefixes = _prefixes(tensors, ".weight", 2)
        if not prefixes:
            raise ConversionError("no 2-D '<name>.weight' tensors (nn.Linear weights) found in the checkpoint")
        return prefixes
    prefixes = list(arch.layers)
    missing = [f"{p}.weight" for p in prefixes if f"{p}.weight" not in tensors]
    if missing:
        raise ConversionError(f"checkpoint has no key {missing[0]!r} named by the architecture "
                              f"(weight keys found: {', '.join(_prefixes(tensors, '.weight', 2)) or 'none'})",
                              layer=missing[0].rsplit(".", 1)[0])
    extra = [p for p in _prefixes(tensors, ".weight", 2) if p not in prefixes]
    if extra:
        raise ConversionError(f"checkpoint has weight keys the architecture does not name: "
                              f"{', '.join(e + '.weight' for e in extra)}", layer=extra[0])
    return prefixes


def _layer_sizes(prefixes: list[str], weights: list[np.ndarray], arch: Architecture) -> list[int]:
    """[inputs, neurons of each layer] of a chain of dense weight matrices, checked against each other and
    against the architecture's layer_sizes."""
    for p, w in zip(prefixes, weights):
        if w.ndim != 2:
            raise ConversionError(f"'{p}.weight' has shape {w.shape}; only dense nn.Linear layers convert", layer=p)
    sizes = [weights[0].shape[1]] + [w.shape[0] for w in weights]
    for k in range(1, len(weights)):
        if weights[k].shape[1] != weights[k - 1].shape[0]:
            raise ConversionError(f"takes {weights[k].shape[1]} inputs but {prefixes[k - 1]} has "
                                  f"{weights[k - 1].shape[0]} outputs (mismatched layer sizes)", layer=prefixes[k])
    if arch.layer_sizes is not None:
        want = list(arch.layer_sizes)
        if len(want) != len(sizes):
            raise ConversionError(f"the architecture has {len(want) - 1} layers {want} but the checkpoint has "
                                  f"{len(weights)} weight matrices {sizes} ({', '.join(prefixes)})")
        for k, p in enumerate(prefixes):
            if (want[k], want[k + 1]) != (sizes[k], sizes[k + 1]):
                raise ConversionError(f"weight is {sizes[k]} -> {sizes[k + 1]} but the architecture says "
                                      f"{want[k]} -> {want[k + 1]}", layer=p)
    return sizes


def _float_layer(tensors: dict[str, np.ndarray], arch: Architecture, p: str, w: np.ndarray, lp: str | None, *,
                 readout: bool, notes: list[str]) -> FloatLayer:
    """Layer ``p`` (weights ``w``) with its snn.Leaky ``lp`` (None without one): beta, threshold and reset from
    the options, else the Leaky's buffers, else the defaults (each assumption or override noted)."""
    beta_opt = arch.beta_out if readout else arch.beta
    if beta_opt is not None:
        beta = np.asarray(beta_opt, dtype=np.float64)
        if lp is not None and not np.allclose(tensors[f"{lp}.beta"], beta_opt):
            notes.append(f"{p}: beta {beta_opt} from the options overrides {lp}.beta in the checkpoint")
    elif lp is not None:
        beta = _scalar_or_vector(tensors[f"{lp}.beta"], w.shape[0], "beta", p)
    else:
        beta = np.asarray(1.0 if readout else DEFAULT_BETA)
        notes.append(f"{p}: beta not in the checkpoint or options: assumed {float(beta)}")
    has_reset = lp is not None and f"{lp}.reset_mechanism_val" in tensors
    bias = tensors.get(f"{p}.bias")
    bias = None if bias is None else np.asarray(bias, dtype=np.float64)
    if readout:
        reset_val = _reset_mechanism(tensors, lp, p) if has_reset else None
        if reset_val is not None and _RESET_BY_VAL.get(reset_val) != "none":
            notes.append(f"{p}: the readout Leaky had reset '{_RESET_BY_VAL.get(reset_val, reset_val)}'; the .qsnn "
                         "readout is non-spiking (Q = final membrane, no reset)")
        return FloatLayer(name=p, weight=w, threshold=np.asarray(1.0), beta=beta, reset="none", spiking=False,
                          bias=bias)
    if arch.threshold is not None:
        threshold = np.asarray(arch.threshold, dtype=np.float64)
    elif lp is not None and f"{lp}.threshold" in tensors:
        threshold = _scalar_or_vector(tensors[f"{lp}.threshold"], w.shape[0], "threshold", p)
    else:
        threshold = np.asarray(DEFAULT_THRESHOLD)
        notes.append(f"{p}: threshold not in the checkpoint or options: assumed {DEFAULT_THRESHOLD}")
    if arch.reset is not None:
        reset = arch.reset
    elif has_reset:
        reset_val = _reset_mechanism(tensors, lp, p)
        if reset_val not in _RESET_BY_VAL:
            raise ConversionError(f"unknown reset_mechanism_val {reset_val} in {lp}", layer=p)
        reset = _RESET_BY_VAL[reset_val]
    else:
        reset = "subtract"
    return FloatLayer(name=p, weight=w, threshold=threshold, beta=beta, reset=reset, spiking=True, bias=bias)


def _reset_mechanism(tensors: dict[str, np.ndarray], lp: str, layer: str) -> int:
    """snn.Leaky ``lp``'s reset_mechanism_val buffer (0 subtract, 1 zero, 2 none): one integer."""
    value = np.asarray(tensors[f"{lp}.reset_mechanism_val"], dtype=np.float64).reshape(-1)
    if value.size != 1 or not np.isfinite(value[0]) or value[0] != np.round(value[0]):
        shown = f"{value[0]:g}" if value.size == 1 else f"{value.size} values"
        raise ConversionError(f"{lp}.reset_mechanism_val must be one integer (0 subtract, 1 zero, 2 none), got "
                              f"{shown}", layer=layer)
    return int(value[0])


def load_float_network(path: str | Path, *, arch: Architecture | None = None, trust_pickle: bool = False
                       ) -> FloatNetwork:
    """Any accepted input file (see the module docstring) -> a checked :class:`FloatNetwork`."""
    tensors, merged, _kind, tuned = read_source(path, arch=arch, trust_pickle=trust_pickle)
    return network_from_tensors(tensors, merged, source=Path(path), fine_tuned_for=tuned)
