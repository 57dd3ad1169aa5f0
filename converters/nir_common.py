"""What NIR export and import share: the declared discrete-time convention and the metadata['qsnn'] record's name.

NIR describes neurons as continuous-time ODEs and has no dt, tick count, reset
mode, encoding, decoding or quantisation scale. The bridge between .qsnn and NIR
(:mod:`dsqn_converters.nir_export`, :mod:`dsqn_converters.nir_import`) therefore:

* **declares its discrete-time convention** (snnTorch's, forward Euler with step
  ``dt``): a layer with decay beta is a NIR ``LIF``/``LI`` with
  ``tau = dt / (1 - beta)``, ``r = tau / dt``, ``v_leak = 0`` (so one Euler step is
  ``v <- beta v + I``); beta = 1 is ``IF``/``I`` with ``r = 1 / dt``. The default
  ``dt = 1e-4`` is the value snnTorch's exporter and importer hard-code.
* **keeps what NIR cannot express** under the graph's ``metadata["qsnn"]``:
  ``json`` holds the complete .qsnn metadata (quantisation with lambda and scales,
  timing mode, T_sim, tick, reset kinds, reset_delay, encoding with feature
  scales, decoding, task, provenance) plus the convention; a few readable keys
  sit next to it. Import restores all of it, so .qsnn -> NIR -> .qsnn is exact.
* **reports what is lost** for readers that ignore that metadata (every NIR
  reader: NIR calls metadata non-normative) instead of dropping it silently.
"""

from __future__ import annotations

from typing import Any

SNNTORCH_DT = 1e-4
"""the dt snnTorch's NIR export and import assume (snntorch/export_nir.py, import_nir.py)"""
BRIDGE_FORMAT = "qsnn-nir-bridge"
BRIDGE_VERSION = 1
INTEGRATOR_TAU_FACTOR = 1e12
"""readout 'lif' mode: beta = 1 is exported as tau = dt * 1e12 (beta = 1 - 1e-12), as LIF cannot hold tau = inf"""


def convention(dt: float) -> dict[str, Any]:
    """The declared convention at step ``dt``, as export_nir records it in metadata['qsnn']."""
    return {"name": "snntorch-forward-euler", "dt": float(dt), "tau": "dt / (1 - beta)", "r": "tau / dt",
            "v_leak": 0.0, "step": "v <- (1 - dt/tau) v + (dt/tau) r I  (= beta v + I)",
            "beta_1": "IF / I with r = 1 / dt", "spike": "v > v_threshold (strict)"}
