"""The run configs (legrepurpose.config): each field declared once, with a docstring and its allowed range or
choices; their JSON form round-trips and upgrades older forms; the command line's flags are generated from the
declarations and parse to the same config."""

from __future__ import annotations

import dataclasses
import json
import typing
from pathlib import Path

import pytest

from legrepurpose import cli, config
from legrepurpose.argcheck import config_overrides
from legrepurpose.config import (
    CONFIG_VERSION,
    PRESETS,
    RUN_CONFIGS,
    TRAIN_FLAGS,
    EnvConfig,
    EvalConfig,
    SimConfig,
    TrainConfig,
    WarmStartConfig,
    from_dict,
    to_dict,
    with_overrides,
)
from legrepurpose.fields import field_choices, owner_name
from legrepurpose.hardware.link import LinkConfig
from legrepurpose.hardware.virtual_config import Faults, VirtualRobotConfig

REPO = Path(__file__).resolve().parents[2]
DECLARED = (*RUN_CONFIGS, LinkConfig, VirtualRobotConfig, Faults)
"""Every config declared with `fields.param`: the run configs and the hardware's (link, virtual robot)."""
RANGED = [(cls, f) for cls in DECLARED for f in dataclasses.fields(cls)
          if f.metadata.get("high") is not None or f.metadata.get("low") is not None]
"""Every field with a declared bound."""
CHOICES = [(cls, f) for cls in DECLARED for f in dataclasses.fields(cls) if f.metadata.get("choices")]
"""Every field with declared choices."""
REQUIRED = {LinkConfig: {"url": "loop://"}}
"""The values of fields without a default."""


def _default(cls):
    """The config with its defaults (and REQUIRED values)."""
    return cls(**REQUIRED.get(cls, {}))


def _id(case) -> str:
    return f"{case[0].__name__}.{case[1].name}"


@pytest.mark.parametrize("cls", DECLARED, ids=lambda c: c.__name__)
def test_every_field_is_declared_with_a_docstring(cls):
    """Declaration: every field of every run config carries its docstring in its metadata (the flag help reads it)."""
    for f in dataclasses.fields(cls):
        assert f.metadata.get("doc", "").strip(), f"{cls.__name__}.{f.name} has no docstring"


@pytest.mark.parametrize("cfg", [cls() for cls in RUN_CONFIGS] + [p() for p in PRESETS.values()]
                         + [SimConfig.for_floor("height_field"), dataclasses.replace(
                             EnvConfig(), randomization=config.Randomization.none())],
                         ids=lambda c: type(c).__name__)
def test_every_config_round_trips_through_its_json_form(cfg):
    """JSON form: to_dict writes the current version first; from_dict of its JSON text (tuples become lists there)
    gives back an equal config, nested configs included."""
    d = json.loads(json.dumps(to_dict(cfg)))
    assert next(iter(d)) == "version" and d["version"] == CONFIG_VERSION
    assert from_dict(type(cfg), d) == cfg


def test_a_version_0_train_config_upgrades_as_it_ran():
    """Migration 0 -> 1: a run config without a version gets torch's Adam epsilon if it lacks one, its top-level
    robots_per_client becomes the env's (the trainer used the train field), and a sim section without a floor is
    the height field with PyBullet's contacts; a current config keeps all of its values."""
    old = {k: v for k, v in to_dict(config.smoke()).items() if k != "version"}
    del old["adam_eps"]
    old["robots_per_client"] = 8
    old["env"] = {**old["env"], "robots_per_client": 16}
    for key in ("floor", "contact_breaking_threshold", "contact_erp"):
        del old["env"]["sim"][key]
    cfg = from_dict(TrainConfig, old)
    assert cfg.adam_eps == 1e-8 and cfg.env.robots_per_client == 8
    assert (cfg.env.sim.floor, cfg.env.sim.contact_breaking_threshold, cfg.env.sim.contact_erp) == (
        "height_field", 0.02, 0.08)
    assert from_dict(TrainConfig, to_dict(config.smoke())) == config.smoke()


@pytest.mark.parametrize("run", ["results/policy/run", "results/training_runs/laptop_entropy0.001_75min"])
def test_the_checkouts_run_folders_still_read(run):
    """Compatibility: the run configs kept under results/ (version 0, or 1 once a resume rewrote them) read, with the
    robots per client the trainer used and the floor they trained on, and write back as the current version of the
    same config."""
    path = REPO / run / "config.json"
    if not path.is_file():
        pytest.skip("not a checkout with results/")
    d = json.loads(path.read_text())
    cfg = from_dict(TrainConfig, d)
    used = d["robots_per_client"] if "version" not in d else d["env"]["robots_per_client"]
    assert cfg.env.robots_per_client == used
    assert cfg.env.sim.floor == d["env"]["sim"].get("floor", "height_field")
    assert cfg.adam_eps == d.get("adam_eps", 1e-8) and cfg.lr == d["lr"]
    assert from_dict(TrainConfig, to_dict(cfg)) == cfg


