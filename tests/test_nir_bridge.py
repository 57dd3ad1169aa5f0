"""NIR bridge: exact .qsnn round trips, and numerical interop with snnTorch's own NIR export/import.

snnTorch 1.0.0 with nir 1.0.8 / nirtorch 2.6 needs two workarounds to export at all (found here):
per-neuron ``beta``/``threshold`` tensors (a scalar beta exports a LIF whose input type is [] and
NIR's type check rejects the Linear -> LIF edge) and ``ignore_dims=[0]`` (the batch dimension).
"""

from __future__ import annotations

import numpy as np
import pytest
import snntorch as snn
import torch
from click.testing import CliRunner
from convert_helpers import exact_float_network

from dsqn_converters import ConversionError, quantize_network
from dsqn_converters.nir_export import export_nir, write_nir_atomic
from dsqn_converters.nir_import import import_nir, read_nir
from dsqn_sdk.cli.main import cli
from dsqn_sdk.format import read_qsnn, write_qsnn
from dsqn_sdk.registry import get_backend

nir = pytest.importorskip("nir")
pytest.importorskip("nirtorch")
from snntorch.export_nir import export_to_nir  # noqa: E402
from snntorch.import_nir import import_from_nir  # noqa: E402

T = 10
pytestmark = pytest.mark.filterwarnings("ignore:nirtorch.extract_nir_graph is being deprecated:DeprecationWarning")


def _spikes(n_in, B=32, seed=0):
    return (np.random.default_rng(seed).random((B, T, n_in)) < 0.4).astype(np.float32)


def _emulate(model, x):
    with get_backend("emulator") as be:
        be.prepare(model)
        return np.asarray(be.infer_batch(x).output, dtype=np.float64)


def _run_snntorch(module, x, readout_name):
    """Feed x tick by tick through an init_hidden snnTorch module; the readout Leaky's membrane at the end."""
    for m in module.modules():
        if isinstance(m, snn.Leaky):
            m.mem = torch.zeros(0)  # fresh state (Leaky re-initialises on a shape change)
    with torch.no_grad():
        for t in range(x.shape[1]):
            module(torch.as_tensor(x[:, t]))
    return dict(module.named_modules())[readout_name].mem.double().numpy()


def _snntorch_net(readout_threshold=1e6):
    """snnTorch net, subtract reset, weights k * 2**-6 (exact), per-neuron params (see module doc)."""
    fnet = exact_float_network(beta=0.75, threshold=1.5, beta_out=0.875)
    mods = []
    for k, layer in enumerate(fnet.layers):
        fc = torch.nn.Linear(layer.n_in, layer.n_out, bias=False)
        fc.weight.data = torch.as_tensor(layer.weight, dtype=torch.float32)
        n = layer.n_out
        if layer.spiking:
            lif = snn.Leaky(beta=torch.full((n,), 0.75), threshold=torch.full((n,), 1.5), init_hidden=True)
        else:
            lif = snn.Leaky(beta=torch.full((n,), 0.875), threshold=torch.full((n,), readout_threshold),
                            init_hidden=True, reset_mechanism="none")
        mods += [fc, lif]
    return torch.nn.Sequential(*mods)


@pytest.fixture
def snntorch_nir(tmp_path):
    net = _snntorch_net()
    graph = export_to_nir(net, torch.zeros(1, 8), ignore_dims=[0])
    path = tmp_path / "snntorch.nir"
    nir.write(str(path), graph)
    return net, path


# ----------------------------------------------------------------------------- snnTorch -> NIR -> here
def test_snntorch_export_imports_and_matches_snntorch_import_from_nir(snntorch_nir, tmp_path):
    _, path = snntorch_nir
    graph = read_nir(str(path))
    model, report = import_nir(graph, T_sim=T, env_id="CartPole-v0")
    assert report.source["reset[0]"] == "assumed" and model.layers[0].meta.reset == "zero"
    assert any("readout node" in item for item in report.lost)
    x = _spikes(8)
    theirs = _run_snntorch(import_from_nir(nir.read(str(path))), x, "5")
    ours = _emulate(model, x) / model.metadata.quantization.scale[-1]
    np.testing.assert_allclose(ours, theirs, rtol=1e-5, atol=1e-5)
    assert np.ptp(theirs) > 1.0


