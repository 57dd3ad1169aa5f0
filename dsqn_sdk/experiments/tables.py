"""One table, three renderings: aligned text for the terminal, Markdown and CSV."""

from __future__ import annotations

import csv
import io
from collections.abc import Sequence
from dataclasses import dataclass


@dataclass(frozen=True)
class Table:
    """``headers`` and rows of already formatted cells."""

    headers: Sequence[str]
    rows: Sequence[Sequence[str]]

    def text(self) -> str:
        widths = [max(len(str(c)) for c in col) for col in zip(self.headers, *self.rows)]
        lines = ["  ".join(str(c).ljust(w) for c, w in zip(row, widths)).rstrip()
                 for row in [self.headers, ["-" * w for w in widths], *self.rows]]
        return "\n".join(lines)

    def markdown(self) -> str:
        def line(cells: Sequence[str]) -> str:
            return "| " + " | ".join(str(c).replace("|", "\\|") for c in cells) + " |"
        return "\n".join([line(self.headers), line(["---"] * len(self.headers)), *(line(r) for r in self.rows)])

    def csv(self) -> str:
        out = io.StringIO()
        writer = csv.writer(out, lineterminator="\n")
        writer.writerow(self.headers)
        writer.writerows(self.rows)
        return out.getvalue()

    def render(self, style: str) -> str:
        if style == "markdown":
            return self.markdown()
        if style == "csv":
            return self.csv().rstrip("\n")
        return self.text()


def fmt(value: float | None, digits: int = 3) -> str:
    """A number with ``digits`` significant digits; '-' for None."""
    return "-" if value is None else f"{value:.{digits}g}"
