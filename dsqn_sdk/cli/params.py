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


def parse_backend_options(pairs: tuple[str, ...] | list[str]) -> dict[str, object]:
    """``("eth_ip=10.0.0.2", "simulator=true")`` -> ``{"eth_ip": "10.0.0.2", "simulator": True}``.

    Values read as true/false, none, an integer or a number where they look like one, else stay text
    (quote nothing). A malformed pair or a key given twice is a usage error (exit 2).
    """
    options: dict[str, object] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        key = key.strip()
        if not sep or not key.isidentifier():
            raise click.BadParameter(f"expected KEY=VALUE with KEY a name, got {pair!r}", param_hint="--backend-opt")
        if key in options:
            raise click.BadParameter(f"option {key!r} given twice", param_hint="--backend-opt")
        options[key] = _option_value(value.strip())
    return options


def _option_value(text: str) -> object:
    lowered = text.lower()
    if lowered in ("true", "yes", "on"):
        return True
    if lowered in ("false", "no", "off"):
        return False
    if lowered in ("none", "null"):
        return None
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def backend_options_option(func):
    """``--backend-opt KEY=VALUE`` (repeatable), handed to the command as ``backend_options: dict``."""
    return click.option(
        "--backend-opt", "backend_options", multiple=True, metavar="KEY=VALUE",
        callback=lambda ctx, param, value: parse_backend_options(value),
        help="option for the backend's constructor, e.g. eth_ip=192.168.1.2 or simulator=true (repeatable; "
             "'qsnn backends --verbose' lists each backend's options)")(func)
