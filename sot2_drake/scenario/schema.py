"""The scenario schema: dataclasses loaded from YAML with Drake's ``yaml_load_typed``.

A scenario file is read by :func:`load_scenario`; every key is checked against the schema first,
so a misspelt key is an error that names its path, and :func:`validate_scenario` checks values
(sizes, ranges, periods) before anything is built. The wiring is in
:mod:`sot2_drake.scenario.wiring`.
"""

import dataclasses
import math
import re
import typing
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml
from pydrake.common.yaml import yaml_dump, yaml_load_data, yaml_load_typed
from pydrake.systems.analysis import SimulatorConfig

from sot2_drake.core.checks import (
    ScenarioError,
    integer_at_least,
    nonnegative_scalar,
    positive_scalar,
)
from sot2_drake.scenario.controller_config import (
    AdaptiveConfig,
    ControllerModelConfig,
    DriverConfig,
    IdcConfig,
    PidConfig,
    SmcConfig,
    SmcIConfig,
)
from sot2_drake.scenario.fuzzy_config import FuzzyConfig
from sot2_drake.scenario.plant_config import (
    AnyReferenceConfig,
    ArmConfig,
    DisturbancesConfig,
    InitialStateConfig,
    LoggingConfig,
    MetricsConfig,
    PaperArmConfig,
    PlantUncertaintyConfig,
    ReferenceConfig,
    default_simulator_config,
)
from sot2_drake.systems.controllers import CONTROLLERS
from sot2_drake.systems.disturbances import (
    check_range,
)
from sot2_drake.systems.registry import CONTROLLER_CONFIGS

# --------------------------------------------------------------------------------------------
# Schema


@dataclass
class Scenario:
    """One experiment: the arm, the reference, the controller, the run."""

    name: str = ""
    """Names the diagram and the run's results; empty: the file's stem (diagram ``sot2_drake``)."""
    description: str = ""
    """Free text: what the scenario tests (not read by the code)."""
    arm: ArmConfig = field(default_factory=PaperArmConfig)
    """The simulated arm, one of the tagged blocks; an untagged mapping is ``!PaperArmConfig``."""
    plant_time_step: float = 0.0
    """0 for a continuous plant (integrated by ``simulator``), > 0 for Drake's discrete plant."""
    friction_smoothing: float = 0.0
    """ε of the simulated friction λ tanh(q̇/ε); 0 means the exact sign of (18)."""
    reference: AnyReferenceConfig = field(default_factory=ReferenceConfig)
    """The sinusoid (untagged, or ``!ReferenceConfig``) or ``!MinimumJerkConfig``."""
    initial_state: InitialStateConfig = field(default_factory=InitialStateConfig)
    """The arm's state at t = 0."""
    controller: str = "smc"
    """The controller's registered name (smc, smc_i, t1, t2, idc, pid, adaptive, or your own)."""
    control_period: float = 0.001
    """h (s, > 0): every controller's update period, the noise samples' and the loggers'."""
    controller_model: ControllerModelConfig = field(default_factory=ControllerModelConfig)
    """What every model-based controller believes about the arm."""
    driver: DriverConfig = field(default_factory=DriverConfig)
    """What the arm's driver does with each command (gravity compensation, a torque-rate
    limit), as a real torque-controlled arm's does."""
    smc: SmcConfig = field(default_factory=SmcConfig)
    """The sliding-mode controller's gains Λ, P (Section 3.1)."""
    smc_i: SmcIConfig = field(default_factory=SmcIConfig)
    """The ``smc_i`` baseline: the SMC plus a discrete integral."""
    idc: IdcConfig = field(default_factory=IdcConfig)
    """The ``idc`` baseline: Drake's InverseDynamicsController with integral action."""
    pid: PidConfig = field(default_factory=PidConfig)
    """The ``pid`` baseline: Drake's PidController plus gravity compensation."""
    adaptive: AdaptiveConfig = field(default_factory=AdaptiveConfig)
    """The ``adaptive`` baseline: Slotine–Li adaptive control."""
    fuzzy: FuzzyConfig = field(default_factory=FuzzyConfig)
    """The fuzzy compensator of ``t1`` and ``t2`` (eqs. (27)-(38)); unset keys from its preset."""
    controllers: dict[str, typing.Any] = field(default_factory=dict)
    """The blocks of controllers registered with a config (``register_controller(NAME,
    builder, config=SomeDataclass)``), by name: ``controllers: {NAME: {key: value}}``, each
    read against its controller's dataclass; a controller without a block gets its defaults."""
    disturbances: DisturbancesConfig = field(default_factory=DisturbancesConfig)
    """The paper's disturbances of §5 (docs/equations.md, 'The experiments'); all off by default."""
    plant_uncertainty: PlantUncertaintyConfig = field(default_factory=PlantUncertaintyConfig)
    """A tip payload and viscous friction on the simulated arm only (no controller knows)."""
    duration: float = 20.0
    """Simulated time (s, > 0)."""
    seed: int = 0
    """Seed (>= 0) of every random source (``diagram.SetRandomContext``)."""
    metrics: MetricsConfig = field(default_factory=MetricsConfig)
    """How the logged error is summarised (the RMSE windows, divergence)."""
    logging: LoggingConfig = field(default_factory=LoggingConfig)
    """How often the loggers sample, and the optional logs."""
    simulator: SimulatorConfig = field(default_factory=default_simulator_config)
    """Drake's SimulatorConfig; default RK3 with a fixed 1 ms step (no error control)."""

    source: str = field(default="", metadata={"yaml": False})
    """The file the scenario came from (not a YAML key); paths resolve relative to it."""

    @property
    def base_directory(self) -> Path:
        return Path(self.source).parent if self.source else Path.cwd()

    def controller_config(self, name: str) -> typing.Any:
        """The typed config of controller ``name``: its block under ``controllers:``, or the
        defaults of the dataclass it was registered with when this scenario has none. Raises
        ``ValueError`` if ``name`` was not registered with a config."""
        schema = CONTROLLER_CONFIGS.get(name)
        if schema is None:
            raise ValueError(f"controllers.{name}: {_no_config(name)}")
        block = self.controllers.get(name)
        return block if block is not None else schema()


