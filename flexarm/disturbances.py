"""Sensor noise, external disturbances and actuator limits: what the note's runs leave out.

Three components, each a frozen dataclass of declared parameters read from its own
scenario section (``[noise]``, ``[disturbance]``, ``[actuators]``; docs/scenarios.md):

* :class:`SensorNoise` -- measurement noise on every joint's link and motor position and
  velocity. The controller sees ``x + n(t)``; the plant, the metrics and the written
  time series use the true state.
* :class:`Disturbance` -- an end-effector force step or pulse (a payload grab), mapped to
  the links as Jᵀ(q) F, and a band-limited random torque on every joint's link side.
* :class:`Actuators` -- motor torque saturation per joint, from the URDF's ``effort``
  limits or given, smooth enough for the adaptive integrator.

**The noise signal.** Every noise channel is a *random-phase multisine* (Schroeder,
"Synthesis of low-peak-factor signals and binary sequences with low autocorrelation",
IEEE Trans. Inf. Theory 16(1), 1970; Pintelon & Schoukens, *System Identification: A
Frequency Domain Approach*, 2nd ed., 2012, Sec. 2.2: the random-phase multisine)::

    n(t) = Σ_k a sin(2π f_k t + φ_k),   k = 1..K,   a = rms √(2/K)

with one frequency drawn uniformly in each of the K bands ((k−1) B/K, k B/K] of the
bandwidth B and the phases φ_k uniform on [0, 2π), all drawn once from the seed
(numpy's ``default_rng(SeedSequence([seed, channel]))``). Chosen over noise generated on
a grid and interpolated because it is exactly what the issue asks for and nothing else:
a deterministic, infinitely differentiable function of time (so the adaptive
integrator's error control stays valid and no grid spacing leaks into the step size),
with a flat spectrum exactly limited to (0, B] (no interpolation images), the requested
mean power exactly (each sine carries a²/2 = rms²/K), evaluable at any t without a
table, and bit-identical for a seed on every machine (numpy's generators are
platform-independent). Its amplitude distribution tends to a Gaussian as K grows (a sum
of K independent sines; K = :data:`COMPONENTS`). Channels (and joints) are independent:
a velocity sensor (tachometer, or a filtered encoder difference) has its own noise, not
the derivative of the position noise.

**Saturation.** A hard clip makes the right-hand side non-smooth at unknown times; here
the limit rounds off over a knee (Eq. in :func:`smooth_saturation`): the torque is
exactly the command up to (1 − knee) τ_max and tends to τ_max smoothly (continuous
second derivative), so the integrator needs no event detection.

:class:`BoundPerturbations` is one run's three, bound to its plant;
:class:`StackedPerturbations` those of the rows of a batch, evaluated for all at once.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from flexarm.errors import ScenarioError
from flexarm.parameters import check_parameters, parameter, per_joint

if TYPE_CHECKING:
    from flexarm.arm import Arm

__all__ = [
    "COMPONENTS",
    "Actuators",
    "BoundPerturbations",
    "Disturbance",
    "Multisine",
    "SensorNoise",
    "bind_perturbations",
    "smooth_saturation",
]

COMPONENTS = 48
"""Sines per noise channel K: enough for a near-Gaussian amplitude and a flat spectrum,
few enough that the noise stays a small part of an evaluation (docs/performance.md)."""


def _seed(value: float) -> int:
    """The integer that seeds a generator: the integer part of a number >= 0.

    A sweep draws its values as floats (``noise.seed=uniform:0:1e6``); two values with the
    same integer part give the same noise.
    """
    return int(np.floor(value))


@dataclass(frozen=True)
class Multisine:
    """Band-limited random signals, one per channel: a random-phase multisine each.

    ``n_c(t) = Σ_k amplitude_c sin(2π f_ck t + φ_ck)`` (module docstring), with the
    frequencies and phases drawn from ``SeedSequence([seed, stream, c])``.

    Attributes:
        rms: the RMS of every channel, shape (C,) [the signal's unit].
        bandwidth: B [Hz]: every frequency lies in (0, B].
        seed: the seed (an integer >= 0).
        stream: separates independent uses of one seed (noise, torque disturbance).
        components: sines per channel K.
    """

    rms: np.ndarray
    bandwidth: float
    seed: int
    stream: int
    components: int = COMPONENTS
    _omega: np.ndarray = field(init=False, repr=False, compare=False)
    _phase: np.ndarray = field(init=False, repr=False, compare=False)
    _amplitude: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        channels, k = np.asarray(self.rms).size, self.components
        omega = np.empty((channels, k))
        phase = np.empty((channels, k))
        bands = np.arange(k, dtype=float)
        for c in range(channels):
            rng = np.random.default_rng(np.random.SeedSequence([self.seed, self.stream, c]))
            omega[c] = 2.0 * np.pi * self.bandwidth * (bands + 1.0 - rng.random(k)) / k
            phase[c] = 2.0 * np.pi * rng.random(k)
        object.__setattr__(self, "_omega", omega)
        object.__setattr__(self, "_phase", phase)
        amplitude = np.asarray(self.rms, dtype=float).reshape(-1, 1) * np.sqrt(2.0 / k)
        object.__setattr__(self, "_amplitude", amplitude)

    def __call__(self, t: float) -> np.ndarray:
        """The signals at time t [s], shape (C,)."""
        return (self._amplitude * np.sin(self._omega * t + self._phase)).sum(axis=1)

    def sample(self, t: np.ndarray) -> np.ndarray:
        """The signals at the times t (N,), shape (N, C): :meth:`__call__` at each time.

        One call per time, so that the samples are bit for bit what the right-hand side
        saw at those times.
        """
        return np.array([self(ti) for ti in np.asarray(t, dtype=float).tolist()]).reshape(
            -1, self._omega.shape[0])


@dataclass(frozen=True)
class SensorNoise:
    """Measurement noise on the link and motor positions and velocities (``[noise]``).

    Every joint's link position q and motor position q_m get independent noise of RMS
    ``position_rms``, its link and motor velocities q̇, q̇_m noise of RMS ``velocity_rms``,
    all band-limited to ``bandwidth`` (module docstring). The end-effector output the
    task-space controllers see, Ω(q) and J(q) q̇ of Eq. (5), is computed from the noisy
    measurements, so it carries the noise through the kinematics.

    Attributes:
        seed: seed of the noise; its integer part is used (a number, so that a sweep may
            draw it). The same seed gives the same noise bit for bit.
        bandwidth: B [Hz]: the noise has a flat spectrum on (0, B].
        position_rms: RMS of the position noise [rad], scalar or one per joint.
        velocity_rms: RMS of the velocity noise [rad/s], scalar or one per joint.
    """

    seed: float = parameter(0.0, "", "seed of the noise (its integer part is used)",
                            bound="nonnegative")
    bandwidth: float = parameter(20.0, "Hz", "B: the noise spectrum is flat on (0, B]",
                                 bound="positive")
    position_rms: float | tuple[float, ...] = parameter(
        0.0, "rad", "RMS of the link and motor position noise", bound="nonnegative",
        per="joint")
    velocity_rms: float | tuple[float, ...] = parameter(
        0.0, "rad/s", "RMS of the link and motor velocity noise", bound="nonnegative",
        per="joint")

    def __post_init__(self) -> None:
        check_parameters(self, ScenarioError, "noise.")

    @property
    def active(self) -> bool:
        """Whether any channel has noise."""
        return bool(np.any(np.asarray(self.position_rms) > 0)
                    or np.any(np.asarray(self.velocity_rms) > 0))

    def signal(self, n: int) -> Multisine:
        """The noise of an n-joint plant over its state layout [q, q̇, q_m, q̇_m], (4n,)."""
        pos = per_joint(self.position_rms, n, "noise.position_rms", ScenarioError)
        vel = per_joint(self.velocity_rms, n, "noise.velocity_rms", ScenarioError)
        return Multisine(np.concatenate([pos, vel, pos, vel]), self.bandwidth,
                         _seed(self.seed), stream=0)


@dataclass(frozen=True)
class Disturbance:
    """External disturbances on the links (``[disturbance]``).

    * an end-effector force F [N] (task frame), on from ``force_time`` for
      ``force_duration`` seconds (0: a step that stays on; a payload grab), applied to the
      links as the joint torque Jᵀ(q) F of the true configuration (the principle of
      virtual work); its switching times are integration breakpoints;
    * a band-limited random torque on every joint's link side, RMS ``torque_rms``, a
      random-phase multisine on (0, ``torque_bandwidth``] like the sensor noise (module
      docstring), seeded by ``seed``.

    Both act on Eq. (1), the link side: they are forces from the environment, not from
    the motors.

    Attributes:
        force: F [N], scalar (the same on every task axis) or one per task axis.
        force_time: when the force comes on [s].
        force_duration: how long it stays on [s]; 0 for a step.
        torque_rms: RMS of the random joint torque [N·m], scalar or one per joint.
        torque_bandwidth: its bandwidth [Hz].
        seed: seed of the random torque (its integer part).
    """

    force: float | tuple[float, ...] = parameter(
        0.0, "N", "end-effector force F of the step or pulse (task frame)", per="axis")
    force_time: float = parameter(0.0, "s", "when the force comes on", bound="nonnegative")
    force_duration: float = parameter(0.0, "s", "how long the force stays on (0: a step)",
                                      bound="nonnegative")
    torque_rms: float | tuple[float, ...] = parameter(
        0.0, "N·m", "RMS of the band-limited random link-side joint torque",
        bound="nonnegative", per="joint")
    torque_bandwidth: float = parameter(2.0, "Hz", "bandwidth of the random joint torque",
                                        bound="positive")
    seed: float = parameter(0.0, "", "seed of the random joint torque (its integer part)",
                            bound="nonnegative")

    def __post_init__(self) -> None:
        check_parameters(self, ScenarioError, "disturbance.")

    @property
    def has_force(self) -> bool:
        """Whether the force is nonzero."""
        return bool(np.any(np.asarray(self.force) != 0.0))

    @property
    def breakpoints(self) -> tuple[float, ...]:
        """The times the force switches [s] (empty without a force)."""
        if not self.has_force:
            return ()
        if self.force_duration > 0:
            return (self.force_time, self.force_time + self.force_duration)
        return (self.force_time,)

    def force_at(self, t: float) -> bool:
        """Whether the force is on at time t (on at the switch-on time, off at switch-off)."""
        if not self.has_force or t < self.force_time:
            return False
        return self.force_duration == 0 or t < self.force_time + self.force_duration


@dataclass(frozen=True)
class Actuators:
    """Motor torque limits (``[actuators]``).

    Saturation is on when ``saturate`` is true (limits from the URDF's ``effort``
    attributes, Pinocchio's ``model.effortLimit``) or when ``limit`` is given (which then
    replaces the URDF's). The applied torque is :func:`smooth_saturation` of the
    command; the metrics report the time the limit acts (``time_saturated_s``).

    Attributes:
        saturate: saturate at the URDF's effort limits (or at ``limit``).
        limit: τ_max [N·m], scalar or one per joint; None: the URDF's.
        knee: fraction of τ_max over which the limit rounds off, in (0, 1): the torque
            equals the command below (1 − knee) τ_max.
    """

    saturate: bool = parameter(False, doc="saturate the motor torques (URDF effort limits)")
    limit: float | tuple[float, ...] | None = parameter(
        None, "N·m", "τ_max per joint; default the URDF's effort limits", bound="positive",
        per="joint", kind="numbers")
    knee: float = parameter(0.05, "", "fraction of τ_max over which the limit rounds off",
                            bound="positive")

    def __post_init__(self) -> None:
        check_parameters(self, ScenarioError, "actuators.")
        if not self.knee < 1.0:
            raise ScenarioError(f"actuators.knee must be < 1, got {self.knee:g}")

    @property
    def active(self) -> bool:
        """Whether the torques are limited."""
        return self.saturate or self.limit is not None

    def limits(self, arm: Arm) -> np.ndarray:
        """τ_max [N·m] per joint of the arm: ``limit``, else the URDF's effort limits.

        Raises:
            ScenarioError: a limit of the wrong size, or a URDF effort that is not > 0.
        """
        if self.limit is not None:
            return per_joint(self.limit, arm.nq, "actuators.limit", ScenarioError)
        effort = np.asarray(arm.model.effortLimit, dtype=float)
        bad = np.flatnonzero(~(np.isfinite(effort) & (effort > 0)))
        if bad.size:
            name = arm.model.names[int(bad[0]) + 1]
            raise ScenarioError(
                f"actuators.saturate: joint {name!r} has effort limit {effort[bad[0]]:g} N·m "
                "in its URDF; give actuators.limit")
        return effort.copy()


def smooth_saturation(u: np.ndarray, limit: np.ndarray, knee: float | np.ndarray) -> np.ndarray:
    """The applied torque of a command u under the limit τ_max with a rounded knee.

    With a = (1 − knee) τ_max and w = knee τ_max::

        sat(u) = u                                   for |u| <= a
        sat(u) = sign(u) (a + w tanh((|u| − a) / w))  beyond

    Odd, monotone, |sat(u)| <= τ_max (equal only where tanh rounds to 1), with value,
    slope (1) and curvature (0) continuous at |u| = a, so the right-hand side stays
    twice continuously differentiable. The tanh knee is the C² blend of the identity
    into a constant; the note has no limits.
    """
    a = (1.0 - knee) * limit
    w = knee * limit
    excess = np.abs(u) - a
    return np.where(excess > 0, np.sign(u) * (a + w * np.tanh(np.maximum(excess, 0) / w)), u)


@dataclass(frozen=True)
class BoundPerturbations:
    """The perturbations of one run, bound to its plant (what the simulator evaluates).

    Attributes:
        noise: the measurement noise over the plant state [q, q̇, q_m, q̇_m], or None.
        force: F [N] per task axis (zeros without a force).
        disturbance: the disturbance settings (switch times), or None.
        torque: the random link torque signal (n channels) [N·m], or None.
        limit: τ_max [N·m] per joint, or None without saturation.
        knee: the saturation knee fraction.
    """

    noise: Multisine | None
    force: np.ndarray
    disturbance: Disturbance | None
    torque: Multisine | None
    limit: np.ndarray | None
    knee: float

    @property
    def breakpoints(self) -> tuple[float, ...]:
        """Times where the right-hand side jumps (the force's switches)."""
        return self.disturbance.breakpoints if self.disturbance is not None else ()

    def measure(self, t: float, x_plant: np.ndarray) -> np.ndarray:
        """What the controller sees of the plant state at t: x + n(t)."""
        return x_plant if self.noise is None else x_plant + self.noise(t)

    def link_torque(self, t: float, J: np.ndarray) -> np.ndarray | float:
        """The external link-side torque at t [N·m]: Jᵀ F (when on) plus the random torque."""
        out: np.ndarray | float = 0.0
        if self.disturbance is not None and self.disturbance.force_at(t):
            out = J.T @ self.force
        if self.torque is not None:
            out = out + self.torque(t)
        return out

    def apply(self, tau: np.ndarray) -> np.ndarray:
        """The applied motor torque for the command tau [N·m]."""
        if self.limit is None:
            return tau
        return smooth_saturation(tau, self.limit, self.knee)

    def saturated(self, tau: np.ndarray) -> np.ndarray:
        """Per sample, whether the limit changes some joint's torque: |τ| > (1 − knee) τ_max.

        Args:
            tau: commanded torques (N, n) [N·m].
        """
        if self.limit is None:
            return np.zeros(tau.shape[0], dtype=bool)
        return np.any(np.abs(tau) > (1.0 - self.knee) * self.limit, axis=1)


def bind_perturbations(arm: Arm, noise: SensorNoise | None, disturbance: Disturbance | None,
                       actuators: Actuators | None) -> BoundPerturbations | None:
    """The perturbations of a run on ``arm``, or None when there are none (the exact path).

    Raises:
        ScenarioError: a per-joint or per-axis value of the wrong size, or an effort
            limit that is not > 0.
    """
    n, m = arm.nq, arm.task.dim
    signal = noise.signal(n) if noise is not None and noise.active else None
    force = np.zeros(m)
    torque = None
    if disturbance is not None:
        force = per_joint(disturbance.force, m, "disturbance.force", ScenarioError, "axis")
        rms = per_joint(disturbance.torque_rms, n, "disturbance.torque_rms", ScenarioError)
        if np.any(rms > 0):
            torque = Multisine(rms, disturbance.torque_bandwidth, _seed(disturbance.seed),
                               stream=1)
    limit = actuators.limits(arm) if actuators is not None and actuators.active else None
    has_force = disturbance is not None and disturbance.has_force
    if signal is None and not has_force and torque is None and limit is None:
        return None
    return BoundPerturbations(signal, force, disturbance if has_force else None, torque, limit,
                              actuators.knee if actuators is not None else 0.05)


class StackedPerturbations:
    """The noise, disturbances and limits of the rows, evaluated for all at once.

    The element-wise arithmetic of :class:`BoundPerturbations` on
    stacked rows: the multisines' amplitudes, frequencies and phases stacked per row (one
    ``sin`` over all, summed along each row's own sines, as a row alone sums them), the
    saturation on the limited rows, Jᵀ F row by row where the force is on. A row's
    values do not depend on the other rows (tests/test_batch.py).
    """

    def __init__(self, rows: Sequence[BoundPerturbations | None]) -> None:
        def signals(pick: Callable[[BoundPerturbations], Multisine | None]
                    ) -> tuple[np.ndarray, tuple[np.ndarray, ...]] | None:
            found = [(r, s) for r, s in ((r, pick(p)) for r, p in enumerate(rows)
                                         if p is not None) if s is not None]
            if not found:
                return None
            index = np.array([r for r, _ in found])
            return index, tuple(np.stack([getattr(s, f) for _, s in found])
                                for f in ("_amplitude", "_omega", "_phase"))

        self.noise = signals(lambda p: p.noise)
        self.torque = signals(lambda p: p.torque)
        limited = [(r, p) for r, p in enumerate(rows) if p is not None and p.limit is not None]
        self.limited = np.array([r for r, _ in limited], dtype=int)
        self.limit = np.array([p.limit for _, p in limited], dtype=float)
        self.knee = np.array([[p.knee] for _, p in limited], dtype=float)
        pushed = [(r, p.force, p.disturbance) for r, p in enumerate(rows)
                  if p is not None and p.disturbance is not None]
        self.forces = [(r, force) for r, force, _ in pushed]
        #: each force's row, switch-on time and duration (0: a step), as force_at reads them
        self.switches = np.array([(r, d.force_time, d.force_duration) for r, _, d in pushed],
                                 dtype=float).reshape(len(pushed), 3)

    @staticmethod
    def _signal(stacked: tuple[np.ndarray, tuple[np.ndarray, ...]], t: np.ndarray
                ) -> np.ndarray:
        """Multisine ``__call__`` of every stacked row at its own time, (rows, C)."""
        index, (amplitude, omega, phase) = stacked
        return (amplitude * np.sin(omega * t[index, None, None] + phase)).sum(axis=2)

    def measure(self, t: np.ndarray, x: np.ndarray) -> np.ndarray:
        """What the controllers see, x + n(t), (N, 4n): every row has noise here."""
        assert self.noise is not None
        return x + self._signal(self.noise, t)

    def apply(self, tau: np.ndarray) -> np.ndarray:
        """The applied torques of the commands tau (N, n)."""
        if not self.limited.size:
            return tau
        tau = tau.copy()
        tau[self.limited] = smooth_saturation(tau[self.limited], self.limit, self.knee)
        return tau

    def link_torque(self, t: np.ndarray, J: np.ndarray) -> np.ndarray | float:
        """The external link torques at t (N, n): Jᵀ F where the force is on, + n(t)."""
        if not self.forces and self.torque is None:
            return 0.0
        out = np.zeros((t.size, J.shape[2]))
        if self.forces:  # Disturbance.force_at of every row: on at the switch-on time
            at = t[self.switches[:, 0].astype(int)]
            start, length = self.switches[:, 1], self.switches[:, 2]
            on = (at >= start) & ((length == 0) | (at < start + length))
            for (r, force), active in zip(self.forces, on.tolist(), strict=True):
                if active:
                    out[r] = J[r].T @ force
        if self.torque is not None:
            out[self.torque[0]] += self._signal(self.torque, t)
        return out
