"""A controller model's inverse dynamics, compiled: recursive Newton–Euler on a kinematic tree.

τ = H(q) q̈ + C(q, q̇) q̇ + G(q) + D q̇ + diag(ρ) q̈ + F(q̇), the dynamics (15) with the model's joint
damping D, reflected (rotor) inertia ρ and friction F = λ sgn(q̇) (or λ tanh(q̇/ε)) + b q̇ — what
:meth:`sot2_drake.systems.smc.ArmModel.inverse_dynamics` computes with Drake's
``CalcInverseDynamics`` (its Python calls cost ~6–9 µs per evaluation at 3 DOF; this ~1 µs).

The tree is plain arrays (:class:`TreeArrays`, read from a MultibodyPlant by
:func:`sot2_drake.systems.smc.tree_arrays`): bodies in an order where every parent comes before
its children; each body's inboard joint (weld, revolute or prismatic) as the fixed poses X_PF
(the joint's frame F on the parent body P) and X_MB (the body frame B seen from the joint's frame
M), its axis in F, the body's spatial inertia about its origin Bo in B, and the uniform gravity.
The recursion is Featherstone's (Rigid Body Dynamics Algorithms, 2008, Table 5.1) in each body's
frame, spatial vectors ordered [angular; linear]; the base's acceleration −g carries gravity.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from sot2_drake.core.jit import numba

__all__ = ["AVAILABLE", "WELD", "REVOLUTE", "PRISMATIC", "TreeArrays", "inverse_dynamics",
           "packed_inverse_dynamics", "tiny_tree", "tree_inverse_dynamics", "unpack_tree",
           "unpacked_inverse_dynamics", "coulomb_friction", "warm_up"]

AVAILABLE: bool = numba is not None
"""Whether numba could be imported (else the callers keep Drake's inverse dynamics)."""

WELD, REVOLUTE, PRISMATIC = 0, 1, 2
"""The inboard joint kinds of :class:`TreeArrays`."""


class TreeArrays(NamedTuple):
    """A kinematic tree of N bodies and n joint velocities (see the module docstring).

    parent (N,) int: the parent's row (−1 the world); kind (N,) int: :data:`WELD`,
    :data:`REVOLUTE` or :data:`PRISMATIC`; velocity (N,) int: the joint's index in q̇ (−1 weld);
    axis (N, 3): the unit axis in F; R_PF (N, 3, 3), p_PF (N, 3); R_MB (N, 3, 3), p_MB (N, 3)
    (a weld's fixed X_FM folded into X_PF); mass (N,), com (N, 3) p_BoBcm in B, inertia
    (N, 3, 3) the rotational inertia about Bo in B; gravity (3,) in the world; damping,
    reflected (n,); coulomb, viscous (n,) and smoothing ε (s; 0 = sgn) of F(q̇)."""

    parent: np.ndarray
    kind: np.ndarray
    velocity: np.ndarray
    axis: np.ndarray
    R_PF: np.ndarray
    p_PF: np.ndarray
    R_MB: np.ndarray
    p_MB: np.ndarray
    mass: np.ndarray
    com: np.ndarray
    inertia: np.ndarray
    gravity: np.ndarray
    damping: np.ndarray
    reflected: np.ndarray
    coulomb: np.ndarray
    viscous: np.ndarray
    smoothing: float

    def packed(self) -> tuple[np.ndarray, np.ndarray]:
        """``(ints, floats)``, the tree in two flat arrays for :func:`packed_inverse_dynamics`
        (one compiled call's arguments are cheaper as two arrays than as this tuple's 17):
        ints ``[N, n, parent, kind, velocity]``, floats every float field in order."""
        ints = np.concatenate(([self.parent.size, self.damping.size], self.parent, self.kind,
                               self.velocity)).astype(np.int64)
        floats = np.concatenate([np.ravel(getattr(self, name)) for name in _FLOAT_FIELDS]
                                + [[self.smoothing]]).astype(float)
        return ints, floats


_FLOAT_FIELDS = ("axis", "R_PF", "p_PF", "R_MB", "p_MB", "mass", "com", "inertia", "gravity",
                 "damping", "reflected", "coulomb", "viscous")


def _cross(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


def coulomb_friction(coulomb: float, smoothing: float, velocity: float) -> float:
    """λ sgn(q̇) of one joint (sgn(0) = 0), or λ tanh(q̇/ε) when ``smoothing`` ε > 0."""
    if smoothing > 0.0:
        return coulomb * math.tanh(velocity / smoothing)
    return coulomb * (1.0 if velocity > 0.0 else (-1.0 if velocity < 0.0 else 0.0))


if AVAILABLE:
    coulomb_friction = numba.njit(cache=True, inline="always")(coulomb_friction)


def inverse_dynamics(parent, kind, velocity, axis, R_PF, p_PF, R_MB, p_MB, mass, com, inertia,
                     gravity, damping, reflected, coulomb, viscous, smoothing,
                     q, v, vdot, tau) -> None:
    """Writes τ of the module docstring at (q, q̇ = v, q̈ = vdot) into ``tau`` (n,); the
    arguments are :class:`TreeArrays`' fields in order (:func:`tree_inverse_dynamics` takes the
    tuple)."""
    count = parent.size
    # the scratch arrays are rows of three blocks (three allocations per call, not fifteen)
    rotations = np.empty((count + 2, 3, 3))
    triples = np.empty((count + 4, 3))
    spatial = np.zeros((4 * count + 3, 6))
    # per body: the rotation R_BP (parent to body coordinates) and p_PB (Bo from Po, in P)
    R, R_FM, R_PM = rotations[:count], rotations[count], rotations[count + 1]
    r, p_M = triples[:count], triples[count]
    t1, t2, t3 = triples[count + 1], triples[count + 2], triples[count + 3]
    S, vel = spatial[:count], spatial[count:2 * count]
    acc, force = spatial[2 * count:3 * count], spatial[3 * count:4 * count]
    world_acc, still, h = spatial[4 * count], spatial[4 * count + 1], spatial[4 * count + 2]
    for k in range(3):
        world_acc[3 + k] = -gravity[k]
    for i in range(count):
        kind_i, j = kind[i], velocity[i]
        # X_FM(q)
        for a in range(3):
            for b in range(3):
                R_FM[a, b] = 1.0 if a == b else 0.0
            p_M[a] = 0.0
        qj = q[j] if j >= 0 else 0.0
        if kind_i == REVOLUTE:
            c, s = math.cos(qj), math.sin(qj)
            u0, u1, u2 = axis[i, 0], axis[i, 1], axis[i, 2]
            one_c = 1.0 - c
            R_FM[0, 0] = c + u0 * u0 * one_c
            R_FM[0, 1] = u0 * u1 * one_c - u2 * s
            R_FM[0, 2] = u0 * u2 * one_c + u1 * s
            R_FM[1, 0] = u1 * u0 * one_c + u2 * s
            R_FM[1, 1] = c + u1 * u1 * one_c
            R_FM[1, 2] = u1 * u2 * one_c - u0 * s
            R_FM[2, 0] = u2 * u0 * one_c - u1 * s
            R_FM[2, 1] = u2 * u1 * one_c + u0 * s
            R_FM[2, 2] = c + u2 * u2 * one_c
        elif kind_i == PRISMATIC:
            for a in range(3):
                p_M[a] = axis[i, a] * qj
        # R_PM = R_PF R_FM; p_PB = p_PF + R_PF p_FM + R_PM p_MB; R_BP = (R_PM R_MB)^T
        for a in range(3):
            total = p_PF[i, a]
            for b in range(3):
                acc_ab = 0.0
                for k in range(3):
                    acc_ab += R_PF[i, a, k] * R_FM[k, b]
                R_PM[a, b] = acc_ab
                total += R_PF[i, a, b] * p_M[b]
            r[i, a] = total
        for a in range(3):
            total = 0.0
            for b in range(3):
                total += R_PM[a, b] * p_MB[i, b]
            r[i, a] += total
        for a in range(3):
            for b in range(3):
                total = 0.0
                for k in range(3):
                    total += R_PM[b, k] * R_MB[i, k, a]
                R[i, a, b] = total  # R_BP[a, b] = R_PB[b, a]
        # the joint's motion subspace in B: revolute [u; u × (Bo − Mo)], prismatic [0; u]
        if kind_i != WELD:
            for a in range(3):
                total = 0.0
                for b in range(3):
                    total += R_MB[i, b, a] * axis[i, b]  # R_BM = R_MB^T
                t1[a] = total
            if kind_i == REVOLUTE:
                for a in range(3):  # Bo − Mo in B: R_BM p_MB
                    total = 0.0
                    for b in range(3):
                        total += R_MB[i, b, a] * p_MB[i, b]
                    t2[a] = total
                _cross(t1, t2, t3)
                for a in range(3):
                    S[i, a], S[i, 3 + a] = t1[a], t3[a]
            else:
                for a in range(3):
                    S[i, 3 + a] = t1[a]
        # v_B = X v_P + S q̇; a_B = X a_P + S q̈ + v_B ×m S q̇ (X: [R 0; −R[r]× R])
        p = parent[i]
        qd = v[j] if j >= 0 else 0.0
        qdd = vdot[j] if j >= 0 else 0.0
        for which in range(2):
            if p >= 0:
                source = vel[p] if which == 0 else acc[p]
            else:
                source = still if which == 0 else world_acc
            for a in range(3):  # linear part in P moved to Bo: v_P + ω_P × r
                t1[a] = source[a]
            _cross(t1, r[i], t2)
            for a in range(3):
                w_total, l_total = 0.0, 0.0
                for b in range(3):
                    w_total += R[i, a, b] * source[b]
                    l_total += R[i, a, b] * (source[3 + b] + t2[b])
                if which == 0:
                    vel[i, a] = w_total + S[i, a] * qd
                    vel[i, 3 + a] = l_total + S[i, 3 + a] * qd
                else:
                    acc[i, a] = w_total + S[i, a] * qdd
                    acc[i, 3 + a] = l_total + S[i, 3 + a] * qdd
        if kind_i != WELD:  # v ×m (S q̇) = [w × s_w; w × s_l + l × s_w]
            w, lin = vel[i, :3], vel[i, 3:]
            for a in range(3):
                t1[a] = S[i, a] * qd
                t2[a] = S[i, 3 + a] * qd
            _cross(w, t1, t3)
            for a in range(3):
                acc[i, a] += t3[a]
            _cross(w, t2, t3)
            for a in range(3):
                acc[i, 3 + a] += t3[a]
            _cross(lin, t1, t3)
            for a in range(3):
                acc[i, 3 + a] += t3[a]
        # f = I a + v ×* (I v); I [w; l] = [I_o w + m c × l; m l − m c × w]
        m_i = mass[i]
        for which in range(2):
            src = vel[i] if which == 0 else acc[i]
            _cross(com[i], src[3:], t1)
            _cross(com[i], src[:3], t2)
            for a in range(3):
                total = 0.0
                for b in range(3):
                    total += inertia[i, a, b] * src[b]
                if which == 0:
                    h[a] = total + m_i * t1[a]
                    h[3 + a] = m_i * (src[3 + a] - t2[a])
                else:
                    force[i, a] = total + m_i * t1[a]
                    force[i, 3 + a] = m_i * (src[3 + a] - t2[a])
        # v ×* h = [w × h_n + l × h_f; w × h_f]
        w, lin = vel[i, :3], vel[i, 3:]
        _cross(w, h[:3], t1)
        _cross(lin, h[3:], t2)
        _cross(w, h[3:], t3)
        for a in range(3):
            force[i, a] += t1[a] + t2[a]
            force[i, 3 + a] += t3[a]
    for j in range(tau.size):
        tau[j] = 0.0
    for i in range(count - 1, -1, -1):
        j = velocity[i]
        if j >= 0:
            total = 0.0
            for a in range(6):
                total += S[i, a] * force[i, a]
            tau[j] = total
        p = parent[i]
        if p >= 0:  # f_P += X^T f_B: [R^T n + r × R^T f; R^T f]
            for a in range(3):
                n_total, f_total = 0.0, 0.0
                for b in range(3):
                    n_total += R[i, b, a] * force[i, b]
                    f_total += R[i, b, a] * force[i, 3 + b]
                t1[a], t2[a] = n_total, f_total
            _cross(r[i], t2, t3)
            for a in range(3):
                force[p, a] += t1[a] + t3[a]
                force[p, 3 + a] += t2[a]
    for j in range(tau.size):
        w = v[j]
        tau[j] += (damping[j] * w + reflected[j] * vdot[j]
                   + coulomb_friction(coulomb[j], smoothing, w) + viscous[j] * w)


if AVAILABLE:
    _cross = numba.njit(cache=True, inline="always")(_cross)
    inverse_dynamics = numba.njit(cache=True)(inverse_dynamics)


def unpack_tree(ints: np.ndarray, floats: np.ndarray) -> tuple:
    """The 17 fields of :class:`TreeArrays` (views of the arrays :meth:`TreeArrays.packed`
    gives), for :func:`unpacked_inverse_dynamics`: unpack once where one tree is evaluated
    several times in a call (the reshapes take ~0.5 µs at 3 DOF, a third of one evaluation)."""
    count, n = ints[0], ints[1]
    parent = ints[2:2 + count]  # contiguous slices and their reshapes: views, no copies
    kind = ints[2 + count:2 + 2 * count]
    velocity = ints[2 + 2 * count:2 + 3 * count]
    at = 0
    axis = floats[at:at + 3 * count].reshape(count, 3)
    at += 3 * count
    R_PF = floats[at:at + 9 * count].reshape(count, 3, 3)
    at += 9 * count
    p_PF = floats[at:at + 3 * count].reshape(count, 3)
    at += 3 * count
    R_MB = floats[at:at + 9 * count].reshape(count, 3, 3)
    at += 9 * count
    p_MB = floats[at:at + 3 * count].reshape(count, 3)
    at += 3 * count
    mass = floats[at:at + count]
    at += count
    com = floats[at:at + 3 * count].reshape(count, 3)
    at += 3 * count
    inertia = floats[at:at + 9 * count].reshape(count, 3, 3)
    at += 9 * count
    gravity = floats[at:at + 3]
    at += 3
    return (parent, kind, velocity, axis, R_PF, p_PF, R_MB, p_MB, mass, com, inertia, gravity,
            floats[at:at + n], floats[at + n:at + 2 * n], floats[at + 2 * n:at + 3 * n],
            floats[at + 3 * n:at + 4 * n], floats[at + 4 * n])


def unpacked_inverse_dynamics(tree: tuple, q: np.ndarray, v: np.ndarray, vdot: np.ndarray,
                              tau: np.ndarray) -> None:
    """:func:`inverse_dynamics` of the fields :func:`unpack_tree` gives."""
    inverse_dynamics(tree[0], tree[1], tree[2], tree[3], tree[4], tree[5], tree[6], tree[7],
                     tree[8], tree[9], tree[10], tree[11], tree[12], tree[13], tree[14],
                     tree[15], tree[16], q, v, vdot, tau)


def packed_inverse_dynamics(ints: np.ndarray, floats: np.ndarray, q: np.ndarray,
                            v: np.ndarray, vdot: np.ndarray, tau: np.ndarray) -> None:
    """:func:`inverse_dynamics` of the tree :meth:`TreeArrays.packed` gives."""
    unpacked_inverse_dynamics(unpack_tree(ints, floats), q, v, vdot, tau)


if AVAILABLE:
    unpack_tree = numba.njit(cache=True, inline="always")(unpack_tree)
    unpacked_inverse_dynamics = numba.njit(cache=True, inline="always")(unpacked_inverse_dynamics)
    packed_inverse_dynamics = numba.njit(cache=True)(packed_inverse_dynamics)


def tree_inverse_dynamics(tree: TreeArrays | tuple[np.ndarray, np.ndarray], q: np.ndarray,
                          v: np.ndarray, vdot: np.ndarray) -> np.ndarray:
    """τ of the module docstring (a new array) for ``tree``, or for its
    :meth:`TreeArrays.packed` form (cheaper to pass to the compiled call: keep it where the
    same tree is evaluated again and again)."""
    ints, floats = tree.packed() if isinstance(tree, TreeArrays) else tree
    tau = np.empty(int(ints[1]))
    packed_inverse_dynamics(ints, floats, np.ascontiguousarray(q, dtype=float),
                            np.ascontiguousarray(v, dtype=float),
                            np.ascontiguousarray(vdot, dtype=float), tau)
    return tau


def tiny_tree() -> TreeArrays:
    """One unit body on a revolute joint about z: a placeholder of the right types."""
    eye = np.eye(3)[None]
    return TreeArrays(np.array([-1]), np.array([REVOLUTE]), np.array([0]),
                      np.array([[0.0, 0.0, 1.0]]), eye.copy(), np.zeros((1, 3)), eye.copy(),
                      np.zeros((1, 3)), np.ones(1), np.zeros((1, 3)), eye.copy(),
                      np.array([0.0, 0.0, -9.81]), np.zeros(1), np.zeros(1), np.zeros(1),
                      np.zeros(1), 0.0)


def warm_up() -> None:
    """Compiles (or loads from the on-disk cache) :func:`inverse_dynamics` and
    :func:`packed_inverse_dynamics`."""
    if not AVAILABLE:
        return
    tree_inverse_dynamics(tiny_tree(), np.zeros(1), np.zeros(1), np.zeros(1))
