"""The NIR interop matrix against the real libraries (no mocks): snnTorch, spikingjelly, norse, spyx, rockpool.

Export: the shipped checkpoints converted with reset zero and no reset delay, exported portably,
run in each library on 300 observations of each task, compared with the emulator (spyx: the shipped
subtract-reset model; rockpool: the shipped spinnaker2 model).
Import: a DSQN-shaped network built in each library, exported by that library, imported here.
A library that is not installed is skipped with the reason. scripts/nir_interop_matrix.py prints
the same comparisons as a table.
"""

from __future__ import annotations

import os
import stat
from importlib.resources import files

import numpy as np
import pytest
from click.testing import CliRunner
from convert_helpers import exact_float_network, output_args
from support import nir_interop as interop

from dsqn_converters import ConversionError, quantize_network
from dsqn_converters.nir_export import export_nir, portability_problems
from dsqn_sdk.cli.main import cli
from dsqn_sdk.format import read_qsnn, write_qsnn

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning", "ignore::UserWarning")
N_OBS = 300
ACTION_TARGET = 0.99
READOUT_TARGET = 1e-5


def _need(library):
    reason = interop.library_status(library)
    if reason:
        pytest.skip(reason)


@pytest.fixture(scope="module", params=["cartpole", "acrobot"])
def shipped(request):
    model = interop.zero_reset_shipped_model(request.param)
    return model, interop.task_rasters(model, N_OBS)


@pytest.mark.parametrize("library", interop.LIBRARIES)
def test_export_direction_agrees_with_the_emulator(shipped, library):
    _need(library)
    model, rasters = shipped
    if library in ("spyx", "rockpool"):  # the shipped subtract-reset model, resp. the shipped spinnaker2 model
        model = interop.export_model(library, model.metadata.task.env_id.split("-")[0].lower())
        rasters = interop.task_rasters(model, N_OBS)
    a = interop.export_agreement(library, model, rasters)
    assert a.n == N_OBS
    assert a.action_agreement >= ACTION_TARGET, a.row()
    assert a.max_readout_error <= READOUT_TARGET, a.row()


def test_norse_without_its_correction_shows_the_deviation(shipped):
    """norse ignores r: the uncorrected graph's readout is off by the factor dt/tau (here 1e-12)."""
    _need("norse")
    model, rasters = shipped
    a = interop.export_agreement("norse", model, rasters, corrected=False)
    assert a.max_readout_error > 0.5


@pytest.fixture(scope="module")
def cartpole_rasters():
    return interop.task_rasters(interop.zero_reset_shipped_model("cartpole"), N_OBS, seed=1)


@pytest.mark.parametrize("library", interop.IMPORT_LIBRARIES)
def test_import_direction_reproduces_the_library(library, tmp_path, cartpole_rasters):
    _need(library)
    a = interop.import_agreement(library, cartpole_rasters, path=tmp_path / f"{library}.nir")
    assert a.action_agreement >= ACTION_TARGET, a.row()
    assert a.max_readout_error <= READOUT_TARGET, a.row()


def test_rockpool_exact_decay_is_read_exactly_after_its_correction(tmp_path, cartpole_rasters):
    """rockpool decays by exp(-dt/tau) and writes its own r; writer='rockpool' reads that (no spikes here)."""
    _need("rockpool")
    a = interop.import_agreement("rockpool", cartpole_rasters, threshold=1e5, path=tmp_path / "r.nir")
    assert a.action_agreement == 1.0 and a.max_readout_error <= READOUT_TARGET, a.row()


def test_rockpool_subtract_reset_is_not_the_snntorch_timing_one(cartpole_rasters):
    """rockpool tests v after decay and input and subtracts once: the spinnaker2 timing's neuron. The snntorch
    timing's subtract reset (snnTorch's Leaky) subtracts once more while v stays above the threshold."""
    _need("rockpool")
    fix = interop.IMPORT_CORRECTIONS["rockpool"]
    a = interop.import_agreement("rockpool", cartpole_rasters, correction=interop.ImportCorrection(
        dt=fix.dt, reset_delay=False, timing_mode="snntorch", writer=fix.writer))
    assert a.action_agreement < ACTION_TARGET and a.max_readout_error > 1e-3, a.row()


