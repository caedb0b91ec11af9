"""leaderboard.html: escaped text, cells as shown, paths that resolve, the same bytes; and in
headless Chromium no console message, every figure loaded, and tables that sort on a click."""

from __future__ import annotations

import os
import shutil
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote

import pytest
from matplotlib.figure import Figure

from fjmj.leaderboard import Cell, Leaderboard, OverallRow, ScenarioTable
from fjmj.leaderboard_html import render, write_html
from fjmj.stats import Interval

try:
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service
    from selenium.webdriver.common.by import By
except ImportError:  # the browser tests skip (or fail, when required) below
    webdriver = None

CHROMIUM = Path("/usr/bin/chromium")
CHROMEDRIVER = Path("/usr/bin/chromedriver")
REQUIRED = bool(os.environ.get("FJMJ_REQUIRE_BROWSER"))
HAVE_BROWSER = CHROMIUM.is_file() and CHROMEDRIVER.is_file() and webdriver is not None

browser_test = pytest.mark.skipif(
    not HAVE_BROWSER and not REQUIRED,
    reason=f"needs selenium, {CHROMIUM} and {CHROMEDRIVER} (set FJMJ_REQUIRE_BROWSER to "
           "make their absence a failure)")

SCRIPT_TEXT = "<script>alert('x')</script>"

# The arm3 table as the page shows it, best rank first: rank, entry, completion, RMS |z1|,
# max |z1|, RMS tip, ∫u², first violations, p vs next, wall time, run folder.
ARM3_ROWS = [
    ["1", "dsc_model", "10/10, 100% [72%, 100%]", "0.0252 [0.0241, 0.0263]",
     "0.0612 [0.058, 0.066]", "0.00649 [0.006, 0.007]", "448 [440, 456]", "—", "0.002",
     "2.31 s", "runs/arm3/dsc_model"],
    ["=2", "pd & gravity", "10/10, 100% [72%, 100%]", "0.0111", "0.0913", "0.0887", "422",
     "—", "0.41", "1.90 s", "—"],
    ["=2", "paper", "7/10, 70% [40%, 89%]", "n/a", "n/a", "n/a", "3.7e+07",
     "3 of 10, 0.291–0.316 s", "—", "0.05 s", "runs/arm3/paper"],
]


NA = Interval(None)


def _cell(entry, rank, *, tied=False, rms=NA, completed=10, violations=(), p_next=None,
          folder=None, wall_time=1.0, others=(NA, NA, NA)):
    rate = {10: Interval(1.0, 0.7225, 1.0), 7: Interval(0.7, 0.3968, 0.8922)}[completed]
    statuses = {"completed": completed}
    if completed < 10:
        statuses["constraint_violated"] = 10 - completed
    return Cell(entry=entry, episodes=10, completed=completed, completion=rate, rms_z1=rms,
                max_z1=others[0], rms_tip=others[1], integral_u2=others[2],
                statuses=statuses, violations=violations, score=float(rank), rank=rank,
                tied=tied, p_next=p_next, folder=folder, wall_time=wall_time)


