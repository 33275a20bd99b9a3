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
