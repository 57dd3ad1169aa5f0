"""spyx's reading of NIR, import direction (spyx 1.0, ``spyx.nn.LIF`` and ``spyx.nir.to_nir``).

What spyx's ``LIF`` computes per step (float32)::

    s = [V > threshold]          (the membrane of the previous step)
    V <- beta V + x - s threshold

This is the ``.qsnn`` subtract reset with ``reset_delay`` in the snnTorch timing mode (snnTorch's
default ``Leaky``), except that spyx emits the spike one step later: layer k's spikes leave k steps
late, so spyx's readout after ``T_sim`` + (spiking layers) steps, the extra ones empty, is the
``.qsnn`` readout after ``T_sim`` ticks.

``to_nir(model, ..., dt)`` writes each ``LIF`` as ``nir.LIF(tau = dt / (1 - beta), r = beta,
v_leak = 0, v_threshold)``: the decay itself in ``r``, where NIR's forward-Euler reading takes an
input gain ``r dt / tau`` (here ``beta (1 - beta)``) and reset to ``v_reset = 0``.
:func:`read_spyx_graph` recovers ``dt = tau (1 - r)`` and rewrites these nodes into the bridge's
reading: decay ``r``, input unscaled. ``spyx.nn.LI`` is not exported at all (``to_nir`` prints a
warning and leaves it out), so a spyx DSQN's readout is a ``LIF`` whose threshold is never reached.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .nir_reading import agreed_dt, nir_error, node_dt

READING = {"reset": "subtract", "reset_delay": True, "fires_on": ">", "timing_mode": "snntorch"}
"""how ``import_nir(writer='spyx')`` reads a spyx file, where an option does not say otherwise"""


def _node_dt(node: Any, key: str) -> float:
    tau = np.asarray(node.tau, np.float64).reshape(-1)
    r = np.asarray(node.r, np.float64).reshape(-1)
    if not (np.all(np.isfinite(tau)) and np.all(tau > 0) and np.all(np.isfinite(r)) and np.all((r >= 0) & (r < 1))):
        raise nir_error("NIR-E106", "spyx writes tau = dt/(1 - beta) > 0 and r = beta in [0, 1)", layer=key)
    return node_dt(tau * (1.0 - r), key, "tau (1 - r) gives", "spyx's to_nir writes one dt")


def read_spyx_graph(graph, dt: float | None) -> tuple[float, list[str]]:
    """Rewrite spyx's LIF nodes (in place) into the bridge's forward-Euler reading at ``dt``.

    ``dt=None`` takes the dt that ``tau (1 - r)`` gives; a given ``dt`` must match it. Returns (dt, notes).
    Each LIF ``V <- r V + x`` becomes ``tau' = dt / (1 - r)``, ``r' = tau' / dt`` (input gain 1).
    """
    import nir

    lifs = {k: v for k, v in graph.nodes.items() if isinstance(v, nir.LIF)}
    if not lifs:
        raise nir_error("NIR-E103", "no LIF node: not a graph of spyx's LIF")
    dt = agreed_dt({k: _node_dt(v, k) for k, v in lifs.items()}, dt,
                   "spyx's to_nir writes tau = dt/(1 - beta), r = beta; this node fits")
    for node in lifs.values():
        beta = np.asarray(node.r, np.float64)
        node.tau = dt / (1.0 - beta)
        node.r = node.tau / dt
        node.v_reset = np.zeros_like(node.tau)
    notes = [f"spyx file: {len(lifs)} LIF nodes read as spyx runs them at dt = {dt:.6g}: decay r, input unscaled, "
             "subtract reset from the previous tick's membrane (reset delay); spyx's own spikes leave each layer "
             "one tick later, so its readout after T_sim + (spiking layers) ticks is this model's after T_sim"]
    return dt, notes
