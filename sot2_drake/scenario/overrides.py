"""Scenario overrides by dotted key: the sweep's parameters and the command line's ``--set``.

One mechanism for both. A dotted key (``smc.feedback_gain``) names a field of the scenario
(:func:`scenario_field` walks the scenario's own blocks, so a tagged block such as
``arm: !SerialChainConfig`` offers its own keys); a value is turned into the field's type
(:func:`coerce`: a scalar for a per-joint list is ``[value]``, a numeric string for a number is
the number); the (key, value) pairs become one YAML mapping (:func:`dotted_yaml`) that
:func:`~sot2_drake.scenario.schema.with_text` layers on the scenario, checking every key against
the schema and validating the result. :class:`ScenarioOverrides` is what ``run``, ``graph``,
``cosim``, ``paper`` and ``suite`` take from the command line: ``--scenario-text YAML``
(layered over the file, as Drake's hardware_sim does), then every ``--set KEY=VALUE``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
import types
import typing
from dataclasses import dataclass

from pydrake.common.yaml import yaml_load_data

from sot2_drake.core.checks import ScenarioError
from sot2_drake.scenario.schema import Scenario, first_line, with_text

_KEY = re.compile(r"[A-Za-z_]\w*(\.[A-Za-z_]\w*)*")


def finite_number(raw: typing.Any) -> bool:
    """Whether ``raw`` reads as a finite number (YAML 1.1 leaves ``1e-4`` a string)."""
    try:
        return math.isfinite(float(raw))
    except (TypeError, ValueError):
        return False


def _is_union(hint: typing.Any) -> bool:
    return typing.get_origin(hint) in (typing.Union, types.UnionType)


def _walk(scenario: Scenario, dotted: str) -> list[tuple[typing.Any, typing.Any]]:
    """(value, type hint) of every part of ``dotted``, from the top; ScenarioError naming the
    first unknown part."""
    block: typing.Any = scenario
    parts = dotted.split(".")
    walked = []
    for depth, part in enumerate(parts):
        fields = {f.name for f in dataclasses.fields(block) if f.metadata.get("yaml", True)}
        where = ".".join(parts[: depth + 1])
        if part not in fields:
            raise ScenarioError(
                f"{where}: unknown key; expected one of " + ", ".join(sorted(fields))
            )
        value = getattr(block, part)
        walked.append((value, typing.get_type_hints(type(block))[part]))
        if depth < len(parts) - 1 and not dataclasses.is_dataclass(value):
            raise ScenarioError(f"{where}: is a value, not a block (nothing under it)")
        block = value
    return walked


def scenario_field(scenario: Scenario, dotted: str) -> typing.Any:
    """The type hint of the scenario field ``dotted`` names (walking the scenario's own blocks,
    so a tagged block is its chosen type); ScenarioError naming the first unknown part."""
    return _walk(scenario, dotted)[-1][1]


def parse_value(text: str) -> typing.Any:
    """A command-line value as YAML: a scalar (``2.5``, ``true``, ``.inf``, ``t2``) or flow
    (``[5, 5, 3]``, ``{eta_weight: 10.0}``); ScenarioError if it is not valid YAML."""
    try:
        return yaml_load_data(f"value: {text}")["value"]
    except Exception as error:
        raise ScenarioError(f"{text!r}: not a valid YAML value: {first_line(error)}") from None


def coerce(value: typing.Any, hint: typing.Any) -> typing.Any:
    """``value`` as YAML data for a field of type ``hint``: a scalar for a list is ``[value]``,
    a string for a list is parsed as YAML, a numeric string for a number is the number."""
    args = [a for a in typing.get_args(hint) if a is not type(None)]
    if _is_union(hint):
        hint = args[0] if len(args) == 1 else hint
    if typing.get_origin(hint) is list:
        if isinstance(value, str):
            value = parse_value(value)
        (item,) = typing.get_args(hint) or (typing.Any,)
        items = value if isinstance(value, list) else [value]
        return [coerce(v, item) for v in items]
    if hint is float and not isinstance(value, bool) and finite_number(value):
        return float(value)
    if hint is int and not isinstance(value, bool) and finite_number(value):
        return int(float(value)) if float(value) == int(float(value)) else value
    return value


def dotted_yaml(params: typing.Sequence[tuple[str, typing.Any]], scenario: Scenario) -> str:
    """The YAML (one flow mapping) layering ``params`` (dotted key, value) on ``scenario``; a
    later key wins over an earlier one. A block of a tagged type (``arm``, ``reference``) gets
    its tag, so the value merges into the scenario's own choice. Empty for no ``params``."""
    tree: dict[str, typing.Any] = {}
    for dotted, value in params:
        walked = _walk(scenario, dotted)
        node = tree
        *heads, last = dotted.split(".")
        for head, (block, hint) in zip(heads, walked, strict=False):
            node = node.setdefault(head, {})
            if not isinstance(node, dict):
                raise ScenarioError(f"{dotted}: set as a whole and by its keys at once")
            if _is_union(hint) and len(typing.get_args(hint)) > 1:
                node["_tag"] = f"!{type(block).__name__}"
        node[last] = coerce(value, walked[-1][1])
    return flow_yaml(tree) if tree else ""


