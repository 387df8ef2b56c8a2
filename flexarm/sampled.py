"""The sampled-data loop of a run with ``[control]``: sensors → runtime → delay → hold.

At every sample t_k = k T the sensors read the plant (the state plus ``[noise]``, the
positions through the encoders, :func:`~flexarm.sampling.quantise`), the controller
steps (:meth:`flexarm.runtime.ControllerRuntime.step`, the one implementation a real arm
would run) and its torque τ_k reaches the motors at t_k + d, where it is held until
τ_{k+1} arrives. Before τ_0 arrives the motors get no torque.

The plant is integrated with adaptive steps in between, like any run: the arrivals are
breakpoints of the integration (cuts, :func:`flexarm.simulate.prepare`), where the held
torque jumps, and at each cut :meth:`Sampler.at_cut` gives the held torque of the next
piece, which the integrated state carries (:class:`flexarm.loop.Layout`, ``sampled``);
the step size is carried across the cut (``Problem.carry``: an input jumps there, the
state does not). A sample changes nothing the plant's right-hand side reads, so it is not a cut: the
integrator passes it, and its state comes from the step's dense output
(:attr:`flexarm.integrate.Integration.crossed`, :meth:`Sampler.at_sample`), as accurate
as the steps (Shampine's interpolant of the Dormand–Prince steps). Cutting at every
sample instead would restart the integrator twice a period: twice the evaluations, for
no accuracy the tolerances ask for (docs/performance.md). A sample on a cut or a few
ulps after one (t = 0, a zero delay, a corner) is taken at the cut. The held values at
the output samples are recorded on the way (:class:`flexarm.loop.Held`).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable

import numpy as np

from flexarm.disturbances import BoundPerturbations
from flexarm.errors import FlexarmError, SimulationError
from flexarm.loop import Held, failure
from flexarm.runtime import ControllerRuntime
from flexarm.sampling import Control, Sensors, quantise
from flexarm.trajectory import apart


class Sampler:
    """The samples, sensors, delay line and hold of one run (module docstring).

    Args:
        runtime: the run's controller, stepped at the samples.
        control: its rate and delay.
        sensors: the encoders (the velocity estimate is the runtime's).
        perturbations: the run's noise (and limits, for the record), or None.
        duration: the run's length [s]; samples and arrivals at its end (within 16 ulps,
            or merged into its last cut) are not taken: they would act on nothing.
        samples: the output sample times (S,) [s].
    """

    def __init__(self, runtime: ControllerRuntime, control: Control, sensors: Sensors,
                 perturbations: BoundPerturbations | None, duration: float,
                 samples: np.ndarray) -> None:
        self.runtime = runtime
        self.n = runtime.plant.n
        self.duration = duration
        self.perturbations = perturbations
        self.steps = sensors.encoders(self.n)
        period = control.period
        count = int(np.ceil(duration / period)) + 1
        times = np.arange(count) * period
        #: t_k [s]: the samples (separated from the end), and a_k = t_k + d [s]: their
        #: torques' arrivals
        self.times = times[apart(times, np.full_like(times, duration), duration)]
        arrivals = self.times + control.delay
        self.arrivals = arrivals[arrivals < duration]
        self.samples = samples
        #: what turns a measurement into the command: the runtime's step; a learning
        #: agent's residual or torque goes here (:mod:`flexarm.gym`)
        self.command: Callable[[float, np.ndarray], np.ndarray] = runtime.step
        # the output samples each step's values and each arrival's torque hold over
        self._step_from = np.searchsorted(samples, self.times)
        self._arrival_from = np.searchsorted(samples, self.arrivals)

    def switches(self) -> tuple[float, ...]:
        """The times the held torque changes [s]: the arrivals (the run's cuts)."""
        return tuple(self.arrivals.tolist())

    def start(self, cuts: np.ndarray, x0: np.ndarray, events: bool = True) -> np.ndarray:
        """Begin (again) at t = 0 in the plant state x0 (4n,); the held torque of piece 0.

        :meth:`reset`, then the events of the first cut (:meth:`at_cut`).
        """
        self.reset(cuts, x0, events)
        return self.at_cut(0, x0)

    def reset(self, cuts: np.ndarray, x0: np.ndarray, events: bool = True) -> None:
        """Back to t = 0 in the plant state x0 (4n,), the runtime reset, no sample taken.

        ``cuts`` are the run's integration cuts: each arrival belongs to the nearest (a
        time merged into a neighbour by :func:`flexarm.simulate.prepare`'s cuts belongs
        to it), and so does a sample at a cut or not
        :func:`~flexarm.trajectory.separated` after it; the other samples lie inside the
        pieces (:attr:`events`), the integration passes them. A sample just before a cut
        is one of them: it is read at its own time, not at the cut after it. ``events``
        False: every sample belongs to its nearest cut (MuJoCo's grid lands on each).
        """
        if events:
            cut = np.searchsorted(cuts, self.times, side="right") - 1  # the last at or before
            inside = apart(cuts[cut], self.times, self.duration)
        else:
            cut, inside = nearest(cuts, self.times), np.zeros(self.times.size, dtype=bool)
        #: each sample's cut, or -1 for a sample inside a piece
        self._sample_cut = np.where(inside, -1, cut)
        #: the samples inside the pieces: their indices, and times [s] (the integration's
        #: events)
        self.event_samples = np.flatnonzero(inside)
        self.events = self.times[inside]
        self._arrival_cut = nearest(cuts, self.arrivals)
        self._cuts = cuts
        # a sample or arrival on the last cut (the end) acts on nothing: not taken (a
        # sample is there only on a grid whose marks merged, MuJoCo's)
        self._samples_taken = int(np.count_nonzero(self._sample_cut != cuts.size - 1))
        self._arrivals_taken = int(np.count_nonzero(self._arrival_cut < cuts.size - 1))
        size = self.samples.size
        rt = self.runtime
        self.held = self.last_command = np.zeros(self.n)
        self._pending: deque[np.ndarray] = deque()  # the commands on their way to the motors
        self._next_sample = self._next_arrival = 0
        self._record = Held(np.zeros((size, self.n)),
                            np.zeros((size, 2 * rt.plant.arm.task.dim)),
                            np.zeros((size, rt.controller.state_size)),
                            np.zeros((size, len(rt.controller.log_names(rt.plant)))))
        seen = self.measure(0.0, x0)
        n = self.n
        if rt.sensors.filtered:  # no velocity is measured: the estimate starts at rest
            rt.reset(seen[:n], seen[2 * n : 3 * n])
        else:
            rt.reset(seen[:n], seen[2 * n : 3 * n], seen[n : 2 * n], seen[3 * n :])

    def measure(self, t: float, x_plant: np.ndarray) -> np.ndarray:
        """What the sensors give at t: x + n(t), the positions through the encoders."""
        seen = x_plant if self.perturbations is None else self.perturbations.measure(t, x_plant)
        return quantise(seen, self.steps)

    def at_cut(self, cut: int, x_plant: np.ndarray) -> np.ndarray:
        """At cut ``cut`` in plant state x (4n,): step the samples there, deliver arrivals.

        Returns the torque held over the next piece (n,).

        Raises:
            FlexarmError: the law's error, or a
                :class:`~flexarm.errors.SimulationError` naming what its code raised.
        """
        k = self._next_sample
        if (k < self._samples_taken and self._sample_cut[k] == -1
                and self.times[k] < self._cuts[cut]):  # a loop that skipped at_sample
            raise RuntimeError(f"sample {k} at t = {self.times[k]!r} s, inside a piece, was "
                               f"not taken before the cut at {self._cuts[cut]!r} s")
        while (self._next_sample < self._samples_taken
               and self._sample_cut[self._next_sample] == cut):
            self._take(x_plant)
        record = self._record
        j = self._next_arrival
        while j < self._arrivals_taken and self._arrival_cut[j] == cut:
            self.held = self._pending.popleft()  # arrival j is sample j's command
            record.tau[self._arrival_from[j] : self._until(self._arrival_from, j,
                                                           self._arrivals_taken)] = self.held
            j += 1
        self._next_arrival = j
        return self.held

    def at_sample(self, k: int, x_plant: np.ndarray) -> None:
        """Step sample k, inside a piece, in the plant state x (4n,) there (the next one).

        Raises:
            FlexarmError: as :meth:`at_cut`.
        """
        assert k == self._next_sample and self._sample_cut[k] == -1, (k, self._next_sample)
        self._take(x_plant)

    def _take(self, x_plant: np.ndarray) -> None:
        """Step the next sample in the plant state x (4n,) at its time; record its values."""
        record, rt, k = self._record, self.runtime, self._next_sample
        t = float(self.times[k])
        try:
            self.last_command = self.command(t, self.measure(t, x_plant))
        except FlexarmError:
            raise
        except Exception as exc:  # the law's own code, at a sample
            raise SimulationError(failure(
                f"the controller raised {type(exc).__name__}: {exc}", t, x_plant,
                rt.plant)) from exc
        self._pending.append(self.last_command)
        rows = slice(self._step_from[k], self._until(self._step_from, k, self._samples_taken))
        record.y_ref[rows] = rt.observation.y_ref[0]  # type: ignore[union-attr]
        record.z[rows] = rt.z
        record.logs[rows] = rt.logs
        self._next_sample = k + 1

    def sample_cut(self, k: int) -> int:
        """The cut at which sample k is taken, or -1 if it lies inside a piece."""
        return int(self._sample_cut[k])

    def _until(self, starts: np.ndarray, k: int, taken: int) -> int:
        """The end of the output samples event k holds over: the next event's, or all."""
        return int(starts[k + 1]) if k + 1 < taken else self.samples.size

    def record(self) -> Held:
        """The held values at the output samples (complete once the run is done)."""
        return self._record


def nearest(cuts: np.ndarray, times: np.ndarray) -> np.ndarray:
    """The index of the nearest cut of each time (sorted cuts, the earlier on a tie)."""
    right = np.clip(np.searchsorted(cuts, times), 1, cuts.size - 1)
    left = right - 1
    return np.where(times - cuts[left] <= cuts[right] - times, left, right)
