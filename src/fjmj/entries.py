"""The entries of the leaderboard: the shipped controllers as published, tuned gains, plug-ins.

An entry is a controller with its gains: a ``[controller]`` table that `fjmj bench` (and
`fjmj sweep --controllers`, and `fjmj tune`) puts on every scenario, or a plug-in path.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from fjmj.errors import UserError


class EntryError(UserError, ValueError):
    """An unknown entry or a bad gains folder: one line."""


@dataclass(frozen=True)
class Entry:
    """One controller of the leaderboard.

    Attributes:
        name: its column in the leaderboard.
        table: the ``[controller]`` table put on every scenario (None for a plug-in).
        plugin: ``package.module:factory`` of a controller outside fjmj, or None.
        summary: what it is, one line.
        group: "as published" (printed or default gains) or "tuned, budget N".
    """

    name: str
    table: dict | None = None
    plugin: str | None = None
    summary: str = ""
    group: str = "as published"


#: The shipped controllers with their default gains, and the paper law's ablations.
DEFAULT_ENTRIES = (
    Entry("paper", {"kind": "paper"}, summary="the paper's law as printed, its NDO eq. (5)"),
    Entry("paper_exact_ndo", {"kind": "paper", "observer": {"kind": "exact"}},
          summary="the paper's law with the momentum-consistent NDO (gain 1)"),
    Entry("paper_no_ndo", {"kind": "paper", "observer": {"kind": "none"}},
          summary="the paper's law with d̂ = 0"),
    Entry("pd_gravity", {"kind": "pd_gravity"},
          summary="motor-side PD + gravity at the set point (Tomei 1991)"),
    Entry("singular_perturbation", {"kind": "singular_perturbation"},
          summary="composite control: rigid computed torque + fast damping (Spong 1987)"),
    Entry("feedback_linearization", {"kind": "feedback_linearization"},
          summary="exact linearisation (Spong 1987), d̂ = 0"),
    Entry("feedback_linearization_ndo",
          {"kind": "feedback_linearization", "observer": {"kind": "exact", "gain": 50.0}},
          summary="exact linearisation (Spong 1987) with the exact NDO, c = 50 1/s"),
    Entry("dsc_model", {"kind": "dsc_model"},
          summary="the paper's SDF and filters with model cancellation (DSC) and the exact NDO"),
)


def entries(names: list[str] | None, plugins: list[str] = (),
            tuned: list[Entry] = ()) -> list[Entry]:
    """The entries named (default: all of DEFAULT_ENTRIES and every tuned one), plus one per
    plug-in path.

    A name is a default entry's name, a tuned entry's name (from `tuned_entries`), or any
    registered controller kind (default gains).
    """
    from fjmj.controllers import plugins as plug

    by_name = {e.name: e for e in (*DEFAULT_ENTRIES, *tuned)}
    out = []
    for name in (names if names is not None else list(by_name)):
        if name in by_name:
            out.append(by_name[name])
        elif plug.lookup(name) is not None:
            out.append(Entry(name, {"kind": name}))
        else:
            known = sorted({*by_name, *plug.known_kinds()})
            raise EntryError(f"--controllers: unknown controller {name!r}; known: "
                             f"{', '.join(known)}")
    for path in plugins:
        plug.load_path(path)  # fail here, once, with the user's one-line error
        out.append(Entry(path, plugin=path, summary="plug-in"))
    if not out:
        raise EntryError("--controllers: no controller to run")
    return out


def slug(name: str) -> str:
    """An entry's name as a file or folder name (a plug-in path's ':' and '/' become '_')."""
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in name)


def tuned_entries(folder: str | Path) -> list[Entry]:
    """One entry per gains file ``NAME.toml`` in `folder` (what `fjmj tune` writes): its
    ``[controller]`` table (and the plug-in its ``[tuning] plugin`` names), named
    ``NAME_tuned``, in the group its ``[tuning] budget`` states.

    Raises:
        EntryError: not a folder, no gains files, or a file without a [controller] table
            (with a kind, unless it tunes a plug-in).
    """
    import tomllib

    folder = Path(folder)
    if not folder.is_dir():
        raise EntryError(f"--gains {folder}: not a folder")
    files = sorted(folder.glob("*.toml"))
    if not files:
        raise EntryError(f"--gains {folder}: no gains files (*.toml) in it")
    out = []
    for path in files:
        try:
            doc = tomllib.loads(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
            raise EntryError(f"--gains {path}: not a gains file ({type(exc).__name__})") \
                from None
        table, tuning = doc.get("controller"), doc.get("tuning", {})
        tuning = tuning if isinstance(tuning, dict) else {}
        plugin = tuning.get("plugin") if isinstance(tuning.get("plugin"), str) else None
        if not isinstance(table, dict) or (plugin is None and
                                           not isinstance(table.get("kind"), str)):
            raise EntryError(f"--gains {path}: no [controller] table with a kind")
        if plugin is not None:
            from fjmj.controllers import plugins as plug

            plug.load_path(plugin)  # the user's one-line error, once
        budget = tuning.get("budget")
        of = tuning.get("entry", path.stem)
        group = f"tuned, budget {budget}" if isinstance(budget, int) else "tuned"
        out.append(Entry(f"{path.stem}_tuned", table, plugin=plugin,
                         summary=f"{of}, tuned by fjmj tune", group=group))
    return out
