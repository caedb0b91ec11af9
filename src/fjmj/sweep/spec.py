"""What a sweep runs: grids and distributions over scenario keys, expanded into seeded runs.

Seeding follows `numpy.random.SeedSequence`
(https://numpy.org/doc/stable/reference/random/bit_generators/generated/numpy.random.SeedSequence.html):
``SeedSequence(entropy)`` mixes the entropy into a pool, and ``spawn(n)`` returns ``n`` children
whose ``spawn_key`` is ``(0,)``, ``(1,)``, …, so child *i* does not depend on how many others
were spawned and the children's streams are statistically independent ("Parallel random number
generation", https://numpy.org/doc/stable/reference/random/parallel.html).
``child.generate_state(1)`` gives a uint32 word of the child without changing it, and
``numpy.random.default_rng(child)`` a PCG64 generator seeded from it.

The rules of a sweep (``--seed S``, default 0):

- A *variant* is one point of the grid (the cartesian product of every ``--grid``, in the
  order given; one empty point without ``--grid``) times one of ``--runs R`` repeats (default
  1): variant ``v = g * R + r``. Variant *v* takes child *v* of
  ``SeedSequence(S).spawn(number of variants)``; its ``--sample`` values are drawn from
  ``default_rng(child)``, one ``--sample`` after the other in the order given, one number per
  element of the key's current value (a per-joint array gets a draw per joint).
- Unless a ``--grid``/``--sample`` or a ``--set`` names ``run.seed``, each variant's
  ``run.seed`` is ``int(child.generate_state(1)[0])``, so every repeat has its own noise.
- With ``--controllers a,b`` each variant runs once per controller, with the same values and
  the same ``run.seed`` (common random numbers): run ``i = v * C + c`` for C controllers.

The key's *current value* (the shape of a draw, and what ``scale`` multiplies) is read from
the scenario document after the ``--set`` overrides; a key that is absent is a scalar (and
cannot be scaled). Values reach the scenario as ``--set KEY=VALUE`` text, applied after the
user's ``--set``s by `fjmj.scenario.apply_override`: floats are written with ``repr``, which
TOML reads back to the same double.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import re
import tomllib
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fjmj.distributions import Distribution, parse_distribution
from fjmj.errors import UserError

#: Bumped when the meaning of a fingerprinted argument changes.
FORMAT = 1
#: Most runs one sweep (or bench) plans: each is a few hundred bytes of plan before it runs, and
#: at a few runs a second on 2 cores a million is days of work.
MAX_RUNS = 1_000_000
_KEY = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z0-9_]+)*$")


class SweepError(UserError, ValueError):
    """A bad sweep argument: one line."""


@dataclass(frozen=True)
class Sample:
    """``--sample KEY=DIST``."""

    key: str
    dist: Distribution
    text: str  # as given


@dataclass(frozen=True)
class Grid:
    """``--grid KEY=v1,v2,...``: each value as TOML text and as parsed."""

    key: str
    texts: tuple[str, ...]
    values: tuple[Any, ...]
    text: str  # as given


@dataclass(frozen=True)
class SweepSpec:
    """Everything that decides a sweep's rows (what the fingerprint covers).

    Attributes:
        scenario: path of the scenario file.
        grids, samples: the parsed ``--grid`` and ``--sample`` arguments, in order.
        runs: repeats of each grid point (variants, without a grid).
        seed: the root entropy of the `SeedSequence`.
        sets: the user's ``--set`` assignments, applied before the swept values.
        controllers: entry names for `fjmj.bench.entries`, or None for the scenario's own.
    """

    scenario: str
    grids: tuple[Grid, ...] = ()
    samples: tuple[Sample, ...] = ()
    runs: int = 1
    seed: int = 0
    sets: tuple[str, ...] = ()
    controllers: tuple[str, ...] | None = None

    @property
    def keys(self) -> list[str]:
        """Every swept key: grids first, then samples."""
        return [g.key for g in self.grids] + [s.key for s in self.samples]

    @property
    def seeds_run(self) -> bool:
        """True when the sweep sets each run's ``run.seed`` from its child (see the module)."""
        set_keys = {a.partition("=")[0].strip() for a in self.sets}
        return "run.seed" not in self.keys and "run.seed" not in set_keys

    @property
    def n_variants(self) -> int:
        """Grid points × runs."""
        return math.prod(len(g.values) for g in self.grids) * self.runs


