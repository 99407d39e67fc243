"""Figures from small synthetic results (no simulation): files, layout, colours, ground types, paper values.

The synthetic results root holds every experiment of ``experiments/`` with rows for four controllers (one of
them an ``onnx:`` path, which gets a further colour), on flat and rough ground where the paper's figures are
compared across terrains, and summaries made by ``pedibench.report.summary.summarize``.
"""

from __future__ import annotations

import copy
import json
import shutil
import tomllib
import zlib
from pathlib import Path

import matplotlib.colors as mcolors
import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.container import ErrorbarContainer
from matplotlib.figure import Figure

from pedibench.harness.experiment import EXPERIMENTS_DIR, list_experiments
from pedibench.harness.results import RowKey, atomic_write_json, dumps
from pedibench.report.figures.check import layout_problems
from pedibench.report.figures.common import paper_reference
from pedibench.report.figures.data import load_run, run_dirs
from pedibench.report.figures.overview import OVERVIEW_NAME, draw_overview, load_runs, plot_overview
from pedibench.report.figures.registry import draw_run, figure_caption, figures_markdown, plot_run, plot_tree
from pedibench.report.figures.style import (
    CONTROLLER_COLORS,
    EXTRA_COLORS,
    color,
    controller_order,
    display_name,
    save_figure,
)
from pedibench.report.summary import summarize

CONTROLLERS = ["learned", "fixed_base_ik", "wbc_qp", "onnx:/somewhere/else/policy.onnx"]
ROUGH = {"close_range_tracking", "step_response", "base_disturbance", "close_range_workspace"}
FOOTPRINT = [[0.36, 0.25, -0.53], [0.36, -0.25, -0.53], [-0.36, 0.25, -0.53], [-0.36, -0.25, -0.53]]
REPO_RESULTS = Path(__file__).resolve().parent.parent / "results"
OKABE_ITO = {"#e69f00", "#56b4e9", "#009e73", "#f0e442", "#0072b2", "#d55e00", "#cc79a7", "#000000"}


def _definition(name: str) -> dict:
    raw = tomllib.loads((EXPERIMENTS_DIR / f"{name}.toml").read_text())
    raw.pop("quick", None)
    scen = [sc for sc in raw["scenario"] if sc.get("terrain", "flat") == "flat" or name == "stand_still"]
    if name in ROUGH:
        scen.append({**scen[0], "name": "rough_s1", "terrain": "rough", "terrain_seed": 1})
    raw["scenario"] = scen
    return raw


def _metrics(rng, err: float, fallen: bool) -> dict:
    return {
        "final_error_m": None if fallen else float(err),
        "fallen": bool(fallen),
        "stance_kept": not fallen and rng.random() < 0.8,
        "base_displacement_m": float(rng.uniform(0, 0.2)),
        "base_height_change_m": float(rng.uniform(0, 0.005)),
        "stance_foot_slip_m": float(rng.uniform(0, 0.01)),
        "compute_us_median": 50.0,
        "info_counts": {},
    }


def _series(rng, n: int = 40) -> dict:
    t = np.linspace(0, 4, n)
    return {"t_s": t.tolist(), "error_m": (0.3 * np.exp(-2 * t) + rng.uniform(0, 0.01, n)).tolist()}


def _rows(name: str, d: dict, rng) -> list[dict]:
    kind = d["kind"]
    ctrls = ["stand"] if name == "stand_still" else CONTROLLERS
    rows = []
    tg = d.get("targets", {})  # task scenes script their targets
    if tg.get("sampler") == "box":
        n = {"workspace": 18}.get(kind, 6)
        targets = rng.uniform(tg["low"], tg["high"], (n, 3)).tolist()
    elif tg.get("sampler") == "list":
        targets = tg["points"]
    else:
        targets = [None]
    sweep = d.get("sweep", {})
    if "magnitudes_n" in sweep:
        params = [
            {"direction": dr, "force_n": float(f)}
            for dr in sweep["directions"][:2]
            for f in (sorted(sweep["magnitudes_n"])[:1] + [132.0, 264.0])
        ]
    elif "values" in sweep:
        params = [{sweep["param"]: float(v)} for v in sweep["values"][:2]]
    else:
        params = [{}]
    for c_i, c in enumerate(ctrls):
        for sc in d["scenario"]:
            for p in params:
                suffix = (
                    f"/{p['direction']}/{p['force_n']:.0f}N"
                    if "direction" in p
                    else "".join(f"/{k}={v:g}" for k, v in p.items())
                )
                for e, target in enumerate(targets):
                    f = p.get("force_n", 0.0)
                    fallen = bool(rng.random() < 0.15 or f > 200 or (c_i == 1 and f > 100))
                    row = {
                        "key": RowKey(name, c, sc["name"] + suffix, e, 0).as_dict(),
                        "metrics": _metrics(rng, rng.exponential(0.02 * (c_i + 1)), fallen),
                        "params": p,
                        "target": target,
                        "error": None,
                    }
                    if d.get("record_series"):
                        row["series"] = _series(rng)
                    rows.append(row)
    return rows


