"""Tests for sot2_drake.systems.arm: the Drake plants against the closed form of (16)-(19)
(paper_model)."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from pydrake.geometry import Role
from pydrake.multibody.tree import JointActuatorIndex, JointIndex
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from sot2_drake.core import paper_model as pm
from sot2_drake.core.paper_model import PaperArmParameters
from sot2_drake.systems.arm import (
    AXES,
    STANDARD_GRAVITY,
    ArmError,
    ArmFile,
    PaperArm,
    SerialChain,
    SerialLink,
    add_arm,
    coulomb_friction_vector,
    load_arm_plant,
    make_arm_plant,
    paper_arm_links,
    paper_arm_plant,
    serial_arm_urdf,
    serial_chain_links,
    serial_chain_plant,
    validate_serial_arm,
)
from sot2_drake.systems.friction import CoulombFriction

P = PaperArmParameters()

# Non-default parameters: every constant a1..a3, b1, b2, I1..I3 differs from Table 1. Link 1's
# length and centroid stay 0: the closed form (16)-(19) assumes link 1 lies on the base axis.
ALT = PaperArmParameters(
    link_masses=(7.0, 12.0, 4.5),
    link_lengths=(0.0, 0.7, 0.45),
    centroid_distances=(0.0, 0.3, 0.2),
    rotor_inertias=(1.1, 0.4, 0.7),
    coulomb_friction=(1.0, 2.0, 3.0),
    gravity=3.71,
    effort_limits=(50.0, 60.0, 70.0),
)


def _states(seed: int, n: int, dof: int = 3) -> list[tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(seed)
    return [(rng.uniform(-math.pi, math.pi, dof), rng.uniform(-3.0, 3.0, dof)) for _ in range(n)]


def _assert_close(actual, expected, tol: float = 1e-9, what: str = "") -> None:
    """Absolute tolerance ``tol``, or relative to the expected magnitude when that exceeds 1."""
    actual, expected = np.asarray(actual), np.asarray(expected)
    scale = max(1.0, float(np.max(np.abs(expected))))
    err = float(np.max(np.abs(actual - expected)))
    assert err <= tol * scale, f"{what}: error {err:.3g} > {tol:g} x {scale:.3g}"


class _Dynamics:
    """A plant with one context: H(q), c(q, v) = C(q, v) v and G(q) at a state."""

    def __init__(self, plant) -> None:
        self.plant = plant
        self.context = plant.CreateDefaultContext()

    def _set(self, q, v=None) -> None:
        self.plant.SetPositions(self.context, q)
        self.plant.SetVelocities(
            self.context, np.zeros(self.plant.num_velocities()) if v is None else v
        )

    def H(self, q) -> np.ndarray:
        self._set(q)
        return self.plant.CalcMassMatrix(self.context)

    def c(self, q, v) -> np.ndarray:
        self._set(q, v)
        return self.plant.CalcBiasTerm(self.context)

    def G(self, q) -> np.ndarray:
        self._set(q)
        return -self.plant.CalcGravityGeneralizedForces(self.context)

    def C(self, q, v) -> np.ndarray:
        """Christoffel C(q, v), column j = [c(q, v + e_j) - c(q, v - e_j)] / 4
        (docs/equations.md, 'The sliding-mode controller')."""
        n = len(v)
        eye = np.eye(n)
        return np.column_stack(
            [(self.c(q, v + eye[j]) - self.c(q, v - eye[j])) / 4 for j in range(n)]
        )

    def H_dot(self, q, v, h: float = 1e-5) -> np.ndarray:
        """dH/dt along q̇ = v, by a central difference of the plant's own mass matrix."""
        return (self.H(q + h * v) - self.H(q - h * v)) / (2.0 * h)


def _end_point(plant, context, q, l3: float) -> np.ndarray:
    plant.SetPositions(context, q)
    frame = plant.GetBodyByName("link3").body_frame()
    p = plant.CalcPointsPositions(
        context, frame, np.array([[l3], [0.0], [0.0]]), plant.world_frame()
    )
    return p[:, 0]


def _wrap(a) -> np.ndarray:
    return (np.asarray(a) + math.pi) % (2.0 * math.pi) - math.pi


# ---------------------------------------------------------------------------------------------
# 1. Dynamics of the paper's arm against (16), (17), (19)


@pytest.mark.parametrize("params", [P, ALT], ids=["table1", "non_default"])
def test_plant_dynamics_match_closed_form(params: PaperArmParameters) -> None:
    dyn = _Dynamics(paper_arm_plant(params=params))
    assert dyn.plant.gravity_field().gravity_vector()[2] == pytest.approx(-params.gravity)
    for k, (q, v) in enumerate(_states(seed=1, n=120)):
        _assert_close(dyn.H(q), pm.mass_matrix(q, params), what=f"H, state {k}")
        _assert_close(dyn.c(q, v), pm.coriolis_matrix(q, v, params) @ v, what=f"Cv, state {k}")
        _assert_close(dyn.G(q), pm.gravity_vector(q, params), what=f"G, state {k}")


