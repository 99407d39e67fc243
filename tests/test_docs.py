"""The user docs (docs/*.md) keep up with the code: links resolve, and every experiment, kind, controller
and module the code has is documented where the docs promise a complete list."""

import re
import tomllib
from pathlib import Path

import pytest

from pedibench.harness import experiment
from pedibench.harness.experiment import KINDS, SAMPLERS

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
PAGES = sorted(DOCS.glob("*.md"))
LINK = re.compile(r"\]\(([^)#\s]+)(#[^)\s]*)?\)")


def _text(name: str) -> str:
    return (DOCS / name).read_text(encoding="utf-8")


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_relative_links_resolve(page):
    broken = []
    for target, _ in LINK.findall(page.read_text(encoding="utf-8")):
        if "://" in target or target.startswith("mailto:"):
            continue
        if not (page.parent / target).exists():
            broken.append(target)
    assert not broken, f"{page.name} links to missing files: {broken}"


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_no_issue_numbers(page):
    # user docs describe the product as it is; history belongs in CHANGELOG.md
    hits = re.findall(r"\bissues? \d+\b", page.read_text(encoding="utf-8"), flags=re.IGNORECASE)
    assert not hits, f"{page.name} mentions {hits}"


def test_index_links_every_page():
    linked = {t for t, _ in LINK.findall(_text("index.md"))}
    missing = [p.name for p in PAGES if p.name != "index.md" and p.name not in linked]
    assert not missing, f"docs/index.md does not link {missing}"


def test_every_shipped_experiment_and_kind_is_documented():
    text = _text("experiments.md")
    shipped = text[text.index("## The shipped experiments") : text.index("## Kinds")]
    table = set(re.findall(r"^\| `([a-z0-9_.-]+)` \|", shipped, flags=re.MULTILINE))
    names = {tomllib.loads(p.read_text(encoding="utf-8"))["name"] for p in (ROOT / "experiments").glob("*.toml")}
    assert names, "no experiment files found"
    assert names - table == set(), f"docs/experiments.md does not list {sorted(names - table)}"
    unknown = table - names
    assert not unknown, f"docs/experiments.md lists experiments that do not exist: {sorted(unknown)}"
    for kind in KINDS:
        assert f"| `{kind}` |" in text, f"kind {kind!r} has no row in docs/experiments.md"
    for sampler in SAMPLERS:
        assert f"{sampler}" in text, f"sampler {sampler!r} is not documented"


def test_every_registered_builtin_controller_is_documented():
    groups = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]["entry-points"]
    text = _text("controllers.md")
    missing = [n for n in groups["pedibench.controllers"] if f"`{n}" not in text]
    assert not missing, f"docs/controllers.md does not describe {missing}"


def test_every_module_is_in_the_architecture_page():
    text = _text("architecture.md")
    missing = []
    for pkg in ("pedibench", "baselines", "learned"):
        for f in sorted((ROOT / pkg).rglob("*.py")):
            if f.name == "__init__.py":
                continue
            if f"`{f.name}`" not in text and f"{f.stem}.py" not in text and f"`{f.stem}`" not in text:
                missing.append(str(f.relative_to(ROOT)))
    assert not missing, f"docs/architecture.md does not list {missing}"


def test_the_bounds_table_states_the_code_bounds():
    text = _text("experiments.md")
    bounds = text[text.index("## Bounds") : text.index("## Frames")]
    lo_dt, hi_dt = experiment.PHYSICS_DT_RANGE_S
    expected = {
        "duration_s": f"(0, {experiment.MAX_DURATION_S:g}] s",
        "physics_dt_s": f"[{lo_dt:g}, {hi_dt:g}] s",
        "target coordinates": f"within ±{experiment.MAX_TARGET_M:g} m",
        "path extent": f"within ±{experiment.MAX_PATH_M:g} m on every axis",
        "path length": f"lengths at most {experiment.MAX_PATH_M:g} m",
        "path speed": f"(0, {experiment.MAX_TARGET_SPEED_M_S:g}] m/s",
        "targets per seed": f"1 to {experiment.MAX_TARGETS}",
        "friction": f"(0, {experiment.MAX_FRICTION:g}]",
        "payload": f"[0, {experiment.MAX_PAYLOAD_KG:g}] kg",
        "forces": f"at most {experiment.MAX_FORCE_N:g} N",
        "scenarios": f"at most {experiment.MAX_SCENARIOS}",
        "episodes per run": f"more than {experiment.MAX_EPISODES_PER_RUN} episodes",
    }
    wrong = {k: v for k, v in expected.items() if v not in bounds}
    assert not wrong, f"docs/experiments.md's bounds differ from pedibench.harness.experiment: {wrong}"


def test_every_field_the_parser_reads_is_documented():
    src = (ROOT / "pedibench" / "harness" / "experiment.py").read_text(encoding="utf-8")
    read = r'(?:\.(?:get|positive|choice|vec3)\(|_(?:span|numbers|hold)\(\w+, )"([a-z_0-9]+)"'
    fields = set(re.findall(read, src))
    assert {"duration_s", "sampler", "terrain", "magnitudes_n", "waypoints"} <= fields, "the field pattern broke"
    scene_src = (ROOT / "pedibench" / "harness" / "scenes.py").read_text(encoding="utf-8")
    fields |= set(re.search(r"fields = \{([^}]*)\}", scene_src).group(1).replace('"', "").replace(" ", "").split(","))
    text = _text("experiments.md")
    missing = sorted(f for f in fields if not re.search(rf"\b{f}\b", text))
    assert not missing, f"docs/experiments.md does not document the fields {missing}"
