"""Sphinx directives of this site, generated from the code so the pages cannot drift from it.

- ``.. pydrake_system::`` (the block in each system's docstring, as in pydrake's own Python
  systems): drawn as a box with the input ports on its left and the output ports on its right.
- ``.. scenario-reference::``: every key the scenario loader accepts, walked from the
  :class:`~sot2_drake.scenario.schema.Scenario` dataclass down (the fields ``check_keys`` sees),
  with its type, default and the field's docstring (an attribute docstring under the field).
  A field without a docstring is a warning, so ``sphinx -W`` fails on it.
- ``autodoc-process-docstring``: a public name of ``sot2_drake`` without a docstring, or a
  Drake system without its ``.. pydrake_system::`` block, is a warning too.

Each key row carries the HTML id ``key:PATH`` (PATH dotted, a tagged block's member written
``arm!SerialChainConfig.num_links``); tests/test_docs.py compares those ids with the schema.
"""

from __future__ import annotations

import dataclasses
import math
import re
import typing

from docutils import nodes
from docutils.parsers.rst import Directive
from docutils.statemachine import StringList
from sphinx.pycode import ModuleAnalyzer
from sphinx.util import logging

logger = logging.getLogger(__name__)

# --------------------------------------------------------------------------------------------
# .. pydrake_system::


def parse_system_block(lines: list[str]) -> tuple[str, list[str], list[str]]:
    """(name, input ports, output ports) of a ``.. pydrake_system::`` block's YAML."""
    name, ports = "", {"input_ports": [], "output_ports": []}
    current = None
    for raw in lines:
        line = raw.strip()
        if not line:
            continue
        if line.startswith("name:"):
            name, current = line.split(":", 1)[1].strip(), None
        elif line.rstrip(":") in ports and line.endswith(":"):
            current = line.rstrip(":")
        elif line.startswith("- ") and current is not None:
            ports[current].append(line[2:].strip())
        else:
            raise ValueError(f"unexpected line in a pydrake_system block: {raw!r}")
    return name, ports["input_ports"], ports["output_ports"]


class PydrakeSystem(Directive):
    """Draws a system's ports: ``input →`` | the system | ``→ output``, one port per row."""

    has_content = True

    def run(self) -> list[nodes.Node]:
        try:
            name, inputs, outputs = parse_system_block(list(self.content))
        except ValueError as error:
            raise self.error(str(error)) from None
        rows = max(len(inputs), len(outputs), 1)
        table = nodes.table(classes=["pydrake-system"])
        group = nodes.tgroup(cols=3)
        table += group
        for width in (35, 30, 35):
            group += nodes.colspec(colwidth=width)
        body = nodes.tbody()
        group += body
        for index in range(rows):
            row = nodes.row()
            left = nodes.entry(classes=["pydrake-system-inputs"])
            if index < len(inputs):
                left += nodes.paragraph("", "", nodes.literal(text=inputs[index]),
                                        nodes.Text(" →"))
            row += left
            if index == 0:
                box = nodes.entry(morerows=rows - 1, classes=["pydrake-system-name"])
                box += nodes.paragraph("", "", nodes.strong(text=name or "(system)"))
                row += box
            right = nodes.entry(classes=["pydrake-system-outputs"])
            if index < len(outputs):
                right += nodes.paragraph("", "", nodes.Text("→ "),
                                         nodes.literal(text=outputs[index]))
            row += right
            body += row
        return [table]


# --------------------------------------------------------------------------------------------
# The scenario reference


@dataclasses.dataclass
class Key:
    """One accepted key: its path, type, default and doc."""

    path: str  # dotted; a tagged member as "arm!SerialChainConfig.num_links"
    type: str
    default: str
    doc: str


@dataclasses.dataclass
class Block:
    """One mapping of the schema (a dataclass, or Drake's SimulatorConfig) at a path."""

    path: str
    title: str
    doc: str
    keys: list[Key]


def yaml_fields(schema: type) -> dict[str, typing.Any]:
    """The YAML keys of a dataclass, as the loader's ``check_keys`` sees them."""
    from sot2_drake.scenario.schema import _yaml_fields

    return _yaml_fields(schema)