def test_parameters_flow_through_to_the_plant() -> None:
    """The non-default plant differs from Table 1's, so the match above is not a coincidence."""
    q, v = np.array([0.3, 0.4, -0.5]), np.array([1.0, -2.0, 0.5])
    table1, alt = _Dynamics(paper_arm_plant()), _Dynamics(paper_arm_plant(params=ALT))
    assert np.max(np.abs(table1.H(q) - alt.H(q))) > 1.0
    assert np.max(np.abs(table1.c(q, v) - alt.c(q, v))) > 1.0
    assert np.max(np.abs(table1.G(q) - alt.G(q))) > 10.0
    # Rotor inertias alone: H(q) changes by exactly diag(ΔI).
    bumped = replace(P, rotor_inertias=(4.62, 3.35, 2.95))
    _assert_close(_Dynamics(paper_arm_plant(params=bumped)).H(q) - table1.H(q), np.eye(3), 1e-12)
    # Masses scaled by s scale H - diag(I), C v and G by s.
    scaled = _Dynamics(paper_arm_plant(params=P.scaled(1.5)))
    rotor = np.diag(P.rotor_inertias)
    _assert_close(scaled.H(q) - rotor, 1.5 * (table1.H(q) - rotor))
    _assert_close(scaled.c(q, v), 1.5 * table1.c(q, v))
    _assert_close(scaled.G(q), 1.5 * table1.G(q))


@pytest.mark.parametrize(
    "plant_factory",
    [lambda: paper_arm_plant(), lambda: paper_arm_plant(params=ALT), lambda: serial_chain_plant(7)],
    ids=["paper_table1", "paper_non_default", "chain7"],
)
def test_hdot_minus_2c_is_skew_symmetric(plant_factory) -> None:
    dyn = _Dynamics(plant_factory())
    n = dyn.plant.num_velocities()
    for k, (q, v) in enumerate(_states(seed=2, n=25, dof=n)):
        H_dot, C = dyn.H_dot(q, v), dyn.C(q, v)
        N = H_dot - 2.0 * C
        scale = max(1.0, float(np.max(np.abs(H_dot))))
        assert np.max(np.abs(N + N.T)) <= 1e-6 * scale, f"state {k}: Hdot - 2C not skew"
        # The property has teeth: Hdot - C (for example) is not skew where the arm moves.
        if np.max(np.abs(H_dot)) > 1e-3:
            M = H_dot - C
            assert np.max(np.abs(M + M.T)) > 1e-4 * scale
        # C v recovers the bias term, and C is linear in v (C(q, 2v) = 2 C(q, v)).
        _assert_close(C @ v, dyn.c(q, v), what=f"C v, state {k}")
        _assert_close(dyn.C(q, 2.0 * v), 2.0 * C, 1e-8, what=f"C linear, state {k}")


@pytest.mark.parametrize("params", [P, ALT], ids=["table1", "non_default"])
def test_plant_christoffel_matrix_matches_closed_form(params: PaperArmParameters) -> None:
    dyn = _Dynamics(paper_arm_plant(params=params))
    for k, (q, v) in enumerate(_states(seed=3, n=30)):
        _assert_close(dyn.C(q, v), pm.coriolis_matrix(q, v, params), what=f"C, state {k}")


# ---------------------------------------------------------------------------------------------
# 2. Kinematics (1)-(3)


@pytest.mark.parametrize("params", [P, ALT], ids=["table1", "non_default"])
def test_plant_end_point_matches_forward_kinematics(params: PaperArmParameters) -> None:
    plant = paper_arm_plant(params=params)
    context = plant.CreateDefaultContext()
    l3 = params.link_lengths[2]
    for k, (q, _) in enumerate(_states(seed=4, n=120)):
        p = _end_point(plant, context, q, l3)
        _assert_close(p, pm.forward_kinematics(q, params), what=f"FK, state {k}")
        paper = pm.paper_forward_kinematics(pm.dynamics_to_paper_angles(q), params)
        _assert_close(p, paper, what=f"paper FK, state {k}")


def test_plant_end_point_at_known_postures() -> None:
    plant = paper_arm_plant()
    context = plant.CreateDefaultContext()
    # Stretched horizontally along +x; raised vertically; base turned by 90° with the elbow up.
    _assert_close(_end_point(plant, context, [0.0, 0.0, 0.0], 1.0), [2.0, 0.0, 0.0], 1e-12)
    _assert_close(_end_point(plant, context, [0.0, math.pi / 2, 0.0], 1.0), [0.0, 0.0, 2.0], 1e-12)
    _assert_close(
        _end_point(plant, context, [math.pi / 2, 0.0, math.pi / 2], 1.0), [0.0, 1.0, 1.0], 1e-12
    )


