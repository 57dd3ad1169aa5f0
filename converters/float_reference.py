"""The float model the fidelity check compares a converted file against.

* timing mode ``snntorch``: the DSQN itself (``dsqn_sdk.torch_dsqn.DSQN``, snnTorch
  ``nn.Linear`` + ``snn.Leaky`` modules) with the float weights and each layer's
  own beta, threshold and reset;
* timing mode ``spinnaker2``: the same float network run with the spinnaker2-mode
  tick equations of spec/qsnn-format.md (a spike emitted at tick t reaches the next
  layer at tick t + 1, reset applied in the tick of the spike, bias added every
  tick; the same order of operations as ``dsqn_backends.emulator``), in float64 NumPy.

Both return Q-values in the float domain, shape (B, n_actions).
"""

from __future__ import annotations

import numpy as np

from dsqn_sdk.neurons import lif_step_spinnaker2, readout_step

from .float_network import FloatNetwork


def snntorch_dsqn(net: FloatNetwork):
    """A ``DSQN`` holding ``net``'s float parameters (per-layer beta/threshold/reset kept)."""
    import snntorch as snn
    import torch

    from dsqn_sdk.torch_dsqn import DSQN, DSQNConfig

    hidden = net.layers[:-1]
    first = hidden[0] if hidden else net.layers[0]
    cfg = DSQNConfig(
        env_id=net.env_id, layer_sizes=net.layer_sizes, T_sim=net.T_sim,
        beta=float(np.asarray(first.beta).reshape(-1)[0]),
        threshold=float(np.asarray(first.threshold).reshape(-1)[0]),
        reset=first.reset if first.reset in ("subtract", "zero") else "subtract",
        reset_delay=net.reset_delay, beta_out=float(np.asarray(net.layers[-1].beta).reshape(-1)[0]),
        bias=any(layer.bias is not None for layer in net.layers), generator=net.generator,
        feature_scale=[float(v) for v in net.feature_scale], clip_max=net.clip_max, timing_mode=net.timing_mode,
        tick_s=net.tick_s)
    model = DSQN(cfg)
    with torch.no_grad():
        for k, layer in enumerate(net.layers):
            fc = model.fcs[k]
            fc.weight.copy_(torch.as_tensor(layer.weight, dtype=torch.float32))
            if fc.bias is not None:
                b = layer.bias if layer.bias is not None else np.zeros(layer.n_out)
                fc.bias.copy_(torch.as_tensor(b, dtype=torch.float32))
            beta = torch.as_tensor(np.asarray(layer.beta, dtype=np.float32))
            if layer.spiking:
                thr = torch.as_tensor(np.asarray(layer.threshold, dtype=np.float32))
                model.lifs[k] = snn.Leaky(beta=beta, threshold=thr, reset_mechanism=layer.reset,
                                          reset_delay=net.reset_delay)
            else:
                model.lifs[k] = snn.Leaky(beta=beta, threshold=1.0, reset_mechanism="none")
    return model.eval()


def spinnaker2_float_q(net: FloatNetwork, rasters: np.ndarray) -> np.ndarray:
    """Q-values of the float network under the spinnaker2 tick equations, (B, n_actions).

    As the reference emulator (py-spinnaker2 ``lif_no_delay``): every projection,
    the input's included, delays by one tick, so with L layers the run lasts
    T_sim + L ticks; the equations are the ``spinnaker2`` timing mode of
    :mod:`dsqn_sdk.neurons`, whose step functions it runs here in float64 on the float weights.
    """
    x_in = np.asarray(rasters, dtype=np.float64)
    B, T, n_in = x_in.shape
    L = len(net.layers)
    v = [np.zeros((B, layer.n_out)) for layer in net.layers]
    held = [np.zeros((B, layer.n_out)) for layer in net.layers[:-1]]
    zeros_in = np.zeros((B, n_in))
    for t in range(T + L):
        inputs = [x_in[:, t - 1] if 1 <= t <= T else zeros_in] + held
        currents = []
        for k, layer in enumerate(net.layers):
            cur = inputs[k] @ np.asarray(layer.weight, dtype=np.float64).T
            currents.append(cur if layer.bias is None else cur + layer.bias)
        for k, layer in enumerate(net.layers):
            beta = np.asarray(layer.beta, dtype=np.float64)
            if not layer.spiking:
                v[k] = readout_step(v[k], currents[k], beta)
                continue
            thr = np.asarray(layer.threshold, dtype=np.float64)
            v[k], s = lif_step_spinnaker2(v[k], currents[k], thr, beta, layer.reset)
            held[k] = s.astype(np.float64)
    return v[-1]


def float_q_values(net: FloatNetwork, rasters: np.ndarray, timing_mode: str | None = None) -> np.ndarray:
    """Float-domain Q-values (B, n_actions) for rasters (B, T_sim, n_inputs) in the given timing mode."""
    mode = timing_mode or net.timing_mode
    if mode == "spinnaker2":
        return spinnaker2_float_q(net, rasters)
    if mode != "snntorch":
        raise ValueError(f"unknown timing mode {mode!r}")
    import torch

    model = snntorch_dsqn(net)
    with torch.no_grad():
        q = model(torch.as_tensor(np.asarray(rasters, dtype=np.float32)))
    return q.double().numpy()