def flow_yaml(value: typing.Any) -> str:
    """``value`` (YAML data as ``yaml_load_data`` reads it, tags as ``_tag``) as one line of
    flow YAML: non-finite floats as ``.inf``/``.nan``, every float with a dot, strings
    double-quoted."""
    if isinstance(value, dict):
        tag = value.get("_tag")
        body = "{" + ", ".join(f"{json.dumps(str(k))}: {flow_yaml(v)}"
                               for k, v in value.items() if k != "_tag") + "}"
        return f"{tag} {body}" if tag else body
    if isinstance(value, list | tuple):
        return "[" + ", ".join(flow_yaml(v) for v in value) + "]"
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return ".nan"
        if math.isinf(value):
            return ".inf" if value > 0 else "-.inf"
        text = repr(value)
        mantissa, e, exponent = text.partition("e")
        return (mantissa if "." in mantissa else mantissa + ".0") + e + exponent
    return json.dumps(str(value))


def parse_set(text: str) -> tuple[str, str]:
    """``KEY=VALUE`` → (dotted key, value text); ScenarioError naming what is wrong."""
    key, sep, value = text.partition("=")
    key = key.strip()
    if not sep or not _KEY.fullmatch(key):
        raise ScenarioError(f"--set {text!r}: expected KEY=VALUE with a dotted key, e.g. "
                            "duration=2.5 or smc.surface_gain=[5,5,3]")
    return key, value.strip()


def _is_text(hint: typing.Any) -> bool:
    args = [a for a in typing.get_args(hint) if a is not type(None)]
    return hint is str or (_is_union(hint) and args == [str])


@dataclass(frozen=True)
class ScenarioOverrides:
    """The command line's overrides of a scenario: ``text`` (``--scenario-text``, YAML layered
    over the file first), then ``sets`` (every ``--set KEY=VALUE`` as given, one layer, a later
    key winning). Frozen and plain, so a grid's tasks carry it to their workers."""

    text: str = ""
    sets: tuple[str, ...] = ()

    def __bool__(self) -> bool:
        return bool(self.text.strip() or self.sets)

    def layers(self, scenario: Scenario) -> list[tuple[str, str]]:
        """The (label, YAML) layers that apply these overrides to ``scenario``, each checked
        on it (ScenarioError naming the scenario's file and the key)."""
        layers = []
        if self.text.strip():
            layers.append(("--scenario-text", self.text))
            scenario = with_text(scenario, self.text, "--scenario-text")
        if self.sets:
            where = scenario.source or "<scenario>"
            params = []
            for item in self.sets:
                key, text = parse_set(item)
                try:
                    hint = scenario_field(scenario, key)
                except ScenarioError as error:
                    raise ScenarioError(f"{where}: --set {error}") from None
                params.append((key, text if _is_text(hint) else parse_value(text)))
            try:
                yaml = dotted_yaml(params, scenario)
            except ScenarioError as error:
                raise ScenarioError(f"{where}: --set {error}") from None
            layers.append(("--set", yaml))
            with_text(scenario, yaml, "--set")
        return layers

    def apply(self, scenario: Scenario) -> Scenario:
        """``scenario`` with these overrides layered and checked."""
        for label, yaml in self.layers(scenario):
            scenario = with_text(scenario, yaml, label)
        return scenario

    def arguments(self) -> list[str]:
        """The command-line flags that give these overrides again (for a child process)."""
        flags = ["--scenario-text", self.text] if self.text.strip() else []
        for item in self.sets:
            flags += ["--set", item]
        return flags

    def record(self) -> dict[str, typing.Any]:
        """What a results file notes of these overrides (empty when there are none)."""
        noted: dict[str, typing.Any] = {}
        if self.text.strip():
            noted["scenario_text"] = self.text
        if self.sets:
            noted["set"] = list(self.sets)
        return noted
