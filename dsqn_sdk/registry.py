"""Backend discovery through the ``dsqn_sdk.backends`` entry-point group.

Nothing is imported until a backend is listed or asked for. Built-in backends
are registered in this project's pyproject.toml exactly as a third party's are.
Set ``DSQN_SDK_NO_PLUGINS=1`` to see only this distribution's own backends.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from importlib.metadata import EntryPoint, entry_points

from .backend import Backend, BackendError, BackendUnavailable

GROUP = "dsqn_sdk.backends"
_OWN_DISTRIBUTION = "dsqn-sdk"


class UnknownBackend(BackendError):
    """No backend of that name is registered."""


@dataclass(frozen=True)
class BackendInfo:
    """One registered backend as ``qsnn backends`` lists it."""

    name: str
    target: str
    distribution: str
    available: bool
    reason: str
    description: str

    def to_dict(self) -> dict[str, object]:
        return {"name": self.name, "target": self.target, "distribution": self.distribution,
                "available": self.available, "reason": self.reason, "description": self.description}


def _entry_points() -> dict[str, EntryPoint]:
    found: dict[str, EntryPoint] = {}
    no_plugins = os.environ.get("DSQN_SDK_NO_PLUGINS") == "1"
    for ep in entry_points(group=GROUP):
        dist = ep.dist.name if ep.dist is not None else "?"
        if no_plugins and dist != _OWN_DISTRIBUTION:
            continue
        if ep.name in found and found[ep.name].value != ep.value:
            raise BackendError(f"backend name '{ep.name}' is registered twice: {found[ep.name].value} and "
                               f"{ep.value}; uninstall one of the distributions")
        found[ep.name] = ep
    return found


def _load(ep: EntryPoint) -> type[Backend]:
    try:
        cls = ep.load()
    except Exception as exc:  # a broken plugin must not break the SDK
        raise BackendUnavailable(f"backend '{ep.name}' ({ep.value}) failed to import: "
                                 f"{type(exc).__name__}: {exc}") from None
    if not (isinstance(cls, type) and issubclass(cls, Backend)):
        raise BackendUnavailable(f"backend '{ep.name}' ({ep.value}) is not a dsqn_sdk.Backend subclass")
    return cls


def list_backends() -> list[BackendInfo]:
    """Every registered backend with its availability (imports each backend module)."""
    infos = []
    for name, ep in sorted(_entry_points().items()):
        dist = ep.dist.name if ep.dist is not None else "?"
        try:
            cls = _load(ep)
            available, reason = cls.availability()
            description = cls.description
        except BackendUnavailable as exc:
            available, reason, description = False, str(exc), ""
        infos.append(BackendInfo(name, ep.value, dist, available, reason, description))
    return infos


def backend_names() -> list[str]:
    """Names of every registered backend (imports nothing)."""
    return sorted(_entry_points())


def get_backend_class(name: str) -> type[Backend]:
    """The class registered as ``name``; :class:`UnknownBackend` lists the known names."""
    eps = _entry_points()
    if name not in eps:
        raise UnknownBackend(f"unknown backend '{name}'; registered: {', '.join(sorted(eps)) or 'none'}")
    return _load(eps[name])


def get_backend(name: str, **options: object) -> Backend:
    """A new, unprepared instance of backend ``name``; raises if it is unavailable here."""
    cls = get_backend_class(name)
    available, reason = cls.availability()
    if not available:
        raise BackendUnavailable(f"backend '{name}' is unavailable: {reason}")
    return cls(**options)
