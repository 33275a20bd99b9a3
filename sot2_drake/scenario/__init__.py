"""Scenarios: the typed YAML schema and the one place a diagram is assembled from it.

:mod:`.schema` holds the dataclasses, their loading with Drake's ``yaml_load_typed`` and the
validation that names the offending key; :mod:`.wiring` turns a scenario into a Diagram
(``build_diagram``, ``add_loop_side``) and runs it (``simulate``). Imports systems and core.
"""
