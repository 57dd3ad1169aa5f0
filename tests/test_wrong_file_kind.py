"""A model file handed to the reader of another kind (.qsnn, NIR graph, torch checkpoint) is named as
what it is, with the command that reads it, and nothing is written."""

from __future__ import annotations

import h5py
import numpy as np
import pytest
from cli_helpers import assert_refused

from dsqn_sdk.format import model_file_kind
from dsqn_sdk.models import shipped_model_path

QSNN = shipped_model_path("cartpole")
CHECKPOINT = QSNN.with_suffix(".pt")


@pytest.fixture(scope="module")
def nir_file(tmp_path_factory):
    import nir

    path = tmp_path_factory.mktemp("nir") / "graph.nir"
    nir.write(path, nir.NIRGraph.from_list(nir.Affine(np.eye(2, dtype=np.float32), np.zeros(2, np.float32))))
    return path


def test_the_kinds_are_told_apart(nir_file, tmp_path):
    plain = tmp_path / "plain.h5"
    with h5py.File(plain, "w") as f:
        f["data"] = np.arange(3)
    text = tmp_path / "notes.txt"
    text.write_text("hello")
    assert [model_file_kind(p) for p in (QSNN, nir_file, CHECKPOINT, plain, text, tmp_path / "missing")] == \
        ["qsnn", "nir", "zip", None, None, None]


def test_links_named_like_nir_are_not_followed_and_not_taken_for_nir(tmp_path):
    path = tmp_path / "trap.h5"
    with h5py.File(path, "w") as f:
        f["version"] = np.arange(3)
        f["node"] = h5py.ExternalLink(str(tmp_path / "elsewhere.h5"), "/")
    assert model_file_kind(path) is None


@pytest.mark.parametrize("command,source,words", [
    ("convert", "qsnn", "it is a .qsnn file, which `qsnn run` and `qsnn inspect` read"),
    ("convert", "nir", "it is a NIR graph, which `qsnn import-nir` reads"),
    ("import-nir", "qsnn", "it is a .qsnn file, which `qsnn run` and `qsnn inspect` read"),
    ("import-nir", "checkpoint", "it is a zip archive, as a torch checkpoint is, which `qsnn convert` reads"),
])
def test_a_file_of_another_kind_is_named_with_the_command_that_reads_it(command, source, words, nir_file, tmp_path):
    path = {"qsnn": QSNN, "nir": nir_file, "checkpoint": CHECKPOINT}[source]
    out = tmp_path / "out.qsnn"
    assert_refused([command, str(path), "-o", str(out)], 1, words, out)
