"""The fast training path must give the same Q-values and gradients as the snnTorch modules."""

from __future__ import annotations

import pytest
import torch

from dsqn_sdk.torch_dsqn import DSQN, DSQNConfig
from dsqn_sdk.training.agent import init_weights
from dsqn_sdk.training.fast_forward import fast_q_values, supports_fast_path


def _net(sizes, T, *, reset="subtract", beta_out=1.0, bias=False, seed=0, gain=2.0, reset_delay=True):
    cfg = DSQNConfig(env_id="test", layer_sizes=list(sizes), T_sim=T, reset=reset, beta_out=beta_out, bias=bias,
                     feature_scale=[1.0] * (sizes[0] // 2), reset_delay=reset_delay)
    net = DSQN(cfg)
    gen = torch.Generator().manual_seed(seed)
    init_weights(net, "gain", gain, gen)
    if bias:
        with torch.no_grad():
            for fc in net.fcs:
                fc.bias.normal_(0.0, 0.1, generator=gen)
    return net


def _raster(B, T, n, seed, density=0.4):
    gen = torch.Generator().manual_seed(seed + 100)
    return (torch.rand(B, T, n, generator=gen) < density).float()


def _compare(net, raster):
    q_ref = net(raster)
    q_fast = fast_q_values(net, raster)
    # a loss that weights actions differently, so each output's gradient path is exercised
    w = torch.linspace(0.5, 1.5, q_ref.shape[1])
    g_ref = torch.autograd.grad((q_ref.square() * w).sum(), list(net.parameters()))
    g_fast = torch.autograd.grad((q_fast.square() * w).sum(), list(net.parameters()))
    return q_ref, q_fast, g_ref, g_fast


@pytest.mark.parametrize("reset,reset_delay", [("subtract", True), ("zero", False), ("subtract", False)])
@pytest.mark.parametrize("sizes,T", [((8, 64, 64, 2), 10), ((12, 256, 256, 3), 20), ((6, 32, 16, 24, 4), 7)])
def test_outputs_and_gradients_match_snntorch_modules(sizes, T, reset, reset_delay):
    net = _net(sizes, T, reset=reset, reset_delay=reset_delay)
    q_ref, q_fast, g_ref, g_fast = _compare(net, _raster(32, T, sizes[0], seed=1))
    assert q_ref.abs().max() > 0.1  # the hidden layers actually fire
    torch.testing.assert_close(q_fast, q_ref, rtol=1e-5, atol=1e-5)
    for a, b in zip(g_fast, g_ref):
        assert b.abs().max() > 0  # gradients flow through every layer
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5 * float(b.abs().max()))


@pytest.mark.parametrize("reset_delay", [True, False])
@pytest.mark.parametrize("reset,beta_out,bias", [("zero", 1.0, False), ("subtract", 1.0, True), ("subtract", 0.7, True),
                                             ("zero", 0.9, True)])
def test_variants_match_snntorch_modules(reset, beta_out, bias, reset_delay):
    net = _net((8, 48, 40, 3), 9, reset=reset, beta_out=beta_out, bias=bias, seed=3, reset_delay=reset_delay)
    q_ref, q_fast, g_ref, g_fast = _compare(net, _raster(16, 9, 8, seed=4))
    torch.testing.assert_close(q_fast, q_ref, rtol=1e-5, atol=1e-5)
    for a, b in zip(g_fast, g_ref):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5 * float(b.abs().max()))


def test_analog_current_input_matches():
    net = _net((8, 64, 64, 2), 10, seed=5)
    gen = torch.Generator().manual_seed(6)
    raster = torch.rand(1, 1, 8, generator=gen).expand(20, 10, 8).contiguous() * torch.rand(20, 1, 1, generator=gen)
    q_ref, q_fast, g_ref, g_fast = _compare(net, raster)
    torch.testing.assert_close(q_fast, q_ref, rtol=1e-5, atol=1e-5)
    for a, b in zip(g_fast, g_ref):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5 * float(b.abs().max()))


def test_gradient_flows_to_layer_input_of_a_deeper_net():
    """Gradient w.r.t. the raster itself (the input-gradient matmul of the first layer)."""
    net = _net((4, 16, 16, 2), 6, seed=7)
    raster = _raster(8, 6, 4, seed=8).requires_grad_(True)
    (g_ref,) = torch.autograd.grad(net(raster).sum(), raster)
    raster2 = raster.detach().clone().requires_grad_(True)
    (g_fast,) = torch.autograd.grad(fast_q_values(net, raster2).sum(), raster2)
    torch.testing.assert_close(g_fast, g_ref, rtol=1e-4, atol=1e-6)


def test_no_delay_kernel_follows_snntorch_leaky_by_hand():
    """reset_delay=False, beta 0.8, threshold 0.5, input 1.2 then 0, 0. Subtract: the spike leaves v = 0.7 > 0.5,
    so the next tick subtracts once more before its test (u = 0.8*0.7 - 0.5 = 0.06, no spike; v = 0.56); zero
    reset: v = 0 after the spike."""
    import numpy as np
    import snntorch as snn

    from dsqn_sdk.training.lif_kernels import lif_forward_no_delay

    current = np.array([[1.2], [0.0], [0.0]], np.float32)
    expected_u = {"subtract": [1.2, 0.06, 0.8 * 0.56 - 0.5], "zero": [1.2, 0.0, 0.0]}
    for zero_reset, reset in ((False, "subtract"), (True, "zero")):
        mems, spikes, resets = current.copy(), np.empty_like(current), np.empty_like(current)
        lif_forward_no_delay(mems, spikes, resets, np.float32(0.8), np.float32(0.5), zero_reset)
        np.testing.assert_allclose(mems[:, 0], expected_u[reset], rtol=1e-6, atol=1e-7)
        assert spikes[:, 0].tolist() == [1.0, 0.0, 0.0]
        assert resets[:, 0].tolist() == ([0.0, 1.0, 1.0] if reset == "subtract" else [0.0, 0.0, 0.0])
        lif = snn.Leaky(beta=0.8, threshold=0.5, reset_mechanism=reset, reset_delay=False)
        mem = torch.zeros(1)
        for t in range(3):
            spk, mem = lif(torch.as_tensor(current[t]), mem)
            assert float(spk) == spikes[t, 0]
        assert float(mem) == pytest.approx(float(mems[2, 0] - (spikes[2, 0] - resets[2, 0]) *
                                                 (0.5 if reset == "subtract" else mems[2, 0])), abs=1e-7)


def test_unsupported_networks_are_refused():
    import snntorch.surrogate as surrogate

    cfg = DSQNConfig(env_id="t", layer_sizes=[4, 8, 2], feature_scale=[1, 1], reset_delay=False)
    assert supports_fast_path(DSQN(cfg))[0]
    cfg = DSQNConfig(env_id="t", layer_sizes=[4, 8, 2], feature_scale=[1, 1])
    ok, why = supports_fast_path(DSQN(cfg, spike_grad=surrogate.fast_sigmoid()))
    assert not ok and "surrogate" in why
    assert supports_fast_path(DSQN(cfg))[0]
