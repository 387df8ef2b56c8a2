"""A controller as it runs on a real arm: its rate and delay, and the sensors it reads.

Two scenario sections, absent in the note's run (a continuous law on exact measurements):

* ``[control]`` (:class:`Control`): the law runs every T = 1/``rate`` seconds on the
  measurement taken then; its torque reaches the motors ``delay`` seconds later and is
  held there until the next one arrives (a zero-order hold). The controller's own states
  advance between samples by forward Euler (:mod:`flexarm.runtime`).
* ``[sensors]`` (:class:`Sensors`): incremental encoders on the link and motor sides
  (:func:`quantise`), and the velocities measured exactly or estimated by the controller
  from the encoder positions (a backward difference through a first-order low-pass).

The sensors are read at the control rate, so ``[sensors]`` needs ``[control]``. Their
noise composes with ``[noise]``: the encoders count the noisy positions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flexarm.errors import ScenarioError
from flexarm.parameters import check_parameters, parameter, per_joint


@dataclass(frozen=True)
class Control:
    """The sampled-data controller of ``[control]``: its rate, hold and delay.

    Attributes:
        rate: f_s [Hz]: the law runs at t_k = k / f_s on the measurement at t_k.
        delay: d [s] from a sample to its torque reaching the motors (any value >= 0,
            not only whole periods); until the first torque arrives the motors get none.
    """

    rate: float = parameter(1000.0, "Hz", "f_s: the law runs every 1/f_s s (zero-order hold "
                            "of its torque)", bound="positive")
    delay: float = parameter(0.0, "s", "d: from a sample to its torque reaching the motors",
                             bound="nonnegative")

    def __post_init__(self) -> None:
        check_parameters(self, ScenarioError, "control.")

    @property
    def period(self) -> float:
        """T = 1/f_s [s]."""
        return 1.0 / self.rate


@dataclass(frozen=True)
class Sensors:
    """The sensors of ``[sensors]``: encoder resolutions and how velocities are measured.

    Attributes:
        link_counts: counts per revolution of the link encoders (scalar or per joint);
            None: exact link positions.
        motor_counts: counts per revolution of q_m as the model defines it (the motor
            angle referred to the link side: a motor encoder of c counts behind a gear of
            ratio r gives r c); None: exact motor positions.
        velocity: ``"ideal"`` (q̇, q̇_m measured, with ``[noise]``'s velocity noise) or
            ``"filtered"`` (estimated by the controller, :meth:`filter_gain`).
        velocity_cutoff: f_c [Hz] of the velocity estimate's low-pass (below f_s / 2).
    """

    link_counts: float | tuple[float, ...] | None = parameter(
        None, "counts/rev", "link encoder resolution, >= 1 (absent: exact)", bound="positive",
        per="joint", kind="numbers")
    motor_counts: float | tuple[float, ...] | None = parameter(
        None, "counts/rev", "motor encoder resolution on q_m, >= 1 (absent: exact)",
        bound="positive", per="joint", kind="numbers")
    velocity: str = parameter("ideal", "", "how velocities are measured",
                              choices=("ideal", "filtered"))
    velocity_cutoff: float = parameter(
        100.0, "Hz", "f_c of the filtered velocity's low-pass", bound="positive")

    def __post_init__(self) -> None:
        check_parameters(self, ScenarioError, "sensors.")
        for name in ("link_counts", "motor_counts"):
            counts = getattr(self, name)
            if counts is not None and not np.all(np.asarray(counts) >= 1):
                raise ScenarioError(f"sensors.{name} must be >= 1 count per revolution, got "
                                    f"{counts!r}")

    @property
    def filtered(self) -> bool:
        """Whether the controller estimates the velocities from the positions."""
        return self.velocity == "filtered"

    def filter_gain(self, period: float) -> float:
        """a = exp(−2π f_c T) of the velocity estimate (its pole, exact for a held input).

        v_k = a v_{k−1} + (1 − a)(q_k − q_{k−1}) / T: the backward difference through the
        first-order low-pass 2π f_c / (s + 2π f_c), discretised by the zero-order-hold
        equivalent (Franklin, Powell & Workman, *Digital Control of Dynamic Systems*,
        Sec. 6.3): a ramp of slope c gives v_k = c (1 − a^k) exactly.
        """
        return math.exp(-2.0 * math.pi * self.velocity_cutoff * period)

    def check_rate(self, control: Control) -> None:
        """The velocity cutoff must lie below the Nyquist frequency f_s / 2."""
        if self.filtered and not self.velocity_cutoff < control.rate / 2:
            raise ScenarioError(
                f"sensors.velocity_cutoff must be below the Nyquist frequency control.rate / "
                f"2 = {control.rate / 2:g} Hz, got {self.velocity_cutoff:g} Hz")

    def encoders(self, n: int) -> np.ndarray | None:
        """The encoder steps Δ = 2π / counts over the plant state [q, q̇, q_m, q̇_m] (4n,).

        0 where a channel is read exactly (the velocities, an absent encoder); None when
        every channel is.
        """
        if self.link_counts is None and self.motor_counts is None:
            return None
        steps = np.zeros(4 * n)
        for counts, block, name in ((self.link_counts, 0, "link_counts"),
                                    (self.motor_counts, 2, "motor_counts")):
            if counts is not None:
                steps[block * n : (block + 1) * n] = 2 * np.pi / per_joint(
                    counts, n, f"sensors.{name}", ScenarioError)
        return steps


def quantise(x: np.ndarray, steps: np.ndarray | None) -> np.ndarray:
    """What incremental encoders read: Δ ⌊x / Δ⌋ where Δ > 0, x itself where Δ = 0.

    An encoder counts the whole increments passed since its zero (at x = 0), so it reads
    up to one step below the angle: the error lies in (−Δ, 0].
    """
    if steps is None:
        return x
    coded = steps > 0
    return np.where(coded, np.floor(x / np.where(coded, steps, 1.0)) * steps, x)