def _board() -> Leaderboard:
    arm3 = ScenarioTable(
        name="arm3", summary="Three links track a `sin` reference.",
        varies="run.seed; reference.phase ~ uniform(0, 6.283)",
        plot="board/profile.png",
        cells=(
            _cell("dsc_model", 1, rms=Interval(0.0252, 0.0241, 0.0263), p_next=0.002,
                  folder="runs/arm3/dsc_model", wall_time=2.31,
                  others=(Interval(0.0612, 0.058, 0.066), Interval(0.00649, 0.006, 0.007),
                          Interval(448.0, 440.0, 456.0))),
            _cell("pd & gravity", 2, tied=True, rms=Interval(0.0111), p_next=0.41,
                  wall_time=1.9,
                  others=(Interval(0.0913), Interval(0.0887), Interval(422.0))),
            _cell("paper", 2, tied=True, completed=7, violations=(0.291, 0.3, 0.316),
                  folder="runs/arm3/paper", wall_time=0.05,
                  others=(Interval(None), Interval(None), Interval(3.7e7))),
        ))
    push = ScenarioTable(
        name=f"tip push & {SCRIPT_TEXT}", summary=f"A push {SCRIPT_TEXT} at t = 5 s.",
        varies="", cells=(
            _cell("pd & gravity", 1, rms=Interval(0.03, 0.02, 0.04), p_next=0.0001,
                  folder="runs/tip push/pd & gravity"),
            _cell("dsc_model", 2, rms=Interval(0.05, 0.04, 0.06), p_next=0.03,
                  folder="runs/tip push/dsc_model"),
            _cell("paper", 3, completed=7, violations=(1.5,)),
        ))
    overall = (
        OverallRow("dsc_model", "as published", "the paper's SDF with `model` cancellation",
                   Interval(1.5, 1.0, 2.0), 1, 0, Interval(1.0, 0.83, 1.0), 20, 20),
        OverallRow("pd & gravity", "tuned, budget 50", f"motor-side PD {SCRIPT_TEXT}",
                   Interval(1.5, 1.0, 2.0), 1, 1, Interval(1.0, 0.83, 1.0), 20, 20),
        OverallRow("paper", "as published", "the law as printed", Interval(2.5),
                   0, 1, Interval(0.7, 0.48, 0.85), 14, 20),
    )
    return Leaderboard(
        title="fjmj leaderboard & friends",
        header=("Made by `make leaderboard <x>` on **4.2.0**; see "
                "[the docs](docs/a.md?x=1&y=2) and [bad](javascript:alert).",
                f"Raw {SCRIPT_TEXT} stays text."),
        rule="**Ranking rule:** status first, then RMS |z1| (a missing value ranks last).",
        overall=overall, scenarios=(arm3, push),
        figures={"profile": "board/profile.png", "heatmap": "board/heat map.png"},
        notes=("Notes:\n- first `a < b`\n- second\n  continued", "A last & final word."))


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    """A folder with leaderboard.html, its two figures and the run folders it links."""
    root = tmp_path_factory.mktemp("site")
    (root / "board").mkdir()
    for name, color in (("profile.png", "C0"), ("heat map.png", "C1")):
        fig = Figure(figsize=(1.0, 0.75), dpi=40)
        fig.add_subplot().plot([0, 1, 2], [0, 1, 0], color=color)
        fig.savefig(root / "board" / name, format="png")
    for folder in ("arm3/dsc_model", "arm3/paper", "tip push/pd & gravity",
                   "tip push/dsc_model"):
        (root / "runs" / folder).mkdir(parents=True)
    write_html(_board(), root / "leaderboard.html")
    return root


class _Page(HTMLParser):
    """What the checks read from a page: images, links, ids, and every table's cells."""

    def __init__(self, text: str):
        super().__init__(convert_charrefs=True)
        self.images: list[str] = []
        self.links: list[tuple[str, str | None]] = []
        self.ids: list[str] = []
        self.tables: list[list[list[tuple[str, str | None]]]] = []
        self._cell: list[str] | None = None
        self._sort: str | None = None
        self.feed(text)
        self.close()

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if "id" in a:
            self.ids.append(a["id"])
        if tag == "img":
            self.images.append(a["src"])
        elif tag == "a":
            self.links.append((a["href"], a.get("class")))
        elif tag == "table":
            self.tables.append([])
        elif tag == "tr":
            self.tables[-1].append([])
        elif tag in ("td", "th"):
            self._cell, self._sort = [], a.get("data-sort")

    def handle_endtag(self, tag):
        if tag in ("td", "th"):
            self.tables[-1][-1].append(("".join(self._cell), self._sort))
            self._cell = None

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)


def test_text_is_escaped_and_markdown_rendered(site):
    text = (site / "leaderboard.html").read_text(encoding="utf-8")
    assert text.count("<script") == 1  # the page's own sorting script
    # The header, an overall row, and the second scenario's contents link, heading, summary
    # and caption.
    assert text.count("&lt;script&gt;alert(&#x27;x&#x27;)&lt;/script&gt;") == 6
    assert "<title>fjmj leaderboard &amp; friends</title>" in text
    assert ('<p>Made by <code>make leaderboard &lt;x&gt;</code> on <strong>4.2.0</strong>; see '
            '<a href="docs/a.md?x=1&amp;y=2">the docs</a> and bad.</p>') in text
    assert "javascript:" not in text
    assert ("<p><strong>Ranking rule:</strong> status first, then RMS |z1| (a missing value "
            "ranks last).</p>") in text
    assert ("<p>Notes:</p>\n<ul><li>first <code>a &lt; b</code></li><li>second\ncontinued"
            "</li></ul>") in text
    assert "<p>Three links track a <code>sin</code> reference.</p>" in text
    assert "<p>Episodes vary: <code>run.seed; reference.phase ~ uniform(0, 6.283)</code></p>" \
        in text


