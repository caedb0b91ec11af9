"""leaderboard.html: the `Leaderboard` as one self-contained static page with sortable tables.

The page needs nothing beyond itself and the figures beside it: the style sheet and the sorting
script are inline, the favicon is an empty data URI (so a browser asks for no /favicon.ico),
and every path in it is relative to the page. Every text from the board is escaped before it
reaches the page; the markdown in the header, rule and notes goes through a small converter
for the subset fjmj writes: paragraphs, "- " lists, `code`, **bold** and [links](href).

Sorting: a click on a column heading sorts the table's rows by that column, ascending first,
then descending on the next click; the sorted heading carries `aria-sort`. A numeric column
sorts by the cells' `data-sort` (one or more numbers, compared in turn, e.g. "0.9 18" for a
completion rate and its count); a text column by the cell's text. A cell with an empty
`data-sort` (a missing value, "n/a", "—") sorts last either way; equal keys keep their order.

The same board gives the same bytes: nothing depends on the time, the machine or the locale.
"""

from __future__ import annotations

import html
import math
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import quote

from fjmj.leaderboard import Cell, Leaderboard, OverallRow, ScenarioTable
from fjmj.stats import Interval
from fjmj.summary import atomic

#: Alt text of the figures `Leaderboard.figures` names; any other figure's alt is its name.
FIGURE_ALT = {
    "profile": "performance profile: for each entry, the fraction of scenarios where its median "
               "RMS |z1| is within a factor of the best",
    "heatmap": "heat map: the median RMS |z1| and the completion of every entry in every "
               "scenario",
}

#: Link schemes a markdown link may use; any other (javascript:, data:) renders as plain text.
SAFE_SCHEMES = ("http", "https", "mailto")

_STYLE = """\
:root { color-scheme: light dark; --line: #8884; --head: #8881; --accent: #2563eb; }
body { font: 15px/1.45 system-ui, -apple-system, "Segoe UI", sans-serif; margin: 0 auto;
       max-width: 84rem; padding: 1rem 1.5rem 3rem; }
h1 { font-size: 1.6rem; margin-bottom: .5rem; }
h2 { font-size: 1.25rem; margin-top: 2.2rem; border-bottom: 1px solid var(--line); }
code { font: .92em ui-monospace, "SFMono-Regular", Menlo, Consolas, monospace; }
a { color: var(--accent); }
nav ul ul { columns: 14rem; }
.scroll { overflow-x: auto; }
table { border-collapse: collapse; margin: .75rem 0; font-variant-numeric: tabular-nums; }
caption { caption-side: bottom; text-align: left; font-size: .85em; opacity: .8;
          padding-top: .3rem; }
th, td { border-bottom: 1px solid var(--line); padding: .25rem .6rem; vertical-align: top; }
thead th { background: var(--head); text-align: left; white-space: nowrap; padding: 0; }
thead th[data-type="number"] { text-align: right; }
th button { all: inherit; background: none; border: 0; box-sizing: border-box; cursor: pointer;
            display: block; padding: .3rem .6rem; width: 100%; }
th button:focus-visible { outline: 2px solid var(--accent); }
th[aria-sort="ascending"] button::after { content: " \\25B2"; }
th[aria-sort="descending"] button::after { content: " \\25BC"; }
td.num, td > code:only-child, td > a.run { white-space: nowrap; }
td.num { text-align: right; }
figure { margin: 1rem 0; }
figure img { max-width: 100%; height: auto; }
figcaption { font-size: .85em; opacity: .8; }
"""

_SCRIPT = """\
"use strict";
(() => {
  function key(cell, type) {
    const raw = cell.dataset.sort;
    if (raw === "") return null;
    if (type !== "number") return raw === undefined ? cell.textContent.trim() : raw;
    if (raw === undefined) return null;
    const parts = raw.split(" ").map(Number);
    return parts.some(Number.isNaN) ? null : parts;
  }
  function compare(a, b) {
    if (!Array.isArray(a)) return a < b ? -1 : a > b ? 1 : 0;
    for (let i = 0; i < Math.min(a.length, b.length); i++) {
      if (a[i] !== b[i]) return a[i] < b[i] ? -1 : 1;
    }
    return a.length - b.length;
  }
  function sortBy(th) {
    const table = th.closest("table");
    const column = th.cellIndex;
    const descending = th.getAttribute("aria-sort") === "ascending";
    const body = table.tBodies[0];
    const rows = Array.from(body.rows, (row, index) =>
      ({ row, index, key: key(row.cells[column], th.dataset.type) }));
    rows.sort((a, b) => {
      if (a.key === null || b.key === null) {
        return (a.key === null) - (b.key === null) || a.index - b.index;
      }
      const order = compare(a.key, b.key);
      return (descending ? -order : order) || a.index - b.index;
    });
    body.append(...rows.map((r) => r.row));
    for (const other of th.parentElement.cells) other.removeAttribute("aria-sort");
    th.setAttribute("aria-sort", descending ? "descending" : "ascending");
  }
  for (const th of document.querySelectorAll("table.sortable thead th[data-type]")) {
    th.addEventListener("click", () => sortBy(th));
  }
})();
"""


