"""The examples of README.md and docs/*.md, as a reader would run them from a clone.

Each fenced block names its kind: ``bash``/``sh`` (shell commands, run from the clone's top
folder), ``python`` (saved as a script and run with python), ``toml`` (a scenario file,
simulated for half a second; a package's ``[project`` table is only parsed) or ``text``
(a synopsis or printed output, not run).

A page's blocks run in order in one folder that looks like a clone (the repository's
top-level entries linked in, ``.venv`` the environment running the tests), so that later
blocks see earlier blocks' outputs and nothing is written into the checkout. The only
changes to what a page says are the ones in :data:`SMALL` (long runs on a small budget) and
:data:`NOT_RUN` (installs and the test command, which would change the environment under
test; CI's ``.ci/run`` and tests/test_packaging.py run those), each with its reason.
"""

from __future__ import annotations

import re
import socket
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
KINDS = ("bash", "sh", "python", "toml", "text")

#: (pattern, replacement, why): long runs on a small budget. Applied to every shell and
#: Python block; a page's numbers are not checked here, only that the example runs.
SMALL: list[tuple[str, str, str]] = [
    (r"--trials \d+", "--trials 2", "a tune of two trials"),
    (r"\btrials=\d+", "trials=2", "a tune of two trials"),
    (r"--samples \d+", "--samples 2", "a Monte-Carlo of two draws"),
    (r"(--vary \S+=[-\d.e]+:[-\d.e]+):\d+\b", r"\1:2", "a grid of two values"),
    (r"^(\s*(?:\S*/)?flexarm (?:sweep|tune) (?:(?!--duration).)*?)$", r"\1 --duration 1",
     "sweeps and tunes of 1 s runs"),
    (r"(flexarm reproduce --out \S+)$", r"\1 --no-sensitivity", "reproduce without the study"),
    (r"(benchmarks/run\.py)(?! --quick).*$", r"\1 --quick", "the CI-sized benchmark"),
    (r"--nworkers \d+", "--nworkers 1", "one Dask worker"),
]

#: Shell commands not run (matched against each command of a ``&&`` chain).
NOT_RUN: list[tuple[str, str]] = [
    (r"^(\S*/)?python3? -m venv\b", "makes the environment: .ci/run and test_packaging do"),
    (r"\bpip[x3]? install\b", "installs would change the environment under test: .ci/run "
     "runs the README's installs in order, test_packaging installs the wheel"),
    (r"-m pytest\b", "the test command itself: .ci/run runs it"),
]


@dataclass(frozen=True)
class Block:
    """A fenced block of a page: its file, first line, kind and text."""

    page: Path
    line: int
    kind: str
    text: str

    @property
    def id(self) -> str:
        return f"{self.page.relative_to(ROOT)}:{self.line}"


def blocks(page: Path) -> list[Block]:
    """The fenced blocks of ``page`` in order (``kind`` is "" for an untagged block)."""
    text = page.read_text(encoding="utf-8")
    found = []
    for match in re.finditer(r"^```([\w-]*)[^\n]*\n(.*?)^```", text, re.S | re.M):
        line = text.count("\n", 0, match.start()) + 2
        found.append(Block(page, line, match.group(1), match.group(2)))
    return found


def small(text: str) -> str:
    """``text`` with the :data:`SMALL` budget applied."""
    for pattern, replacement, _ in SMALL:
        text = re.sub(pattern, replacement, text, flags=re.M)
    return text


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago (the OS's choice)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def shell_script(text: str, port: int) -> tuple[str, list[str]]:
    """A bash script for a shell block, and the commands left out (with their reasons).

    Continuation lines are joined; servers (``mkdocs serve``, ``dask scheduler`` and
    ``dask worker``) start in the background on 127.0.0.1 and a port chosen here (never a
    fixed one: other programs may hold it), and stop when the script ends.
    """
    lines, skipped = [], []
    for raw in re.sub(r"\\\n\s*", " ", text).splitlines():
        command = re.sub(r"\s+#.*$", "", raw).strip()
        if not command or command.startswith("#"):
            continue
        if re.search(r"[|;]|\|\|", command):
            raise ValueError(f"a doc example with a pipe or ';' needs a rule here: {command}")
        kept = []
        for part in (small(p.strip()) for p in command.split("&&")):
            why = next((w for pattern, w in NOT_RUN if re.search(pattern, part)), None)
            if why is None:
                kept.append(part)
            else:
                skipped.append(f"{part}: {why}")
        if not kept:
            continue
        command = " && ".join(kept)
        if command in lines and "--quick" in command:  # two benchmarks, one once small
            continue
        command = re.sub(r"\bHOST\b", "127.0.0.1", command.replace("0.0.0.0", "127.0.0.1"))
        command = command.replace(":8786", f":{port}").replace("--port 8786", f"--port {port}")
        if re.search(r"\bmkdocs serve\b", command):
            command = re.sub(r"mkdocs serve", f"mkdocs serve -a 127.0.0.1:{port}", command)
        if re.search(r"\b(mkdocs serve|dask scheduler|dask worker)\b", command):
            command += " >>servers.log 2>&1 &"
            if re.search(r"\b(mkdocs serve|dask scheduler)\b", command):
                command += f"\nlistening {port}"  # fails the block if it never listens
        lines.append(command)
    return PREAMBLE + "\n".join(lines) + "\n", skipped


#: The start of every shell block's script: stop at the first failure, stop the servers at
#: the end, and ``listening PORT`` (waits up to 120 s for a server to accept connections).
PREAMBLE = """set -euo pipefail
trap 'kill $(jobs -p) 2>/dev/null || true' EXIT
listening() {
  for _ in $(seq 600); do (exec 3<>/dev/tcp/127.0.0.1/$1) 2>/dev/null && return 0; sleep 0.2; done
  echo "nothing listens on port $1 after 120 s" >&2; cat servers.log >&2; return 1
}
"""
