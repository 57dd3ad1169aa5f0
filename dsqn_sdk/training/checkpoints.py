"""Atomic checkpoint writing (:mod:`dsqn_sdk.atomic_write`) and the optional safetensors + JSON export."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from ..atomic_write import (
    OutputPathError,
    check_output_path,
    refuse_overwriting_inputs,
    write_bytes_atomic,
    write_via_buffer,
)
from ..torch_dsqn import DSQN, deployable_state_dict, save_checkpoint


def write_checkpoint(path: str | Path, net: DSQN, extra: dict[str, Any] | None = None) -> None:
    """``save_checkpoint`` into memory, then an atomic write: a reader never sees half a file."""
    write_via_buffer(path, lambda buffer: save_checkpoint(buffer, net, extra))


def write_safetensors(path: str | Path, net: DSQN, extra: dict[str, Any] | None = None) -> tuple[Path, Path]:
    """``<stem>.safetensors`` (state_dict) + ``<stem>.json`` (format, config, training summary)."""
    from safetensors.torch import save

    path = Path(path)
    st_path, json_path = sidecar_paths(path)
    tensors = {k: v.contiguous() for k, v in deployable_state_dict(net).items()}
    write_bytes_atomic(st_path, save(tensors))
    meta = {"format": "dsqn-checkpoint", "format_version": 1, "config": net.cfg.model_dump()}
    if extra:
        meta.update({k: v for k, v in extra.items() if k != "resume"})
    text = json.dumps(meta, indent=2, default=str)
    write_bytes_atomic(json_path, text.encode("utf-8"))
    return st_path, json_path


def sidecar_paths(path: str | Path) -> tuple[Path, Path]:
    """The ``--safetensors`` export of a run writing ``path``: ``<stem>.safetensors`` and ``<stem>.json``."""
    path = Path(path)
    return path.with_suffix(".safetensors"), path.with_suffix(".json")


def check_run_outputs(output: str | Path, *, safetensors: bool, inputs: dict[str, str | Path | None]) -> None:
    """Refuse a run whose outputs (checkpoint, ``.last.pt``, sidecars) collide with each other or an input.

    ``inputs`` maps an option name (``--init-from``) to its path. ``--resume`` may name the run's own
    ``.last.pt``: continuing a run rewrites its resumable state, as intended.
    """
    output = Path(output)
    outs = [("-o/--output", output)]
    last = last_checkpoint_path(output)
    outs.append(("resumable state", last))
    if safetensors:
        st_path, json_path = sidecar_paths(output)
        outs += [("--safetensors export", st_path), ("--safetensors metadata", json_path)]
    ins = [(name, p) for name, p in inputs.items() if p is not None
           and not (name == "--resume" and Path(p).resolve() == last.resolve())]
    refuse_overwriting_inputs(outs, ins)


def last_checkpoint_path(output: str | Path) -> Path:
    """Where the resumable 'last' checkpoint of a run writing ``output`` lives: ``<stem>.last.pt``."""
    output = Path(output)
    return output.with_name(output.stem + ".last" + (output.suffix or ".pt"))


def check_writable(path: str | Path) -> None:
    """Raise OSError with a clear message if ``path`` cannot be created or replaced."""
    path = check_output_path(path)
    parent = path.parent if str(path.parent) else Path(".")
    try:
        write_bytes_atomic(parent / f".{path.name[:64]}.probe", b"")
    except OSError as exc:
        raise OutputPathError(f"output folder {parent} is not writable: {exc.strerror or exc}") from None
    (parent / f".{path.name[:64]}.probe").unlink(missing_ok=True)
