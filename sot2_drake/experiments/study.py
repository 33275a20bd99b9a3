"""A study file: which scenarios, controllers, seeds and parameter values a sweep runs.

A study is a YAML file loaded with Drake's ``yaml_load_typed`` into :class:`Study`; every key is
checked first (an unknown key is an error naming its path), and every value before the first
run: each parameter value is layered on each base scenario with the scenario's own override
mechanism (:mod:`sot2_drake.scenario.overrides`, the command line's ``--set``, over
:func:`~sot2_drake.scenario.schema.with_text`, the suite's ``--variant``), so a misspelt
scenario key or a value of the wrong type fails here, naming the study key::

    scenarios: [../../diagrams/suite/mass_under_30.yaml]   # paths or globs, from this file
    controllers: [smc, t2]             # registered controllers or runner.VARIANTS
    seeds: [0, 1, 2]
    duration: 8.0                      # optional: overrides every scenario's
    grid:                              # dotted keys into the scenario, full product
      fuzzy.eta_weight: [2.0, 5.0, 10.0]
      smc.feedback_gain: [30.0, 50.0]  # a scalar for a per-joint list is [value]
    random:                            # n samples, seeded, combined with every grid point
      samples: 8
      seed: 0
      parameters:
        fuzzy.leakage: {log_uniform: [1.0e-5, 1.0e-3]}
        fuzzy.learning_signal: {choice: [sliding, error]}

A per-joint vector as one value is written as a YAML string: ``smc.surface_gain: ['[5, 5, 3]']``.
"""

import glob
import itertools
import json
import math
import typing
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.common.yaml import yaml_load_data, yaml_load_typed

from sot2_drake.core.checks import ScenarioError
from sot2_drake.experiments.runner import resolve_controllers
from sot2_drake.scenario.overrides import coerce, dotted_yaml, finite_number, scenario_field
from sot2_drake.scenario.schema import (
    Scenario,
    check_duplicate_keys,
    check_keys,
    first_line,
    load_scenario,
    with_text,
)
from sot2_drake.systems.controllers import CONTROLLERS

Value = typing.Union[bool, int, float, str]  # noqa: UP007 (yaml_load_typed reads typing.Union)
"""One parameter value (a per-joint list is a YAML string, e.g. ``'[5.0, 5.0, 3.0]'``)."""

OBJECTIVES = ("rmse_after_transient", "rmse", "max_abs_error")


@dataclass
class Distribution:
    """How one ``random:`` parameter is drawn: exactly one of the three."""

    uniform: list[float] = field(default_factory=list)
    """[low, high]: uniform on [low, high)."""
    log_uniform: list[float] = field(default_factory=list)
    """[low, high], 0 < low: exp of a uniform draw on [log low, log high)."""
    choice: list[Value] = field(default_factory=list)
    """One of these values, each equally likely."""


@dataclass
class RandomSearch:
    """``samples`` draws of every parameter (NumPy ``default_rng(seed)``, keys in sorted order)."""

    samples: int = 0
    seed: int = 0
    parameters: dict[str, Distribution] = field(default_factory=dict)


@dataclass
class Study:
    """A sweep: base scenarios × parameter points × controllers × seeds."""

    name: str = ""
    description: str = ""
    scenarios: list[str] = field(default_factory=list)
    """Scenario files or globs, relative to the study file's folder."""
    controllers: list[str] = field(default_factory=lambda: ["t2"])
    seeds: list[int] = field(default_factory=lambda: [0])
    duration: float | None = None
    """Overrides every scenario's ``duration`` (s)."""
    transient: float | None = None
    """Overrides every scenario's ``metrics.transient`` (s)."""
    overrides: str = ""
    """YAML layered on every scenario before the parameters (as the suite's ``--variant``)."""
    grid: dict[str, list[Value]] = field(default_factory=dict)
    random: RandomSearch = field(default_factory=RandomSearch)
    objective: str = "rmse_after_transient"
    """What ``sweep.md`` sorts by: this metric's mean over joints and seeds (lower is better)."""

    source: str = field(default="", metadata={"yaml": False})


@dataclass(frozen=True)
class Point:
    """One parameter point: (dotted key, value as the study gave it) pairs and its YAML."""

    params: tuple[tuple[str, typing.Any], ...]
    overrides: str


# --------------------------------------------------------------------------------------------
# Keys


