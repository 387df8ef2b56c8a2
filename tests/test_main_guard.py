"""A script that starts flexarm's local Dask cluster from its unguarded top level gets one
``error:`` line naming ``if __name__ == "__main__":`` (Dask's spawned workers run the script
again), before anything is written; guarded scripts, functions and ``-c`` pass."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest

CHECK = "from flexarm.sweep.cluster import check_main_guard\n"


def _script(tmp_path, body: str) -> subprocess.CompletedProcess[str]:
    path = tmp_path / "script.py"
    path.write_text(textwrap.dedent(body))
    return subprocess.run([sys.executable, str(path)], cwd=tmp_path, capture_output=True,
                          text=True, timeout=300)


def _refused(proc: subprocess.CompletedProcess[str]) -> None:
    assert proc.returncode == 2, proc
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: script.py "), proc.stderr
    assert "'if __name__ == \"__main__\":'" in lines[0]


@pytest.mark.parametrize("body", [
    CHECK + "check_main_guard()\nprint('passed')\n",
    CHECK + "def main():\n    check_main_guard()\nmain()\nprint('passed')\n",
    CHECK + "if True:\n    check_main_guard()\nprint('passed')\n",
    CHECK + "if __name__ == '__main__':\n    pass\ncheck_main_guard()\nprint('passed')\n",
], ids=["top-level", "function-at-top-level", "other-if", "after-the-guard"])
def test_unguarded_calls_are_refused(tmp_path, body):
    proc = _script(tmp_path, body)
    _refused(proc)
    assert "passed" not in proc.stdout


@pytest.mark.parametrize("body", [
    CHECK + "if __name__ == '__main__':\n    check_main_guard()\n    print('passed')\n",
    CHECK + "def main():\n    check_main_guard()\n    print('passed')\n\n\n"
            "if '__main__' == __name__:\n    main()\n",
    CHECK + "if __name__ != '__main__':\n    pass\nelse:\n    check_main_guard()\n"
            "    print('passed')\n",
    CHECK + "import threading\nt = threading.Thread(target=check_main_guard)\nt.start()\n"
            "t.join()\nprint('passed')\n",  # another thread: not the script's top level
    CHECK + "import sys\nif __name__ == '__main__' and len(sys.argv) > 0:\n"
            "    check_main_guard()\n    print('passed')\n",
], ids=["guarded", "guarded-reversed", "else-of-not-main", "thread", "guard-and"])
def test_guarded_calls_pass(tmp_path, body):
    proc = _script(tmp_path, body)
    assert proc.returncode == 0 and proc.stdout.strip() == "passed", proc


def test_python_c_passes(tmp_path):
    proc = subprocess.run([sys.executable, "-c", CHECK + "check_main_guard(); print('passed')"],
                          cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0 and proc.stdout.strip() == "passed", proc


def test_an_unguarded_tune_is_refused_before_it_writes(tmp_path):
    proc = _script(tmp_path, """\
        import flexarm
        flexarm.tune(["nominal"], {"controller.kv": (5.0, 300.0, "log")}, trials=1,
                     duration=0.2, out="runs/kv")
        """)
    _refused(proc)
    assert not (tmp_path / "runs").exists()


def test_an_unguarded_sweep_is_refused_before_it_writes(tmp_path):
    proc = _script(tmp_path, """\
        from flexarm.scenario import load_scenario
        from flexarm.sweep import SweepSpec, parse_variation, run_sweep
        spec = SweepSpec(load_scenario("nominal"), ("fuzzy",),
                         (parse_variation("joints.stiffness=300:500:2"),), duration=0.2)
        run_sweep(spec, "runs/k", workers=1)
        """)
    _refused(proc)
    assert not (tmp_path / "runs").exists()


def test_python_m_of_a_package_main_passes(tmp_path):
    """``python -m pkg`` runs ``pkg/__main__.py``, which spawn never runs again (as
    ``python -m flexarm sweep ...`` does): no guard is needed there."""
    package = tmp_path / "pkg"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "__main__.py").write_text(CHECK + "check_main_guard()\nprint('passed')\n")
    proc = subprocess.run([sys.executable, "-m", "pkg"], cwd=tmp_path, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0 and proc.stdout.strip() == "passed", proc


def test_a_line_typed_at_the_prompt_of_python_i_passes(tmp_path):
    """After ``python -i script.py`` a call typed at the prompt is not the script's."""
    (tmp_path / "script.py").write_text("x = 1\n")
    proc = subprocess.run([sys.executable, "-i", str(tmp_path / "script.py")], cwd=tmp_path,
                          input=CHECK + "check_main_guard(); print('passed')\n",
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0 and "passed" in proc.stdout, proc
