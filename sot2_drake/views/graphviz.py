"""Graphviz export of diagrams, with stable identifiers."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

from pydrake.systems.framework import Diagram

_SYSTEM_ID = re.compile(r"(?<![A-Za-z0-9])(s|cluster|_)(\d+)")


def stable_graphviz(diagram: Diagram, max_depth: int = 1) -> str:
    """``diagram.GetGraphvizString`` with Drake's process-wide system ids renumbered.

    Drake names graph nodes after system ids, which count every system the process has made,
    so the same diagram prints differently in different processes. Ids are renumbered in order
    of first appearance (nodes are listed before edges) and edges are sorted, which makes the
    text a function of the diagram alone.
    """
    text = diagram.GetGraphvizString(max_depth=max_depth)
    numbering: dict[str, int] = {}

    def renumber(match: re.Match[str]) -> str:
        number = numbering.setdefault(match.group(2), len(numbering))
        return f"{match.group(1)}{number}"

    lines = _SYSTEM_ID.sub(renumber, text).splitlines()
    return "\n".join(_sort_edge_runs(lines)) + "\n"


def _sort_edge_runs(lines: list[str]) -> list[str]:
    """Sorts each run of consecutive edge lines (Drake lists edges in memory order)."""
    result: list[str] = []
    run: list[str] = []
    for line in lines:
        if "->" in line:
            run.append(line)
            continue
        result.extend(sorted(run))
        run = []
        result.append(line)
    result.extend(sorted(run))
    return result


def write_graph(diagram: Diagram, out_directory: str | Path, stem: str) -> list[Path]:
    """Writes ``stem.dot``, and ``stem.svg`` when Graphviz's ``dot`` program is installed."""
    out = Path(out_directory)
    out.mkdir(parents=True, exist_ok=True)
    dot_path = out / f"{stem}.dot"
    dot_path.write_text(stable_graphviz(diagram))
    written = [dot_path]
    dot = shutil.which("dot")
    if dot:
        svg_path = out / f"{stem}.svg"
        subprocess.run([dot, "-Tsvg", str(dot_path), "-o", str(svg_path)], check=True)
        written.append(svg_path)
    return written


_NODE = re.compile(r"^(s\d+) \[shape=none")
_NAME = re.compile(r"^<B>(.*)</B><BR/>$|^name=(.*)$")
_PORT = re.compile(r'<TD PORT="([uy]\d+)"[^>]*>(?:<FONT[^>]*>)?([^<]*)')
_EDGE = re.compile(r"^(s\d+):([uy]\d+)(?::\w)? -> (s\d+):([uy]\d+)")


def graph_structure(dot_text: str) -> list[str]:
    """What is ours in a diagram's Graphviz text, independent of Drake's version: each system
    (type and name) and each connection between named ports, sorted. A Drake system's other
    ports (which newer Drake versions add, e.g. to MultibodyPlant) do not appear."""
    systems: dict[str, list[str]] = {}
    ports: dict[tuple[str, str], str] = {}
    current = None
    for line in dot_text.splitlines():
        if match := _NODE.match(line):
            current = match.group(1)
            systems[current] = []
            continue
        if current is None:
            continue
        if match := _NAME.match(line):
            systems[current].append(match.group(1) or match.group(2))
        for port, label in _PORT.findall(line):
            ports[(current, port)] = label
    lines = [f"system {' '.join(words)}" for words in systems.values()]
    internal = {"plant", "scene_graph"}  # AddMultibodyPlantSceneGraph's own wiring is Drake's
    for line in dot_text.splitlines():
        if match := _EDGE.match(line):
            a, pa, b, pb = match.groups()
            if {systems[a][-1], systems[b][-1]} <= internal:
                continue
            lines.append(
                f"{systems[a][-1]}.{ports.get((a, pa), pa)} -> {systems[b][-1]}."
                f"{ports.get((b, pb), pb)}"
            )
    return sorted(lines)
