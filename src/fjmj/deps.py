"""The packages fjmj runs on: the versions installed, the ranges fjmj supports, and the guard.

The supported ranges are read from fjmj's own installed metadata (the ``dependencies`` and
extras of ``pyproject.toml``), so they are written once. `check` compares them with what this
interpreter has installed, reading package metadata only (nothing is imported), and raises a
one-line `DependencyError` for the first package outside its range: the CLI stops before any
work with exit 2, instead of a traceback from a writer process or a worker later.

`versions` names the versions a result was made with; summary.json, the MCAP metadata, the
bench and sweep tables and the committed reports carry it, and `other_mujoco` says when an
earlier result came from another MuJoCo (whose numerics change between releases).
"""

from __future__ import annotations

import functools
import importlib.metadata as md
import os
import platform
import sys
from collections.abc import Callable

from packaging.requirements import InvalidRequirement, Requirement
from packaging.utils import canonicalize_name
from packaging.version import InvalidVersion, Version

from fjmj.errors import UserError

#: The command that installs exactly the tested versions (from a checkout of fjmj).
LOCK_COMMAND = "pip install --require-hashes -r requirements-lock.txt"

#: Packages whose versions every result records (besides fjmj itself and Python).
RECORDED = ("mujoco", "numpy", "numba", "rerun-sdk")


class DependencyError(UserError):
    """An installed package outside the range fjmj supports (or missing): one line, exit 2."""


@functools.cache
def _dist_infos() -> dict[str, str]:
    """Normalised name -> version of every ``NAME-VERSION.dist-info`` folder on sys.path,
    first one found winning, as importlib.metadata finds them (one listing per folder: about
    a millisecond, against 2 ms for each `importlib.metadata.version`)."""
    found: dict[str, str] = {}
    for entry in sys.path:
        try:
            names = os.listdir(entry or ".")
        except OSError:
            continue
        for folder in names:
            if folder.endswith(".dist-info") and "-" in folder:
                name, version = folder.removesuffix(".dist-info").split("-", 1)
                found.setdefault(canonicalize_name(name), version)
    return found


def installed(name: str) -> str | None:
    """The installed version of the distribution `name`, or None when it is not installed."""
    version = _dist_infos().get(canonicalize_name(name))
    if version is not None:
        return version
    try:  # an egg-info or another finder's distribution
        return md.version(name)
    except md.PackageNotFoundError:
        return None


def versions() -> dict[str, str]:
    """The versions of fjmj, MuJoCo, numpy, numba, rerun-sdk and Python in this interpreter
    ("" for a package that is not installed); keys: fjmj, mujoco, numpy, numba, rerun-sdk,
    python."""
    from fjmj import __version__

    out = {"fjmj": __version__}
    for name in RECORDED:
        out[name] = installed(name) or ""
    out["python"] = platform.python_version()
    return out


#: How the reports name each recorded package.
_LABELS = {"fjmj": "fjmj", "mujoco": "MuJoCo", "numpy": "numpy", "numba": "numba",
           "rerun-sdk": "rerun-sdk", "python": "Python"}


def describe(made_with: dict[str, str]) -> str:
    """`versions()` as the reports' headers write it: "fjmj 0.1.0, MuJoCo 4.2.0, …"."""
    return ", ".join(f"{label} {made_with[key]}" for key, label in _LABELS.items()
                     if made_with.get(key))


@functools.cache
def requirements() -> tuple[Requirement, ...]:
    """fjmj's declared requirements (with their extras markers), from its installed metadata;
    empty when fjmj runs from a source tree that was never installed."""
    try:
        lines = md.requires("fjmj") or []
    except md.PackageNotFoundError:
        return ()
    out = []
    for line in lines:
        try:
            out.append(Requirement(line))
        except InvalidRequirement:  # metadata fjmj did not write; nothing to check there
            continue
    return tuple(out)


