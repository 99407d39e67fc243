"""Imports run one way: the package's floors, the plugins' limits and no cycles (an AST check of every
import in pedibench/, baselines/ and learned/, the ones inside functions and under TYPE_CHECKING included).

Floors, bottom up (a module imports its own subpackage or a lower floor, never a sibling on its floor):

    core → robots → sim | control → fidelity → harness → report | media → reproduce → cli

``sim`` and ``control`` are siblings (the simulator never knows the controller, a controller never sees the
simulator), and so are ``report`` and ``media`` (a figure never renders a video and vice versa).
The core imports neither ``pedibench.baselines`` nor ``pedibench.learned``: it finds them through the
registry's entry points.

Plugins: ``pedibench.baselines`` and the controller side of ``pedibench.learned`` (observations, the policy
file, the controllers, export) import only core, robots and control; a benchmark that needs a simulation
gets the harness's ``BenchRig`` passed in. The training tools of ``pedibench.learned`` (the training env,
PPO, evaluation, distillation, the Gymnasium wrapper, its bench) sit beside the harness: they build worlds
and run episodes, so they may import up to the harness, never reporting, media or the CLI. Neither plugin
package imports the other.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FLOORS = {
    "core": 0,
    "robots": 1,
    "sim": 2,
    "control": 2,
    "fidelity": 3,
    "harness": 4,
    "report": 5,
    "media": 5,
    "reproduce": 6,
    "cli": 7,
}
PLUGIN_FLOORS = ("core", "robots", "control")
LEARNED_TOOLS = {
    "env",
    "env_config",
    "training_model",
    "curriculum",
    "randomisation",
    "rewards",
    "train",
    "evaluate",
    "distill",
    "gym_env",
    "bench",
}
TOOL_MAX_FLOOR = FLOORS["harness"]

# (importer, imported module): why it is allowed for now. The test fails when an entry is no longer needed.
EXCEPTIONS: dict[tuple[str, str], str] = {}
# Private names (``_x``) imported from another module, with the reason.
PRIVATE_EXCEPTIONS: dict[tuple[str, str], str] = {}
# Cycles left for now (sorted module lists), with the reason.
CYCLE_EXCEPTIONS: dict[tuple[str, ...], str] = {}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[0] in ("baselines", "learned"):
        parts = ["pedibench", *parts]
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _sources() -> dict[str, Path]:
    files = [p for d in ("pedibench", "baselines", "learned") for p in (ROOT / d).rglob("*.py")]
    return {_module_name(p): p for p in sorted(files) if "__pycache__" not in p.parts}


def _imported(path: Path, module: str) -> list[tuple[str, int]]:
    """Every module name an import statement in ``path`` names (relative imports resolved), with its line;
    ``from a import b`` names both ``a`` and ``a.b`` (``b`` may be a submodule)."""
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out += [(a.name, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            out.append((name, node.lineno))
            out += [(f"{name}.{a.name}", node.lineno) for a in node.names]
    return out


def _private_imports() -> dict[tuple[str, str], int]:
    """(importer, "module._name"): line, for every ``from module import _name`` of another module."""
    out = {}
    for mod, path in _sources().items():
        package = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if not isinstance(node, ast.ImportFrom):
                continue
            base = package.split(".")[: len(package.split(".")) - (node.level - 1)] if node.level else []
            source = ".".join(base + ([node.module] if node.module else []))
            for a in node.names:
                if a.name.startswith("_") and not a.name.startswith("__") and source != mod:
                    out.setdefault((mod, f"{source}.{a.name}"), node.lineno)
    return out


def _edges() -> dict[str, dict[str, int]]:
    """importer -> {imported module of this code base: first line}; a name resolves to the longest module."""
    sources = _sources()
    edges: dict[str, dict[str, int]] = {m: {} for m in sources}
    for mod, path in sources.items():
        for name, line in _imported(path, mod):
            while name and name not in sources:
                name = name.rpartition(".")[0]
            if name and name != mod and not mod.startswith(name + "."):  # a package's own __init__: no edge
                edges[mod].setdefault(name, line)
    return edges


def _where(mod: str) -> tuple[str, str]:
    """(kind, part): ("core", subpackage) for pedibench's own floors, ("plugin"/"tool", package) otherwise."""
    parts = mod.split(".")
    if len(parts) > 1 and parts[1] in ("baselines", "learned"):
        name = parts[2] if len(parts) > 2 else ""
        tool = parts[1] == "learned" and (name in LEARNED_TOOLS or name.startswith("distill"))
        return ("tool" if tool else "plugin", parts[1])
    return ("core", parts[1] if len(parts) > 1 else "")