def test_snntorch_export_with_subtract_reset_matches_the_original_network(snntorch_nir):
    net, path = snntorch_nir
    x = _spikes(8)
    original = _run_snntorch(net, x, "5")
    restored, _ = import_nir(read_nir(str(path)), T_sim=T, env_id="CartPole-v0", reset="subtract", reset_delay=True)
    ours = _emulate(restored, x) / restored.metadata.quantization.scale[-1]
    np.testing.assert_allclose(ours, original, rtol=1e-5, atol=1e-5)
    # the drift this bridge documents: snnTorch's export drops the reset mechanism and its import
    # rebuilds reset-to-zero without delay, so its own round trip changes the outputs
    round_trip = _run_snntorch(import_from_nir(nir.read(str(path))), x, "5")
    assert np.max(np.abs(round_trip - original)) > 0.1


# ----------------------------------------------------------------------------- .qsnn -> NIR -> snnTorch
def _zero_reset_model(beta_out=0.875, timing_reset_delay=False):
    fnet = exact_float_network(reset="zero", reset_delay=timing_reset_delay, beta_out=beta_out, seed=4)
    for layer in fnet.layers:  # make the scales non-trivial: not a power of two
        layer.weight = layer.weight * 0.37
    model, stats, _ = quantize_network(fnet, lam=1, rounding="nearest")
    assert not any(float(s.scale).is_integer() for s in stats)
    return model


@pytest.mark.parametrize("beta_out", [0.875, 1.0])
def test_qsnn_export_loads_in_snntorch_import_from_nir_with_matching_outputs(tmp_path, beta_out):
    model = _zero_reset_model(beta_out=beta_out)
    graph, report = export_nir(model, readout="lif")
    path = tmp_path / "m.nir"
    write_nir_atomic(graph, str(path))
    module = import_from_nir(nir.read(str(path)))
    x = _spikes(8, seed=2)
    theirs = _run_snntorch(module, x, "readout")
    ours = _emulate(model, x) / model.metadata.quantization.scale[-1]  # integer domain -> float domain
    np.testing.assert_allclose(theirs, ours, rtol=1e-4, atol=1e-4)
    assert np.ptp(ours) > 0.5


def test_integrate_and_fire_layers_export_portably_and_run_the_same_in_snntorch(tmp_path):
    """beta = 1 in a hidden layer: an IF node by default; portable, a LIF whose tau is dt x 1e12 (beta 1.0
    in float32), which snnTorch's reader runs as the same integrator."""
    fnet = exact_float_network(reset="zero", reset_delay=False, beta=1.0, beta_out=0.875, seed=5)
    model, _, _ = quantize_network(fnet, lam=1)
    graph, _ = export_nir(model)
    assert isinstance(graph.nodes["lif0"], nir.IF)
    graph, _ = export_nir(model, portable=True)
    assert isinstance(graph.nodes["lif0"], nir.LIF)
    np.testing.assert_allclose(graph.nodes["lif0"].tau, graph.metadata["qsnn"]["dt"] * 1e12, rtol=1e-6)
    path = tmp_path / "if.nir"
    write_nir_atomic(graph, str(path))
    x = _spikes(8, seed=3)
    theirs = _run_snntorch(import_from_nir(nir.read(str(path))), x, "readout")
    ours = _emulate(model, x) / model.metadata.quantization.scale[-1]
    np.testing.assert_allclose(theirs, ours, rtol=1e-4, atol=1e-4)
    assert np.ptp(ours) > 0.5


def test_a_layer_mixing_integrators_and_leaky_neurons_is_refused_with_the_layer_named():
    fnet = exact_float_network(reset="zero", reset_delay=False)
    fnet.layers[0].beta = np.where(np.arange(fnet.layers[0].n_out) % 2 == 0, 1.0, 0.75)
    model, _, _ = quantize_network(fnet, lam=1)
    with pytest.raises(ConversionError, match="mixing beta = 1") as info:
        export_nir(model)
    assert info.value.layer == "0"


def test_subtract_model_export_reports_the_reset_loss(tmp_path):
    model, _, _ = quantize_network(exact_float_network(), lam=1)
    _, report = export_nir(model)
    assert any("reset 'subtract'" in item for item in report.lost)
    assert any("reset_delay=True" in item for item in report.lost)
    assert any("T_sim=10" in item for item in report.lost)
    assert report.convention["dt"] == 1e-4 and report.convention["tau"] == "dt / (1 - beta)"


