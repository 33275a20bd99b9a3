"""Controllers by name: each builder adds its systems to a scenario's diagram.

:data:`CONTROLLERS` maps the names that ``--controller`` takes to builders (the interface is in
:mod:`sot2_drake.systems.registry`). Here are the paper's ``smc``, ``t1`` and ``t2``; the
baselines built from Drake's own controllers are in :mod:`sot2_drake.systems.baselines`. A user
adds a controller of their own with :func:`register_controller`, without editing the library.
"""


from pydrake.systems.framework import LeafSystem
from pydrake.systems.primitives import Adder

from sot2_drake.systems.adaptive import build_adaptive
from sot2_drake.systems.baselines import build_idc, build_pid
from sot2_drake.systems.integral import ErrorIntegral
from sot2_drake.systems.registry import (
    CONTROLLER_CONFIGS,
    ControllerBuilder,
    ControllerPorts,
    Wiring,
    check_config_type,
)
from sot2_drake.systems.smc import (
    SlidingModeController,
    SlidingModeControllerDiagram,
    make_sliding_mode_controller,
)


def add_sliding_mode_controller(
    wiring: Wiring,
) -> SlidingModeController | SlidingModeControllerDiagram:
    """Adds the scenario's SMC, with its own model of the arm (the scenario's
    ``controller_model``), wired to the reference and state: the compiled one when the model's
    tree can be compiled (:func:`~sot2_drake.systems.smc.make_sliding_mode_controller`)."""
    config = wiring.scenario.smc
    builder = wiring.builder
    with wiring.section("controller_model"):
        model = wiring.controller_model.arm_model()
    with wiring.section("smc"):
        smc = make_sliding_mode_controller(
            model,
            surface_gain=config.surface_gain,
            feedback_gain=config.feedback_gain,
            period=wiring.scenario.control_period,
        )
    builder.AddNamedSystem("smc", smc)
    builder.Connect(wiring.estimated_state, smc.GetInputPort("estimated_state"))
    builder.Connect(wiring.desired_state, smc.GetInputPort("desired_state"))
    builder.Connect(wiring.desired_acceleration, smc.GetInputPort("desired_acceleration"))
    return smc


def _build_smc(wiring: Wiring) -> ControllerPorts:
    smc = add_sliding_mode_controller(wiring)
    return ControllerPorts(
        smc.GetOutputPort("generalized_force"),
        {"sliding_surface": smc.GetOutputPort("sliding_surface")},
    )


def _fuzzy_controller(type2: bool) -> ControllerBuilder:
    """SMC + self-organizing fuzzy compensation: τ = τ_smc + u_c (docs/equations.md, 'The
    sliding-mode controller')."""

    def build(wiring: Wiring) -> ControllerPorts:
        n = wiring.num_joints
        smc = add_sliding_mode_controller(wiring)
        config = wiring.scenario.fuzzy
        with wiring.section("fuzzy"):
            effort = wiring.effort_limits
            model = (None if config.resolved()["residual_learning"] == "none"
                     else wiring.controller_model.arm_model())
            compensator = config.make_compensator(
                n, wiring.scenario.control_period, type2=type2, effort_limits=effort,
                surface_gain=smc.surface_gain, feedback_gain=smc.feedback_gain, model=model)
        name = "t2_compensator" if type2 else "t1_compensator"
        ports = _smc_plus_compensation(wiring, smc, compensator, name)
        if compensator.HasInputPort("desired_acceleration"):
            wiring.builder.Connect(wiring.desired_acceleration,
                                   compensator.GetInputPort("desired_acceleration"))
        if compensator.HasInputPort("commanded_torque"):
            ports.commanded_torque_inputs.append(compensator.GetInputPort("commanded_torque"))
            ports.reported_torque_inputs.append(compensator.GetInputPort("reported_torque"))
            ports.command_limited_inputs.append(compensator.GetInputPort("command_limited"))
        ports.diagnostics["num_rules"] = compensator.GetOutputPort("num_rules")
        ports.diagnostics["index"] = compensator.GetOutputPort("index")
        return ports

    return build