@pytest.fixture(scope="module")
def rockpool_file(tmp_path_factory):
    import nir

    net = interop.build_rockpool(interop.dsqn_weights((8, 64, 64, 2)), 0.8, 0.5, 0.875)
    path = tmp_path_factory.mktemp("rockpool") / "r.nir"
    nir.write(str(path), net.graph)
    return net, path


def test_rockpool_files_fail_nirs_strict_type_check_but_import_as_rockpool_runs_them(rockpool_file, tmp_path,
                                                                                      cartpole_rasters):
    _need("rockpool")
    import nir

    net, path = rockpool_file
    with pytest.raises(Exception):
        nir.read(str(path))
    out = tmp_path / "r.qsnn"
    r = CliRunner().invoke(cli, ["import-nir", str(path), "-o", str(out), "--T", str(cartpole_rasters.shape[1]),
                                 "--env", "CartPole-v0", "--writer", "rockpool", "--json"])
    assert r.exit_code == 0, r.output
    model = read_qsnn(out)
    assert model.metadata.timing.mode == "spinnaker2" and model.layers[0].meta.reset == "subtract"
    a = interop.compare("rockpool", "import", interop.emulator_readout(model, cartpole_rasters),
                        net.run(cartpole_rasters))
    assert a.action_agreement == 1.0 and a.max_readout_error <= READOUT_TARGET, a.row()


def test_rockpool_import_refuses_a_dt_its_r_does_not_imply(rockpool_file, tmp_path):
    _need("rockpool")
    _, path = rockpool_file
    out = tmp_path / "r.qsnn"
    r = CliRunner().invoke(cli, ["import-nir", str(path), "-o", str(out), "--T", "10", "--env", "CartPole-v0",
                                 "--writer", "rockpool", "--dt", "1e-4"])
    assert r.exit_code == 1 and len(r.output.strip().splitlines()) == 1, r.output
    assert "NIR-E106" in r.output and "dt = 0.001" in r.output and not out.exists()


def test_rockpool_from_nir_fails_on_lif_and_needs_one_spike_per_step(shipped):
    """Why --reader rockpool writes CubaLIF nodes, and why the user sets max_spikes_per_dt = 1 after from_nir."""
    _need("rockpool")
    from rockpool.nn.modules.torch.nir import from_nir

    graph, _ = export_nir(shipped[0], portable=True)
    with pytest.raises(AttributeError, match="tau_mem"):
        from_nir(graph)
    model = interop.export_model("rockpool", shipped[0].metadata.task.env_id.split("-")[0].lower())
    a = interop.rockpool_default_spikes_agreement(model, interop.task_rasters(model, 100))
    assert a.action_agreement < 0.9, a.row()


def test_rockpool_reader_refuses_what_rockpool_runs_otherwise(shipped, tmp_path):
    zero = shipped[0]
    with pytest.raises(ConversionError, match="rockpool always subtracts"):
        export_nir(zero, reader="rockpool")
    src = write_qsnn(read_qsnn(files("dsqn_sdk.models") / "cartpole.qsnn"), tmp_path / "m.qsnn")
    r = CliRunner().invoke(cli, ["export-nir", str(src), "-o", str(tmp_path / "m.nir"), "--reader", "rockpool"])
    assert r.exit_code == 1 and "--timing spinnaker2" in r.output and not (tmp_path / "m.nir").exists()


def test_rockpool_export_through_a_file_runs_in_rockpool_as_in_the_emulator(tmp_path):
    _need("rockpool")
    import nir

    r = CliRunner().invoke(cli, ["export-nir", str(files("dsqn_sdk.models") / "cartpole-s2.qsnn"),
                                 "-o", str(tmp_path / "m.nir"), "--reader", "rockpool"])
    assert r.exit_code == 0 and "max_spikes_per_dt = 1" in r.output, r.output
    graph = nir.read(str(tmp_path / "m.nir"))
    assert {type(v).__name__ for v in graph.nodes.values()} == {"Input", "Linear", "CubaLIF", "Output"}
    model = read_qsnn(files("dsqn_sdk.models") / "cartpole-s2.qsnn")
    rasters = interop.task_rasters(model, 100, seed=2)
    a = interop.compare("rockpool", "export", interop.run_graph("rockpool", graph, rasters),
                        interop.emulator_readout(model, rasters))
    assert a.action_agreement >= ACTION_TARGET and a.max_readout_error <= READOUT_TARGET, a.row()


