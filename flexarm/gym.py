"""A Gymnasium environment of any scenario: learning agents on flexarm's plant.

The optional extra ``gym`` (``pip install "flexarm[gym]"``). ``import flexarm.gym``
registers ``flexarm/ElasticArm-v0``::

    import gymnasium, flexarm.gym
    env = gymnasium.make("flexarm/ElasticArm-v0", scenario="nominal", action="residual")

One step is one control period T of the scenario's sampled-data loop (``[control]``,
default 1 kHz; :mod:`flexarm.sampled`): the agent's action sets the command at t_k, the
plant is integrated to t_{k+1} exactly as ``flexarm simulate`` integrates that run
(piece by piece, :func:`flexarm.drive.advance`; a t_{k+1} inside a piece is read from
its dense output once the piece is run), so with a zero residual an episode is
the scenario's sampled run, bit for bit (its torques always; its states too but for a
sample a few ulps after an arrival, as with a delay of two whole periods, which is read
at the arrival: the run's output there is its interpolant, 1e-18 off). The same plant,
sensors, delay and path serve an agent and the note's law: a fair comparison.

* observation: what the sensors give at t_k, [q, q̇, q_m, q̇_m] (4n; [q, q_m] when
  ``[sensors] velocity = "filtered"``, the velocities being the controller's estimate),
  then the desired p_d(t_k), v_d(t_k) (2m);
* action: a ∈ [−1, 1]ⁿ (the range learning libraries expect), scaled by
  ``torque_bound``: the motor torques a·τ_b [N·m] (``action="torque"``), or a residual
  a·τ_b added to the scenario's controller (``action="residual"``);
* reward: −T (‖p(t_{k+1}) − p_d(t_{k+1})‖² + w ‖τ_k‖²), the time-synchronised tracking
  error [m] and the effort [N·m] weighted by ``effort_weight`` w;
* an episode ends at the scenario's duration (truncated) or when the run fails
  (terminated, reward −1, the last observation again, ``info["error"]``: divergence, a
  step collapse); the plant is always integrated by RK45
  between samples (a scenario with another ``simulation.method`` is refused), without
  ``flexarm simulate``'s move of a stiff run to LSODA; ``reset(seed=s)`` seeds ``[noise]`` with s
  and draws the start's link positions within ±``initial_spread`` rad.
"""

from __future__ import annotations

import dataclasses
from collections import deque
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from flexarm.drive import Prepared, advance
from flexarm.errors import ControllerError, FlexarmError, ScenarioError
from flexarm.loop import BLOW_UP, ClosedLoop
from flexarm.sampling import Control
from flexarm.scenario import Scenario, load_scenario
from flexarm.simulate import Run, prepare

ENV_ID = "flexarm/ElasticArm-v0"
ACTIONS = ("residual", "torque")


