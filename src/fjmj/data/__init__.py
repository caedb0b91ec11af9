"""The scenarios and models shipped with fjmj, as package data read through importlib.resources.

A shipped scenario has a name: its path under ``scenarios/`` without ``.toml``
(``paper_2link``, ``suite/arm3``, ``tuning/tracking/paper_multisine``). `find` also accepts
the file name alone (``arm3``) where it is unique. In a checkout the repository's
``scenarios/`` and ``models/`` are links to these folders, so both spellings name one file.
"""

from __future__ import annotations

import functools
from importlib import resources
from pathlib import Path

#: The package's data folder (a real folder: fjmj is installed unzipped).
ROOT = Path(str(resources.files(__name__)))
SCENARIOS = ROOT / "scenarios"
#: The leaderboard's suite (`fjmj bench`'s default).
SUITE = SCENARIOS / "suite"
#: The tuning scenarios, never in the suite.
TUNING = SCENARIOS / "tuning"
#: The committed MJCF files of the presets.
MODELS = ROOT / "models"
#: The tuned gains `fjmj tune` wrote for the leaderboard (`fjmj bench --gains`).
TUNED = ROOT / "tuned"


@functools.cache
def shipped() -> dict[str, Path]:
    """Name -> file of every shipped scenario, sorted by name."""
    files = sorted(SCENARIOS.rglob("*.toml"))
    return {f.relative_to(SCENARIOS).with_suffix("").as_posix(): f for f in files}


def find(name: str) -> Path | None:
    """The shipped scenario called `name` (its name, or its file name when that is unique,
    with or without ``.toml``), or None."""
    key = name.removesuffix(".toml")
    table = shipped()
    if key in table:
        return table[key]
    matches = [path for k, path in table.items() if k.rsplit("/", 1)[-1] == key]
    return matches[0] if len(matches) == 1 else None


def summary(path: Path, limit: int = 100) -> str:
    """The first sentence of a scenario file's header comment, cut at a word to at most
    `limit` characters ("" if the file starts with no comment)."""
    words = []
    with open(path, encoding="utf-8") as f:
        for line in f:
            text = line.strip()
            if not text.startswith("#"):
                break
            words.append(text.lstrip("#").strip())
    header = " ".join(w for w in words if w)
    end = header.find(". ")
    text = header if end < 0 else header[: end + 1]
    if len(text) <= limit:
        return text
    return text[: limit - 1].rsplit(" ", 1)[0] + "…"
