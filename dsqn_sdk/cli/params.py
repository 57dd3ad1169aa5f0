"""Option-value parsing shared by the ``qsnn`` sub-commands, and the old option spellings.

An option renamed for one consistent interface keeps its old spelling for one release: the old
name is a hidden option (:func:`renamed_option`) that prints a deprecation warning and hands its
value to the new option. Commands that have such aliases use ``cls=QsnnCommand``.
"""

from __future__ import annotations

import math
from typing import Any

import click
from click.core import ParameterSource

_RENAMED_KEY = "qsnn.renamed"

MAX_EPISODES = 10_000_000
"""the most episodes (or evaluations) one option may ask for"""


class FiniteFloat(click.FloatRange):
    """A number in a range, as ``click.FloatRange``, that is also finite (nan and inf are refused, which the
    range comparisons alone let through)."""

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        number = super().convert(value, param, ctx)
        if not math.isfinite(number):
            self.fail(f"{value!r} is not a finite number.", param, ctx)
        return number


class EnvironmentId(click.ParamType):
    """A gymnasium environment id: any non-blank text (whether gymnasium knows it is checked where the
    environment is made)."""

    name = "text"

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        if not isinstance(value, str) or not value.strip():
            self.fail("an environment id cannot be blank (e.g. CartPole-v0).", param, ctx)
        return value.strip()


ENV_ID = EnvironmentId()


def episode_count(minimum: int = 1) -> click.IntRange:
    """The type of an option counting episodes: ``minimum`` .. MAX_EPISODES."""
    return click.IntRange(min=minimum, max=MAX_EPISODES)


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
        backend, dot, name = key.rpartition(".")
        if not sep or not name.isidentifier() or (dot and not backend):
            raise click.BadParameter(f"expected KEY=VALUE (or BACKEND.KEY=VALUE) with KEY a name, got {pair!r}",
                                     param_hint="--backend-opt")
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


def per_backend_options(options: dict[str, object], backends: list[str]) -> dict[str, dict[str, object]]:
    """``{"spinnaker2.eth_ip": ip}`` -> ``{"spinnaker2": {"eth_ip": ip}}`` for a command that runs several
    backends; a key without a backend name, or naming a backend not in ``backends``, is a usage error."""
    grouped: dict[str, dict[str, object]] = {}
    for key, value in options.items():
        backend, dot, name = key.rpartition(".")
        if not dot or backend not in backends:
            raise click.BadParameter(f"{key!r}: give BACKEND.KEY=VALUE with BACKEND one of {', '.join(backends)}",
                                     param_hint="--backend-opt")
        grouped.setdefault(backend, {})[name] = value
    return grouped


def backend_options_option(func):
    """``--backend-opt KEY=VALUE`` (repeatable), handed to the command as ``backend_options: dict``."""
    return click.option(
        "--backend-opt", "backend_options", multiple=True, metavar="KEY=VALUE",
        callback=lambda ctx, param, value: parse_backend_options(value),
        help="option for the backend's constructor, e.g. eth_ip=192.168.1.2 or simulator=true (repeatable; "
             "'qsnn backends --verbose' lists each backend's options)")(func)


def figure_formats(ctx: click.Context, param: click.Parameter, value: str) -> tuple[str, ...]:
    """Callback of ``--plot-format``: ``"png,svg"`` -> ``("png", "svg")``; an unknown format is a usage error."""
    from ..figures import parse_formats

    try:
        return parse_formats(value)
    except ValueError as exc:
        raise click.BadParameter(str(exc)) from None


def deprecation_warning(old: str, new: str) -> None:
    """The one-line notice printed when an old spelling is used."""
    click.echo(f"warning: {old} is deprecated and will be removed in the next release; use {new}", err=True)


def renamed_option(old: str, new: str, dest: str, **kwargs: Any):
    """A hidden option ``old`` that forwards its value to the option ``new`` (parameter ``dest``).

    ``kwargs`` are the new option's ``type``/``is_flag`` so that the value converts the same way.
    """

    def forward(ctx: click.Context, param: click.Parameter, value: Any) -> None:
        if ctx.get_parameter_source(param.name) is ParameterSource.COMMANDLINE:
            deprecation_warning(old, new)
            ctx.meta.setdefault(_RENAMED_KEY, {})[dest] = (old, new, value)

    return click.option(old, f"_renamed_{dest}", hidden=True, expose_value=False, callback=forward,
                        default=None, **kwargs)


class QsnnCommand(click.Command):
    """A command that applies the old spellings of its renamed options before it runs."""

    def invoke(self, ctx: click.Context) -> Any:
        for dest, (old, new, value) in ctx.meta.pop(_RENAMED_KEY, {}).items():
            if ctx.get_parameter_source(dest) is ParameterSource.COMMANDLINE:
                raise click.UsageError(f"{old} and {new} are the same option; give {new} only", ctx)
            ctx.params[dest] = value
        return super().invoke(ctx)


def output_path(positional: str | None, option: str | None, default: str) -> str:
    """``-o/--output`` for commands that used to take OUTPUT as a second argument (accepted, deprecated)."""
    if positional is not None and option is not None:
        raise click.UsageError("give the output once, as -o/--output")
    if positional is not None:
        deprecation_warning("the OUTPUT argument", "-o/--output")
        return positional
    return option if option is not None else default


def option_names(ctx: click.Context) -> dict[str, str]:
    """Parameter name -> its longest option flag (``batch_size`` -> ``--batch``), to name a refused value."""
    return {p.name: max(p.opts, key=len) for p in ctx.command.params if p.name and getattr(p, "opts", None)}