@dataclass(frozen=True)
class _Td:
    """One table cell: its HTML (already escaped) and its sort key.

    Attributes:
        html: the cell's content, escaped.
        sort: the `data-sort` attribute: numbers separated by spaces, "" for a missing value
            (sorts last), None for none (a text column then sorts by the cell's text).
        title: a tooltip, or None.
    """

    html: str
    sort: str | None = None
    title: str | None = None


def render(board: Leaderboard) -> str:
    """The page of `board`: one self-contained HTML5 document.

    Args:
        board: the leaderboard; its figure, plot and folder paths are relative to the page.

    Returns:
        The document's text (write it as UTF-8, as `write_html` does).
    """
    ids = _scenario_ids(board.scenarios)
    contents = "".join(f'<li><a href="#{i}">{_esc(s.name)}</a></li>'
                       for s, i in zip(board.scenarios, ids, strict=True))
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en">',
        "<head>",
        '<meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>{_esc(board.title)}</title>",
        '<link rel="icon" href="data:,">',
        f"<style>\n{_STYLE}</style>",
        "</head>",
        "<body>",
        "<header>",
        f"<h1>{_esc(board.title)}</h1>",
        *(_markdown(p) for p in board.header),
        "</header>",
        '<nav aria-label="Contents">',
        '<h2 id="contents">Contents</h2>',
        '<ul><li><a href="#rule">Ranking rule</a></li><li><a href="#overall">Overall</a></li>'
        + (f"<li>Scenarios<ul>{contents}</ul></li>" if contents else "") + "</ul>",
        "</nav>",
        "<main>",
        '<section id="rule">',
        "<h2>Ranking rule</h2>",
        _markdown(board.rule),
        "</section>",
        '<section id="overall">',
        "<h2>Overall</h2>",
        _overall_table(board.overall),
        *(_markdown(p) for p in board.notes),
        *(_figure(path, FIGURE_ALT.get(name, name), name) for name, path in board.figures.items()),
        "</section>",
        *(_scenario_section(s, i) for s, i in zip(board.scenarios, ids, strict=True)),
        "</main>",
        f"<script>\n{_SCRIPT}</script>",
        "</body>",
        "</html>",
    ]
    return "\n".join(p for p in parts if p) + "\n"


def write_html(board: Leaderboard, path: str | os.PathLike) -> Path:
    """Write the page of `board` to `path` atomically (a temporary file beside it, renamed).

    Args:
        board: the leaderboard.
        path: the page's file; its folder must exist.

    Returns:
        `path`, as a Path.

    Raises:
        OSError: the folder is missing or not writable (nothing is left behind).
    """
    path = Path(path)
    data = render(board).encode("utf-8")
    with atomic(path) as tmp:
        tmp.write_bytes(data)
    return path


def _overall_table(rows: Sequence[OverallRow]) -> str:
    """The overall table: one row per entry, in the board's order."""
    columns = (("entry", "text"), ("group", "text"), ("mean rank", "number"),
               ("best alone / tied", "number"), ("completion", "number"),
               ("what it is", "text"))
    body = [
        (_Td(f"<code>{_esc(r.entry)}</code>"),
         _Td(_esc(r.group)),
         _interval(r.mean_rank),
         _Td(f"{r.best_alone} / {r.best_tied}", _key(r.best_alone, r.best_tied)),
         _completion(r.completed, r.episodes, r.completion),
         _Td(_inline(r.summary)))
        for r in rows
    ]
    return _table("Overall: one row per entry. Mean rank over the scenarios with a 95 % "
                  "bootstrap interval; completion with a 95 % Wilson interval. Click a "
                  "heading to sort.", columns, body)


