"""Per-layer weight histograms before and after scaling (the paper's figure of uniform scaling).

Drawn in the shared style of :mod:`dsqn_sdk.figures`; :func:`weight_histogram_figures` returns the
Figures, :func:`plot_weight_histograms` also saves them (PNG at 200 dpi plus SVG by default).
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np

from dsqn_sdk.figures import DEFAULT_FORMATS, PALETTE, figure_style, pyplot, save_figure
from dsqn_sdk.format.model import QSNNModel

from .float_network import FloatNetwork
from .quantize import LayerQuantStats


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in name)


def weight_histogram_figures(net: FloatNetwork, model: QSNNModel, stats: list[LayerQuantStats]) -> dict:
    """``{"weights_layer<k>_<name>": Figure}``: float weights (left), int8 after scaling and clipping (right)."""
    figures = {}
    with figure_style() as plt:
        for k, (layer, q_layer, st) in enumerate(zip(net.layers, model.layers, stats)):
            fig, (ax_f, ax_q) = plt.subplots(1, 2, figsize=(7.0, 2.6), layout="constrained")
            w = np.asarray(layer.weight, dtype=np.float64).ravel()
            ax_f.hist(w, bins=60, color=PALETTE[0])
            ax_f.set_title(f"{layer.name}: float weights (max|w| = {st.max_abs_weight:.3g})")
            ax_f.set_xlabel("w")
            ax_f.set_ylabel("count")
            q = q_layer.weight.astype(np.int64).ravel()
            ax_q.hist(q, bins=np.arange(-128.5, 128.5, 2.0), color=PALETTE[1])
            for edge in (-128, 127):
                ax_q.axvline(edge, color="0.5", lw=0.8, ls="--")
            ax_q.set_title(f"int8 after x{st.scale:.3g} (lambda {st.lam:g}): {st.clipped_fraction:.1%} clipped, "
                           f"{st.zero_fraction:.1%} zero")
            ax_q.set_xlabel("w_q")
            figures[f"weights_layer{k}_{_safe(layer.name)}"] = fig
    return figures


def plot_weight_histograms(net: FloatNetwork, model: QSNNModel, stats: list[LayerQuantStats],
                           out_dir: str | Path, formats: Iterable[str] = DEFAULT_FORMATS) -> list[Path]:
    """Save one histogram figure per layer into ``out_dir`` in each format; returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, fig in weight_histogram_figures(net, model, stats).items():
        paths += save_figure(fig, out / name, list(formats))
        pyplot().close(fig)
    return paths
