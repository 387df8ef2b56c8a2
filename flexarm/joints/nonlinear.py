"""A nonlinear harmonic-drive joint: friction, hardening, soft wind-up, inertial coupling.

The note validates its controller on "a more realistic nonlinear joint stiffness model,
that includes friction, nonlinear joint stiffness, soft-windup effect, and inertial
couplings between motor and link accelerations", referring to its ref. [6] (Ulrich,
Sasiadek, Barkana, JGCD 35(1), 2012) for the equations, which we do not have. This module
reconstructs that model from the standard harmonic-drive and flexible-joint literature;
every effect is switchable and off reduces it to the note's Eqs. (1)-(2) exactly
(docs/joints.md gives the equations, the sources and the choice of every number).

With δ = q_m − q [rad] and all quantities on the link side of the (optional) gear::

    τ_s(δ, δ̇) = k1 δ                                  linear spring, Eqs. (1)-(2)
               + k3 δ³                                 hardening       (hardening)
               − (k1 − k0) δ_w tanh(δ/δ_w)             soft wind-up    (soft_windup)
               + d δ̇                                   joint damping   (joint_damping)
    τ_f(q̇_m) = [F_c + (F_s − F_c) exp(−(q̇_m/v_s)²)] tanh(q̇_m/ε) + F_v q̇_m   (friction)
    S[i, k] = J_m,k / r_k  for i < k, else 0           rotor coupling  (inertial_coupling)

The spring energy is the exact integral of the elastic part::

    V(δ) = ½ k1 δ² + ¼ k3 δ⁴ − (k1 − k0) δ_w² ln cosh(δ/δ_w)
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, ClassVar

import numpy as np

from flexarm.errors import JointModelError
from flexarm.joints.base import JOINT_MODELS, broadcast
from flexarm.parameters import check_parameters, parameter, parameters

_LN2 = float(np.log(2.0))

@JOINT_MODELS.register
@dataclass(frozen=True)
class NonlinearJoints:
    """Harmonic-drive joints: the note's nonlinear joint model, reconstructed.

    Every parameter is a scalar or one value per joint, on the link side of the gear
    (the note has no gear: r = 1, motor and link angles in the same units). The
    defaults are literature-plausible magnitudes scaled to the note's arm, whose
    closed-loop square run has joint torques of ~5-30 N·m, motor speeds of ~0.1-0.9
    rad/s and joint deflections of ~0.003-0.07 rad; docs/joints.md justifies each one.

    The coupling S is constant, which is exact when all joint axes are parallel (a planar
    arm such as the note's). The rotor inertia the links carry (rotor k spinning with
    q̇_1 + … + q̇_(k−1), which would add J_m,k / r_k² to M(q)) is neglected: M(q) stays the
    URDF's link inertia, as in Eqs. (1)-(2), so the switch changes only the cross term.

    Attributes:
        stiffness: k1 [N·m/rad], the linear (large-load) stiffness (note: 500 nominal).
        motor_inertia: J_m [kg·m²], rotor inertia reflected to the link side (note: 1).
        friction: switch for the motor friction τ_f (Coulomb + viscous + Stribeck;
            Armstrong-Hélouvry, Dupont & Canudas de Wit 1994).
        hardening: switch for the cubic hardening term k3 δ³ (Tuttle & Seering 1996;
            Taghirad & Bélanger 1998).
        soft_windup: switch for the soft wind-up, stiffness k0 < k1 for |δ| ≲ δ_w: a C∞
            version of the piecewise-linear wind-up curve (Tuttle & Seering 1996;
            Kircanski & Goldenberg 1997) with the same asymptotes.
        inertial_coupling: switch for the rotor coupling S of the full flexible-joint
            model (De Luca & Book, Springer Handbook of Robotics; Spong 1987 neglects it).
        joint_damping: switch for the viscous spring damping d δ̇ (off by default).
        cubic_stiffness: k3 [N·m/rad³]; default 6.0e4, so the local stiffness
            k1 + 3 k3 δ² doubles at δ = 0.053 rad and reaches 2.8 k1 at the largest
            deflection of the square run (0.07 rad).
        windup_stiffness: k0 [N·m/rad], the stiffness at zero deflection, 0 < k0 <= k1;
            default 150 (k0/k1 = 0.3, below the note's "soft" 200).
        windup_angle: δ_w [rad], the width of the soft region; default 0.01, about the
            RMS deflection of joint 1 on the note's square; the torque at δ_w, 2.4 N·m,
            is ~8 % of the peak torque.
        coulomb_friction: F_c [N·m]; default 0.5 (~2 % of the peak torque, a third of
            joint 2's RMS torque).
        static_friction: F_s [N·m], the friction at breakaway; default 0.8 (60 % above
            F_c, so that the Stribeck drop is pronounced).
        viscous_friction: F_v [N·m·s/rad]; default 1.0 (1 N·m at 1 rad/s).
        stribeck_velocity: v_s [rad/s]; default 0.05, well below the arm's motor speeds
            so that the friction drop is crossed at every reversal.
        friction_smoothing: ε [rad/s] of the regularisation sgn(v) ≈ tanh(v/ε); default
            0.01, 1-10 % of the motor speeds, so that the friction's slope F_s/(ε J_m) =
            80 1/s stays near the fast loop's own K_v/J_m = 35 1/s (no integrator crawl).
        damping: d [N·m·s/rad] of the spring; default 1.0 (joint mode ζ ≈ 2 %, used only
            with ``joint_damping``).
        gear_ratio: r [-], motor angle over link angle; only the coupling depends on it,
            S = J_m / r (note: no gear, r = 1).
    """

    name: ClassVar[str] = "nonlinear"
    stiffness: float | np.ndarray = parameter(
        500.0, "N·m/rad", "k1, the linear (large-load) stiffness", bound="positive", per="joint")
    motor_inertia: float | np.ndarray = parameter(
        1.0, "kg·m²", "J_m, rotor inertia on the link side", bound="positive", per="joint")
    friction: bool = parameter(True, doc="motor friction τ_f on/off")
    hardening: bool = parameter(True, doc="cubic hardening k3 δ³ on/off")
    soft_windup: bool = parameter(True, doc="soft wind-up (k0 near δ = 0) on/off")
    inertial_coupling: bool = parameter(True, doc="motor-link inertial coupling S on/off")
    joint_damping: bool = parameter(False, doc="viscous spring damping d δ̇ on/off")
    cubic_stiffness: float | np.ndarray = parameter(
        6.0e4, "N·m/rad³", "k3 of the hardening term", bound="nonnegative", per="joint")
    windup_stiffness: float | np.ndarray = parameter(
        150.0, "N·m/rad", "k0, the stiffness at zero deflection (<= k1)", bound="positive",
        per="joint")
    windup_angle: float | np.ndarray = parameter(
        0.01, "rad", "δ_w, the width of the soft region", bound="positive", per="joint")
    coulomb_friction: float | np.ndarray = parameter(
        0.5, "N·m", "F_c, Coulomb friction", bound="nonnegative", per="joint")
    static_friction: float | np.ndarray = parameter(
        0.8, "N·m", "F_s, friction at breakaway", bound="nonnegative", per="joint")
    viscous_friction: float | np.ndarray = parameter(
        1.0, "N·m·s/rad", "F_v, viscous friction", bound="nonnegative", per="joint")
    stribeck_velocity: float | np.ndarray = parameter(
        0.05, "rad/s", "v_s, the Stribeck velocity", bound="positive", per="joint")
    friction_smoothing: float | np.ndarray = parameter(
        0.01, "rad/s", "ε of sgn(v) ≈ tanh(v/ε)", bound="positive", per="joint")
    damping: float | np.ndarray = parameter(
        1.0, "N·m·s/rad", "d, the spring damping (with joint_damping)", bound="nonnegative",
        per="joint")
    gear_ratio: float | np.ndarray = parameter(
        1.0, "", "r, motor angle over link angle (the coupling S = J_m / r)", bound="positive",
        per="joint")

    def __post_init__(self) -> None:
        check_parameters(self, JointModelError)
        k1 = np.atleast_1d(np.asarray(self.stiffness, dtype=float))
        k0 = np.atleast_1d(np.asarray(self.windup_stiffness, dtype=float))
        if 1 in (k0.size, k1.size) or k0.size == k1.size:  # else for_joints reports the sizes
            k1, k0 = np.broadcast_arrays(k1, k0)
            bad = np.flatnonzero(k0 > k1)
            if bad.size:
                j = int(bad[0])
                raise JointModelError(
                    f"joint {j + 1}: windup_stiffness must be <= stiffness ({k1[j]:g} N·m/rad), "
                    f"got {k0[j]:g}"
                )

    def for_joints(self, n: int) -> NonlinearJoints:
        """This model with every parameter as an array of shape (n,)."""
        arrays: dict[str, Any] = {
            name: broadcast(getattr(self, name), n, name)
            for name, p in parameters(NonlinearJoints).items() if p.kind == "numbers"
        }
        return replace(self, **arrays)

    # -- spring ----------------------------------------------------------------------------

    def spring_torque(self, deflection: np.ndarray, rate: np.ndarray) -> np.ndarray:
        """τ_s(δ, δ̇) [N·m]: k1 δ (+ k3 δ³) (− (k1 − k0) δ_w tanh(δ/δ_w)) (+ d δ̇).

        Args:
            deflection: δ = q_m − q [rad].
            rate: δ̇ = q̇_m − q̇ [rad/s].
        """
        d = np.asarray(deflection, dtype=float)
        torque = self.stiffness * d
        if self.hardening:
            torque = torque + self.cubic_stiffness * d**3
        if self.soft_windup:
            w = self.windup_angle
            torque = torque - (self.stiffness - self.windup_stiffness) * w * np.tanh(d / w)
        if self.joint_damping:
            torque = torque + self.damping * np.asarray(rate, dtype=float)
        return torque

    def spring_stiffness(self, deflection: np.ndarray) -> np.ndarray:
        """Local stiffness ∂τ_s/∂δ [N·m/rad] at deflection δ [rad] (always >= k0 > 0)."""
        d = np.asarray(deflection, dtype=float)
        stiffness = self.stiffness * np.ones_like(d)
        if self.hardening:
            stiffness = stiffness + 3.0 * self.cubic_stiffness * d**2
        if self.soft_windup:
            sech = 1.0 / np.cosh(np.clip(d / self.windup_angle, -350.0, 350.0))
            stiffness = stiffness - (self.stiffness - self.windup_stiffness) * sech**2
        return stiffness

    def spring_energy(self, deflection: np.ndarray) -> float:
        """V(δ) [J], the exact integral of the elastic part of τ_s from 0 to δ, summed."""
        d = np.asarray(deflection, dtype=float)
        energy = 0.5 * self.stiffness * d**2
        if self.hardening:
            energy = energy + 0.25 * self.cubic_stiffness * d**4
        if self.soft_windup:
            w = self.windup_angle
            energy = energy - (self.stiffness - self.windup_stiffness) * w**2 * _log_cosh(d / w)
        return float(np.sum(energy))

    # -- motor -----------------------------------------------------------------------------

    def motor_friction(self, dqm: np.ndarray) -> np.ndarray:
        """τ_f(q̇_m) [N·m], Coulomb + Stribeck (smoothed sign) + viscous, or zero."""
        v = np.asarray(dqm, dtype=float)
        if not self.friction:
            return np.zeros_like(v)
        fc, fs = self.coulomb_friction, self.static_friction
        level = fc + (fs - fc) * np.exp(-((v / self.stribeck_velocity) ** 2))
        return level * np.tanh(v / self.friction_smoothing) + self.viscous_friction * v

    def coupling(self) -> np.ndarray | None:
        """S [kg·m²]: S[i, k] = J_m,k / r_k for i < k (planar arm), or None when off.

        Rotor k sits on link k − 1 and spins about an axis parallel to all joint axes,
        at q̇_1 + … + q̇_(k−1) + r_k q̇_m,k; the cross term of its kinetic energy gives S.
        """
        if not self.inertial_coupling:
            return None
        jm = np.atleast_1d(np.asarray(self.motor_inertia, dtype=float))
        r = np.broadcast_to(np.atleast_1d(np.asarray(self.gear_ratio, dtype=float)), jm.shape)
        with np.errstate(over="ignore"):  # a tiny ratio: refused by the plant, not a warning
            return np.triu(np.broadcast_to(jm / r, (jm.size, jm.size)), k=1)

    def nominal_stiffness(self) -> np.ndarray:
        """k1 [N·m/rad] per joint, the large-deflection stiffness (the note's k)."""
        return np.asarray(self.stiffness, dtype=float)


def _log_cosh(x: np.ndarray) -> np.ndarray:
    """ln cosh x without overflow: |x| + ln(1 + e^(−2|x|)) − ln 2."""
    a = np.abs(x)
    return a + np.log1p(np.exp(-2.0 * a)) - _LN2
