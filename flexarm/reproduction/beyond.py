"""``flexarm reproduce --beyond``: the comparison the note promised, and its Monte-Carlo.

The note's conclusion expects type-2 fuzzy adaptation to track better "in situations
where uncertainties, modeling errors, and disturbances are affecting the plant"; its
introduction builds on the MSAC controller of its ref. [6]. This section runs

* six controllers -- the note's type-1 fuzzy law, the same law with interval type-2
  adaptation (Karnik–Mendel and Nie–Tan reduction), MSAC, Tomei's PD, Spong's composite
  law -- on the note's three plants, each in three conditions: clean (the note's), with
  sensor noise (:data:`NOISE`) and with a payload grab (:data:`PAYLOAD`, an end-effector
  force step);
* a Monte-Carlo over the joint stiffness and the noise seed, with the sweep engine
  (:mod:`flexarm.sweep`, on a local Dask cluster), with noise on.

The type-2 footprint is chosen first, by the lowest RMS path error of the KM law on the
nominal plant with noise of *another* seed (:data:`SELECTION_SEED`) than the comparison's,
among :data:`FOOTPRINTS`; the table reports the choice. docs/beyond.md discusses the
numbers.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from flexarm.errors import FlexarmError
from flexarm.metrics import Metrics
from flexarm.result import SimulationResult
from flexarm.scenario import Scenario, load_scenario

Progress = Callable[[Sequence[Any], str], Iterable[Any]]

PLANTS = ("nominal", "soft", "nonlinear")
NOISE: dict[str, Any] = {"seed": 0.0, "bandwidth": 10.0, "position_rms": 2e-3, "velocity_rms": 2e-2}
"""The sensor noise of the comparison: 2 mrad and 0.02 rad/s RMS on every link and motor
measurement (about 1.3 cm and 13 cm/s at the end effector of the 9 m arm), flat to 10 Hz."""
PAYLOAD: dict[str, Any] = {"force": [0.0, -5.0], "force_time": 22.5}
"""The payload grab: a 5 N end-effector force along −y from mid-second side (t = 22.5 s) on."""
CONDITIONS: dict[str, dict[str, Any]] = {"clean": {}, "noise": {"noise": NOISE},
                                         "payload": {"disturbance": PAYLOAD}}
FOOTPRINTS = (0.1, 0.3, 0.5)
"""The footprints tried for the type-2 law."""
SELECTION_SEED = 1.0
"""The noise seed of the footprint selection (the comparison uses seed 0)."""
MONTE_CARLO_SAMPLES = 6
"""Draws of (stiffness, noise seed) in the Monte-Carlo (every controller at each)."""
STIFFNESS = "joints.stiffness=uniform:200:800"
"""The stiffness distribution of the Monte-Carlo [N·m/rad] (the note's 200 and 500 inside)."""


@dataclass(frozen=True)
class Config:
    """One controller of the comparison: a label, its kind and its scenario keys."""

    label: str
    kind: str
    settings: dict[str, Any]


def configs(footprint: float) -> tuple[Config, ...]:
    """The six controllers, the type-2 ones with ``footprint``."""
    return (
        Config("type-1 fuzzy", "fuzzy", {}),
        Config("type-2 KM", "fuzzy", {"adaptation": "type2", "footprint": footprint,
                                      "type_reduction": "km"}),
        Config("type-2 Nie–Tan", "fuzzy", {"adaptation": "type2", "footprint": footprint,
                                           "type_reduction": "nie-tan"}),
        Config("MSAC", "msac", {}),
        Config("PD (Tomei)", "pd", {}),
        Config("Spong", "spong", {}),
    )


def scenario(plant: str, config: Config, condition: dict[str, Any]) -> Scenario:
    """The built-in plant with the controller of ``config`` and the condition's sections."""
    base = load_scenario(plant)
    data = dict(base.data)
    data["controller"] = {"kind": config.kind, **config.settings}
    data.update(condition)
    return Scenario(data, base.source)


Outcome = tuple[SimulationResult, Metrics] | str


def _run(s: Scenario) -> Outcome:
    try:
        return s.run()
    except FlexarmError as exc:  # a failed run is a result of the comparison
        return f"{type(exc).__name__}: {str(exc).split(': q =')[0]}"


def choose_footprint(show: Progress) -> tuple[float, list[tuple[float, Outcome]]]:
    """The footprint of :data:`FOOTPRINTS` with the lowest RMS path error (see module doc)."""
    noise = {"noise": {**NOISE, "seed": SELECTION_SEED}}
    trials = [(f, _run(scenario("nominal", configs(f)[1], noise)))
              for f in show(list(FOOTPRINTS), "type-2 footprint")]
    scored = [(o[1].rms_path_error_m, f) for f, o in trials if not isinstance(o, str)]
    return (min(scored)[1] if scored else FOOTPRINTS[0]), trials


def monte_carlo(footprint: float, out: Path, samples: int, workers: int | None
                ) -> dict[str, list[dict[str, Any] | None]]:
    """The Monte-Carlo sweeps: metrics (None: failed) of every sample, per controller label.

    One sweep per controller group sharing a controller kind's settings: the base scenario
    is the nominal one with noise on; the sweep draws joints.stiffness and noise.seed.
    """
    from flexarm.sweep.runner import run_sweep
    from flexarm.sweep.spec import SweepSpec
    from flexarm.sweep.store import ResultStore
    from flexarm.sweep.variation import parse_variation

    variations = (parse_variation(STIFFNESS), parse_variation("noise.seed=uniform:0:1000000"))
    out_metrics: dict[str, list[dict[str, Any] | None]] = {}
    groups: list[tuple[str, list[Config]]] = [("baselines", [])]
    for config in configs(footprint):
        if config.settings:
            groups.append((config.label, [config]))
        else:
            groups[0][1].append(config)
    for name, members in groups:
        s = scenario("nominal", members[0], {"noise": NOISE})
        spec = SweepSpec(s, tuple(c.kind for c in members), variations, samples=samples,
                         seed=16)
        folder = out / "".join(ch if ch.isalnum() else "-" for ch in name.lower())
        run_sweep(spec, folder, workers=workers, progress=False)
        with ResultStore(folder, create=False) as store:
            records = sorted(store.records(), key=lambda r: r.seq)
        for config in members:
            out_metrics[config.label] = [r.metrics if r.status == "done" else None
                                         for r in records if r.controller == config.kind]
    return out_metrics


def beyond_section(out: Path, show: Progress, samples: int = MONTE_CARLO_SAMPLES,
                   workers: int | None = None) -> list[str]:
    """Run the comparison and the Monte-Carlo, write their figures; the report's lines."""
    footprint, trials = choose_footprint(show)
    controllers = configs(footprint)
    jobs = [(c, p, k) for p in PLANTS for k in CONDITIONS for c in controllers]
    outcomes: dict[tuple[str, str, str], Outcome] = {}
    for config, plant, condition in show(jobs, "beyond the note"):
        outcomes[(config.label, plant, condition)] = _run(
            scenario(plant, config, CONDITIONS[condition]))
    _figures(out, controllers, outcomes)
    mc_dir = out / "montecarlo"
    mc_dir.mkdir(parents=True, exist_ok=True)
    mc = monte_carlo(footprint, mc_dir, samples, workers)
    return _section(footprint, trials, controllers, outcomes, mc, samples)


def _cell(outcome: Outcome) -> list[str]:
    if isinstance(outcome, str):
        return ["failed", "–", "–", "–", "–"]
    m = outcome[1]
    kp, kd = m.gain_activity.get("Kp_activity"), m.gain_activity.get("Kd_activity")
    return [f"{m.overshoot_m:.3f}" if m.overshoot_m is not None else "–",
            f"{m.rms_path_error_m:.4f}", f"{m.max_abs_torque_Nm:.1f}",
            f"{kp:.2f}" if kp is not None else "–", f"{kd:.2f}" if kd is not None else "–"]


def _section(footprint: float, trials: list[tuple[float, Outcome]],
             controllers: tuple[Config, ...], outcomes: dict[tuple[str, str, str], Outcome],
             mc: dict[str, list[dict[str, Any] | None]], samples: int) -> list[str]:
    lines = [
        "", "## Beyond the note: type-2 adaptation, MSAC, noise and disturbances", "",
        "Generated by `flexarm reproduce --beyond` (flexarm/reproduction/beyond.py; "
        "discussion in docs/beyond.md). Noise: "
        f"{NOISE['position_rms']:g} rad and {NOISE['velocity_rms']:g} rad/s RMS on every "
        f"link and motor measurement, flat to {NOISE['bandwidth']:g} Hz, seed "
        f"{NOISE['seed']:g}. Payload grab: a {abs(PAYLOAD['force'][1]):g} N end-effector "
        f"force along −y from t = {PAYLOAD['force_time']:g} s on. Metrics use the true state.",
        "",
        f"Type-2 footprint: **{footprint:g}**, the lowest RMS path error of the KM law on "
        f"the nominal plant with noise of seed {SELECTION_SEED:g} among "
        + ", ".join(f"{f:g} ({o[1].rms_path_error_m:.4f} m)" if not isinstance(o, str)
                    else f"{f:g} (failed)" for f, o in trials) + ".",
        "",
        "| controller | plant | condition | overshoot [m] | RMS path error [m] | "
        "peak abs τ [N·m] | K_p activity [N/(m·s)] | K_d activity [N/m] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for plant in PLANTS:
        for condition in CONDITIONS:
            for config in controllers:
                cells = _cell(outcomes[(config.label, plant, condition)])
                lines.append(f"| {config.label} | {plant} | {condition} | "
                             + " | ".join(cells) + " |")
    lines += ["", "Type-2 against type-1 (RMS path error, the change in %):", "",
              "| plant | condition | type-1 [m] | type-2 KM [m] | type-2 Nie–Tan [m] |",
              "|---|---|---|---|---|"]
    for plant in PLANTS:
        for condition in CONDITIONS:
            row = [outcomes[(c.label, plant, condition)] for c in controllers[:3]]
            rms = [o[1].rms_path_error_m for o in row if not isinstance(o, str)]
            if len(rms) < len(row):
                lines.append(f"| {plant} | {condition} | failed | – | – |")
                continue
            cells = [f"{rms[0]:.4f}"] + [f"{v:.4f} ({100 * (v / rms[0] - 1):+.0f} %)"
                                         for v in rms[1:]]
            lines.append(f"| {plant} | {condition} | " + " | ".join(cells) + " |")
    lines += ["", f"Monte-Carlo ({samples} draws of {STIFFNESS.split('=')[1]} N·m/rad and the "
              "noise seed, nominal plant with noise; `flexarm sweep`, stored in "
              "`montecarlo/`): mean ± standard deviation over the draws.", "",
              "| controller | failed | overshoot [m] | RMS path error [m] | peak abs τ [N·m] |",
              "|---|---|---|---|---|"]
    for config in controllers:
        done = [m for m in mc.get(config.label, []) if m is not None]
        failed = len(mc.get(config.label, [])) - len(done)
        stats = []
        for key in ("overshoot_m", "rms_path_error_m", "max_abs_torque_Nm"):
            values = [float(m[key]) for m in done if m.get(key) is not None]
            stats.append(f"{np.mean(values):.4f} ± {np.std(values):.4f}" if values else "–")
        lines.append(f"| {config.label} | {failed} | " + " | ".join(stats) + " |")
    lines += ["", "Figures: `beyond_rms.png` (RMS path error by controller, plant and "
              "condition), `beyond_paths_noise.png` (the nominal plant with noise at the "
              "first corner).", ""]
    return lines


def _figures(out: Path, controllers: tuple[Config, ...],
             outcomes: dict[tuple[str, str, str], Outcome]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from flexarm.output import figures
    from flexarm.output.results import atomic_path

    fig, axes = plt.subplots(1, len(PLANTS), figsize=(15, 4.5), sharey=True)
    width = 0.8 / len(CONDITIONS)
    for ax, plant in zip(axes, PLANTS, strict=True):
        x = np.arange(len(controllers))
        for j, condition in enumerate(CONDITIONS):
            values = [math.nan if isinstance(o := outcomes[(c.label, plant, condition)], str)
                      else o[1].rms_path_error_m for c in controllers]
            ax.bar(x + (j - 1) * width, values, width, label=condition)
        ax.set_xticks(x, [c.label for c in controllers], rotation=35, ha="right")
        ax.set_title(f"{plant} plant")
        ax.grid(axis="y", alpha=0.3)
    axes[0].set_ylabel("RMS path error [m]")
    axes[0].legend()
    fig.tight_layout()
    with atomic_path(out / "beyond_rms.png") as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    runs = [(c.label, o[0]) for c in controllers[:4]
            if not isinstance(o := outcomes[(c.label, "nominal", "noise")], str)]
    if runs:
        figures.plot_paths(runs, out / "beyond_paths_noise.png",
                           "nominal plant with sensor noise: type-1, type-2, MSAC",
                           np.array([6.3, 6.3]))