@pytest.mark.parametrize("params", [P, ALT], ids=["table1", "non_default"])
def test_inverse_kinematics_round_trips_through_the_plant(params: PaperArmParameters) -> None:
    plant = paper_arm_plant(params=params)
    context = plant.CreateDefaultContext()
    l2, l3 = params.link_lengths[1], params.link_lengths[2]
    recovered = 0
    for k, (q, _) in enumerate(_states(seed=5, n=100)):
        point = _end_point(plant, context, q, l3)
        reach = l2 * math.cos(q[1]) + l3 * math.cos(q[1] + q[2])
        for elbow in (+1, -1):
            for base_branch in (+1, -1):
                qi = pm.inverse_kinematics(point, params, elbow=elbow, base_branch=base_branch)
                where = f"state {k}, elbow {elbow}, base {base_branch}"
                _assert_close(_end_point(plant, context, qi, l3), point, what=where)
                assert elbow * math.sin(qi[2]) >= -1e-12, where
                # The paper's own inverse: its elbow sign is minus the dynamics one (q3' = -q3).
                qp = pm.paper_inverse_kinematics(
                    point, params, elbow=-elbow, base_branch=base_branch
                )
                qd = pm.paper_to_dynamics_angles(qp)
                _assert_close(_end_point(plant, context, qd, l3), point, what="paper " + where)
                _assert_close(_wrap(qd - qi), np.zeros(3), 1e-9, what="paper vs dynamics " + where)
                # On q's own branch (away from singular postures) the angles come back.
                on_branch = elbow * math.sin(q[2]) > 1e-3 and base_branch * reach > 1e-3
                if on_branch:
                    _assert_close(_wrap(qi - q), np.zeros(3), 1e-8, what="angles " + where)
                    recovered += 1
    assert recovered >= 80  # nearly every sample sits on exactly one branch pair


# ---------------------------------------------------------------------------------------------
# 3. Coulomb friction


def _spinning_joint(inertia: float, friction: float, smoothing: float):
    """One massless link on a vertical rotor under friction only; returns (diagram, plant, log)."""
    builder = DiagramBuilder()
    link = SerialLink(
        mass=0.0,
        length=0.5,
        centroid=0.0,
        rotor_inertia=inertia,
        axis="z",
        coulomb_friction=friction,
        effort_limit=10.0,
    )
    recipe = SerialChain((link,), gravity=0.0)
    plant, _ = add_arm(builder, recipe)
    friction_system = builder.AddSystem(
        CoulombFriction(coulomb_friction_vector(recipe, plant.num_velocities()), smoothing)
    )
    builder.Connect(plant.get_state_output_port(), friction_system.get_input_port(0))
    builder.Connect(
        friction_system.get_output_port(0), plant.get_applied_generalized_force_input_port()
    )
    zero = builder.AddSystem(ConstantVectorSource(np.zeros(1)))
    builder.Connect(zero.get_output_port(), plant.get_actuation_input_port())
    log = LogVectorOutput(plant.get_state_output_port(), builder, publish_period=5e-4)
    return builder.Build(), plant, log


def _spin_down(omega0: float, smoothing: float, inertia: float = 0.4, friction: float = 1.5):
    diagram, plant, log = _spinning_joint(inertia, friction, smoothing)
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    plant.SetVelocities(plant.GetMyMutableContextFromRoot(context), [omega0])
    t_star = inertia * abs(omega0) / friction
    simulator.AdvanceTo(t_star + 0.3)
    data = log.FindLog(context)
    return t_star, data.sample_times(), data.data()[0], data.data()[1]


@pytest.mark.parametrize("omega0", [3.0, -3.0])
def test_exact_coulomb_friction_stops_the_joint_at_the_predicted_time(omega0: float) -> None:
    t_star, t, q, v = _spin_down(omega0, smoothing=0.0)
    assert t_star == pytest.approx(0.8)
    # Constant deceleration λ/I until the stop: v(t) = ω0 (1 - t/t*).
    before = t < t_star - 0.01
    # (v is linear in t: integrated to roundoff, observed 7.5e-14 rad/s)
    np.testing.assert_allclose(v[before], omega0 * (1.0 - t[before] / t_star), atol=1e-9)
    stopped = np.flatnonzero(np.sign(omega0) * v <= 1e-6)
    assert stopped.size > 0
    assert t[stopped[0]] == pytest.approx(t_star, abs=2e-3)
    # It stays stopped (the exact sign only chatters around zero: max |v| 6.0e-6 rad/s
    # observed) ...
    assert np.max(np.abs(v[t > t_star + 0.01])) < 2e-5
    # ... having travelled ½ ω0 t* (observed within 7.8e-7 rad).
    assert q[-1] == pytest.approx(0.5 * omega0 * t_star, abs=2.5e-6)


