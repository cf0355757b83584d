"""Plugin discovery: entry points in the groups ``ns1002.<kind>``, loaded lazily.

Listing plugins reads only entry-point metadata and imports the (light) plugin modules;
their heavy dependencies are imported inside the methods that need them. A plugin that
fails to import is a warning when listed and an error when a spec uses it. Two
distributions publishing one name is an error naming both.

Environment: ``NS1002_DISABLE_PLUGINS=name,kind:name`` hides plugins;
``NS1002_TRACE_HOOKS=1`` logs every hook call.
"""

from __future__ import annotations

import importlib.metadata as md
import logging
import os
import warnings
from typing import Any

import attrs
import pluggy

from ns1002_core import hookspecs
from ns1002_core.errors import PluginError
from ns1002_core.interfaces import KIND_BASES
from ns1002_core.options import closest

log = logging.getLogger(__name__)

KINDS = tuple(KIND_BASES)
GROUP_PREFIX = "ns1002."


class PluginLoadWarning(UserWarning):
    """A plugin could not be imported; it is unusable until fixed."""


@attrs.define
class PluginInfo:
    kind: str
    name: str
    value: str
    distribution: str
    version: str
    obj: Any = None
    error: str = ""
    conflict: list[str] = attrs.field(factory=list)  # the other distributions with this name

    @property
    def description(self) -> str:
        return getattr(self.obj, "description", "") if self.obj is not None else ""

    def as_dict(self) -> dict[str, Any]:
        return {"group": GROUP_PREFIX + self.kind, "kind": self.kind, "name": self.name,
                "value": self.value, "distribution": self.distribution,
                "version": self.version, "description": self.description,
                "status": "conflict" if self.conflict else "broken" if self.error else "ok",
                "error": self.error, "conflict": self.conflict}


class Hooks:
    """Typed calls of the hooks in :mod:`ns1002_core.hookspecs`."""

    def __init__(self, pm: pluggy.PluginManager):
        self._h = pm.hook

    def run_started(self, spec, session_path) -> None:
        self._h.ns1002_run_started(spec=spec, session_path=session_path)

    def records_decoded(self, instrument: str, stream: str, records) -> None:
        self._h.ns1002_records_decoded(instrument=instrument, stream=stream, records=records)

    def track_computed(self, name: str, track) -> None:
        self._h.ns1002_track_computed(name=name, track=track)

    def fused(self, name: str, result) -> None:
        self._h.ns1002_fused(name=name, result=result)

    def run_finished(self, result) -> None:
        self._h.ns1002_run_finished(result=result)

    def spec_sections(self) -> dict[str, type]:
        return {k: v for found in self._h.ns1002_spec_sections() for k, v in found.items()}

    def add_commands(self, subparsers) -> None:
        self._h.ns1002_add_commands(subparsers=subparsers)


def _disabled() -> set[str]:
    return {s.strip() for s in os.environ.get("NS1002_DISABLE_PLUGINS", "").split(",")
            if s.strip()}