def test_cells_show_the_board(site):
    page = _Page((site / "leaderboard.html").read_text(encoding="utf-8"))
    overall, arm3, push = page.tables
    assert [c for c, _ in overall[0]] == [
        "entry", "group", "mean rank", "best alone / tied", "completion", "what it is"]
    assert [[c for c, _ in row] for row in overall[1:]] == [
        ["dsc_model", "as published", "1.5 [1, 2]", "1 / 0", "20/20, 100% [83%, 100%]",
         "the paper's SDF with model cancellation"],
        ["pd & gravity", "tuned, budget 50", "1.5 [1, 2]", "1 / 1", "20/20, 100% [83%, 100%]",
         f"motor-side PD {SCRIPT_TEXT}"],
        ["paper", "as published", "2.5", "0 / 1", "14/20, 70% [48%, 85%]",
         "the law as printed"]]
    assert [s for _, s in overall[1]] == [None, None, "1.5", "1 0", "1.0 20", None]
    assert [c for c, _ in arm3[0]] == [
        "rank", "entry", "completion", "RMS |z1| [rad]", "max |z1| [rad]", "RMS tip [m]",
        "∫u² [N²m²s]", "first violations", "p vs next", "wall time", "run folder"]
    assert [[c for c, _ in row] for row in arm3[1:]] == ARM3_ROWS
    # The raw numbers the sorting reads; "" (a missing value) sorts last.
    assert [s for _, s in arm3[3]] == [
        "2", None, "0.7 7", "", "", "", "37000000.0", "3 0.291", "", "0.05", None]
    assert [s for _, s in arm3[2]][7:] == ["0", "0.41", "1.9", ""]
    assert [c for c, _ in push[3]][7] == "1 of 10, 1.5 s"


def test_figures_and_links_resolve(site):
    page = _Page((site / "leaderboard.html").read_text(encoding="utf-8"))
    assert page.images == ["board/profile.png", "board/heat%20map.png", "board/profile.png"]
    for src in page.images:
        assert (site / unquote(src)).is_file(), src
    runs = [href for href, cls in page.links if cls == "run"]
    assert runs == ["runs/arm3/dsc_model", "runs/arm3/paper",
                    "runs/tip%20push/pd%20%26%20gravity", "runs/tip%20push/dsc_model"]
    for href in runs:
        assert (site / unquote(href)).is_dir(), href
    anchors = [href[1:] for href, _ in page.links if href.startswith("#")]
    assert anchors == ["rule", "overall", "scenario-arm3",
                       "scenario-tip-push-script-alert-x-script-"]
    assert set(anchors) <= set(page.ids)
    assert len(page.ids) == len(set(page.ids))


def test_same_board_same_bytes(site, tmp_path):
    board = _board()
    assert render(board) == render(_board())
    path = write_html(board, tmp_path / "leaderboard.html")
    assert path == tmp_path / "leaderboard.html"
    first = path.read_bytes()
    assert first == render(board).encode("utf-8")
    write_html(board, path)
    assert path.read_bytes() == first == (site / "leaderboard.html").read_bytes()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["leaderboard.html"]  # no temp left


@pytest.fixture(scope="module")
def driver(tmp_path_factory):
    """Headless Chromium through the system chromedriver (no Selenium Manager, no network)."""
    profile = tmp_path_factory.mktemp("chromium-profile")
    options = webdriver.ChromeOptions()
    options.binary_location = str(CHROMIUM)
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                "--no-first-run", "--disable-background-networking",
                "--disable-component-update", "--disable-sync", "--disable-default-apps",
                f"--user-data-dir={profile}"):
        options.add_argument(arg)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    chrome = webdriver.Chrome(service=Service(executable_path=str(CHROMEDRIVER)),
                              options=options)
    try:
        yield chrome
    finally:
        chrome.quit()
        shutil.rmtree(profile, ignore_errors=True)


@pytest.fixture
def page(driver, site):
    """The driver with leaderboard.html freshly loaded and the console read up to before it."""
    driver.get_log("browser")
    driver.get((site / "leaderboard.html").as_uri())
    return driver


def _console(driver) -> list[dict]:
    return [e for e in driver.get_log("browser") if e["level"] in ("SEVERE", "WARNING")]


def _rows(driver, table, column: int, *, entry: int = 1) -> list[tuple[str, str | None, str]]:
    """(entry, data-sort, text) of `column` in each row of `table`, in the page's order."""
    return [tuple(r) for r in driver.execute_script(
        "const [table, column, entry] = arguments;"
        "return Array.from(table.tBodies[0].rows, r => [r.cells[entry].textContent,"
        " r.cells[column].dataset.sort ?? null, r.cells[column].textContent]);",
        table, column, entry)]


