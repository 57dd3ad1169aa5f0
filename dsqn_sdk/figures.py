"""One style and one way of saving for every figure dsqn-sdk draws (matplotlib, Agg backend).

Figures are returned as :class:`matplotlib.figure.Figure` objects; :func:`save_figure` writes one
in each requested format (PNG at :data:`PNG_DPI`, SVG and PDF as vector files), atomically.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Sequence
from contextlib import contextmanager
from pathlib import Path

from .atomic_write import write_via_buffer

FIGURE_FORMATS = ("png", "svg", "pdf")
DEFAULT_FORMATS = ("png", "svg")
PNG_DPI = 200

# Okabe-Ito colours: distinguishable with the common colour-vision deficiencies and in greyscale print
PALETTE = ("#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#F0E442", "#000000")

STYLE = {
    "font.size": 9,
    "axes.titlesize": 9,
    "axes.labelsize": 9,
    "legend.fontsize": 8,
    "xtick.labelsize": 8,
    "ytick.labelsize": 8,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "grid.linewidth": 0.5,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "lines.linewidth": 1.0,
    "svg.fonttype": "none",   # text stays text in SVG
    "pdf.fonttype": 42,       # embedded TrueType, editable in vector editors
}


def pyplot():
    """matplotlib.pyplot on the non-interactive Agg backend."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


@contextmanager
def figure_style():
    """The shared style, with the colour cycle, for the figures drawn inside the block."""
    plt = pyplot()
    from cycler import cycler

    with plt.rc_context({**STYLE, "axes.prop_cycle": cycler(color=list(PALETTE))}):
        yield plt


def parse_formats(text: str | Sequence[str] | None) -> tuple[str, ...]:
    """``"png,svg"`` (or a sequence) -> ``("png", "svg")``; ValueError naming an unknown format."""
    if text is None:
        return DEFAULT_FORMATS
    items = [t.strip().lower() for t in (text.split(",") if isinstance(text, str) else text) if t.strip()]
    bad = [t for t in items if t not in FIGURE_FORMATS]
    if bad or not items:
        raise ValueError(f"figure format must be among {', '.join(FIGURE_FORMATS)}, got {text!r}")
    return tuple(dict.fromkeys(items))


def save_figure(fig, stem: str | os.PathLike[str], formats: Iterable[str] = DEFAULT_FORMATS) -> list[Path]:
    """Write ``fig`` as ``stem.<format>`` for each format (atomically, :mod:`dsqn_sdk.atomic_write`); returns the paths."""
    stem = Path(stem)
    paths = []
    with figure_style():  # the vector formats read their font settings at save time
        for fmt in parse_formats(list(formats)):
            path = stem.with_name(f"{stem.name}.{fmt}")
            write_via_buffer(path, lambda buffer: fig.savefig(buffer, format=fmt, dpi=PNG_DPI, bbox_inches="tight"))
            paths.append(path)
    return paths
