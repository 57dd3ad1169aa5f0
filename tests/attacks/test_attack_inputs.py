"""Hostile checkpoints, description files and library inputs: one clear error, bounded memory, no hang."""

from __future__ import annotations

import json
import os
import zipfile

import h5py
import numpy as np
import pytest
from hostile import CHECKPOINT, PEAK_RSS_LIMIT_MB, VALID, qsnn, qsnn_inprocess

from dsqn_sdk.spikes import SpikeInputError

torch = pytest.importorskip("torch")


def _convert(tmp_path, source, *extra):
    out = qsnn("convert", str(source), "-o", str(tmp_path / "out.qsnn"), "--check-observations", "0", *extra,
               cwd=tmp_path, timeout=120)
    assert not (tmp_path / "out.qsnn").exists()
    return out


def _state_dict():
    return {"fc1.weight": torch.randn(16, 8), "fc2.weight": torch.randn(2, 16)}


def _deep(depth: int = 50_000) -> str:
    return "[" * depth + "]" * depth


# ----------------------------------------------------------------------------- checkpoints
def test_zero_stride_tensor_is_refused_before_it_is_expanded(tmp_path):
    sd = _state_dict()
    sd["fc1.weight"] = torch.zeros(1).expand(400_000_000)  # 3.2 GB as float64, one element stored
    path = tmp_path / "stride.pt"
    torch.save(sd, path)
    out = _convert(tmp_path, path, "--env", "CartPole-v1")
    assert out.rc == 1 and len(out.error_lines) == 1, out.stderr
    assert "fc1.weight" in out.error_lines[0]
    assert out.peak_rss_mb < PEAK_RSS_LIMIT_MB


def test_zip_bomb_checkpoint_is_refused_from_the_zip_directory(tmp_path):
    path = tmp_path / "bomb.pt"
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        with zf.open("archive/data/0", "w", force_zip64=True) as member:
            block = bytes(1 << 20)
            for _ in range(300):  # 300 MiB of zeros, ~300 KB on disk
                member.write(block)
    out = _convert(tmp_path, path, "--env", "CartPole-v1")
    assert out.rc == 1 and len(out.error_lines) == 1 and "zip bomb" in out.error_lines[0], out.stderr
    assert out.peak_rss_mb < PEAK_RSS_LIMIT_MB


@pytest.mark.parametrize("dtype", ["bfloat16", "float8_e4m3fn", "complex64"])
def test_unsupported_tensor_dtypes_are_refused_with_a_message(tmp_path, dtype):
    from dsqn_converters import ConversionError
    from dsqn_converters.snntorch_checkpoint import read_source

    sd = _state_dict()
    sd["fc1.weight"] = torch.zeros(16, 8).to(getattr(torch, dtype))
    path = tmp_path / "odd.pt"
    torch.save(sd, path)
    with pytest.raises(ConversionError, match=f"dtype {dtype}"):
        read_source(path)


def test_bfloat16_safetensors_is_refused_from_the_header(tmp_path):
    from safetensors.torch import save_file

    sd = {k: v.to(torch.bfloat16) for k, v in _state_dict().items()}
    path = tmp_path / "w.safetensors"
    save_file(sd, str(path))
    out = _convert(tmp_path, path, "--env", "CartPole-v1")
    assert out.rc == 1 and len(out.error_lines) == 1 and "BF16" in out.error_lines[0], out.stderr


def test_deeply_nested_sidecar_json_is_one_line(tmp_path):
    from safetensors.torch import save_file

    path = tmp_path / "w.safetensors"
    save_file(_state_dict(), str(path))
    (tmp_path / "w.json").write_text('{"config": ' + _deep() + "}")
    out = _convert(tmp_path, path, "--env", "CartPole-v1")
    assert out.rc == 1 and len(out.error_lines) == 1 and "nested deeper" in out.error_lines[0], out.stderr


def test_out_of_range_sidecar_value_is_one_line_naming_the_field(tmp_path):
    from safetensors.torch import save_file

    path = tmp_path / "w.safetensors"
    save_file(_state_dict(), str(path))
    (tmp_path / "w.json").write_text(json.dumps({"config": {"env_id": "CartPole-v1", "T_sim": -5,
                                                            "tick_s": float("inf")}}))
    out = _convert(tmp_path, path)
    assert out.rc == 1 and len(out.error_lines) == 1, out.stderr
    assert "T_sim" in out.error_lines[0] and "tick_s" in out.error_lines[0]


@pytest.mark.parametrize("kind", ["deep", "fifo", "directory", "device"])
def test_hostile_arch_files_are_refused_before_reading(tmp_path, kind):
    arch = tmp_path / "arch.json"
    if kind == "deep":
        arch.write_text(_deep())
    elif kind == "fifo":
        os.mkfifo(arch)  # opening it would block forever
    elif kind == "directory":
        arch.mkdir()
    else:
        arch = "/dev/zero"  # endless
    out = _convert(tmp_path, CHECKPOINT, "--architecture", str(arch))
    assert out.wall_s < 60
    if kind == "directory":  # click's own path check: a usage error naming the option
        assert out.rc == 2 and "'--architecture'" in out.stderr and "is a directory" in out.stderr
    else:
        assert out.rc in (1, 2) and len(out.error_lines) == 1, out.stderr


def test_fifo_checkpoint_is_refused(tmp_path):
    fifo = tmp_path / "c.pt"
    os.mkfifo(fifo)
    out = _convert(tmp_path, fifo)
    assert out.rc == 1 and "not a regular file" in out.error_lines[0]


