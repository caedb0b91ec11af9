"""One source for each formula: `kernel` marks a reference function, `jit` compiles it with numba.

A kernel is a plain Python function written in the subset of numpy that numba's ``njit``
compiles: whole-array arithmetic with broadcasting, ``...`` and ``None`` indexing, loops over
one axis, NamedTuples of arrays and floats; no dicts, dataclasses, einsum, BLAS (``@``,
``linalg``) or ``**``; and of the transcendental functions only sin, cos and sqrt, whose numpy
and compiled results agree bit for bit (numpy's SIMD exp and tanh do not agree with libm, so
whatever needs them depends only on t or on constants and is computed beforehand in numpy).
The numpy path calls the function itself, uncompiled: it is the readable reference.

`jit(f)` builds the compiled twin on first use (numba is imported only then, and each twin is
cached on disk with ``cache=True``; ``error_model="numpy"``, so a scalar division by zero gives
inf or nan as it does in numpy instead of raising): a copy of f whose globals map every other
kernel it names to that kernel's twin, so a compiled kernel calls compiled kernels and the
reference calls references. Kernels refer to each other by name (``from fjmj.dynamics import
mass_matrix_k``), never through a module attribute.
"""

from __future__ import annotations

import hashlib
import inspect
import time
import types
from collections.abc import Callable

_TWINS: dict[Callable, Callable] = {}


def kernel(func: Callable | None = None, *, inline: bool = False):
    """Mark `func` as a kernel (it is returned unchanged); ``@kernel`` or ``@kernel(inline=True)``.

    With `inline`, its compiled twin is inlined into the compiled kernels that call it
    (numba's ``inline="always"``) instead of being called: a call of a separate numba function
    costs far more than a small kernel's arithmetic (its arguments, a chain's dozen arrays
    among them, are passed by value and reference-counted), so the small kernels of the
    control step are inlined. Called from Python it is compiled as any other.
    """
    def mark(f: Callable) -> Callable:
        f.__fjmj_kernel__ = True
        f.__fjmj_inline__ = bool(inline)
        return f

    return mark if func is None else mark(func)


def is_kernel(obj: object) -> bool:
    """True for a function marked by `kernel`."""
    return getattr(obj, "__fjmj_kernel__", False) is True


def available() -> bool:
    """True when numba can be imported."""
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


def _dependencies(func: Callable, bind: dict, seen: dict) -> None:
    """Every kernel `func` reaches through its globals (or `bind`), by name, into `seen`."""
    for name in func.__code__.co_names:
        obj = bind.get(name, func.__globals__.get(name))
        if is_kernel(obj) and obj not in seen.values():
            seen[f"{obj.__module__}.{obj.__qualname__}"] = obj
            _dependencies(obj, _open_in(obj, bind) or {}, seen)


def source_key(func: Callable, bind: dict | None = None) -> str:
    """A hash of the source of `func` and of every kernel it calls, transitively.

    numba's disk cache is keyed by the file of the function it compiles, not by the files of
    the kernels compiled into it; the twin's name carries this hash, so editing any kernel
    it depends on makes a new cache entry instead of reusing stale code.
    """
    seen = {f"{func.__module__}.{func.__qualname__}": func}
    _dependencies(func, bind or {}, seen)
    digest = hashlib.sha1()
    for name in sorted(seen):
        digest.update(name.encode())
        digest.update(_source(seen[name]))
    return digest.hexdigest()[:16]


_SOURCES: dict[Callable, bytes] = {}


def _source(func: Callable) -> bytes:
    """The source text of `func`, read once per process (a loop's twins share most kernels)."""
    text = _SOURCES.get(func)
    if text is None:
        text = _SOURCES[func] = inspect.getsource(func).encode()
    return text


def unroll(items: tuple) -> tuple:
    """``for a in unroll(items)``: a loop over a tuple whose items differ in type (arrays of
    different dimensions); uncompiled the tuple itself, compiled numba's ``literal_unroll``
    (`jit` puts it in), which compiles the body once per item."""
    return items


