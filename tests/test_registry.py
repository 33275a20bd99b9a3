"""A user's controller with a typed YAML block of its own: ``register_controller(name, builder,
config=SomeDataclass)`` and the scenario's ``controllers: {name: {...}}``, checked and read
like the built-in blocks (examples/custom_controller.py is the worked example, in
tests/test_examples.py)."""

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from pydrake.common.yaml import yaml_dump_typed

from sot2_drake.cli import main
from sot2_drake.core.checks import ScenarioError
from sot2_drake.scenario.schema import (
    load_scenario,
    scenario_from_text,
    with_overrides,
    with_text,
)
from sot2_drake.scenario.wiring import build_diagram
from sot2_drake.systems.controllers import CONTROLLERS, register_controller
from sot2_drake.systems.registry import CONTROLLER_CONFIGS, ControllerPorts, Wiring

ROOT = Path(__file__).resolve().parents[1]


@dataclass
class PlainConfig:
    """A user's block without nesting."""

    gain: float = 2.0
    """K."""
    limits: list[float] = field(default_factory=lambda: [1.0])
    """Per joint."""

    def check(self) -> None:
        if self.gain < 0:
            raise ValueError(f"gain must be >= 0, got {self.gain:g}")


@dataclass
class FilterConfig:
    """A block nested in :class:`GainConfig`."""

    cutoff: float = 50.0
    """Hz."""


@dataclass
class GainConfig:
    """A user's block with a nested block."""

    gain: float = 2.0
    """K."""
    filter: FilterConfig = field(default_factory=FilterConfig)
    """Its own keys."""


SEEN: list[object] = []


def build_user_controller(wiring: Wiring) -> ControllerPorts:
    """Records the typed config the builder is given, then builds the ``pid`` baseline."""
    SEEN.append(wiring.controller_config())
    return CONTROLLERS["pid"](wiring)


@pytest.fixture
def registry():
    """``user_gain`` registered with :class:`PlainConfig` for one test; afterwards the registry
    as it was."""
    saved = [(table, dict(table)) for table in (CONTROLLERS, CONTROLLER_CONFIGS)]
    SEEN.clear()
    register_controller("user_gain", build_user_controller, config=PlainConfig)
    yield
    for table, before in saved:
        table.clear()
        table.update(before)


def test_a_block_is_read_typed_against_the_registered_dataclass_and_layers(registry):
    scenario = scenario_from_text(
        "controller: user_gain\ncontrollers: {user_gain: {gain: 5, limits: [1e-4, 3]}}\n"
        "duration: 3\n"
    )
    config = scenario.controller_config("user_gain")
    assert config == PlainConfig(gain=5.0, limits=[1e-4, 3.0])
    assert type(config.gain) is float and scenario.duration == 3.0
    # --variant / study overrides (with_text) merge into the block, as into smc: or fuzzy:
    layered = with_text(scenario, "controllers: {user_gain: {limits: [2]}}", label="variant")
    assert layered.controller_config("user_gain") == PlainConfig(gain=5.0, limits=[2.0])
    assert scenario.controller_config("user_gain") == PlainConfig(gain=5.0, limits=[1e-4, 3.0])
    # a scenario without the block: layering starts from the dataclass's defaults
    bare = with_text(scenario_from_text("controller: user_gain"),
                     "controllers: {user_gain: {gain: 7}}")
    assert bare.controller_config("user_gain") == PlainConfig(gain=7.0)


def test_the_builder_reads_its_block_or_the_defaults_from_the_wiring(registry):
    text = "controller: user_gain\narm: !PaperArmConfig {}\n"
    build_diagram(scenario_from_text(text))
    build_diagram(scenario_from_text(text + "controllers: {user_gain: {gain: 0.5}}\n"))
    assert SEEN == [PlainConfig(), PlainConfig(gain=0.5)]
    assert scenario_from_text(text).controllers == {}  # absent: nothing stored, defaults given


def test_an_unknown_key_in_a_block_names_the_key_and_the_block(registry, tmp_path, capsys):
    with pytest.raises(ScenarioError, match=r"<scenario>: controllers\.user_gain\.gian: unknown "
                                            r"key; expected one of gain, limits"):
        scenario_from_text("controller: user_gain\ncontrollers: {user_gain: {gian: 5}}")
    with pytest.raises(ScenarioError, match=r"controllers\.user_gain\.gain: expected a number"):
        scenario_from_text("controllers: {user_gain: {gain: [5]}}")
    with pytest.raises(ScenarioError, match=r"controllers: expected a mapping"):
        scenario_from_text("controllers: [user_gain]")
    with pytest.raises(ScenarioError, match=r"\(variant\): controllers\.user_gain\.gian: unknown"):
        with_text(scenario_from_text("controller: user_gain"),
                  "controllers: {user_gain: {gian: 5}}", label="variant")
    path = tmp_path / "user.yaml"
    path.write_text("controller: user_gain\ncontrollers:\n  user_gain: {gain: 1, gian: 5}\n")
    with pytest.raises(ScenarioError, match=rf"{path}: controllers\.user_gain\.gian: unknown"):
        load_scenario(path)
    # the command line, in a process that registered the controller: exit 2, the key named
    assert main(["run", str(path)]) == 2
    assert "controllers.user_gain.gian: unknown key" in capsys.readouterr().err


