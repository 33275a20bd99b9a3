"""A run's learned memory as a file: saved at the end of one run, loaded at the start of the next.

The self-organizing compensator learns into one Drake discrete state, its learning memory
(:attr:`~sot2_drake.systems.compensator.FuzzyCompensator.learning_parts`: the rule bank of
eqs. (27)–(38) with its cycle count, each rule's activity and, with the residual fit, its
covariances and fits). :class:`LearnedMemory` is that memory of every learning system of a
diagram, by system name, with what says where it came from; :meth:`LearnedMemory.save` writes
it, :func:`load_memory` reads it and :meth:`LearnedMemory.apply` writes it into a diagram's
context before a run (a warm start: what was learned in simulation, or in yesterday's run,
is there from the first period on).

The file is a NumPy ``.npz`` archive without pickles (it is read with ``allow_pickle=False``):
``header``, one JSON string, and ``memory/NAME``, the float64 learning memory of the system
``NAME`` (e.g. ``t2_compensator``). The header holds

- ``format`` (:data:`FORMAT`) and ``version`` (:data:`VERSION`);
- ``arm``: its description (``describe()`` of the scenario's arm recipe), the model
  instances and the names of its joints, and a fingerprint of those names;
- ``num_joints`` and ``control_period`` (s);
- ``systems``: for each learning system its configuration in readable fields (type-1 or
  type-2, structure, antecedent inputs, consequent regressors, teaching signal and its gains,
  the memory layout's parts and sizes, every resolved fuzzy parameter but ``kernel``, which
  changes how the period is computed, not what) and a fingerprint of them;
- ``provenance``: the scenario, its controller, seed and the simulated time the memory was
  taken at (read by people, never checked).

:meth:`LearnedMemory.apply` refuses, with one line naming the file and what differs, a memory
made for another joint count, another arm (other joint names or model), another control
period, other learning systems or another configuration of one (the fingerprint; the message
lists the fields that differ). The period is refused rather than converted: the learning
rates η, the activity window and the residual filter count control periods, so the same memory
learns differently at another period.

A warm start writes every learned part (``bank``, ``activity``, ``num_rules``,
``covariance``, ``fit``) as saved; the parts that only describe the last period of the old run
(:data:`FRESH_PARTS`: its output y, its index k_d of (33) and the residual sampler's previous
sample, taken at another time and state) start empty, as in a cold start, so the first period
computes y from the loaded bank and the arm's state then.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import os
import zipfile
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JointIndex
from pydrake.systems.framework import Context, Diagram, System

from sot2_drake.core.fuzzy.network import RuleBank
from sot2_drake.scenario.schema import Scenario
from sot2_drake.systems.arm import ArmRecipe, make_arm_plant
from sot2_drake.systems.compensator import FuzzyCompensator

__all__ = ["FORMAT", "FRESH_PARTS", "VERSION", "ArmIdentity", "LearnedMemory",
           "MemoryFileError", "MemorySource", "arm_identity", "capture_memory",
           "compensator_configuration", "final_memory", "learning_systems", "load_memory",
           "recipe_arm", "scenario_arm", "warm_start"]

FORMAT = "sot2-drake learned memory"
VERSION = 1
FRESH_PARTS = ("output", "index", "sample")
"""The parts of the learning memory a warm start does not load (the last period's output, its
index and the residual sampler's previous sample): they start as in a cold start."""

_PREFIX = "memory/"


class MemoryFileError(ValueError):
    """A memory file that cannot be read, or that was made for another arm, joint count,
    control period or compensator configuration; the one-line message names the file and
    what differs."""


# --------------------------------------------------------------------------------------------
# Where a memory belongs: the arm and the learning systems


def _fingerprint(record: object) -> str:
    text = json.dumps(record, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class ArmIdentity:
    """What identifies an arm to a learned memory: its joints (model instance and joint name,
    in velocity order); ``description`` is for people (``describe()`` of its recipe) and is
    not compared (an arm file's path may move)."""

    models: tuple[str, ...]
    joints: tuple[str, ...]
    description: str = ""

    @property
    def num_joints(self) -> int:
        return len(self.joints)

    @property
    def fingerprint(self) -> str:
        return _fingerprint({"models": list(self.models), "joints": list(self.joints)})

    def label(self) -> str:
        """How a message names the arm: its description with its model and joints."""
        named = f"{', '.join(self.models)} (joints {', '.join(self.joints)})"
        return f"{self.description} [{named}]" if self.description else named

    def record(self) -> dict[str, object]:
        return {"description": self.description, "models": list(self.models),
                "joints": list(self.joints), "fingerprint": self.fingerprint}


def arm_identity(plant: MultibodyPlant, description: str = "") -> ArmIdentity:
    """The :class:`ArmIdentity` of ``plant``'s moving joints (a payload's weld is not one)."""
    joints = sorted((plant.get_joint(JointIndex(i)) for i in range(plant.num_joints())),
                    key=lambda joint: joint.velocity_start())
    moving = [joint for joint in joints if joint.num_velocities() > 0]
    models = tuple(dict.fromkeys(plant.GetModelInstanceName(j.model_instance()) for j in moving))
    return ArmIdentity(models, tuple(joint.name() for joint in moving), description)


def scenario_arm(scenario: Scenario, plant: MultibodyPlant) -> ArmIdentity:
    """The identity of ``scenario``'s arm as ``plant`` (the simulated arm, or the controller's
    model of it) has it, described by its recipe."""
    return arm_identity(plant, scenario.arm.recipe(scenario.base_directory).describe())


def recipe_arm(recipe: ArmRecipe) -> ArmIdentity:
    """The identity of the arm ``recipe`` makes (builds a standalone plant of it)."""
    return arm_identity(make_arm_plant(recipe), recipe.describe())


def _walk(diagram: Diagram, prefix: str = "") -> Iterator[tuple[str, System]]:
    for system in diagram.GetSystems():
        name = prefix + system.get_name()
        yield name, system
        if isinstance(system, Diagram):
            yield from _walk(system, name + "/")


def learning_systems(diagram: Diagram) -> dict[str, FuzzyCompensator]:
    """Every :class:`FuzzyCompensator` in ``diagram`` (and its subdiagrams), by its name
    (``parent/child`` inside a subdiagram), in the diagram's order."""
    return {name: system for name, system in _walk(diagram)
            if isinstance(system, FuzzyCompensator)}


def _plain(value: object) -> object:
    """``value`` as JSON: arrays as lists, NumPy scalars as Python's, a callable by name."""
    if callable(value):
        return f"{getattr(value, '__module__', '?')}.{getattr(value, '__qualname__', value)}"
    if isinstance(value, np.ndarray | np.generic | list | tuple):
        array = np.asarray(value)
        return array.tolist() if array.ndim else array.item()
    return value


def compensator_configuration(compensator: FuzzyCompensator) -> dict[str, object]:
    """What a memory of ``compensator`` is only valid for, as readable fields: the type, the
    structure, the inputs, regressors and teaching signal (with their gains), the memory's
    parts and their sizes and every resolved parameter (the cycle's and the inference's,
    ``base.NAME`` where both have a field of that name) but ``kernel``."""
    params = compensator.params
    base = params.base
    footprint = np.asarray(base.footprint, dtype=float)
    record: dict[str, object] = {
        "type": "type-2" if np.any(footprint > 0.0) else "type-1",
        "num_joints": compensator.num_joints,
        "structure": compensator.structure,
        "inputs": list(compensator.inputs),
        "consequent_inputs": list(compensator.regressors),
        "learning_signal": compensator.learning_signal,
    }
    own = [f.name for f in fields(params) if not f.name.startswith("_") and f.name != "base"]
    for f in fields(base):
        if f.name.startswith("_") or f.name == "kernel":
            continue
        record[f"base.{f.name}" if f.name in own else f.name] = _plain(getattr(base, f.name))
    for name in own:
        record[name] = _plain(getattr(params, name))
    record["surface_gain"] = _plain(compensator.input_map.surface_gain)
    record["signal_gain"] = _plain(compensator.input_map.signal_gain)
    if compensator.learning_lead:  # (absent at 0, so the files made before it still load)
        record["learning_lead"] = compensator.learning_lead
    record["layout"] = {part: _size(compensator.learning_slice(part))
                        for part in compensator.learning_parts}
    return record


def _size(where: slice) -> int:
    return where.stop - where.start


# --------------------------------------------------------------------------------------------
# The memory


@dataclass
class LearnedMemory:
    """The learning memory of each learning system of a run, by system name, and what it is
    valid for (see the module docstring); :meth:`save` / :func:`load_memory` write and read it
    as a file, :meth:`apply` writes it into a diagram's context (a warm start)."""

    arm: ArmIdentity
    control_period: float
    memories: dict[str, np.ndarray]
    """System name → its learning memory (float64, the
    :attr:`~sot2_drake.systems.compensator.FuzzyCompensator.learning_parts` in order)."""
    configurations: dict[str, dict[str, object]]
    """System name → :func:`compensator_configuration`."""
    provenance: dict[str, object] = field(default_factory=dict)
    """Where it was learned (scenario, controller, seed, time): never checked."""
    path: Path | None = None
    """The file it was read from (:func:`load_memory`), which the errors name."""

    @property
    def num_joints(self) -> int:
        return self.arm.num_joints

    def header(self) -> dict[str, object]:
        """The file's header (JSON)."""
        return {
            "format": FORMAT, "version": VERSION, "arm": self.arm.record(),
            "num_joints": self.num_joints, "control_period": self.control_period,
            "systems": {name: {"configuration": config, "fingerprint": _fingerprint(config)}
                        for name, config in self.configurations.items()},
            "provenance": self.provenance,
        }

    def save(self, path: str | Path) -> Path:
        """Writes the memory to ``path`` (an ``.npz`` archive, whatever its suffix; replaced
        whole, never left half written); returns the path."""
        path = Path(path)
        arrays = {_PREFIX + name: np.asarray(memory, dtype=np.float64)
                  for name, memory in self.memories.items()}
        buffer = io.BytesIO()
        np.savez(buffer, header=np.array(json.dumps(self.header(), indent=1)), **arrays)
        path.parent.mkdir(parents=True, exist_ok=True)
        partial = path.with_name(path.name + ".partial")
        partial.write_bytes(buffer.getvalue())
        os.replace(partial, path)
        return path

    def mismatch(self, other: LearnedMemory) -> str | None:
        """Why this memory (a file's) cannot go where ``other`` (a diagram's own) comes from,
        in a few words, or None: the joint count, the arm, the period, the learning systems,
        a system's configuration or its memory's size."""
        if self.num_joints != other.num_joints:
            return (f"made for {self.num_joints} joints, this scenario's arm has "
                    f"{other.num_joints}")
        if self.arm.fingerprint != other.arm.fingerprint:
            ours, theirs = self.arm.description, other.arm.description
            if not (ours and theirs and ours != theirs):  # the same words: name the joints
                ours, theirs = self.arm.label(), other.arm.label()
            return f"made for the arm {ours}, this scenario's arm is {theirs}"
        if self.control_period != other.control_period:
            return (f"made at a control period of {self.control_period:g} s, this scenario's "
                    f"is {other.control_period:g} s (the learning counts periods)")
        if list(self.memories) != list(other.memories):
            return (f"holds the memory of {_systems(self)}, this scenario learns in "
                    f"{_systems(other)}")
        for name, config in self.configurations.items():
            theirs = other.configurations[name]
            if _fingerprint(config) != _fingerprint(theirs):
                return f"{name} was configured otherwise: {_differences(config, theirs)}"
            if self.memories[name].shape != other.memories[name].shape:
                return (f"{name}'s memory has {self.memories[name].size} entries, this "
                        f"scenario's {other.memories[name].size}")
        return None

    def apply(self, diagram: Diagram, context: Context, arm: ArmIdentity) -> None:
        """Writes this memory into ``context`` (``diagram``'s root context, before the run)
        for the learning systems of ``diagram``, whose arm is ``arm``: every part but
        :data:`FRESH_PARTS`, which keep ``context``'s (a new context: empty). Raises
        :class:`MemoryFileError` ("memory file PATH: what differs") when the memory was made
        for another arm, joint count, period or configuration, or when ``diagram`` learns
        nothing."""
        source = "memory" if self.path is None else f"memory file {self.path}"
        systems = learning_systems(diagram)
        if not systems:
            raise MemoryFileError(f"{source}: this scenario's controller has no learned memory "
                                  f"to load it into (it holds {_systems(self)})")
        here = capture_memory(diagram, context, arm)
        why = self.mismatch(here)
        if why is not None:
            raise MemoryFileError(f"{source}: {why}")
        for name, compensator in systems.items():
            own = compensator.GetMyMutableContextFromRoot(context)
            memory = self.memories[name]
            for part in compensator.learning_parts:
                if part in FRESH_PARTS:
                    continue
                values = memory[compensator.learning_slice(part)]
                if part == "bank":  # with its rule counts (the num_rules output)
                    base = compensator.params.base
                    compensator.set_rule_bank(own, RuleBank.unpack(
                        values, base.batch, base.max_rules, base.n_inputs,
                        compensator.params.weight_width))
                else:
                    compensator.set_learning_part(own, part, values)


def _systems(memory: LearnedMemory) -> str:
    if not memory.memories:
        return "no learning system"
    return ", ".join(f"{name} ({memory.configurations[name].get('type', '?')})"
                     for name in memory.memories)


def _show(value: object) -> str:
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k}: {_show(v)}" for k, v in value.items()) + "}"
    if isinstance(value, list) and len(value) > 4:
        return f"[{', '.join(_show(v) for v in value[:3])}, …] ({len(value)} values)"
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, list):
        return f"[{', '.join(_show(v) for v in value)}]"
    return repr(value) if isinstance(value, str) else str(value)