@dataclass(frozen=True)
class RunJob:
    """One run of a sweep, everything a worker needs (picklable; no file access needed).

    Attributes:
        index: run index (rows are sorted by it).
        variant: the variant it belongs to.
        controller: the entry's name, or the scenario's controller.kind (the worker puts the
            loaded kind in the row; "" until then when the file leaves it to the default).
        table: the entry's ``[controller]`` table, or None.
        plugin: a plug-in path, or None.
        file: the scenario's path (its name labels errors and the scenario).
        text: the scenario's TOML text, as read once by the main process.
        overrides: ``--set`` assignments: the user's, then the swept values, then run.seed.
        values: the swept values by key (for the row's columns).
        run_seed: the run.seed the sweep set, or None when the user chose it.
        kill_marker: test hook: a worker that finds no file here creates it and kills itself
            (SIGKILL); "" kills it on every attempt; None (always, outside tests) does nothing.
        scenario: the suite scenario's name when `fjmj bench` runs it (the row then has
            ``scenario`` and ``episode`` columns, the episode being the variant), else None.
        out: the run's folder, where the worker writes summary.json (and, with `record`,
            run.mcap and run.rrd, and with `trace`, trace.npz), or None.
        record: write the recording too.
        trace: write trace.npz (t and ‖z1‖ every `fjmj.pipeline.TRACE_STRIDE` steps).
    """

    index: int
    variant: int
    controller: str
    table: dict | None
    plugin: str | None
    file: str
    text: str
    overrides: tuple[str, ...]
    values: dict = field(default_factory=dict)
    run_seed: int | None = None
    kill_marker: str | None = None
    scenario: str | None = None
    out: str | None = None
    record: bool = False
    trace: bool = False


# --- parsing ---------------------------------------------------------------------------------

def _split_assignment(text: str, flag: str) -> tuple[str, str]:
    key, sep, rhs = text.partition("=")
    key = key.strip()
    if not sep or not rhs.strip():
        raise SweepError(f"{flag} {text!r}: expected KEY=VALUE")
    if not _KEY.match(key):
        raise SweepError(f"{flag} {text!r}: {key!r} is not a key path like reference.amplitude")
    return key, rhs.strip()