def _study_leaf(raw: typing.Any, schema: typing.Any, label: str, source: str) -> bool:
    """The study's own leaves for :func:`~sot2_drake.scenario.schema.check_keys`: a scalar
    ``Value`` (no mappings or lists: a per-joint list is written as a string), finite numbers,
    integers that are integers."""
    if schema == Value:
        if isinstance(raw, dict | list) or raw is None:
            raise ScenarioError(
                f"{source}: {label}: expected a number, a string or true/false, got {raw!r} "
                "(write a per-joint list as a string, e.g. '[1.0, 2.0]')"
            )
        return True
    if schema in (float, int):
        if isinstance(raw, bool) or not finite_number(raw):
            raise ScenarioError(f"{source}: {label}: expected a number, got {raw!r}")
        if schema is int and float(raw) != int(float(raw)):
            raise ScenarioError(f"{source}: {label}: expected an integer, got {raw!r}")
        return True
    return False


# --------------------------------------------------------------------------------------------
# Loading and expanding


def load_study(path: str | Path) -> Study:
    """Reads and checks a study file: keys, then values (see the module docstring)."""
    path = Path(path)
    if not path.is_file():
        raise ScenarioError(f"{path}: study file not found")
    text = path.read_text()
    try:
        raw = yaml_load_data(text) or {}
    except Exception as error:
        raise ScenarioError(f"{path}: not valid YAML: {first_line(error)}") from None
    check_duplicate_keys(text, str(path))
    check_keys(raw, Study, "", str(path), leaf=_study_leaf)
    try:
        study = yaml_load_typed(schema=Study, data=text) if raw else Study()
    except Exception as error:
        raise ScenarioError(f"{path}: {first_line(error)}") from None
    study.source = str(path)
    validate_study(study)
    return study


def scenario_paths(study: Study) -> list[Path]:
    """The base scenario files (globs expanded, relative to the study file, in order)."""
    base = Path(study.source).parent if study.source else Path.cwd()
    paths: list[Path] = []
    for index, pattern in enumerate(study.scenarios):
        full = pattern if Path(pattern).is_absolute() else str(base / pattern)
        found = sorted(Path(p) for p in glob.glob(full) if p.endswith(".yaml"))
        if not found:
            raise ScenarioError(f"{study.source}: scenarios[{index}]: no file matches {pattern!r}")
        paths += [p for p in found if p not in paths]
    return paths


def _fail(study: Study, key: str, message: str) -> typing.NoReturn:
    raise ScenarioError(f"{study.source}: {key}: {message}")


def validate_study(study: Study) -> None:
    """Checks every value of the study that can be checked without a scenario."""
    if not study.scenarios:
        _fail(study, "scenarios", "empty; name at least one scenario file or glob")
    if not study.controllers:
        _fail(study, "controllers", "empty; name at least one controller")
    try:
        resolve_controllers(study.controllers, list(CONTROLLERS))
    except ValueError as error:
        _fail(study, "controllers", str(error))
    if not study.seeds:
        _fail(study, "seeds", "empty; give at least one seed, e.g. [0]")
    if any(seed < 0 for seed in study.seeds) or len(set(study.seeds)) != len(study.seeds):
        _fail(study, "seeds", f"expected distinct integers >= 0, got {study.seeds}")
    if study.duration is not None and not (math.isfinite(study.duration) and study.duration > 0):
        _fail(study, "duration", f"must be finite and > 0, got {study.duration}")
    if study.transient is not None and not (
        math.isfinite(study.transient) and study.transient >= 0
    ):
        _fail(study, "transient", f"must be finite and >= 0, got {study.transient}")
    if study.objective not in OBJECTIVES:
        _fail(study, "objective", f"unknown {study.objective!r}; expected one of "
              + ", ".join(OBJECTIVES))
    for key, values in study.grid.items():
        if not values:
            _fail(study, f"grid.{key}", "empty list of values")
        if len({json.dumps(v) for v in values}) != len(values):
            _fail(study, f"grid.{key}", f"repeated values in {values}")
    search = study.random
    if search.parameters and search.samples < 1:
        _fail(study, "random.samples", f"must be >= 1 with random.parameters, got "
              f"{search.samples}")
    if search.samples and not search.parameters:
        _fail(study, "random.parameters", "empty; name the parameters to draw")
    for key, dist in search.parameters.items():
        where = f"random.parameters.{key}"
        if key in study.grid:
            _fail(study, where, "also in grid: a parameter is either swept or drawn")
        given = [name for name in ("uniform", "log_uniform", "choice") if getattr(dist, name)]
        if len(given) != 1:
            _fail(study, where, "give exactly one of uniform: [low, high], log_uniform: "
                  f"[low, high], choice: [values] (got {', '.join(given) or 'none'})")
        if dist.choice:
            continue
        bounds = dist.uniform or dist.log_uniform
        low_ok = given[0] == "uniform" or (len(bounds) == 2 and bounds[0] > 0)
        if len(bounds) != 2 or not all(map(math.isfinite, bounds)) or not (
            bounds[0] < bounds[1] and low_ok
        ):
            _fail(study, f"{where}.{given[0]}", "expected [low, high] with low < high"
                  + ("" if given[0] == "uniform" else " and low > 0") + f", got {bounds}")


