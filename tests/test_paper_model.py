"""Tests for sot2_drake.core.paper_model: the paper's closed-form arm (Table 1, (16)-(19);
docs/equations.md, 'The arm')."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from sot2_drake.core import paper_model as pm
from sot2_drake.core.paper_model import PaperArmParameters

P = PaperArmParameters()
N_SAMPLES = 150


def _random_states(seed: int, n: int = N_SAMPLES) -> list[tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(seed)
    return [(rng.uniform(-math.pi, math.pi, 3), rng.uniform(-3.0, 3.0, 3)) for _ in range(n)]


def _angle_close(a: np.ndarray, b: np.ndarray, atol: float = 1e-9) -> bool:
    d = (np.asarray(a) - np.asarray(b) + math.pi) % (2.0 * math.pi) - math.pi
    return bool(np.all(np.abs(d) < atol))


def _dH_dq(q: np.ndarray, p: PaperArmParameters, eps: float = 1e-5) -> np.ndarray:
    """dH/dq_i by central differences; result[i] = dH/dq_i."""
    out = np.empty((3, 3, 3))
    for i in range(3):
        dq = np.zeros(3)
        dq[i] = eps
        out[i] = (pm.mass_matrix(q + dq, p) - pm.mass_matrix(q - dq, p)) / (2.0 * eps)
    return out


# ---------------------------------------------------------------------------------------------
# Parameters


def test_table1_constants() -> None:
    assert P.link_masses == (34.0, 30.0, 26.0)
    assert P.link_lengths == (0.0, 1.0, 1.0)
    assert P.centroid_distances == (0.0, 0.6, 0.5)
    assert P.rotor_inertias == (3.62, 2.35, 1.95)
    assert P.coulomb_friction == (5.0, 5.0, 5.0)
    assert P.gravity == 9.8
    assert P.effort_limits == (2000.0, 2000.0, 2000.0)
    assert P.a1 == pytest.approx(36.8)
    assert P.a2 == pytest.approx(6.5)
    assert P.a3 == pytest.approx(13.0)
    assert P.b1 == pytest.approx(431.2)
    assert P.b2 == pytest.approx(127.4)
    assert pm.DEFAULT_PARAMETERS == P


def test_parameters_are_frozen_coerced_and_hashable() -> None:
    p = PaperArmParameters(link_masses=[1, 2, 3], gravity=9)  # type: ignore[arg-type]
    assert p.link_masses == (1.0, 2.0, 3.0)
    assert isinstance(p.link_masses, tuple)
    assert isinstance(p.gravity, float)
    hash(p)
    with pytest.raises(AttributeError):
        p.gravity = 1.0  # type: ignore[misc]


def test_scaled_scales_masses_only() -> None:
    s = P.scaled(1.2)
    assert s.link_masses == pytest.approx((34.0 * 1.2, 30.0 * 1.2, 26.0 * 1.2))
    assert s.rotor_inertias == P.rotor_inertias
    assert s.link_lengths == P.link_lengths
    assert s.a1 == pytest.approx(1.2 * P.a1)
    assert s.b2 == pytest.approx(1.2 * P.b2)
    assert P.link_masses == (34.0, 30.0, 26.0)  # original untouched
    for bad in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(ValueError, match="mass_scale"):
            P.scaled(bad)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("link_masses", (34.0, 0.0, 26.0)),
        ("link_masses", (34.0, 30.0)),
        ("link_masses", (34.0, math.nan, 26.0)),
        ("link_masses", 5.0),
        ("link_lengths", (0.0, 0.0, 1.0)),
        ("link_lengths", (0.0, 1.0, 0.0)),
        ("link_lengths", (-1.0, 1.0, 1.0)),
        ("centroid_distances", (0.0, -0.6, 0.5)),
        ("centroid_distances", (0.2, 0.6, 0.5)),
        ("link_lengths", (0.3, 1.0, 1.0)),
        ("centroid_distances", (0.0, 0.6, math.inf)),
        ("rotor_inertias", (3.62, 0.0, 1.95)),
        ("rotor_inertias", (1.0, 2.0, 3.0, 4.0)),
        ("coulomb_friction", (5.0, -5.0, 5.0)),
        ("gravity", -9.8),
        ("gravity", math.nan),
        ("gravity", "down"),
        ("effort_limits", (2000.0, 0.0, 2000.0)),
        ("effort_limits", ("a", 1.0, 1.0)),
    ],
)
def test_parameter_validation_names_field(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=field):
        PaperArmParameters(**{field: value})  # type: ignore[arg-type]


def test_zero_friction_and_gravity_allowed() -> None:
    p = PaperArmParameters(coulomb_friction=(0.0, 0.0, 0.0), gravity=0.0)
    assert np.all(pm.gravity_vector([0.1, 0.2, 0.3], p) == 0.0)
    assert np.all(pm.friction_torque([1.0, -1.0, 2.0], p) == 0.0)


# ---------------------------------------------------------------------------------------------
# Dynamics (16)-(19)


def test_mass_matrix_known_values() -> None:
    h = pm.mass_matrix([0.0, 0.0, 0.0])
    # Straight horizontal arm: h11 = I1 + a1 + a2 + 2 a3.
    assert h[0, 0] == pytest.approx(3.62 + 36.8 + 6.5 + 26.0)
    assert h[1, 1] == pytest.approx(2.35 + 36.8 + 6.5 + 26.0)
    assert h[1, 2] == pytest.approx(6.5 + 13.0)
    assert h[2, 2] == pytest.approx(1.95 + 6.5)
    assert h[0, 1] == h[0, 2] == h[1, 0] == h[2, 0] == 0.0
    # Arm straight up: only the rotor inertia resists base rotation.
    assert pm.mass_matrix([0.3, math.pi / 2, 0.0])[0, 0] == pytest.approx(3.62)


def test_mass_matrix_symmetric_positive_definite() -> None:
    for q, _ in _random_states(1):
        h = pm.mass_matrix(q)
        assert np.array_equal(h, h.T)
        assert np.linalg.eigvalsh(h).min() > 0.0


def test_hdot_minus_2c_skew_symmetric() -> None:
    eps = 1e-6
    for q, v in _random_states(2):
        hdot = (pm.mass_matrix(q + eps * v) - pm.mass_matrix(q - eps * v)) / (2.0 * eps)
        n = hdot - 2.0 * pm.coriolis_matrix(q, v)
        assert np.max(np.abs(n + n.T)) < 1e-6
        # Not trivially zero: the test exercises a non-zero matrix.
    assert np.max(np.abs(n)) > 1e-3


def test_coriolis_matches_numerical_christoffel_symbols() -> None:
    for q, v in _random_states(3):
        dh = _dH_dq(q, P)  # dh[i, k, j] = d h_kj / d q_i
        c_num = np.zeros((3, 3))
        for k in range(3):
            for j in range(3):
                c_num[k, j] = sum(
                    0.5 * (dh[i, k, j] + dh[j, k, i] - dh[k, i, j]) * v[i] for i in range(3)
                )
        c = pm.coriolis_matrix(q, v)
        assert np.max(np.abs(c - c_num)) < 1e-6
        assert np.max(np.abs(c @ v - c_num @ v)) < 1e-6


def test_coriolis_symmetric_in_velocity_arguments() -> None:
    rng = np.random.default_rng(4)
    for q, v in _random_states(5, 30):
        w = rng.uniform(-3.0, 3.0, 3)
        assert np.allclose(pm.coriolis_matrix(q, v) @ w, pm.coriolis_matrix(q, w) @ v)


def test_gravity_is_gradient_of_potential() -> None:
    eps = 1e-6
    p = P.scaled(0.7)
    for q, _ in _random_states(6):
        grad = np.array(
            [
                (pm.potential_energy(q + eps * e, p) - pm.potential_energy(q - eps * e, p))
                / (2.0 * eps)
                for e in np.eye(3)
            ]
        )
        m2, m3 = p.link_masses[1], p.link_masses[2]
        v_ref = 9.8 * (
            m2 * 0.6 * math.sin(q[1]) + m3 * (math.sin(q[1]) + 0.5 * math.sin(q[1] + q[2]))
        )
        assert pm.potential_energy(q, p) == pytest.approx(v_ref)
        assert np.max(np.abs(pm.gravity_vector(q, p) - grad)) < 1e-6


def test_gravity_known_values() -> None:
    assert np.allclose(pm.gravity_vector([0.0, 0.0, 0.0]), [0.0, 431.2 + 127.4, 127.4])
    assert np.allclose(pm.gravity_vector([1.0, math.pi / 2, 0.0]), [0.0, 0.0, 0.0], atol=1e-12)


def test_kinetic_energy_equals_point_masses_plus_rotors() -> None:
    eps = 1e-6
    m2, m3 = P.link_masses[1], P.link_masses[2]
    inertias = np.array(P.rotor_inertias)
    for q, v in _random_states(7):
        cent = pm.link_centroid_positions(q)
        vel = pm.link_centroid_positions(q + eps * v) - pm.link_centroid_positions(q - eps * v)
        vel /= 2.0 * eps
        t_ref = 0.5 * (m2 * vel[0] @ vel[0] + m3 * vel[1] @ vel[1] + inertias @ (v * v))
        assert pm.kinetic_energy(q, v) == pytest.approx(t_ref, rel=1e-8, abs=1e-8)
        assert 0.5 * v @ pm.mass_matrix(q) @ v == pytest.approx(t_ref, rel=1e-8, abs=1e-8)
        # The centroids lie on the kinematic chain used by forward_kinematics.
        p3 = replace(P, link_lengths=(0.0, 1.0, P.centroid_distances[2]))
        assert np.allclose(cent[1], pm.forward_kinematics(q, p3))
        elbow = np.array(
            [math.cos(q[1]) * math.cos(q[0]), math.cos(q[1]) * math.sin(q[0]), math.sin(q[1])]
        )
        assert np.allclose(cent[0], P.centroid_distances[1] * elbow)


def test_energy_balance_of_inverse_dynamics() -> None:
    """d/dt (T + V) = v^T (tau - F) along any trajectory, tau from inverse_dynamics."""
    rng = np.random.default_rng(8)
    dt = 1e-5
    for q0, v0 in _random_states(9, 40):
        a = rng.uniform(-5.0, 5.0, 3)

        def energy(t: float, q0=q0, v0=v0, a=a) -> float:
            q = q0 + v0 * t + 0.5 * a * t * t
            return pm.kinetic_energy(q, v0 + a * t) + pm.potential_energy(q)

        de_dt = (energy(dt) - energy(-dt)) / (2.0 * dt)
        tau = pm.inverse_dynamics(q0, v0, a)
        power = v0 @ (tau - pm.friction_torque(v0))
        assert de_dt == pytest.approx(power, rel=1e-6, abs=1e-5)


def test_inverse_dynamics_is_sum_of_terms() -> None:
    q, v, a = np.array([0.1, 0.7, -0.4]), np.array([0.5, -1.0, 2.0]), np.array([1.0, 2.0, 3.0])
    expected = (
        pm.mass_matrix(q) @ a
        + pm.coriolis_matrix(q, v) @ v
        + pm.gravity_vector(q)
        + pm.friction_torque(v)
    )
    assert np.allclose(pm.inverse_dynamics(q, v, a), expected)
    smooth = pm.inverse_dynamics(q, v, a, friction_smoothing=0.1)
    assert np.allclose(
        smooth - expected, pm.friction_torque(v, smoothing=0.1) - pm.friction_torque(v)
    )


def test_friction_sign_and_smoothing() -> None:
    p = replace(P, coulomb_friction=(5.0, 4.0, 3.0))
    assert np.array_equal(pm.friction_torque([2.0, -3.0, 0.0], p), [5.0, -4.0, 0.0])
    v = np.array([0.01, -0.2, 1.0])
    f = pm.friction_torque(v, p, smoothing=0.05)
    assert np.allclose(f, np.array([5.0, 4.0, 3.0]) * np.tanh(v / 0.05))
    assert np.all(np.abs(f) <= np.array([5.0, 4.0, 3.0]))
    assert abs(f[0]) < 5.0
    assert np.allclose(pm.friction_torque(-v, p, smoothing=0.05), -f)
    assert np.allclose(pm.friction_torque(v, p, smoothing=1e-6), [5.0, -4.0, 3.0])
    assert np.array_equal(pm.friction_torque(np.zeros(3), p, smoothing=0.1), np.zeros(3))
    for bad in (-0.1, math.nan):
        with pytest.raises(ValueError, match="smoothing"):
            pm.friction_torque(v, p, smoothing=bad)


def test_input_shape_validation() -> None:
    with pytest.raises(ValueError, match="q"):
        pm.mass_matrix([0.0, 0.0])
    with pytest.raises(ValueError, match="v"):
        pm.coriolis_matrix(np.zeros(3), np.zeros(4))
    with pytest.raises(ValueError, match="point"):
        pm.inverse_kinematics([1.0, math.nan, 0.0])


# ---------------------------------------------------------------------------------------------
# Kinematics (1)-(3)


def test_forward_kinematics_known_postures() -> None:
    assert np.allclose(pm.forward_kinematics([0.0, 0.0, 0.0]), [2.0, 0.0, 0.0])
    assert np.allclose(pm.forward_kinematics([0.0, math.pi / 2, 0.0]), [0.0, 0.0, 2.0])
    assert np.allclose(pm.forward_kinematics([math.pi / 2, 0.0, 0.0]), [0.0, 2.0, 0.0])
    # Link 2 vertical, link 3 bent down to horizontal (q3 = -pi/2).
    assert np.allclose(pm.forward_kinematics([0.0, math.pi / 2, -math.pi / 2]), [1.0, 0.0, 1.0])
    # The paper's literal form, theta2 from the vertical: same postures.
    assert np.allclose(pm.paper_forward_kinematics([0.0, 0.0, 0.0]), [0.0, 0.0, 2.0])
    assert np.allclose(pm.paper_forward_kinematics([0.0, math.pi / 2, 0.0]), [2.0, 0.0, 0.0])
    assert np.allclose(pm.paper_forward_kinematics([0.0, 0.0, math.pi / 2]), [1.0, 0.0, 1.0])


def test_paper_angle_conversion() -> None:
    assert np.allclose(pm.dynamics_to_paper_angles([0.2, 0.0, 0.5]), [0.2, math.pi / 2, -0.5])
    p_long = replace(P, link_lengths=(0.0, 1.3, 0.7))
    for q, _ in _random_states(10):
        qp = pm.dynamics_to_paper_angles(q)
        assert np.allclose(pm.paper_to_dynamics_angles(qp), q, atol=1e-15)
        assert np.allclose(pm.dynamics_to_paper_angles(pm.paper_to_dynamics_angles(q)), q)
        for p in (P, p_long):
            assert np.allclose(pm.paper_forward_kinematics(qp, p), pm.forward_kinematics(q, p))


def _reference_branches(q: np.ndarray, p: PaperArmParameters) -> tuple[int, int]:
    l2, l3 = p.link_lengths[1], p.link_lengths[2]
    r = l2 * math.cos(q[1]) + l3 * math.cos(q[1] + q[2])
    return (1 if math.sin(q[2]) >= 0 else -1), (1 if r >= 0 else -1)


@pytest.mark.parametrize("lengths", [(0.0, 1.0, 1.0), (0.0, 1.3, 0.7)])
def test_inverse_of_forward_round_trips_on_all_branches(
    lengths: tuple[float, float, float],
) -> None:
    p = replace(P, link_lengths=lengths)
    seen: set[tuple[int, int]] = set()
    for q, _ in _random_states(11, 200):
        point = pm.forward_kinematics(q, p)
        if abs(math.sin(q[2])) < 0.05 or math.hypot(point[0], point[1]) < 0.05:
            continue  # near an elbow or base singularity the branch is ill-defined
        elbow, base = _reference_branches(q, p)
        seen.add((elbow, base))
        q_ik = pm.inverse_kinematics(point, p, elbow=elbow, base_branch=base)
        assert _angle_close(q_ik, q, atol=1e-8)
        assert np.all((q_ik >= -math.pi) & (q_ik < math.pi))
        # The other elbow reaches the same point with the opposite sign of sin q3.
        q_other = pm.inverse_kinematics(point, p, elbow=-elbow, base_branch=base)
        assert math.sin(q_other[2]) * elbow < 0
        assert np.allclose(pm.forward_kinematics(q_other, p), point, atol=1e-9)
    assert seen == {(1, 1), (1, -1), (-1, 1), (-1, -1)}


def test_forward_of_inverse_returns_point() -> None:
    rng = np.random.default_rng(12)
    count = 0
    while count < 100:
        point = rng.uniform(-2.0, 2.0, 3)
        if np.linalg.norm(point) > 2.0:
            continue
        count += 1
        for elbow in (1, -1):
            for base in (1, -1):
                q = pm.inverse_kinematics(point, P, elbow=elbow, base_branch=base)
                assert np.allclose(pm.forward_kinematics(q, P), point, atol=1e-9)
                qp = pm.paper_inverse_kinematics(point, P, elbow=elbow, base_branch=base)
                assert np.allclose(pm.paper_forward_kinematics(qp, P), point, atol=1e-9)
                # Paper elbow e is the dynamics elbow -e (q3' = -q3).
                q_dyn = pm.inverse_kinematics(point, P, elbow=-elbow, base_branch=base)
                assert _angle_close(qp, pm.dynamics_to_paper_angles(q_dyn), atol=1e-9)


def test_inverse_kinematics_special_points() -> None:
    q = pm.inverse_kinematics([0.0, 0.0, 1.5])
    assert q[0] == 0.0
    assert np.allclose(pm.forward_kinematics(q), [0.0, 0.0, 1.5])
    # Folded arm at the shoulder (reachable since l2 = l3).
    q = pm.inverse_kinematics([0.0, 0.0, 0.0])
    assert np.allclose(pm.forward_kinematics(q), 0.0, atol=1e-12)
    # Full stretch, on the workspace boundary.
    q = pm.inverse_kinematics([0.0, 2.0, 0.0])
    assert np.allclose(q, [math.pi / 2, 0.0, 0.0])
    q = pm.inverse_kinematics([0.0, 2.0, 0.0], base_branch=-1)
    assert np.allclose(pm.forward_kinematics(q), [0.0, 2.0, 0.0])
    assert q[0] == pytest.approx(-math.pi / 2)


def test_inverse_kinematics_rejects_unreachable_and_bad_branches() -> None:
    with pytest.raises(ValueError, match=r"point .*unreachable"):
        pm.inverse_kinematics([2.5, 0.0, 0.0])
    with pytest.raises(ValueError, match="unreachable"):
        pm.paper_inverse_kinematics([1.0, 1.0, 1.9])
    p = replace(P, link_lengths=(0.0, 1.3, 0.7))
    with pytest.raises(ValueError, match="unreachable"):
        pm.inverse_kinematics([0.1, 0.0, 0.2], p)  # inside the inner radius 0.6
    with pytest.raises(ValueError, match="elbow"):
        pm.inverse_kinematics([1.0, 0.0, 0.0], elbow=0)
    with pytest.raises(ValueError, match="base_branch"):
        pm.inverse_kinematics([1.0, 0.0, 0.0], base_branch=2)
