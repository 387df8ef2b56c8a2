"""Components own their parameters: registries, the generated docs, plugins, contracts."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np
import pytest

from flexarm import FuzzyAdaptiveController, PDController, simulate, square
from flexarm.controllers import CONTROLLERS, Controller, InstantController, Observation
from flexarm.errors import ControllerError, ScenarioError
from flexarm.joints import JOINT_MODELS
from flexarm.keys import KEYS_BEGIN, KEYS_END, keys_markdown
from flexarm.parameters import flat_parameters, parameters
from flexarm.scenario import Scenario, numeric_keys

ROOT = Path(__file__).resolve().parents[1]
PLUGIN = Path(__file__).parent / "plugin_demo"


def test_builtin_components_are_registered_by_name():
    assert set(CONTROLLERS.names()) >= {"fuzzy", "passive", "pd", "spong"}
    assert set(JOINT_MODELS.names()) >= {"linear", "nonlinear"}
    for name, cls in CONTROLLERS:
        assert cls.name == name


def test_one_spelling_for_the_shared_gains():
    """K_v of the fast term is kv in every law; kp, kd where a law has them."""
    for kind in ("fuzzy", "spong"):
        assert "kv" in parameters(CONTROLLERS.get(kind))
    assert {"kp", "kd"} <= set(parameters(PDController))
    for _, cls in CONTROLLERS:
        assert not {"fast_gain", "Kv", "Kd", "Lambda"} & set(parameters(cls))


def test_docs_table_is_generated_from_the_components():
    text = (ROOT / "docs" / "scenarios.md").read_text(encoding="utf-8")
    block = text.split(KEYS_BEGIN, 1)[1].split(KEYS_END, 1)[0]
    assert block.strip() == keys_markdown(own_only=True).strip(), (
        "docs/scenarios.md is out of date: run flexarm keys --update docs/scenarios.md")
    for _, cls in CONTROLLERS:
        for path in flat_parameters(cls):
            assert f"`controller.{path}`" in block


def test_fuzzy_gains_are_scenario_keys_and_reach_the_schedule():
    scenario = Scenario({"controller": {"kind": "fuzzy", "kv": [30.0, 40.0],
                                        "input_gains": {"position": [1.5, 3.0]},
                                        "output_gains": {"velocity": 135.0}}})
    ctrl = scenario.build_controller()
    assert ctrl.kv == (30.0, 40.0)
    assert ctrl.schedule.input_gains.position == (1.5, 3.0)
    assert ctrl.schedule.input_gains.velocity == 0.1  # not given: the note's
    assert ctrl.schedule.output_gains.velocity == 135.0
    lam_p, lam_d = ctrl.schedule.lambdas(np.array([0.2, 0.1]), np.zeros(2))
    # axis 2's error 0.1 m with g = 3 is axis 1's 0.2 m with g = 1.5: the same u
    assert lam_p[0] == pytest.approx(lam_p[1], rel=1e-12)
    keys = numeric_keys(scenario)
    assert keys["controller.output_gains.position"] == "N/m"
    assert keys["controller.input_gains.velocity"] == "s/m"
    with pytest.raises(ScenarioError, match=r"controller.output_gains.position must be > 0 N/m"):
        Scenario({"controller": {"output_gains": {"position": -1.0}}})
    with pytest.raises(ScenarioError, match=r"unknown key controller.input_gains.pos\b"):
        Scenario({"controller": {"input_gains": {"pos": 1.0}}})
    with pytest.raises(ScenarioError, match=r"controller.input_gains must be a table"):
        Scenario({"controller": {"input_gains": 1.5}})


def test_per_axis_gains_are_checked_against_the_task(nominal):
    ctrl = FuzzyAdaptiveController(output_gains=type(
        FuzzyAdaptiveController().output_gains)(position=(100.0, 100.0, 100.0)))
    with pytest.raises(ControllerError, match=r"fuzzy.output_gains.position: expected a "
                                               r"scalar or 2 values \(one per axis\), got 3"):
        ctrl.bind(nominal, square())


@dataclass(frozen=True)
class _BrokenLogs(Controller):
    """Promises two logged values, returns ``extra`` (the crash a user met after 60 s)."""

    name: ClassVar[str] = "broken_logs"
    extra: int = 0

    def log_names(self, plant):
        return ("a", "b")

    def law(self, obs: Observation, z: np.ndarray) -> tuple:
        rows = len(z)
        return np.zeros_like(obs.q), np.zeros((rows, 0)), np.zeros((rows, self.extra))


@dataclass(frozen=True)
class _WrongTorque(InstantController):
    name: ClassVar[str] = "wrong_torque"

    def instant(self, obs: Observation, z: np.ndarray) -> tuple:
        return np.zeros(3), (), ()


@dataclass(frozen=True)
class _WrongState(InstantController):
    name: ClassVar[str] = "wrong_state"
    state_size: ClassVar[int] = 2

    def initial_state(self, obs: Observation) -> np.ndarray:
        return np.zeros(1)

    def instant(self, obs: Observation, z: np.ndarray) -> tuple:
        return np.zeros_like(obs.q), np.zeros(2), ()


@dataclass(frozen=True)
class _BareTorque(InstantController):
    name: ClassVar[str] = "bare_torque"

    def instant(self, obs: Observation, z: np.ndarray) -> np.ndarray:
        return np.zeros_like(obs.q)


@dataclass(frozen=True)
class _NoTuple(Controller):
    name: ClassVar[str] = "no_tuple"

    def law(self, obs: Observation, z: np.ndarray) -> np.ndarray:
        return np.zeros_like(obs.q)


@pytest.mark.parametrize(("ctrl", "match"), [
    (_BrokenLogs(), r"controller 'broken_logs' \(.*Counting\): law's logs has shape \(1, 0\), "
                    r"expected \(1, 2\) for one row \(log_names: a, b\)"),
    (_BrokenLogs(extra=3), r"logs has shape \(1, 3\), expected \(1, 2\)"),
    (_WrongTorque(), r"'wrong_torque' .*torque has shape \(1, 3\), expected \(1, 2\)"),
    (_WrongState(), r"initial_state has shape \(1,\), but state_size is 2"),
    (_NoTuple(), r"'no_tuple' .*law must return \(tau, dz, logs\), got ndarray"),
    (_BareTorque(), r"'bare_torque' .*instant must return \(tau, dz, logs\), with \(\) for "
                    r"none, got ndarray"),
])
def test_the_controller_contract_is_checked_before_integration(nominal, ctrl, match):
    calls = []

    class Counting(type(ctrl)):  # type: ignore[misc, valid-type]
        def law(self, obs, z):
            calls.append(float(np.max(obs.t)))
            return super().law(obs, z)

    with pytest.raises(ControllerError, match=match):
        simulate(nominal, Counting(**ctrl.__dict__), square(duration=60.0))
    assert max(calls, default=0.0) == 0.0  # nothing was integrated


def _plugin_env(tmp_path: Path) -> dict[str, str]:
    """The demo plugin as an installed distribution: its module and a dist-info folder."""
    site = tmp_path / "site"
    info = site / "flexarm_demo_plugin-0.1.dist-info"
    info.mkdir(parents=True)
    (site / "flexarm_demo_plugin.py").write_text(
        (PLUGIN / "flexarm_demo_plugin.py").read_text(encoding="utf-8"), encoding="utf-8")
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: flexarm-demo-plugin\n"
                                   "Version: 0.1\n", encoding="utf-8")
    (info / "entry_points.txt").write_text(
        "[flexarm.controllers]\ntask_pd = flexarm_demo_plugin:TaskPD\n", encoding="utf-8")
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(site), str(ROOT)])}


def _flexarm(args: list[str], env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "flexarm.cli", *args], env=env,
                          capture_output=True, text=True, timeout=300)


@pytest.mark.slow
def test_a_plugin_controller_is_selectable_everywhere(tmp_path):
    env = _plugin_env(tmp_path)
    keys = _flexarm(["keys"], env)
    assert keys.returncode == 0, keys.stderr
    assert '**controller.kind = "task_pd"** (flexarm_demo_plugin.TaskPD)' in keys.stdout
    assert "| `controller.kp` | 5.19 | N/m | >= 0 |" in keys.stdout

    out = tmp_path / "run"
    run = _flexarm(["simulate", "--controller", "task_pd", "--plant", "nominal", "--duration",
                    "2", "--out", str(out)], env)
    assert run.returncode == 0, run.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["rms_path_error_m"] > 0

    scenario = tmp_path / "mine.toml"
    scenario.write_text('[controller]\nkind = "task_pd"\nkp = -1.0\n', encoding="utf-8")
    bad = _flexarm(["simulate", "--scenario", str(scenario), "--out", str(tmp_path / "b")], env)
    assert bad.returncode == 2
    assert bad.stderr.strip().endswith("controller.kp must be >= 0 N/m, got -1")

    check = subprocess.run(
        [sys.executable, "-c", "from flexarm.scenario import load_scenario;"
         "from flexarm.sweep.spec import check_path;"
         "print(check_path('controller.kd', load_scenario('nominal'), ['task_pd']))"],
        env=env, capture_output=True, text=True, timeout=120)
    assert check.returncode == 0, check.stderr
    assert check.stdout.strip() == "N·s/m"


def test_an_unknown_controller_lists_the_registered_ones():
    with pytest.raises(ScenarioError,
                       match=r"controller.kind must be one of composite, fuzzy, .*spong"):
        Scenario({"controller": {"kind": "lqr"}})


def test_declared_parameters_are_made_once_per_class_and_handed_out_anew():
    """parameters() reads a class's declarations once (cached) and returns a new dict each
    call: a caller that changes its dict changes nobody else's."""
    from dataclasses import fields

    first, second = parameters(PDController), parameters(PDController)
    assert first == second and first is not second
    assert all(first[k] is second[k] for k in first)  # the same frozen declarations
    assert list(first) == [f.name for f in fields(PDController) if f.name in first]
    first.pop("kp")
    assert "kp" in parameters(PDController)
    assert parameters(int) == {}