def bound(func: Callable, **names: Callable) -> Callable:
    """A copy of the kernel `func` in which the global `names` stand for the given kernels:
    the reference calls them as they are, and `jit` of the copy compiles them into its twin
    (one copy per binding; make it once and keep it, as `jit` caches by function).

    Raises:
        ValueError: `func` or a bound name is not a kernel.
    """
    for obj in (func, *names.values()):
        if not is_kernel(obj):
            raise ValueError(f"{getattr(obj, '__qualname__', obj)!r} is not a kernel")
    copy = types.FunctionType(func.__code__, {**func.__globals__, **names}, func.__name__,
                              func.__defaults__, func.__closure__)
    copy.__qualname__ = func.__qualname__
    copy.__module__ = func.__module__
    copy.__doc__ = func.__doc__
    return kernel(inline=getattr(func, "__fjmj_inline__", False))(copy)


def _open_in(func: Callable, bind: dict[str, Callable]) -> dict[str, Callable] | None:
    """The part of `bind` whose names `func` (a kernel `jit` compiles into another) uses and
    leaves open (its module binds them to None)."""
    names = func.__code__.co_names
    return {k: v for k, v in bind.items() if k in names and func.__globals__.get(k) is None} \
        or None


def jit(func: Callable, *, bind: dict[str, Callable] | None = None) -> Callable:
    """The numba-compiled twin of the kernel `func` (built once per process, cached on disk).

    Args:
        func: a kernel.
        bind: kernels to stand for global names that `func` leaves open (the compiled loop's
            law and plant), in `func` and in every kernel it calls that leaves the same names
            open; each combination is its own twin.

    Raises:
        ValueError: `func` is not a kernel.
        ImportError: numba is not installed.
    """
    bind = bind or {}
    key = (func, tuple(sorted(bind.items(), key=lambda item: item[0])))
    twin = _TWINS.get(key)
    if twin is not None:
        return twin
    if not is_kernel(func):
        raise ValueError(f"{func.__qualname__} is not a kernel")
    import numba

    names = dict(func.__globals__)
    for name in func.__code__.co_names:
        obj = bind.get(name, names.get(name))
        if is_kernel(obj) and obj is not func:
            names[name] = jit(obj, bind=_open_in(obj, bind))
        elif obj is unroll:
            names[name] = numba.literal_unroll
    copy = types.FunctionType(func.__code__, names, func.__name__, func.__defaults__,
                              func.__closure__)
    copy.__qualname__ = f"{func.__qualname__}_{source_key(func, bind)}"
    copy.__module__ = func.__module__
    copy.__doc__ = func.__doc__
    inline = "always" if getattr(func, "__fjmj_inline__", False) else "never"
    twin = numba.njit(cache=True, error_model="numpy", inline=inline)(copy)
    names[func.__name__] = twin  # a kernel that calls itself calls its twin
    _TWINS[key] = twin
    return twin


def warm(call: Callable[[], object]) -> float:
    """Run `call` once (it triggers compilation or a cache load) and return its wall time, s."""
    start = time.perf_counter()
    call()
    return time.perf_counter() - start


@kernel(inline=True)
def put_k(row, offset, a):
    """Copy the array `a` (C order) into row[offset:offset + a.size]; the next offset.

    (It iterates over ``a.flat``: compiled, ``a.ravel()`` costs a call of about 50 ns.)
    """
    i = offset
    for value in a.flat:
        row[i] = value
        i += 1
    return i



@kernel(inline=True)
def put_row2_k(row, offset, a, r):
    """`put_k` of a[r] for a 2-D array a, without making the view a[r] (compiled, a view
    costs a reference count); the next offset."""
    i = offset
    for c in range(a.shape[1]):
        row[i] = a[r, c]
        i += 1
    return i


@kernel(inline=True)
def put_row3_k(row, offset, a, r):
    """`put_k` of a[r] for a 3-D C-order array a, without making the view a[r]; the next
    offset."""
    i = offset
    for b in range(a.shape[1]):
        for c in range(a.shape[2]):
            row[i] = a[r, b, c]
            i += 1
    return i