class Registry:
    """Every installed plugin, by kind and name.

    >>> reg = Registry()
    >>> cls = reg.get("instruments", "imu400cc")   # doctest: +SKIP
    """

    def __init__(self, *, discover: bool = True):
        self.pm = pluggy.PluginManager("ns1002")
        self.pm.add_hookspecs(hookspecs)
        if os.environ.get("NS1002_TRACE_HOOKS"):
            self.pm.trace.root.setwriter(log.info)
            self.pm.enable_tracing()
        self.hooks = Hooks(self.pm)
        self._plugins: dict[str, dict[str, PluginInfo]] = {k: {} for k in KINDS}
        if discover:
            self._discover()

    # --- discovery ------------------------------------------------------------------------
    def _discover(self) -> None:
        disabled = _disabled()
        every = md.entry_points()  # one scan of the installed distributions for all groups
        for kind in KINDS:
            seen: set[tuple[str, str, str]] = set()
            for ep in every.select(group=GROUP_PREFIX + kind):
                dist = ep.dist.name if ep.dist is not None else "?"
                key = (ep.name, ep.value, dist)
                if key in seen:  # one distribution seen twice on sys.path
                    continue
                seen.add(key)
                if ep.name in disabled or f"{kind}:{ep.name}" in disabled:
                    log.info("plugin %s:%s disabled by NS1002_DISABLE_PLUGINS", kind, ep.name)
                    continue
                info = PluginInfo(kind, ep.name, ep.value, dist,
                                  ep.dist.version if ep.dist is not None else "?")
                info.obj = ep  # loaded lazily
                self._add(info)
        for ep in every.select(group=GROUP_PREFIX + "hooks"):
            if ep.name in disabled:
                continue
            try:
                self.pm.register(ep.load(), name=f"hooks:{ep.name}")
            except Exception as exc:
                dist = ep.dist.name if ep.dist is not None else "?"
                warnings.warn(f"hook plugin {ep.name!r} ({ep.value}) from distribution "
                              f"{dist!r} failed to load: {exc!r}; it is ignored",
                              PluginLoadWarning, stacklevel=2)
        self.pm.hook.ns1002_register(registry=self)

    def _add(self, info: PluginInfo) -> None:
        table = self._plugins[info.kind]
        other = table.get(info.name)
        if other is not None:
            other.conflict.append(info.distribution)
            info.conflict.append(other.distribution)
            table[f"{info.name}@{info.distribution}"] = info
            return
        table[info.name] = info

    def register(self, cls: type, *, kind: str | None = None, name: str | None = None) -> None:
        """Add a component class in-process (for embedding and tests)."""
        if kind is None:
            kind = next((k for k, base in KIND_BASES.items() if issubclass(cls, base)), None)
            if kind is None:
                raise PluginError(f"{cls!r} derives from none of the plugin base classes "
                                  f"({', '.join(b.__name__ for b in KIND_BASES.values())})")
        name = name or cls.name
        if not name:
            raise PluginError(f"{cls.__qualname__} has no name; set its `name` class attribute")
        self._add(PluginInfo(kind, name, f"{cls.__module__}:{cls.__qualname__}", "(in-process)",
                             "", obj=cls))

    # --- lookup -----------------------------------------------------------------------------
    def _load(self, info: PluginInfo) -> None:
        # an entry point not loaded yet; not isinstance(md.EntryPoint): once the
        # importlib_metadata backport is imported (dask does), distributions found by a
        # finder it patched yield the backport's EntryPoint class
        if isinstance(info.obj, type) or not hasattr(info.obj, "load"):
            return
        ep, info.obj = info.obj, None
        try:
            cls = ep.load()
        except Exception as exc:  # any import-time failure of a third-party module
            info.error = f"{type(exc).__name__}: {exc}"
            warnings.warn(f"plugin {GROUP_PREFIX}{info.kind}:{info.name} ({info.value}) from "
                          f"distribution {info.distribution!r} failed to import: "
                          f"{info.error}", PluginLoadWarning, stacklevel=3)
            return
        base = KIND_BASES[info.kind]
        if not (isinstance(cls, type) and issubclass(cls, base)):
            info.error = f"{info.value} is not a subclass of {base.__name__}"
            warnings.warn(f"plugin {info.kind}:{info.name} from {info.distribution!r}: "
                          f"{info.error}", PluginLoadWarning, stacklevel=3)
            return
        if cls.name != info.name:
            cls.name = info.name  # the entry point name is the plugin's name
        info.obj = cls

    def infos(self, kind: str | None = None, *, load: bool = True) -> list[PluginInfo]:
        kinds = [kind] if kind else list(KINDS)
        out = []
        for k in kinds:
            for info in self._plugins[k].values():
                if load:
                    self._load(info)
                out.append(info)
        return sorted(out, key=lambda i: (KINDS.index(i.kind), i.name))

    def names(self, kind: str) -> list[str]:
        return sorted(n for n in self._plugins[kind] if "@" not in n)

    def find(self, name: str) -> list[PluginInfo]:
        """Plugins of any kind called ``name``."""
        return [i for k in KINDS for n, i in self._plugins[k].items()
                if n == name or n.startswith(name + "@")]

    def get(self, kind: str, name: str) -> type:
        """The component class; raises :class:`PluginError` saying what is wrong."""
        if kind not in self._plugins:
            raise PluginError(f"unknown plugin kind {kind!r}; kinds: {', '.join(KINDS)}")
        info = self._plugins[kind].get(name)
        if info is None:
            raise PluginError(f"no {kind} plugin named {name!r}; {closest(name, self.names(kind))}")
        if info.conflict:
            raise PluginError(f"two distributions publish the {kind} plugin {name!r}: "
                              f"{info.distribution!r} and {', '.join(map(repr, info.conflict))}; "
                              f"uninstall one of them")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", PluginLoadWarning)
            self._load(info)
        if info.error:
            raise PluginError(f"{kind} plugin {name!r} from distribution {info.distribution!r} "
                              f"is broken: {info.error}; reinstall or fix that distribution")
        return info.obj


_default: Registry | None = None


def default_registry() -> Registry:
    """The process-wide registry, discovered on first use."""
    global _default
    if _default is None:
        _default = Registry()
    return _default