UNREADABLE = "cannot be read as a torch checkpoint"
CUT_ZIP = "its zip directory cannot be read: the file is cut short or damaged"


@pytest.mark.parametrize("option,content,words", [
    ("--resume", b"\x80\x02garbage", UNREADABLE), ("--resume", b"\x80" + os.urandom(511), UNREADABLE),
    ("--init-from", b"PK\x03\x04not a zip", CUT_ZIP), ("--init-from", b"\x80\x02", UNREADABLE),
    ("--resume", CHECKPOINT.read_bytes()[:300], CUT_ZIP), ("--resume", b"", "is empty")])
def test_garbage_resume_and_init_from_are_one_line(tmp_path, option, content, words):
    bad = tmp_path / "bad.last.pt"
    bad.write_bytes(content)
    out = qsnn_inprocess("train", "--env", "CartPole-v1", "-o", str(tmp_path / "m.pt"), option, str(bad), "--quiet",
                         cwd=tmp_path)
    assert out.rc == 2 and len(out.error_lines) == 1, out.stderr
    assert words in out.error_lines[0]
    assert not (tmp_path / "m.pt").exists()


@pytest.mark.parametrize("content,words", [(b"", "is empty"), (CHECKPOINT.read_bytes()[:300], CUT_ZIP)])
def test_an_empty_or_cut_short_checkpoint_is_named_as_such_by_convert(tmp_path, content, words):
    bad = tmp_path / "cut.pt"
    bad.write_bytes(content)
    out = _convert(tmp_path, bad)
    assert out.rc == 1 and len(out.error_lines) == 1 and words in out.error_lines[0], out.stderr


def test_convert_T_zero_is_refused_not_replaced_by_a_default(tmp_path):
    out = _convert(tmp_path, CHECKPOINT, "--T", "0")
    assert out.rc == 2 and "--T" in out.error_lines[0]


# ----------------------------------------------------------------------------- library inputs
@pytest.mark.parametrize("name", ["emulator", "torch", "spinnaker2"])
def test_rasters_must_be_exact_spikes_on_every_builtin_backend(monkeypatch, name):
    import fake_spinnaker2
    from conftest import random_model

    from dsqn_sdk.registry import get_backend

    fake_spinnaker2.install(monkeypatch)
    model = random_model(timing_mode="spinnaker2" if name == "spinnaker2" else "snntorch")
    be = get_backend(name)
    be.prepare(model)
    shape = (model.T_sim, model.input_size)
    good = np.zeros(shape)
    good[0, 0] = 1.0
    almost = good.copy()
    almost[0, 0] = 1 + 1e-9  # rounds to 1.0 in float32
    masked = np.ma.masked_array(np.full(shape, 1.0), mask=np.ones(shape, bool))
    objects = np.zeros(shape, dtype=object)
    assert be.infer(good).output.shape == (model.output_size,)
    for bad in (almost, masked, objects):
        with pytest.raises(SpikeInputError):
            be.infer(bad)
    if name != "spinnaker2":
        for bad in (almost[None], np.ma.masked_array(good[None]), objects[None]):
            with pytest.raises(SpikeInputError):
                be.infer_batch(bad)


def test_read_traces_refuses_links_and_special_files(tmp_path):
    from dsqn_sdk.runner import read_traces

    fifo = tmp_path / "t.h5"
    os.mkfifo(fifo)
    with pytest.raises(ValueError, match="not a regular file"):
        read_traces(fifo)
    linked = tmp_path / "linked.h5"
    with h5py.File(linked, "w") as f:
        f.attrs["trace_format"] = "dsqn-trace"
        f["episodes"] = h5py.ExternalLink(str(tmp_path / "elsewhere.h5"), "/x")
    with pytest.raises(ValueError, match="QSNN-E005"):
        read_traces(linked)


def test_nan_weight_in_a_nir_file_is_refused(tmp_path):
    assert qsnn("export-nir", str(VALID), "-o", str(tmp_path / "m.nir"), cwd=tmp_path).rc == 0
    with h5py.File(tmp_path / "m.nir", "a") as f:
        names = []
        f.visititems(lambda n, o: names.append(n) if n.endswith("/weight") and isinstance(o, h5py.Dataset) else None)
        w = f[names[0]][()]
        w.flat[0] = np.nan
        del f[names[0]]
        f[names[0]] = w
    out = qsnn("import-nir", str(tmp_path / "m.nir"), "-o", str(tmp_path / "back.qsnn"), cwd=tmp_path)
    assert out.rc == 1 and len(out.error_lines) == 1 and "NaN" in out.error_lines[0], out.stderr
    assert not (tmp_path / "back.qsnn").exists()


def test_record_memory_is_estimated_before_the_run(tmp_path):
    from conftest import random_model

    from dsqn_sdk.format import write_qsnn
    from dsqn_sdk.runner import run_model

    path = write_qsnn(random_model(T_sim=100_000, env_id="CartPole-v1"), tmp_path / "long.qsnn")
    with pytest.raises(ValueError, match="MiB of traces"):
        run_model(path, "emulator", episodes=1, record=tmp_path / "t.h5")
    assert not (tmp_path / "t.h5").exists()


def test_run_refuses_an_absurd_number_of_environments(tmp_path):
    out = qsnn_inprocess("run", str(VALID), "--num-envs", "100000", cwd=tmp_path)
    assert out.rc == 2 and "--num-envs" in out.stderr
