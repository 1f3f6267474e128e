"""Every paper-figure script draws a PNG from our results (trials.csv) and from the paper's reference maps."""

from __future__ import annotations

import csv
import importlib.util
from pathlib import Path

import numpy as np
import pytest

from legrepurpose.analysis.maps import TORQUE_COLUMNS
from legrepurpose.figures.style import source_label, titled

SCRIPTS_DIR = Path(__file__).resolve().parents[3] / "paper_figures"
SCRIPTS = ["fig5_design0_velocity", "fig6_velocity_all", "fig7_cot_all", "fig8_leg_pairs"]
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def load_script(name: str):
    spec = importlib.util.spec_from_file_location(f"paper_figures_{name}", SCRIPTS_DIR / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def results_dir(tmp_path_factory) -> Path:
    """A tiny trials.csv: designs 0, 2, 8, 12, a small triangle of cells each, two trials per cell, some COT empty."""
    d = tmp_path_factory.mktemp("results")
    rng = np.random.default_rng(0)
    with open(d / "trials.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["design", "ix", "iz", "ifx", "ifz", "px", "pz", "fx", "fz", "vx_cmd", "wz_cmd", "r_v", "cot",
                    *TORQUE_COLUMNS])
        for design in (0, 2, 8, 12):
            for ix in range(3):
                for iz in range(3):
                    for ifz in range(2, 6):
                        for ifx in range(3 - (5 - ifz) // 2, 5 + (5 - ifz) // 2):
                            for _ in range(2):
                                fx = ifx - 3.5 + rng.uniform(-0.5, 0.5)
                                cot = "" if rng.random() < 0.2 else f"{rng.uniform(0.8, 2.5):.3f}"
                                w.writerow([design, ix, iz, ifx, ifz, 0.1 * (ix - 1), 0.05 * (iz - 1), fx,
                                            ifz - 3.5, -0.2 * np.sign(fx), 0.0, rng.uniform(0.6, 1.6), cot,
                                            *rng.uniform(0.02, 0.2, 8)])
    return d


@pytest.mark.parametrize("name", SCRIPTS)
def test_script_draws_ours(name, results_dir, tmp_path):
    """main(results_dir, out, 'ours') aggregates the synthetic trials.csv and writes a non-empty PNG."""
    out = load_script(name).main(results_dir, tmp_path / f"{name}.png", source="ours")
    assert out.read_bytes()[:8] == PNG_MAGIC and out.stat().st_size > 5000


@pytest.mark.parametrize("name", SCRIPTS)
def test_script_draws_paper(name, tmp_path):
    """main(..., source='paper') reads the reference maps (results_dir unused) and writes a non-empty PNG."""
    out = load_script(name).main(tmp_path / "no_results_here", tmp_path / f"{name}_paper.png", source="paper")
    assert out.read_bytes()[:8] == PNG_MAGIC and out.stat().st_size > 5000


def test_paper_label():
    """Figures drawn from the paper's data say so in their title; ours never claim to be reference data."""
    assert "paper (reference data)" in titled("Fig", "paper")
    assert source_label("ours") == "ours" and "reference" not in titled("Fig", "ours")
    with pytest.raises(ValueError):
        source_label("mine")


# --- the figures as package functions, and their scripts from anywhere ---

PACKAGE_FIGURES = ["fig5", "fig6", "fig7", "fig8"]


@pytest.mark.parametrize("name", PACKAGE_FIGURES)
def test_package_figure_draws_ours_and_paper(name, results_dir, tmp_path):
    """legrepurpose.figures.paper.figN draws from our trials.csv and, with source 'paper' and no results folder at
    all, from the package's reference maps; our data without a folder is refused (there is no default)."""
    from legrepurpose.figures import paper

    fig = getattr(paper, name)
    for source, folder in (("ours", results_dir), ("paper", None)):
        out = fig(folder, tmp_path / f"{name}_{source}.png", source=source)
        assert out.read_bytes()[:8] == PNG_MAGIC and out.stat().st_size > 5000
    with pytest.raises(ValueError, match="--results"):
        fig(None, tmp_path / "x.png", source="ours")


@pytest.mark.parametrize("name", SCRIPTS)
def test_script_wrapper_runs_from_another_directory(name, tmp_path):
    """`python paper_figures/NAME.py --source paper --out X.png` works with the current directory elsewhere (the
    package found on the path, not next to the script), and without --results our data are refused by argparse."""
    import os
    import subprocess
    import sys

    repo = SCRIPTS_DIR.parent
    env = {**os.environ, "PYTHONPATH": str(repo), "MPLBACKEND": "Agg"}
    done = subprocess.run([sys.executable, str(SCRIPTS_DIR / f"{name}.py"), "--source", "paper", "--out", "X.png"],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    assert (tmp_path / "X.png").read_bytes()[:8] == PNG_MAGIC and "X.png" in done.stdout
    done = subprocess.run([sys.executable, str(SCRIPTS_DIR / f"{name}.py"), "--out", "Y.png"], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and "--results" in done.stderr and not (tmp_path / "Y.png").exists()


def test_wrappers_hold_no_figure_logic():
    """Each paper_figures script only imports its figure from legrepurpose.figures and parses arguments: it
    builds no path from its own location and draws nothing itself."""
    for path in SCRIPTS_DIR.glob("*.py"):
        text = path.read_text()
        assert "from legrepurpose.figures" in text, path.name
        assert "__file__" not in text and "plt." not in text and "def " not in text, path.name


def _write_log(folder) -> None:
    """A 30-update log.csv (update, frames, r_v, unlocked_i per design) in folder."""
    from legrepurpose.robot.design import DESIGNS

    cols = ["update", "frames", "r_v", *(f"unlocked_{i}" for i in range(len(DESIGNS)))]
    with open(folder / "log.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for u in range(1, 31):
            w.writerow([u, 1000 * u, 0.5 + u / 60, *[4 + u // 5] * len(DESIGNS)])


def test_training_curve_draws_a_log(tmp_path):
    """figures.training.training_curve draws a run's log.csv (update, frames, r_v, unlocked_i per design) and
    labels each design's line with design_label."""
    import matplotlib.pyplot as plt

    from legrepurpose.figures import training
    from legrepurpose.robot.design import DESIGNS, design_label

    _write_log(tmp_path)
    seen = {}
    real_save = training.save

    def spy(fig, out):
        seen["labels"] = [t.get_text() for t in fig.axes[1].get_legend().get_texts()]
        return real_save(fig, out)

    training.save = spy
    try:
        out = training.training_curve(tmp_path, tmp_path / "curve.png")
    finally:
        training.save = real_save
    assert out.read_bytes()[:8] == PNG_MAGIC
    assert seen["labels"] == [design_label(i) for i in range(len(DESIGNS))]
    plt.close("all")


def test_coverage_curve_marks_the_paper_and_the_study_budget(tmp_path):
    """figures.training.coverage_curve draws unlocked cells against samples with the paper's total cell count
    (4121, from its reference maps) and the study's 1.5e10 samples marked, and the least-covered design's share."""
    import matplotlib.pyplot as plt

    from legrepurpose.figures import training

    _write_log(tmp_path)
    seen = {}
    real_save = training.save

    def spy(fig, out):
        ax = fig.axes[0]
        seen["hlines"] = [line.get_ydata()[0] for line in ax.get_lines()[1:3]]
        seen["vline"] = ax.get_lines()[3].get_xdata()[0]
        seen["share_max"] = max(fig.axes[2].get_lines()[0].get_ydata())
        return real_save(fig, out)

    training.save = spy
    try:
        out = training.coverage_curve(tmp_path, tmp_path / "coverage.png")
    finally:
        training.save = real_save
    assert out.read_bytes()[:8] == PNG_MAGIC
    assert seen["hlines"] == [4121, pytest.approx(0.9 * 4121)] and seen["vline"] == 1.5e10
    assert 0 < seen["share_max"] <= 10 / 223
    plt.close("all")


# --- cells a design was never evaluated in ---


def _pixel(fig, ax, x: float, y: float) -> np.ndarray:
    """RGB (0-1) of the rendered figure at data point (x, y) of `ax`."""
    fig.canvas.draw()
    img = np.asarray(fig.canvas.buffer_rgba())[..., :3] / 255.0
    px, py = ax.transData.transform((x, y))
    return img[int(round(img.shape[0] - py)), int(round(px))]


def _one_design_map(values: dict, cot: dict | None = None):
    """A PerformanceMap of design 0 with r_v `values` {(ix, iz, ifx, ifz): r_v} (COT `cot`, default 1)."""
    from legrepurpose.analysis.maps import PerformanceMap

    cells = list(values)
    n = len(cells)
    cot = cot or {}
    return PerformanceMap(design=np.zeros(n, int), cell=np.array(cells),
                          velocity_reward=np.array(list(values.values())),
                          cot=np.array([cot.get(c, 1.0) for c in cells]), mean_abs_torque_nm=np.zeros((n, 8)),
                          n_trials=np.ones(n, int), n_cot_trials=np.ones(n, int),
                          velocity_reward_std=np.full(n, np.nan), velocity_reward_ci95=np.full(n, np.nan))


def test_unevaluated_cells_are_drawn_apart_from_low_and_high_values():
    """In a grid (Figs. 5-7) and a zoomed cell (Fig. 5 b), a cell the design was never evaluated in is painted
    grey (the hatched 'not evaluated' fill), far from the colour of the lowest and of the highest value, and an
    evaluated cell without a COT is white: three kinds of pixel that cannot be confused."""
    import matplotlib.pyplot as plt
    from matplotlib.colors import Normalize

    from legrepurpose.figures import style
    from legrepurpose.figures.panels import N_F, draw_cell, draw_grid

    low, high = (1, 1, 3, 3), (1, 1, 4, 4)
    pmap = _one_design_map({low: 0.1, high: 1.9, (1, 1, 3, 4): 1.0}, cot={(1, 1, 3, 4): np.nan})
    norm = Normalize(0.1, 1.9)
    colours = style.cmap(style.VELOCITY_CMAP)
    c_low, c_high = np.array(colours(norm(0.1))[:3]), np.array(colours(norm(1.9))[:3])

    def grid_xy(ix, iz, ifx, ifz):  # data coordinates of a cell in draw_grid's 24 x 24 image
        return ix * N_F + ifx, (2 - iz) * N_F + (N_F - 1 - ifz)

    fig, (ax_g, ax_c) = plt.subplots(1, 2, figsize=(6, 3), dpi=100)
    draw_grid(ax_g, pmap, 0, "velocity_reward", norm, style.VELOCITY_CMAP)
    draw_cell(ax_c, pmap, 0, 1, 1, "velocity_reward", norm, style.VELOCITY_CMAP)
    assert np.allclose(_pixel(fig, ax_g, *grid_xy(*low)), c_low, atol=0.05)
    assert np.allclose(_pixel(fig, ax_g, *grid_xy(*high)), c_high, atol=0.05)
    for missing in (_pixel(fig, ax_g, *grid_xy(1, 1, 0, 0)), _pixel(fig, ax_g, *grid_xy(2, 0, 6, 1)),
                    _pixel(fig, ax_c, -3.5, 3.5)):
        assert np.linalg.norm(missing - c_low) > 0.3 and np.linalg.norm(missing - c_high) > 0.3
        assert np.ptp(missing) < 0.05 and 0.4 < missing.mean() < 0.95  # grey, neither white nor a viridis hue
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(3, 3), dpi=100)
    draw_grid(ax, pmap, 0, "cot", Normalize(0.5, 1.5), style.COT_CMAP)
    assert np.allclose(_pixel(fig, ax, *grid_xy(1, 1, 3, 4)), 1.0, atol=0.02)  # evaluated, no COT: white
    assert _pixel(fig, ax, *grid_xy(0, 0, 0, 0)).mean() < 0.95  # not evaluated: grey
    plt.close(fig)


@pytest.mark.parametrize("metric", ["velocity_reward", "cot"])
def test_all_designs_figure_has_a_not_evaluated_legend_and_axes(metric):
    """Figs. 6 and 7 carry a 'not evaluated' legend entry (Fig. 7 also 'no COT'), p_x and p_z tick labels on the
    outer panels only, and a key panel with f_x and f_z in N."""
    import matplotlib.pyplot as plt

    from legrepurpose.figures.panels import all_designs_figure

    pmap = _one_design_map({(1, 1, 3, 3): 1.0})
    fig = all_designs_figure(pmap, metric, "ours")
    legends = [t.get_text() for a in fig.get_axes() if a.get_legend() for t in a.get_legend().get_texts()]
    assert any("not evaluated" in t for t in legends)
    assert any("no COT" in t for t in legends) == (metric == "cot")
    panels = [a for a in fig.get_axes() if a.get_title().startswith("δ")]
    assert len(panels) == 15
    labelled_x = [i for i, a in enumerate(panels) if any(t.get_text() for t in a.get_xticklabels())]
    labelled_y = [i for i, a in enumerate(panels) if any(t.get_text() for t in a.get_yticklabels())]
    assert labelled_x == [10, 11, 12, 13, 14] and labelled_y == [0, 5, 10]
    assert [t.get_text() for t in panels[10].get_xticklabels()] == ["-0.1", "0", "0.1"]
    key = next(a for a in fig.get_axes() if a.get_title().startswith("key"))
    assert "f_x" in key.get_xlabel() and "(N)" in key.get_xlabel() and "f_z" in key.get_ylabel()
    assert [t.get_text() for t in key.get_xticklabels()] == ["-4", "-2", "0", "2", "4"]
    plt.close(fig)


def test_leg_pair_matrix_marks_excluded_and_unevaluated_pairs():
    """Fig. 8: a pair no design uses gets the paper's X; a pair whose design was not evaluated gets the hatched
    'not evaluated' fill (and text); an evaluated pair gets its value; no square is left silently blank."""
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    from legrepurpose.figures import style
    from legrepurpose.figures.panels import draw_leg_pair_matrix

    m = np.full((6, 6), np.nan)
    m[0, 0] = 5.0
    excluded = np.zeros((6, 6), bool)
    excluded[0, 1] = True
    evaluated = np.zeros((6, 6), bool)
    evaluated[0, 0] = True
    fig, ax = plt.subplots()
    draw_leg_pair_matrix(ax, m, [f"d_{k}" for k in "abcdef"], style.VELOCITY_CMAP, ".0f", "t", excluded, evaluated)
    texts = {(round(t.get_position()[0]), round(t.get_position()[1])): t.get_text() for t in ax.texts}
    assert texts[(0, 0)] == "5" and (1, 0) not in texts and "not evaluated" in texts[(2, 0)].replace("\n", " ")
    hatched = {(round(p.get_x() + 0.5), round(p.get_y() + 0.5)) for p in ax.patches
               if isinstance(p, Rectangle) and p.get_hatch()}
    assert (2, 0) in hatched and (1, 0) not in hatched and (0, 0) not in hatched and len(hatched) == 34
    assert len(ax.lines) == 2  # the X of the one excluded pair
    plt.close(fig)


def _trial(design, power, time_s, distance, condition="fwd_pull0N_fz0N", virtual=True):
    return {"design": design, "condition": condition, "direction": 1, "fx_n": 0.0, "fz_n": 0.0, "pull_n": 0.0,
            "trial": 1, "distance_m": distance, "time_s": time_s, "speed_m_per_s": distance / time_s,
            "power_w": power, "cot": np.nan, "virtual": virtual}


def test_pooled_cot_is_total_energy_over_weight_times_total_distance():
    """Table II's energy COT of a set of trials is sum(P t) / (m g sum |d|): a trial that nearly stalls adds
    its energy and its small distance, not its own COT of several hundred; backward trials count their
    distance as positive; one trial pooled is its own COT; a set that never moves has no COT."""
    from legrepurpose.figures.table2 import pooled_cot
    from legrepurpose.task.metrics import GRAVITY_M_PER_S2, cost_of_transport

    rows = [_trial(2, 0.6, 5.0, 0.8), _trial(2, 0.8, 5.0, -0.6), _trial(2, 1.0, 5.0, 0.005)]
    mass = 0.5
    expected = (0.6 + 0.8 + 1.0) * 5.0 / (mass * GRAVITY_M_PER_S2 * (0.8 + 0.6 + 0.005))
    assert pooled_cot(rows, mass) == pytest.approx(expected, rel=1e-12)
    stalled = pooled_cot(rows[2:], mass)  # one trial pooled is that trial's own COT
    assert stalled == pytest.approx(cost_of_transport(1.0, mass, 0.001), rel=1e-12) and stalled > 100 * expected
    assert np.isnan(pooled_cot([_trial(2, 1.0, 5.0, 0.0)], mass))
    assert np.isnan(pooled_cot([_trial(2, np.nan, 5.0, 0.3)], mass))


def test_table2_ranks_our_real_side_against_the_papers_real_robot(monkeypatch):
    """build_table states Spearman's rho of our real (or virtual) averages against the paper's real Table II:
    trials ordered as the paper's speeds (8 > 2 > 11) give +1 for speed, reversed give -1."""
    from legrepurpose.figures import table2

    def trials(speeds):
        return [_trial(d, 0.5, 5.0, v * 5.0) for d, v in speeds.items()]

    for speeds, rho in (({2: 0.10, 8: 0.11, 11: 0.08}, 1.0), ({2: 0.10, 8: 0.08, 11: 0.11}, -1.0)):
        monkeypatch.setattr(table2, "load_trials", lambda _dir, s=speeds: trials(s))
        table, agreement = table2.build_table("unused", None, "paper")
        assert [r["design"] for r in table] == [2, 8, 11]
        assert agreement["paper_real_speed"] == pytest.approx(rho)
        assert np.isfinite(agreement["paper_real_energy_cot"])
