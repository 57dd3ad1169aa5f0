"""Per-layer weight histograms before and after scaling (the paper's figure of uniform scaling)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dsqn_sdk.atomic_write import write_via_buffer
from dsqn_sdk.format.model import QSNNModel

from .float_network import FloatNetwork
from .quantize import LayerQuantStats


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in name)


def plot_weight_histograms(net: FloatNetwork, model: QSNNModel, stats: list[LayerQuantStats],
                           out_dir: str | Path) -> list[Path]:
    """One PNG per layer: float weights (left) and int8 weights after scaling and clipping (right)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for k, (layer, q_layer, st) in enumerate(zip(net.layers, model.layers, stats)):
        fig, (ax_f, ax_q) = plt.subplots(1, 2, figsize=(9, 3.2))
        w = np.asarray(layer.weight, dtype=np.float64).ravel()
        ax_f.hist(w, bins=60, color="tab:blue")
        ax_f.set_title(f"{layer.name}: float weights (max|w| = {st.max_abs_weight:.3g})", fontsize=9)
        ax_f.set_xlabel("w")
        ax_f.set_ylabel("count")
        q = q_layer.weight.astype(np.int64).ravel()
        ax_q.hist(q, bins=np.arange(-128.5, 128.5, 2.0), color="tab:orange")
        ax_q.axvline(-128, color="grey", lw=0.8, ls="--")
        ax_q.axvline(127, color="grey", lw=0.8, ls="--")
        ax_q.set_title(f"int8 after x{st.scale:.3g} (lambda {st.lam:g}): {st.clipped_fraction:.1%} clipped, "
                       f"{st.zero_fraction:.1%} zero", fontsize=9)
        ax_q.set_xlabel("w_q")
        fig.tight_layout()
        path = out / f"weights_layer{k}_{_safe(layer.name)}.png"
        write_via_buffer(path, lambda buffer: fig.savefig(buffer, format="png", dpi=100))
        plt.close(fig)
        paths.append(path)
    return paths
