"""Hypothesis fuzz of the scenario loader: mutated valid files raise only `ScenarioError`;
random bytes, `--set` values and output paths give `fjmj` exit 0 or 2, never 1, and every error
is one line of at most 300 characters. Every test is derandomized (the same examples in CI)."""

import copy
import io
import logging
import math
import tomllib
import warnings
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fjmj import cli
from fjmj.errors import MAX_MESSAGE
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


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow],
          derandomize=True)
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


@settings(max_examples=150, deadline=None, derandomize=True)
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


# --- the command line: exit 0 or 2, one short line ---------------------------------------------


def _cli(argv: list[str]) -> tuple[int, str]:
    """(exit code, stderr) of `fjmj ARGV` run in process. A RuntimeWarning (numpy's) is an
    error here, so it shows up as exit 1; a MuJoCo warning (logged through absl by dm_control,
    to the stderr of the process, not to sys.stderr) is added to the stderr returned."""
    err, logged = io.StringIO(), []

    class Collect(logging.Handler):  # a handler sees what fjmj's own filters let through
        def emit(self, record: logging.LogRecord) -> None:
            logged.append(f"{record.levelname}:{record.name}:{record.getMessage()}\n")

    absl, handler = logging.getLogger("absl"), Collect()
    absl.addHandler(handler)
    try:
        with warnings.catch_warnings(), redirect_stderr(err), redirect_stdout(io.StringIO()):
            warnings.simplefilter("error", RuntimeWarning)
            code = cli.main(argv)
    finally:
        absl.removeHandler(handler)
    return code, err.getvalue() + "".join(logged)


def _assert_clean(argv: list[str]) -> int:
    """`fjmj ARGV` exits 0, or 2 with exactly one line `fjmj VERB: error: MSG`, len(MSG) <= 300;
    returns the exit code."""
    code, err = _cli(argv)
    assert code in (0, 2), err
    if code == 0:  # nothing on stderr but export-model's "wrote FILE": no warning
        assert err in ("", f"wrote {argv[-1]}\n"), err
    else:
        lines = err.splitlines()
        prefix = f"fjmj {argv[0]}: error: "
        assert len(lines) == 1 and lines[0].startswith(prefix), err
        assert len(lines[0]) - len(prefix) <= MAX_MESSAGE, err
    return code


RAW = [p.read_bytes() for p in FILES]


@st.composite
def scenario_bytes(draw):
    """Random bytes, or a shipped scenario with bytes inserted, overwritten, cut or dropped."""
    if draw(st.booleans()):
        return draw(st.binary(max_size=300))
    data = bytearray(draw(st.sampled_from(RAW)))
    for _ in range(draw(st.integers(1, 4))):
        i = draw(st.integers(0, len(data)))
        op = draw(st.sampled_from(["insert", "overwrite", "delete", "truncate"]))
        chunk = draw(st.binary(min_size=1, max_size=8))
        if op == "insert":
            data[i:i] = chunk
        elif op == "overwrite":
            data[i:i + len(chunk)] = chunk
        elif op == "delete":
            del data[i:i + draw(st.integers(1, 40))]
        else:
            del data[i:]
    return bytes(data)


@settings(max_examples=150, deadline=None, derandomize=True)
@given(data=scenario_bytes())
def test_any_bytes_as_the_scenario_file_exit_0_or_2(tmp_path_factory, data):
    path = tmp_path_factory.mktemp("bytes") / "s.toml"
    path.write_bytes(data)
    _assert_clean(["validate", str(path)])


def _keys(node, prefix=""):
    """Every dotted path of a value (not a table) in a parsed document (list items by index)."""
    if isinstance(node, dict):
        for key, val in node.items():
            if not (isinstance(val, dict) or (isinstance(val, list) and val
                                              and isinstance(val[0], dict))):
                yield f"{prefix}{key}"
            yield from _keys(val, f"{prefix}{key}.")
    elif isinstance(node, list):
        for i, val in enumerate(node):
            if isinstance(val, dict):
                yield from _keys(val, f"{prefix}{i}.")


