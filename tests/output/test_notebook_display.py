"""Results in a notebook: the inline animation renders the arm in headless Chromium; reprs
are short and informative; to_pandas and plot; sweep results for pandas and display."""

from __future__ import annotations

import html
import re
import sqlite3
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
import umsgpack
from test_animation import DevTools, _centroid, _chromium, _commands, _link_mask

import flexarm
from flexarm import FuzzyAdaptiveController, simulate, square
from flexarm.errors import ExportError, SimulationError
from flexarm.metrics import evaluate
from flexarm.output.animation import html_page
from flexarm.output.notebook import InlineHTML, iframe, result_html
from flexarm.output.results import timeseries_columns


@pytest.fixture(scope="module")
def run(nominal):
    """16 s of the note's run: the first corner (15 s) is in it."""
    return simulate(nominal, FuzzyAdaptiveController(), square(), duration=16.0)


def test_result_knows_its_plant_and_trajectory_and_measures_itself(run, nominal):
    assert run.plant is nominal and run.trajectory is not None
    assert run.metrics() == evaluate(run, run.trajectory)
    bare = replace(run, plant=None, trajectory=None)
    with pytest.raises(SimulationError, match="no trajectory to measure against"):
        bare.metrics()
    with pytest.raises(ExportError, match="does not know its arm"):
        flexarm.show(bare)


def test_repr_is_one_short_line_with_the_headline_numbers(run):
    text = repr(run)
    m = run.metrics()
    assert "\n" not in text and len(text) < 600, len(text)
    assert text.startswith("SimulationResult(controller: fuzzy")
    assert "16 s, 1601 samples at 100 Hz" in text
    assert f"overshoot: {m.overshoot_m:.4f} m" in text
    assert f"RMS {m.rms_path_error_m:.4f} m" in text
    error = np.linalg.norm(run.position - run.p_d, axis=1)
    assert f"RMS {np.sqrt(np.mean(error**2)):.4f} m, max {error.max():.4f} m" in text
    assert f"{np.max(np.abs(run.tau)):.4g} N·m" in text
    assert "two_link_planar, 2 joints" in text
    # a result made by hand (no plant, no trajectory) still prints, without those rows
    bare = repr(replace(run, plant=None, trajectory=None))
    assert "overshoot" not in bare and "arm:" not in bare and "tracking error" in bare


def test_component_reprs_are_concise_and_name_their_parameters(arm, nominal):
    assert repr(arm) == (
        f"Arm('two_link_planar', 2 joints (joint1, joint2), end effector 'end_effector', "
        f"task (x, y), no gravity, urdf={str(arm.urdf)!r})")
    assert repr(nominal) == ("FlexibleJointArm(arm='two_link_planar' (2 joints, task x, y), "
                             "joints=LinearJoints(stiffness=500 N·m/rad, motor_inertia=1 kg·m²))")
    soft = flexarm.FlexibleJointArm(arm, flexarm.LinearJoints(stiffness=(500.0, 200.0)))
    assert "stiffness=[500, 200] N·m/rad" in repr(soft)
    fuzzy = repr(FuzzyAdaptiveController(kv=20.0))
    assert len(fuzzy) < 300, len(fuzzy)  # was 4020: every set and rule of both systems
    assert "FuzzyGainSchedule('type1', 81 + 9 rules)" in fuzzy
    assert "OutputGains(position=100.0, velocity=270.0)" in fuzzy and "kv=20.0" in fuzzy
    system = FuzzyAdaptiveController().schedule.position_system
    assert repr(system) == ("MamdaniSystem(2 inputs (9 x 9 sets), 81 rules, 9 output sets "
                            "on [0, 1] at 100 points)")


def test_to_pandas_is_the_timeseries_table(run):
    pd = pytest.importorskip("pandas")
    frame = flexarm.to_pandas(run)
    columns = timeseries_columns(run)
    assert frame.index.name == "t"
    np.testing.assert_array_equal(frame.index.to_numpy(), run.t)
    assert list(frame.columns) == [c for c in columns if c != "t"]
    np.testing.assert_array_equal(frame["x"].to_numpy(), run.position[:, 0])
    np.testing.assert_array_equal(frame["Kp1"].to_numpy(), run.logs["Kp1"])
    assert isinstance(frame, pd.DataFrame)


def test_to_pandas_without_pandas_says_how_to_install_it(run, monkeypatch):
    monkeypatch.setitem(sys.modules, "pandas", None)
    with pytest.raises(ExportError, match="pip install pandas"):
        flexarm.to_pandas(run)