def _scenario_section(s: ScenarioTable, anchor: str) -> str:
    """One scenario's section: its summary, what its episodes vary, its figure, its table."""
    columns = (("rank", "number"), ("entry", "text"), ("completion", "number"),
               ("RMS |z1| [rad]", "number"), ("max |z1| [rad]", "number"),
               ("RMS tip [m]", "number"), ("∫u² [N²m²s]", "number"),
               ("first violations", "number"), ("p vs next", "number"),
               ("wall time", "number"), ("run folder", "text"))
    body = [_scenario_row(c) for c in s.cells]
    ranks = [c.rank for c in s.cells]
    caption = (f"{s.name}: one row per entry, best rank first (=n: tied). Medians over the "
               "completed episodes with 95 % bootstrap intervals; p vs next: Holm-adjusted "
               "paired test against the entry ranked just below. Click a heading to sort.")
    parts = [
        f'<section id="{anchor}">',
        f"<h2>{_esc(s.name)}</h2>",
        f"<p>{_inline(s.summary)}</p>" if s.summary else "",
        f"<p>Episodes vary: <code>{_esc(s.varies)}</code></p>" if s.varies else "",
        _figure(s.plot, f"{s.name}: the entries compared", None) if s.plot else "",
        _table(caption, columns, body, sorted_by=0 if ranks == sorted(ranks) else None),
        "</section>",
    ]
    return "\n".join(p for p in parts if p)


def _scenario_row(c: Cell) -> tuple[_Td, ...]:
    """One entry's cells in a scenario's table."""
    if c.violations:
        low, high = c.violations[0], c.violations[-1]
        span = f"{low:.3g} s" if low == high else f"{low:.3g}–{high:.3g} s"
        violations = _Td(f"{len(c.violations)} of {c.episodes}, {span}",
                         _key(len(c.violations), low))
    else:
        violations = _Td("—", _key(0))
    if c.folder is None:
        folder = _Td("—", "")
    else:
        folder = _Td(f'<a class="run" href="{_url(c.folder)}">{_esc(c.folder)}</a>')
    return (
        _Td(_esc(c.rank_text), _key(c.rank)),
        _Td(f"<code>{_esc(c.entry)}</code>"),
        _completion(c.completed, c.episodes, c.completion,
                    ", ".join(f"{k} {v}" for k, v in c.statuses.items()) or None),
        _interval(c.rms_z1),
        _interval(c.max_z1),
        _interval(c.rms_tip),
        _interval(c.integral_u2),
        violations,
        _Td("—", "") if c.p_next is None else _Td(f"{c.p_next:.2g}", _key(c.p_next)),
        _Td(f"{c.wall_time:.2f} s", _key(c.wall_time)),
        folder,
    )


def _table(caption: str, columns: Sequence[tuple[str, str]], rows: Sequence[Sequence[_Td]],
           *, sorted_by: int | None = None) -> str:
    """A sortable table.

    Args:
        caption: its caption (plain text).
        columns: (heading, "number" or "text") per column.
        rows: the cells of each row, one per column.
        sorted_by: the column the rows are already in ascending order of (marked aria-sort).
    """
    heads = "".join(
        f'<th scope="col" data-type="{kind}"'
        + (' aria-sort="ascending"' if i == sorted_by else "")
        + f'><button type="button">{_esc(title)}</button></th>'
        for i, (title, kind) in enumerate(columns))
    lines = ['<div class="scroll">', '<table class="sortable">',
             f"<caption>{_esc(caption)}</caption>", f"<thead><tr>{heads}</tr></thead>", "<tbody>"]
    for row in rows:
        cells = []
        for (_, kind), td in zip(columns, row, strict=True):
            attrs = ' class="num"' if kind == "number" else ""
            if td.sort is not None:
                attrs += f' data-sort="{td.sort}"'
            if td.title is not None:
                attrs += f' title="{_esc(td.title)}"'
            cells.append(f"<td{attrs}>{td.html}</td>")
        lines.append(f"<tr>{''.join(cells)}</tr>")
    lines += ["</tbody>", "</table>", "</div>"]
    return "\n".join(lines)


def _interval(value: Interval, spec: str = ".3g") -> _Td:
    """An estimate with its interval; "n/a" (sorted last) without an estimate."""
    return _Td(_esc(value.text(spec)), _key(value.estimate))


