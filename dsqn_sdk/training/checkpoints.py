"""Atomic checkpoint writing (temp file + os.replace) and the optional safetensors + JSON export."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

from ..torch_dsqn import DSQN, deployable_state_dict, save_checkpoint


def _atomic(path: Path, write) -> None:
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=str(path.parent or "."))
    os.close(fd)
    try:
        write(tmp)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp creates 0600; give the file ordinary permissions
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def write_checkpoint(path: str | Path, net: DSQN, extra: dict[str, Any] | None = None) -> None:
    """``save_checkpoint`` to a temp file in the same folder, then rename: a reader never sees half a file."""
    _atomic(Path(path), lambda tmp: save_checkpoint(tmp, net, extra))


def write_safetensors(path: str | Path, net: DSQN, extra: dict[str, Any] | None = None) -> tuple[Path, Path]:
    """``<stem>.safetensors`` (state_dict) + ``<stem>.json`` (format, config, training summary)."""
    from safetensors.torch import save_file

    path = Path(path)
    st_path, json_path = path.with_suffix(".safetensors"), path.with_suffix(".json")
    tensors = {k: v.contiguous() for k, v in deployable_state_dict(net).items()}
    _atomic(st_path, lambda tmp: save_file(tensors, tmp))
    meta = {"format": "dsqn-checkpoint", "format_version": 1, "config": net.cfg.model_dump()}
    if extra:
        meta.update({k: v for k, v in extra.items() if k != "resume"})
    text = json.dumps(meta, indent=2, default=str)
    _atomic(json_path, lambda tmp: Path(tmp).write_text(text))
    return st_path, json_path


def last_checkpoint_path(output: str | Path) -> Path:
    """Where the resumable 'last' checkpoint of a run writing ``output`` lives: ``<stem>.last.pt``."""
    output = Path(output)
    return output.with_name(output.stem + ".last" + (output.suffix or ".pt"))


def check_writable(path: str | Path) -> None:
    """Raise OSError with a clear message if ``path`` cannot be created or replaced."""
    path = Path(path)
    parent = path.parent if str(path.parent) else Path(".")
    if path.is_dir():
        raise OSError(f"output path {path} is a directory")
    if not parent.is_dir():
        raise OSError(f"output folder {parent} does not exist")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".probe", dir=str(parent))
    except OSError as exc:
        raise OSError(f"output folder {parent} is not writable: {exc.strerror}") from None
    os.close(fd)
    os.unlink(tmp)