def test_plot_is_the_tracking_figure_and_leaves_the_backend_alone(run):
    import matplotlib

    before = matplotlib.get_backend()
    fig = flexarm.plot(run, "a title")
    assert len(fig.axes) == 3 and fig._suptitle.get_text() == "a title"
    assert [ax.get_title() for ax in fig.axes] == ["trajectory", "control gains",
                                                   "control input torque"]
    png = fig._repr_png_()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    assert matplotlib.get_backend() == before


def test_inline_html_is_the_animate_page_in_an_iframe_srcdoc(run, nominal):
    fragment = flexarm.show(run, fps=10).html
    match = re.fullmatch(r'<iframe class="flexarm-animation" title="[^"]*" srcdoc="([^"]*)" '
                         r'style="[^"]*"></iframe>', fragment, flags=re.S)
    assert match, fragment[:300]
    page = html.unescape(match.group(1))
    expected = html_page(run, nominal.arm, 10, 1.0, title="fuzzy controller on two_link_planar")
    # the same page as flexarm animate's but for meshcat's fresh object uuids
    uuid = re.compile(rb"[0-9a-f]{8}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{12}")

    def scene(text):
        return [uuid.sub(b"-", umsgpack.packb(c)) for c in _commands(text)]

    assert scene(page) == scene(expected) and len(scene(page)) > 10
    assert page.split("var commands = [")[0] == expected.split("var commands = [")[0]
    assert page.lstrip().lower().startswith("<!doctype html>")
    assert isinstance(flexarm.show(run), InlineHTML) and "characters" in repr(flexarm.show(run))
    whole = result_html(run)
    assert "<table class='flexarm-result'>" in whole and "srcdoc=" in whole
    for bad in (0, -5, 2.5, True):
        with pytest.raises(ExportError, match="height must be a whole number > 0"):
            iframe("<html></html>", bad)
    with pytest.raises(ExportError, match="fps must be a finite number > 0"):
        flexarm.show(run, fps=0)
    # without its arm, the notebook display says why instead of raising
    assert "no animation: this result does not know its arm" in result_html(
        replace(run, plant=None))