def test_a_block_of_a_controller_without_a_config_is_a_clear_error(registry):
    with pytest.raises(ScenarioError, match=r"controllers\.nobody: no controller 'nobody' is "
                                            r"registered with a config .*register_controller"
                                            r".* controllers with one: user_gain"):
        scenario_from_text("controllers: {nobody: {gain: 1}}")
    with pytest.raises(ScenarioError, match=r"controllers\.smc: controller 'smc' was registered "
                                            r"without a config.* the top-level smc: block"):
        scenario_from_text("controllers: {smc: {surface_gain: [5.0]}}")
    with pytest.raises(ValueError, match=r"controllers\.smc: controller 'smc' was registered "
                                         r"without a config"):
        scenario_from_text("controller: smc").controller_config("smc")


def test_a_block_is_validated_with_its_check_and_its_type(registry):
    with pytest.raises(ScenarioError, match=r"controllers\.user_gain: gain must be >= 0, got -1"):
        scenario_from_text("controllers: {user_gain: {gain: -1}}")
    scenario = scenario_from_text("controller: user_gain")
    wrong = dataclasses.replace(scenario, controllers={"user_gain": {"gain": 1.0}})
    with pytest.raises(ScenarioError, match=r"controllers\.user_gain: expected a PlainConfig, "
                                            r"got dict"):
        with_overrides(wrong, seed=1)
    right = dataclasses.replace(scenario, controllers={"user_gain": PlainConfig(gain=3.0)})
    assert with_overrides(right, seed=1).controller_config("user_gain").gain == 3.0


def test_registering_a_config_checks_that_yaml_can_fill_it(registry):
    @dataclass
    class Required:
        gain: float

    @dataclass
    class Postponed:
        gain: "float" = 1.0

    @dataclass
    class Outer:
        inner: PlainConfig = field(default_factory=PlainConfig)
        broken: list[Postponed] = field(default_factory=list)

    for bad, message in [
        (PlainConfig(), "must be a dataclass type"),
        (dict, "must be a dataclass type"),
        ("PlainConfig", "must be a dataclass type"),
        (Required, "every field needs a default"),
        (Postponed, r"Postponed\.gain is annotated with the string 'float'"),
        (Outer, r"Postponed\.gain is annotated with the string"),
    ]:
        with pytest.raises(ValueError, match=message):
            register_controller("bad_one", build_user_controller, config=bad)
        assert "bad_one" not in CONTROLLERS and "bad_one" not in CONTROLLER_CONFIGS
    register_controller("nested", build_user_controller, config=GainConfig)
    scenario = scenario_from_text("controllers: {nested: {filter: {cutoff: 10}}}")
    assert scenario.controller_config("nested").filter == FilterConfig(cutoff=10.0)
    with pytest.raises(ScenarioError, match=r"controllers\.nested\.filter\.cutof: unknown key"):
        scenario_from_text("controllers: {nested: {filter: {cutof: 10}}}")
    # replacing a controller without a config drops its block
    register_controller("user_gain", build_user_controller, replace=True)
    assert "user_gain" not in CONTROLLER_CONFIGS
    with pytest.raises(ScenarioError, match=r"'user_gain' was registered without a config"):
        scenario_from_text("controllers: {user_gain: {gain: 1}}")


def test_the_rest_of_a_scenario_with_blocks_loads_as_it_does_without(registry):
    """With ``controllers:`` present the other keys go through YAML once more: every scenario
    of the repository loads to the same thing with a block added."""
    paths = sorted(p for p in (ROOT / "diagrams").rglob("*.yaml")
                   if p.parent.name != "family")  # a family file generates scenarios
    assert len(paths) > 10
    for path in paths:
        text = path.read_text()
        plain = scenario_from_text(text, source=str(path))
        blocked = scenario_from_text(text + "\ncontrollers: {user_gain: {gain: 4}}\n",
                                     source=str(path))
        assert blocked.controller_config("user_gain") == PlainConfig(gain=4.0)
        assert yaml_dump_typed(dataclasses.replace(blocked, controllers={})) == yaml_dump_typed(
            plain), path
