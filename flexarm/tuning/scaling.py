"""The scaling rule: the note's gains carried to another arm and path (docs/tuning.md).

The note chose h and K_v on its own plant (Sec. V: "these unknown plant parameters have
only been used to select the output scaling gains and the control gain matrix of the
fast control term"). The rule repeats that choice on another arm by holding the note's
dimensionless gain groups fixed. With the path size L [m], the slowest joint's elastic
frequency ω_f = min_i √(k_i / J_m,i) [rad/s] (the boundary-layer model of Eq. (2) with
the link frozen) and the task-space inertia of the quasi-steady-state model at the start
configuration Λ̄ = tr Λ / m, Λ = (J (M + J_m)⁻¹ Jᵀ)⁻¹ [kg], the task-space error dynamics
of the slow term of Eq. (11) with the gains of Eqs. (13)-(14),

    Λ ë + λ_d(g_p e, g_v ė) h_d ė + λ_p(g_p e, g_v ė) h_p e = f,

written in e* = e / L and t* = ω_f t, depend on the gains only through

    Π_p = h_p / (Λ̄ ω_f²),  Π_d = h_d / (Λ̄ ω_f),  Π_gp = g_p L,  Π_gv = g_v L ω_f,

and the fast term through its damping ratio Π_v = K_v / (2 √(k J_m)) per joint. The rule
sets these to the note's values (the note's arm, its square and k = 500 N·m/rad,
J_m = 1 kg·m²: Π_p = 0.0158, Π_d = 0.953, Π_gp = 18.9, Π_gv = 28.2, Π_v = 0.783). The groups it
cannot hold (the path's demand v / (L ω_f), the reference model's ω_n / ω_f, the motor
to link inertia ratio, the path's shape) are reported, so that a user sees how similar
the new problem is to the note's (docs/tuning.md).

**Null-space damping** (a redundant arm, n > m: ``controller.null_damping``, beyond the
note, docs/arms.md) has no note value to carry; its scale comes from the arm. Along the
self-motion direction n̂ (the unit null vector of J at the start, or the mean over an
orthonormal null basis) the slow model is one inertia I_n = n̂ᵀ (M + J_m) n̂ with no
stiffness, reached through the spring by the motor, J_m,n = n̂ᵀ J_m n̂. The motor torque
−K_null n̂ᵀ q̇ on the two-mass chain (motor J_m,n, spring k, link I_n − J_m,n) with the fast
term K_v (q̇ − q̇_m) has the characteristic polynomial
s [(J_m,n M_n / k) s³ + (K_v M_n / k) s² + I_n s + K_null] with M_n = I_n − J_m,n, whose
Routh condition is K_null < K_v I_n / J_m,n (the link's velocity is fed back at the motor,
non-collocated: above that bound the elastic mode is unstable), and whose slow pole is the
self-motion's decay rate K_null / I_n. The rule starts at 5 % of the bound,
K_null = 0.05 K_v I_n / J_m,n (on the three-link arm with the note's K_v: I_n = 1.99 kg·m²,
bound 69.7, start 3.5 N·m·s/rad, a decay rate of 1.7 1/s: a few seconds, well inside a
15 s side of the square and well below the elastic mode), the value measured in
docs/arms.md to damp the self-motion without moving the overshoot (K_null = 5: 0.362 m
against 0.361 m).

The baselines are carried by the same scales: Tomei's K_p with k and K_d with √(k J_m)
(motor side); Spong's Λ with ω_f, K_d with the joint-space inertia M̄ = tr(M + J_m) / n
times ω_f, and K_v like the fuzzy law's.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from flexarm.errors import ScenarioError
from flexarm.ik import solve_ik
from flexarm.parameters import per_joint

#: The rule's null-space damping as a fraction of its Routh bound (module docstring).
NULL_DAMPING_FRACTION = 0.05
#: Samples of one lap used to measure the path's size L.
_PATH_SAMPLES = 2001


@dataclass(frozen=True)
class Scales:
    """The scales of one scenario that the rule reads.

    Attributes:
        task_inertia_kg: Λ̄ = tr Λ / m at the start configuration [kg].
        joint_inertia_kgm2: M̄ = tr(M + J_m) / n at the start configuration [kg·m²].
        stiffness: k per joint [N·m/rad] (the joint model's ``nominal_stiffness()``;
            for the nonlinear model its large-load k1).
        motor_inertia: J_m per joint [kg·m²].
        elastic_frequency: ω_f = min_i √(k_i / J_m,i) [rad/s].
        path_size_m: L, the largest extent of the path along a task axis [m] (a
            square's side, a circle's diameter).
        path_speed: v, the path's length over its lap time [m/s].
        reach_m: the arm's reach R (sum of the joint-to-tip distances) [m].
        omega_n: the reference model's ω_n [rad/s].
        null_inertia_kgm2: I_n = n̂ᵀ (M + J_m) n̂ along the self-motion at the start
            configuration [kg·m²] (module docstring); None when the arm is not redundant.
        null_motor_inertia_kgm2: J_m,n = n̂ᵀ J_m n̂ [kg·m²]; None when not redundant.
    """

    task_inertia_kg: float
    joint_inertia_kgm2: float
    stiffness: tuple[float, ...]
    motor_inertia: tuple[float, ...]
    elastic_frequency: float
    path_size_m: float
    path_speed: float
    reach_m: float
    omega_n: float
    null_inertia_kgm2: float | None = None
    null_motor_inertia_kgm2: float | None = None

    def null_damping_bound(self, kv: float) -> float | None:
        """The Routh bound K_v I_n / J_m,n on K_null [N·m·s/rad] (module docstring)."""
        if self.null_inertia_kgm2 is None or self.null_motor_inertia_kgm2 is None:
            return None
        return kv * self.null_inertia_kgm2 / self.null_motor_inertia_kgm2

    def groups(self) -> dict[str, float]:
        """The dimensionless groups the rule does not hold (module docstring)."""
        joint = np.sqrt(np.asarray(self.stiffness) / np.asarray(self.motor_inertia))
        return {
            "path demand v / (L ω_f)": self.path_speed / (self.path_size_m
                                                          * self.elastic_frequency),
            "reference ω_n / ω_f": self.omega_n / self.elastic_frequency,
            "path size L / R": self.path_size_m / self.reach_m,
            "joint spread max ω_i / min ω_i": float(joint.max() / joint.min()),
        }


def scales(scenario: Any) -> Scales:
    """The :class:`Scales` of a scenario (:class:`flexarm.scenario.Scenario`).

    Raises:
        ScenarioError: the scenario does not build, or its start is not reachable.
    """
    from flexarm.errors import FlexarmError

    try:
        plant = scenario.build_plant()
        trajectory = scenario.build_trajectory()
        reference = scenario.build_reference()
        arm = plant.arm
        q0 = solve_ik(arm, trajectory(0.0)[0])  # the simulator's default start
    except FlexarmError as exc:
        raise ScenarioError(f"scaling rule: {exc}") from exc
    joints = plant.joints
    n = arm.nq
    if not callable(getattr(joints, "nominal_stiffness", None)):
        raise ScenarioError(f"scaling rule: the joint model {joints.name!r} has no "
                            "nominal_stiffness() (the stiffness that sets the elastic time "
                            "scale; docs/joints.md)")
    k = per_joint(joints.nominal_stiffness(), n, "joints.stiffness", ScenarioError)
    jm = per_joint(joints.motor_inertia, n, "joints.motor_inertia", ScenarioError)
    if not (np.all(np.isfinite(k)) and np.all(k > 0)):
        raise ScenarioError(f"scaling rule: the joint model {joints.name!r} declares no "
                            "positive stiffness")
    inertia = arm.mass_matrix(q0) + np.diag(jm)  # the quasi-steady-state model
    J = arm.jacobian(q0)
    task = np.linalg.inv(J @ np.linalg.solve(inertia, J.T))
    null_inertia = null_motor = None
    if n > J.shape[0]:  # redundant: the self-motions span the last n - m right singular vectors
        basis = np.linalg.svd(J)[2][J.shape[0]:].T
        null_inertia = float(np.trace(basis.T @ inertia @ basis) / basis.shape[1])
        null_motor = float(np.trace(basis.T @ np.diag(jm) @ basis) / basis.shape[1])
    t = np.linspace(0.0, trajectory.duration, _PATH_SAMPLES)
    points = trajectory.sample(t)[0]
    length = float(np.sum(np.linalg.norm(np.diff(points, axis=0), axis=1)))
    return Scales(
        task_inertia_kg=float(np.trace(task) / task.shape[0]),
        joint_inertia_kgm2=float(np.trace(inertia) / n),
        stiffness=tuple(float(v) for v in k),
        motor_inertia=tuple(float(v) for v in jm),
        elastic_frequency=float(np.min(np.sqrt(k / jm))),
        path_size_m=float(np.max(np.ptp(points, axis=0))),
        path_speed=length / trajectory.duration,
        reach_m=_reach(arm),
        omega_n=float(reference.omega_n),
        null_inertia_kgm2=null_inertia,
        null_motor_inertia_kgm2=null_motor,
    )


def _reach(arm: Any) -> float:
    """Sum of the distances between successive joints and to the tip, at q = 0 [m]."""
    import pinocchio as pin

    data = arm.model.createData()
    q = np.zeros(arm.nq)
    pin.forwardKinematics(arm.model, data, q)
    pin.updateFramePlacements(arm.model, data)
    origins = [data.oMi[j].translation for j in range(1, arm.model.njoints)]
    origins.append(data.oMf[arm.model.getFrameId(arm.end_effector)].translation)
    return float(sum(np.linalg.norm(b - a) for a, b in zip(origins, origins[1:], strict=False)))

def _uniform(values: np.ndarray) -> float | tuple[float, ...]:
    """One number when every joint has the same value, else one per joint."""
    if np.allclose(values, values[0], rtol=1e-12, atol=0.0):
        return float(values[0])
    return tuple(float(v) for v in values)


def scaled_gains(scenario: Any, controller: str | None = None,
                 reference: Any = None) -> dict[str, float | tuple[float, ...]]:
    """The note's gains carried to ``scenario`` by the rule of the module docstring.

    Args:
        scenario: the target (its arm, joints, path and reference model; the gains it
            holds are not read).
        controller: the controller kind (default the scenario's): ``fuzzy``, ``pd`` or
            ``spong``; any other kind has no rule (empty result).
        reference: where the note's gains come from (default the built-in ``nominal``
            scenario: the note's arm and square, its gains are each controller's
            defaults).

    Returns:
        Scenario paths (``controller.output_gains.position``, ``controller.kv``, ...) to
        values; per-joint gains are a tuple when the joints differ. For the fuzzy law on
        a redundant arm also ``controller.null_damping`` (module docstring).
    """
    from flexarm.controllers import CONTROLLERS
    from flexarm.scenario import load_scenario

    kind = controller or str(scenario.section("controller").get("kind", "fuzzy"))
    note = load_scenario("nominal") if reference is None else reference
    src, dst = scales(note), scales(scenario)
    gains: Any = note.with_controller(kind).build_controller() \
        if kind in CONTROLLERS.names() else None
    inertia = dst.task_inertia_kg / src.task_inertia_kg
    freq = dst.elastic_frequency / src.elastic_frequency
    size = src.path_size_m / dst.path_size_m
    k_src, jm_src = np.asarray(src.stiffness), np.asarray(src.motor_inertia)
    k_dst, jm_dst = np.asarray(dst.stiffness), np.asarray(dst.motor_inertia)
    fast = np.sqrt(k_dst * jm_dst) / float(np.sqrt(k_src * jm_src).mean())
    out: dict[str, float | tuple[float, ...]] = {}
    if kind == "fuzzy" and gains is not None:
        g, h = gains.input_gains, gains.output_gains
        out["controller.input_gains.position"] = _times(g.position, size)
        out["controller.input_gains.velocity"] = _times(g.velocity, size / freq)
        out["controller.output_gains.position"] = _times(h.position, inertia * freq**2)
        out["controller.output_gains.velocity"] = _times(h.velocity, inertia * freq)
        out["controller.kv"] = _uniform(_mean(gains.kv) * fast)
        bound = dst.null_damping_bound(_mean(out["controller.kv"]))
        if bound is not None:
            out["controller.null_damping"] = NULL_DAMPING_FRACTION * bound
    elif kind == "pd" and gains is not None:
        out["controller.kp"] = _uniform(_mean(gains.kp) * k_dst / float(k_src.mean()))
        out["controller.kd"] = _uniform(_mean(gains.kd) * fast)
    elif kind == "spong" and gains is not None:
        joint = dst.joint_inertia_kgm2 / src.joint_inertia_kgm2
        out["controller.lam"] = _times(_mean(gains.lam), freq)
        out["controller.kd"] = _times(_mean(gains.kd), joint * freq)
        out["controller.kv"] = _uniform(_mean(gains.kv) * fast)
    return out


def _mean(value: Any) -> float:
    return float(np.mean(np.asarray(value, dtype=float)))


def _times(value: Any, factor: float) -> float | tuple[float, ...]:
    arr = np.atleast_1d(np.asarray(value, dtype=float)) * factor
    return float(arr[0]) if arr.size == 1 else tuple(float(v) for v in arr)