# --------------------------------------------------------------------------------------------
# Loading


def load_scenario(path: str | Path) -> Scenario:
    """Reads and checks a scenario YAML file; raises :class:`ScenarioError` naming the problem."""
    return scenario_from_text(read_text_file(path, "scenario"), source=str(path))


def read_text_file(path: str | Path, what: str) -> str:
    """The text of the file at ``path``; :class:`ScenarioError` naming it (as a ``what`` file)
    when there is none."""
    path = Path(path)
    if not path.is_file():
        raise ScenarioError(f"{path}: {what} file not found")
    return path.read_text()


def yaml_data(text: str, label: str) -> typing.Any:
    """``text`` parsed as YAML data; :class:`ScenarioError` naming ``label`` when it is not."""
    try:
        return yaml_load_data(text)
    except Exception as error:
        raise ScenarioError(f"{label}: not valid YAML: {first_line(error)}") from None


def scenario_from_text(text: str, source: str = "") -> Scenario:
    """Parses and checks scenario YAML text; ``source`` names it in errors and anchors paths."""
    label = source or "<scenario>"
    raw = yaml_data(text, label)
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise ScenarioError(f"{label}: expected a mapping of scenario keys at the top level")
    check_duplicate_keys(text, label)
    if "family" in raw:
        raise ScenarioError(
            f"{label}: a family file (its family: block generates scenarios), not a scenario: "
            "run it with sot2-drake suite --family FILE, or write its members as scenario "
            "files with sot2-drake family FILE --write DIR"
        )
    check_keys(raw, Scenario, "", label)
    scenario = _load_typed(text, raw, label) if raw else Scenario()
    scenario.source = source
    validate_scenario(scenario)
    return scenario


