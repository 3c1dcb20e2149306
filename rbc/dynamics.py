"""Joint-space dynamics of a fixed-base robot: the terms of its equation of motion.

    M(q) q̈ + C(q, q̇) q̇ + G(q) + R(q̇) = τ + τ_ext,

with R(q̇) = f · tanh(q̇) + b · q̇ the URDF's ``<dynamics friction damping>``
(Pinocchio reads them into ``model.friction`` / ``model.damping`` but its algorithms do
not apply them, so this module does). :class:`JointSpaceDynamics` computes every term in
the robot's own coordinates — the driving joints; mimic joints follow them
(:class:`MimicCoupling`) — and is the base of :class:`rbc.model.RobotModel`, which adds
the joints, limits, checks and kinematics.

The friction formula is written once (:func:`friction_terms`, summed as R by
:func:`friction_force` and subtracted from an effort by :func:`net_effort`, compiled from
numpy's tanh in :func:`friction_force_into`; its slope once, compiled, in
:func:`friction_slope_into`); every other method and package uses them
through the model.

Per tick, a caller that builds its own float arrays of shape (n,) (an estimator) uses the
``*_unchecked`` methods: the same computation as the checked method of the same name,
without re-validating the arguments (the checked methods call them after their checks).
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np
import pinocchio as pin

from rbc.exceptions import StateShapeError
from rbc.jit import IN_VECTOR, MATRIX, VECTOR, jit
from rbc.urdf_ingest import MimicJoint

_FLOAT = np.dtype(float)

#: ``tuple.__new__``: a NamedTuple from a tuple without its Python-level ``__new__`` (per tick).
_new = tuple.__new__


class DynamicsTerms(NamedTuple):
    """Joint-space dynamics at one state, computed once and shared.

    Attributes:
        M: Mass matrix, shape (n, n), symmetric positive definite [kg, kg m, kg m²].
        C: Coriolis matrix from ``computeCoriolisMatrix``, shape (n, n).
        g: Generalized gravity G(q), shape (n,) [N or N m].
        friction: Joint friction and damping R(q̇), shape (n,) [N or N m].
    """

    M: np.ndarray
    C: np.ndarray
    g: np.ndarray
    friction: np.ndarray


class ForwardDerivatives(NamedTuple):
    """q̈ of :meth:`JointSpaceDynamics.forward_dynamics` and its derivatives at one state.

    ∂q̈/∂q̇ = ``ddq_dv_rigid`` − M⁻¹ ``friction_slope``; ∂q̈/∂τ = M⁻¹. The arrays may be
    the model's scratch space (valid until its next call of the method).

    Attributes:
        ddq: Accelerations q̈, shape (n,) [m/s² or rad/s²].
        ddq_dq: ∂q̈/∂q, shape (n, n) [1/s²].
        ddq_dv_rigid: ∂q̈/∂q̇ of the rigid body (R held fixed), shape (n, n) [1/s].
        M_inv: M⁻¹, shape (n, n); its upper triangle is M⁻¹'s, the strict lower triangle
            may be unset (read it symmetric).
        friction_slope: ∂R/∂q̇ [N s/m or N m s/rad]: shape (n, n), or its diagonal as one
            row, shape (1, n), when R acts joint by joint (a robot without mimic joints;
            for n = 1 both read the same).
    """

    ddq: np.ndarray
    ddq_dq: np.ndarray
    ddq_dv_rigid: np.ndarray
    M_inv: np.ndarray
    friction_slope: np.ndarray


def friction_terms(
    v: np.ndarray, friction: np.ndarray, damping: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The two terms of R(q̇) = f · tanh(q̇) + b · q̇, each (n,) (the one place R is written).

    Args:
        v: Velocities, shape (n,) [m/s or rad/s].
        friction: f, shape (n,).
        damping: b, shape (n,).

    Returns:
        f · tanh(q̇) (a new array, free to be overwritten) and b · q̇ [N or N m].
    """
    coulomb = np.tanh(v)
    coulomb *= friction
    return coulomb, damping * v


def friction_force(v: np.ndarray, friction: np.ndarray, damping: np.ndarray) -> np.ndarray:
    """R(q̇) = f · tanh(q̇) + b · q̇, shape (n,) [N or N m] (:func:`friction_terms` summed)."""
    force, viscous = friction_terms(v, friction, damping)
    force += viscous
    return force