def draw(study: Study) -> list[tuple[tuple[str, typing.Any], ...]]:
    """The ``random:`` samples: per sample the (key, value) pairs (keys sorted)."""
    search = study.random
    rng = np.random.default_rng(search.seed)
    samples = []
    for _ in range(search.samples):
        sample = []
        for key in sorted(search.parameters):
            dist = search.parameters[key]
            if dist.choice:
                value = dist.choice[int(rng.integers(len(dist.choice)))]
            elif dist.uniform:
                value = float(rng.uniform(*dist.uniform))
            else:
                low, high = np.log(dist.log_uniform)
                value = float(np.exp(rng.uniform(low, high)))
            sample.append((key, value))
        samples.append(tuple(sample))
    return samples


def parameter_points(study: Study) -> list[tuple[tuple[str, typing.Any], ...]]:
    """Every grid point (full product, keys in file order) × every random sample."""
    keys = list(study.grid)
    grid = [tuple(zip(keys, values, strict=True))
            for values in itertools.product(*(study.grid[k] for k in keys))]
    samples = draw(study) or [()]
    return [point + sample for point in grid for sample in samples]


def _numeric(hint: typing.Any) -> bool:
    """Whether a field of type ``hint`` holds a number or a list of numbers."""
    args = [a for a in typing.get_args(hint) if a is not type(None)]
    if typing.get_origin(hint) is list:
        return bool(args) and args[0] is float
    if args and typing.get_origin(hint) is not list:
        return len(args) == 1 and args[0] is float
    return hint is float


def check_parameters(study: Study, scenario: Scenario, label: str) -> None:
    """Every grid value and distribution bound, one key at a time, layered on ``scenario``:
    ScenarioError naming the study key."""
    single = [(f"grid.{key}", key, values, False) for key, values in study.grid.items()]
    for key, dist in study.random.parameters.items():
        values = dist.choice or dist.uniform or dist.log_uniform
        single.append((f"random.parameters.{key}", key, values, not dist.choice))
    for where, dotted, values, drawn in single:
        try:
            hint = scenario_field(scenario, dotted)
            if drawn and not _numeric(hint):
                raise ScenarioError(f"({where}): uniform and log_uniform draw numbers; "
                                    f"{dotted} is not a number field")
            for value in values:
                with_text(scenario, dotted_yaml([(dotted, value)], scenario), where)
        except ScenarioError as error:
            message = str(error)
            source = scenario.source
            for prefix in (f"{source} ({where}): ", f"{source}: ", f"({where}): "):
                message = message.removeprefix(prefix)
            raise ScenarioError(f"{study.source}: {where}: {message} (on {label})") from None


def base_scenarios(study: Study) -> list[tuple[Path, Scenario]]:
    """The base scenarios, loaded, with the study's ``overrides`` layered."""
    loaded = []
    for path in scenario_paths(study):
        scenario = with_text(load_scenario(path), study.overrides, f"{study.source}: overrides")
        check_parameters(study, scenario, str(path))
        loaded.append((path, scenario))
    return loaded


def points_for(study: Study, scenario: Scenario) -> list[Point]:
    """The parameter points as YAML layered on ``scenario``, each checked whole."""
    points = []
    for params in parameter_points(study):
        text = dotted_yaml(params, scenario)
        with_text(scenario, text, "parameters " + ", ".join(f"{k}={v}" for k, v in params))
        points.append(Point(tuple((k, _shown(v, scenario_field(scenario, k))) for k, v in params),
                            text))
    return points


def _shown(value: typing.Any, hint: typing.Any) -> typing.Any:
    """A parameter value as the results table shows it: a number as a float, a per-joint list
    given as a string as its JSON text."""
    coerced = coerce(value, hint)
    if isinstance(coerced, list):
        return json.dumps(coerced) if isinstance(value, str) else coerced[0]
    return coerced