class ElasticArmEnv(gymnasium.Env):  # type: ignore[misc]
    """The scenario's sampled-data loop, one control period a step (module docstring).

    Args:
        scenario: a built-in scenario's name, a TOML file, or a :class:`Scenario`.
        action: ``"residual"`` (added to the scenario's controller) or ``"torque"``.
        torque_bound: τ_b [N·m] per joint, the torque of a = ±1 (default: the URDF's
            effort limits, else 100 N·m).
        effort_weight: w of the reward [1/(N·m)² · m²].
        initial_spread: the start's link positions drawn within ± this [rad] of the
            scenario's start at every reset (0: the scenario's start).
    """

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, scenario: str | Scenario = "nominal", action: str = "residual",
                 torque_bound: float | None = None, effort_weight: float = 1e-6,
                 initial_spread: float = 0.0) -> None:
        self.scenario = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
        if action not in ACTIONS:
            raise ScenarioError(f"action must be one of {', '.join(ACTIONS)}, got {action!r}")
        if self.scenario.simulation_settings().engine != "flexarm":
            raise ScenarioError("the Gymnasium environment steps flexarm's engine: "
                                'simulation.engine = "flexarm"')
        for name, value in (("effort_weight", effort_weight),
                            ("initial_spread", initial_spread)):
            if not (np.isfinite(value) and value >= 0):
                raise ScenarioError(f"{name} must be a finite number >= 0, got {value!r}")
        self.action_kind, self.effort_weight = action, float(effort_weight)
        self.initial_spread = float(initial_spread)
        self._run = self._scenario_run()
        plant = self._run.plant
        self.n, self.m = plant.n, plant.arm.task.dim
        bound = torque_bound if torque_bound is not None else _effort(plant.arm.model)
        if not (np.all(np.isfinite(bound)) and np.all(np.asarray(bound) > 0)):
            raise ScenarioError(f"torque_bound must be > 0 N·m, got {bound!r}")
        self.torque_bound = np.broadcast_to(np.asarray(bound, dtype=np.float64),
                                            (self.n,)).copy()
        self.action_space = spaces.Box(-1.0, 1.0, (self.n,), dtype=np.float64)
        sensors = self._run.sensors
        self._positions_only = sensors is not None and sensors.filtered
        size = (2 if self._positions_only else 4) * self.n + 2 * self.m
        # beyond BLOW_UP the run has diverged (flexarm.loop): a finite box
        self.observation_space = spaces.Box(-BLOW_UP, BLOW_UP, (size,), dtype=np.float64)
        self._p: Prepared | None = None

    def _scenario_run(self) -> Run:
        run = self.scenario.to_run()
        if run.settings.method not in (None, "RK45"):
            raise ScenarioError(f"the Gymnasium environment integrates with RK45 between "
                                f"samples; the scenario asks for simulation.method = "
                                f"{run.settings.method!r}")
        return run if run.control is not None else dataclasses.replace(run, control=Control())

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        """Back to t = 0 (module docstring); ``info`` has ``t`` [s]."""
        super().reset(seed=seed)
        run = self._run
        if seed is not None and run.noise is not None:
            run = dataclasses.replace(run, noise=dataclasses.replace(run.noise,
                                                                     seed=float(seed)))
        if self.initial_spread > 0:
            start = prepare(run).problem.y0[: self.n]
            spread = self.np_random.uniform(-self.initial_spread, self.initial_spread, self.n)
            run = dataclasses.replace(run, q0=start + spread)
        self._p = p = prepare(run)
        assert p.sampler is not None
        self._loop = ClosedLoop([p.blocks])
        self._y = p.problem.y0.copy()
        self._x = self._y[: 4 * self.n].copy()  # the plant's state at the last observation
        p.sampler.reset(np.asarray(p.problem.cuts), self._x)
        self._k, self._cut = 0, 0
        self._step: float | None = None  # the step size carried into the next piece
        #: the samples inside the pieces run, not yet stepped: (k, plant state at t_k)
        self._inside: deque[tuple[int, np.ndarray]] = deque()
        return self._observe(0.0), {"t": 0.0}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """One control period from t_k with the command of ``action``."""
        p = self._p
        if p is None:
            raise gymnasium.error.ResetNeeded("call reset() before step()")
        sampler = p.sampler
        assert sampler is not None
        raw = np.asarray(action, dtype=np.float64)
        if raw.shape != (self.n,) or not np.all(np.isfinite(raw)):
            raise ControllerError(f"the action is {self.n} finite numbers (clipped to "
                                  f"[-1, 1]), got {np.ravel(raw).tolist()}")
        a = self.torque_bound * np.clip(raw, -1.0, 1.0)
        command = sampler.runtime.step
        sampler.command = ((lambda t, m: command(t, m) + a) if self.action_kind == "residual"
                           else (lambda t, m: a.copy()))
        cuts = p.problem.cuts
        k = self._k + 1
        last = k >= sampler.times.size
        t_next = p.duration if last else float(sampler.times[k])
        lay = p.blocks.layout
        tau = None
        t_now = float(cuts[self._cut])  # where a failure happened
        try:
            if self._inside and self._inside[0][0] == self._k:  # t_k inside the last piece
                t_now = float(sampler.times[self._k])
                sampler.at_sample(*self._inside.popleft())
                tau = sampler.last_command.copy()
            while not self._reached(k, last):  # the pieces up to t_{k+1}, or the end
                t_now = float(cuts[self._cut])
                y = self._y
                y[lay.held] = sampler.at_cut(self._cut, y[lay.plant])
                if tau is None:
                    tau = sampler.last_command.copy()
                self._y, first, states, self._step = advance(p, self._loop, y, self._cut,
                                                             self._step)
                self._inside.extend(p.samples_at(first, states))
                self._cut += 1
        except FlexarmError as exc:
            self._p = None
            return self._last.copy(), -1.0, True, False, {"t": t_now, "error": str(exc)}
        self._k = k
        # the state at t_{k+1}: a cut's, or a sample's inside the last piece
        self._x = x = (self._inside[0][1] if self._inside and self._inside[0][0] == k
                       else self._y[: 4 * self.n])
        error = p.blocks.plant.arm.forward_kinematics(x[: self.n]) - p.blocks.desired(t_next)[0]
        effort = 0.0 if tau is None else float(tau @ tau)
        start = float(sampler.times[k - 1])  # the period just run (the last may be shorter)
        reward = -(t_next - start) * float(error @ error + self.effort_weight * effort)
        observation = self._observe(t_next)
        if last:
            self._p = None  # the run is over: reset() for another
        return observation, reward, False, last, {"t": t_next, "tau": tau}

    def _reached(self, k: int, last: bool) -> bool:
        """Whether the integration has reached sample k's time (the end when ``last``)."""
        p = self._p
        assert p is not None and p.sampler is not None
        if last:
            return self._cut == len(p.problem.cuts) - 1
        cut = p.sampler.sample_cut(k)
        if cut >= 0:
            return self._cut == cut
        return any(i == k for i, _ in self._inside)

    def _observe(self, t: float) -> np.ndarray:
        p = self._p
        assert p is not None and p.sampler is not None
        n = self.n
        seen = p.sampler.measure(t, self._x)
        if self._positions_only:
            seen = np.concatenate([seen[:n], seen[2 * n : 3 * n]])
        p_d, v_d = p.blocks.desired(t)
        self._last = np.concatenate([seen, p_d, v_d])
        return self._last.copy()


def _effort(model: Any) -> np.ndarray:
    """The URDF's effort limits, 100 N·m where there are none."""
    effort = np.asarray(model.effortLimit, dtype=float)
    return np.where(np.isfinite(effort) & (effort > 0), effort, 100.0)


if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point="flexarm.gym:ElasticArmEnv")
