"""Option-value parsing shared by the ``qsnn`` sub-commands."""

from __future__ import annotations

import click


def comma_list(text: str | None, kind: type[int] | type[float], option: str) -> list | None:
    """``"8,64,2"`` -> ``[8, 64, 2]`` (None stays None); a bad item is a usage error (exit 2)."""
    if text is None:
        return None
    try:
        return [kind(v) for v in text.split(",") if v.strip()]
    except ValueError:
        noun = "integers" if kind is int else "numbers"
        raise click.BadParameter(f"{option} must be a comma-separated list of {noun}, got {text!r}") from None


def option_names(ctx: click.Context) -> dict[str, str]:
    """Parameter name -> its longest option flag (``batch_size`` -> ``--batch``), to name a refused value."""
    return {p.name: max(p.opts, key=len) for p in ctx.command.params if p.name and getattr(p, "opts", None)}