def test_a_component_without_its_own_name_is_refused():
    """A subclass that forgets ``name`` would register under its base's (or the
    placeholder "controller"), silently; the registry refuses it and says what to set."""
    from flexarm.controllers import PDController
    from flexarm.controllers.base import CONTROLLERS
    from flexarm.errors import ControllerError

    class MyPD(PDController):
        pass

    with pytest.raises(ControllerError, match=r"MyPD has no name of its own to register under: "
                                              r"set name = \"...\" in its class body"):
        CONTROLLERS.register(MyPD)
    assert "pd" in CONTROLLERS.names() and CONTROLLERS.get("pd") is PDController


def test_a_plugin_whose_entry_point_and_class_names_differ_is_refused(tmp_path):
    env = _plugin_env(tmp_path)
    (tmp_path / "site" / "flexarm_demo_plugin-0.1.dist-info" / "entry_points.txt").write_text(
        "[flexarm.controllers]\nmy_pd = flexarm_demo_plugin:TaskPD\n", encoding="utf-8")
    run = _flexarm(["keys"], env)
    assert run.returncode == 2, run.stderr
    assert run.stderr.strip() == (
        "error: the controller plugin 'my_pd' (flexarm_demo_plugin:TaskPD) is named 'task_pd' "
        "in its class: the entry point's name and the class's name select it, so they must "
        "be the same")


