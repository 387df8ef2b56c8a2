"""``flexarm reproduce``: the note's Section V from one command.

Runs the 3 controllers × 3 plants, writes each run (``<controller>-<plant>/metrics.json``
and ``timeseries.csv``), ``summary.json``, the note's Figs. 2-18 as
``figNN_<name>.png``, and ``report.md``: every claim of the note beside our number, and
the study of the note's open readings (:mod:`.study`: every combination of them, every
definition of the overshoot, and what constant gains of Eq. (11) can do).
The report links its discussion, ``docs/reproduction.md``, and the pages that names:
they are copied into the folder from the installed package (:data:`REPORT_DOCS`), so the
links hold wherever the folder is read or sent, with the text of the flexarm version that
wrote it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterable, Sequence
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from flexarm import __version__
from flexarm.fuzzy import adaptation_curve, adaptation_surface, note_gain_schedule
from flexarm.metrics import Metrics
from flexarm.output import figures
from flexarm.output.results import atomic_path, staged_output_dir, write_json, write_timeseries
from flexarm.reproduction import study
from flexarm.reproduction.claims import Claim, Runs, evaluate_claims
from flexarm.result import SimulationResult
from flexarm.scenario import load_scenario

CONTROLLERS = ("fuzzy", "pd", "spong")
PLANTS = ("nominal", "soft", "nonlinear")
_PLANT_FIGURES = {"nominal": (7, 8, 9, 16), "soft": (10, 11, 12, 17), "nonlinear": (13, 14, 15, 18)}
_CORNER = np.array([6.3, 6.3])  # the first direction change, zoomed in the path figures
Progress = Callable[[Sequence[Any], str], Iterable[Any]]


def reproduce(
    out: Path,
    overwrite: bool = False,
    sensitivity: bool = True,
    progress: Progress | None = None,
    beyond: bool = False,
) -> list[Claim]:
    """Run the note's experiment and write everything to ``out``; returns the claims.

    Args:
        out: output folder; it must not exist (or be empty) unless ``overwrite``. It is
            built beside ``out`` and renamed into place when complete, so a failed or
            interrupted reproduction leaves ``out`` as it was.
        overwrite: replace an existing output folder.
        sensitivity: also run the study of the note's open readings
            (:mod:`flexarm.reproduction.study`: the full factorial and the constant-gain
            map, on a local Dask cluster).
        progress: wraps a list of jobs to show progress (given the jobs and a
            description, e.g. a ``tqdm`` bar); ``None`` shows nothing.
        beyond: also run the comparison beyond the note (type-2, MSAC, noise, a payload
            grab, a Monte-Carlo on Dask; :mod:`flexarm.reproduction.beyond`, several
            minutes).

    Raises:
        ExportError: ``out`` exists and is not empty (and ``overwrite`` is false), or
            cannot be written.
    """
    show: Progress = progress or (lambda jobs, desc: jobs)
    runs: dict[tuple[str, str], tuple[SimulationResult, Metrics]] = {}
    jobs = [(c, p) for p in PLANTS for c in CONTROLLERS]
    with staged_output_dir(out, overwrite) as stage:  # out appears complete, or not at all
        for controller, plant in show(jobs, "note's runs"):
            scenario = load_scenario(plant).with_controller(controller)
            result, metrics = scenario.run()
            runs[(controller, plant)] = (result, metrics)
            folder = stage / f"{controller}-{plant}"
            write_json(metrics.to_dict(), folder / "metrics.json")
            write_timeseries(result, folder / "timeseries.csv")
        summary: dict[str, Any] = {f"{c}/{p}": m.to_dict() for (c, p), (_, m) in runs.items()}
        write_json(summary, stage / "summary.json")
        _note_figures(stage, runs)
        schedule = note_gain_schedule()
        zero = schedule.lambdas(np.zeros(1), np.zeros(1))
        claims = evaluate_claims(runs, (float(zero[0][0]), float(zero[1][0])))
        records: list[dict[str, Any]] = []
        grid: list[study.Row] = []
        if sensitivity:
            factorial, grid = study.run(show)
            records = study.by_combination(factorial)
            summary["sensitivity"] = records
            summary["gain_map"] = [dataclasses.asdict(row) for row in grid]
            write_json(summary, stage / "summary.json")
            _study_figures(stage, records, grid, runs)
        extra: list[str] = []
        if beyond:
            from flexarm.reproduction.beyond import beyond_section

            extra = beyond_section(stage, show)
        _write_report(stage / "report.md", claims, runs, records, grid, extra)
        _copy_docs(stage / "docs")
    return claims


#: The documentation pages ``report.md`` links, copied to ``OUT/docs/``: the discussion
#: and the pages it refers to.
REPORT_DOCS = ("reproduction.md", "fuzzy.md", "joints.md", "reference_model.md",
               "baselines.md", "metrics.md", "simulation.md")


def _copy_docs(out: Path) -> None:
    """Copy :data:`REPORT_DOCS` from the installed package (``flexarm/docs``) to ``out``."""
    folder = resources.files("flexarm") / "docs"
    for name in REPORT_DOCS:
        text = (folder / name).read_text(encoding="utf-8")
        with atomic_path(out / name) as tmp:
            tmp.write_text(text, encoding="utf-8")


def _note_figures(out: Path, runs: Runs) -> None:
    schedule = note_gain_schedule()
    pos, vel = schedule.position_system, schedule.velocity_system
    figures.plot_membership(
        pos.input_sets[0],
        (-1.0, 1.0),
        out / "fig02_input_sets.png",
        "Fig. 2: input membership functions, u1..u4",
        "normalised input u [-]",
    )
    figures.plot_membership(
        pos.output_sets,
        (0.0, 1.0),
        out / "fig03_output_sets_lambda12.png",
        "Fig. 3: output membership functions, λ1 and λ2",
        "λ1, λ2 [-]",
    )
    figures.plot_membership(
        vel.output_sets,
        (0.0, 1.0),
        out / "fig04_output_sets_lambda34.png",
        "Fig. 4: output membership functions, λ3 and λ4",
        "λ3, λ4 [-]",
    )
    figures.plot_surface(
        *adaptation_surface(schedule, 61),
        out / "fig05_adaptation_surface.png",
        "Fig. 5: nonlinear adaptation surface for λ1 and λ2",
    )
    figures.plot_curve(
        *adaptation_curve(schedule, 401),
        out / "fig06_adaptation_curve.png",
        "Fig. 6: nonlinear adaptation curve for λ3 and λ4",
    )
    for plant, (f_path, f_gain, f_tau, f_base) in _PLANT_FIGURES.items():
        fuzzy = runs[("fuzzy", plant)][0]
        figures.plot_paths(
            [("fuzzy adaptive", fuzzy)],
            out / f"fig{f_path:02d}_tracking_{plant}.png",
            f"Fig. {f_path}: trajectory tracking, fuzzy controller, {plant} plant",
            _CORNER,
        )
        figures.plot_gains(
            fuzzy,
            out / f"fig{f_gain:02d}_gains_{plant}.png",
            f"Fig. {f_gain}: control gain adaptation history, {plant} plant",
        )
        figures.plot_torques(
            fuzzy,
            out / f"fig{f_tau:02d}_torque_{plant}.png",
            f"Fig. {f_tau}: control input torque, fuzzy controller, {plant} plant",
        )
        figures.plot_paths(
            [
                ("PD (Tomei)", runs[("pd", plant)][0]),
                ("indirect adaptive (Spong)", runs[("spong", plant)][0]),
            ],
            out / f"fig{f_base:02d}_baselines_{plant}.png",
            f"Fig. {f_base}: PD and indirect adaptive controllers, {plant} plant",
            _CORNER,
        )


def _study_figures(out: Path, records: list[dict[str, Any]], grid: list[study.Row],
                   runs: Runs) -> None:
    """The main effects of the readings and the constant-gain map, as figures."""
    effects = {plant: study.main_effects(records, plant) for plant in study.PLANTS}
    figures.plot_effects(effects, out / "study_main_effects.png",
                         "Main effects of the note's open readings on the fuzzy overshoot",
                         "change of the overshoot [m]")
    values, boxes = _map_arrays(grid), {}
    for plant in study.PLANTS:
        g = runs[("fuzzy", plant)][1].gain_extremes
        boxes[plant] = (g["Kp_min"], g["Kp_max"], g["Kd_min"], g["Kd_max"])
    figures.plot_gain_map(study.MAP_KP, study.MAP_KD, values, study.NOTE_OVERSHOOT, boxes,
                          out / "study_gain_map.png",
                          "Constant gains of Eq. (11): overshoot; white: the note's number; "
                          "red: the fuzzy gains' range", "overshoot [m]")


def _map_arrays(grid: list[study.Row]) -> dict[str, np.ndarray]:
    """plant -> overshoot over (K_p, K_d), NaN where the run failed."""
    values = {p: np.full((len(study.MAP_KP), len(study.MAP_KD)), np.nan) for p in study.PLANTS}
    for row in grid:
        if row.metrics is not None:
            i, j = study.MAP_KP.index(row.levels["kp"]), study.MAP_KD.index(row.levels["kd"])
            values[row.plant][i, j] = row.metrics["overshoot_m"]
    return values


def _write_report(
    path: Path, claims: list[Claim], runs: Runs, records: list[dict[str, Any]],
    grid: list[study.Row],
    extra: list[str] | None = None,
) -> None:
    lines = [
        "# Reproduction of the note's Section V",
        "",
        "Generated by `flexarm reproduce`. Each claim of the note beside our number; the",
        "criteria make the note's qualitative words operational (see",
        "`flexarm/reproduction/claims.py`).",
        "",
        "| claim | note | ours | criterion | verdict |",
        "|---|---|---|---|---|",
    ]
    for claim in claims:
        verdict = "agree" if claim.agrees else "**disagree**"
        cells = (claim.text, claim.note, claim.ours, claim.criterion, verdict)
        lines.append("| " + " | ".join(cell.replace("|", "\\|") for cell in cells) + " |")
    agree = sum(c.agrees for c in claims)
    lines += [
        "",
        f"{agree} of {len(claims)} claims agree.",
        "",
        "## All runs",
        "",
        "| run | overshoot per corner [m] | RMS path error [m] | max path error [m] | "
        "RMS tracking error ‖p − p_d(t)‖ [m] | path coverage | max abs τ [N·m] | K_p range | "
        "K_d range | evaluations | wall [s] |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for (c, p), (_, m) in runs.items():
        g = m.gain_extremes
        kp = f"{g['Kp_min']:.2f}–{g['Kp_max']:.2f}" if g else "–"
        kd = f"{g['Kd_min']:.2f}–{g['Kd_max']:.2f}" if g else "–"
        lines.append(
            f"| {c}/{p} | {_overshoots(m)} | "
            f"{m.rms_path_error_m:.4f} | {m.max_path_error_m:.4f} | "
            f"{m.rms_tracking_error_m:.4f} | {m.path_coverage:.3f} | {m.max_abs_torque_Nm:.1f} | "
            f"{kp} | {kd} | {m.rhs_evaluations} | {m.wall_time_s:.2f} |"
        )
    if records:
        lines += _factorial_lines(records)
    if grid:
        lines += _map_lines(grid, runs)
    lines += extra or []
    lines += ["", f"Discussion: [docs/reproduction.md](docs/reproduction.md) (flexarm "
              f"{__version__}; copied into this folder with the pages it names).", ""]
    with atomic_path(path) as tmp:
        tmp.write_text("\n".join(lines), encoding="utf-8")


def _cell(metrics: dict[str, Any] | None, key: str) -> str:
    return "failed" if metrics is None else f"{metrics[key]:.3f}"


def _factorial_lines(records: list[dict[str, Any]]) -> list[str]:
    """The factorial study: main effects, the closest combinations, the whole table."""
    names = list(study.READINGS)
    note = study.NOTE_OVERSHOOT
    lines = [
        "",
        "## The note's open readings: the full factorial study",
        "",
        f"The fuzzy controller on the nominal and soft plants under every combination of "
        f"the readings ({len(records)} combinations, {2 * len(records)} runs; "
        "docs/reproduction.md gives the sentence of the note each interprets). The note: "
        f"{note['nominal']:g} m (nominal), {note['soft']:g} m (soft). Distance: "
        "sqrt(((o_n − 0.089)/0.089)² + ((o_s − 0.108)/0.108)²) of the headline overshoot.",
        "",
        "Main effects on the headline overshoot (the mean over all combinations with that "
        "level, minus the mean over all) [m]; figure `study_main_effects.png`:",
        "",
        "| reading | level | nominal | soft |",
        "|---|---|---|---|",
    ]
    effects = {plant: study.main_effects(records, plant) for plant in study.PLANTS}
    for reading, levels in study.READINGS.items():
        for level in levels:
            lines.append(f"| {reading} | {level} | {effects['nominal'][reading][level]:+.3f} | "
                         f"{effects['soft'][reading][level]:+.3f} |")
    ranked = sorted(records, key=lambda r: (r["distance"] is None, r["distance"] or 0.0))
    head = "| " + " | ".join(names) + " | " + " | ".join(
        f"{plant}: {label}" for plant in study.PLANTS for label in study.DEFINITIONS.values()
    ) + " | distance |"
    lines += ["", "Every combination, closest to the note first (overshoots [m]; the first "
              "column of each plant is the headline definition):", "", head,
              "|" + "---|" * (len(names) + 2 * len(study.DEFINITIONS) + 1)]
    for r in ranked:
        cells = [r["levels"][n] for n in names] + [
            _cell(r.get(plant), key) for plant in study.PLANTS for key in study.DEFINITIONS]
        distance = "–" if r["distance"] is None else f"{r['distance']:.2f}"
        lines.append("| " + " | ".join(cells) + f" | {distance} |")
    return lines


def _map_lines(grid: list[study.Row], runs: Runs) -> list[str]:
    """The constant-gain map of Eq. (11) as tables, and its closest cell to the note."""
    values = _map_arrays(grid)
    lines = ["", "## What constant gains of Eq. (11) can do", "",
             "The composite law with constant K_p, K_d (`controller.kind = \"composite\"`) on a "
             "grid inside the ranges the output gains allow (K_p <= 100 N/m, K_d <= 270 N·s/m); "
             "headline overshoot [m], `div.` where the run diverged; figure "
             "`study_gain_map.png` (white contour: the note's number; red box: the range the "
             "fuzzy gains took)."]
    for plant in study.PLANTS:
        g = runs[("fuzzy", plant)][1].gain_extremes
        lines += ["", f"**{plant}** (the fuzzy run's gains: K_p {g['Kp_min']:.2f}–"
                  f"{g['Kp_max']:.2f} N/m, K_d {g['Kd_min']:.2f}–{g['Kd_max']:.2f} N·s/m)", "",
                  "| K_p \\ K_d | " + " | ".join(f"{kd:g}" for kd in study.MAP_KD) + " |",
                  "|" + "---|" * (len(study.MAP_KD) + 1)]
        for i, kp in enumerate(study.MAP_KP):
            cells = ["div." if np.isnan(v) else f"{v:.3f}" for v in values[plant][i]]
            lines.append(f"| {kp:g} | " + " | ".join(cells) + " |")
    distance = np.full(values["nominal"].shape, np.inf)
    ok = np.isfinite(values["nominal"]) & np.isfinite(values["soft"])
    distance[ok] = np.hypot(
        (values["nominal"][ok] - study.NOTE_OVERSHOOT["nominal"]) / study.NOTE_OVERSHOOT["nominal"],
        (values["soft"][ok] - study.NOTE_OVERSHOOT["soft"]) / study.NOTE_OVERSHOOT["soft"])
    if ok.any():
        best = np.unravel_index(int(np.argmin(distance)), distance.shape)
        kp, kd = study.MAP_KP[int(best[0])], study.MAP_KD[int(best[1])]
        lines += ["", f"Closest cell to the note's pair: K_p = {kp:g} N/m, K_d = {kd:g} N·s/m: "
                  f"{values['nominal'][best]:.3f} m (nominal) and {values['soft'][best]:.3f} m "
                  f"(soft), distance {distance[best]:.2f}."]
    return lines


def _overshoots(metrics: Metrics) -> str:
    """The per-corner overshoots of a run, for a table cell [m]."""
    return ", ".join(f"{o:.3f}" for o in metrics.overshoot_per_corner_m)