def _completion(completed: int, episodes: int, rate: Interval, title: str | None = None) -> _Td:
    """"18/20, 90% [70%, 97%]", sorted by the rate, then by the count."""
    text = f"{completed}/{episodes}"
    if rate.estimate is not None:
        text += f", {rate.text('.0%')}"
    return _Td(_esc(text), _key(rate.estimate, completed), title)


def _figure(path: str, alt: str, caption: str | None) -> str:
    """A figure: the image at `path` (relative to the page) with its alt text."""
    img = f'<img src="{_url(path)}" alt="{_esc(alt)}">'
    cap = f"<figcaption>{_esc(caption)}</figcaption>" if caption else ""
    return f"<figure>{img}{cap}</figure>"


def _scenario_ids(scenarios: Sequence[ScenarioTable]) -> list[str]:
    """A unique id for each scenario's section ("scenario-" and its name, made id-safe)."""
    ids: list[str] = []
    for s in scenarios:
        base = "scenario-" + re.sub(r"[^A-Za-z0-9_.-]+", "-", s.name)
        anchor, n = base, 1
        while anchor in ids:
            n += 1
            anchor = f"{base}-{n}"
        ids.append(anchor)
    return ids


def _key(*values: float | None) -> str:
    """A `data-sort` value: the numbers separated by spaces, "" when any is missing or NaN."""
    if any(v is None or math.isnan(v) for v in values):
        return ""
    return " ".join(_number(v) for v in values)


def _number(value: float) -> str:
    """`value` as JavaScript's Number() reads it back exactly (repr, or ±Infinity)."""
    if isinstance(value, int) and not isinstance(value, bool):
        return str(value)
    value = float(value)
    if math.isinf(value):
        return "Infinity" if value > 0 else "-Infinity"
    return repr(value)


def _esc(text: str) -> str:
    """`text` escaped for HTML text and quoted attribute values."""
    return html.escape(str(text), quote=True)


def _url(path: str) -> str:
    """A relative path as a URL in an attribute: percent-encoded, then escaped."""
    return _esc(quote(str(path).replace(os.sep, "/"), safe="/"))


_INLINE = re.compile(
    r"`(?P<code>[^`\n]+)`"
    r"|\[(?P<text>[^\]\n]+)\]\((?P<href>[^()\s]+)\)"
    r"|\*\*(?P<bold>(?s:.+?))\*\*")
_SCHEME = re.compile(r"([A-Za-z][A-Za-z0-9+.-]*):")


def _inline(text: str) -> str:
    """Inline markdown as HTML: `code`, **bold**, [text](href); everything else escaped.

    A link whose href has a scheme outside `SAFE_SCHEMES` renders as its text.
    """
    out, pos = [], 0
    for m in _INLINE.finditer(text):
        out.append(_esc(text[pos:m.start()]))
        if m["code"] is not None:
            out.append(f"<code>{_esc(m['code'])}</code>")
        elif m["href"] is not None:
            scheme = _SCHEME.match(m["href"])
            if scheme is None or scheme[1].lower() in SAFE_SCHEMES:
                out.append(f'<a href="{_esc(m["href"])}">{_inline(m["text"])}</a>')
            else:
                out.append(_inline(m["text"]))
        else:
            out.append(f"<strong>{_inline(m['bold'])}</strong>")
        pos = m.end()
    out.append(_esc(text[pos:]))
    return "".join(out)


def _markdown(text: str) -> str:
    """Block markdown as HTML: paragraphs split by blank lines and "- " bullet lists.

    A list item goes on over the lines that follow it until a blank line or the next "- ".
    """
    blocks: list[str] = []
    para: list[str] = []
    items: list[list[str]] = []

    def close() -> None:
        if para:
            blocks.append(f"<p>{_inline(chr(10).join(para))}</p>")
            para.clear()
        if items:
            lis = "".join(f"<li>{_inline(chr(10).join(i))}</li>" for i in items)
            blocks.append(f"<ul>{lis}</ul>")
            items.clear()

    for line in text.splitlines():
        stripped = line.strip()
        if not stripped:
            close()
        elif line.lstrip(" ").startswith("- ") and len(line) - len(line.lstrip(" ")) < 4:
            if para:
                close()
            items.append([stripped[2:].strip()])
        elif items:
            items[-1].append(stripped)
        else:
            para.append(stripped)
    close()
    return "\n".join(blocks)