def _python_sort(rows, *, numeric: bool, descending: bool) -> list:
    """`rows` in the order the page should give: missing values last, ties kept in order."""
    def key(row):
        _, sort, text = row
        if sort == "" or (numeric and sort is None):
            return None
        return tuple(float(x) for x in sort.split()) if numeric else (sort or text.strip())
    present = [r for r in rows if key(r) is not None]
    return (sorted(present, key=key, reverse=descending)
            + [r for r in rows if key(r) is None])


def _aria(table) -> list[str | None]:
    return [th.get_attribute("aria-sort")
            for th in table.find_elements(By.CSS_SELECTOR, "thead th")]


@browser_test
def test_page_logs_nothing_and_shows_every_figure(page):
    assert _console(page) == []
    images = page.execute_script(
        "return Array.from(document.images, i => [i.getAttribute('src'), i.complete,"
        " i.naturalWidth]);")
    assert images == [["board/profile.png", True, 40], ["board/heat%20map.png", True, 40],
                      ["board/profile.png", True, 40]]
    page.execute_script("console.warn('probe')")  # the check above can see a warning
    assert [e["level"] for e in _console(page)] == ["WARNING"]


@browser_test
def test_numeric_column_sorts_on_click(page):
    table = page.find_element(By.CSS_SELECTOR, "#scenario-arm3 table")
    heading = table.find_elements(By.CSS_SELECTOR, "thead th")[3]  # RMS |z1|
    assert _aria(table) == ["ascending"] + [None] * 10
    before = _rows(page, table, 3)
    assert [r[0] for r in before] == ["dsc_model", "pd & gravity", "paper"]
    heading.click()
    ascending = _rows(page, table, 3)
    assert ascending == _python_sort(before, numeric=True, descending=False)
    assert [r[0] for r in ascending] == ["pd & gravity", "dsc_model", "paper"]  # n/a last
    assert _aria(table) == [None] * 3 + ["ascending"] + [None] * 7
    heading.click()
    descending = _rows(page, table, 3)
    assert descending == _python_sort(ascending, numeric=True, descending=True)
    assert [r[0] for r in descending] == ["dsc_model", "pd & gravity", "paper"]  # n/a last
    assert _aria(table) == [None] * 3 + ["descending"] + [None] * 7
    # Several numbers compare in turn: best alone, then best tied.
    overall = page.find_element(By.CSS_SELECTOR, "#overall table")
    overall.find_elements(By.CSS_SELECTOR, "thead th")[3].click()
    overall.find_elements(By.CSS_SELECTOR, "thead th")[3].click()
    assert [r[0] for r in _rows(page, overall, 3, entry=0)] == [
        "pd & gravity", "dsc_model", "paper"]
    assert _console(page) == []


@browser_test
def test_text_column_sorts_on_click(page):
    table = page.find_element(By.CSS_SELECTOR, "#scenario-arm3 table")
    heading = table.find_elements(By.CSS_SELECTOR, "thead th")[1]  # entry
    before = _rows(page, table, 1)
    heading.click()
    ascending = _rows(page, table, 1)
    assert ascending == _python_sort(before, numeric=False, descending=False)
    assert [r[0] for r in ascending] == ["dsc_model", "paper", "pd & gravity"]
    heading.click()
    assert [r[0] for r in _rows(page, table, 1)] == ["pd & gravity", "paper", "dsc_model"]
    # The folder column: a missing folder ("—") sorts last both ways.
    folders = table.find_elements(By.CSS_SELECTOR, "thead th")[10]
    folders.click()
    assert [r[2] for r in _rows(page, table, 10)] == [
        "runs/arm3/dsc_model", "runs/arm3/paper", "—"]
    folders.click()
    assert [r[2] for r in _rows(page, table, 10)] == [
        "runs/arm3/paper", "runs/arm3/dsc_model", "—"]
    assert _console(page) == []


@browser_test
def test_the_committed_leaderboard_loads_clean_with_every_figure(driver):
    """docs/leaderboard.html, as `make leaderboard` wrote it: no console message, every figure
    loads (its run links point where that target leaves the runs, which are not committed)."""
    committed = Path(__file__).resolve().parent.parent / "docs" / "leaderboard.html"
    driver.get_log("browser")
    driver.get(committed.as_uri())
    assert _console(driver) == []
    images = driver.execute_script(
        "return Array.from(document.images, i => [i.getAttribute('src'), i.complete,"
        " i.naturalWidth]);")
    assert len(images) == 2 + 20  # the profile, the heat map, one figure per scenario
    assert all(done and width > 100 for _, done, width in images), images
    tables = driver.find_elements(By.CSS_SELECTOR, "table")
    assert len(tables) == 1 + 20
    rows = tables[1].find_elements(By.CSS_SELECTOR, "tbody tr")
    assert len(rows) == 14  # every entry in every scenario's table
