"""The documentation: the Sphinx site builds with warnings as errors (a broken cross-reference,
a public name without a docstring, a scenario key without a field docstring fail), its scenario
reference lists exactly the keys the loader accepts, and the tutorial notebook runs headless."""

from __future__ import annotations

import dataclasses
import html
import json
import re
import shutil
import subprocess
import sys
import types
import typing
from pathlib import Path

import numpy as np
import pytest
from images import assert_png_drawn

import sot2_drake
from sot2_drake.core.checks import ScenarioError
from sot2_drake.scenario.schema import Scenario, _yaml_fields, check_keys

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The site built once, as CI builds it: ``python -m sphinx -W -b html docs OUT``."""
    out = tmp_path_factory.mktemp("site")
    done = subprocess.run(
        [sys.executable, "-m", "sphinx", "-W", "-E", "-q", "-b", "html",
         str(ROOT / "docs"), str(out)],
        capture_output=True, text=True, cwd=ROOT,
    )
    assert done.returncode == 0, done.stderr[-4000:]
    return out


def _is_union(hint: typing.Any) -> bool:
    return typing.get_origin(hint) in (typing.Union, types.UnionType)


def accepted_keys(schema: typing.Any, where: str = "") -> dict[str, typing.Any]:
    """Every key path the loader accepts, with an example value (the field's default): the
    dataclass fields ``check_keys`` reads, recursively; a tagged block's later members as
    ``arm!SerialChainConfig.num_links``; Drake's SimulatorConfig by its ``__fields__``."""
    keys: dict[str, typing.Any] = {}
    if not dataclasses.is_dataclass(schema):
        instance = schema()
        for item in schema.__fields__:
            keys[f"{where}.{item.name}"] = getattr(instance, item.name)
        return keys
    instance = schema()
    for name, hint in _yaml_fields(schema).items():
        path = f"{where}.{name}" if where else name
        keys[path] = getattr(instance, name)
        members = [m for m in typing.get_args(hint) if m is not type(None)]
        if _is_union(hint) and all(dataclasses.is_dataclass(m) for m in members):
            for index, member in enumerate(members):
                tagged = path if index == 0 else f"{path}!{member.__name__}"
                keys.update(accepted_keys(member, tagged))
        elif dataclasses.is_dataclass(hint) or hasattr(hint, "__fields__"):
            keys.update(accepted_keys(hint, path))
    return keys


def raw_tree(path: str, value: typing.Any) -> dict:
    """The raw YAML mapping that sets one key path (tags as ``_tag``, as Drake's loader has)."""
    tree: dict = {}
    node = tree
    parts = path.split(".")
    for part in parts[:-1]:
        name, _, tag = part.partition("!")
        node[name] = {"_tag": f"!{tag}"} if tag else {}
        node = node[name]
    name = parts[-1].partition("!")[0]
    if dataclasses.is_dataclass(value) or hasattr(type(value), "__fields__"):
        value = {}
    elif isinstance(value, tuple):
        value = list(value)
    node[name] = value
    return tree


def test_scenario_reference_lists_exactly_the_loaders_keys(site: Path) -> None:
    page = (site / "scenario_reference.html").read_text()
    listed = {html.unescape(key) for key in re.findall(r'id="key:([^"]+)"', page)}
    accepted = accepted_keys(Scenario)
    assert listed == set(accepted), (sorted(set(accepted) - listed), sorted(listed - set(accepted)))
    assert len(accepted) > 140  # 149 with drake 1.51.1
    for path, value in accepted.items():
        if not path.startswith("simulator."):  # Drake's own type: its loader checks it
            check_keys(raw_tree(path, value), Scenario, "", "test")  # accepted: no error
    with pytest.raises(ScenarioError, match="fuzzy.eta_wieght: unknown key"):
        check_keys({"fuzzy": {"eta_wieght": 1.0}}, Scenario, "", "test")
    # each fuzzy key shows both presets' values; a documented field shows its docstring
    assert "unset: the preset’s (default:" in page or "unset: the preset's (default:" in page
    assert "Λ in s = Λe + ė, per joint (1/s)." in page


def test_api_page_documents_every_public_name_and_draws_its_ports(site: Path) -> None:
    page = (site / "api.html").read_text()
    for name in sot2_drake.__all__:
        assert f'id="sot2_drake.{name}"' in page, name
    from pydrake.systems.framework import System

    systems = [name for name in sot2_drake.__all__
               if isinstance(getattr(sot2_drake, name), type)
               and issubclass(getattr(sot2_drake, name), System)]
    assert len(systems) >= 9
    assert page.count('class="pydrake-system') >= len(systems)
    # SlidingModeController's block: its three inputs and two outputs
    box = page[page.index('id="sot2_drake.SlidingModeController"'):]
    box = box[box.index("pydrake-system"):box.index("</table>", box.index("pydrake-system"))]
    ports = re.findall(r'<span class="pre">(\w+)</span>', box)
    assert ports == ["estimated_state", "generalized_force", "desired_state", "sliding_surface",
                     "desired_acceleration"]


def test_tutorial_notebook_runs_headless(tmp_path: Path, monkeypatch) -> None:
    """Executed headless with MPLBACKEND=Agg in the kernel's environment (as on CI): the
    notebook chooses its own inline backend, so its figure is still drawn."""
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    monkeypatch.setenv("MPLBACKEND", "Agg")  # the kernel inherits it
    notebook = nbformat.read(ROOT / "examples" / "tutorial.ipynb", as_version=4)
    client = nbclient.NotebookClient(
        notebook, timeout=300, kernel_name="python3",
        resources={"metadata": {"path": str(tmp_path)}},
    )
    client.execute()  # a failing cell raises CellExecutionError
    out = tmp_path / "tutorial_out"
    summary = json.loads((out / "summary.json").read_text())
    rmse_after = np.array(summary["rmse_after_transient"])
    # 0.0070 / 0.0075 / 0.0027 rad measured (4 s, seed 0, drake 1.51.1); the notebook's bound
    assert np.all(np.isfinite(summary["rmse"])) and np.all(rmse_after < summary["rmse_bound"])
    assert summary["rmse_bound"] == 0.01
    assert_png_drawn(out / "errors_and_rules.png")
    for name in ("tutorial_t2.dot", "tutorial_replay.html"):
        assert (out / name).stat().st_size > 1000, name
    assert "t2_compensator" in (out / "tutorial_t2.dot").read_text()
    if shutil.which("dot"):
        assert (out / "tutorial_t2.svg").is_file()
    outputs = [o for cell in notebook.cells if cell.cell_type == "code" for o in cell.outputs]
    assert any(o.get("output_type") == "display_data" and "image/png" in o.get("data", {})
               for o in outputs)  # the figure is drawn inline
