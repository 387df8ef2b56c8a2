"""The MSAC composite controller, the direct adaptive law of the note's ref. [6].

Ulrich, Sasiadek and Barkana ("Modeling and direct adaptive control of a flexible-joint
manipulator", JGCD 35(1), 2012; the note's ref. [6]) stabilise the slow (rigid) dynamics
with a direct model-reference adaptive law of the simple adaptive control (SAC) family
and add the note's fast term; their abstract says the adaptive law is compared with "its
nonadaptive version". Their exact modification is not available to us; this is the
reconstruction, every choice with its source (docs/beyond.md):

    τ = Jᵀ(q) u_s + K_v (q̇ − q̇_m)                                     (the note's Eq. 11)
    u_s = K(t) r,   r = [e_z; x_m; u_m],   K = [K_e  K_x  K_u] = K_I + K_P          (SAC)
    K_P = e_z rᵀ T̄,   K̇_I = e_z rᵀ T − σ (K_I − K_0)

* **SAC** (Sobel, Kaufman & Mabius, "Implicit adaptive control for a class of MIMO
  systems", IEEE TAES 18(5), 1982; Kaufman, Barkana & Sobel, *Direct Adaptive Control
  Algorithms*, 2nd ed., Springer 1998, Ch. 3-4): the control is an adaptive output
  feedback K_e e_y plus adaptive feed-forward of the model state K_x x_m and of its input
  K_u u_m, no plant model and no observer; each gain is the sum of a proportional term
  K_P = e rᵀ T̄ and an integral term K̇_I = e rᵀ T, T and T̄ diagonal and positive.
  Here x_m = [p_m, v_m] is the reference model's state (Eq. 6, C_m = I) and
  u_m = [p_d, v_d] its input (Eq. 8).
* **The square output** (Barkana, "Simple adaptive control -- a stable direct model
  reference adaptive control methodology -- brief survey", Int. J. Adapt. Control Signal
  Process. 28, 2014, Sec. 4: SAC needs a plant that is almost strictly passive (ASPR), i.e.
  square, minimum-phase with a positive definite CB): the adaptation is driven by
  e_z = z_m − z_p with z = p + α ṗ, the position error plus the velocity error weighted by
  α [s]. For the slow model (M(q) + J_m) q̈ = τ_s seen through Jᵀ, the map from the task
  force u_s to z is relative degree one with CB = α Λ(q)⁻¹ > 0 (Λ the task-space inertia)
  and a stable zero at −1/α per axis: ASPR. Chosen over the parallel feed-forward
  compensator (Barkana 2014, Sec. 5) because it needs only α, not a stabilising gain of
  the plant, and because it is the sliding-variable output the flexible-joint literature
  uses for the slow subsystem (Spong's σ, the note's baseline); it makes e_z a scalar
  combination per axis, so the adaptive gains act on the note's e_y = [e_p; e_v] as
  K_e (e_p + α e_v).
* **σ-modification** (Ioannou & Kokotovic, "Instability analysis and improvement of
  robustness of adaptive control", Automatica 20(5), 1984; Kaufman et al. 1998, Sec. 4.5):
  the leakage −σ (K_I − K_0) keeps the integral gains bounded under disturbances and
  noise; it leaks towards the fixed gains K_0 rather than zero (Ioannou & Sun, *Robust
  Adaptive Control*, 1996, Sec. 8.4: leakage towards a prior estimate), so that the law
  relaxes to its non-adaptive version, the one ref. [6] compares with.
* **Adaptation off** (``adaptive = false``): K = K_0, the fixed-gain composite law
  τ = Jᵀ K_e0 (e_p + α e_v) + K_v (q̇ − q̇_m), Eq. (11) with constant K_p = K_e0 and
  K_d = α K_e0 (K_x0 = K_u0 = 0: the note gives none; a test holds this).

The integral gains K_I (m × 5m) are the controller state, row-major; K_I(0) = K_0.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from flexarm.controllers.base import CONTROLLERS, Controller, InstantController, Observation
from flexarm.parameters import parameter

if TYPE_CHECKING:
    from flexarm.plant import FlexibleJointArm
    from flexarm.trajectory import Trajectory


@CONTROLLERS.register
@dataclass(frozen=True)
class MSACController(InstantController):
    """Modified simple adaptive composite controller (module docstring).

    Attributes:
        alpha: α [s], weight of the velocity error in the square output z = p + α ṗ.
        ke: K_e0 [N/m], the fixed output-feedback gain K_I(0) on e_z (the
            non-adaptive law: K_p = K_e0, K_d = α K_e0).
        gamma_e: T on the e_z columns [N/(m³·s)]: the integral adaptation rate of K_e.
        gamma_ff: T on the x_m and u_m columns [N/(m³·s)], per unit of the signal
            (m or m/s): the rate of the feed-forward gains K_x, K_u.
        proportional: T̄ = proportional × T [s]: the weight of the proportional gains.
        sigma: σ [1/s], the leakage of K_I towards K_0.
        kv: K_v [N·m·s/rad] of the fast term, scalar or one per joint (note: 35).
        adaptive: False freezes K = K_0 (the fixed-gain law).

    The defaults are ours (ref. [6]'s are not available), chosen by a handful of runs on
    the note's nominal plant (docs/beyond.md): K_e0 = 20 N/m with α = 1 s is a fixed-gain
    law about as good as the fuzzy one (0.41 m overshoot); γ_e = 50 lowers it to 0.29 m;
    γ_ff = 0.5 diverges within a lap, 0.02 leaves the feed-forward gains inert, 0.05 is
    between; σ = 2 1/s because with the comparison's sensor noise (docs/beyond.md)
    σ = 0.1 diverged on every plant and σ = 1 on the soft one (the noise in e_z feeds
    the integral gains; the leakage bounds them), at no cost on the clean nominal run
    (overshoot 0.293 m against 0.288 m with σ = 0.1).
    """

    name: ClassVar[str] = "msac"
    reads_dynamics: ClassVar[bool] = False  # J, the output z and the reference model
    alpha: float = parameter(1.0, "s", "α, velocity weight of the square output p + α ṗ",
                             bound="positive")
    ke: float = parameter(20.0, "N/m", "K_e0, the fixed gain on e_p + α e_v (K_I(0))",
                          bound="nonnegative")
    gamma_e: float = parameter(
        50.0, "N/(m³·s)", "T on the error columns: integral adaptation rate of K_e",
        bound="nonnegative")
    gamma_ff: float = parameter(
        0.05, "N/(m³·s)", "T on the x_m, u_m columns: rate of the feed-forward gains",
        bound="nonnegative")
    proportional: float = parameter(0.1, "s", "T̄ = proportional × T (proportional gains)",
                                    bound="nonnegative")
    sigma: float = parameter(2.0, "1/s", "σ, leakage of K_I towards K_0",
                             bound="nonnegative")
    kv: float | tuple[float, ...] = parameter(
        35.0, "N·m·s/rad", "K_v, damping of the fast term K_v (q̇ − q̇_m) (note: 35)",
        bound="nonnegative", per="joint")
    adaptive: bool = parameter(True, doc="false: the fixed-gain law K = K_0")

    @property
    def state_size(self) -> int:  # type: ignore[override]
        """m × 5m integral gains, m = 2 task axes (set by :meth:`bind` for other m)."""
        return self._m * 5 * self._m

    @property
    def _m(self) -> int:
        return int(getattr(self, "_task_dim", 2))

    def bind(self, plant: FlexibleJointArm, trajectory: Trajectory | None) -> Controller:
        """Check the sizes (the base's bind); size the gains to the arm's task (m axes)."""
        super().bind(plant, trajectory)
        bound = copy.copy(self)
        object.__setattr__(bound, "_task_dim", plant.arm.task.dim)
        return bound

    def _weights(self, m: int) -> np.ndarray:
        """diag T (5m,): gamma_e on e_z, gamma_ff on x_m and u_m."""
        return np.concatenate([np.full(m, self.gamma_e), np.full(4 * m, self.gamma_ff)])

    def _fixed(self, m: int) -> np.ndarray:
        """K_0 (m, 5m): K_e0 I on e_z, zero feed-forward."""
        k0 = np.zeros((m, 5 * m))
        k0[:, :m] = self.ke * np.eye(m)
        return k0

    def initial_state(self, obs: Observation) -> np.ndarray:
        """K_I(0) = K_0, row-major."""
        return self._fixed(obs.p_d.size).ravel()

    def _signals(self, obs: Observation) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(e_y = [e_p, e_v], e_z = e_p + α e_v, r = [e_z, x_m, u_m])."""
        e = obs.error  # Eq. (10)
        m = e.size // 2
        e_z = e[:m] + self.alpha * e[m:]
        return e, e_z, np.concatenate([e_z, obs.y_ref, obs.p_d, obs.v_d])

    def _gains(self, z: np.ndarray, e_z: np.ndarray, r: np.ndarray) -> np.ndarray:
        """K = K_I + K_P (m, 5m); K_0 when not adaptive."""
        m = e_z.size
        k_i = z.reshape(m, 5 * m)
        if not self.adaptive:
            return k_i
        return k_i + np.outer(e_z, r * (self.proportional * self._weights(m)))

    def instant(self, obs: Observation, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(τ [N·m], K̇_I row-major, the logs) at this instant (module docstring)."""
        _, e_z, r = self._signals(obs)
        gains = self._gains(z, e_z, r)
        m = e_z.size
        tau = obs.arm.J.T @ (gains @ r) + np.asarray(self.kv) * (obs.dq - obs.dqm)
        ke = np.diag(gains[:, :m])
        logs = np.concatenate([ke, self.alpha * ke, [np.linalg.norm(gains[:, m:3 * m]),
                                                     np.linalg.norm(gains[:, 3 * m:])]])
        if not self.adaptive:
            return tau, np.zeros_like(z), logs
        k_i = z.reshape(m, 5 * m)
        dk = np.outer(e_z, r * self._weights(m)) - self.sigma * (k_i - self._fixed(m))
        return tau, dk.ravel(), logs

    def log_names(self, plant: FlexibleJointArm) -> tuple[str, ...]:
        """K_p1.. = diag K_e [N/m], K_d1.. = α diag K_e [N·s/m], ‖K_x‖, ‖K_u‖ (Frobenius)."""
        m = plant.arm.task.dim
        return (tuple(f"Kp{i + 1}" for i in range(m)) + tuple(f"Kd{i + 1}" for i in range(m))
                + ("Kx_norm", "Ku_norm"))