def check_duplicate_keys(text: str, source: str) -> None:
    """Raises :class:`ScenarioError` naming the key and both lines when a mapping of the YAML
    ``text`` has the same key twice (YAML forbids it; the loaders keep the last one silently).
    Text that does not parse is left to the loader's own error."""
    try:
        root = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError:
        return
    pending: list[tuple[yaml.Node | None, str]] = [(root, "")]
    seen: set[int] = set()  # an alias is the node it names: visit it once
    while pending:
        node, where = pending.pop()
        if node is None or id(node) in seen:
            continue
        seen.add(id(node))
        if isinstance(node, yaml.SequenceNode):
            pending += [(item, f"{where}[{i}]") for i, item in enumerate(node.value)]
        elif isinstance(node, yaml.MappingNode):
            first: dict[str, int] = {}
            for key, value in node.value:
                if key.tag == "tag:yaml.org,2002:merge" or not isinstance(key, yaml.ScalarNode):
                    pending.append((value, where))
                    continue
                line = key.start_mark.line + 1
                if key.value in first:
                    raise ScenarioError(
                        f"{source}: line {line}: duplicate key {_join(where, key.value)} "
                        f"(first at line {first[key.value]}); each key may appear once"
                    )
                first[key.value] = line
                pending.append((value, _join(where, key.value)))


def first_line(error: BaseException) -> str:
    text = str(error).strip()
    return text.splitlines()[0] if text else type(error).__name__


def _yaml_fields(schema: type) -> dict[str, typing.Any]:
    hints = typing.get_type_hints(schema)
    return {
        f.name: hints[f.name]
        for f in dataclasses.fields(schema)
        if f.metadata.get("yaml", True)
    }


MOVED_KEYS = {
    "smc.model_mass_scale": "controller_model.mass_scale",
    "smc.model_friction": "controller_model.coulomb_friction",
    "smc.friction_smoothing": "controller_model.friction_smoothing",
}
"""Keys that moved: their old spelling is an error that names the new one."""


LeafCheck = typing.Callable[[typing.Any, typing.Any, str, str], bool]
"""``leaf(raw, schema, label, source)``: a caller's own check of one node (e.g. a study's
scalar values); True when it handled the node (raising ScenarioError if it is wrong)."""


def check_keys(raw: typing.Any, schema: typing.Any, where: str, source: str,
               leaf: LeafCheck | None = None) -> None:
    """Checks a raw YAML tree against a schema: unknown keys, wrong tags, lists vs scalars,
    mappings; ``leaf`` first gets every node (see :data:`LeafCheck`)."""
    label = where or "the top level"
    if leaf is not None and leaf(raw, schema, label, source):
        return
    origin = typing.get_origin(schema)
    if origin in (typing.Union, getattr(__import__("types"), "UnionType", None)):
        options = typing.get_args(schema)
        if raw is None and type(None) in options:
            return
        tag = raw.get("_tag") if isinstance(raw, dict) else None
        names = [option.__name__ for option in options]
        if tag is None:
            chosen = options[0]
        else:
            matches = [option for option in options if f"!{option.__name__}" == tag]
            if not matches:
                raise ScenarioError(
                    f"{source}: {label}: unknown type {tag}; expected one of "
                    + ", ".join(f"!{name}" for name in names)
                )
            chosen = matches[0]
        check_keys(raw, chosen, where, source, leaf)
        return
    if origin is list:
        if not isinstance(raw, list):
            raise ScenarioError(
                f"{source}: {label}: expected a list (e.g. [{raw!r}]), got {raw!r}"
            )
        (item_type,) = typing.get_args(schema) or (typing.Any,)
        for index, item in enumerate(raw):
            check_keys(item, item_type, f"{where}[{index}]", source, leaf)
        return
    if origin is dict:
        if not isinstance(raw, dict):
            raise ScenarioError(f"{source}: {label}: expected a mapping, got {raw!r}")
        _, item_type = typing.get_args(schema) or (str, typing.Any)
        for key, item in raw.items():
            check_keys(item, item_type, _join(where, str(key)), source, leaf)
        return
    if dataclasses.is_dataclass(schema):
        if not isinstance(raw, dict):
            raise ScenarioError(f"{source}: {label}: expected a mapping, got {raw!r}")
        fields = _yaml_fields(schema)
        for key, value in raw.items():
            if key == "_tag":
                continue
            if _join(where, key) in MOVED_KEYS:
                raise ScenarioError(
                    f"{source}: {_join(where, key)}: this key moved to "
                    f"{MOVED_KEYS[_join(where, key)]} (what every controller's model believes)"
                )
            if key not in fields:
                raise ScenarioError(
                    f"{source}: {_join(where, key)}: unknown key; expected one of "
                    + ", ".join(sorted(fields))
                )
            check_keys(value, fields[key], _join(where, key), source, leaf)
        return
    if schema in (float, int) and (isinstance(raw, bool) or not _is_number(raw)):
        raise ScenarioError(f"{source}: {label}: expected a number, got {raw!r}")
    if schema is str and not isinstance(raw, str):
        raise ScenarioError(f"{source}: {label}: expected a string, got {raw!r}")
    if schema is bool and not isinstance(raw, bool):
        raise ScenarioError(f"{source}: {label}: expected true or false, got {raw!r}")


