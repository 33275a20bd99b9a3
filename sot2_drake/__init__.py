"""sot2-drake: SOT2-FNNEC (Sun, Zhao & Liu, Entropy 2023) as Drake systems.

The names a user composes diagrams with, importable from here (loaded on first use, so that
``import sot2_drake.core`` stays free of Drake):

- arms: :func:`paper_arm_plant`, :func:`serial_chain_plant`, :func:`load_arm_plant`,
  :func:`add_arm` with the recipes :class:`PaperArm`, :class:`SerialChain`, :class:`ArmFile`,
  and :class:`CoulombFriction`;
- controllers: :class:`ArmModel`, :class:`SlidingModeController` (and
  :func:`make_sliding_mode_controller`, which falls back to :class:`SlidingModeControllerDiagram`
  for arms the compiled one cannot model), :class:`FuzzyCompensator` (built by
  :meth:`FuzzyConfig.make_compensator` from the ``fuzzy:`` block's typed configuration, its
  presets ``"paper"`` and ``"default"``; the core's :class:`EvolvingParameters` and
  :class:`FuzzyParameters` underneath), and :func:`register_controller` for a controller of
  one's own (a builder ``Wiring -> ControllerPorts``: :class:`Wiring`, :class:`ControllerPorts`);
- signals: :class:`SinusoidReference`, :class:`MinimumJerkReference`,
  :class:`UniformTorqueNoise`, :class:`ControlOutage`, :class:`CommandDelay`,
  :class:`MeasurementNoise`;
- scenarios: :func:`load_scenario`, :func:`build_diagram`, :func:`simulate`,
  :func:`check_information` (what a controller reads; :class:`InformationLeak` otherwise), and
  a run's learned memory as a file, :class:`LearnedMemory` (saved at a run's end, loaded by
  :func:`load_memory` to warm-start the next).

The layers below (``core``, ``systems``, ``scenario``, ``experiments``, ``deploy``, ``views``)
are described in their own package docstrings.
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

_PUBLIC = {
    "paper_arm_plant": "sot2_drake.systems.arm",
    "serial_chain_plant": "sot2_drake.systems.arm",
    "load_arm_plant": "sot2_drake.systems.arm",
    "add_arm": "sot2_drake.systems.arm",
    "PaperArm": "sot2_drake.systems.arm",
    "SerialChain": "sot2_drake.systems.arm",
    "ArmFile": "sot2_drake.systems.arm",
    "CoulombFriction": "sot2_drake.systems.friction",
    "ArmModel": "sot2_drake.systems.smc",
    "SlidingModeController": "sot2_drake.systems.smc",
    "SlidingModeControllerDiagram": "sot2_drake.systems.smc",
    "make_sliding_mode_controller": "sot2_drake.systems.smc",
    "FuzzyCompensator": "sot2_drake.systems.compensator",
    "FuzzyParameters": "sot2_drake.core.fuzzy.network",
    "EvolvingParameters": "sot2_drake.core.fuzzy.options",
    "FuzzyConfig": "sot2_drake.scenario.fuzzy_config",
    "register_controller": "sot2_drake.systems.controllers",
    "Wiring": "sot2_drake.systems.registry",
    "ControllerPorts": "sot2_drake.systems.registry",
    "SinusoidReference": "sot2_drake.systems.reference",
    "MinimumJerkReference": "sot2_drake.systems.reference",
    "UniformTorqueNoise": "sot2_drake.systems.disturbances",
    "ControlOutage": "sot2_drake.systems.disturbances",
    "CommandDelay": "sot2_drake.systems.disturbances",
    "MeasurementNoise": "sot2_drake.systems.disturbances",
    "load_scenario": "sot2_drake.scenario.schema",
    "build_diagram": "sot2_drake.scenario.wiring",
    "simulate": "sot2_drake.scenario.wiring",
    "check_information": "sot2_drake.scenario.information",
    "InformationLeak": "sot2_drake.scenario.information",
    "LearnedMemory": "sot2_drake.scenario.learned_memory",
    "load_memory": "sot2_drake.scenario.learned_memory",
}

__all__ = sorted(_PUBLIC)


def __getattr__(name: str) -> Any:
    module = _PUBLIC.get(name)
    if module is None:
        raise AttributeError(f"module 'sot2_drake' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_PUBLIC))
