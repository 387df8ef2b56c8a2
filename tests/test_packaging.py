"""Packaging: the wheel and the sdist hold the data flexarm reads at run time; the wheel,
installed without extras into a fresh virtual environment, runs the README's commands from
an empty folder; the version is written once."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import tarfile
import time
import zipfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
from doc_examples import blocks, small

import flexarm

ROOT = Path(__file__).resolve().parents[1]
#: Files flexarm reads at run time through importlib.resources, by their place in the
#: package, with their source in the repository (flexarm/urdf/files and flexarm/docs are
#: symbolic links to urdf/ and docs/).
DATA = {
    **{f"flexarm/urdf/files/{p.name}": p for p in sorted((ROOT / "urdf").glob("*.urdf"))},
    **{f"flexarm/scenarios/{p.name}": p
       for p in sorted((ROOT / "flexarm" / "scenarios").glob("*.toml"))},
    **{f"flexarm/docs/{p.name}": p for p in sorted((ROOT / "docs").glob("*.md"))},
    **{f"flexarm/docs/img/{p.name}": p for p in sorted((ROOT / "docs" / "img").glob("*.png"))},
    "flexarm/py.typed": ROOT / "flexarm" / "py.typed",
    "flexarm/fuzzy/note.py": ROOT / "flexarm" / "fuzzy" / "note.py",  # the note's fuzzy data
}


def _run(args, cwd, timeout=600, env=None):
    proc = subprocess.run(args, cwd=cwd, capture_output=True, text=True, timeout=timeout,
                          env=env)
    assert proc.returncode == 0, f"{args}: exit {proc.returncode}\n{proc.stdout}\n{proc.stderr}"
    return proc


@pytest.fixture(scope="module")
def dist(tmp_path_factory):
    """``python -m build``: the sdist, and the wheel built from it."""
    out = tmp_path_factory.mktemp("dist")
    _run([sys.executable, "-m", "build", "--outdir", str(out), str(ROOT)], ROOT)
    wheels, sdists = list(out.glob("*.whl")), list(out.glob("*.tar.gz"))
    assert len(wheels) == 1 and len(sdists) == 1, list(out.iterdir())
    return wheels[0], sdists[0]


def test_version_is_written_once_and_named_by_the_changelog(dist):
    wheel, sdist = dist
    assert wheel.name == f"flexarm-{flexarm.__version__}-py3-none-any.whl"
    assert sdist.name == f"flexarm-{flexarm.__version__}.tar.gz"
    pyproject = (ROOT / "pyproject.toml").read_text()
    assert 'dynamic = ["version"]' in pyproject
    assert re.findall(r'^version = (.*)$', pyproject, re.M) == [
        '{attr = "flexarm.__version__"}  # the one place the version is written']
    changelog = (ROOT / "CHANGELOG.md").read_text()
    releases = re.findall(r"^## \[([^\]]+)\](?: - (\d{4}-\d{2}-\d{2}))?$", changelog, re.M)
    assert releases[0] == ("Unreleased", "")
    assert releases[1][0] == flexarm.__version__ and releases[1][1], releases[:2]
    for heading in re.findall(r"^### (.+)$", changelog, re.M):  # Keep a Changelog's kinds
        assert heading in ("Added", "Changed", "Deprecated", "Removed", "Fixed", "Security")


def test_wheel_and_sdist_hold_the_run_time_data(dist):
    wheel, sdist = dist
    with zipfile.ZipFile(wheel) as zf:
        names = set(zf.namelist())
        for member, source in DATA.items():
            assert member in names, member
            assert zf.read(member) == source.read_bytes(), member
        metadata = zf.read(f"flexarm-{flexarm.__version__}.dist-info/METADATA").decode()
    with tarfile.open(sdist) as tf:
        prefix = f"flexarm-{flexarm.__version__}/"
        for member, source in DATA.items():
            info = tf.getmember(prefix + member)
            assert info.isfile(), f"{member} is not a plain file in the sdist"
            assert tf.extractfile(info).read() == source.read_bytes(), member
    # the design card's packages and what the README's commands use are core dependencies
    required = re.findall(r"^Requires-Dist: ([A-Za-z0-9_.\-\[\]]+)(.*)$", metadata, re.M)
    core = {name.split("[")[0].lower() for name, rest in required if "extra ==" not in rest}
    assert {"pin", "yourdfpy", "numpy", "scipy", "meshcat", "matplotlib", "tqdm", "numba",
            "dask"} <= core, core
    extras = set(re.findall(r"^Provides-Extra: (\S+)$", metadata, re.M))
    assert extras == {"examples", "bench", "docs", "mujoco", "gym", "test"}, extras


def _readme_blocks(kind):
    return [b for b in blocks(ROOT / "README.md") if b.kind == kind]


def test_ci_runs_the_readme_commands_in_order():
    """.ci/run ends with the README's first two commands, verbatim: the plain install and
    its run, then the editable install with the test extras and the test command."""
    commands = [b.text.strip() for b in _readme_blocks("bash")[:2]]
    assert "pip install ." in commands[0] and 'pip install -e ".[test]"' in commands[1]
    lines = [line for line in (ROOT / ".ci" / "run").read_text().splitlines()
             if line and not line.startswith("#")]
    assert lines[-2:] == commands


def _numba_files(folder: Path) -> list[Path]:
    return sorted(p for pattern in ("*.nbi", "*.nbc") for p in folder.rglob(pattern))


@pytest.mark.slow
def test_wheel_in_a_fresh_venv_runs_the_readme_commands_from_an_empty_folder(dist, tmp_path):
    """``pip install flexarm-*.whl`` (no extras, dependencies resolved by pip from its
    cache) in a new virtual environment; then, in an empty folder, every command of the
    README's table that runs in seconds: the note's nominal run, an animation, URDF show
    and edit (a shipped URDF by name), the fuzzy export, the keys, a two-run local sweep
    and its report, ``python -m flexarm`` and the README's library snippet (as a script).
    Nothing is written into the installed package (numba's cache goes to the user's cache
    folder), so that an editable install into the same environment afterwards (the
    README's second command) replaces it cleanly: ``flexarm --version`` and a run work."""
    wheel, _ = dist
    venv = tmp_path / "venv"
    started = time.perf_counter()
    _run([sys.executable, "-m", "venv", str(venv)], tmp_path)
    python, flexarm_cmd = venv / "bin" / "python", venv / "bin" / "flexarm"
    env = {k: v for k, v in os.environ.items()
           if k not in ("PYTHONPATH", "VIRTUAL_ENV", "FLEXARM_CACHE_DIR", "NUMBA_CACHE_DIR")}
    env["XDG_CACHE_HOME"] = str(tmp_path / "user-cache")  # the platform's user cache folder
    # --no-compile: pip's byte-compilation of every installed module is half of the
    # install time (130 s -> 65 s here); the modules that run compile on first import
    _run([str(python), "-m", "pip", "install", "-q", "--no-compile",
          "--disable-pip-version-check", str(wheel)], tmp_path, env=env)
    installed = time.perf_counter() - started
    work = tmp_path / "empty"
    work.mkdir()

    def cli(*args, timeout=300):
        begin = time.perf_counter()
        out = _run([str(flexarm_cmd), *args], work, timeout=timeout, env=env).stdout
        print(f"flexarm {' '.join(args)}: {time.perf_counter() - begin:.1f} s")
        return out

    where = _run([str(python), "-c", "import flexarm, pathlib; print(pathlib.Path("
                  "flexarm.__file__).parent)"], work, env=env).stdout.strip()
    assert where.startswith(str(venv)), where  # the wheel, not this checkout
    assert cli("--version").strip() == f"flexarm {flexarm.__version__}"
    assert _run([str(python), "-m", "flexarm", "--version"], work, env=env).stdout.strip() \
        == f"flexarm {flexarm.__version__}"

    def runs_and_exports():
        out = cli("simulate", "--controller", "fuzzy", "--plant", "nominal", "--out",
                  "out/nominal")
        assert "overshoot 0.4" in out, out
        metrics = json.loads((work / "out" / "nominal" / "metrics.json").read_text())
        pinned = json.loads((ROOT / "tests" / "reproduction" / "pinned_reproduce.json")
                            .read_text())
        expected = pinned["runs"]["fuzzy/nominal"]  # the development install's numbers
        assert metrics["overshoot_per_corner_m"] == pytest.approx(
            expected["overshoot_per_corner_m"], abs=1e-6)
        assert metrics["rms_path_error_m"] == pytest.approx(expected["rms_path_error_m"],
                                                            abs=1e-6)
        assert (work / "out" / "nominal" / "tracking.png").stat().st_size > 10_000
        cli("animate", "--controller", "pd", "--plant", "soft", "--duration", "5", "--out",
            "pd-soft.html")
        assert (work / "pd-soft.html").stat().st_size > 500_000
        cli("fuzzy-export", "--out", "out/fuzzy")
        assert (work / "out" / "fuzzy" / "fuzzy.json").is_file()
        assert "controller.kv" in cli("keys")
        (work / "readme.py").write_text(small(_readme_blocks("python")[0].text))
        snippet = _run([str(python), "readme.py"], work, env=env)
        lines = snippet.stdout.splitlines()  # one run, three batched ones, the tune
        assert len(lines) == 5 and lines[-1].startswith("{'controller.kv': "), lines
        assert "error" not in snippet.stderr.lower(), snippet.stderr
        # the docs report.md links are in the installed package
        docs = _run([str(python), "-c", "from importlib import resources; print(len(("
                     "resources.files('flexarm') / 'docs' / 'reproduction.md').read_text()))"],
                    work, env=env)
        assert int(docs.stdout) == len((ROOT / "docs" / "reproduction.md").read_text())

    def urdfs_and_sweep():
        assert "chain: joint1 -> joint2 -> joint3" in cli("urdf", "show",
                                                          "flexarm:three_link_planar")
        cli("urdf", "edit", "flexarm:two_link_planar", "heavy.urdf", "--set", "link2.mass=3.0")
        summary = json.loads(cli("urdf", "show", "heavy.urdf", "--json"))
        assert [link["mass"] for link in summary["links"] if link["name"] == "link2"] == [3.0]
        (work / "heavy.toml").write_text('[arm]\nurdf = "heavy.urdf"\n[simulation]\n'
                                         'duration = 2.0\n')
        cli("simulate", "--scenario", "heavy.toml", "--out", "out/heavy")
        cli("sweep", "--controllers", "fuzzy", "--vary", "joints.stiffness=300:500:2",
            "--duration", "2", "--workers", "1", "--out", "runs/k")
        cli("sweep-report", "runs/k")
        assert (work / "runs" / "k" / "report" / "summary.md").is_file()

    # two independent sequences side by side (two cores): about half the wall time
    with ThreadPoolExecutor(2) as pool:
        for future in [pool.submit(runs_and_exports), pool.submit(urdfs_and_sweep)]:
            future.result()
    total = time.perf_counter() - started
    print(f"fresh venv: install {installed:.0f} s, commands {total - installed:.0f} s")
    assert sorted(p.name for p in work.iterdir()) == ["heavy.toml", "heavy.urdf", "out",
                                                     "pd-soft.html", "readme.py", "runs"]
    package = Path(where)
    assert not _numba_files(package), _numba_files(package)  # nothing written into it
    assert _numba_files(tmp_path / "user-cache" / "flexarm" / "numba")
    # the README's second command into the same environment: editable, from this checkout
    _run([str(python), "-m", "pip", "install", "-q", "--no-deps", "--disable-pip-version-check",
          "-e", str(ROOT)], tmp_path, env=env)
    assert not package.exists(), sorted(package.rglob("*"))  # pip removed it, whole
    where = _run([str(python), "-c", "import flexarm, pathlib; print(pathlib.Path("
                  "flexarm.__file__).parent)"], work, env=env).stdout.strip()
    assert where == str(ROOT / "flexarm"), where
    assert cli("--version").strip() == f"flexarm {flexarm.__version__}"
    cli("simulate", "--controller", "fuzzy", "--plant", "nominal", "--duration", "2", "--out",
        "out/editable")
