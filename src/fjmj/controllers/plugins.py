"""Controllers from outside fjmj: ``package.module:factory`` paths and the entry-point group.

A scenario file never imports code: it can name a law by ``controller.kind`` only if the law is
built in or an installed package registers it under the entry-point group ``fjmj.controllers``.
An explicit ``--controller package.module:factory`` on the command line imports the module the
user named. Either way the object found is a `ControllerSpec`, or a factory callable
``factory(params, model, gains)``; a factory with a ``gains`` attribute that is a dataclass
gets its ``[controller]`` table parsed into that class, one without gets ``None``.
"""

from __future__ import annotations

import dataclasses
import importlib
import os
from importlib.metadata import PathDistribution, distributions, entry_points

from fjmj.controllers import CONTROLLERS, Controller, ControllerSpec
from fjmj.errors import UserError

ENTRY_POINT_GROUP = "fjmj.controllers"


class PluginError(UserError, ValueError):
    """A controller that cannot be found, imported or built: one line."""


def as_spec(obj: object, where: str) -> ControllerSpec:
    """A `ControllerSpec` from a spec or a factory callable found at `where`."""
    if isinstance(obj, ControllerSpec):
        return obj
    if not callable(obj):
        raise PluginError(f"{where}: expected a controller factory (a callable) or a "
                          f"ControllerSpec, got {type(obj).__name__}")
    gains = getattr(obj, "gains", None)
    if gains is not None and not (isinstance(gains, type) and dataclasses.is_dataclass(gains)):
        raise PluginError(f"{where}: its 'gains' attribute must be a dataclass, got "
                          f"{type(gains).__name__}")
    doc = (getattr(obj, "__doc__", None) or "").strip().splitlines()
    return ControllerSpec(gains=gains, factory=obj, summary=doc[0] if doc else where)


def load_path(path: str) -> ControllerSpec:
    """Import ``package.module:attribute`` and return it as a `ControllerSpec`."""
    module_name, sep, attr = path.partition(":")
    if not sep or not module_name or not attr:
        raise PluginError(f"--controller {path!r}: expected package.module:factory")
    try:
        module = importlib.import_module(module_name)
    except Exception as exc:  # any import failure is the user's module, not fjmj
        raise PluginError(f"--controller {path!r}: cannot import {module_name!r} "
                          f"({type(exc).__name__}: {exc})") from None
    obj = module
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise PluginError(f"--controller {path!r}: {module_name!r} has no {attr!r}")
        obj = getattr(obj, part)
    return as_spec(obj, f"--controller {path!r}")


#: (signature, entry points by name) of the last `installed` call that could be cached.
_installed_cache: tuple[tuple, dict[str, object]] | None = None


def _signature() -> tuple | None:
    """What `importlib.metadata.entry_points` reads, as cheap facts: every distribution it
    finds (in its order: the stdlib lists sys.path's folders, a listing cached by folder
    mtime) and the stat of each one's entry_points.txt (mtime in ns, size, inode; None when
    absent). None when a distribution is not a folder on disk (it is then read every time).
    """
    sig = []
    for dist in distributions():
        path = getattr(dist, "_path", None)
        if type(dist) is not PathDistribution or not isinstance(path, os.PathLike):
            return None
        try:
            st = os.stat(os.path.join(path, "entry_points.txt"))
            sig.append((os.fspath(path), st.st_mtime_ns, st.st_size, st.st_ino))
        except OSError:
            sig.append((os.fspath(path), None))
    return tuple(sig)


def installed() -> dict[str, object]:
    """Entry points of the ``fjmj.controllers`` group, by name (not loaded).

    `entry_points` parses the entry_points.txt of every installed distribution (about 3 ms
    for a hundred); the result is kept while `_signature` is unchanged, so a package
    installed, removed or edited later in this process (or a changed sys.path) is seen.
    """
    global _installed_cache
    sig = _signature()
    if sig is not None and _installed_cache is not None and _installed_cache[0] == sig:
        return dict(_installed_cache[1])
    found = {ep.name: ep for ep in entry_points(group=ENTRY_POINT_GROUP)}
    _installed_cache = None if sig is None else (sig, found)
    return dict(found)


def known_kinds() -> list[str]:
    """Every name a scenario's ``controller.kind`` may take: built in, then installed."""
    return sorted({*CONTROLLERS, *installed()})


def lookup(kind: str) -> ControllerSpec | None:
    """The spec registered as `kind` (built in first, then entry points), or None."""
    if kind in CONTROLLERS:
        return CONTROLLERS[kind]
    ep = installed().get(kind)
    if ep is None:
        return None
    try:
        obj = ep.load()
    except Exception as exc:
        raise PluginError(f"controller.kind {kind!r}: the entry point {ep.value!r} cannot be "
                          f"loaded ({type(exc).__name__}: {exc})") from None
    return as_spec(obj, f"entry point {kind!r} ({ep.value})")


def build(spec: ControllerSpec, params, model, gains, where: str) -> Controller:
    """Call the factory and check that what it returns has the `Controller` protocol; a
    plug-in's controller (any spec not built in) comes behind `guard.Guarded`."""
    from fjmj.controllers import guard
    from fjmj.errors import one_line

    builtin = any(spec is known for known in CONTROLLERS.values())
    try:
        controller = spec.factory(params, model, gains) if builtin else \
            guard.guarded(where, "the factory", spec.factory, params, model, gains)
    except UserError:
        raise
    except Exception as exc:
        raise PluginError(f"{where}: the factory raised {type(exc).__name__}: "
                          f"{one_line(exc, 160)}") from None
    missing = [name for name in ("reset", "diagnostic_shapes", "diagnostic_units", "__call__")
               if not callable(getattr(controller, name, None))]
    if missing:
        raise PluginError(f"{where}: the factory returned {type(controller).__name__}, which "
                          f"lacks the Controller protocol's {', '.join(missing)}")
    return controller if builtin else guard.Guarded(controller, where)
