"""The closed loop of the note's Fig. 1, vectorised over a leading axis of N runs.

The blocks are wired once, here: trajectory → reference model (Eq. 6) → sensor (the
measurement noise) → controller → actuator (the torque limits) → plant (Eqs. 1-2), plus
the external disturbances on the links. The integrated state of a run is
``[x_plant (4n), x_m (2m), z]`` (:class:`Layout`); :class:`ClosedLoop` evaluates ẋ of N
runs at once, one row per run, each run at its own time. A single run is N = 1 of the
same object, so a run gives the same numbers alone and inside any batch: every operation
on the rows is element-wise or row by row (Pinocchio run by run, sums in a fixed order).

The loop also owns its one divergence check (:meth:`ClosedLoop.check`) and the
evaluation of the outputs at the samples (:func:`sample`), from the same observation.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from types import MappingProxyType
from typing import Any

import numpy as np

from flexarm.controllers.base import Controller, Observation, observation_rows
from flexarm.disturbances import BoundPerturbations, StackedPerturbations
from flexarm.errors import FlexarmError, SimulationError
from flexarm.plant import FlexibleJointArm, link_motor_accelerations
from flexarm.reference import ReferenceModel
from flexarm.result import SimulationResult
from flexarm.stacking import fixed_fields, law_groups, same_trajectory, stack_fields
from flexarm.terms import TERMS_BLOCK, TermsPass
from flexarm.trajectory import Trajectory

#: Any state entry beyond this magnitude (rad, rad/s, m, m/s) is divergence.
BLOW_UP = 1e6
_SAMPLE_CHUNK = 10_000  # output samples whose stacked observation is held at once


@dataclass(frozen=True)
class Layout:
    """Named slices of the closed loop's state ``[q, q̇, q_m, q̇_m, x_m, z]``.

    A sampled run's (``[control]``, :mod:`flexarm.sampled`) is ``[q, q̇, q_m, q̇_m, τ]``:
    its controller, reference model and their states run at the samples, outside the
    integrated loop, and the torque they give is held (ż = 0 between samples).

    Attributes:
        n: joints; the plant state is 4n.
        m: task coordinates; the reference model's state x_m = [p_m, v_m] is 2m.
        z_size: the controller's internal state.
        sampled: the run's controller runs at a rate (the state holds its torque).
    """

    n: int
    m: int
    z_size: int
    sampled: bool = False

    @property
    def size(self) -> int:
        """Length of the state: 4n + 2m + z_size, or 5n for a sampled run."""
        return 5 * self.n if self.sampled else 4 * self.n + 2 * self.m + self.z_size

    @property
    def held(self) -> slice:
        """A sampled run's held motor torque τ (its controller runs outside the loop)."""
        return slice(4 * self.n, 5 * self.n)

    @property
    def plant(self) -> slice:
        """x_plant = [q, q̇, q_m, q̇_m]."""
        return slice(0, 4 * self.n)

    @property
    def ref(self) -> slice:
        """x_m, the reference model's state."""
        return slice(4 * self.n, 4 * self.n + 2 * self.m)

    @property
    def z(self) -> slice:
        """z, the controller's state."""
        return slice(4 * self.n + 2 * self.m, self.size)

    def split(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Views (x_plant, x_m, z) of states X, (N, size) or (size,)."""
        return X[..., self.plant], X[..., self.ref], X[..., self.z]


@dataclass(frozen=True)
class Blocks:
    """The blocks of one run's loop.

    Attributes:
        plant: the elastic-joint arm.
        controller: the control law, bound to the plant (:meth:`Controller.bind`).
        desired: the trajectory p_d(t), v_d(t) (a :class:`~flexarm.trajectory.Hold`
            without one).
        reference: the reference model of Eqs. (6)-(9).
        perturbations: noise, disturbances and limits, or None (the note's loop).
        sampled: the controller runs at a rate, outside the integrated loop
            (:mod:`flexarm.sampled`); the loop integrates the plant under its held torque.
        runaway_torque: the commanded torque [N·m] beyond which the run has run away
            (``simulation.runaway_torque``; inf: none).
    """

    plant: FlexibleJointArm
    controller: Controller
    desired: Trajectory
    reference: ReferenceModel
    perturbations: BoundPerturbations | None = None
    sampled: bool = False
    runaway_torque: float = math.inf

    @property
    def layout(self) -> Layout:
        """The layout of this run's state."""
        return Layout(self.plant.n, self.plant.arm.task.dim, self.controller.state_size,
                      self.sampled)


class ClosedLoop:
    """ẋ of N runs at once, row i run by ``blocks[i]`` (module docstring).

    The runs must be of one kind (:func:`batch_key`): the same controller class and
    state size, joint model kind, reference form, n, task rows and coupling, and noise on
    every run or on none.

    Args:
        blocks: one run per row.
        terms: Pinocchio's pass of the rows (default: made here).
        true_terms: with noise, the pass at the true state (default: made here).
    """

    def __init__(self, blocks: Sequence[Blocks], terms: TermsPass | None = None,
                 true_terms: TermsPass | None = None) -> None:
        self.blocks = list(blocks)
        first = self.blocks[0]
        self.layout = first.layout
        self.arms = [b.plant.arm for b in self.blocks]
        #: Pinocchio's pass of every row, each with its own Data
        self.terms = TermsPass(self.arms) if terms is None else terms
        self.perturbations = StackedPerturbations([b.perturbations for b in self.blocks])
        #: with noise the controller's terms are at the measured state, the plant's at
        #: the true one
        # (a sampled run's sensors are read at the samples, outside the loop)
        self.true_terms = (None if self.perturbations.noise is None or self.layout.sampled
                           else TermsPass(self.arms) if true_terms is None else true_terms)
        self.joints = stack_fields([b.plant.joints for b in self.blocks])
        self.jm = np.array([b.plant.motor_inertia for b in self.blocks])
        coupling = [b.plant.coupling_terms for b in self.blocks]
        self.coupling = (None if coupling[0] is None else
                         tuple(np.array([c[k] for c in coupling])  # type: ignore[index]
                               for k in range(3)))
        self.reference = stack_fields([b.reference for b in self.blocks])
        #: the controllers as few calls of their law as they allow (:func:`law_groups`)
        self.laws = law_groups([b.controller for b in self.blocks])
        groups: list[tuple[Trajectory, list[int]]] = []
        for i, b in enumerate(self.blocks):
            for desired, rows in groups:
                if same_trajectory(desired, b.desired):
                    rows.append(i)
                    break
            else:
                groups.append((b.desired, [i]))
        self._desired = groups
        self.runaway = np.array([b.runaway_torque for b in self.blocks])
        self._watch_torque = bool(np.isfinite(self.runaway).any())

    def __len__(self) -> int:
        return len(self.blocks)

    def subset(self, keep: Sequence[bool]) -> ClosedLoop:
        """The loop of the rows where ``keep`` is true (their Pinocchio data kept)."""
        kept = [b for b, k in zip(self.blocks, keep, strict=True) if k]
        true = self.true_terms
        return ClosedLoop(kept, self.terms.subset(keep),
                          None if true is None else true.subset(keep))

    def trajectory(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """p_d, v_d of every row at its own time, (N, m) each."""
        if t.size == 1:  # a single run's instant: the call, the same bits as sample
            p_d, v_d = self._desired[0][0](float(t[0]))
            return p_d[None], v_d[None]
        if len(self._desired) == 1:
            return self._desired[0][0].sample(t)
        m = self.layout.m
        p_d, v_d = np.empty((t.size, m)), np.empty((t.size, m))
        for desired, rows in self._desired:
            p_d[rows], v_d[rows] = desired.sample(t[rows])
        return p_d, v_d

    def observation(self, t: np.ndarray, seen: np.ndarray, x_ref: np.ndarray,
                    terms: Any) -> Observation:
        """What the controllers see (the one place an :class:`Observation` is built).

        Args:
            t: the rows' times (N,) [s].
            seen: the measured plant states (N, 4n).
            x_ref: the reference models' states (N, 2m).
            terms: the link terms at the measured (q, q̇) (:class:`~flexarm.arm.ArmTerms`).
        """
        n = self.layout.n
        p_d, v_d = self.trajectory(t)
        dx_ref = self.reference.derivative(x_ref, p_d, v_d)
        return Observation(t, seen[:, :n], seen[:, n : 2 * n], seen[:, 2 * n : 3 * n],  # type: ignore[arg-type]
                           seen[:, 3 * n :], terms, x_ref, dx_ref, p_d, v_d)

    def law(self, obs: Observation, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """τ (N, n) and ż (N, z_size) of the rows: one :meth:`Controller.law` per group."""
        if len(self.laws) == 1:
            tau, dz, _ = self.laws[0][0].law(obs, z)
            return tau, dz
        tau, dz = np.empty((len(z), self.layout.n)), np.empty(z.shape)
        for controller, rows in self.laws:
            tau[rows], dz[rows], _ = controller.law(observation_rows(obs, rows), z[rows])
        return tau, dz

    def measure(self, t: np.ndarray, x_plant: np.ndarray) -> np.ndarray:
        """The sensor block: the measured plant states x + n(t), (N, 4n)."""
        return x_plant if self.perturbations.noise is None else self.perturbations.measure(
            t, x_plant)

    def derivative(self, t: np.ndarray, X: np.ndarray, failed: Sequence[int] = ()
                   ) -> np.ndarray:
        """ẋ (N, size) of the rows at times t (N,) and states X (N, size).

        The controller sees the measurement x + n(t); the plant moves under the applied
        (saturated) torque and the external link torque, with its own link terms at the
        true (q, q̇). A sampled run's plant moves under its held torque. ``failed``: rows
        that have failed already (their results unused; not checked again).
        """
        lay = self.layout
        n = lay.n
        if lay.sampled:
            x_plant, held = X[:, : 4 * n], X[:, lay.held]
            self._runaway(t, X, held, failed)
            return np.concatenate([self.plant_derivative(
                t, x_plant, held, self.terms(x_plant[:, :n], x_plant[:, n : 2 * n])),
                np.zeros_like(held)], axis=1)
        x_plant, x_ref, z = lay.split(X)
        seen = self.measure(t, x_plant)
        terms = self.terms(seen[:, :n], seen[:, n : 2 * n])
        obs = self.observation(t, seen, x_ref, terms)
        tau, dz = self.law(obs, z)
        if not np.isfinite(tau).all():  # from a finite state (check): the law's own doing
            r = int(np.flatnonzero(~np.isfinite(tau).all(axis=1))[0])
            c = self.blocks[r].controller
            raise SimulationError(self.failure(
                r, f"controller {c.name!r} ({type(c).__qualname__}) returned a non-finite "
                f"torque {tau[r].tolist()} N·m", float(t[r]), X[r]))
        self._runaway(t, X, tau, failed)
        plant_terms = terms if self.true_terms is None else self.true_terms(
            x_plant[:, :n], x_plant[:, n : 2 * n])
        return np.concatenate([self.plant_derivative(t, x_plant, tau, plant_terms),
                               obs.dy_ref, dz], axis=1)

    def _runaway(self, t: np.ndarray, X: np.ndarray, tau: np.ndarray,
                 failed: Sequence[int]) -> None:
        """Raise for the first row whose commanded torque is beyond its runaway bound.

        :meth:`evaluate` then finds every such row, row by row; they fail alone.
        """
        if not self._watch_torque:
            return
        peak = np.abs(tau).max(axis=1)
        beyond = peak > self.runaway
        beyond[list(failed)] = False
        if beyond.any():
            r = int(np.flatnonzero(beyond)[0])
            raise SimulationError(self.failure(
                r, f"the run ran away (a commanded torque of {peak[r]:.6g} N·m, beyond "
                f"simulation.runaway_torque = {self.runaway[r]:.6g} N·m)", float(t[r]),
                X[r]))

    def plant_derivative(self, t: np.ndarray, x_plant: np.ndarray, tau: np.ndarray,
                         terms: Any) -> np.ndarray:
        """ẋ_plant (N, 4n) of Eqs. (1)-(2) under the commanded torques τ (N, n).

        The actuators' limits act on τ, the external link torque on the links; ``terms``
        are the link terms at the true (q, q̇).
        """
        n = self.layout.n
        perturbations = self.perturbations
        ddq, ddqm = link_motor_accelerations(self.joints, self.jm, self.coupling, terms,  # type: ignore[arg-type]
                                             x_plant, perturbations.apply(tau),
                                             perturbations.link_torque(t, terms.J))
        return np.concatenate([x_plant[:, n : 2 * n], ddq, x_plant[:, 3 * n :], ddqm], axis=1)

    def evaluate(self, t: np.ndarray, X: np.ndarray, safe: np.ndarray,
                 failed: dict[int, Exception]) -> np.ndarray:
        """:meth:`derivative`, where a row that diverges or raises fails alone.

        A row that fails :meth:`check` and the rows already in ``failed`` are evaluated
        at their ``safe`` states (their results unused). A row whose law raises is found
        by evaluating row by row; the others go on.
        """
        self.check(t, X, failed)
        if failed:  # keep the failed rows off the evaluation
            X = X.copy()
            rows = list(failed)
            X[rows] = safe[rows]
        try:
            return self.derivative(t, X, list(failed))
        except Exception:  # one row raised: row by row to find it, the others go on
            F = np.zeros_like(X)
            for r in range(t.size):
                if r in failed:
                    continue
                try:
                    F[r] = ClosedLoop([self.blocks[r]]).derivative(t[r : r + 1], X[r : r + 1])[0]
                except FlexarmError as exc:
                    failed[r] = exc
                except Exception as exc:  # noqa: BLE001 - a run's failure is its outcome
                    failed[r] = SimulationError(self.failure(
                        r, f"the right-hand side raised {type(exc).__name__}: {exc}",
                        float(t[r]), X[r]))
            return F

    def check(self, t: np.ndarray, X: np.ndarray, failed: dict[int, Exception]) -> None:
        """The divergence check: rows with an entry beyond :data:`BLOW_UP` or NaN fail."""
        if not np.abs(X).max() < BLOW_UP:  # some entry is large or NaN (NaN compares False)
            fine = np.abs(X).max(axis=1) < BLOW_UP  # a NaN makes its row's max NaN
            for r in np.flatnonzero(~fine).tolist():
                failed.setdefault(r, SimulationError(self.failure(
                    r, "the run diverged", float(t[r]), X[r])))

    def failure(self, row: int, what: str, t: float, x: np.ndarray) -> str:
        """The message of a failure of row ``row`` at time t [s] and state x."""
        return failure(what, t, x, self.blocks[row].plant)


def failure(what: str, t: float, x: np.ndarray, plant: FlexibleJointArm) -> str:
    """A run's failure message: what happened, the time and the plant state."""
    q, dq, qm, dqm = plant.split(np.asarray(x)[: plant.state_size])
    fmt: Callable[[np.ndarray], str] = lambda v: np.array2string(v, precision=4)  # noqa: E731
    return (
        f"{what} at t = {t:.6g} s: q = {fmt(q)} rad, dq = {fmt(dq)} rad/s, "
        f"qm = {fmt(qm)} rad, dqm = {fmt(dqm)} rad/s"
    )


def batch_key(blocks: Blocks) -> tuple[Any, ...]:
    """Runs with equal keys can share a :class:`ClosedLoop`."""
    plant, noisy = blocks.plant, (blocks.perturbations is not None
                                  and blocks.perturbations.noise is not None)
    return (type(blocks.controller), blocks.controller.state_size, plant.n,
            tuple(plant.arm.task.rows), fixed_fields(plant.joints),
            plant.coupling_terms is None, fixed_fields(blocks.reference), noisy, blocks.sampled)


@dataclass(frozen=True)
class Held:
    """What a sampled run's controller held at the output samples (:mod:`flexarm.sampled`).

    Attributes:
        tau: the torque at the motors, before the actuators' limits (S, n) [N·m].
        y_ref: the reference model's output of the last sample (S, 2m).
        z: the controller's state of the last sample (S, state_size).
        logs: the logged quantities of the last sample (S, k).
    """

    tau: np.ndarray
    y_ref: np.ndarray
    z: np.ndarray
    logs: np.ndarray


def sample(blocks: Blocks, t: np.ndarray, X: np.ndarray, evaluations: int,
           sampler: TermsPass | None = None,
           progress: Callable[[str, float], None] | None = None,
           held: Held | None = None) -> SimulationResult:
    """The result of one run at its output samples t, from its states X (S, size).

    The observation of every sample is built by :meth:`ClosedLoop.observation` of the
    run's own loop (N = 1, its stacked parameters broadcast over the S samples), with
    Pinocchio sample by sample through ``sampler`` (a :class:`~flexarm.terms.TermsPass`
    of the arm, made here if not given), and handed to the controller's
    :meth:`~flexarm.controllers.base.Controller.law`, the right-hand side's one method.
    A sampled run's torque, reference and controller state are what its controller
    held there (``held``). ``progress(phase, t)`` is called after every chunk of samples.
    """
    plant, controller = blocks.plant, blocks.controller
    if sampler is None:
        sampler = TermsPass.of_arm(plant.arm, min(TERMS_BLOCK, t.size))
    # only its observation is used: no Pinocchio pass of its own at the true state
    loop = ClosedLoop([blocks], terms=sampler, true_terms=sampler)
    names = controller.log_names(plant)
    if held is None:
        x_plant, x_ref, z = loop.layout.split(X)
    else:
        x_plant, x_ref, z = X[:, : 4 * plant.n], held.y_ref, held.z
    perturbations = blocks.perturbations
    noise = perturbations.noise if perturbations is not None else None
    seen = x_plant if noise is None else x_plant + noise.sample(t)
    n = plant.n
    # chunk by chunk, so that only _SAMPLE_CHUNK samples' link terms exist at a time
    y_parts, tau_parts, log_parts, p_parts, v_parts = [], [], [], [], []
    for start in range(0, t.size, _SAMPLE_CHUNK):
        rows = slice(start, start + _SAMPLE_CHUNK)
        if held is not None:  # the controller ran at its samples: only the path and y
            true = sampler.blocks(x_plant[rows, :n], x_plant[rows, n : 2 * n],
                                  kinematics=True)
            p_d, v_d = loop.trajectory(t[rows])
            tau_chunk, logs_chunk = held.tau[rows], held.logs[rows]
        else:
            q, dq = seen[rows, :n], seen[rows, n : 2 * n]
            # Pinocchio's kinematics alone for a law that reads no M, h (reads_dynamics)
            terms = sampler.blocks(q, dq, kinematics=not controller.reads_dynamics)
            obs = loop.observation(t[rows], seen[rows], x_ref[rows], terms)
            # y_p = [p, ṗ] (Observation.y) of the true state
            true = terms if noise is None else sampler.blocks(x_plant[rows, :n],
                                                              x_plant[rows, n : 2 * n],
                                                              kinematics=True)
            tau_chunk, logs_chunk = _outputs(controller, obs, z[rows], sampler)
            p_d, v_d = obs.p_d, obs.v_d
        y_parts.append(np.hstack([true.position, true.velocity]))
        tau_parts.append(tau_chunk)
        log_parts.append(logs_chunk)
        p_parts.append(p_d)
        v_parts.append(v_d)
        if progress is not None:
            progress("sampling", float(t[rows][-1]))
    y, tau, logs, p_d, v_d = (np.concatenate(p) for p in
                              (y_parts, tau_parts, log_parts, p_parts, v_parts))
    extra: dict[str, np.ndarray] = {}
    if perturbations is not None:
        extra = _perturbation_series(perturbations, tau, seen - x_plant, n)
        tau = perturbations.apply(tau)
    q, dq, qm, dqm = plant.split(x_plant)
    return SimulationResult(
        t=t,
        q=q.copy(),
        dq=dq.copy(),
        qm=qm.copy(),
        dqm=dqm.copy(),
        tau=tau,
        y=y,
        y_ref=x_ref.copy(),
        p_d=p_d,
        v_d=v_d,
        z=z.copy(),
        logs=MappingProxyType({name: logs[:, j].copy() for j, name in enumerate(names)}),
        task_names=plant.arm.task.names,
        controller=controller.name,
        wall_time_s=0.0,
        rhs_evaluations=evaluations,
        perturbations=MappingProxyType(extra),
    )


def _outputs(controller: Controller, obs: Observation, z: np.ndarray,
             sampler: TermsPass) -> tuple[np.ndarray, np.ndarray]:
    """τ and the logs of ``controller.law`` at the samples of ``obs``.

    A law that says it reads no M, h (``reads_dynamics``) is evaluated on NaN M and h;
    where its outputs then come out non-finite, or it raises, it read them after all,
    and is evaluated again with every term (a law that reads them otherwise, by a
    comparison with NaN, is not detected: the declaration is the law's promise).
    """
    if not controller.reads_dynamics:
        try:
            tau, _, logs = controller.law(obs, z)
            if np.isfinite(tau).all() and np.isfinite(logs).all():
                return tau, logs
        except Exception:  # evaluated again below with every term, where it raises for real
            pass
        obs = replace(obs, arm=sampler.blocks(obs.q, obs.dq))
    tau, _, logs = controller.law(obs, z)
    return tau, logs


def _perturbation_series(perturbations: BoundPerturbations, command: np.ndarray,
                         noise: np.ndarray, n: int) -> dict[str, np.ndarray]:
    """The named series of :attr:`SimulationResult.perturbations`."""
    out = {f"tau_cmd{j + 1}": command[:, j].copy() for j in range(n)}
    if perturbations.limit is not None:
        out["saturated"] = perturbations.saturated(command).astype(float)
    if perturbations.noise is not None:
        for k, name in enumerate(("q", "dq", "qm", "dqm")):
            for j in range(n):
                out[f"noise_{name}{j + 1}"] = noise[:, k * n + j].copy()
    return out