def field_docs(schema: type) -> dict[str, str]:
    """Attribute docstrings (the string under each field), read from the source."""
    analyzer = ModuleAnalyzer.for_module(schema.__module__)
    docs = analyzer.find_attr_docs()
    return {
        attribute: "\n".join(lines).strip()
        for (owner, attribute), lines in docs.items()
        if owner == schema.__qualname__
    }


def is_union(hint: typing.Any) -> bool:
    import types

    return typing.get_origin(hint) in (typing.Union, types.UnionType)


def union_members(hint: typing.Any) -> list[type]:
    return [member for member in typing.get_args(hint) if member is not type(None)]


def is_block(hint: typing.Any) -> bool:
    return dataclasses.is_dataclass(hint) or hasattr(hint, "__fields__")


def type_text(hint: typing.Any) -> str:
    if is_union(hint):
        members = typing.get_args(hint)
        if all(is_block(m) for m in members):
            return "one of " + ", ".join(f"!{m.__name__}" for m in members)
        return " or ".join("null" if m is type(None) else type_text(m) for m in members)
    origin = typing.get_origin(hint)
    if origin is list:
        (item,) = typing.get_args(hint)
        return f"list[{type_text(item)}]"
    if origin is dict:  # controllers: a name → its registered block
        _, item = typing.get_args(hint)
        return "mapping: name → " + ("block" if item is typing.Any else type_text(item))
    if is_block(hint):
        return f"mapping ({hint.__name__}, below)"
    return getattr(hint, "__name__", str(hint))


def value_text(value: typing.Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float) and math.isinf(value):
        return ".inf" if value > 0 else "-.inf"
    if isinstance(value, list | tuple):
        return "[" + ", ".join(value_text(item) for item in value) + "]"
    if isinstance(value, str):
        return f'"{value}"'
    if dataclasses.is_dataclass(value):
        return f"!{type(value).__name__}" + " {}"
    return repr(value)


def presets_of(schema: type) -> dict[str, dict[str, typing.Any]]:
    """The ``fuzzy:`` presets, whose values an unset (null) field takes."""
    import sys

    presets = getattr(sys.modules[schema.__module__], "PRESETS", {}) or {}
    return {label: (dataclasses.asdict(preset) if dataclasses.is_dataclass(preset) else preset)
            for label, preset in presets.items()}


def default_text(schema: type, name: str, default: typing.Any) -> str:
    presets = presets_of(schema)
    if default is None and presets and all(name in values for values in presets.values()):
        labels = sorted(presets, key=lambda label: label != "default")  # the default first
        parts = [f"{label}: ``{value_text(presets[label][name])}``" for label in labels]
        return "unset: the preset's (" + "; ".join(parts) + ")"
    return value_text(default)


def walk(schema: type, path: str, title: str, instance: typing.Any = None) -> list[Block]:
    """The blocks under ``schema`` at ``path``, depth first; ``instance`` holds the defaults."""
    if instance is None:
        instance = schema()
    if not dataclasses.is_dataclass(schema):  # Drake's SimulatorConfig (a pybind class)
        keys = [
            Key(
                _join(path, item.name),
                type_text(item.type),
                value_text(getattr(instance, item.name)),
                plain_text(getattr(schema, item.name).__doc__ or "")
                or f"Drake's ``{schema.__name__}.{item.name}``.",
            )
            for item in schema.__fields__
        ]
        doc = (
            f"Drake's ``{schema.__name__}`` (``pydrake.systems.analysis``), applied with "
            "``ApplySimulatorConfig``; see Drake's documentation of it."
        )
        return [Block(path, title, doc, keys)]
    docs = field_docs(schema)
    blocks = [Block(path, title, (schema.__doc__ or "").strip(), [])]
    children: list[Block] = []
    for name, hint in yaml_fields(schema).items():
        default = getattr(instance, name)
        key_path = _join(path, name)
        doc = docs.get(name, "")
        if not doc:
            logger.warning(f"scenario key {key_path} ({schema.__name__}.{name}) has no docstring")
        shown = "unset: its keys' defaults (below)" if is_block(hint) else default_text(
            schema, name, default)
        blocks[0].keys.append(Key(key_path, type_text(hint), shown, doc))
        if is_union(hint) and all(is_block(m) for m in union_members(hint)):
            for index, member in enumerate(union_members(hint)):
                member_path = key_path if index == 0 else f"{key_path}!{member.__name__}"
                label = f"``{display(key_path)}: !{member.__name__}``"
                if index == 0:
                    label += " (also untagged)"
                start = default if type(default) is member else None
                children += walk(member, member_path, label, start)
        elif is_block(hint):
            children += walk(hint, key_path, f"``{display(key_path)}``", default)
    return blocks + children


