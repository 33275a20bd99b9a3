"""3-D replays (`--html`): self-contained Meshcat HTML that a headless browser draws."""

from __future__ import annotations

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


def screenshot(html: Path, png: Path) -> np.ndarray:
    """Renders ``html`` in headless Chromium (offline) and returns the RGB pixels."""
    with tempfile.TemporaryDirectory() as profile:
        subprocess.run(
            [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
             "--no-first-run", "--disable-background-networking", "--disable-component-update",
             "--disable-sync", f"--user-data-dir={profile}", f"--screenshot={png}",
             "--window-size=800,600", "--virtual-time-budget=5000", html.as_uri()],
            capture_output=True, timeout=120, check=True,
        )
    return matplotlib.image.imread(png)[..., :3]


@pytest.mark.skipif(CHROMIUM is None, reason="needs Debian's chromium (apt-get install chromium;"
                    " .ci/run installs it when apt-get is available)")
def test_run_html_replay_draws_the_arm_in_headless_chromium(tmp_path, capsys):
    html = tmp_path / "replay.html"
    scenario = tmp_path / "short.yaml"
    scenario.write_text("name: short\nduration: 1.0\nmetrics: {transient: 0.5}\n"
                        "initial_state: {on_reference: false, positions: [0.5, 0.6, -0.8]}\n")
    code = main(["run", str(scenario), "--html", str(html)])
    assert code == 0 and f"wrote {html}" in capsys.readouterr().out
    text = html.read_text()
    assert "<script" in text and 'src="http' not in text  # self-contained: offline
    empty = tmp_path / "empty.html"
    empty.write_text(empty_scene_html())
    arm = screenshot(html, tmp_path / "arm.png")
    blank = screenshot(empty, tmp_path / "empty.png")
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