def _violation(importer: str, imported: str) -> str | None:
    kind, part = _where(importer)
    ikind, ipart = _where(imported)
    if ipart == "":
        return None  # the top package's __init__ (empty)
    if kind == "core":
        if ikind != "core":
            return f"the core imports the {ipart} plugins (use the registry)"
        if ipart == part or part == "":
            return None
        if FLOORS[ipart] < FLOORS[part]:
            return None
        return f"{part} (floor {FLOORS[part]}) imports {ipart} (floor {FLOORS[ipart]})"
    if ikind != "core":
        if ipart != part:
            return f"{part} imports the {ipart} plugins"
        if kind == "plugin" and ikind == "tool":
            return "a controller module imports a training tool"
        return None
    if kind == "plugin" and ipart not in PLUGIN_FLOORS:
        return f"plugin imports {ipart} (plugins use {', '.join(PLUGIN_FLOORS)} only)"
    if kind == "tool" and (ipart not in FLOORS or FLOORS[ipart] > TOOL_MAX_FLOOR):
        return f"training tool imports {ipart} (tools use up to the harness)"
    return None


def test_every_import_runs_downward():
    found, used = [], set()
    for importer, targets in _edges().items():
        for imported, line in targets.items():
            why = _violation(importer, imported)
            if why is None:
                continue
            if (importer, imported) in EXCEPTIONS:
                used.add((importer, imported))
                continue
            found.append(f"{importer}:{line} imports {imported}: {why}")
    assert not found, "\n".join(found)
    assert used == set(EXCEPTIONS), f"exceptions no longer needed: {set(EXCEPTIONS) - used}"


def test_no_private_name_is_imported_from_another_module():
    found = _private_imports()
    new = [f"{m}:{line} imports {name}" for (m, name), line in found.items() if (m, name) not in PRIVATE_EXCEPTIONS]
    assert not new, "\n".join(new)
    assert set(PRIVATE_EXCEPTIONS) <= set(found), f"no longer needed: {set(PRIVATE_EXCEPTIONS) - set(found)}"


def _cycles(edges: dict[str, dict[str, int]]) -> list[tuple[str, ...]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[tuple[str, ...]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in edges[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(tuple(sorted(comp)))

    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10_000))
    for v in edges:
        if v not in index:
            visit(v)
    return out


def test_no_import_cycles():
    cycles = set(_cycles(_edges()))
    assert cycles <= set(CYCLE_EXCEPTIONS), f"import cycles: {sorted(cycles - set(CYCLE_EXCEPTIONS))}"
    assert cycles == set(CYCLE_EXCEPTIONS), f"cycles no longer there: {set(CYCLE_EXCEPTIONS) - cycles}"


def test_the_checker_sees_wrong_way_imports(tmp_path):
    """The rules themselves: each kind of violation is caught, the allowed directions are not."""
    assert _violation("pedibench.report.summary", "pedibench.harness.results") is None
    assert _violation("pedibench.sim.world", "pedibench.robots.model") is None
    assert "floor" in _violation("pedibench.sim.world", "pedibench.control.stand")  # siblings
    assert "floor" in _violation("pedibench.harness.sweep", "pedibench.report.summary")  # upward
    assert "plugins" in _violation("pedibench.cli", "pedibench.baselines.wbc_qp")
    assert "plugin imports sim" in _violation("pedibench.baselines.wbc_qp", "pedibench.sim.world")
    assert "plugin imports harness" in _violation("pedibench.learned.controller", "pedibench.harness.episode")
    assert _violation("pedibench.learned.evaluate", "pedibench.harness.episode") is None  # a training tool
    assert "tools use up to" in _violation("pedibench.learned.train", "pedibench.report.summary")
    assert "training tool" in _violation("pedibench.learned.controller", "pedibench.learned.env")
    assert "baselines plugins" in _violation("pedibench.learned.bench", "pedibench.baselines.mpc_wbc")
    # lazy imports count: an import inside a function is found like a top-level one
    f = tmp_path / "m.py"
    f.write_text("def f():\n    from pedibench.harness import episode\n")
    assert ("pedibench.harness.episode", 2) in _imported(f, "pedibench.sim.m")
    assert _cycles({"a": {"b": 1}, "b": {"a": 1}, "c": {"a": 1}}) == [("a", "b")]


def test_reporting_needs_no_simulator():
    """Drawing a figure from results never loads MuJoCo (a plot never runs the simulator): the scene
    figure, whose thresholds come from the scene's parameters, drawn from the committed button_press run."""
    code = (
        "import sys; from pedibench.report.figures.data import load_run; "
        "from pedibench.report.figures.scene import draw_scene; import pedibench.report.compare; "
        "fig = draw_scene(load_run('results/button_press')); "
        "print(len(fig.axes) > 1, 'mujoco' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    assert out.stdout.strip() == "True False"
