"""3-D views in Meshcat: live during a run, and self-contained HTML replays of logged runs.

Meshcat serves on localhost only (``host="localhost"``) and needs no network. The arm's visual
geometry is the plant's (:mod:`sot2_drake.systems.arm` registers it whenever the plant has a
SceneGraph). A replay is made from a logged state trajectory: the arm's positions are set
sample by sample in a small diagram (the same arm, a SceneGraph and a ``MeshcatVisualizer``)
while the visualizer records, and ``Meshcat.StaticHtml()`` then writes one HTML file with the
animation and every script inlined, which any browser opens offline.

Meshcat draws .obj, .gltf and .dae meshes. A real arm (:class:`~sot2_drake.systems.robots.Robot`)
is drawn from :meth:`~sot2_drake.systems.robots.Robot.for_display`: its .stl visual meshes
(xarm7's) converted to .obj with ``trimesh``, or left out without it; one line on stderr says
which.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
from pydrake.geometry import (
    Meshcat,
    MeshcatParams,
    MeshcatVisualizer,
    MeshcatVisualizerParams,
    Role,
    SceneGraph,
)
from pydrake.systems.framework import DiagramBuilder

from sot2_drake.systems.arm import ArmRecipe, add_arm
from sot2_drake.systems.robots import Robot

REPLAY_FRAME_RATE = 32.0
"""Frames per second of an HTML replay (the samples of the log are thinned to this)."""


def start_meshcat(port: int | None = None) -> Meshcat:
    """A Meshcat server on localhost (the first free port from 7000 unless ``port``)."""
    return Meshcat(MeshcatParams(host="localhost", port=port))


def add_meshcat_visualizer(
    builder: DiagramBuilder, scene_graph: SceneGraph, meshcat: Meshcat
) -> MeshcatVisualizer:
    """Adds a visualizer of ``scene_graph``'s illustration geometry to ``builder``."""
    params = MeshcatVisualizerParams(role=Role.kIllustration, publish_period=1.0 / 32.0)
    return MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat, params)


def _to_stderr(message: str) -> None:
    print(f"sot2-drake: {message}", file=sys.stderr)


def display_recipe(
    recipe: ArmRecipe, log: Callable[[str], None] = _to_stderr
) -> ArmRecipe:
    """The recipe to draw: a real arm's with its meshes made drawable (the note goes to
    ``log``); any other recipe as it is."""
    if not isinstance(recipe, Robot):
        return recipe
    recipe, note = recipe.for_display()
    if note:
        log(note)
    return recipe


def replay_html(
    recipe: ArmRecipe,
    times: np.ndarray,
    positions: np.ndarray,
    meshcat: Meshcat | None = None,
    log: Callable[[str], None] = _to_stderr,
) -> str:
    """A self-contained HTML replay of the arm moving through ``positions`` (n × samples).

    ``times`` are the samples' times (s); they are thinned to :data:`REPLAY_FRAME_RATE`.
    ``log`` receives the note on converted or missing meshes (:func:`display_recipe`).
    """
    times = np.asarray(times, dtype=float)
    positions = np.asarray(positions, dtype=float)
    if positions.ndim != 2 or positions.shape[1] != times.size or times.size == 0:
        raise ValueError(
            f"expected positions shaped (joints, {times.size}), got {positions.shape}"
        )
    meshcat = meshcat or start_meshcat()
    builder = DiagramBuilder()
    plant, scene_graph = add_arm(builder, display_recipe(recipe, log))
    if positions.shape[0] != plant.num_positions():
        raise ValueError(
            f"{positions.shape[0]} joint positions for an arm with {plant.num_positions()}"
        )
    visualizer = add_meshcat_visualizer(builder, scene_graph, meshcat)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    visualizer_context = visualizer.GetMyContextFromRoot(context)
    visualizer.StartRecording(set_transforms_while_recording=False)
    next_frame = -np.inf
    for index, t in enumerate(times):
        if t + 1e-9 < next_frame and index != times.size - 1:
            continue
        next_frame = t + 1.0 / REPLAY_FRAME_RATE
        context.SetTime(float(t))
        plant.SetPositions(plant_context, positions[:, index])
        visualizer.ForcedPublish(visualizer_context)
    visualizer.StopRecording()
    visualizer.PublishRecording()
    return meshcat.StaticHtml()


def write_html_replay(
    path: str | Path, recipe: ArmRecipe, times: np.ndarray, positions: np.ndarray
) -> Path:
    """Writes :func:`replay_html` to ``path`` (parent folders created); returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(replay_html(recipe, times, positions))
    return path


def empty_scene_html() -> str:
    """Meshcat's HTML with nothing added: the reference for "the arm is drawn" checks."""
    return start_meshcat().StaticHtml()


def write_state_replay(
    path: str | Path, recipe: ArmRecipe, times: np.ndarray, state: np.ndarray
) -> Path:
    """:func:`write_html_replay` of a logged state [q; q̇] (2n × samples): its positions."""
    state = np.asarray(state, dtype=float)
    return write_html_replay(path, recipe, times, state[: state.shape[0] // 2])
