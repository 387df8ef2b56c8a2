"""The API reference site: ``mkdocs build --strict`` passes, with an API page for every
public module, the equations as MathJax input, and every guide page; a broken reference and
an undocumented public symbol fail the build."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "docs" / "hooks"))
import api_pages  # noqa: E402  (docs/hooks is not a package)


def _mkdocs(config: Path, site: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--config-file",
                           str(config), "--site-dir", str(site)], cwd=config.parent,
                          capture_output=True, text=True, timeout=300,
                          env={"NO_MKDOCS_2_WARNING": "1", "PATH": "/usr/bin:/bin"})


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    site = tmp_path_factory.mktemp("site")
    proc = _mkdocs(ROOT / "mkdocs.yml", site)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return site


def test_public_modules_are_every_module_but_private_ones():
    modules = api_pages.public_modules()
    on_disk = {".".join(p.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")
               for p in (ROOT / "flexarm").rglob("*.py")
               if not any(part.startswith("_") and part != "__init__.py"
                          for part in p.relative_to(ROOT).parts)}
    assert set(modules) == on_disk
    assert {"flexarm", "flexarm.simulate", "flexarm.sweep.store", "flexarm.output.notebook",
            "flexarm.controllers.fuzzy"} <= set(modules)
    assert not [m for m in modules if "__main__" in m or "docs" in m.split(".")]


def test_every_public_module_has_an_api_page(site):
    for module in api_pages.public_modules():
        page = site / "api" / module / "index.html"
        assert page.is_file(), module
        text = page.read_text(encoding="utf-8")
        assert 'class="doc doc-' in text, f"{module}: no mkdocstrings output"
    simulate = (site / "api" / "flexarm.simulate" / "index.html").read_text()
    assert "Integrate the closed loop" in simulate
    result = (site / "api" / "flexarm.result" / "index.html").read_text()
    assert "flexarm.result.SimulationResult" in result and "summary" in result
    index = (site / "api" / "index.html").read_text()
    assert index.count('href="../api/') + index.count('href="flexarm') >= len(
        api_pages.public_modules())


def test_guide_pages_and_equations(site):
    for page in (ROOT / "docs").glob("*.md"):
        built = site / ("index.html" if page.stem == "index" else f"{page.stem}/index.html")
        assert built.is_file(), page.name
    equations = (site / "equations" / "index.html").read_text()
    assert equations.count('class="arithmatex"') >= 6  # typeset by MathJax in the browser
    assert r"\lambda = \frac{\sum_i b_i\,A_i}{\sum_i A_i}" in equations


def test_broken_reference_and_missing_docstring_fail_the_build(tmp_path):
    docs = tmp_path / "docs"
    (docs / "hooks").mkdir(parents=True)
    shutil.copy(ROOT / "docs" / "hooks" / "api_pages.py", docs / "hooks")
    package = tmp_path / "flexarm"
    package.mkdir()
    (package / "__init__.py").write_text('"""A package."""\n')
    (package / "good.py").write_text('"""A module."""\n\n\ndef f():\n    """Documented."""\n')
    (docs / "index.md").write_text("# Home\n")
    config = tmp_path / "mkdocs.yml"
    config.write_text((ROOT / "mkdocs.yml").read_text().split("\nnav:")[0]
                      + "\nnav:\n  - Home: index.md\n")
    assert _mkdocs(config, tmp_path / "site").returncode == 0  # the control: it builds
    (package / "bad.py").write_text('"""A module."""\n\n\ndef undocumented():\n    pass\n')
    proc = _mkdocs(config, tmp_path / "site")
    assert proc.returncode != 0
    assert "flexarm.bad.undocumented: a public symbol without a docstring" in proc.stderr
    (package / "bad.py").unlink()
    (docs / "index.md").write_text("# Home\n\nSee [the simulator][flexarm.nope.simulate].\n")
    proc = _mkdocs(config, tmp_path / "site")
    assert proc.returncode != 0 and "flexarm.nope.simulate" in proc.stderr