def _differences(file: Mapping[str, object], here: Mapping[str, object], most: int = 3) -> str:
    names = [k for k in dict.fromkeys([*file, *here]) if file.get(k) != here.get(k)]
    if len(names) > 1 and "layout" in names:  # the layout follows from the other fields
        names.remove("layout")
    if not names:  # the same fields, yet another fingerprint: another float round-off
        return "fingerprints differ"
    shown = "; ".join(f"{k} {_show(file.get(k))} in the file, {_show(here.get(k))} here"
                      for k in names[:most])
    return shown + (f" (and {len(names) - most} more)" if len(names) > most else "")


def capture_memory(diagram: Diagram, context: Context, arm: ArmIdentity,
                   provenance: Mapping[str, object] | None = None) -> LearnedMemory:
    """The learned memory that ``context`` (``diagram``'s root context, e.g. a finished
    run's) holds, for an arm ``arm``: a copy of every learning system's memory, whole.
    ``control_period`` is the learning systems' (their first's; ``nan`` with none)."""
    systems = learning_systems(diagram)
    memories: dict[str, np.ndarray] = {}
    for name, compensator in systems.items():
        own = compensator.GetMyContextFromRoot(context)
        memories[name] = np.concatenate([compensator.learning_part(own, part)
                                         for part in compensator.learning_parts])
    periods = [compensator.period for compensator in systems.values()]
    return LearnedMemory(arm, periods[0] if periods else math.nan, memories,
                         {name: compensator_configuration(c) for name, c in systems.items()},
                         dict(provenance or {}))