def test_ipython_displays_a_result_as_its_table_and_animation():
    """The result is data: IPython's HTML formatter, registered when flexarm is imported
    in IPython, draws it (flexarm.output.notebook.result_html)."""
    code = ("from IPython.core.interactiveshell import InteractiveShell\n"
            "shell = InteractiveShell.instance()\n"
            "import flexarm\n"
            "plant = flexarm.FlexibleJointArm(flexarm.load_arm(), flexarm.LinearJoints(500., 1.))\n"
            "r = flexarm.simulate(plant, flexarm.FuzzyAdaptiveController(), flexarm.square(),"
            " duration=1.0)\n"
            "data, _ = shell.display_formatter.format(r)\n"
            "print(\"<table class='flexarm-result'>\" in data['text/html'], "
            "'srcdoc=' in data['text/html'], data['text/plain'] == repr(r))\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["True", "True", "True"], proc.stdout


def test_metrics_are_a_mapping_of_the_metrics_json_names(run):
    m = run.metrics()
    assert dict(m) == m.to_dict() and m == m.to_dict() and m["overshoot_m"] == m.overshoot_m
    assert m["integration_method"] == run.method == "RK45"
    assert m["integration_reason"] == "controller"  # the law's declared method
    with pytest.raises(KeyError):
        m["no such metric"]


def test_inline_animation_renders_the_arm_in_headless_chromium(run, tmp_path):
    """A page laid out like a notebook's output: text, then the result's HTML display. The arm's
    links are drawn in the iframe, and move when the animation is seeked."""
    binary = _chromium()
    notebook = tmp_path / "notebook.html"
    notebook.write_text("<!DOCTYPE html><html><body style='margin:0'>"
                        "<div style='height:40px'>In [1]: result</div>"
                        f"{result_html(run)}</body></html>", encoding="utf-8")
    url = notebook.resolve().as_uri()
    browser = DevTools(binary, tmp_path / "profile", allowed_file=url)
    frame = "document.querySelector('iframe.flexarm-animation')"
    inner = f"{frame}.contentWindow"
    try:
        browser.open(url)
        browser.wait_for(lambda: browser.evaluate(f"{inner}.flexarmReady === true"))
        assert browser.evaluate(f"{inner}.viewer.animator.actions.length") > 0
        # the table above the frame: scroll the frame to the top of the window, overlays off
        browser.evaluate(f"{frame}.scrollIntoView(); {inner}.document.getElementById("
                         "'flexarm-legend').style.display='none';"
                         f"{inner}.viewer.gui.domElement.style.display='none'")
        top = round(browser.evaluate(f"{frame}.getBoundingClientRect().top"))
        height = round(browser.evaluate(f"{frame}.getBoundingClientRect().height"))
        browser.evaluate(f"{inner}.viewer.animator.seek(2.0)")
        early = browser.screenshot()[top:top + height]
        browser.evaluate(f"{inner}.viewer.animator.seek(14.0)")
        late = browser.screenshot()[top:top + height]
        errors, blocked = browser.errors, browser.blocked
        requests = browser.requests
    finally:
        browser.close()
    assert errors == [], errors
    assert blocked == [], blocked
    assert [u for u in requests if u != url and not u.startswith(("data:", "about:"))] == []
    assert height == 480 and early.shape[0] > 400
    links_early, links_late = _link_mask(early), _link_mask(late)
    assert links_early.sum() > 500, links_early.sum()
    assert links_late.sum() > 500, links_late.sum()
    moved = np.linalg.norm(_centroid(links_early) - _centroid(links_late))
    assert moved > 20, f"the links' centroid moved {moved:.1f} px"


@pytest.fixture(scope="module")
def sweep_folder(tmp_path_factory):
    from flexarm.scenario import load_scenario
    from flexarm.sweep import SweepSpec, parse_variation, run_sweep

    folder = tmp_path_factory.mktemp("sweep")
    spec = SweepSpec(scenario=load_scenario("nominal"), controllers=("fuzzy", "pd"),
                     variations=(parse_variation("joints.stiffness=300:500:2"),),
                     duration=16.0)
    run_sweep(spec, folder, workers=2)
    return folder


def test_sweep_store_reads_with_pandas_read_sql_as_documented(sweep_folder):
    """The query of docs/sweeps.md ("Reading the results") against a real store."""
    pd = pytest.importorskip("pandas")
    from flexarm.sweep import load_results

    with sqlite3.connect(sweep_folder / "results.sqlite") as db:
        table = pd.read_sql(
            """SELECT controller,
                      json_extract(parameters, '$."joints.stiffness"') AS stiffness,
                      json_extract(metrics, '$.overshoot_m') AS overshoot_m,
                      json_extract(metrics, '$.rms_path_error_m') AS rms_path_error_m
               FROM runs WHERE status = 'done' ORDER BY seq""", db)
    assert len(table) == 4 and set(table["controller"]) == {"fuzzy", "pd"}
    assert sorted(set(table["stiffness"])) == [300.0, 500.0]
    results = load_results(sweep_folder)
    frame = results.to_pandas()
    merged = frame.merge(table, left_on=["controller", "joints.stiffness"],
                         right_on=["controller", "stiffness"])
    np.testing.assert_array_equal(merged["overshoot_m_x"], merged["overshoot_m_y"])
    pivot = table.pivot(index="stiffness", columns="controller", values="overshoot_m")
    assert pivot.shape == (2, 2)
    doc = (__import__("pathlib").Path(__file__).parents[2] / "docs" / "sweeps.md").read_text()
    assert "json_extract(parameters, '$.\"joints.stiffness\"') AS stiffness" in doc


def test_sweep_results_display_their_tables_and_figures(sweep_folder):
    from flexarm.sweep import load_results

    results = load_results(sweep_folder)
    assert (results.done, results.failed) == (4, 0)
    text = repr(results)
    assert "grid design over joints.stiffness=300:500:2" in text and "4 done" in text
    header, *rows = results.table("overshoot_m")
    assert header == ["joints.stiffness", "fuzzy", "pd"] and len(rows) == 2
    frame = results.to_pandas()
    for row in rows:
        k = float(row[0])
        for c, cell in zip(("fuzzy", "pd"), row[1:], strict=True):
            value = frame[(frame.controller == c) & (frame["joints.stiffness"] == k)]
            assert cell == f"{float(value['overshoot_m'].iloc[0]):.4g}"
    page = results._repr_html_()
    assert page.count("<table>") == 2 and page.count("data:image/png;base64,") == 2
    with pytest.raises(ExportError, match="no metric 'nope' stored; available: "):
        results.figure("nope")
    with pytest.raises(ExportError, match="no sweep results"):
        load_results(sweep_folder / "missing")