# ----------------------------------------------------------------------------- .qsnn -> NIR -> .qsnn
@pytest.mark.parametrize("weights", ["float", "integer"])
@pytest.mark.parametrize("readout", ["li", "lif"])
@pytest.mark.parametrize("timing_mode", ["snntorch", "spinnaker2"])
def test_qsnn_nir_qsnn_round_trip_is_exact(tmp_path, weights, readout, timing_mode):
    fnet = exact_float_network(timing_mode=timing_mode, bias=True, seed=7)
    for layer in fnet.layers:
        layer.weight = layer.weight * 0.61
    model, _, _ = quantize_network(fnet, lam="2,2,1", max_mode="global", rounding="floor")
    graph, _ = export_nir(model, weights=weights, readout=readout)
    write_nir_atomic(graph, str(tmp_path / "m.nir"))
    back, report = import_nir(read_nir(str(tmp_path / "m.nir")))
    assert report.restored_from_metadata
    for a, b in zip(model.layers, back.layers):
        assert np.array_equal(a.weight, b.weight)
        assert np.array_equal(a.threshold, b.threshold) and np.array_equal(a.beta, b.beta)
        assert np.array_equal(a.bias, b.bias)
        assert a.meta == b.meta
    assert np.array_equal(model.feature_scale, back.feature_scale)
    assert back.metadata.model_dump(exclude={"root"}) == model.metadata.model_dump(exclude={"root"})


def test_cli_export_then_import(tmp_path):
    model, _, _ = quantize_network(exact_float_network(), lam=1)
    src = write_qsnn(model, tmp_path / "a.qsnn")
    r1 = CliRunner().invoke(cli, ["export-nir", str(src), str(tmp_path / "a.nir")])
    assert r1.exit_code == 0, r1.output
    assert "not expressible in NIR: reset 'subtract'" in r1.output
    r2 = CliRunner().invoke(cli, ["import-nir", str(tmp_path / "a.nir"), str(tmp_path / "b.qsnn")])
    assert r2.exit_code == 0, r2.output
    back = read_qsnn(tmp_path / "b.qsnn")
    assert all(np.array_equal(a.weight, b.weight) for a, b in zip(model.layers, back.layers))


def test_cli_import_without_metadata_needs_T_and_env(snntorch_nir, tmp_path):
    _, path = snntorch_nir
    out = tmp_path / "x.qsnn"
    r = CliRunner().invoke(cli, ["import-nir", str(path), str(out)])
    assert r.exit_code == 1 and "T_sim" in r.output and not out.exists()
    r = CliRunner().invoke(cli, ["import-nir", str(path), str(out), "--T", "10", "--env", "CartPole-v0", "--json"])
    assert r.exit_code == 0, r.output
    assert read_qsnn(out).T_sim == 10


def _graph(nodes, edges):
    return nir.NIRGraph(nodes=nodes, edges=edges, type_check=False)


def test_unsupported_graphs_are_refused_with_the_node_named():
    w = np.ones((2, 2), np.float32)
    inp, out = nir.Input(input_type={"input": np.array([2])}), nir.Output(output_type={"output": np.array([2])})
    leaky = nir.LIF(tau=np.full(2, 5e-4), r=np.full(2, 5.0), v_leak=np.full(2, 0.1), v_threshold=np.ones(2),
                    v_reset=np.zeros(2))
    li = nir.LI(tau=np.full(2, 5e-4), r=np.full(2, 5.0), v_leak=np.zeros(2))
    g = _graph({"input": inp, "fc": nir.Linear(weight=w), "lif": leaky, "fc2": nir.Linear(weight=w), "li": li,
                "output": out}, [("input", "fc"), ("fc", "lif"), ("lif", "fc2"), ("fc2", "li"), ("li", "output")])
    with pytest.raises(ConversionError, match="v_leak") as exc:
        import_nir(g, T_sim=5, env_id="MountainCar-v0")
    assert exc.value.layer == "lif"
    cyc = _graph({"input": inp, "fc": nir.Linear(weight=w), "li": li, "output": out},
                 [("input", "fc"), ("fc", "li"), ("li", "fc"), ("li", "output")])
    with pytest.raises(ConversionError, match="branches|cycle"):
        import_nir(cyc, T_sim=5, env_id="MountainCar-v0")


def test_bad_nir_file_is_a_clear_error(tmp_path):
    (tmp_path / "bad.nir").write_bytes(b"not hdf5")
    r = CliRunner().invoke(cli, ["import-nir", str(tmp_path / "bad.nir"), str(tmp_path / "o.qsnn"),
                                 "--T", "5", "--env", "CartPole-v0"])
    assert r.exit_code == 1 and "QSNN-E002" in r.output and "Traceback" not in r.output
