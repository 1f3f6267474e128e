"""One design label, naming the front and the rear leg, is what the designs table, `select`, the figures and the
training curve all print."""

from __future__ import annotations

import argparse

import pytest

from legrepurpose.analysis import map_analysis
from legrepurpose.robot import design
from legrepurpose.robot.design import DESIGNS, design_label, format_design_table


def test_label_names_front_and_rear_unambiguously():
    """δ2 is the paper's [d_l, d_vx] = [rear, front]: the label says 'front d_vx / rear d_l', by index, name or
    Design alike, and no two designs share a label."""
    assert design_label(2) == "δ2 front d_vx / rear d_l"
    assert design_label("d_vx__d_l") == design_label(DESIGNS[2]) == design_label(2)
    labels = [design_label(i) for i in range(len(DESIGNS))]
    assert len(set(labels)) == len(DESIGNS)
    for d, label in zip(DESIGNS, labels):
        assert f"front {d.front.name} / rear {d.rear.name}" in label


def test_every_caller_uses_the_one_label_function():
    """select and the analyses (map_analysis.design_label), the figure panels, Table II, the training curve and
    the loading-condition figures import design.design_label itself, not a copy."""
    from legrepurpose.figures import conditions, panels, paper, table2, training

    for module in (map_analysis, panels, paper, table2, training, conditions):
        assert module.design_label is design.design_label, module.__name__


def test_design_table_says_front_and_rear_per_design():
    """`legrepurpose designs` (format_design_table) ends every row with the design's label."""
    rows = format_design_table().splitlines()[2:]
    assert len(rows) == len(DESIGNS)
    for i, row in enumerate(rows):
        assert row.endswith(design_label(i)) and "front" in row and "rear" in row


@pytest.mark.parametrize("source", ["paper"])
def test_select_output_says_front_and_rear_per_design(source, capsys):
    """`select` prints each ranked design with its label and names the best one by it."""
    from legrepurpose.analysis.select import select_cli

    assert select_cli(argparse.Namespace(task="pull", force=1.0, speed=0.2, payload=0.0, maps=None,
                                         source=source)) == 0
    out = capsys.readouterr().out
    for i in range(len(DESIGNS)):
        assert design_label(i) in out
    best = next(line for line in out.splitlines() if line.startswith("Best:"))
    assert "front" in best and "rear" in best


def test_figure_panel_titles_are_the_labels():
    """Figs. 6 and 7 title each design's panel with design_label; Fig. 5's title names design 0 by it."""
    import matplotlib.pyplot as plt

    from legrepurpose.analysis.maps import load_paper_maps
    from legrepurpose.figures.panels import all_designs_figure

    fig = all_designs_figure(load_paper_maps(), "velocity_reward", "paper")
    titles = [a.get_title() for a in fig.get_axes() if a.get_title().startswith("δ")]
    assert titles == [design_label(i) for i in range(len(DESIGNS))]
    plt.close(fig)
