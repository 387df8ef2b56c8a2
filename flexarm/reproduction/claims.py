"""The note's claims (Sec. V) as checks on our runs, each with the number it rests on.

Qualitative words of the note need an operational reading; each is stated in the
``criterion`` of its claim, so the report can show exactly what "good tracking" meant.
Overshoots agree when our number is within 20 % of the note's (the tolerance of the
reproduction issue); λ(0) and the gain bounds, printed to three significant figures, agree
when ours are equal to three significant figures.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from flexarm.metrics import Metrics
from flexarm.reproduction.note import NOTE_FUZZY_OVERSHOOT
from flexarm.result import SimulationResult

Runs = Mapping[tuple[str, str], tuple[SimulationResult, Metrics]]
RELATIVE_TOLERANCE = 0.20
SETTLED_WITHIN_S = 5.0  # "rapid settling": inside the settling band within 5 s of a 15 s side
GOOD_RMS_M = 0.10  # "good tracking": RMS path error below 10 cm (0.8 % of the side)


@dataclass(frozen=True)
class Claim:
    """One claim of the note beside our number.

    Attributes:
        text: the claim, in the note's words.
        note: the note's number or statement.
        ours: our number(s), formatted.
        criterion: how we decide agreement.
        agrees: the verdict.
    """

    text: str
    note: str
    ours: str
    criterion: str
    agrees: bool


def oscillation(values: np.ndarray, t: np.ndarray) -> float:
    """Mean absolute rate of change, Σ|Δv| / T: how much a signal moves up and down."""
    return float(np.sum(np.abs(np.diff(values, axis=0))) / (t[-1] - t[0]))


def _fmt(values: list[float], unit: str) -> str:
    return ", ".join(f"{v:.3f}" for v in values) + f" {unit}"


def _within(ours: float, note: float) -> bool:
    return abs(ours - note) <= RELATIVE_TOLERANCE * note


def _settling_text(m: Metrics) -> str:
    return ", ".join("never" if s is None else f"{s:.1f}" for s in m.settling_time_per_side_s)


def _settled(m: Metrics) -> bool:
    return all(s is not None and s <= SETTLED_WITHIN_S for s in m.settling_time_per_side_s)


def evaluate_claims(runs: Runs, lambda_zero: tuple[float, float]) -> list[Claim]:
    """Every claim of the note's Sec. V, checked on the 3 × 3 runs.

    The claims are the rows of the table in docs/reproduction.md ("The claims"), in
    the same order.
    """

    def m(c: str, p: str) -> Metrics:
        return runs[(c, p)][1]

    def r(c: str, p: str) -> SimulationResult:
        return runs[(c, p)][0]

    claims = []
    for plant, k, fig in (("nominal", 500.0, 7), ("soft", 200.0, 10)):
        value = NOTE_FUZZY_OVERSHOOT[k]  # m, at k [N·m/rad]
        per_corner = m("fuzzy", plant).overshoot_per_corner_m
        claims.append(
            Claim(
                f"fuzzy, {plant}: overshoot at each direction change (Fig. {fig})",
                f"{value} m",
                _fmt(per_corner, "m"),
                "every corner within 20 % of the note",
                all(_within(o, value) for o in per_corner),
            )
        )
    claims.append(
        Claim(
            "fuzzy, nominal: rapid settling to a steady state along each side (Fig. 7)",
            "rapid",
            f"{_settling_text(m('fuzzy', 'nominal'))} s to stay within "
            f"{m('fuzzy', 'nominal').settle_band_m * 1000:.1f} mm",
            f"every side settles within {SETTLED_WITHIN_S:g} s",
            _settled(m("fuzzy", "nominal")),
        )
    )
    osc = {}
    for plant in ("nominal", "soft"):
        res = r("fuzzy", plant)
        gains = np.column_stack([res.logs[k] for k in res.logs if k[:2] in ("Kp", "Kd")])
        osc[plant] = (oscillation(gains, res.t), oscillation(res.tau, res.t))
    claims.append(
        Claim(
            "fuzzy, soft: gains and torques oscillate more than nominal (Figs. 11-12 vs 8-9)",
            "more oscillation",
            f"gain variation {osc['soft'][0]:.1f} vs {osc['nominal'][0]:.1f} (N/m)/s, torque "
            f"variation {osc['soft'][1]:.1f} vs {osc['nominal'][1]:.1f} N·m/s",
            "Σ|ΔK|/T and Σ|Δτ|/T larger on the soft plant",
            osc["soft"][0] > osc["nominal"][0] and osc["soft"][1] > osc["nominal"][1],
        )
    )
    fz_nl = m("fuzzy", "nonlinear")
    claims.append(
        Claim(
            "fuzzy, nonlinear: successful tracking (Fig. 13)",
            "successful",
            f"RMS path error {fz_nl.rms_path_error_m:.3f} m, max {fz_nl.max_path_error_m:.3f} m",
            f"RMS path error below {GOOD_RMS_M:g} m",
            fz_nl.rms_path_error_m < GOOD_RMS_M,
        )
    )
    linear_max = max(
        max(m("fuzzy", p).gain_extremes["Kp_max"], m("fuzzy", p).gain_extremes["Kd_max"])
        for p in ("nominal", "soft")
    )
    nl_max = max(fz_nl.gain_extremes["Kp_max"], fz_nl.gain_extremes["Kd_max"])
    claims.append(
        Claim(
            "fuzzy, nonlinear: gains reach higher values than on the linear plants (Fig. 14)",
            "higher",
            f"max gain {nl_max:.1f} vs {linear_max:.1f} on the linear plants",
            "largest K_p or K_d on the nonlinear plant above both linear runs",
            nl_max > linear_max,
        )
    )
    claims.append(
        Claim(
            "λ1, λ2 at zero error (Figs. 5, 8)",
            "0.0519",
            f"{lambda_zero[0]:.4f}",
            "equal to 3 significant figures",
            f"{lambda_zero[0]:.3g}" == "0.0519",
        )
    )
    claims.append(
        Claim(
            "λ3, λ4 at zero error (Figs. 6, 8)",
            "0.0210",
            f"{lambda_zero[1]:.4f}",
            "equal to 3 significant figures",
            f"{lambda_zero[1]:.3g}" == "0.021",
        )
    )
    kp_min = min(m("fuzzy", p).gain_extremes["Kp_min"] for p in ("nominal", "soft", "nonlinear"))
    kd_min = min(m("fuzzy", p).gain_extremes["Kd_min"] for p in ("nominal", "soft", "nonlinear"))
    claims.append(
        Claim(
            "K_p bounded below by 5.19 in all runs (Figs. 8, 11, 14)",
            "5.19",
            f"{kp_min:.3g}",
            "smallest K_p of the three runs equal to 3 significant figures",
            f"{kp_min:.3g}" == "5.19",
        )
    )
    claims.append(
        Claim(
            "K_d bounded below by 6.79 in all runs (Figs. 8, 11, 14; note: 0.0210 × 270 = 5.67)",
            "6.79",
            f"{kd_min:.3g}",
            "smallest K_d of the three runs equal to 3 significant figures",
            f"{kd_min:.3g}" == "6.79",
        )
    )
    pd_n, pd_s, pd_nl = m("pd", "nominal"), m("pd", "soft"), m("pd", "nonlinear")
    claims.append(
        Claim(
            "PD, nominal: significant overshoot at each direction change (Fig. 16)",
            "significant",
            f"{_fmt(pd_n.overshoot_per_corner_m, 'm')} (fuzzy: "
            f"{_fmt(m('fuzzy', 'nominal').overshoot_per_corner_m, 'm')})",
            "every PD corner overshoot above the fuzzy controller's",
            all(
                a > b
                for a, b in zip(
                    pd_n.overshoot_per_corner_m,
                    m("fuzzy", "nominal").overshoot_per_corner_m,
                    strict=True,
                )
            ),
        )
    )
    claims.append(
        Claim(
            "PD, nominal: sustained oscillation, no convergence to the side (Fig. 16)",
            "sustained",
            f"settling {_settling_text(pd_n)} s",
            f"some side does not settle within the settling band in {SETTLED_WITHIN_S:g} s",
            not _settled(pd_n),
        )
    )
    claims.append(
        Claim(
            "PD, soft: tracking worse than nominal (Fig. 17)",
            "worse",
            f"RMS {pd_s.rms_path_error_m:.3f} m vs {pd_n.rms_path_error_m:.3f} m",
            "larger RMS path error on the soft plant",
            pd_s.rms_path_error_m > pd_n.rms_path_error_m,
        )
    )
    claims.append(
        Claim(
            "PD, nonlinear: good tracking (Fig. 18)",
            "good",
            f"RMS {pd_nl.rms_path_error_m:.3f} m",
            f"RMS path error below {GOOD_RMS_M:g} m",
            pd_nl.rms_path_error_m < GOOD_RMS_M,
        )
    )
    for plant, fig in (("nominal", 16), ("soft", 17)):
        sp = m("spong", plant)
        claims.append(
            Claim(
                f"Spong, {plant}: good tracking (Fig. {fig})",
                "good",
                f"RMS {sp.rms_path_error_m:.3f} m, max {sp.max_path_error_m:.3f} m",
                f"RMS path error below {GOOD_RMS_M:g} m",
                sp.rms_path_error_m < GOOD_RMS_M,
            )
        )
    sp_nl, sp_n = m("spong", "nonlinear"), m("spong", "nominal")
    claims.append(
        Claim(
            "Spong, nonlinear: inadequate tracking (Fig. 18)",
            "inadequate",
            f"RMS {sp_nl.rms_path_error_m:.3f} m (nominal {sp_n.rms_path_error_m:.3f} m)",
            f"RMS path error above {GOOD_RMS_M:g} m",
            sp_nl.rms_path_error_m >= GOOD_RMS_M,
        )
    )
    return claims