def _applies(req: Requirement, extras: tuple[str, ...]) -> bool:
    """Whether `req` applies to this interpreter with `extras` requested."""
    if req.marker is None:
        return True
    return any(req.marker.evaluate({"extra": e}) for e in ("", *extras))


def problems(extras: tuple[str, ...] = (),
             version_of: Callable[[str], str | None] | None = None) -> list[tuple[str, str]]:
    """(what is wrong, the pip requirement that mends it) for each requirement of fjmj (and of
    `extras`) this interpreter does not meet.

    Args:
        extras: optional extras to check too, e.g. ("ray",).
        version_of: name -> installed version or None (default `installed`).
    """
    version_of = version_of or installed
    out = []
    for req in requirements():
        if not _applies(req, extras):
            continue
        have = version_of(req.name)
        wanted = ",".join(sorted(map(str, req.specifier), key=lambda s: s[0] != ">"))
        fix = f"{req.name}{wanted}"
        if have is None:
            out.append((f"{req.name} is not installed (fjmj needs {wanted or 'it'})", fix))
            continue
        try:
            ok = req.specifier.contains(Version(have), prereleases=True)
        except InvalidVersion:
            ok = False
        if not ok:
            out.append((f"{req.name} {have} is installed, fjmj supports {wanted}", fix))
    return out


def check(extras: tuple[str, ...] = (),
          version_of: Callable[[str], str | None] | None = None) -> None:
    """Raise `DependencyError` naming the first package outside fjmj's supported range.

    Raises:
        DependencyError: a required package (or one of `extras`') is missing or outside its
            range; the message names it, its version, the range and the commands that
            install a supported version or the tested ones.
    """
    found = problems(extras, version_of)
    if found:
        what, fix = found[0]
        more = f" (and {len(found) - 1} more)" if len(found) > 1 else ""
        raise DependencyError(f"{what}{more}: `pip install '{fix}'`, or the tested versions "
                              f"with `{LOCK_COMMAND}` in fjmj's checkout")


def read_lock(path: str | os.PathLike) -> dict[str, str]:
    """Normalised name -> version of every ``NAME==VERSION`` pin of a requirements lock."""
    import re

    pins = {}
    with open(path, encoding="utf-8") as f:
        for line in f:
            found = re.match(r"^([A-Za-z0-9._-]+)==([^\s;\\]+)", line)
            if found:
                pins[canonicalize_name(found.group(1))] = found.group(2)
    return pins


def recorded_versions(path: str | os.PathLike) -> dict[str, str] | None:
    """The versions an earlier result says it was made with, or None (no such file, or none
    readable in it): a summary.json's ``versions``, a results.json's ``*_version`` columns,
    or the "MuJoCo X" of a report's header (leaderboard.md, reproduction.md, tuning.md)."""
    import json
    import re

    try:
        with open(path, encoding="utf-8") as f:
            text = f.read(1 << 26)
    except (OSError, UnicodeDecodeError):
        return None
    if str(path).endswith(".md"):
        found = re.search(r"MuJoCo (\d[\w.+-]*\w)", text)
        return {"mujoco": found.group(1)} if found else None
    try:
        data = json.loads(text)
    except ValueError:
        return None
    if isinstance(data, dict) and isinstance(data.get("versions"), dict):
        return {str(k): str(v) for k, v in data["versions"].items()}
    if isinstance(data, list) and data and isinstance(data[0], dict):
        return {k.removesuffix("_version").replace("_", "-"): str(v)
                for k, v in data[0].items() if k.endswith("_version")}
    return None


def other_mujoco(path: str | os.PathLike, what: str) -> str:
    """A warning ("" if none) when the earlier result at `path` (see `recorded_versions`) was
    made with another MuJoCo than this interpreter's; `what` names that result."""
    made_with = recorded_versions(path)
    theirs = (made_with or {}).get("mujoco")
    ours = installed("mujoco")
    if not theirs or theirs == ours:
        return ""
    return (f"{what} was made with MuJoCo {theirs}, this is MuJoCo {ours}: MuJoCo's numerics "
            "change between releases, so numbers may differ")