def _smc_plus_compensation(
    wiring: Wiring, smc: SlidingModeController | SlidingModeControllerDiagram,
    compensator: LeafSystem, name: str,
) -> ControllerPorts:
    """τ = τ_smc + u_c: adds ``compensator`` (inputs estimated_state, desired_state; output
    compensation) and the Adder; the diagnostics every compensated SMC logs."""
    builder, n = wiring.builder, wiring.num_joints
    builder.AddNamedSystem(name, compensator)
    builder.Connect(wiring.estimated_state, compensator.GetInputPort("estimated_state"))
    builder.Connect(wiring.desired_state, compensator.GetInputPort("desired_state"))
    total = builder.AddNamedSystem("smc_plus_compensation", Adder(2, n))
    builder.Connect(smc.GetOutputPort("generalized_force"), total.get_input_port(0))
    builder.Connect(compensator.GetOutputPort("compensation"), total.get_input_port(1))
    return ControllerPorts(
        total.get_output_port(),
        {
            "sliding_surface": smc.GetOutputPort("sliding_surface"),
            "smc_torque": smc.GetOutputPort("generalized_force"),
            "compensation": compensator.GetOutputPort("compensation"),
        },
    )


def _build_smc_i(wiring: Wiring) -> ControllerPorts:
    """SMC + a discrete integral (:class:`ErrorIntegral`), the one-rule network written out:
    gain, limit and signal default to the fuzzy compensator's (``smc_i:`` overrides them; with
    ``fuzzy.learning_fraction`` μ the gain is μ·P_i, the one-rule net's rate in the arm's units)."""
    scenario, n = wiring.scenario, wiring.num_joints
    smc = add_sliding_mode_controller(wiring)
    config, fuzzy = scenario.smc_i, scenario.fuzzy.resolved()
    with wiring.section("smc_i"):
        limit = (config.limit if config.limit is not None
                 else scenario.fuzzy.weight_limits(wiring.effort_limits))
        integral = ErrorIntegral(
            n,
            gain=config.gain if config.gain else (
                fuzzy["eta_weight"] if fuzzy["learning_fraction"] is None
                else fuzzy["learning_fraction"] * smc.feedback_gain),
            period=scenario.control_period,
            limit=limit,
            signal=config.signal if config.signal is not None else fuzzy["learning_signal"],
            surface_gain=smc.surface_gain,
        )
    return _smc_plus_compensation(wiring, smc, integral, "smc_integral")


CONTROLLERS: dict[str, ControllerBuilder] = {
    "smc": _build_smc,
    "smc_i": _build_smc_i,
    "t1": _fuzzy_controller(type2=False),
    "t2": _fuzzy_controller(type2=True),
    "idc": build_idc,
    "pid": build_pid,
    "adaptive": build_adaptive,
}
"""Controller name → builder. Other modules register theirs here."""


def register_controller(
    name: str, builder: ControllerBuilder, *, config: type | None = None, replace: bool = False
) -> None:
    """Makes ``builder`` available as ``controller: NAME`` in scenarios and ``--controller``.

    ``config``, a dataclass whose fields all have defaults, gives the controller a typed block
    of its own in scenarios, ``controllers: {NAME: {key: value, ...}}``: the loader checks its
    keys and reads it with Drake's ``yaml_load_typed`` against ``config`` (as every built-in
    block), an absent block is ``config()``, and the builder reads it with
    ``wiring.controller_config()``. A ``check()`` method on it, if any, is called when a
    scenario is validated (a ``ValueError`` from it names the block).

    Raises ``ValueError`` if ``name`` is taken (unless ``replace``) or is not an identifier-like
    string, if ``builder`` is not callable, or if ``config`` is not such a dataclass.
    """
    if not (isinstance(name, str) and name.replace("_", "").isalnum()):
        raise ValueError(f"controller name must be letters, digits and '_', got {name!r}")
    if not callable(builder):
        raise ValueError(f"controller builder for {name!r} must be callable, got {builder!r}")
    if name in CONTROLLERS and not replace:
        raise ValueError(f"controller {name!r} is already registered (replace=True to override)")
    if config is not None:
        check_config_type(name, config)
    CONTROLLERS[name] = builder
    CONTROLLER_CONFIGS.pop(name, None)
    if config is not None:
        CONTROLLER_CONFIGS[name] = config