def test_cli_reader_and_writer_choices_are_the_bridge_lists():
    import click

    from dsqn_converters.nir_export import READERS
    from dsqn_converters.nir_import import WRITERS

    export, imp = (cli.get_command(click.Context(cli), name) for name in ("export-nir", "import-nir"))
    reader = next(p for p in export.params if p.name == "reader")
    writer = next(p for p in imp.params if p.name == "writer")
    assert tuple(reader.type.choices) == READERS and tuple(writer.type.choices) == WRITERS


def test_spikingjelly_import_needs_its_comparison_correction(tmp_path):
    """spikingjelly fires on v >= threshold; with k * 2**-6 weights v hits the threshold exactly."""
    _need("spikingjelly")
    rasters = interop.task_rasters(interop.zero_reset_shipped_model("cartpole"), 100, seed=1)
    exact = interop.import_agreement("spikingjelly", rasters)
    uncorrected = interop.import_agreement("spikingjelly", rasters, correction=interop.ImportCorrection(
        dt=interop.IMPORT_CORRECTIONS["spikingjelly"].dt, fires_on=">"))
    assert exact.max_readout_error <= READOUT_TARGET < 1e-3 < uncorrected.max_readout_error


# ----------------------------------------------------------------------------- portable export
def test_portable_export_refuses_what_readers_do_not_share(tmp_path):
    model = read_qsnn(files("dsqn_sdk.models") / "cartpole.qsnn")
    problems = portability_problems(model)
    assert any("subtract" in p for p in problems) and any("reset_delay" in p for p in problems)
    with pytest.raises(ConversionError, match="not portable"):
        export_nir(model, portable=True)
    src = write_qsnn(model, tmp_path / "m.qsnn")
    out = tmp_path / "m.nir"
    out.write_bytes(b"old")
    r = CliRunner().invoke(cli, ["export-nir", str(src), *output_args("export-nir", out), "--portable"])
    assert r.exit_code == 1 and len(r.output.strip().splitlines()) == 1 and "reset 'subtract'" in r.output
    assert out.read_bytes() == b"old" and sorted(p.name for p in tmp_path.iterdir()) == ["m.nir", "m.qsnn"]


def test_portable_export_writes_a_lif_readout_and_one_value_per_layer():
    import nir

    model, _, _ = quantize_network(exact_float_network(reset="zero", reset_delay=False), lam=1)
    graph, report = export_nir(model, portable=True)
    assert isinstance(graph.nodes["readout"], nir.LIF) and not report.corrections
    for key in ("lif0", "lif1"):
        assert isinstance(graph.nodes[key], nir.LIF) and np.unique(graph.nodes[key].v_threshold).size == 1
    assert all(graph.nodes[k].weight.dtype == np.float32 for k in ("fc0", "fc1", "fc2"))
    g_norse, rep = export_nir(model, reader="norse")
    assert np.all(np.asarray(g_norse.nodes["lif0"].r) == 1.0) and "norse" in rep.corrections[0]
    np.testing.assert_allclose(g_norse.nodes["fc0"].weight,
                               graph.nodes["fc0"].weight * np.asarray(graph.nodes["lif0"].r)[:, None], rtol=1e-6)


def test_exported_files_get_the_permissions_of_qsnn_files(tmp_path):
    model, _, _ = quantize_network(exact_float_network(reset="zero", reset_delay=False), lam=1)
    src = write_qsnn(model, tmp_path / "m.qsnn")
    old = os.umask(0o022)
    try:
        r = CliRunner().invoke(cli, ["export-nir", str(src), str(tmp_path / "m.nir")])
    finally:
        os.umask(old)
    assert r.exit_code == 0, r.output
    assert stat.S_IMODE((tmp_path / "m.nir").stat().st_mode) == 0o644
    (tmp_path / "m.nir").chmod(0o600)  # replacing a file keeps its mode, as write_qsnn does
    CliRunner().invoke(cli, ["export-nir", str(src), str(tmp_path / "m.nir")])
    assert stat.S_IMODE((tmp_path / "m.nir").stat().st_mode) == 0o600


