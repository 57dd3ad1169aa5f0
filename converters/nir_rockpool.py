"""rockpool's reading of NIR, both ways (rockpool 3.1, ``rockpool.nn.modules.torch.nir``).

What rockpool's neurons compute per step of ``dt`` (``LIFNeuronTorch.forward``, float32)::

    v <- exp(-dt/tau) v + I
    n = [v >= threshold] * floor(v / threshold), at most max_spikes_per_dt (default 2**16)
    v <- v - n threshold

With ``max_spikes_per_dt = 1`` this is the ``.qsnn`` neuron of the ``spinnaker2`` timing mode with the
subtract reset (test ``u = beta v + I``, subtract the threshold in the same tick), firing on ``>=``
where the ``.qsnn`` test is ``>``. rockpool runs every layer in the same step; the ``spinnaker2``
mode's one tick per projection shifts layer k by k + 1 ticks, which leaves the final readout of a
chain without biases unchanged (the format specification, "Timing mode spinnaker2"). The
``snntorch`` mode's subtract reset without delay differs: snnTorch's ``Leaky`` subtracts the
threshold once more, before the test, while the membrane is still above it after a reset.

Import, files from ``to_nir``: ``LIFNeuronTorch`` is written as ``nir.LIF(tau=tau_mem,
r=tau exp(-dt/tau) / dt, v_leak=0)`` (its bias is dropped), ``ExpSynTorch`` (``i <- exp(-dt/tau)
(i + x)``) as ``nir.LI`` with the same ``r``. :func:`read_rockpool_graph` recovers ``dt`` from ``r``
and rewrites these nodes into the bridge's forward-Euler reading.

Export, files for ``from_nir``: it fails on every ``nir.LIF`` (it reads ``node.tau_mem``). It reads
``nir.CubaLIF`` as ``LIFTorch`` at ``dt = min(tau_mem / (1 + r))``, which adds the input to a
synaptic current and decays that current before it reaches the membrane:
``i <- exp(-dt/tau_syn) (i + W x)``, ``v <- exp(-dt/tau_mem) v + i``. :func:`write_for_rockpool`
writes each LIF as such a CubaLIF with an instantaneous synapse: ``exp(-dt/tau_syn) = e**-32``,
and the weights are divided by it, so that ``i = W x`` up to ``e**-32`` of the previous step's
current.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .float_network import ConversionError
from .nir_reading import agreed_dt, nir_error, node_dt

READING = {"reset": "subtract", "reset_delay": False, "fires_on": ">=", "timing_mode": "spinnaker2"}
"""how ``import_nir(writer='rockpool')`` reads a rockpool file, where an option does not say otherwise"""
SYNAPSE_DECAY_EXPONENT = 32
"""export: the CubaLIF synapse decays by e**-32 per step (dt / tau_syn = 32: instantaneous, weights scaled back)"""
_INTEGRATOR_TAU_FACTOR = 1e12  # as nir_common.INTEGRATOR_TAU_FACTOR: tau >= dt x 1e12 is beta = 1
_NEVER_FIRES = 1e29  # thresholds at or above this are a readout that never fires (nir_export: 1e30)


# ----------------------------------------------------------------------------- import
def implied_dt(tau: np.ndarray, r: np.ndarray) -> np.ndarray:
    """dt per neuron with ``r = tau exp(-dt/tau) / dt`` (rockpool's to_nir): x = dt/tau solves x e^x = 1/r."""
    c = 1.0 / np.asarray(r, np.float64)
    x = np.log1p(c)  # Newton's method on x e^x - c from log(1 + c), which converges for every c > 0
    for _ in range(60):
        ex = np.exp(x)
        x = x - (x * ex - c) / ((1.0 + x) * ex)
    return x * np.asarray(tau, np.float64)


def _node_dt(node: Any, key: str) -> float:
    tau = np.asarray(node.tau, np.float64).reshape(-1)
    r = np.asarray(node.r, np.float64).reshape(-1)
    if not (np.all(np.isfinite(tau)) and np.all(tau > 0) and np.all(np.isfinite(r)) and np.all(r > 0)):
        raise nir_error("NIR-E106", "rockpool writes tau > 0 and r > 0, both finite", layer=key)
    return node_dt(implied_dt(*np.broadcast_arrays(tau, r)), key, "r implies", "a rockpool module has one dt")


def read_rockpool_graph(graph, dt: float | None) -> tuple[float, list[str]]:
    """Rewrite rockpool's LIF and LI nodes (in place) into the bridge's forward-Euler reading at ``dt``.

    ``dt=None`` takes the dt that the nodes' ``r`` implies; a given ``dt`` must match it. Returns
    (dt, notes). LIF: ``v <- b v + I`` with b = exp(-dt/tau) becomes ``tau' = dt/(1 - b)``,
    ``r' = tau'/dt``; LI: ``i <- b (i + x)`` the same with the input gain b, ``r' = b tau'/dt``.
    """
    import nir

    neurons = {k: v for k, v in graph.nodes.items() if isinstance(v, (nir.LIF, nir.LI))}
    if not neurons:
        raise nir_error("NIR-E103", "no LIF or LI node: not a graph of rockpool's LIFNeuronTorch / ExpSynTorch")
    dt = agreed_dt({k: _node_dt(v, k) for k, v in neurons.items()}, dt,
                   "rockpool's to_nir writes r = tau exp(-dt/tau) / dt; this node's r fits")
    for node in neurons.values():
        tau = np.asarray(node.tau, np.float64)
        b = np.exp(-dt / tau)
        one = b >= 1.0
        node.tau = np.where(one, dt * _INTEGRATOR_TAU_FACTOR, dt / np.where(one, 1.0, 1.0 - b))
        node.r = node.tau / dt * (b if isinstance(node, nir.LI) else 1.0)
        if isinstance(node, nir.LIF):
            node.v_reset = np.zeros_like(node.tau)
    notes = [f"rockpool file: {len(neurons)} LIF/LI nodes read with rockpool's exact decay exp(-dt/tau) at "
             f"dt = {dt:.6g}, input unscaled (LIF) or scaled by the decay (LI)"]
    return dt, notes


# ----------------------------------------------------------------------------- export
def rockpool_problems(model) -> list[str]:
    """What in ``model`` rockpool's LIFTorch cannot run the same way (empty: ``--reader rockpool`` exports it)."""
    problems = []
    if model.metadata.timing.mode != "spinnaker2":
        problems.append(f"timing mode {model.metadata.timing.mode!r}: rockpool tests the membrane after the "
                        "decay and input and subtracts in the same step, which is the spinnaker2 timing's neuron")
    zero = [str(k) for k, layer in enumerate(model.layers) if layer.meta.reset == "zero"]
    if zero:
        problems.append(f"reset 'zero' (layers {', '.join(zero)}): rockpool always subtracts the threshold")
    biased = [str(k) for k, layer in enumerate(model.layers) if layer.bias is not None and np.any(layer.bias != 0)]
    if biased:
        problems.append(f"bias (layers {', '.join(biased)}): the spinnaker2 timing adds it in the leading ticks "
                        "too, rockpool does not")
    no_decay = [str(k) for k, layer in enumerate(model.layers) if np.any(np.asarray(layer.beta) <= 0)]
    if no_decay:
        problems.append(f"beta = 0 (layers {', '.join(no_decay)}): rockpool's decay exp(-dt/tau) is never 0")
    return problems


def _power_of_two(dt: float) -> np.float32:
    return np.float32(2.0 ** np.round(np.log2(dt)))


def write_for_rockpool(graph, dt: float) -> list[str]:
    """Rewrite (in place) the bridge's LIF nodes (forward Euler at ``dt``) as CubaLIF nodes rockpool runs the same.

    rockpool's step is the power of two nearest ``dt`` (only the ratios dt/tau matter), so that its float32
    ratios are exact however it computes them: dt = tau_mem / (1 + r) and dt / tau_syn = SYNAPSE_DECAY_EXPONENT.
    """
    import nir

    step = _power_of_two(dt)
    syn_decay = np.exp(np.float32(-SYNAPSE_DECAY_EXPONENT)).astype(np.float64)  # what LIFTorch computes
    for lin_key, key in [(a, b) for a, b in graph.edges if isinstance(graph.nodes[b], nir.LIF)]:
        lif, lin = graph.nodes[key], graph.nodes[lin_key]
        tau = np.asarray(lif.tau, np.float64)
        beta = np.where(tau >= dt * _INTEGRATOR_TAU_FACTOR, 1.0, 1.0 - dt / tau)
        if np.any(beta <= 0):
            raise ConversionError("rockpool's decay exp(-dt/tau) cannot be 0", layer=key)
        one = beta >= 1.0
        ratio = np.where(one, _INTEGRATOR_TAU_FACTOR, -1.0 / np.log(np.where(one, 0.5, beta))).astype(np.float32)
        tau_mem = ratio * step  # exact: step is a power of two
        r = ratio - np.float32(1.0)  # from_nir: dt = tau_mem / (1 + r) = step
        tau_syn = np.full_like(tau_mem, step / np.float32(SYNAPSE_DECAY_EXPONENT))
        lin.weight = (np.asarray(lin.weight, np.float64) / syn_decay).astype(np.float32)
        if isinstance(lin, nir.Affine):
            lin.bias = (np.asarray(lin.bias, np.float64) / syn_decay).astype(np.float32)
        thr = np.asarray(lif.v_threshold, np.float32)
        if np.all(thr < _NEVER_FIRES):  # rockpool fires on v >= threshold: one float32 step up fires on v > threshold
            thr = np.nextafter(thr, np.float32(np.inf))
        graph.nodes[key] = nir.CubaLIF(tau_syn=tau_syn, tau_mem=tau_mem, r=r,
                                       v_leak=np.zeros_like(tau_mem), v_threshold=thr.astype(np.float32),
                                       v_reset=np.zeros_like(tau_mem))
    return ["rockpool's from_nir fails on LIF nodes: each LIF written as a CubaLIF that rockpool's LIFTorch runs "
            f"as this model's neuron (its dt = tau_mem/(1 + r) = {float(step):.6g}, tau_mem = -dt/ln(beta), a "
            f"synapse decaying by e^-{SYNAPSE_DECAY_EXPONENT} per step with the weights divided by that decay, "
            "thresholds one float32 step up for its >=); after from_nir set max_spikes_per_dt = 1 on every "
            "LIFTorch (by default it emits floor(v/threshold) spikes per step)"]