# --------------------------------------------------------------------------------------------
# Reading a file


def load_memory(path: str | Path) -> LearnedMemory:
    """Reads a memory file that :meth:`LearnedMemory.save` wrote; raises
    :class:`MemoryFileError` (one line, naming the file) for a missing file, a file that is
    not one, a newer format version or a malformed header. What it was made for is checked
    only by :meth:`LearnedMemory.apply`."""
    path = Path(path)
    where = f"memory file {path}"
    if not path.is_file():
        raise MemoryFileError(f"{where}: not found" if not path.exists()
                              else f"{where}: not a file")
    not_ours = f"{where}: not a sot2-drake memory file"
    try:
        archive = np.load(path, allow_pickle=False)
        if not isinstance(archive, Mapping):  # a .npy file: one array
            raise MemoryFileError(f"{not_ours} (one NumPy array, not an .npz archive)")
        with archive:
            if "header" not in archive.files:
                raise MemoryFileError(f"{not_ours} (an .npz archive without its header)")
            header = json.loads(str(archive["header"]))
            arrays = {name: np.array(archive[name]) for name in archive.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as error:
        if isinstance(error, MemoryFileError):
            raise
        detail = str(error).strip().splitlines()[0] if str(error).strip() else "unreadable"
        raise MemoryFileError(f"{not_ours} ({detail})") from None
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        raise MemoryFileError(f"{not_ours} (its header is not {FORMAT!r})")
    version = header.get("version")
    if not isinstance(version, int) or version > VERSION:
        raise MemoryFileError(f"{where}: format version {version}, this sot2-drake reads up "
                              f"to {VERSION}")
    try:
        arm = header["arm"]
        identity = ArmIdentity(tuple(arm["models"]), tuple(arm["joints"]),
                               str(arm.get("description", "")))
        systems = header["systems"]
        memories = {name: arrays[_PREFIX + name] for name in systems}
        configurations = {name: dict(entry["configuration"]) for name, entry in systems.items()}
        memory = LearnedMemory(identity, float(header["control_period"]), memories,
                               configurations, dict(header.get("provenance", {})), path)
    except (KeyError, TypeError, ValueError) as error:
        raise MemoryFileError(f"{where}: malformed header (missing or bad {error})") from None
    for name, values in memory.memories.items():
        if values.dtype != np.float64 or values.ndim != 1:
            raise MemoryFileError(f"{where}: {name}'s memory is {values.dtype} {values.shape}, "
                                  "not a float64 vector")
    if int(header.get("num_joints", -1)) != identity.num_joints:
        raise MemoryFileError(f"{where}: malformed header (num_joints "
                              f"{header.get('num_joints')} for {identity.num_joints} joints)")
    return memory


# --------------------------------------------------------------------------------------------
# A scenario's run (the hooks of :func:`~sot2_drake.scenario.wiring.simulate`)


MemorySource = str | Path | LearnedMemory | None
"""What a warm start takes: a memory file's path, a memory, or None (a cold start)."""


def warm_start(scenario: Scenario, diagram: Diagram, plant: MultibodyPlant, context: Context,
               initial_memory: MemorySource = None) -> ArmIdentity | None:
    """Loads ``initial_memory`` (a file, or a memory) into ``context`` before ``scenario``'s
    run, when given; returns the arm's identity (None when ``diagram`` learns nothing and no
    memory is given), what :func:`final_memory` then takes. ``plant``: the arm, simulated or
    the controller's model."""
    if initial_memory is None and not learning_systems(diagram):
        return None
    arm = scenario_arm(scenario, plant)
    if initial_memory is not None:
        memory = (initial_memory if isinstance(initial_memory, LearnedMemory)
                  else load_memory(initial_memory))
        memory.apply(diagram, context, arm)
    return arm


def final_memory(scenario: Scenario, diagram: Diagram, context: Context,
                 arm: ArmIdentity | None) -> LearnedMemory | None:
    """The memory ``context`` holds at the end of ``scenario``'s run, with its provenance
    (None when ``arm`` is: nothing learns)."""
    if arm is None:
        return None
    provenance = {"scenario": scenario.name or Path(scenario.source or "").stem,
                  "source": scenario.source, "controller": scenario.controller,
                  "seed": scenario.seed, "time": context.get_time()}
    return capture_memory(diagram, context, arm, provenance)