def test_an_unknown_version_or_field_is_refused():
    """JSON form: a version this code does not know, or a field no config declares, is refused naming it."""
    with pytest.raises(ValueError, match="version 7"):
        from_dict(TrainConfig, {"version": 7})
    with pytest.raises(ValueError, match="'learning_rate'"):
        from_dict(TrainConfig, {"version": CONFIG_VERSION, "learning_rate": 0.1})


@pytest.mark.parametrize("case", RANGED, ids=_id)
def test_every_declared_range_is_enforced(case):
    """Validation: a value beyond a field's declared high (or below its low) is refused at construction with the
    config, the field and the allowed range named; the bound itself is accepted."""
    cls, f = case
    low, high = f.metadata.get("low"), f.metadata.get("high")
    is_int = typing.get_type_hints(cls)[f.name] is int
    beyond = [] if high is None else [high + 1 if is_int else high + max(1.0, abs(high))]
    beyond += [] if low is None else [low - 1 if is_int else low - max(1.0, abs(low))]
    for value in beyond:
        with pytest.raises(ValueError, match=rf"{owner_name(cls)}: field '{f.name}' = .* outside the allowed "
                                             r"range \["):
            dataclasses.replace(_default(cls), **{f.name: value})
    for bound in (low, high):
        if bound is None:
            continue
        if (cls.__name__, f.name, bound) in TIED_BOUNDS:
            with pytest.raises(ValueError, match="outside the allowed range|must be in"):
                dataclasses.replace(_default(cls), **{f.name: bound})
        else:
            assert getattr(dataclasses.replace(_default(cls), **{f.name: bound}), f.name) == bound


TIED_BOUNDS = {("SimConfig", "robot_spacing_m", 0.5), ("SimConfig", "floor_cell_m", 50.0),
               ("SimConfig", "floor_size_m", 100.0),
               ("CurriculumConfig", "smoothing", 0.0), ("EnvConfig", "action_bound", 0.0)}
"""Declared bounds that a rule tying the field to another (or an open end) refuses with the defaults: spacing at
least the floor's side (4 m; a 100 m floor then needs more than the 6 m), cells at most half of it, smoothing in
(0, 1], the action bound in (0, 3]."""


@pytest.mark.parametrize("value", [0.0, -1.0, 4.0, float("nan")])
def test_an_action_bound_outside_0_to_3_is_refused_naming_the_field_and_range(value):
    """Validation: EnvConfig.action_bound must lie in (0, 3]: 0, a negative, 4 and NaN are refused naming the field
    and the range; 3 and a small positive bound are accepted."""
    with pytest.raises(ValueError, match=r"env config: field 'action_bound' = .* is outside the allowed range "
                                         r"[\[(]0(\.0)?, 3(\.0)?\]"):
        EnvConfig(action_bound=value)
    assert EnvConfig(action_bound=3.0).action_bound == 3.0 and EnvConfig(action_bound=0.01).action_bound == 0.01


def test_a_config_written_before_the_action_bound_reads_with_bound_1():
    """Compatibility: a train config (of either version) whose env section has no action_bound, as every run's
    before the field existed, reads with 1.0, the clip those runs trained with."""
    for keep_version in (True, False):
        old = to_dict(config.smoke())
        del old["env"]["action_bound"]
        if not keep_version:
            del old["version"]
        assert from_dict(TrainConfig, old).env.action_bound == 1.0
    assert from_dict(EnvConfig, {"gait_clock_hz": 6.0}).action_bound == 1.0


@pytest.mark.parametrize("case", CHOICES, ids=_id)
def test_every_declared_choice_is_enforced(case):
    """Validation: a value outside a field's declared choices is refused naming the field and the choices."""
    cls, f = case
    with pytest.raises(ValueError, match=rf"field '{f.name}' is 'nonsense'; allowed: "):
        dataclasses.replace(_default(cls), **{f.name: "nonsense"})


def test_whole_number_fields_refuse_fractions():
    """Validation: an integer field given a fraction is refused naming the field."""
    with pytest.raises(ValueError, match="field 'substeps' = 2.5 must be a whole number"):
        SimConfig(substeps=2.5)


