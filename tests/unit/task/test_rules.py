"""Domain rules declared once: the unlock threshold, the task input ranges and the design argument."""

import argparse

import pytest

from legrepurpose.config import CurriculumConfig, TaskRanges
from legrepurpose.robot.design import DESIGNS
from legrepurpose.task import limits, rewards


def test_unlock_threshold_is_read_from_one_place():
    """The curriculum's default, the start-cell report and the training figure all use limits.UNLOCK_THRESHOLD_RV,
    the study's 2 exp(-25 (0.1^2 + 0.1^2)) = 1.2131 printed as 1.21."""
    from legrepurpose.analysis import report
    from legrepurpose.figures import training

    assert limits.UNLOCK_THRESHOLD_RV == pytest.approx(float(rewards.velocity_reward(0.1, 0.1, 0.0, 0.0)), abs=0.005)
    assert CurriculumConfig().threshold_rv is limits.UNLOCK_THRESHOLD_RV
    assert report.UNLOCK_THRESHOLD_RV is limits.UNLOCK_THRESHOLD_RV
    assert training.UNLOCK_THRESHOLD_RV is limits.UNLOCK_THRESHOLD_RV
    assert not hasattr(report, "UNLOCK_THRESHOLD") and not hasattr(training, "UNLOCK_THRESHOLD")


def test_task_input_ranges_are_read_from_one_place():
    """The reset's sampling box, the curriculum's command range, the selection's trained speed and the force grid
    edge are limits.INPUT_LIMITS."""
    from legrepurpose.analysis import maps, select

    lim = limits.INPUT_LIMITS
    ranges = TaskRanges()
    assert ranges.force_box == (lim["px"], lim["pz"], lim["fx"], lim["fz"])
    assert (ranges.vx_max_m_per_s, ranges.wz_max_rad_per_s) == (lim["vx"], lim["wz"])
    cfg = CurriculumConfig()
    assert (cfg.vx_max_m_per_s, cfg.wz_max_rad_per_s) == (lim["vx"], lim["wz"])
    assert select.MAX_TRAINED_SPEED_M_PER_S == lim["vx"]
    assert maps.F_LIMIT_N == lim["fx"] == lim["fz"] == cfg.force_high[2] == -cfg.force_low[3]


@pytest.mark.parametrize("name", ["vx", "wz", "px", "pz", "fx", "fz"])
def test_rollout_and_hardware_checks_take_the_declared_range(name):
    """Each task input is accepted at its declared limit and refused just beyond it, naming the field and range,
    by the rollout's inputs and (for vx, wz, fx, fz) the hardware trial's check."""
    from legrepurpose.analysis.rollout import RolloutInputs
    from legrepurpose.hardware.deploy import check_task_input

    hi = limits.INPUT_LIMITS[name]
    RolloutInputs(**{name: -hi}).validate()
    with pytest.raises(ValueError, match=rf"--{name} = .* \[{-hi}, {hi}\]"):
        RolloutInputs(**{name: hi * 1.01}).validate()
    check_task_input(name, hi)
    with pytest.raises(ValueError, match=rf"{name} must be in \[{-hi:g}, {hi:g}\] {limits.INPUT_UNITS[name]}"):
        check_task_input(name, -hi * 1.01)


def test_design_parser_takes_an_index_or_a_name_and_all_only_where_allowed():
    """`argcheck.parse_design` turns an index or a name into the index; 'all' only where the command allows it."""
    from legrepurpose.argcheck import design_index, design_or_all, parse_design

    assert parse_design("3") == 3 and parse_design(" 14 ") == 14
    assert parse_design(DESIGNS[5].name) == 5 and design_index(DESIGNS[5].name) == 5
    assert design_or_all("all") == "all" and design_or_all("0") == 0
    with pytest.raises(ValueError, match="'all'"):
        parse_design("all")
    with pytest.raises(argparse.ArgumentTypeError):
        design_index("all")


@pytest.mark.parametrize("text", ["15", "-1", "99"])
def test_design_parser_refuses_out_of_range_naming_the_range(text):
    """An index outside [0, 14] is refused with the range named, by the function and both argparse types."""
    from legrepurpose.argcheck import design_index, design_or_all, parse_design

    with pytest.raises(ValueError, match=r"outside the allowed range \[0, 14\]"):
        parse_design(text)
    for parse in (design_index, design_or_all):
        with pytest.raises(argparse.ArgumentTypeError, match=r"outside the allowed range \[0, 14\]"):
            parse(text)


def test_design_parser_refuses_an_unknown_name_listing_the_names():
    """An unknown name is refused with the index range and the names."""
    from legrepurpose.argcheck import parse_design

    with pytest.raises(ValueError, match=r"\[0, 14\].*" + DESIGNS[0].name):
        parse_design("no_such_design")


@pytest.mark.parametrize("command", [["urdf", "--out", "x"], ["render", "--out", "x.png"], ["physics-check"],
                                     ["rollout"], ["evaluate", "--policy", "zero", "--out", "x", "--designs"],
                                     ["virtual-robot"], ["log", "--port", "loop://", "--policy", "zero", "--out", "x"],
                                     ["experiment", "--policy", "zero", "--out", "x"]])
def test_every_command_parses_designs_with_the_one_parser(command, capsys):
    """Every command's design option is `argcheck.design_index` (or `design_or_all` for urdf): a name becomes its
    index and 16 is refused naming [0, 14]."""
    from legrepurpose import cli

    parser = cli.build_parser()
    option = "--designs" if "--designs" in command else "--design"
    base = [c for c in command if c != "--designs"]
    args = parser.parse_args([*base, option, DESIGNS[7].name])
    assert (args.designs if option == "--designs" else args.design) in (7, [7])
    with pytest.raises(SystemExit):
        parser.parse_args([*base, option, "16"])
    assert "outside the allowed range [0, 14]" in capsys.readouterr().err


def test_write_table_round_trips_through_read_table_plain_and_compressed(tmp_path):
    """`tables.write_table` writes the header in the given order and the rows (missing keys empty), plain or
    gzip-compressed, and `read_table` reads back the same strings; no temporary file is left behind."""
    from legrepurpose.tables import read_table, write_table

    rows = [{"b": 1, "a": "x"}, {"a": "y"}]
    for name in ("t.csv", "t.csv.gz"):
        path = write_table(tmp_path / name, rows, ["a", "b"])
        assert read_table(path) == [{"a": "x", "b": "1"}, {"a": "y", "b": ""}]
    assert (tmp_path / "t.csv").read_text().splitlines()[0] == "a,b"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.csv", "t.csv.gz"]
    with pytest.raises(ValueError):
        write_table(tmp_path / "u.csv", [{"c": 1}], ["a"])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.csv", "t.csv.gz"]