@pytest.mark.slow
def test_train_and_convert_with_zero_reset_make_a_portable_model(tmp_path):
    ckpt = tmp_path / "c.pt"
    r = CliRunner().invoke(cli, ["train", "--env", "CartPole-v0", "-o", str(ckpt), "--arch", "8,16,2", "--T", "3",
                                 "--max-steps", "60", "--batch", "16", "--eval-episodes", "1", "--quiet",
                                 "--reset", "zero", "--no-reset-delay"])
    assert r.exit_code == 0, r.output
    out = tmp_path / "c.qsnn"
    r = CliRunner().invoke(cli, ["convert", str(ckpt), "-o", str(out), "--check-observations", "0"])
    assert r.exit_code == 0, r.output
    model = read_qsnn(out)
    assert not model.metadata.timing.reset_delay and model.layers[0].meta.reset == "zero"
    assert portability_problems(model) == []
    r = CliRunner().invoke(cli, ["export-nir", str(out), str(tmp_path / "c.nir"), "--portable"])
    assert r.exit_code == 0 and "portable" in r.output


def test_snntorch_integrator_readout_is_refused_naming_the_node_and_the_cause():
    """snnTorch exports a beta = 1 Leaky as tau = r = inf; the gain r dt / tau is NaN, and the error says why."""
    _need("snntorch")
    from dsqn_converters.nir_import import import_nir
    from dsqn_converters.nir_reading import NIRReadError

    net = interop.build_snntorch(interop.dsqn_weights((8, 16, 2)), 0.8, 0.5, 1.0)
    with pytest.raises(NIRReadError) as exc:
        import_nir(net.graph, T_sim=5, env_id="CartPole-v0")
    assert exc.value.code == "NIR-E106" and exc.value.layer == "3" and "infinite tau or r" in str(exc.value)
    assert "weight" not in str(exc.value).split(":")[1]


def test_spyx_refuses_a_zero_reset_model_and_cannot_run_one(shipped):
    _need("spyx")
    model, rasters = shipped
    with pytest.raises(ConversionError, match="spyx always subtracts"):
        export_nir(model, reader="spyx")
    a = interop.export_agreement("spyx", model, rasters, portable=False)
    assert a.action_agreement < 0.9  # the deviation the refusal prevents


def test_spyx_import_without_its_reading_is_wrong(cartpole_rasters):
    """spyx's to_nir writes r = beta (NIR reads an input gain beta (1 - beta)) and its LIF subtracts with the delay:
    read as NIR says (at the right dt), or without the reset delay, the import is not what spyx computes."""
    _need("spyx")
    plain = interop.import_agreement("spyx", cartpole_rasters, correction=interop.ImportCorrection(dt=interop.SPYX_DT))
    assert plain.action_agreement < 0.9 and plain.max_readout_error > 0.5, plain.row()
    no_delay = interop.import_agreement("spyx", cartpole_rasters, correction=interop.ImportCorrection(
        dt=None, reset_delay=False, writer="spyx"))
    assert no_delay.max_readout_error > 1e-2, no_delay.row()


def test_spyx_file_imports_with_its_writer_through_the_cli(tmp_path, cartpole_rasters):
    """qsnn import-nir --writer spyx on a file spyx's to_nir wrote: the emulator reproduces spyx's readout."""
    import nir

    _need("spyx")
    net = interop.build_spyx(interop.dsqn_weights((8, 64, 64, 2)), 0.8, 0.5, 0.875)
    path = tmp_path / "s.nir"
    nir.write(str(path), net.graph)
    r = CliRunner().invoke(cli, ["import-nir", str(path), "-o", str(tmp_path / "s.qsnn"), "--T",
                                 str(cartpole_rasters.shape[1]), "--env", "CartPole-v0", "--writer", "spyx"])
    assert r.exit_code == 0, r.output
    model = read_qsnn(tmp_path / "s.qsnn")
    assert [layer.meta.reset for layer in model.layers[:2]] == ["subtract", "subtract"]
    assert model.metadata.timing.reset_delay
    a = interop.compare("spyx", "import", interop.emulator_readout(model, cartpole_rasters), net.run(cartpole_rasters))
    assert a.action_agreement >= ACTION_TARGET and a.max_readout_error <= READOUT_TARGET, a.row()
    bad = CliRunner().invoke(cli, ["import-nir", str(path), "-o", str(tmp_path / "t.qsnn"), "--T", "16",
                                   "--env", "CartPole-v0", "--writer", "spyx", "--dt", "1e-4"])
    assert bad.exit_code == 1 and len(bad.output.strip().splitlines()) == 1, bad.output
    assert "NIR-E106" in bad.output and "dt = 1" in bad.output
    assert not (tmp_path / "t.qsnn").exists()