def test_the_floor_choices_are_the_floor_models():
    """One home for the floors: SimConfig.floor's choices are the simulation's floor models, each with its contact
    settings."""
    from legrepurpose.sim.floors import FLOOR_MODELS

    assert field_choices(SimConfig, "floor") == tuple(FLOOR_MODELS) == tuple(config.FLOOR_CONTACTS)


def _other_value(cls, path: str):
    """A valid value of the field at `path` other than its default, and its command-line text."""
    owner, f = config.field_at(cls, path)
    kind, meta = typing.get_type_hints(owner)[f.name], f.metadata
    if meta.get("choices"):
        value = next(c for c in reversed(meta["choices"]) if c != f.default)
    elif kind is str:
        value = "actor.pt"
    else:
        low = meta.get("low") if meta.get("low") is not None else 0
        high = meta.get("high") if meta.get("high") is not None else low + 10
        value = low + 1 if kind is int else (low + min(high, low + 10)) / 2
        value = value if value != f.default else (low + 2 if kind is int else value / 2)
    return value, str(value)


def _flag(path: str) -> str:
    return "--" + path.rsplit(".", 1)[-1].replace("_", "-")


def _parse(argv: list[str]):
    return cli.build_parser().parse_args(argv)


def test_train_flags_exist_for_every_overridable_field_and_parse_to_the_same_config():
    """Generated flags: `train` has one flag per TRAIN_FLAGS field, with the field's docstring as help; giving each
    a non-default value gives the preset with those values (each alone, and all together), and no flag given
    leaves the preset as it is."""
    sub = next(a for a in cli.build_parser()._actions if a.dest == "command")
    actions = {a.dest: a for a in sub.choices["train"]._actions}
    values = {}
    for path in TRAIN_FLAGS:
        assert path in actions and _flag(path) in actions[path].option_strings
        owner, f = config.field_at(TrainConfig, path)
        assert " ".join(f.metadata["doc"].split())[:40] in actions[path].help
        values[path], text = _other_value(TrainConfig, path)
        args = _parse(["train", "--preset", "smoke", _flag(path), text])
        assert config_overrides(args, TRAIN_FLAGS) == {path: values[path]}
    argv = ["train", "--preset", "smoke"]
    argv += [x for p in TRAIN_FLAGS for x in (_flag(p), _other_value(TrainConfig, p)[1])]
    expected = dataclasses.replace(
        config.smoke(), **{p: v for p, v in values.items() if "." not in p},
        env=dataclasses.replace(config.smoke().env, gait_clock_hz=values["env.gait_clock_hz"],
                                action_bound=values["env.action_bound"]))
    assert with_overrides(config.smoke(), config_overrides(_parse(argv), TRAIN_FLAGS)) == expected
    assert config_overrides(_parse(["train", "--preset", "smoke"]), TRAIN_FLAGS) == {}


@pytest.mark.parametrize("command, cls, paths", [
    ("warmstart", WarmStartConfig, [f.name for f in dataclasses.fields(WarmStartConfig)]),
    ("evaluate", EvalConfig, ["trials", "cells", "cot_gate", "power_sampling", "seconds", "batch_robots", "seed"]),
])
def test_warmstart_and_evaluate_flags_parse_to_the_same_config(command, cls, paths, tmp_path):
    """Generated flags: `warmstart` has a flag per WarmStartConfig field and `evaluate` per sweep setting; each
    given a non-default value parses to the config with that value; none given is the default config."""
    base = {"warmstart": ["warmstart", "--out", str(tmp_path)],
            "evaluate": ["evaluate", "--policy", "zero", "--out", str(tmp_path)]}[command]
    for path in paths:
        value, text = _other_value(cls, path)
        if path == "seconds":
            value, text = 1.5, "1.5"
        args = _parse([*base, _flag(path), text])
        assert config_overrides(args, paths) == {path: value}
    assert config_overrides(_parse(base), paths) == {}
    if command == "evaluate":
        from legrepurpose.cli.evaluate import EVAL_FLAGS, eval_config

        assert tuple(paths) == EVAL_FLAGS
        assert eval_config(_parse(base)) == EvalConfig()
        assert eval_config(_parse([*base, "--seconds", "1.5"])) == EvalConfig(seconds=1.5, settle_seconds=0.75)


def test_a_flag_out_of_range_is_one_line_naming_the_field(capsys):
    """Generated flags: a value outside the field's range answers with one line naming the field and the range
    (exit 2), before any run folder or torch import."""
    assert cli.main(["train", "--preset", "smoke", "--run-dir", "/nonexistent/never", "--gait-clock-hz", "11"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and "field 'gait_clock_hz' = 11.0 is outside the allowed range [0.0, 10.0]" in err[0]
