"""The paper's three-joint arm in closed form (plain NumPy, no Drake).

Sun, Zhao & Liu, *Entropy* 2023, 25(5), 789, Section 2 and Table 1; the project's reading of
the equations is ``docs/equations.md``, 'The arm'.

Equation-to-code map
--------------------
==========  =============================================================
Table 1     :class:`PaperArmParameters`
(15)        :func:`inverse_dynamics` (without the disturbance lambda)
(16)        :func:`mass_matrix`
(17)        :func:`coriolis_matrix` (Christoffel form)
(18)        :func:`friction_torque`
(19)        :func:`gravity_vector`
(1)-(3)     :func:`paper_forward_kinematics` (paper's literal convention),
            :func:`forward_kinematics` (dynamics convention)
inverse     :func:`paper_inverse_kinematics`, :func:`inverse_kinematics`
==========  =============================================================

Angle conventions
-----------------
The **dynamics convention** (used by every function here unless its name says ``paper``):
joint 1 turns the arm about the vertical z axis; q2 is the elevation of link 2 above the
horizontal and q3 the elevation of link 3 *relative to link 2*, so link 3's absolute elevation
is q2 + q3; positive angles raise the links. With the base joint at the origin and z up::

    r = l2 cos q2 + l3 cos(q2 + q3)
    x = r cos q1,   y = r sin q1,   z = l2 sin q2 + l3 sin(q2 + q3)

The paper's kinematics (1)-(3) instead measure theta2 **from the vertical** and its elbow angle
q3' grows the other way::

    x = cos q1 (l2 sin theta2 + l3 sin(theta2 + q3'))
    y = sin q1 (l2 sin theta2 + l3 sin(theta2 + q3'))
    z = l2 cos theta2 + l3 cos(theta2 + q3')

(the paper calls the two segments l1, l2; here they are links 2 and 3, ``link_lengths[1]`` and
``link_lengths[2]``, because link 1 has length 0). Substituting theta2 = pi/2 - q2 gives
sin theta2 = cos q2 and cos theta2 = sin q2, and the two forms agree for every q iff
theta2 + q3' = pi/2 - (q2 + q3), i.e. q3' = -q3. The conversion is therefore the affine map
below, which is its own inverse::

    q1' = q1,   theta2 = pi/2 - q2,   q3' = -q3        (dynamics_to_paper_angles)
    q1 = q1',   q2 = pi/2 - theta2,   q3 = -q3'        (paper_to_dynamics_angles)

so the paper's elbow branch ``sin q3' = +sqrt(...)`` is the dynamics branch ``sin q3 < 0``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "DEFAULT_PARAMETERS",
    "PaperArmParameters",
    "coriolis_matrix",
    "dynamics_to_paper_angles",
    "forward_kinematics",
    "friction_torque",
    "gravity_vector",
    "inverse_dynamics",
    "inverse_kinematics",
    "kinetic_energy",
    "link_centroid_positions",
    "mass_matrix",
    "paper_forward_kinematics",
    "paper_inverse_kinematics",
    "paper_to_dynamics_angles",
    "potential_energy",
]

Vector3 = tuple[float, float, float]
FloatArray = NDArray[np.float64]

#: Table 1 gives no actuator limits; this generous default (N m per joint) is the project's.
DEFAULT_EFFORT_LIMIT = 2000.0

# Relative slack allowed on |cos q3| <= 1 before a point is declared unreachable.
_REACH_TOLERANCE = 1e-9


def _as_triple(name: str, value: object) -> Vector3:
    """Coerce ``value`` to a tuple of three finite floats or raise ``ValueError`` naming it."""
    try:
        items = tuple(float(x) for x in value)  # type: ignore[attr-defined]
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a sequence of 3 numbers, got {value!r}") from exc
    if len(items) != 3:
        raise ValueError(f"{name} must have length 3, got {len(items)}: {value!r}")
    if not all(math.isfinite(x) for x in items):
        raise ValueError(f"{name} must be finite, got {items!r}")
    return items  # type: ignore[return-value]


@dataclass(frozen=True)
class PaperArmParameters:
    """Physical parameters of the paper's arm (Table 1, read as in docs/equations.md, 'The arm').

    Index ``i`` of every triple is joint/link ``i + 1``. Links 2 and 3 are modelled as point
    masses at their centroids and each rotor inertia adds to the diagonal of H only (gear ratio
    1); this reproduces the paper's (16)-(19) exactly. Link 1 (34 kg) sits on the base axis and
    does not enter the dynamics; link 3's *length* enters only the kinematics.

    Attributes:
        link_masses: m1, m2, m3 in kg; all > 0.
        link_lengths: l1, l2, l3 in m; all >= 0 and l2, l3 > 0 (the two arm segments, called
            l1, l2 in the paper's kinematics (1)-(3)).
        centroid_distances: lc1, lc2, lc3 in m, from each link's proximal joint; all >= 0.
        rotor_inertias: I1, I2, I3 in kg m^2 about the joint axes; all > 0 (keeps H positive
            definite in every configuration).
        coulomb_friction: lambda_i of (18) in N m; all >= 0. Not the disturbance of (15).
        gravity: g in m/s^2; >= 0.
        effort_limits: actuator torque limits in N m; all > 0. Table 1 gives none; the default
            ``DEFAULT_EFFORT_LIMIT`` = 2000 N m per joint is the project's choice.

    Raises:
        ValueError: on construction, naming the offending field, if a value has the wrong
            length, is not finite or violates its sign constraint.
    """

    link_masses: Vector3 = (34.0, 30.0, 26.0)
    link_lengths: Vector3 = (0.0, 1.0, 1.0)
    centroid_distances: Vector3 = (0.0, 0.6, 0.5)
    rotor_inertias: Vector3 = (3.62, 2.35, 1.95)
    coulomb_friction: Vector3 = (5.0, 5.0, 5.0)
    gravity: float = 9.8
    effort_limits: Vector3 = (DEFAULT_EFFORT_LIMIT, DEFAULT_EFFORT_LIMIT, DEFAULT_EFFORT_LIMIT)

    def __post_init__(self) -> None:
        strictly_positive = ("link_masses", "rotor_inertias", "effort_limits")
        non_negative = ("link_lengths", "centroid_distances", "coulomb_friction")
        for name in strictly_positive + non_negative:
            triple = _as_triple(name, getattr(self, name))
            object.__setattr__(self, name, triple)
            if name in strictly_positive and not all(x > 0.0 for x in triple):
                raise ValueError(f"{name} must be > 0, got {triple!r}")
            if name in non_negative and not all(x >= 0.0 for x in triple):
                raise ValueError(f"{name} must be >= 0, got {triple!r}")
        if not (self.link_lengths[1] > 0.0 and self.link_lengths[2] > 0.0):
            raise ValueError(
                f"link_lengths[1] and link_lengths[2] (the arm segments) must be > 0, "
                f"got {self.link_lengths!r}"
            )
        if self.link_lengths[0] != 0.0 or self.centroid_distances[0] != 0.0:
            raise ValueError(
                "link_lengths[0] and centroid_distances[0] must be 0: in (16)-(19) link 1 sits on "
                f"the base axis, got {self.link_lengths[0]!r} and {self.centroid_distances[0]!r}"
            )
        try:
            g = float(self.gravity)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"gravity must be a number, got {self.gravity!r}") from exc
        if not (math.isfinite(g) and g >= 0.0):
            raise ValueError(f"gravity must be finite and >= 0, got {self.gravity!r}")
        object.__setattr__(self, "gravity", g)

    # The constants a1, a2, a3, b1, b2 of (16)-(19).

    @property
    def a1(self) -> float:
        """a1 = m2 lc2^2 + m3 l2^2 (36.8 kg m^2 with Table 1)."""
        m2, m3 = self.link_masses[1], self.link_masses[2]
        return m2 * self.centroid_distances[1] ** 2 + m3 * self.link_lengths[1] ** 2

    @property
    def a2(self) -> float:
        """a2 = m3 lc3^2 (6.5 kg m^2 with Table 1)."""
        return self.link_masses[2] * self.centroid_distances[2] ** 2

    @property
    def a3(self) -> float:
        """a3 = m3 l2 lc3 (13.0 kg m^2 with Table 1)."""
        return self.link_masses[2] * self.link_lengths[1] * self.centroid_distances[2]

    @property
    def b1(self) -> float:
        """b1 = (m2 lc2 + m3 l2) g (431.2 N m with Table 1)."""
        m2, m3 = self.link_masses[1], self.link_masses[2]
        return (m2 * self.centroid_distances[1] + m3 * self.link_lengths[1]) * self.gravity

    @property
    def b2(self) -> float:
        """b2 = m3 lc3 g (127.4 N m with Table 1)."""
        return self.link_masses[2] * self.centroid_distances[2] * self.gravity

    def scaled(self, mass_scale: float) -> PaperArmParameters:
        """Return a copy with every link mass multiplied by ``mass_scale`` (model-error studies).

        Only ``link_masses`` change; rotor inertias, lengths, friction and limits are kept, so
        a1, a2, a3, b1, b2 scale by ``mass_scale`` while I1, I2, I3 do not.

        Raises:
            ValueError: if ``mass_scale`` is not a finite number > 0.
        """
        s = float(mass_scale)
        if not (math.isfinite(s) and s > 0.0):
            raise ValueError(f"mass_scale must be finite and > 0, got {mass_scale!r}")
        m = self.link_masses
        return replace(self, link_masses=(m[0] * s, m[1] * s, m[2] * s))


#: Table 1 (read as in docs/equations.md, 'The arm').
DEFAULT_PARAMETERS = PaperArmParameters()


def _vec3(name: str, value: ArrayLike) -> FloatArray:
    """Return ``value`` as a finite float array of shape (3,) or raise ``ValueError``."""
    arr = np.asarray(value, dtype=float)
    if arr.shape != (3,):
        raise ValueError(f"{name} must have shape (3,), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr!r}")
    return arr


def _wrap(angle: float) -> float:
    """Wrap an angle to [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


# --------------------------------------------------------------------------------------------
# Dynamics (15)-(19), dynamics convention.


def mass_matrix(q: ArrayLike, p: PaperArmParameters = DEFAULT_PARAMETERS) -> FloatArray:
    """Inertia matrix H(q) of (16), shape (3, 3), symmetric positive definite.

    h11 = I1 + a1 cos^2 q2 + a2 cos^2(q2+q3) + 2 a3 cos q2 cos(q2+q3),
    h22 = I2 + a1 + a2 + 2 a3 cos q3, h23 = h32 = a2 + a3 cos q3, h33 = I3 + a2,
    h12 = h13 = 0.
    """
    _, q2, q3 = _vec3("q", q)
    a1, a2, a3 = p.a1, p.a2, p.a3
    i1, i2, i3 = p.rotor_inertias
    c2, c23, c3 = math.cos(q2), math.cos(q2 + q3), math.cos(q3)
    h11 = i1 + a1 * c2**2 + a2 * c23**2 + 2.0 * a3 * c2 * c23
    h22 = i2 + a1 + a2 + 2.0 * a3 * c3
    h23 = a2 + a3 * c3
    h33 = i3 + a2
    return np.array([[h11, 0.0, 0.0], [0.0, h22, h23], [0.0, h23, h33]])


def coriolis_matrix(
    q: ArrayLike, v: ArrayLike, p: PaperArmParameters = DEFAULT_PARAMETERS
) -> FloatArray:
    """Coriolis/centripetal matrix C(q, v) of (17) in Christoffel form, shape (3, 3).

    c_kj = sum_i 1/2 (dh_kj/dq_i + dh_ki/dq_j - dh_ij/dq_k) v_i, so that Hdot - 2C is
    skew-symmetric and C(q, v) v is the bias term (Drake's ``CalcBiasTerm``). C is linear in
    v and C(q, v) w = C(q, w) v, so it also gives the Slotine-Li product C(q, qdot) qdot_r.
    """
    _, q2, q3 = _vec3("q", q)
    v1, v2, v3 = _vec3("v", v)
    a1, a2, a3 = p.a1, p.a2, p.a3
    s22 = math.sin(2.0 * q2)
    s2233 = math.sin(2.0 * q2 + 2.0 * q3)
    s223 = math.sin(2.0 * q2 + q3)
    c2s23 = math.cos(q2) * math.sin(q2 + q3)
    s3 = math.sin(q3)
    c11 = -0.5 * a1 * v2 * s22 - 0.5 * a2 * (v2 + v3) * s2233 - a3 * v2 * s223 - a3 * v3 * c2s23
    c12 = -0.5 * a1 * v1 * s22 - 0.5 * a2 * v1 * s2233 - a3 * v1 * s223
    c13 = -0.5 * a2 * v1 * s2233 - a3 * v1 * c2s23
    c22 = -a3 * v3 * s3
    c23 = -a3 * (v2 + v3) * s3
    c32 = a3 * v2 * s3
    return np.array([[c11, c12, c13], [-c12, c22, c23], [-c13, c32, 0.0]])


def gravity_vector(q: ArrayLike, p: PaperArmParameters = DEFAULT_PARAMETERS) -> FloatArray:
    """Gravity torque G(q) of (19), on the left side of (15): G = dV/dq.

    g1 = 0, g2 = b1 cos q2 + b2 cos(q2+q3), g3 = b2 cos(q2+q3). Drake's
    ``CalcGravityGeneralizedForces`` returns -G.
    """
    _, q2, q3 = _vec3("q", q)
    c23 = math.cos(q2 + q3)
    return np.array([0.0, p.b1 * math.cos(q2) + p.b2 * c23, p.b2 * c23])


def friction_torque(
    v: ArrayLike, p: PaperArmParameters = DEFAULT_PARAMETERS, smoothing: float = 0.0
) -> FloatArray:
    """Coulomb friction F(v) of (18): f_i = lambda_i sgn(v_i) (left side of (15)).

    With ``smoothing`` = 0 the exact sign is used (sgn(0) = 0). With ``smoothing`` > 0 the sign
    is replaced by tanh(v_i / smoothing), a smooth approximation for stiff integrators;
    ``smoothing`` is a velocity in rad/s.

    Raises:
        ValueError: if ``smoothing`` is negative or not finite.
    """
    vel = _vec3("v", v)
    s = float(smoothing)
    if not (math.isfinite(s) and s >= 0.0):
        raise ValueError(f"smoothing must be finite and >= 0, got {smoothing!r}")
    lam = np.asarray(p.coulomb_friction)
    if s == 0.0:
        return lam * np.sign(vel)
    return lam * np.tanh(vel / s)


def inverse_dynamics(
    q: ArrayLike,
    v: ArrayLike,
    vdot: ArrayLike,
    p: PaperArmParameters = DEFAULT_PARAMETERS,
    friction_smoothing: float = 0.0,
) -> FloatArray:
    """Joint torque of (15) without the disturbance: tau = H vdot + C v + G + F.

    ``friction_smoothing`` is passed to :func:`friction_torque` as ``smoothing``.
    """
    acc = _vec3("vdot", vdot)
    vel = _vec3("v", v)
    return (
        mass_matrix(q, p) @ acc
        + coriolis_matrix(q, vel, p) @ vel
        + gravity_vector(q, p)
        + friction_torque(vel, p, friction_smoothing)
    )


def potential_energy(q: ArrayLike, p: PaperArmParameters = DEFAULT_PARAMETERS) -> float:
    """Gravitational potential V(q) = m2 g lc2 sin q2 + m3 g (l2 sin q2 + lc3 sin(q2+q3)).

    Zero with both links horizontal; ``gravity_vector`` is its gradient.
    """
    _, q2, q3 = _vec3("q", q)
    m2, m3 = p.link_masses[1], p.link_masses[2]
    lc2, lc3 = p.centroid_distances[1], p.centroid_distances[2]
    l2 = p.link_lengths[1]
    g = p.gravity
    return m2 * g * lc2 * math.sin(q2) + m3 * g * (l2 * math.sin(q2) + lc3 * math.sin(q2 + q3))


def kinetic_energy(q: ArrayLike, v: ArrayLike, p: PaperArmParameters = DEFAULT_PARAMETERS) -> float:
    """Kinetic energy T = 1/2 v^T H(q) v."""
    vel = _vec3("v", v)
    return 0.5 * float(vel @ mass_matrix(q, p) @ vel)


# --------------------------------------------------------------------------------------------
# Kinematics (1)-(3).


def dynamics_to_paper_angles(q: ArrayLike) -> FloatArray:
    """Convert dynamics-convention angles to the paper's kinematic convention of (1)-(3).

    Returns (q1, theta2, q3') = (q1, pi/2 - q2, -q3): theta2 is link 2's angle from the
    vertical and q3' the elbow angle growing the opposite way to q3 (see module docstring).
    No wrapping is applied, so the conversion round-trips exactly.
    """
    q1, q2, q3 = _vec3("q", q)
    return np.array([q1, 0.5 * math.pi - q2, -q3])


def paper_to_dynamics_angles(q_paper: ArrayLike) -> FloatArray:
    """Inverse of :func:`dynamics_to_paper_angles`: (q1, pi/2 - theta2, -q3')."""
    q1, theta2, q3p = _vec3("q_paper", q_paper)
    return np.array([q1, 0.5 * math.pi - theta2, -q3p])


def forward_kinematics(q: ArrayLike, p: PaperArmParameters = DEFAULT_PARAMETERS) -> FloatArray:
    """End-point position (x, y, z) in m, dynamics convention (base joint at origin, z up).

    r = l2 cos q2 + l3 cos(q2+q3), x = r cos q1, y = r sin q1, z = l2 sin q2 + l3 sin(q2+q3),
    with l2, l3 = ``link_lengths[1]``, ``link_lengths[2]``. Equivalent to (1)-(3) under
    :func:`dynamics_to_paper_angles`.
    """
    q1, q2, q3 = _vec3("q", q)
    l2, l3 = p.link_lengths[1], p.link_lengths[2]
    r = l2 * math.cos(q2) + l3 * math.cos(q2 + q3)
    z = l2 * math.sin(q2) + l3 * math.sin(q2 + q3)
    return np.array([r * math.cos(q1), r * math.sin(q1), z])


def link_centroid_positions(q: ArrayLike, p: PaperArmParameters = DEFAULT_PARAMETERS) -> FloatArray:
    """Positions of the centroids of links 2 and 3 (rows), shape (2, 3), dynamics convention.

    These are the point masses m2, m3 whose kinetic and potential energy give (16) and (19).
    """
    q1, q2, q3 = _vec3("q", q)
    l2 = p.link_lengths[1]
    lc2, lc3 = p.centroid_distances[1], p.centroid_distances[2]
    r2, z2 = lc2 * math.cos(q2), lc2 * math.sin(q2)
    r3 = l2 * math.cos(q2) + lc3 * math.cos(q2 + q3)
    z3 = l2 * math.sin(q2) + lc3 * math.sin(q2 + q3)
    c1, s1 = math.cos(q1), math.sin(q1)
    return np.array([[r2 * c1, r2 * s1, z2], [r3 * c1, r3 * s1, z3]])


def paper_forward_kinematics(
    q_paper: ArrayLike, p: PaperArmParameters = DEFAULT_PARAMETERS
) -> FloatArray:
    """End-point position by the paper's (1)-(3), literally, with theta2 from the vertical.

    x = cos q1 (l2 sin theta2 + l3 sin(theta2+q3')), y = sin q1 (...), and
    z = l2 cos theta2 + l3 cos(theta2+q3'), where ``q_paper`` = (q1, theta2, q3') and the
    paper's segment lengths "l1, l2" are ``link_lengths[1]``, ``link_lengths[2]``.
    """
    q1, theta2, q3p = _vec3("q_paper", q_paper)
    l2, l3 = p.link_lengths[1], p.link_lengths[2]
    reach = l2 * math.sin(theta2) + l3 * math.sin(theta2 + q3p)
    z = l2 * math.cos(theta2) + l3 * math.cos(theta2 + q3p)
    return np.array([math.cos(q1) * reach, math.sin(q1) * reach, z])


def _planar_solution(
    point: ArrayLike, p: PaperArmParameters, elbow: int, base_branch: int
) -> tuple[float, float, float, float, float]:
    """Shared inverse-kinematics steps; returns (q1, a, b, cos q3, sin q3).

    ``sin q3`` carries the sign ``elbow`` (the elbow angle of whichever convention calls).
    """
    if elbow not in (1, -1):
        raise ValueError(f"elbow must be +1 or -1, got {elbow!r}")
    if base_branch not in (1, -1):
        raise ValueError(f"base_branch must be +1 or -1, got {base_branch!r}")
    x, y, z = _vec3("point", point)
    l2, l3 = p.link_lengths[1], p.link_lengths[2]
    rho = math.hypot(x, y)
    a = base_branch * rho
    b = z
    cos_q3 = (a * a + b * b - l2 * l2 - l3 * l3) / (2.0 * l2 * l3)
    if abs(cos_q3) > 1.0 + _REACH_TOLERANCE:
        dist = math.hypot(rho, z)
        raise ValueError(
            f"point {(x, y, z)!r} is unreachable: distance {dist:.6g} m from the shoulder is "
            f"outside [{abs(l2 - l3):.6g}, {l2 + l3:.6g}] m"
        )
    cos_q3 = min(1.0, max(-1.0, cos_q3))
    sin_q3 = elbow * math.sqrt(max(0.0, 1.0 - cos_q3 * cos_q3))
    # a = +-sqrt(x^2 + y^2) = r with x = r cos q1, y = r sin q1; q1 = 0 on the vertical axis.
    q1 = 0.0 if rho == 0.0 else math.atan2(base_branch * y, base_branch * x)
    return q1, a, b, cos_q3, sin_q3


def inverse_kinematics(
    point: ArrayLike,
    p: PaperArmParameters = DEFAULT_PARAMETERS,
    elbow: int = +1,
    base_branch: int = +1,
) -> FloatArray:
    """Joint angles (dynamics convention) that put the end point at ``point`` = (x, y, z).

    Steps (the paper's inverse, re-expressed for q2 from the horizontal): a = base_branch *
    sqrt(x^2 + y^2), b = z, cos q3 = (a^2 + b^2 - l2^2 - l3^2) / (2 l2 l3),
    sin q3 = elbow * sqrt(1 - cos^2 q3), q1 = atan2(base_branch y, base_branch x) (0 when
    x = y = 0), q2 = atan2(b, a) - atan2(l3 sin q3, l2 + l3 cos q3), q3 = atan2(sin q3, cos q3).

    Args:
        point: target (x, y, z) in m, base joint at the origin, z up.
        p: arm parameters.
        elbow: +1 for sin q3 >= 0 (link 3 raised relative to link 2), -1 for sin q3 <= 0.
        base_branch: +1 for a reach r >= 0 in the direction q1; -1 for the "over the top"
            solution with q1 turned by pi and r <= 0.

    Returns:
        q with every angle wrapped to [-pi, pi).

    Raises:
        ValueError: naming the point if it is outside the workspace, or for a bad branch.
    """
    q1, a, b, cos_q3, sin_q3 = _planar_solution(point, p, elbow, base_branch)
    return _two_link_angles(q1, math.atan2(b, a), cos_q3, sin_q3, p)


def paper_inverse_kinematics(
    point: ArrayLike,
    p: PaperArmParameters = DEFAULT_PARAMETERS,
    elbow: int = +1,
    base_branch: int = +1,
) -> FloatArray:
    """The paper's inverse kinematics, literally: (q1, theta2, q3') in its own convention.

    a = base_branch * sqrt(x^2 + y^2), b = z, cos q3' = (a^2 + b^2 - l2^2 - l3^2) / (2 l2 l3),
    sin q3' = elbow * sqrt(1 - cos^2 q3'), k1 = l2 + l3 cos q3', k2 = l3 sin q3',
    q1 = atan2(y, x) (0 when x = y = 0; turned by pi for base_branch = -1),
    theta2 = atan2(a, b) - atan2(k2, k1), q3' = atan2(sin q3', cos q3').

    Because q3' = -q3, ``elbow`` here is the sign of sin q3' and equals minus the ``elbow`` of
    :func:`inverse_kinematics` for the same posture. Angles are wrapped to [-pi, pi).

    Raises:
        ValueError: naming the point if it is outside the workspace, or for a bad branch.
    """
    q1, a, b, cos_q3p, sin_q3p = _planar_solution(point, p, elbow, base_branch)
    return _two_link_angles(q1, math.atan2(a, b), cos_q3p, sin_q3p, p)


def _two_link_angles(
    q1: float, reach_angle: float, cos_elbow: float, sin_elbow: float, p: PaperArmParameters
) -> FloatArray:
    """(q1, shoulder, elbow) wrapped to [-pi, pi): shoulder = reach_angle − atan2(k2, k1),
    k1 = l2 + l3 cos(elbow), k2 = l3 sin(elbow) (the shared step of both inverse forms)."""
    l2, l3 = p.link_lengths[1], p.link_lengths[2]
    shoulder = reach_angle - math.atan2(l3 * sin_elbow, l2 + l3 * cos_elbow)
    elbow = math.atan2(sin_elbow, cos_elbow)
    return np.array([_wrap(q1), _wrap(shoulder), _wrap(elbow)])