def _is_number(raw: typing.Any) -> bool:
    """YAML 1.1 reads ``1e-4`` (no dot) as a string; Drake's loader converts it, so do we."""
    if isinstance(raw, int | float):
        return True
    try:
        float(raw)
    except (TypeError, ValueError):
        return False
    return True


def _join(where: str, key: str) -> str:
    return f"{where}.{key}" if where else key


def validate_scenario(scenario: Scenario) -> None:
    """Checks what can be checked without building the arm (sizes come from the plant later)."""
    source = scenario.source or "<scenario>"
    positive = {
        "control_period": scenario.control_period,
        "duration": scenario.duration,
        "controller_model.mass_scale": scenario.controller_model.mass_scale,
    }
    nonnegative = {
        "plant_time_step": scenario.plant_time_step,
        "friction_smoothing": scenario.friction_smoothing,
        "metrics.transient": scenario.metrics.transient,
        "logging.period": scenario.logging.period,
        "controller_model.friction_smoothing": scenario.controller_model.friction_smoothing,
        "smc.feedback_bandwidth": scenario.smc.feedback_bandwidth,
    }
    try:
        for name, value in positive.items():
            positive_scalar(name, value)
        for name, value in nonnegative.items():
            nonnegative_scalar(name, value)
    except ValueError as error:
        raise ScenarioError(f"{source}: {error}") from None
    check_floats(scenario, source)
    ratio = scenario.logging.period / scenario.control_period  # see scenario.loggers
    if ratio and (round(ratio) < 1 or abs(ratio - round(ratio)) > 1e-9 * ratio):
        raise ScenarioError(f"{source}: logging.period must be a whole number of control periods "
                            f"({scenario.control_period:g} s), got {scenario.logging.period:g}")
    disturbances = scenario.disturbances
    field_name = "disturbances"
    try:
        integer_at_least(
            "command_delay_periods (num_periods)", disturbances.command_delay_periods, 0
        )
        nonnegative_scalar("outage_until", disturbances.outage_until)
        for name in ("base_jitter", "signal_interference"):
            field_name = f"disturbances.{name}"
            noise = getattr(disturbances, name)
            sizes = {len(noise.low), len(noise.high)}
            if len(sizes) == 1 or 1 in sizes:  # other mismatches: per_joint, when built
                check_range(*np.broadcast_arrays(noise.low, noise.high))
    except ValueError as error:
        raise ScenarioError(f"{source}: {field_name}: {error}") from None
    for name in ("reference", "plant_uncertainty", "fuzzy", "logging", "controller_model",
                 "driver"):  # check themselves
        try:
            getattr(scenario, name).check()
        except ValueError as error:
            raise ScenarioError(f"{source}: {name}: {error}") from None
    if scenario.seed < 0:
        raise ScenarioError(f"{source}: seed must be >= 0, got {scenario.seed}")
    _validate_controller_blocks(scenario, source)
    if scenario.controller not in CONTROLLERS:
        raise ScenarioError(
            f"{source}: controller: unknown controller {scenario.controller!r}; expected one of "
            + ", ".join(CONTROLLERS)
        )
    if scenario.metrics.transient >= scenario.duration:
        raise ScenarioError(
            f"{source}: metrics.transient ({scenario.metrics.transient} s) must be shorter than "
            f"duration ({scenario.duration} s)"
        )


MAY_BE_INFINITE: dict[str, str] = {
    "metrics.divergence_bound": "disables the divergence check",
    "fuzzy.weight_limit": "no bound on the weights",
    "smc_i.limit": "no bound on the integral",
    "logging.auto_threshold": "mode auto always logs in full",
}
"""The floats for which ``.inf`` means "none" (what it means); every other float of a scenario
must be finite, and NaN is never a value."""