def test_smoothed_coulomb_friction_stops_the_joint_at_nearly_the_same_time() -> None:
    t_star, t, q, v = _spin_down(3.0, smoothing=1e-3)
    slow = np.flatnonzero(np.abs(v) < 1e-2)
    assert slow.size > 0
    assert t[slow[0]] == pytest.approx(t_star, abs=6e-3)  # observed 2.5 ms early
    assert np.max(np.abs(v[t > t_star + 0.05])) < 1e-12  # observed 8.8e-72: at rest
    assert q[-1] == pytest.approx(0.5 * 3.0 * t_star, abs=7e-7)  # observed off by 2.1e-7 rad


def test_coulomb_friction_output_is_minus_lambda_sign_v() -> None:
    lam = np.array([1.0, 2.0, 3.0, 4.0])
    state = np.array([0.1, 0.2, 0.3, 0.4, 0.5, 0.0, -2.0, 1e-9])  # q, then v
    exact = CoulombFriction(lam)
    context = exact.CreateDefaultContext()
    exact.get_input_port(0).FixValue(context, state)
    out = exact.get_output_port(0).Eval(context)
    np.testing.assert_array_equal(out, [-1.0, 0.0, 3.0, -4.0])  # sgn(0) = 0
    assert exact.get_input_port(0).get_name() == "state"
    assert exact.get_output_port(0).get_name() == "generalized_force"
    assert exact.get_input_port(0).size() == 8 and exact.get_output_port(0).size() == 4

    eps = 0.1
    smooth = CoulombFriction(lam, smoothing=eps)
    context = smooth.CreateDefaultContext()
    smooth.get_input_port(0).FixValue(context, state)
    np.testing.assert_allclose(
        smooth.get_output_port(0).Eval(context), -lam * np.tanh(state[4:] / eps), rtol=1e-15
    )
    # The same law as the closed form's F(v) of (18), with the opposite (right-hand-side) sign.
    v = np.array([0.5, 0.0, -2.0])
    exact3 = CoulombFriction(P.coulomb_friction)
    context = exact3.CreateDefaultContext()
    exact3.get_input_port(0).FixValue(context, np.concatenate([np.zeros(3), v]))
    np.testing.assert_array_equal(exact3.get_output_port(0).Eval(context), -pm.friction_torque(v))


@pytest.mark.parametrize(
    "args, match",
    [
        (([1.0, -1.0],), "coulomb_friction must be >= 0"),
        (([1.0, math.nan],), "finite"),
        (([[1.0, 2.0]],), "finite vector"),
        (([1.0], -1e-3), "smoothing"),
    ],
)
def test_coulomb_friction_rejects_bad_arguments(args, match: str) -> None:
    with pytest.raises(ArmError, match=match):
        CoulombFriction(*args)