@jit(numba.void(VECTOR, IN_VECTOR, IN_VECTOR, IN_VECTOR, IN_VECTOR))
def friction_force_into(
    out: np.ndarray, tanh_v: np.ndarray, v: np.ndarray, friction: np.ndarray, damping: np.ndarray
) -> None:
    """:func:`friction_force` from tanh(q̇), written into ``out`` (n,) (compiled).

    The operations of :func:`friction_terms` summed, in its order: the same numbers, bit for
    bit, given numpy's ``np.tanh(v)`` (numpy's tanh is not the C library's, so the caller
    computes it).

    Args:
        out: Output, shape (n,) [N or N m].
        tanh_v: ``np.tanh(v)``, shape (n,).
        v: Velocities, shape (n,) [m/s or rad/s].
        friction: f, shape (n,).
        damping: b, shape (n,).
    """
    for j in range(v.shape[0]):
        out[j] = tanh_v[j] * friction[j] + damping[j] * v[j]


def net_effort(tau, v: np.ndarray, friction: np.ndarray, damping: np.ndarray) -> np.ndarray:
    """τ − R(q̇), computed as (τ − f · tanh(q̇)) − b · q̇ (:func:`friction_terms`), (n,).

    Args:
        tau: Effort, shape (n,) [N or N m].
        v: Velocities, shape (n,) [m/s or rad/s].
        friction: f, shape (n,).
        damping: b, shape (n,).
    """
    total, viscous = friction_terms(v, friction, damping)
    np.subtract(tau, total, out=total)
    total -= viscous
    return total


@jit(numba.void(VECTOR, IN_VECTOR, IN_VECTOR, IN_VECTOR))
def friction_slope_into(
    out: np.ndarray, v: np.ndarray, friction: np.ndarray, damping: np.ndarray
) -> None:
    """dR/dq̇ per joint, f / cosh²(q̇) + b, written into ``out`` (n,) (compiled; the one place).

    Args:
        out: Output, shape (n,) [N s/m or N m s/rad].
        v: Velocities, shape (n,) [m/s or rad/s].
        friction: f, shape (n,).
        damping: b, shape (n,).
    """
    for j in range(v.shape[0]):
        c = np.cosh(v[j])
        out[j] = friction[j] / (c * c) + damping[j]


@jit(numba.void(MATRIX))
def mirror_upper_into(M: np.ndarray) -> None:
    """Set the strict lower triangle of the square ``M`` to its upper's mirror, in place.

    CRBA computes the upper triangle of the mass matrix; this makes it full (a copy of the
    same numbers: M exactly symmetric).
    """
    for i in range(1, M.shape[0]):
        for j in range(i):
            M[i, j] = M[j, i]


def friction_slope(v: np.ndarray, friction: np.ndarray, damping: np.ndarray) -> np.ndarray:
    """dR/dq̇ per joint (:func:`friction_slope_into`), a new array of shape (n,)."""
    slope = np.empty(v.shape[0])
    friction_slope_into(slope, v, friction, damping)
    return slope


