"""Property: every mutant of a valid experiment or profile file either loads, or fails with the project's typed
error (``PedibenchError``) and, from the CLI, a one-line error with exit code 2; never another exception.

Mutations: a field deleted, a value replaced by one of another type or range (NaN, inf, huge and negative
numbers, unicode strings, empty and nested lists, tables), an extra field (unicode names included), applied
one to three times anywhere in the file. Bounded and deterministic (``derandomize``) for CI.
"""

import json
import math
import tomllib

import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from pedibench.cli import main  # noqa: E402
from pedibench.core.errors import PedibenchError  # noqa: E402
from pedibench.fidelity.profile import PROFILES_DIR, parse_profile  # noqa: E402
from pedibench.harness.experiment import (  # noqa: E402
    EXPERIMENTS_DIR,
    MAX_EPISODES_PER_RUN,
    episodes_per_seed,
    parse_experiment,
)
from pedibench.robots.model import load_robot  # noqa: E402

FUZZ = settings(
    max_examples=60,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
# One of each shape the schema has: box targets and terrains, a force sweep, listed targets with a step,
# a friction sweep, a payload sweep, a grid, a task scene, a moving target.
EXPERIMENTS = (
    "close_range_tracking",
    "base_disturbance",
    "step_response",
    "slippery",
    "payload",
    "close_range_workspace",
    "button_press",
    "teleop_tracking",
)
BASES = {
    n: tomllib.loads((EXPERIMENTS_DIR / f"{n}.toml").read_text())
    for n in EXPERIMENTS
    if (EXPERIMENTS_DIR / f"{n}.toml").exists()
}
PROFILE = tomllib.loads((PROFILES_DIR / "realistic.toml").read_text())

NAMES = st.sampled_from(["n", "name", "duration_s", "low", "x", "ümlaut", "名前", "a b", "", "spacing_m", "quick"])
SCALARS = st.one_of(
    st.integers(min_value=-(2**63), max_value=2**63 - 1),
    st.sampled_from([0, -1, 1, 10**12, 2**63 - 1]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([math.nan, math.inf, -math.inf, 1e300, -1e300, 0.0, -0.0, 5e-324]),
    st.booleans(),
    st.text(max_size=12),
    st.sampled_from(["", "é", "🦿", "flat", "rough", "box", "grid", "+x", "kinematic_kf", "../x", "a/b"]),
)
VALUES = st.recursive(
    SCALARS,
    lambda inner: st.one_of(st.lists(inner, max_size=4), st.dictionaries(NAMES, inner, max_size=3)),
    max_leaves=6,
)


def _paths(node, prefix=()):
    """Every (path, value) in a TOML document: keys of tables, indices of arrays."""
    yield prefix, node
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _paths(v, (*prefix, i))


def _copy(node):
    return json.loads(json.dumps(node, allow_nan=True))


@st.composite
def mutants(draw, base: dict):
    doc = _copy(base)
    for _ in range(draw(st.integers(1, 3))):
        paths = [p for p, _ in _paths(doc) if p]
        if not paths:
            break
        path = draw(st.sampled_from(paths))
        parent = doc
        for k in path[:-1]:
            parent = parent[k]
        key = path[-1]
        op = draw(st.sampled_from(["delete", "replace", "replace", "extra", "scale"]))
        if op == "delete":
            del parent[key]
        elif op == "replace":
            parent[key] = draw(VALUES)
        elif op == "extra" and isinstance(parent, dict):
            parent[draw(NAMES)] = draw(VALUES)
        elif op == "scale" and isinstance(parent[key], int | float) and not isinstance(parent[key], bool):
            parent[key] = parent[key] * draw(st.sampled_from([-1, 0, 1e6, 1e12, 1e300, math.inf, math.nan]))
    return doc


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return "{" + ", ".join(f"{json.dumps(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"


def to_toml(doc: dict) -> str:
    """A TOML document of ``doc`` (every table inline: one line per top-level key)."""
    return "".join(f"{json.dumps(k)} = {_toml_value(v)}\n" for k, v in doc.items())


def test_the_writer_round_trips_every_base():
    for doc in (*BASES.values(), PROFILE):
        assert _copy(tomllib.loads(to_toml(doc))) == _copy(doc)


@pytest.fixture(scope="module")
def robot():
    return load_robot("anymal_c")


def _check_loaded(exp, robot) -> None:
    """A loaded mutant must expand as well: counted, and (when small) built, without an untyped error."""
    n, _ = episodes_per_seed(exp)
    if n <= 2000:
        assert len(exp.episodes(robot, 0)) == n


@FUZZ
@given(data=st.data())
def test_mutated_experiments_load_or_fail_typed(data, robot, tmp_path, capsys):
    name = data.draw(st.sampled_from(sorted(BASES)))
    doc = data.draw(mutants(BASES[name]))
    try:
        exp = parse_experiment(doc, f"{name}.toml", quick=data.draw(st.booleans()))
    except PedibenchError:
        loaded = False
    else:
        loaded = True
        _check_loaded(exp, robot)
    # the same file through the CLI: `run` loads it first; an unknown controller then stops a valid one
    path = tmp_path / "mutant.toml"
    path.write_text(to_toml(doc), encoding="utf-8")
    code = main(["run", str(path), "-c", "no_such_controller", "--out", str(tmp_path / "out"), "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("pedibench: error: ") and err.count("\n") == 1, err
    if loaded and episodes_per_seed(exp)[0] <= MAX_EPISODES_PER_RUN:
        assert "unknown controller 'no_such_controller'" in err, err
    assert not (tmp_path / "out").exists()  # nothing written either way


@FUZZ
@given(data=st.data())
def test_mutated_profiles_load_or_fail_typed(data, tmp_path, capsys):
    doc = data.draw(mutants(PROFILE))
    try:
        parse_profile(doc, "mutant.toml")
    except PedibenchError:
        pass
    path = tmp_path / "mutant.toml"
    path.write_text(to_toml(doc), encoding="utf-8")
    code = main(
        [
            "run",
            "stand_still",
            "--quick",
            "--profile",
            str(path),
            "-c",
            "no_such_controller",
            "--out",
            str(tmp_path / "out"),
            "--no-progress",
        ]
    )
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("pedibench: error: ") and err.count("\n") == 1, err
    assert not (tmp_path / "out").exists()
