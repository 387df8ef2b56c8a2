"""``flexarm rates``: the study's limits and table from known rows, and a quick study run."""

from __future__ import annotations

import json

import pytest

from flexarm.cli import main
from flexarm.reproduction.rates import FAIL_FACTOR, _limits, table


def _row(law, rate, delay, error, diverged=False):
    return {"plant": "nominal", "law": law, "rate": rate, "delay": delay, "error": error,
            "diverged": diverged, "message": ""}


def test_the_limits_are_the_last_settings_before_the_first_failure():
    grid = {"plants": ("nominal",), "laws": ("a", "b"), "rates": (250.0, 1000.0, 4000.0),
            "delays": (0.0, 1e-3, 5e-3)}
    rows = [_row("a", None, 0.0, 1.0), _row("a", 4000.0, 0.0, 1.0), _row("a", 1000.0, 0.0, 1.2),
            _row("a", 250.0, 0.0, None, diverged=True), _row("a", 1000.0, 1e-3, 1.4),
            _row("a", 1000.0, 5e-3, 1.6),
            _row("b", None, 0.0, 2.0), _row("b", 4000.0, 0.0, 2.1), _row("b", 1000.0, 0.0, 2.2),
            _row("b", 250.0, 0.0, 2.9), _row("b", 1000.0, 1e-3, 3.5),
            _row("b", 1000.0, 5e-3, 2.0)]
    for r in rows:
        ref = 1.0 if r["law"] == "a" else 2.0
        r["failed"] = r["diverged"] or r["error"] > FAIL_FACTOR * ref
    limits = {x["law"]: x for x in _limits(rows, grid)}
    assert limits["a"]["lowest_rate_hz"] == 1000.0  # 250 Hz diverges
    assert limits["a"]["longest_delay_s"] == 1e-3  # 5 ms: 1.6 > 1.5 x 1.0
    assert limits["b"]["lowest_rate_hz"] == 250.0  # 2.9 < 1.5 x 2.0
    assert limits["b"]["longest_delay_s"] == 0.0  # 1 ms fails; 5 ms passing after it counts not
    study = {"grid": {**grid, "duration": 1.0}, "runs": rows, "limits": list(limits.values()),
             "delay_rate": 1000.0, "fail_factor": FAIL_FACTOR, "engine": "flexarm"}
    text = table(study)
    assert "| nominal | a | 1000.0 | diverged | 1200.0 | 1000.0 | 1400.0 | **1600.0** ✗ | " \
           "1000 Hz | 1 ms |" in text
    assert "| nominal | b | 2000.0 | 2900.0 | 2200.0 | 2100.0 | **3500.0** ✗ | 2000.0 | " \
           "250 Hz | no delay |" in text


@pytest.mark.slow
def test_the_quick_study_writes_its_table_figure_and_numbers(tmp_path, capsys):
    out = tmp_path / "rates"
    assert main(["rates", "--quick", "--out", str(out)]) == 0
    study = json.loads((out / "rates.json").read_text())
    assert len(study["runs"]) == 6 * 4  # continuous, 250 Hz, 1 kHz, 1 kHz + 2 ms, per law
    assert {r["law"] for r in study["runs"]} == {"fuzzy", "composite", "msac", "pd", "spong",
                                                "passive"}
    assert (out / "rates.png").stat().st_size > 10_000
    assert "| nominal | fuzzy |" in (out / "rates.md").read_text()
    pd_limit = next(x for x in study["limits"] if x["law"] == "pd")
    assert pd_limit["lowest_rate_hz"] == 1000.0  # PD (K_d = 1000 on J_m = 1) diverges at 250 Hz