def test_a_plugin_that_is_not_a_controller_is_refused_as_such(monkeypatch):
    """An entry point that names another class (a typo, the wrong module) is refused as
    not a controller, rather than as a controller without a name."""
    from importlib.metadata import EntryPoint

    import flexarm.registry
    from flexarm.controllers.base import Controller
    from flexarm.errors import ControllerError
    from flexarm.registry import Registry

    point = EntryPoint("array", "numpy:ndarray", "flexarm.test")
    monkeypatch.setattr(flexarm.registry, "entry_points", lambda group: [point])
    registry: Registry[type] = Registry("flexarm.test", "controller", ControllerError,
                                        base=Controller)
    with pytest.raises(ControllerError, match=r"the controller plugin 'array' "
                                              r"\(numpy:ndarray\) is not a controller: "
                                              r"numpy.ndarray does not subclass "
                                              r"flexarm.controllers.base.Controller"):
        registry.names()


def test_keys_escape_a_bar_in_a_meaning(monkeypatch):
    """A "|" in a parameter's meaning would split its cell of the generated table."""
    from typing import ClassVar

    from flexarm.controllers.base import CONTROLLERS
    from flexarm.parameters import parameter

    @dataclass(frozen=True)
    class Pipe(Controller):
        name: ClassVar[str] = "pipe"
        kv: float = parameter(1.0, "N·m·s/rad", "K_v, either 1 | 2", bound="positive")

        def law(self, obs, z):
            return np.zeros_like(obs.q), np.zeros((len(z), 0)), np.zeros((len(z), 0))

    monkeypatch.setitem(CONTROLLERS._classes, "pipe", Pipe)
    table = keys_markdown().split('**controller.kind = "pipe"**')[1].split("\n\n")[1]
    row = table.splitlines()[2]
    assert row == r"| `controller.kv` | 1 | N·m·s/rad | > 0 | K_v, either 1 \| 2 |"
    assert len(row.replace(r"\|", "").split("|")) == 7  # five cells