def test_coulomb_friction_vector_broadcasts() -> None:
    np.testing.assert_array_equal(coulomb_friction_vector(PaperArm(ALT), 3), [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(coulomb_friction_vector(ArmFile("x.urdf"), 4), np.zeros(4))
    np.testing.assert_array_equal(coulomb_friction_vector(ArmFile("x.urdf", (2.5,)), 3), [2.5] * 3)


# ---------------------------------------------------------------------------------------------
# 4. The n-link chain


def test_seven_link_chain_builds_with_a_positive_definite_mass_matrix() -> None:
    plant = serial_chain_plant(7)
    assert plant.num_positions() == 7
    assert plant.num_velocities() == 7
    assert plant.num_actuators() == 7
    assert plant.is_finalized()
    dyn = _Dynamics(plant)
    for k, (q, _) in enumerate(_states(seed=6, n=50, dof=7)):
        H = dyn.H(q)
        np.testing.assert_allclose(H, H.T, atol=1e-12, err_msg=f"state {k}")
        # Rotor inertias (0.5 each) add to the diagonal; the links' part is positive semidefinite.
        assert np.min(np.linalg.eigvalsh(H)) > 0.0, f"state {k}"
        assert np.min(np.linalg.eigvalsh(H - 0.5 * np.eye(7))) > -1e-9, f"state {k}"
    # Default axes alternate z, -y, z, ...; every actuator drives its own joint.
    axes = [plant.GetJointByName(f"joint{i}").revolute_axis() for i in range(1, 8)]
    for i, axis in enumerate(axes):
        np.testing.assert_array_equal(axis, AXES["z" if i % 2 == 0 else "-y"])
    np.testing.assert_array_equal(plant.MakeActuationMatrix(), np.eye(7))
    validate_serial_arm(plant)


def test_chain_per_link_values_reach_the_plant() -> None:
    n = 4
    masses, rotors, limits = [1.0, 2.0, 3.0, 4.0], [0.1, 0.2, 0.3, 0.4], [10.0, 20.0, 30.0, 40.0]
    axes = ["x", "-z", "y", "-x"]
    plant = serial_chain_plant(
        n, mass=masses, rotor_inertia=rotors, effort_limit=limits, axes=axes, length=[0.3]
    )
    for i in range(n):
        actuator = plant.get_joint_actuator(JointActuatorIndex(i))
        assert actuator.effort_limit() == limits[i]
        assert actuator.default_rotor_inertia() == rotors[i]
        assert plant.GetBodyByName(f"link{i + 1}").default_mass() == masses[i]
        np.testing.assert_array_equal(
            plant.GetJointByName(f"joint{i + 1}").revolute_axis(), AXES[axes[i]]
        )
    # Massless links leave H = diag(rotor inertias) exactly.
    massless = _Dynamics(serial_chain_plant(n, mass=0.0, rotor_inertia=rotors))
    for q, v in _states(seed=7, n=5, dof=n):
        np.testing.assert_allclose(massless.H(q), np.diag(rotors), atol=1e-15)
        np.testing.assert_allclose(massless.c(q, v), np.zeros(n), atol=1e-15)


@pytest.mark.parametrize(
    "field, argument",
    [
        ("mass", "mass"),
        ("length", "length"),
        ("centroid", "centroid"),
        ("rotor_inertia", "rotor_inertia"),
        ("coulomb_friction", "coulomb_friction"),
        ("effort_limit", "effort_limit"),
        ("axes", "axes"),
    ],
)
def test_chain_per_link_list_of_wrong_length_raises_naming_the_field(
    field: str, argument: str
) -> None:
    value = ["z", "-y"] if argument == "axes" else [1.0, 2.0]
    with pytest.raises(ArmError, match=rf"^{field} has 2 entries; expected 1 or 7"):
        serial_chain_links(7, **{argument: value})
    with pytest.raises(ArmError, match=field):
        serial_chain_plant(7, **{argument: value})


def test_chain_rejects_unknown_axis_and_bad_values(tmp_path: Path) -> None:
    with pytest.raises(ArmError, match="axis must be one of"):
        serial_chain_links(3, axes=["z", "w", "y"])
    with pytest.raises(ArmError, match="axis must be one of"):
        serial_chain_plant(2, axes="q")
    with pytest.raises(ArmError, match="axis"):
        SerialLink(1.0, 1.0, 0.5, 0.1, "+z", 0.0, 1.0)
    with pytest.raises(ArmError, match="mass must be finite and >= 0"):
        serial_chain_links(2, mass=[1.0, -1.0])
    with pytest.raises(ArmError, match="rotor_inertia"):
        serial_chain_links(2, rotor_inertia=math.inf)
    with pytest.raises(ArmError, match="effort_limit must be > 0"):
        serial_chain_links(2, effort_limit=0.0)
    for n in (0, -1, 2.0):
        with pytest.raises(ArmError, match="n .number of links."):
            serial_chain_links(n)  # type: ignore[arg-type]
    with pytest.raises(ArmError, match="gravity"):
        make_arm_plant(SerialChain(tuple(serial_chain_links(2)), gravity=-1.0))
    with pytest.raises(ArmError, match="time_step"):
        serial_chain_plant(2, time_step=-1e-3)
    with pytest.raises(ArmError, match="coulomb_friction has 2 entries; expected 1 or 3"):
        path = _write(tmp_path, "paper.urdf", serial_arm_urdf(paper_arm_links()))
        make_arm_plant(ArmFile(str(path), friction=(1.0, 2.0)))


# ---------------------------------------------------------------------------------------------
# 5. URDF and SDFormat files


def _write(directory: Path, name: str, text: str) -> Path:
    path = directory / name
    path.write_text(text)
    return path


def _assert_same_dynamics(a, b, n_states: int = 25, seed: int = 8) -> None:
    da, db = _Dynamics(a), _Dynamics(b)
    assert a.num_velocities() == b.num_velocities()
    for k, (q, v) in enumerate(_states(seed, n_states, dof=a.num_velocities())):
        _assert_close(da.H(q), db.H(q), what=f"H, state {k}")
        _assert_close(da.c(q, v), db.c(q, v), what=f"Cv, state {k}")
        _assert_close(da.G(q), db.G(q), what=f"G, state {k}")


def _assert_same_actuators(a, b) -> None:
    assert a.num_actuators() == b.num_actuators()
    for i in range(a.num_actuators()):
        ua, ub = (
            a.get_joint_actuator(JointActuatorIndex(i)),
            b.get_joint_actuator(JointActuatorIndex(i)),
        )
        assert ua.effort_limit() == ub.effort_limit()
        assert ua.default_rotor_inertia() == ub.default_rotor_inertia()
        assert ua.joint().name() == ub.joint().name()


def test_paper_arm_urdf_loads_to_the_same_plant(tmp_path: Path) -> None:
    path = _write(tmp_path, "paper_arm.urdf", serial_arm_urdf(paper_arm_links(ALT)))
    # A file carries no gravity: load_arm_plant applies standard gravity, 9.81 m/s².
    loaded = load_arm_plant(path)
    assert loaded.gravity_field().gravity_vector()[2] == -STANDARD_GRAVITY
    direct = paper_arm_plant(params=replace(ALT, gravity=STANDARD_GRAVITY))
    _assert_same_dynamics(loaded, direct)
    _assert_same_actuators(loaded, direct)
    # With the paper's own gravity given to the file recipe it is the closed form again.
    loaded_g = make_arm_plant(ArmFile(str(path), gravity=ALT.gravity))
    _assert_same_dynamics(loaded_g, paper_arm_plant(params=ALT))
    dyn = _Dynamics(loaded_g)
    for q, v in _states(seed=9, n=20):
        _assert_close(dyn.H(q), pm.mass_matrix(q, ALT))
        _assert_close(dyn.c(q, v), pm.coriolis_matrix(q, v, ALT) @ v)
        _assert_close(dyn.G(q), pm.gravity_vector(q, ALT))


def test_chain_urdf_loads_to_the_same_plant(tmp_path: Path) -> None:
    links = serial_chain_links(
        4,
        mass=[3.0, 2.0, 1.5, 0.5],
        length=[0.5, 0.4, 0.3, 0.2],
        centroid=[0.25, 0.1, 0.3, 0.05],
        rotor_inertia=[0.6, 0.45, 0.3, 0.15],
        axes=["z", "-y", "x", "-z"],
        effort_limit=[100.0, 80.0, 60.0, 40.0],
    )
    path = _write(tmp_path, "chain4.urdf", serial_arm_urdf(links, robot_name="chain4"))
    loaded = load_arm_plant(path)
    direct = make_arm_plant(SerialChain(tuple(links)))
    assert loaded.num_positions() == 4 and loaded.num_actuators() == 4
    _assert_same_dynamics(loaded, direct)
    _assert_same_actuators(loaded, direct)
    # The rotor inertias are in the file: without them H would differ on the diagonal.
    bare = make_arm_plant(SerialChain(tuple(replace(link, rotor_inertia=0.0) for link in links)))
    q = np.array([0.1, 0.2, 0.3, 0.4])
    np.testing.assert_allclose(
        _Dynamics(loaded).H(q) - _Dynamics(bare).H(q), np.diag([0.6, 0.45, 0.3, 0.15]), atol=1e-12
    )


def _urdf_link(name: str) -> str:
    return (
        f'<link name="{name}"><inertial><origin xyz="0.1 0 0"/><mass value="1"/>'
        '<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>'
    )


def _urdf_joint(name: str, parent: str, child: str, kind: str = "continuous") -> str:
    return (
        f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
        '<origin xyz="0.2 0 0"/><axis xyz="0 0 1"/><limit effort="10"/></joint>'
    )


def _urdf_transmission(joint: str) -> str:
    return (
        f'<transmission name="t_{joint}"><type>transmission_interface/SimpleTransmission</type>'
        f'<joint name="{joint}"><hardwareInterface>EffortJointInterface</hardwareInterface>'
        f'</joint><actuator name="m_{joint}"/></transmission>'
    )


def _urdf(*parts: str) -> str:
    head = '<?xml version="1.0"?><robot name="r" xmlns:drake="http://drake.mit.edu">'
    return head + "".join(parts) + "</robot>"


_WELD = _urdf_joint("weld", "world", "base", "fixed")

BAD_URDFS = {
    "floating_base": (
        _urdf(
            _urdf_link("base"),
            _urdf_link("a"),
            _urdf_joint("free", "world", "base", "floating"),
            _urdf_joint("j1", "base", "a"),
            _urdf_transmission("j1"),
        ),
        r"joint 'free' is a floating joint \(a floating base\)",
    ),
    "branched": (
        _urdf(
            _urdf_link("base"),
            _urdf_link("a"),
            _urdf_link("b"),
            _WELD,
            _urdf_joint("j1", "base", "a"),
            _urdf_joint("j2", "base", "b"),
            _urdf_transmission("j1"),
            _urdf_transmission("j2"),
        ),
        r"body 'base' has more than one moving child; expected a serial chain",
    ),
    "unactuated": (
        _urdf(
            _urdf_link("base"),
            _urdf_link("a"),
            _urdf_link("b"),
            _WELD,
            _urdf_joint("j1", "base", "a"),
            _urdf_joint("j2", "a", "b"),
            _urdf_transmission("j1"),
        ),
        r"1 actuators for 2 degrees of freedom; expected a fully actuated arm",
    ),
    "ball_joint": (
        _urdf(
            _urdf_link("base"),
            _urdf_link("a"),
            _WELD,
            '<drake:joint name="j1" type="ball"><parent link="base"/><child link="a"/>'
            "</drake:joint>",
        ),
        r"0 actuators for 3 degrees of freedom",
    ),
    "second_free_body": (
        _urdf(
            _urdf_link("base"),
            _urdf_link("a"),
            _urdf_link("loose"),
            _urdf_joint("j1", "base", "a"),
            _urdf_transmission("j1"),
        ),
        r"8 positions but 7 velocities \(a floating base",
    ),
    "nothing_moves": (
        _urdf(_urdf_link("base"), _WELD),
        r"the model has no moving joint",
    ),
}


@pytest.mark.parametrize("case", sorted(BAD_URDFS))
def test_load_rejects_what_is_not_a_fixed_serial_actuated_arm(tmp_path: Path, case: str) -> None:
    text, message = BAD_URDFS[case]
    path = _write(tmp_path, f"{case}.urdf", text)
    with pytest.raises(ArmError, match=message) as error:
        load_arm_plant(path)
    assert str(path) in str(error.value)


def test_load_welds_an_unattached_root_to_the_world(tmp_path: Path) -> None:
    """A file that attaches its root to nothing is taken as a fixed-base arm, whatever the
    root's name (a floating base has to be declared, and is then rejected)."""
    for root in ("base", "base_link"):
        text = _urdf(
            _urdf_link(root),
            _urdf_link("a"),
            _urdf_joint("j1", root, "a"),
            _urdf_transmission("j1"),
        )
        plant = load_arm_plant(_write(tmp_path, f"{root}.urdf", text))
        assert plant.num_positions() == 1 and plant.num_velocities() == 1
        assert plant.GetBodyByName(root).is_floating_base_body() is False
        # The root does not move: it is welded at the world origin.
        context = plant.CreateDefaultContext()
        plant.SetPositions(context, [1.0])
        X = plant.EvalBodyPoseInWorld(context, plant.GetBodyByName(root))
        np.testing.assert_allclose(X.GetAsMatrix4(), np.eye(4), atol=1e-15)


def test_load_reports_missing_unknown_and_malformed_files(tmp_path: Path) -> None:
    with pytest.raises(ArmError, match="not found"):
        load_arm_plant(tmp_path / "nowhere.urdf")
    with pytest.raises(ArmError, match="not found"):
        load_arm_plant(tmp_path)  # a directory is not an arm file
    with pytest.raises(ArmError, match=r"expected a \.urdf or \.sdf file"):
        load_arm_plant(_write(tmp_path, "arm.txt", "<robot/>"))
    with pytest.raises(ArmError, match="cannot parse the arm"):
        load_arm_plant(_write(tmp_path, "broken.urdf", "<robot name='r'><link"))


_SDF_INERTIAL = (
    "<inertial><pose>{c} 0 0 0 0 0</pose><mass>{m}</mass><inertia><ixx>0</ixx><iyy>0</iyy>"
    "<izz>0</izz><ixy>0</ixy><ixz>0</ixz><iyz>0</iyz></inertia></inertial>"
)


def _two_link_sdf(second_effort: str = "<limit><effort>30</effort></limit>") -> str:
    return f"""<?xml version="1.0"?>
<sdf version="1.9" xmlns:drake="http://drake.mit.edu">
  <model name="two_link">
    <link name="base"/>
    <joint name="weld" type="fixed"><parent>world</parent><child>base</child></joint>
    <link name="link1">{_SDF_INERTIAL.format(c=0.2, m=2.0)}</link>
    <link name="link2"><pose>0.5 0 0 0 0 0</pose>{_SDF_INERTIAL.format(c=0.25, m=1.5)}</link>
    <joint name="joint1" type="revolute"><parent>base</parent><child>link1</child>
      <axis><xyz>0 0 1</xyz><limit><effort>40</effort></limit></axis>
      <drake:rotor_inertia>0.3</drake:rotor_inertia></joint>
    <joint name="joint2" type="revolute"><parent>link1</parent><child>link2</child>
      <axis><xyz>0 -1 0</xyz>{second_effort}</axis>
      <drake:rotor_inertia>0.2</drake:rotor_inertia></joint>
  </model>
</sdf>
"""


def test_sdformat_arm_loads(tmp_path: Path) -> None:
    plant = load_arm_plant(_write(tmp_path, "two_link.sdf", _two_link_sdf()))
    assert plant.num_positions() == 2 and plant.num_actuators() == 2
    limits = [plant.get_joint_actuator(JointActuatorIndex(i)).effort_limit() for i in range(2)]
    assert limits == [40.0, 30.0]
    # The same arm as a generated chain (z then -y axes, point masses, rotor inertias).
    chain = serial_chain_plant(
        2, mass=[2.0, 1.5], length=[0.5, 0.4], centroid=[0.2, 0.25], rotor_inertia=[0.3, 0.2]
    )
    _assert_same_dynamics(plant, chain, n_states=10)


def test_sdformat_effort_zero_means_unactuated_and_no_effort_means_unbounded(
    tmp_path: Path,
) -> None:
    """Observed with drake 1.51.1: an SDFormat joint without <effort> still gets an actuator,
    with an infinite effort limit; only an effort limit of 0 leaves the joint unactuated."""
    plant = load_arm_plant(_write(tmp_path, "no_effort.sdf", _two_link_sdf(second_effort="")))
    assert plant.num_actuators() == 2
    assert plant.get_joint_actuator(JointActuatorIndex(1)).effort_limit() == math.inf
    zero = _two_link_sdf(second_effort="<limit><effort>0</effort></limit>")
    with pytest.raises(ArmError, match=r"1 actuators for 2 degrees of freedom.*effort limit is 0"):
        load_arm_plant(_write(tmp_path, "zero_effort.sdf", zero))


# ---------------------------------------------------------------------------------------------
# 6. Visual geometry


def test_add_arm_registers_visual_geometry() -> None:
    builder = DiagramBuilder()
    plant, scene_graph = add_arm(builder, PaperArm())
    assert plant.geometry_source_is_registered()
    inspector = scene_graph.model_inspector()
    assert inspector.NumGeometriesWithRole(Role.kIllustration) > 0
    for i in (1, 2, 3):
        frame_id = plant.GetBodyFrameIdOrThrow(plant.GetBodyByName(f"link{i}").index())
        assert len(inspector.GetGeometries(frame_id, Role.kIllustration)) > 0, f"link{i}"
    assert plant.num_collision_geometries() == 0  # visuals only: no contact
    # Geometry does not change the dynamics.
    _assert_same_dynamics(plant, paper_arm_plant(), n_states=5)
    diagram = builder.Build()
    assert diagram.CreateDefaultContext() is not None


def test_standalone_plant_needs_no_scene_graph() -> None:
    plant = paper_arm_plant()
    assert not plant.geometry_source_is_registered()
    assert plant.num_collision_geometries() == 0
    context = plant.CreateDefaultContext()
    plant.get_actuation_input_port().FixValue(context, np.zeros(3))
    derivatives = plant.EvalTimeDerivatives(context).CopyToVector()
    assert derivatives.shape == (6,) and np.all(np.isfinite(derivatives))
    # Joints are named and ordered as the dynamics (16)-(19) expect.
    names = [plant.get_joint(JointIndex(i)).name() for i in range(plant.num_joints())]
    assert names == ["joint1", "joint2", "joint3"]
    for i, name in enumerate(names):
        assert plant.GetJointByName(name).velocity_start() == i


# ---------------------------------------------------------------------------------------------
# 7. Effort limits


@pytest.mark.parametrize("u1", [1e5, -1e5, 1500.0, -250.0])
def test_continuous_plant_clamps_actuation_to_the_effort_limit(u1: float) -> None:
    """Observed with drake 1.51.1: the continuous plant (time_step 0) saturates each actuator's
    input at ±effort_limit (2000 N·m here) before computing the accelerations."""
    plant = paper_arm_plant(time_step=0.0)
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, [0.2, 0.3, -0.4])
    plant.get_actuation_input_port().FixValue(context, np.array([u1, 0.0, 0.0]))
    # Joint 1 is decoupled at rest: h12 = h13 = 0, g1 = 0, c(q, 0) = 0, so q̈1 = u1 / h11.
    h11 = plant.CalcMassMatrix(context)[0, 0]
    vdot1 = plant.EvalTimeDerivatives(context).CopyToVector()[3]
    applied = float(np.clip(u1, -2000.0, 2000.0))
    assert vdot1 == pytest.approx(applied / h11, rel=1e-12)
    if abs(u1) > 2000.0:
        assert abs(vdot1) < 0.05 * abs(u1) / h11  # far from the unclamped u / inertia
    np.testing.assert_allclose(plant.get_net_actuation_output_port().Eval(context), [applied, 0, 0])


def test_effort_limit_comes_from_the_parameters_and_binds_in_both_plant_kinds() -> None:
    for time_step in (0.0, 1e-3):
        plant = paper_arm_plant(time_step=time_step, params=ALT)  # limits 50, 60, 70 N·m
        limits = [plant.get_joint_actuator(JointActuatorIndex(i)).effort_limit() for i in range(3)]
        assert limits == [50.0, 60.0, 70.0]
        context = plant.CreateDefaultContext()
        plant.SetPositions(context, [0.0, 0.3, -0.2])
        plant.get_actuation_input_port().FixValue(context, np.array([1e5, 0.0, 0.0]))
        h11 = plant.CalcMassMatrix(context)[0, 0]
        h = 1e-3
        Simulator(plant, context).AdvanceTo(h)
        # After one short step from rest, q̇1 ≈ h · 50 / h11 (not h · 1e5 / h11): observed
        # 1.2e-6 off (continuous) and 2e-16 (discrete)
        assert plant.GetVelocities(context)[0] == pytest.approx(h * 50.0 / h11, rel=3e-6)