#: Keys the shipped files use, and the keys of the schema they leave out.
KNOWN_KEYS = sorted({*(k for _, doc in DOCS for k in _keys(doc)), *"""
    robot.preset robot.mass robot.length robot.com robot.inertia robot.stiffness
    robot.rotor_inertia robot.rotor_damping robot.link_damping robot.rotor_mass robot.gravity
    robot.mass_distribution robot.zero_angle robot.rotor_placement robot.rotor_frictionloss
    robot.stiffness_cubic plant.kind plant.integrator plant.timestep plant.ctrl_limit
    reference.kind reference.amplitudes reference.frequencies reference.t0 reference.duration
    disturbance.0.kind disturbance.0.components disturbance.0.cutoff disturbance.0.std
    disturbance.0.force disturbance.0.link disturbance.0.start disturbance.0.stop
    disturbance.0.seed constraints.kind constraints.initial constraints.final constraints.rate
    controller.kind controller.observer.kind controller.observer.gain model_error.mass
    model_error.stiffness run.duration run.control_period run.seed run.x0
    run.measurement_delay sensors.q_noise sensors.dtheta_resolution record.outputs
    record.display_rate record.view_rate metrics.settle""".split()})

NUMBERS = st.one_of(
    st.integers(-2**63, 2**63 - 1),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0, 1, -1, 2, 3, 10, 11, 1024, 1025, 2**31, 10**9, 0.0001, 0.001, 0.003,
                     1e-300, 1e-320, 1e300, 5.0, 4.99]),
)


def _toml_number(x) -> str:
    if isinstance(x, float) and not math.isfinite(x):
        return "nan" if math.isnan(x) else ("inf" if x > 0 else "-inf")
    return repr(x)


NUMBER_TEXT = NUMBERS.map(_toml_number)
LIST_TEXT = st.recursive(
    NUMBER_TEXT, lambda inner: st.lists(inner, max_size=10).map(lambda xs: f"[{', '.join(xs)}]"),
    max_leaves=24)
LONG_TEXT = st.one_of(  # a value whose repr would be kilobytes long
    st.builds(lambda x, k: f"[{', '.join([x] * k)}]", NUMBER_TEXT, st.integers(11, 3000)),
    st.integers(100, 3000).map(lambda k: f'"{"a" * k}"'),
)
PER_JOINT_TEXT = st.lists(NUMBER_TEXT, min_size=1, max_size=8).map(lambda xs: f"[{', '.join(xs)}]")
VALUE_TEXT = st.one_of(
    NUMBER_TEXT, NUMBER_TEXT, NUMBER_TEXT, PER_JOINT_TEXT, PER_JOINT_TEXT, LIST_TEXT, LONG_TEXT,
    st.sampled_from(['"sine"', '"multisine"', '"quintic_step"', '"noise"', '"tip_force"',
                     '"step"', '"funnel"', '"analytic"', '"mujoco"', '"Euler"', '"implicit"',
                     '"mounted"', '"rod"', '"general"', '"horizontal"', '"custom"',
                     '"quanser_rotflex"', '"pd_gravity"', '"dsc_model"', '["mcap"]', "[]", "{}",
                     "true", "{kind = 'paper'}", "[[1, 2], [3]]", '"', "[", "1979-05-27",
                     "'a\nb'", "[{a = 1}]"]),
    st.text(max_size=12),
)


#: Overrides that replace a section by another variant (an inline table), with the keys of
#: that variant: the random values then reach its fields (a noise's components, a funnel's rate).
D = "disturbance.0."
CUSTOM = ('robot={preset="custom", mass_distribution="general", mass=[1, 1], length=[1, 1], '
          "com=[0.5, 0.5], inertia=[0.1, 0.1], stiffness=[100, 100], rotor_inertia=[1, 1], "
          "rotor_damping=[0.1, 0.1]}")