RANGES: dict[str, str] = {
    "metrics.divergence_bound": "positive",
    "smc.surface_gain": "positive",
    "smc.feedback_gain": "positive",
    "smc_i.gain": "nonnegative",
    "smc_i.limit": "positive",
    "idc.kp": "positive",
    "idc.ki": "nonnegative",
    "idc.kd": "positive",
    "pid.kp": "positive",
    "pid.ki": "nonnegative",
    "pid.kd": "positive",
    "adaptive.adaptation_gain": "nonnegative",
    "adaptive.gain_floor": "nonnegative",
    "adaptive.mass_fraction": "fraction",
    "controller_model.body_mass_scales": "positive",
    "controller_model.coulomb_friction": "nonnegative",
    "controller_model.viscous_friction": "nonnegative",
    "driver.gravity_mass_scale": "positive",
    "driver.torque_rate_limit": "positive",
    "simulator.max_step_size": "positive",
    "simulator.accuracy": "positive",
    "simulator.target_realtime_rate": "nonnegative",
}
"""The range of each float (a list's every entry) that the controller blocks' own systems
would check only when built: checked on load, whichever controller the scenario runs."""

_RANGE_TESTS = {
    "positive": (lambda v: v > 0.0, "> 0"),
    "nonnegative": (lambda v: v >= 0.0, ">= 0"),
    "fraction": (lambda v: 0.0 <= v <= 1.0, "in [0, 1]"),
}


def scenario_floats(value: typing.Any, where: str = "") -> Iterator[tuple[str, float]]:
    """Every float of a loaded scenario (or of one block) with its dotted key, a list's entries
    as ``key[i]``: through nested dataclasses, Drake's bound structs (``SimulatorConfig``),
    lists, tuples, dicts and NumPy arrays."""
    if isinstance(value, bool):
        return
    if isinstance(value, float | np.floating):
        yield where, float(value)
    elif dataclasses.is_dataclass(value) and not isinstance(value, type):
        for item in dataclasses.fields(value):
            if item.metadata.get("yaml", True):
                yield from scenario_floats(getattr(value, item.name), _join(where, item.name))
    elif isinstance(getattr(value, "__fields__", None), tuple):  # DefAttributesUsingSerialize
        for item in value.__fields__:
            yield from scenario_floats(getattr(value, item.name), _join(where, item.name))
    elif isinstance(value, list | tuple):
        for index, item in enumerate(value):
            yield from scenario_floats(item, f"{where}[{index}]")
    elif isinstance(value, dict):
        for key, item in value.items():
            yield from scenario_floats(item, _join(where, str(key)))
    elif isinstance(value, np.ndarray) and value.dtype.kind == "f":
        for index, item in enumerate(value.ravel().tolist()):
            yield f"{where}[{index}]", item


def check_floats(scenario: Scenario, source: str) -> None:
    """Every float of every block finite (``.inf`` only where :data:`MAY_BE_INFINITE` says it
    means "none") and in its :data:`RANGES`, whether or not the scenario's controller reads
    the block; a :class:`ScenarioError` naming the dotted key."""
    for key, value in scenario_floats(scenario):
        name = re.sub(r"(\[\d+\])+$", "", key)
        meaning = MAY_BE_INFINITE.get(name)
        if not math.isfinite(value) and not (meaning and value == math.inf):
            also = f" or .inf ({meaning})" if meaning else ""
            raise ScenarioError(f"{source}: {key} must be finite{also}, got {value}")
        if name in RANGES:
            test, text = _RANGE_TESTS[RANGES[name]]
            if not test(value):
                raise ScenarioError(f"{source}: {key} must be {text}, got {value}")


def with_text(scenario: Scenario, text: str, label: str = "overrides") -> Scenario:
    """``scenario`` with YAML ``text`` layered on top (Drake's ``yaml_load_typed`` with
    ``defaults``, as hardware_sim's ``--scenario_text``): nested blocks merge, every key is
    checked against the schema first and the result validated; errors name ``label``."""
    where = f"{scenario.source or '<scenario>'} ({label})"
    try:
        raw = yaml_load_data(text) if text.strip() else {}
    except Exception as error:
        raise ScenarioError(f"{where}: not valid YAML: {first_line(error)}") from None
    if not raw:
        return scenario
    if not isinstance(raw, dict):
        raise ScenarioError(f"{where}: expected a mapping of scenario keys, got {raw!r}")
    check_duplicate_keys(text, where)
    check_keys(raw, Scenario, "", where)
    updated = _load_typed(text, raw, where, defaults=scenario)
    updated.source = scenario.source
    validate_scenario(updated)
    return updated