def _write_run(root: Path, name: str, d: dict, rows: list[dict]) -> None:
    run = root / name
    run.mkdir(parents=True, exist_ok=True)
    (run / "results.jsonl").write_text("".join(dumps(r) + "\n" for r in rows))
    oracles = None
    if d.get("oracles"):
        n = len({r["key"]["episode"] for r in rows})
        targets = {r["key"]["episode"]: r["target"] for r in rows}
        oracles = {
            "targets": [targets[i] for i in range(n)],
            "layers": {"fixed_base_ik": [i % 3 != 0 for i in range(n)]},
        }
        atomic_write_json(run / "oracles.json", oracles)
    atomic_write_json(run / "provenance.json", {"config": {"experiment": d, "footprint_control": FOOTPRINT}})
    atomic_write_json(run / "summary.json", summarize(d, rows, oracles))


@pytest.fixture(scope="module")
def synthetic_root(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("results")
    rng = np.random.default_rng(0)
    for name in list_experiments():
        d = _definition(name)
        _write_run(root, name, d, _rows(name, d, rng))
    return root


@pytest.fixture(scope="module")
def figures(synthetic_root):
    """Every figure of the synthetic root, drawn once: {name: Figure}."""
    figs = {}
    for d in run_dirs(synthetic_root):
        run = load_run(d)
        figs[run.name] = draw_run(run)
    figs[OVERVIEW_NAME] = draw_overview(load_runs(synthetic_root))
    yield figs
    for f in figs.values():
        plt.close(f)


def _artist_colours(fig):
    """(controller, tags, hex colour) of every artist a figure tagged with a controller gid."""
    out = []
    for a in fig.findobj(lambda x: (x.get_gid() or "").startswith("ctrl=")):
        tags = dict(kv.split("=", 1) for kv in a.get_gid().split(";"))
        if hasattr(a, "get_markerfacecolor"):
            rgba = a.get_color() if a.get_linestyle() not in ("None", "none") else a.get_markeredgecolor()
        elif hasattr(a, "get_offsets"):  # scatter
            if not len(a.get_facecolors()):  # no points (e.g. nothing reached): drawn, but has no colour
                out.append((tags["ctrl"], tags, None))
                continue
            rgba = a.get_facecolors()[0]
        else:  # bar, box
            rgba = a.get_facecolor()
        out.append((tags["ctrl"], tags, mcolors.to_hex(rgba, keep_alpha=False)))
    return out


# ------------------------------------------------------------------------------------------------ files


def test_plot_tree_writes_the_documented_files(synthetic_root, monkeypatch):
    written = []

    def fake_savefig(self, path, **kw):  # names only: rendering every file is slow and tested below
        Path(path).write_bytes(b"%fake")
        written.append(Path(path))

    monkeypatch.setattr(Figure, "savefig", fake_savefig)
    paths = plot_tree(synthetic_root)
    expected = {synthetic_root / n / f"{n}.{ext}" for n in list_experiments() for ext in ("png", "pdf")}
    expected |= {synthetic_root / f"{OVERVIEW_NAME}.{ext}" for ext in ("png", "pdf")}
    assert set(paths) == expected == set(written)
    one = plot_tree(synthetic_root / "payload")  # a single run: its own figure, no overview
    assert {p.name for p in one} == {"payload.png", "payload.pdf"}
    md = figures_markdown(synthetic_root)  # SUMMARY.md's figures block: overview first, captions name the paper's
    assert md.index("![overview](overview.png)") < md.index("![step_response](step_response/step_response.png)")
    for name, ref in (("step_response", "Fig. 5"), ("close_range_workspace", "Fig. 6"), ("base_disturbance", "Fig. 7")):
        assert f"**{name}**: *Paper {ref}" in md


def test_a_quick_table_gets_png_figures_and_a_full_one_also_pdf(synthetic_root, tmp_path):
    quick = tmp_path / "quick"
    shutil.copytree(synthetic_root / "payload", quick / "payload")
    prov_path = quick / "payload" / "provenance.json"
    prov = json.loads(prov_path.read_text())
    prov.setdefault("config", {})["quick"] = True
    prov_path.write_text(json.dumps(prov))
    assert {p.suffix for p in plot_run(quick / "payload")} == {".png"}
    assert {p.suffix for p in plot_overview(quick)} == {".png"}
    full = tmp_path / "full"
    shutil.copytree(synthetic_root / "payload", full / "payload")
    assert {p.suffix for p in plot_run(full / "payload")} == {".png", ".pdf"}
    assert {p.suffix for p in plot_overview(full)} == {".png", ".pdf"}


def test_saved_files_are_real_png_and_pdf(synthetic_root, tmp_path):
    run = load_run(synthetic_root / "stand_still")
    paths = save_figure(draw_run(run), tmp_path, run.name)
    assert [p.name for p in paths] == ["stand_still.png", "stand_still.pdf"]
    assert paths[0].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and paths[1].read_bytes()[:5] == b"%PDF-"


# ----------------------------------------------------------------------------------------------- layout


@pytest.mark.parametrize("name", [*list_experiments(), OVERVIEW_NAME])
def test_every_figure_passes_the_layout_check(figures, name):
    assert layout_problems(figures[name]) == []


@pytest.mark.skipif(not (REPO_RESULTS / "SUMMARY.md").exists(), reason="no committed results/")
def test_committed_results_figures_pass_the_layout_check():
    """The figures of the committed run, redrawn in memory (nothing is written into results/)."""
    problems = {}
    for d in run_dirs(REPO_RESULTS):
        run = load_run(d)
        fig = draw_run(run)
        if fig is not None:
            problems[run.name] = layout_problems(fig)
            plt.close(fig)
    fig = draw_overview(load_runs(REPO_RESULTS))
    problems[OVERVIEW_NAME] = layout_problems(fig)
    plt.close(fig)
    assert {k: v for k, v in problems.items() if v} == {}
    assert len(problems) >= 8


def _fig_with_suptitle():
    fig, ax = plt.subplots(figsize=(4, 3), layout="constrained")
    fig.suptitle("a title")
    return fig, ax


def test_layout_check_finds_overlapping_texts():
    fig, ax = _fig_with_suptitle()
    ax.set_xticks([0, 1], ["fixed_base_ik", "learned"])
    for k in (0, 1):  # what the old tracking figure did: a note written over the tick labels
        ax.annotate("falls 0 %", (k, 0), xytext=(0, -12), textcoords="offset points", ha="center")
    probs = layout_problems(fig)
    plt.close(fig)
    assert any("overlaps" in p and "falls 0 %" in p for p in probs), probs


def test_layout_check_finds_a_legend_over_data_and_a_crowded_legend():
    fig, ax = _fig_with_suptitle()
    x = np.linspace(0, 1, 50)
    for k in range(12):
        ax.plot(x, x * 0 + k / 11, label=f"line {k}")
    ax.legend(loc="center")
    ax.set_xlabel("force [N]")
    probs = layout_problems(fig)
    plt.close(fig)
    assert any("legend covers data" in p for p in probs), probs
    assert any("12 entries" in p for p in probs), probs


def test_layout_check_finds_missing_units_and_title():
    fig, ax = plt.subplots()
    ax.plot([0, 1], [0, 1])
    ax.set_ylabel("fall rate")
    probs = layout_problems(fig)
    plt.close(fig)
    assert any("no [unit]" in p for p in probs), probs
    assert any("no title" in p for p in probs), probs


def test_layout_check_finds_text_cut_off():
    fig, ax = _fig_with_suptitle()
    ax.set_xlabel("time [s]")
    fig.text(0.8, 0.5, "a note that runs far past the right edge of the figure")
    probs = layout_problems(fig)
    plt.close(fig)
    assert any("cut off" in p for p in probs), probs


def test_layout_check_passes_a_clean_figure():
    fig, ax = _fig_with_suptitle()
    ax.plot([0, 1], [0, 1], label="a")
    ax.set_xlabel("time [s]")
    fig.legend(loc="outside right upper")
    assert layout_problems(fig) == []
    plt.close(fig)


@pytest.mark.parametrize("name", [*list_experiments(), OVERVIEW_NAME])
def test_legends_have_at_most_eight_entries(figures, name):
    fig = figures[name]
    legends = list(fig.legends) + [ax.get_legend() for ax in fig.axes if ax.get_legend()]
    assert legends, f"{name} has no legend"
    for leg in legends:
        assert 1 <= len(leg.get_texts()) <= 8, [t.get_text() for t in leg.get_texts()]


# ---------------------------------------------------------------------------------------------- colours


def test_palette_is_stable_colour_blind_safe_and_distinct():
    assert color("learned") == "#0072B2" and color("fixed_base_ik") == "#E69F00"
    assert {c.lower() for c in CONTROLLER_COLORS.values()} - {"#555555"} <= OKABE_ITO
    assert len(set(CONTROLLER_COLORS.values())) == len(CONTROLLER_COLORS)
    onnx = "onnx:/somewhere/else/policy.onnx"
    assert color(onnx) == EXTRA_COLORS[zlib.crc32(onnx.encode()) % len(EXTRA_COLORS)]  # not Python's hash()
    for name in ("onnx:a.onnx", "onnx:b.onnx", "my_controller", "mpc_wbc:x=1"):
        assert color(name) not in CONTROLLER_COLORS.values()
    assert color("wbc_qp:mu=0.1") != color("wbc_qp")  # a variant: a darker shade, not the same colour
    assert controller_order(["zeta", "wbc_qp", "learned", "mpc_wbc"]) == ["learned", "wbc_qp", "mpc_wbc", "zeta"]
    assert display_name(onnx) == "onnx:policy.onnx"


def test_every_controller_has_one_colour_in_every_figure(figures, synthetic_root):
    seen: dict[str, set[str]] = {}
    for name, fig in figures.items():
        drawn = _artist_colours(fig)
        here = {c for c, _, _ in drawn}
        if name != OVERVIEW_NAME:
            expected = set(load_run(synthetic_root / name).controllers)
            assert here == expected, (name, here ^ expected)
        for c, tags, hexc in drawn:
            if hexc is None:
                continue
            seen.setdefault(c, set()).add(hexc)
            assert hexc == color(c).lower(), (name, c, tags, hexc)
        for leg in fig.legends:  # controller legends carry the controller's colour
            for h in leg.legend_handles:
                g = h.get_gid() or ""
                if g.startswith("ctrl="):
                    assert mcolors.to_hex(h.get_color()) == color(g[5:]).lower()
    assert set(seen) == set(CONTROLLERS) | {"stand"}
    assert all(len(v) == 1 for v in seen.values()), seen
    assert len({next(iter(v)) for v in seen.values()}) == len(seen)  # no two controllers share a colour


# -------------------------------------------------------------------------------- ground types, paper


@pytest.mark.parametrize("name", sorted(ROUGH))
def test_flat_and_rough_drawn_side_by_side(figures, name):
    drawn = _artist_colours(figures[name])
    for c in CONTROLLERS:
        terrains = {tags.get("terrain") for cc, tags, _ in drawn if cc == c}
        assert terrains == {"flat", "rough"}, (name, c, terrains)


def test_paper_values_drawn_where_the_paper_has_them(figures):
    fig = figures["close_range_tracking"]
    paper = {
        (a.get_gid(), round(float(a.get_ydata()[0]), 4))
        for a in fig.findobj(lambda x: (x.get_gid() or "").startswith("paper;"))
    }
    assert paper == {("paper;ctrl=learned", 0.037), ("paper;ctrl=learned", 0.057), ("paper;ctrl=fixed_base_ik", 0.041)}


def _yerr_bars(fig) -> int:
    n = 0
    for ax in fig.axes:
        for cont in ax.containers:
            if isinstance(cont, ErrorbarContainer) and cont.has_yerr and len(cont.lines[2]):
                n += sum(len(lc.get_segments()) for lc in cont.lines[2])
    return n


def test_intervals_drawn_when_present_and_not_needed(synthetic_root, tmp_path):
    run = load_run(synthetic_root / "far_range_tracking")  # one ground type
    assert "mean_error_m_ci95" in run.summary["controllers"]["learned"]
    fig = draw_run(run)
    with_ci = _yerr_bars(fig)
    plt.close(fig)
    bare = copy.deepcopy(run.summary)

    def strip(x):
        if isinstance(x, dict):
            return {k: strip(v) for k, v in x.items() if not k.endswith("_ci95")}
        return x

    run.summary = strip(bare)
    fig = draw_run(run)
    without = _yerr_bars(fig)
    assert layout_problems(fig) == []
    plt.close(fig)
    assert with_ci >= len(CONTROLLERS) and without == 0


def test_overview_with_experiments_missing(synthetic_root):
    runs = {k: v for k, v in load_runs(synthetic_root).items() if k == "close_range_tracking"}
    fig = draw_overview(runs)
    texts = [t.get_text() for ax in fig.axes for t in ax.texts]
    assert texts.count("not run") == 4  # far range, workspace, pushes, payload
    assert layout_problems(fig) == []
    plt.close(fig)


def test_captions_name_the_papers_figures(synthetic_root):
    caps = {n: figure_caption(load_run(synthetic_root / n)) for n in list_experiments()}
    assert caps["step_response"].startswith("Paper Fig. 5")
    assert caps["close_range_workspace"].startswith("Paper Fig. 6")
    assert caps["base_disturbance"].startswith("Paper Fig. 7")
    assert "rough" in caps["close_range_tracking"]
    assert paper_reference("no reference here") is None
    assert all(isinstance(c, str) and c.strip() for c in caps.values())  # one plain, non-empty string each


def test_a_new_experiment_kind_gets_the_common_figure(synthetic_root):
    run = load_run(synthetic_root / "close_range_tracking")
    run.summary = {**run.summary, "kind": "scene_door"}  # a kind no figure was written for
    fig = draw_run(run)
    assert {c for c, _, _ in _artist_colours(fig)} == set(CONTROLLERS)
    assert layout_problems(fig) == []
    plt.close(fig)


def test_several_flat_scenarios_are_compared_side_by_side(tmp_path):
    """An experiment of several flat scenarios (e.g. sim_to_real: close, push+x, payload) pairs them per controller."""
    d = _definition("close_range_tracking")
    d["name"] = "two_scenarios"
    d["scenario"] = [{"name": "close"}, {"name": "push+x", "base_force_n": [132.0, 0.0, 0.0]}]
    _write_run(tmp_path, "two_scenarios", d, _rows("two_scenarios", d, np.random.default_rng(1)))
    run = load_run(tmp_path / "two_scenarios")
    assert run.conditions == ["close", "push+x"] and run.terrains == ["flat"]
    fig = draw_run(run)
    drawn = _artist_colours(fig)
    for c in CONTROLLERS:
        assert {tags.get("terrain") for cc, tags, _ in drawn if cc == c} == {"close", "push+x"}
    assert layout_problems(fig) == []
    plt.close(fig)


def test_a_swept_paper_value_is_marked(synthetic_root):
    run = load_run(synthetic_root / "payload")
    run.summary = {**run.summary, "paper": {"payload_kg": 2.0}}  # the paper's 2 kg backpack
    fig = draw_run(run)
    xs = {round(float(ln.get_xdata()[0]), 3) for ax in fig.axes for ln in ax.lines if ln.get_linestyle() == ":"}
    labels = [t.get_text() for leg in fig.legends for t in leg.get_texts()]
    assert 2.0 in xs and "paper: 2 kg (real robot)" in labels
    assert layout_problems(fig) == []
    plt.close(fig)


@pytest.fixture(scope="module")
def sparse_root(tmp_path_factory) -> tuple[Path, dict[str, set[str]]]:
    """Every experiment lacks one controller and the rough ones lack another's rough rows; with who is present."""
    root = tmp_path_factory.mktemp("sparse")
    rng = np.random.default_rng(2)
    present: dict[str, set[str]] = {}
    for i, name in enumerate(list_experiments()):
        d = _definition(name)
        gone, no_rough = CONTROLLERS[i % len(CONTROLLERS)], CONTROLLERS[(i + 1) % len(CONTROLLERS)]
        rows = [
            r
            for r in _rows(name, d, rng)
            if r["key"]["controller"] != gone
            and not (r["key"]["controller"] == no_rough and r["key"]["scenario"].startswith("rough"))
        ]
        present[name] = {r["key"]["controller"] for r in rows}
        _write_run(root, name, d, rows)
    return root, present


def test_figures_draw_with_controllers_missing(sparse_root):
    """No exception; each figure shows only the controllers with rows there; the overview passes the check."""
    root, present = sparse_root
    for d in run_dirs(root):
        run = load_run(d)
        fig = draw_run(run)
        drawn = {c for c, _, _ in _artist_colours(fig)}
        assert drawn and drawn <= present[run.name], run.name
        plt.close(fig)
    fig = draw_overview(load_runs(root))
    assert layout_problems(fig) == []
    plt.close(fig)


# With three controllers the tracking figures are drawn ~6.5 in wide and their box-plot title no longer fits.
@pytest.mark.parametrize(
    "name",
    list_experiments(),
)
def test_layout_check_with_controllers_missing(sparse_root, name):
    root, _ = sparse_root
    fig = draw_run(load_run(root / name))
    problems = layout_problems(fig)
    plt.close(fig)
    assert problems == []