def _join(where: str, key: str) -> str:
    return f"{where}.{key}" if where else key


def display(path: str) -> str:
    """The path as written in YAML (the tags dropped)."""
    return re.sub(r"!\w+", "", path)


def scenario_blocks() -> list[Block]:
    from sot2_drake.scenario.schema import Scenario

    return walk(Scenario, "", "The top level")


def plain_text(text: str) -> str:
    """Drake's docstrings (not written for this site) as plain text: reST markup escaped."""
    text = " ".join(text.split())
    return re.sub(r"([\\`*|_<>\[\]])", r"\\\1", text)


def escape_bars(text: str) -> str:
    """``|x|`` outside literals and roles would be a reST substitution: escape the bars."""
    parts = re.split(r"(``.*?``|:\w+:`[^`]*`)", text, flags=re.S)
    return "".join(part if index % 2 else re.sub(r"(?<!\\)\|", r"\\|", part)
                   for index, part in enumerate(parts))


def indent(text: str, prefix: str) -> list[str]:
    lines = text.splitlines() or [""]
    return [lines[0]] + [prefix + line if line.strip() else "" for line in lines[1:]]


class ScenarioReference(Directive):
    """Every scenario key the loader accepts: one section and one table per block."""

    def run(self) -> list[nodes.Node]:
        sections = []
        for block in scenario_blocks():
            section = nodes.section(ids=[f"block:{block.path or 'top'}"])
            title = nodes.title()
            inline, _ = self.state.inline_text(block.title, self.lineno)
            title += inline
            section += title
            lines: list[str] = []
            if block.doc:
                lines += [escape_bars(line) for line in _dedent(block.doc).splitlines()] + [""]
            lines += [".. list-table::", "   :header-rows: 1", "   :widths: 20 16 20 44",
                      "   :class: scenario-keys", "",
                      "   * - key", "     - type", "     - default", "     - what"]
            for key in block.keys:
                lines.append(f"   * - :scenario-key:`{key.path}`")
                lines.append(f"     - {key.type}")
                lines.append(f"     - ``{key.default}``" if not key.default.startswith("unset")
                             else f"     - {escape_bars(key.default)}")
                doc = escape_bars(_dedent(key.doc)) or "—"
                lines += ["     - " + indent(doc, "       ")[0]]
                lines += indent(doc, "       ")[1:]
            lines.append("")
            self.state.nested_parse(StringList(lines, source="scenario-reference"),
                                    self.content_offset, section)
            sections.append(section)
        return sections


def _dedent(text: str) -> str:
    """A docstring's first line is flush, its later lines indented: flush them all."""
    import inspect

    return inspect.cleandoc(text)


def scenario_key_role(name, rawtext, text, lineno, inliner, options=None, content=None):
    """``:scenario-key:`arm!SerialChainConfig.num_links``` → ``arm.num_links``, id key:PATH."""
    node = nodes.literal(rawtext, display(text), classes=["scenario-key"])
    node["ids"].append(f"key:{text}")
    return [node], []


# --------------------------------------------------------------------------------------------
# Public names: docstrings and port blocks are required


def check_docstring(app, what, name, obj, options, lines) -> None:
    import sot2_drake

    short = name.removeprefix("sot2_drake.")
    if short not in sot2_drake.__all__:
        return
    if not any(line.strip() for line in lines):
        logger.warning(f"public name sot2_drake.{short} has no docstring")
    try:
        from pydrake.systems.framework import System
    except ImportError:  # pragma: no cover
        return
    if isinstance(obj, type) and issubclass(obj, System):
        if not any(".. pydrake_system::" in line for line in lines):
            logger.warning(f"system sot2_drake.{short} has no .. pydrake_system:: block")


def setup(app) -> dict[str, typing.Any]:
    app.add_directive("pydrake_system", PydrakeSystem)
    app.add_directive("scenario-reference", ScenarioReference)
    app.add_role("scenario-key", scenario_key_role)
    app.connect("autodoc-process-docstring", check_docstring)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