def with_overrides(
    scenario: Scenario,
    *,
    controller: str | None = None,
    seed: int | None = None,
    duration: float | None = None,
    transient: float | None = None,
) -> Scenario:
    """A copy of ``scenario`` with command-line overrides applied and checked."""
    changes: dict[str, object] = {}
    if transient is not None:
        changes["metrics"] = dataclasses.replace(scenario.metrics, transient=transient)
    if controller is not None:
        changes["controller"] = controller
    if seed is not None:
        changes["seed"] = seed
    if duration is not None:
        changes["duration"] = duration
    updated = dataclasses.replace(scenario, **changes)
    validate_scenario(updated)
    return updated


# --------------------------------------------------------------------------------------------
# The blocks of users' controllers


def _load_typed(text: str, raw: dict, label: str, defaults: Scenario | None = None) -> Scenario:
    """Drake's ``yaml_load_typed`` of the scenario ``text`` (``raw`` its keys, checked), layered
    on ``defaults`` if given; errors name ``label``.

    A user's controller block cannot be a field of :class:`Scenario`: ``yaml_load_typed`` needs
    a schema known when the class is defined, and a user's controller is registered at run
    time. So the blocks sit under one key, ``controllers:`` (as Drake's hardware_sim keeps its
    drivers under ``model_drivers:``, one dataclass per kind): the scenario is read without it
    and each block with ``yaml_load_typed`` against the dataclass its controller was registered
    with, after ``check_keys`` against that dataclass (an unknown key names the block). One key
    also keeps a user's names clear of the scenario's own keys, and a block for a controller
    that is not registered is told apart from a misspelt scenario key.
    """
    blocks = raw.get("controllers") or {}
    for name, block in blocks.items():
        schema = CONTROLLER_CONFIGS.get(name)
        if schema is None:
            raise ScenarioError(f"{label}: controllers.{name}: {_no_config(name)}")
        check_keys(block, schema, f"controllers.{name}", label)
    if "controllers" in raw:  # the rest as YAML again, without the blocks
        text = yaml_dump({key: value for key, value in raw.items() if key != "controllers"})
    try:
        scenario = yaml_load_typed(schema=Scenario, data=text, defaults=defaults)
    except Exception as error:
        raise ScenarioError(f"{label}: {first_line(error)}") from None
    configs = dict(scenario.controllers)
    for name, block in blocks.items():
        schema = CONTROLLER_CONFIGS[name]
        start = configs.get(name)
        try:
            configs[name] = yaml_load_typed(
                schema=schema, data=yaml_dump(block),
                defaults=start if isinstance(start, schema) else None,
            )
        except Exception as error:
            raise ScenarioError(f"{label}: controllers.{name}: {first_line(error)}") from None
    scenario.controllers = configs
    return scenario


def _no_config(name: str) -> str:
    """Why controller ``name`` takes no ``controllers:`` block."""
    if name in CONTROLLERS:
        own = f"; its settings are the top-level {name}: block" if name in _yaml_fields(
            Scenario) else ""
        return f"controller {name!r} was registered without a config, so it has no block here{own}"
    return (
        f"no controller {name!r} is registered with a config (register it with "
        "register_controller(name, builder, config=...) before the scenario is loaded); "
        "controllers with one: " + (", ".join(sorted(CONTROLLER_CONFIGS)) or "none")
    )


def _validate_controller_blocks(scenario: Scenario, source: str) -> None:
    """Each ``controllers:`` block belongs to a controller registered with a config, is of its
    dataclass, and passes that dataclass's ``check()`` if it has one."""
    for name, block in scenario.controllers.items():
        where = f"{source}: controllers.{name}"
        schema = CONTROLLER_CONFIGS.get(name)
        if schema is None:
            raise ScenarioError(f"{where}: {_no_config(name)}")
        if not isinstance(block, schema):
            raise ScenarioError(
                f"{where}: expected a {schema.__name__}, got {type(block).__name__}"
            )
        check = getattr(block, "check", None)
        if callable(check):
            try:
                check()
            except ValueError as error:
                raise ScenarioError(f"{where}: {error}") from None
