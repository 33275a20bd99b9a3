"""3-D replays (`--html`): self-contained Meshcat HTML that a headless browser draws."""

from __future__ import annotations

import importlib.util
import shutil
import subprocess
import tempfile
from pathlib import Path

import matplotlib.image
import numpy as np
import pytest

from sot2_drake.cli import main
from sot2_drake.core.paper_model import PaperArmParameters
from sot2_drake.systems.arm import PaperArm
from sot2_drake.views.replay import empty_scene_html, replay_html

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


def screenshot(html: Path, png: Path, attempts: int = 2) -> np.ndarray:
    """Renders ``html`` in headless Chromium (offline) and returns the RGB pixels. A browser
    that hangs (seen once in CI on a loaded machine: killed after 120 s with no output) is
    started once more in a fresh profile; a second hang fails the test."""
    for attempt in range(attempts):
        with tempfile.TemporaryDirectory() as profile:
            try:
                subprocess.run(
                    [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                     "--no-first-run", "--disable-background-networking",
                     "--disable-component-update", "--disable-sync",
                     f"--user-data-dir={profile}", f"--screenshot={png}",
                     "--window-size=800,600", "--virtual-time-budget=5000", html.as_uri()],
                    capture_output=True, timeout=120, check=True,
                )
                break
            except subprocess.TimeoutExpired:
                if attempt == attempts - 1:
                    raise
    return matplotlib.image.imread(png)[..., :3]


@pytest.fixture(scope="module")
def blank(tmp_path_factory) -> np.ndarray:
    """The empty scene's screenshot (the same HTML for every replay), taken once: what a
    replay with no arm drawn looks like."""
    folder = tmp_path_factory.mktemp("empty")
    empty = folder / "empty.html"
    empty.write_text(empty_scene_html())
    return screenshot(empty, folder / "empty.png")


@pytest.mark.skipif(CHROMIUM is None, reason="needs Debian's chromium (apt-get install chromium;"
                    " .ci/run installs it when apt-get is available)")
def test_run_html_replay_draws_the_arm_in_headless_chromium(tmp_path, capsys, blank):
    html = tmp_path / "replay.html"
    scenario = tmp_path / "short.yaml"
    scenario.write_text("name: short\nduration: 1.0\nmetrics: {transient: 0.5}\n"
                        "initial_state: {on_reference: false, positions: [0.5, 0.6, -0.8]}\n")
    code = main(["run", str(scenario), "--html", str(html)])
    assert code == 0 and f"wrote {html}" in capsys.readouterr().out
    text = html.read_text()
    assert "<script" in text and 'src="http' not in text  # self-contained: offline
    arm = screenshot(html, tmp_path / "arm.png")
    assert arm.shape == blank.shape == (600, 800, 3)
    assert arm.std() > 0.02, "the replay screenshot is blank"
    differs = np.abs(arm - blank).max(axis=2) > 0.1
    assert differs.mean() > 0.002, "the replay looks like the empty scene: no arm drawn"


def test_replay_checks_the_shape_of_the_positions():
    recipe = PaperArm(PaperArmParameters())
    with pytest.raises(ValueError, match="joint positions"):
        replay_html(recipe, np.array([0.0, 0.1]), np.zeros((2, 2)))
    with pytest.raises(ValueError, match="shaped"):
        replay_html(recipe, np.array([0.0, 0.1]), np.zeros((3, 5)))


ROBOTS_DIR = Path(__file__).resolve().parents[1] / "diagrams" / "robots"
HAVE_ROBOTS = importlib.util.find_spec("cmeel") is not None  # example-robot-data (extra robots)
HAVE_TRIMESH = importlib.util.find_spec("trimesh") is not None  # extra robots too


def _short_robot_scenario(tmp_path: Path, name: str) -> Path:
    text = (ROBOTS_DIR / f"{name}.yaml").read_text()
    text = text.replace("duration: 10.0", "duration: 0.3").replace("transient: 2.0",
                                                                     "transient: 0.1")
    path = tmp_path / f"{name}.yaml"
    path.write_text(text)
    return path


def _illustration_meshes(recipe) -> list[str]:
    """The file of every illustration mesh of the arm ``recipe`` makes."""
    from pydrake.geometry import Mesh, Role
    from pydrake.systems.framework import DiagramBuilder

    from sot2_drake.systems.arm import add_arm

    _, scene_graph = add_arm(DiagramBuilder(), recipe)
    inspector = scene_graph.model_inspector()
    shapes = [inspector.GetShape(i) for i in inspector.GetAllGeometryIds(Role.kIllustration)]
    return [str(s.source().path()) for s in shapes if isinstance(s, Mesh)]


@pytest.mark.skipif(not (HAVE_ROBOTS and HAVE_TRIMESH), reason="needs the extra robots")
def test_a_real_arm_with_stl_meshes_is_drawn_from_converted_obj(tmp_path):
    from sot2_drake.systems.robots import Robot
    from sot2_drake.views.replay import display_recipe

    notes = []
    meshes = _illustration_meshes(display_recipe(Robot("xarm7"), notes.append))
    assert len(meshes) == 8 and all(m.endswith(".obj") for m in meshes)  # xarm7: 8 .stl
    assert notes and "8 .stl visual meshes converted to .obj with trimesh" in notes[0]
    assert all(m.endswith(".stl") for m in _illustration_meshes(Robot("xarm7")))  # the plant's
    notes.clear()
    ur5 = _illustration_meshes(display_recipe(Robot("ur5"), notes.append))
    assert len(ur5) == 7 and all(m.endswith(".dae") for m in ur5) and notes == []  # as they are


@pytest.mark.skipif(not HAVE_ROBOTS, reason="needs example-robot-data (the extra robots)")
def test_without_trimesh_the_stl_meshes_are_left_out_with_one_line(monkeypatch):
    import sys

    from sot2_drake.systems import robots
    from sot2_drake.views.replay import display_recipe

    monkeypatch.setitem(sys.modules, "trimesh", None)  # import raises ImportError
    robots._display_urdf.cache_clear()
    try:
        notes = []
        assert _illustration_meshes(display_recipe(robots.Robot("xarm7"), notes.append)) == []
        assert notes == ["robot xarm7: 8 .stl visual meshes left out of the replay (Meshcat "
                         "draws .obj, .gltf, .dae; converting them needs trimesh: pip install "
                         "'sot2-drake[robots]' (trimesh))"]
    finally:
        robots._display_urdf.cache_clear()


@pytest.mark.skipif(CHROMIUM is None or not (HAVE_ROBOTS and HAVE_TRIMESH),
                    reason="needs chromium and the extra robots")
def test_run_html_replay_of_xarm7_draws_its_converted_meshes(tmp_path, capsys, blank):
    html = tmp_path / "xarm7.html"
    code = main(["run", str(_short_robot_scenario(tmp_path, "xarm7")), "--controller", "smc",
                 "--html", str(html)])
    captured = capsys.readouterr()
    assert code == 0 and f"wrote {html}" in captured.out
    assert "converted to .obj with trimesh" in captured.err
    arm = screenshot(html, tmp_path / "arm.png")
    differs = np.abs(arm - blank).max(axis=2) > 0.1
    assert differs.mean() > 0.002, "no arm drawn"  # observed 0.0030 (0.0 without the meshes)