VARIANTS = [
    ([], []),
    (['disturbance=[{kind="noise"}]'], [D + k for k in ("std", "cutoff", "components", "seed")]),
    (['disturbance=[{kind="tip_force"}]'], [D + k for k in ("force", "link", "start", "stop")]),
    (['disturbance=[{kind="step"}]'], [D + k for k in ("time", "before", "after")]),
    (['disturbance=[{kind="sinusoid"}]'], [D + k for k in ("amplitude", "frequency", "phase")]),
    (['reference={kind="multisine", amplitudes=[[0.1, 0.1]], frequencies=[[1, 2]]}'],
     ["reference.amplitudes", "reference.frequencies", "reference.phases", "reference.offset"]),
    (['reference={kind="quintic_step"}'],
     ["reference.start", "reference.end", "reference.t0", "reference.duration"]),
    (['constraints={kind="funnel"}'],
     ["constraints.initial", "constraints.final", "constraints.rate"]),
    (['plant.kind="analytic"'], ["plant.integrator", "plant.timestep", "robot.rotor_frictionloss"]),
    ([CUSTOM], ["robot.com", "robot.inertia", "robot.mass", "robot.length", "robot.stiffness"]),
    (['robot.rotor_placement="mounted"'], ["robot.rotor_mass", "robot.rotor_inertia"]),
    (['controller={kind="pd_gravity"}'], ["controller.kp_ratio", "controller.zeta"]),
]
FILE_KEYS = {p: sorted(set(_keys(doc))) for p, doc in DOCS}


@settings(max_examples=200, deadline=None, derandomize=True)
@given(st.data())
def test_any_set_values_exit_0_or_2(data):
    path = data.draw(st.sampled_from(FILES))
    variant, keys = data.draw(st.sampled_from(VARIANTS))
    argv = ["validate", str(path), *(f"--set={o}" for o in variant)]
    own = st.sampled_from(keys or FILE_KEYS[path])
    for _ in range(data.draw(st.integers(1, 2))):
        key = data.draw(st.one_of(own, own, own, own, own, st.sampled_from(KNOWN_KEYS),
                                  st.text(max_size=12)))
        argv.append(f"--set={key}={data.draw(VALUE_TEXT)}")
    _assert_clean(argv)


@settings(max_examples=40, deadline=None, derandomize=True)
@given(st.data())
def test_any_export_model_output_path_exits_0_or_2(tmp_path_factory, data):
    base = tmp_path_factory.mktemp("out")
    (base / "a_file").write_text("x")
    (base / "a_folder").mkdir()
    parts = data.draw(st.lists(st.one_of(
        st.sampled_from(["a_file", "a_folder", "missing", "m.xml", ".", "..", ""]),
        st.text(st.characters(blacklist_characters="/\0"), min_size=1, max_size=8)),
        min_size=1, max_size=3))
    target = str(base.joinpath(*parts))
    if _assert_clean(["export-model", "-o", target]) == 0:  # in place, no temporary file left
        assert Path(target).read_text().startswith("<mujoco")
        assert not [p for p in Path(target).parent.iterdir() if p.name.endswith(".tmp")]


@pytest.mark.parametrize("depth", [2, 10, 29, 30])
def test_values_nested_up_to_the_limit_give_one_short_line_at_once(tmp_path, depth, capsys):
    """A list nested `depth` deep at robot.mass (2 levels below the root, so 31 and 32 at the
    deepest, the limit), in a file, through --set and through a sweep's --grid: one line of at
    most 300 characters, in well under a second (formatting it was 2^depth before)."""
    import time

    from fjmj.scenario import MAX_DEPTH

    value = "1.0"
    for _ in range(depth):
        value = f"[{value}, 2.0]"
    assert depth + 2 <= MAX_DEPTH
    scenario = tmp_path / "deep.toml"
    paper = ROOT / "scenarios" / "paper_2link.toml"
    scenario.write_text(paper.read_text().replace('preset = "paper_2link"',
                                                   f'preset = "paper_2link"\nmass = {value}', 1))
    for args in (["validate", str(scenario)],
                 ["validate", str(paper), "--set", f"robot.mass={value}"],
                 ["sweep", str(paper), "--grid", f"robot.mass={value}", "--quiet",
                  "--out", str(tmp_path / "sweep")]):
        start = time.perf_counter()
        assert cli.main(args) == 2
        assert time.perf_counter() - start < 2.0
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and len(err) <= MAX_MESSAGE + 40, err