class MimicCoupling(NamedTuple):
    """The mimic coupling q_full = G q + offset of a robot with mimic joints.

    Attributes:
        full: The model with every mimic joint as an independent joint.
        data: Its ``pinocchio.Data``.
        G: Coupling matrix, shape (n_full, n).
        offset: Offsets, shape (n_full,) [m or rad].
        friction: f of every joint of ``full``, shape (n_full,).
        damping: b of every joint of ``full``, shape (n_full,).
    """

    full: pin.Model
    data: pin.Data
    G: np.ndarray
    offset: np.ndarray
    friction: np.ndarray
    damping: np.ndarray

    @classmethod
    def build(
        cls, full: pin.Model, joint_names: list[str], mimics: list[MimicJoint]
    ) -> MimicCoupling:
        """The coupling of ``full``'s joints to the driving joints ``joint_names``."""
        index = {name: k for k, name in enumerate(joint_names)}
        drivers = {m.name: m for m in mimics}
        G = np.zeros((full.nv, len(joint_names)))
        offset = np.zeros(full.nq)
        for j in range(1, full.njoints):
            name, i = full.names[j], full.joints[j].idx_v
            if name in index:
                G[i, index[name]] = 1.0
            else:
                mimic = drivers[name]
                G[i, index[mimic.driver]] = mimic.multiplier
                offset[i] = mimic.offset
        friction = np.array(full.friction, dtype=float)
        damping = np.array(full.damping, dtype=float)
        return cls(full, full.createData(), G, offset, friction, damping)

    def state(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(q_full, q̇_full) = (G q + offset, G q̇)."""
        return self.G @ q + self.offset, self.G @ v


class JointSpaceDynamics:
    """M, C, G, R, forward and inverse dynamics of a Pinocchio model, with mimic joints.

    Every method takes joint positions ``q`` [m or rad], shape (n,), and where relevant
    velocities ``v`` [m/s or rad/s], shape (n,), of the driving joints, and raises
    :class:`~rbc.exceptions.StateShapeError` on a wrong length (the ``*_unchecked`` methods
    take float arrays of shape (n,) as given: see the module docstring).

    Args:
        model: The model (nq = nv = n; mimic joints as ``JointModelMimic``).
        coupling: The mimic coupling, or None for a robot without mimic joints.

    Attributes:
        model, data: The model and its scratch data (not thread-safe).
        n: Degrees of freedom.
        coupling: As given.
        friction: Coulomb-like coefficients f, used as f · tanh(q̇), shape (n,) (with mimic
            joints the driver's own plus |k| f of its mimics: a summary; R itself is
            computed in the full model's coordinates).
        damping: Viscous coefficients b, used as b · q̇, shape (n,) (plus k² b of mimics).
    """

    def __init__(self, model: pin.Model, coupling: MimicCoupling | None = None) -> None:
        self.model = model
        self.data = model.createData()
        self.n = model.nv
        self.coupling = coupling
        self._lower = np.tril_indices(self.n, -1)
        self._shape = (self.n,)
        self._slope_row = np.empty((1, self.n))  # forward_derivatives' ∂R/∂q̇ (diagonal)
        self._slope = self._slope_row[0]
        if coupling is None:
            self.friction = np.array(model.friction, dtype=float)
            self.damping = np.array(model.damping, dtype=float)
        else:
            self.friction = np.abs(coupling.G.T) @ coupling.friction
            self.damping = (coupling.G.T**2) @ coupling.damping

    def check_vector(self, x: np.ndarray, what: str = "q") -> np.ndarray:
        """Return ``x`` as a float array of shape (n,), or raise StateShapeError."""
        if x.__class__ is np.ndarray and x.dtype == _FLOAT and x.shape == self._shape:
            return x  # the common case, without asarray's cost
        x = np.asarray(x, dtype=float)
        if x.shape != self._shape:
            raise StateShapeError(what, self.n, x.shape)
        return x

    def check_state(self, q, v, tau, tau_ext=None) -> tuple:
        """(q, q̇, τ, τ_ext) checked by :meth:`check_vector` (τ_ext may be None), each (n,)."""
        ext = None if tau_ext is None else self.check_vector(tau_ext, "tau_ext")
        return self.check_vector(q), self.check_vector(v, "v"), self.check_vector(tau, "tau"), ext

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """M(q) by CRBA (armature included), full symmetric, shape (n, n)."""
        q = self.check_vector(q)
        M = np.array(pin.crba(self.model, self.data, q))  # upper triangle is CRBA's
        M[self._lower] = M.T[self._lower]
        return M

    def coriolis_matrix(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """C(q, q̇) from ``computeCoriolisMatrix`` (Ṁ − 2C skew), shape (n, n).

        With mimic joints, C = Gᵀ C_full(G q + c, G q̇) G (Pinocchio's Coriolis matrix does
        not handle mimic joints).
        """
        q = self.check_vector(q)
        v = self.check_vector(v, "v")
        coupling = self.coupling
        if coupling is None:
            return pin.computeCoriolisMatrix(self.model, self.data, q, v).copy()
        qf, vf = coupling.state(q, v)
        G = coupling.G
        return G.T @ pin.computeCoriolisMatrix(coupling.full, coupling.data, qf, vf) @ G

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """G(q), the generalized gravity force, shape (n,) [N or N m]."""
        q = self.check_vector(q)
        return pin.computeGeneralizedGravity(self.model, self.data, q).copy()

    def gravity_unchecked(self, q: np.ndarray) -> np.ndarray:
        """:meth:`gravity` of a float array q of shape (n,), not checked (per tick).

        Pinocchio's result as it returns it, without a copy: read it before the model's
        next computation.
        """
        return pin.computeGeneralizedGravity(self.model, self.data, q)

    def joint_friction(self, v: np.ndarray) -> np.ndarray:
        """R(q̇) = f · tanh(q̇) + b · q̇ from the URDF's dynamics tags, shape (n,).

        With mimic joints, R = Gᵀ (f_full · tanh(G q̇) + b_full · G q̇): each mimic joint's
        friction and damping act on its own velocity and reach the driver through G.
        """
        v = self.check_vector(v, "v")
        coupling = self.coupling
        if coupling is None:
            return friction_force(v, self.friction, self.damping)
        vf = coupling.G @ v
        return coupling.G.T @ friction_force(vf, coupling.friction, coupling.damping)

    def friction_derivative(self, v: np.ndarray) -> np.ndarray:
        """∂R/∂q̇ at ``v``, shape (n, n) [N s/m or N m s/rad] (for implicit integrators)."""
        v = self.check_vector(v, "v")
        coupling = self.coupling
        if coupling is None:
            return np.diag(friction_slope(v, self.friction, self.damping))
        G = coupling.G
        return G.T @ (friction_slope(G @ v, coupling.friction, coupling.damping)[:, None] * G)

    def nonlinear_effects(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """C(q, q̇) q̇ + G(q) by RNEA with zero acceleration, shape (n,)."""
        q = self.check_vector(q)
        v = self.check_vector(v, "v")
        return pin.nonLinearEffects(self.model, self.data, q, v).copy()

    def rnea(self, q: np.ndarray, v: np.ndarray, a: np.ndarray, gravity: bool = True) -> np.ndarray:
        """Inverse dynamics M q̈ + C q̇ (+ G if ``gravity``), without friction, shape (n,).

        Args:
            q: Positions, shape (n,).
            v: Velocities, shape (n,).
            a: Accelerations, shape (n,).
            gravity: Include G(q). With ``False`` this is M(q) a + C(q, v) v,
                the "desired dynamics" of ILC.
        """
        q = self.check_vector(q)
        v = self.check_vector(v, "v")
        a = self.check_vector(a, "a")
        tau = pin.rnea(self.model, self.data, q, v, a).copy()  # armature included
        if not gravity:
            tau -= pin.computeGeneralizedGravity(self.model, self.data, q)
        return tau

    def terms(self, q: np.ndarray, v: np.ndarray) -> DynamicsTerms:
        """M, C, G and R at one state, computed once for a controller tick."""
        q = self.check_vector(q)
        v = self.check_vector(v, "v")
        model, data = self.model, self.data
        M = np.array(pin.crba(model, data, q))  # upper triangle is CRBA's
        mirror_upper_into(M)
        if self.coupling is None:  # (joint_friction's R, without its check: once per tick)
            C = np.array(pin.computeCoriolisMatrix(model, data, q, v))
            friction = np.empty(self.n)
            friction_force_into(friction, np.tanh(v), v, self.friction, self.damping)
        else:
            C = self.coriolis_matrix(q, v)
            friction = self.joint_friction(v)
        g = np.array(pin.computeGeneralizedGravity(model, data, q))
        return _new(DynamicsTerms, (M, C, g, friction))

    def applied(
        self, v: np.ndarray, tau: np.ndarray, tau_ext: np.ndarray | None = None
    ) -> np.ndarray:
        """τ + τ_ext − R(q̇), the generalized force besides C q̇ + G, shape (n,)."""
        v = self.check_vector(v, "v")
        tau = self.check_vector(tau, "tau")
        if tau_ext is not None:
            tau_ext = self.check_vector(tau_ext, "tau_ext")
        return self.applied_unchecked(v, tau, tau_ext)

    def applied_unchecked(
        self, v: np.ndarray, tau: np.ndarray, tau_ext: np.ndarray | None = None
    ) -> np.ndarray:
        """:meth:`applied` of float arrays of shape (n,), not checked: a new array."""
        if self.coupling is None:
            total = net_effort(tau, v, self.friction, self.damping)
        else:
            total = tau - self.joint_friction(v)
        if tau_ext is not None:
            total += tau_ext
        return total

    def forward_dynamics(
        self, q: np.ndarray, v: np.ndarray, tau: np.ndarray, tau_ext: np.ndarray | None = None
    ) -> np.ndarray:
        """Joint accelerations q̈ = M⁻¹(τ + τ_ext − C q̇ − G − R), shape (n,).

        ABA, or (with mimic joints, which ABA does not handle) a Cholesky solve with M.

        Args:
            q: Positions, shape (n,).
            v: Velocities, shape (n,).
            tau: Actuator efforts, shape (n,) [N or N m].
            tau_ext: External generalized forces (e.g. contact Jᵀf), shape (n,).
        """
        return self.forward_dynamics_unchecked(*self.check_state(q, v, tau, tau_ext))

    def forward_dynamics_unchecked(
        self, q: np.ndarray, v: np.ndarray, tau: np.ndarray, tau_ext: np.ndarray | None = None
    ) -> np.ndarray:
        """:meth:`forward_dynamics` of float arrays of shape (n,), not checked (per tick)."""
        if self.coupling is None:  # (applied_unchecked's sum, inline: once per tick)
            total = net_effort(tau, v, self.friction, self.damping)
            if tau_ext is not None:
                total += tau_ext
            return pin.aba(self.model, self.data, q, v, total)  # a new array
        total = self.applied_unchecked(v, tau, tau_ext)
        total -= pin.nonLinearEffects(self.model, self.data, q, v)
        return np.linalg.solve(self.mass_matrix(q), total)

    def forward_derivatives(
        self, q: np.ndarray, v: np.ndarray, tau: np.ndarray, tau_ext: np.ndarray | None = None
    ) -> ForwardDerivatives:
        """q̈ of :meth:`forward_dynamics` and ∂q̈/∂q, ∂q̈/∂q̇ (τ and τ_ext held), exact.

        Pinocchio's analytic ABA derivatives; with mimic joints (no ABA) the RNEA
        derivatives of the full model, reduced: Gᵀ RNEA_full(G q + c, G q̇, G q̈) = τ + τ_ext
        − R gives ∂q̈/∂q = −M⁻¹ Gᵀ ∂RNEA_full/∂q_full G and likewise for q̇.

        Args:
            q: Positions, shape (n,).
            v: Velocities, shape (n,).
            tau: Actuator efforts, shape (n,) [N or N m].
            tau_ext: External generalized forces, shape (n,), held fixed (their own
                derivatives are the caller's).
        """
        return self.forward_derivatives_unchecked(*self.check_state(q, v, tau, tau_ext))

    def forward_derivatives_unchecked(
        self, q: np.ndarray, v: np.ndarray, tau: np.ndarray, tau_ext: np.ndarray | None = None
    ) -> ForwardDerivatives:
        """:meth:`forward_derivatives` of float arrays of shape (n,), not checked (per tick)."""
        coupling = self.coupling
        if coupling is None:  # (applied_unchecked's sum, inline: once per estimator tick)
            friction, damping = self.friction, self.damping
            total = net_effort(tau, v, friction, damping)
            if tau_ext is not None:
                total += tau_ext
            friction_slope_into(self._slope, v, friction, damping)  # ∂R/∂q̇ is diagonal
            data = self.data
            dq, dv, M_inv = pin.computeABADerivatives(self.model, data, q, v, total)
            return _new(ForwardDerivatives, (data.ddq, dq, dv, M_inv, self._slope_row))
        total = self.applied_unchecked(v, tau, tau_ext)
        slope = self.friction_derivative(v)
        total -= pin.nonLinearEffects(self.model, self.data, q, v)
        M_inv = np.linalg.inv(self.mass_matrix(q))
        ddq = M_inv @ total
        qf, vf = coupling.state(q, v)
        G = coupling.G
        d_dq, d_dv, _ = pin.computeRNEADerivatives(coupling.full, coupling.data, qf, vf, G @ ddq)
        return ForwardDerivatives(
            ddq, -M_inv @ (G.T @ d_dq @ G), -M_inv @ (G.T @ d_dv @ G), M_inv, slope
        )

    def acceleration_jacobian(
        self, q: np.ndarray, v: np.ndarray, tau: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """∂q̈/∂q and ∂q̈/∂q̇ of :meth:`forward_dynamics` (no τ_ext), each (n, n) [1/s², 1/s].

        :meth:`forward_derivatives` with the friction's −M⁻¹ ∂R/∂q̇ added.

        Args:
            q: Positions, shape (n,).
            v: Velocities, shape (n,).
            tau: Actuator efforts, shape (n,) [N or N m].
        """
        d = self.forward_derivatives(q, v, tau)
        M_inv = np.triu(d.M_inv) + np.triu(d.M_inv, 1).T
        slope = d.friction_slope
        if slope.shape[0] != self.n:  # the diagonal as one row
            slope = np.diag(slope[0])
        return np.array(d.ddq_dq), np.array(d.ddq_dv_rigid) - M_inv @ slope
