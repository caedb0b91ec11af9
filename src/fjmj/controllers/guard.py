"""The boundary around a plug-in controller: what it raises, returns or does to the process.

fjmj's own laws are trusted code; a plug-in (``--controller package.module:factory``, an entry
point) is not. `Guarded` wraps one, so that every way it can break the protocol ends as one
`runner.ControllerError` line naming the method and what happened:

- anything it raises, `BaseException` included: ``SystemExit`` (``sys.exit``), a
  ``KeyboardInterrupt`` of its own under ``fjmj run`` (whose signals never raise inside the
  loop, `fjmj.interrupts`), a write into the read-only arrays it is given;
- ``os._exit`` called inside one of its methods (refused: it would end the process with no
  summary.json and exit 0);
- diagnostics that are not a ``{name: shape}`` table of whole numbers, hold more numbers per
  step than `MAX_DIAGNOSTIC_NUMBERS`, or are not returned as declared;
- a ``__call__`` that returns anything but ``(u, diagnostics)``.

The runner ends a run as ``controller_error`` when the error comes inside its loop (the files
are finished up to that step) and the CLI exits 2. What no wrapper can stop: a plug-in that
kills its own process (``os.kill``, ``os.abort``) or blocks inside C code that never returns
to Python (a second SIGINT/SIGTERM ends it then, `fjmj.interrupts`).
"""

from __future__ import annotations

import os
import threading

import numpy as np

from fjmj import interrupts
from fjmj.errors import one_line
from fjmj.runner import ControllerError

#: Most numbers a plug-in's diagnostics may hold per control step (a shipped law has at most a
#: few hundred). The runner keeps every step in memory; `scenario.MAX_RUN_BYTES` bounds the
#: rest of a run.
MAX_DIAGNOSTIC_NUMBERS = 10_000

_inside = interrupts.in_plugin  # depth of guarded calls in each thread


class _ExitCalled(BaseException):
    """os._exit called inside a guarded method (raised in its place)."""

    def __init__(self, code) -> None:
        super().__init__(code)
        self.code = code


def _exit(code) -> None:
    """os._exit, except inside a plug-in's method, where it raises `_ExitCalled`."""
    if getattr(_inside, "depth", 0):
        raise _ExitCalled(code)
    interrupts.real_exit(code)


_installed = False
_install_lock = threading.Lock()


def _install() -> None:
    """Put `_exit` in os._exit's place, once per process (outside a plug-in's call it is the
    same function)."""
    global _installed
    with _install_lock:
        if not _installed:
            os._exit = _exit
            _installed = True


def guarded(where: str, what: str, fn, *args):
    """fn(*args) of a plug-in behind the boundary (see the module): whatever it raises, or an
    os._exit, becomes a one-line `ControllerError` "WHERE: WHAT raised …"; fjmj's own
    `interrupts.Interrupted` and `interrupts.LoopStop` pass, and so does a KeyboardInterrupt
    outside ``fjmj run`` (a real Ctrl-C in library use)."""
    _install()
    _inside.depth = getattr(_inside, "depth", 0) + 1
    try:
        return fn(*args)
    except (interrupts.Interrupted, interrupts.LoopStop):
        raise
    except _ExitCalled as exc:
        raise ControllerError(f"{where}: {what} called os._exit({exc.code!r})") from None
    except KeyboardInterrupt:
        if interrupts.active() is None:
            raise
        raise ControllerError(f"{where}: {what} raised KeyboardInterrupt") from None
    except BaseException as exc:
        raise ControllerError(f"{where}: {what} raised {type(exc).__name__}: "
                              f"{one_line(exc, 160)}") from None
    finally:
        _inside.depth -= 1


class Guarded:
    """A plug-in controller behind the boundary (see the module); the `Controller` protocol.

    Attributes:
        inner: the plug-in's own controller object.
        where: how messages name it, e.g. "controller 'mypkg.laws:make'".
    """

    def __init__(self, inner, where: str) -> None:
        self.inner, self.where = inner, where
        self._shapes: dict[str, tuple[int, ...]] | None = None

    def _call(self, method: str, *args):
        return guarded(self.where, f"{method}()", getattr(self.inner, method), *args)

    def diagnostic_shapes(self) -> dict[str, tuple[int, ...]]:
        """The plug-in's table, checked: names to tuples of whole numbers >= 0, at most
        `MAX_DIAGNOSTIC_NUMBERS` numbers in all."""
        raw = self._call("diagnostic_shapes")
        what = f"{self.where}: diagnostic_shapes()"
        if not isinstance(raw, dict):
            raise ControllerError(f"{what} must return a dict of name -> shape, got "
                                  f"{type(raw).__name__}")
        shapes, total = {}, 0
        for key, shape in raw.items():
            if not isinstance(key, str) or not key.isprintable() or not key:
                raise ControllerError(f"{what}: a name must be a printable string, got "
                                      f"{one_line(repr(key))}")
            if not isinstance(shape, tuple | list) or not all(
                    isinstance(s, int | np.integer) and not isinstance(s, bool) and s >= 0
                    for s in shape):
                raise ControllerError(f"{what}: {one_line(key)!r} must be a tuple of whole "
                                      f"numbers >= 0, got {one_line(repr(shape))}")
            shapes[key] = tuple(int(s) for s in shape)
            total += int(np.prod(shapes[key], dtype=object))
            if total > MAX_DIAGNOSTIC_NUMBERS:
                raise ControllerError(f"{what}: more than {MAX_DIAGNOSTIC_NUMBERS} numbers "
                                      "per control step (the runner keeps every step)")
        self._shapes = shapes
        return dict(shapes)

    def diagnostic_units(self) -> dict[str, tuple[str, ...]]:
        """The plug-in's units table (a dict, else a `ControllerError`)."""
        units = self._call("diagnostic_units")
        if not isinstance(units, dict):
            raise ControllerError(f"{self.where}: diagnostic_units() must return a dict, got "
                                  f"{type(units).__name__}")
        return units

    def reset(self, t, y, ref, bounds) -> None:
        """The plug-in's reset."""
        self._call("reset", t, y, ref, bounds)

    def __call__(self, t, y, ref, bounds, dt):
        """The plug-in's (u, diagnostics), checked: a pair, its diagnostics as declared."""
        out = self._call("__call__", t, y, ref, bounds, dt)
        if not isinstance(out, tuple) or len(out) != 2:
            got = f"a tuple of {len(out)}" if isinstance(out, tuple) else type(out).__name__
            raise ControllerError(f"{self.where}: __call__() must return (u, diagnostics), "
                                  f"got {got}")
        u, diag = out
        shapes = self._shapes if self._shapes is not None else self.diagnostic_shapes()
        if shapes or not isinstance(diag, dict):
            _check_diagnostics(diag, shapes, self.where)
        return u, diag


def _check_diagnostics(diag, shapes: dict, where: str) -> None:
    """`diag` is a dict with a real array of the declared shape under each declared name."""
    what = f"{where}: __call__()'s diagnostics"
    if not isinstance(diag, dict):
        raise ControllerError(f"{what} must be a dict, got {type(diag).__name__}")
    for key, shape in shapes.items():
        if key not in diag:
            raise ControllerError(f"{what} lack {one_line(key)!r}, which "
                                  "diagnostic_shapes() declares")
        value = np.asarray(diag[key])
        if value.dtype.kind not in "biuf" or value.shape != shape:
            raise ControllerError(f"{what}: {one_line(key)!r} must be real numbers of shape "
                                  f"{shape}, got {value.dtype.name} of shape {value.shape}")
