"""Hypothesis fuzz of the scenario loader: mutated valid files raise only `ScenarioError`."""

import copy
import math
import tomllib
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fjmj.scenario import ScenarioError, load_scenario, parse_scenario

ROOT = Path(__file__).resolve().parent.parent
FILES = sorted((ROOT / "scenarios").glob("*.toml"))
DOCS = [(p, tomllib.loads(p.read_text())) for p in FILES]

scalars = st.one_of(
    st.integers(-10**6, 10**6), st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0, 1, -1, 0.0, 1e-9, 1e300, math.nan, math.inf, "", "paper", "x", True,
                     False, "sine", "constant", "tip_force", "noise"]),
    st.text(max_size=5),
)
values = st.recursive(scalars, lambda inner: st.one_of(
    st.lists(inner, max_size=5), st.dictionaries(st.text(max_size=4), inner, max_size=3)),
    max_leaves=12)


def _paths(node, prefix=()):
    """Every (path, container) in a parsed TOML document."""
    if isinstance(node, dict):
        for key, val in node.items():
            yield (*prefix, key)
            yield from _paths(val, (*prefix, key))
    elif isinstance(node, list):
        for i, val in enumerate(node):
            yield (*prefix, i)
            yield from _paths(val, (*prefix, i))


def _mutate(doc, path, op, value):
    parent = doc
    for key in path[:-1]:
        parent = parent[key]
    last = path[-1]
    if op == "delete":
        del parent[last]
    elif op == "replace":
        parent[last] = value
    elif op == "add" and isinstance(parent[last], dict):
        parent[last]["zz_unknown"] = value
    else:
        parent[last] = value


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_mutated_documents_raise_only_scenario_errors(data):
    path, doc = data.draw(st.sampled_from(DOCS))
    doc = copy.deepcopy(doc)
    for _ in range(data.draw(st.integers(1, 3))):
        keys = list(_paths(doc))
        if not keys:
            break
        target = data.draw(st.sampled_from(keys))
        _mutate(doc, target, data.draw(st.sampled_from(["delete", "replace", "add"])),
                data.draw(values))
    try:
        parse_scenario(doc, file=str(path))
    except ScenarioError as exc:
        text = str(exc)
        assert text.startswith(f"{path}: ") and "\n" not in text


@settings(max_examples=150, deadline=None)
@given(st.data())
def test_mutated_text_raises_only_scenario_errors(tmp_path_factory, data):
    path = data.draw(st.sampled_from(FILES))
    text = path.read_text()
    lines = text.splitlines()
    i = data.draw(st.integers(0, len(lines) - 1))
    choice = data.draw(st.sampled_from(["drop", "garble", "duplicate"]))
    if choice == "drop":
        del lines[i]
    elif choice == "garble":
        j = data.draw(st.integers(0, max(0, len(lines[i]))))
        lines[i] = lines[i][:j] + data.draw(st.text(max_size=4)) + lines[i][j:]
    else:
        lines.insert(i, lines[i])
    out = tmp_path_factory.mktemp("fuzz") / path.name
    out.write_text("\n".join(lines))
    try:
        load_scenario(out)
    except ScenarioError as exc:
        assert str(exc).startswith(f"{out}: ") and "\n" not in str(exc)


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.name)
def test_unmutated_documents_load(path):
    assert parse_scenario(tomllib.loads(path.read_text()), file=str(path)).run.duration > 0