def parse_toml_value(text: str) -> Any:
    """A value as `fjmj.scenario.apply_override` reads it: TOML, else the bare string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def _split_top(text: str) -> list[str]:
    """Split at commas outside brackets, braces and quotes."""
    parts, depth, quote, cur = [], 0, None, []
    for ch in text:
        if quote:
            quote = None if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            parts.append("".join(cur).strip())
            cur = []
            continue
        cur.append(ch)
    parts.append("".join(cur).strip())
    return parts


def parse_grid(text: str) -> Grid:
    """``KEY=v1,v2,...`` (each value TOML, e.g. ``robot.stiffness=[100,100],[200,200]``)."""
    key, rhs = _split_assignment(text, "--grid")
    texts = _split_top(rhs)
    if any(not t for t in texts):
        raise SweepError(f"--grid {text!r}: expected KEY=v1,v2,... with no empty value")
    return Grid(key=key, texts=tuple(texts), values=tuple(parse_toml_value(t) for t in texts),
                text=text)


def parse_sample(text: str) -> Sample:
    """``KEY=DIST``."""
    key, rhs = _split_assignment(text, "--sample")
    return Sample(key=key, dist=parse_distribution(rhs, f"--sample {text!r}", error=SweepError),
                  text=text)


def make_spec(scenario: str, *, grid: list[str] = (), sample: list[str] = (),
              runs: int | None = None, seed: int = 0, sets: list[str] = (),
              controllers: str | list[str] | None = None) -> SweepSpec:
    """A `SweepSpec` from command-line strings; raises `SweepError` (one line).

    Args:
        scenario: the scenario file.
        grid: ``KEY=v1,v2,...`` strings.
        sample: ``KEY=DIST`` strings.
        runs: repeats per grid point, or variants without a grid (default 1).
        seed: root seed, >= 0.
        sets: ``KEY=VALUE`` overrides.
        controllers: ``"a,b"`` or a list of entry names, or None.
    """
    if not grid and not sample:
        raise SweepError("nothing to sweep: give --grid KEY=v1,v2,... or --sample KEY=DIST")
    runs = 1 if runs is None else runs
    if isinstance(runs, bool) or not isinstance(runs, int) or runs < 1:
        raise SweepError(f"--runs: expected a whole number >= 1, got {runs}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise SweepError(f"--seed: expected a whole number >= 0, got {seed}")
    grids = tuple(parse_grid(g) for g in grid)
    samples = tuple(parse_sample(s) for s in sample)
    keys = [g.key for g in grids] + [s.key for s in samples]
    for i, key in enumerate(keys):
        for other in keys[i + 1:]:
            if other == key:
                raise SweepError(f"{key}: swept twice (one --grid or --sample per key)")
            if other.startswith(key + ".") or key.startswith(other + "."):
                inner, outer = (other, key) if other.startswith(key + ".") else (key, other)
                raise SweepError(f"{inner}: swept inside {outer}, which is swept too (the "
                                 "one set last would hide the other); sweep one of them")
    names = None
    if controllers is not None:
        items = controllers.split(",") if isinstance(controllers, str) else controllers
        names = tuple(c.strip() for c in items if c.strip())
        if not names:
            raise SweepError("--controllers: expected a,b,... (controller names)")
    total = math.prod(len(g.values) for g in grids) * runs * len(names or (None,))
    if total > MAX_RUNS:
        raise SweepError(f"--runs: a sweep runs at most {MAX_RUNS} runs; this one would run "
                         f"{total} (grid points × runs × controllers)")
    return SweepSpec(scenario=str(scenario), grids=grids, samples=samples, runs=runs,
                     seed=seed, sets=tuple(sets), controllers=names)


# --- expansion -------------------------------------------------------------------------------

def toml_text(value: Any) -> str:
    """`value` as TOML text that `parse_toml_value` reads back exactly."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ("nan" if value != value else
                                                         ("inf" if value > 0 else "-inf"))
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(toml_text(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{json.dumps(k)} = {toml_text(v)}" for k, v in value.items()) + "}"
    raise TypeError(f"no TOML form for {type(value).__name__}")


_MISSING = object()


def current_value(data: dict, key: str) -> Any:
    """The value at `key` in a parsed document (walking lists by index, like --set), or
    a sentinel when it is absent."""
    node: Any = data
    for part in key.split("."):
        if isinstance(node, list) and part.isdigit() and int(part) < len(node):
            node = node[int(part)]
        elif isinstance(node, dict) and part in node:
            node = node[part]
        else:
            return _MISSING
    return node


def draw_document(spec: SweepSpec, text: str) -> dict:
    """The scenario document the draws read current values from (the file, then --set)."""
    from fjmj.scenario import apply_override

    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SweepError(f"{spec.scenario}: not valid TOML: {exc}") from None
    for assignment in spec.sets:
        apply_override(data, assignment, file=spec.scenario)
    return data


def variant_values(spec: SweepSpec, data: dict) -> list[tuple[dict, dict, int | None]]:
    """For each variant: (the TOML text of each swept key, its value, the run.seed or None)."""
    current = {}
    for s in spec.samples:
        value = base_value(spec, data, s.key)
        if value is _MISSING:
            if s.dist.kind == "scale":
                raise SweepError(f"--sample {s.text!r}: {s.key} has no value in "
                                 f"{spec.scenario} to scale (set it there or with --set)")
            value = 0.0
        if s.dist.kind == "scale" and _numeric_array(value) is None:
            raise SweepError(f"--sample {s.text!r}: {s.key} is {value!r}, not a number or a "
                             "list of numbers to scale")
        current[s.key] = value
    children = np.random.SeedSequence(spec.seed).spawn(spec.n_variants)
    points = list(itertools.product(*(range(len(g.values)) for g in spec.grids)))
    out = []
    for v, child in enumerate(children):
        point = points[v // spec.runs]
        texts, values = {}, {}
        for g, j in zip(spec.grids, point, strict=True):
            texts[g.key], values[g.key] = g.texts[j], g.values[j]
        rng = np.random.default_rng(child)
        for s in spec.samples:
            value = s.dist.draw(rng, current[s.key])
            texts[s.key], values[s.key] = toml_text(value), value
        seed = int(child.generate_state(1)[0]) if spec.seeds_run else None
        out.append((texts, values, seed))
    return out


def base_value(spec: SweepSpec, data: dict, key: str) -> Any:
    """The value a draw starts from: the document's, or for a robot parameter the document
    leaves to its preset (e.g. robot.stiffness of the paper arm) the loaded scenario's; the
    sentinel for any other missing key."""
    from fjmj.scenario import PRESET_OVERRIDES, parse_scenario

    value = current_value(data, key)
    section, _, name = key.partition(".")
    if value is not _MISSING or section != "robot" or name not in (*PRESET_OVERRIDES,
                                                                     "gravity"):
        return value
    value = getattr(parse_scenario(data, file=spec.scenario).params, name)
    return value.tolist() if isinstance(value, np.ndarray) else value


def _numeric_array(value: Any) -> np.ndarray | None:
    if isinstance(value, bool):
        return None
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        return None
    return arr


def plan(spec: SweepSpec, text: str, entries: list | None, *,
         kill: dict[int, str] | None = None) -> list[RunJob]:
    """Every run of the sweep, in run-index order.

    Args:
        spec: the sweep.
        text: the scenario file's text.
        entries: `fjmj.bench.Entry` list for ``--controllers``, or None (the file's own).
        kill: test hook {run index: marker path}, see `RunJob.kill_marker`.
    """
    data = draw_document(spec, text)
    chosen = entries if entries is not None else [None]
    jobs = []
    file_kind = current_value(data, "controller.kind")
    for v, (texts, values, seed) in enumerate(variant_values(spec, data)):
        overrides = list(spec.sets) + [f"{k}={t}" for k, t in texts.items()]
        if seed is not None:
            overrides.append(f"run.seed={seed}")
        kind = values.get("controller.kind", file_kind)
        kind = kind if isinstance(kind, str) else ""  # the worker fills in the loader's default
        for entry in chosen:
            i = len(jobs)
            jobs.append(RunJob(
                index=i, variant=v, controller=entry.name if entry else kind,
                table=entry.table if entry else None, plugin=entry.plugin if entry else None,
                file=spec.scenario, text=text, overrides=tuple(overrides), values=values,
                run_seed=seed, kill_marker=(kill or {}).get(i)))
    return jobs


def fingerprint(spec: SweepSpec, text: str) -> str:
    """sha256 (first 16 hex digits) of the scenario text and every argument that decides rows."""
    data = {"format": FORMAT, "scenario": text, "grid": [g.text for g in spec.grids],
            "sample": [s.text for s in spec.samples], "runs": spec.runs, "seed": spec.seed,
            "set": list(spec.sets),
            "controllers": None if spec.controllers is None else list(spec.controllers)}
    blob = json.dumps(data, sort_keys=True, ensure_ascii=True).encode()
    return hashlib.sha256(blob).hexdigest()[:16]


def value_columns(key: str, value: Any) -> dict[str, Any]:
    """A swept value as row columns: ``key`` for a scalar, ``key[i]`` (``key[i][j]``) per
    element of a (nested) list."""
    if isinstance(value, list):
        out: dict[str, Any] = {}
        for i, v in enumerate(value):
            out.update(value_columns(f"{key}[{i}]", v))
        return out
    if isinstance(value, dict):
        return {key: json.dumps(value, sort_keys=True)}
    return {key: value}
