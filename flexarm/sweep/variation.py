"""The variations of a sweep: which values a varied scenario key takes.

A variation names a numeric scenario key by its dotted path (``joints.stiffness``) and
says which values it takes:

``PATH=START:STOP:COUNT``
    a grid axis: COUNT evenly spaced values, both ends included (``100:1000:10`` is
    100, 200, ..., 1000).
``PATH=VALUE``
    one fixed value (an axis of one point), in either design.
``PATH=uniform:LOW:HIGH``, ``loguniform:LOW:HIGH``, ``normal:MEAN:STD``, ``lognormal:MEDIAN:SIGMA``
    a distribution, for the random design (``samples``): uniform on [LOW, HIGH];
    log-uniform on [LOW, HIGH] (0 < LOW); normal; log-normal with ln x ~ N(ln MEDIAN,
    SIGMA²).

Every value is rounded to :data:`SIGNIFICANT_DIGITS` significant digits before it is used
(:func:`rounded`), so that a run's id is the same on every machine and every re-run.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass

import numpy as np

from flexarm.errors import ScenarioError

#: The most runs one sweep holds (its design is built in memory before anything runs:
#: ~100 MB at this size). A larger study is several sweeps, in several folders.
MAX_RUNS = 100_000

#: The distributions of the random design, with the meaning of their two numbers.
DISTRIBUTIONS = {
    "uniform": ("LOW", "HIGH"),
    "loguniform": ("LOW", "HIGH"),
    "normal": ("MEAN", "STD"),
    "lognormal": ("MEDIAN", "SIGMA"),
}

#: Significant digits every swept value is rounded to (stable run ids).
SIGNIFICANT_DIGITS = 12
def rounded(value: float) -> float:
    """``value`` rounded to :data:`SIGNIFICANT_DIGITS` significant digits."""
    return float(f"{float(value):.{SIGNIFICANT_DIGITS}g}")


def parse_number(text: str, what: str) -> float:
    """A finite number from command-line text, or a ScenarioError naming ``what``."""
    try:
        value = float(text)
    except ValueError:
        raise ScenarioError(f"{what}: {text!r} is not a number") from None
    if not math.isfinite(value):
        raise ScenarioError(f"{what}: {text!r} is not a finite number")
    return value


@dataclass(frozen=True)
class Grid:
    """A grid axis: ``count`` evenly spaced values from ``start`` to ``stop``, both included.

    Attributes:
        path: the dotted scenario key (``joints.stiffness``).
        start: first value, in the key's unit.
        stop: last value, in the key's unit (equal to ``start`` when ``count`` is 1).
        count: number of values, >= 1.
    """

    path: str
    start: float
    stop: float
    count: int

    def __post_init__(self) -> None:
        if self.count < 1:
            raise ScenarioError(f"--vary {self.path}: the count must be >= 1, got {self.count}")
        if self.count > MAX_RUNS:
            raise ScenarioError(
                f"--vary {self.path}: {self.count} values; a sweep holds at most {MAX_RUNS} "
                "runs (split the study into several sweeps)"
            )
        if self.count == 1 and self.start != self.stop:
            raise ScenarioError(
                f"--vary {self.path}: a range of one value must have start = stop, got "
                f"{self.start:g}:{self.stop:g}:1 (write {self.path}={self.start:g} for one value)"
            )
        if self.count > 1 and len(set(self.values)) < self.count:
            raise ScenarioError(
                f"--vary {self.text()}: the {self.count} values are not distinct"
            )

    @property
    def values(self) -> tuple[float, ...]:
        """The axis' values, rounded (:func:`rounded`)."""
        return tuple(rounded(v) for v in np.linspace(self.start, self.stop, self.count))

    def text(self) -> str:
        """The ``--vary`` form of the axis."""
        if self.count == 1:
            return f"{self.path}={self.start:g}"
        return f"{self.path}={self.start:g}:{self.stop:g}:{self.count}"


@dataclass(frozen=True)
class Distribution:
    """A distribution of the random design.

    Attributes:
        path: the dotted scenario key.
        kind: one of :data:`DISTRIBUTIONS`.
        a: LOW, MEAN or MEDIAN, in the key's unit.
        b: HIGH (key's unit), STD (key's unit) or SIGMA (of ln x, dimensionless).
    """

    path: str
    kind: str
    a: float
    b: float

    def __post_init__(self) -> None:
        where = f"--vary {self.text()}"
        if self.kind not in DISTRIBUTIONS:
            raise ScenarioError(
                f"{where}: unknown distribution {self.kind!r}; "
                f"choose from {', '.join(DISTRIBUTIONS)}"
            )
        if self.kind in ("uniform", "loguniform") and not self.a < self.b:
            raise ScenarioError(f"{where}: LOW must be < HIGH, got {self.a:g} and {self.b:g}")
        if self.kind == "loguniform" and not self.a > 0:
            raise ScenarioError(f"{where}: LOW must be > 0 for loguniform, got {self.a:g}")
        if self.kind == "normal" and not self.b > 0:
            raise ScenarioError(f"{where}: STD must be > 0, got {self.b:g}")
        if self.kind == "lognormal" and not (self.a > 0 and self.b > 0):
            raise ScenarioError(
                f"{where}: MEDIAN and SIGMA must be > 0, got {self.a:g} and {self.b:g}"
            )

    def sample(self, seed: int, count: int) -> tuple[float, ...]:
        """``count`` draws, rounded; the stream depends on ``seed`` and the path only.

        Draws are prefix-stable: the first ``n`` of ``count`` > n draws are the ``n``
        draws.
        """
        stream = np.random.SeedSequence([seed, zlib.crc32(self.path.encode())])
        rng = np.random.default_rng(stream)
        if self.kind == "uniform":
            draws = rng.uniform(self.a, self.b, count)
        elif self.kind == "loguniform":
            draws = np.exp(rng.uniform(math.log(self.a), math.log(self.b), count))
        elif self.kind == "normal":
            draws = rng.normal(self.a, self.b, count)
        else:
            draws = self.a * np.exp(self.b * rng.standard_normal(count))
        return tuple(rounded(v) for v in draws)

    def text(self) -> str:
        """The ``--vary`` form of the distribution."""
        return f"{self.path}={self.kind}:{self.a:g}:{self.b:g}"


Variation = Grid | Distribution


def split_option(option: str, text: str, form: str) -> tuple[str, list[str], str]:
    """``PATH=A:B:...`` of a command-line option as (path, [A, B, ...], where).

    ``where`` (``"--vary TEXT"``) prefixes the caller's messages.

    Raises:
        ScenarioError: no ``=``, or an empty path or value (the message ends with ``form``).
    """
    path, sep, spec = text.partition("=")
    path, spec = path.strip(), spec.strip()
    if not sep or not path or not spec:
        raise ScenarioError(f"{option} {text!r}: {form}")
    return path, [p.strip() for p in spec.split(":")], f"{option} {text}"


def parse_variation(text: str) -> Variation:
    """A variation from its ``--vary`` text (module docstring for the forms).

    Raises:
        ScenarioError: the text has none of the forms, or a bad number or count.
    """
    forms = ("PATH=START:STOP:COUNT, PATH=VALUE or PATH=DIST:A:B with DIST one of "
             + ", ".join(DISTRIBUTIONS))
    path, parts, where = split_option("--vary", text, f"expected {forms}")
    if len(parts) == 1:
        value = parse_number(parts[0], where)
        return Grid(path, value, value, 1)
    if len(parts) == 3 and parts[0] in DISTRIBUTIONS:
        return Distribution(path, parts[0], parse_number(parts[1], where),
                            parse_number(parts[2], where))
    if len(parts) == 3 and parts[0][:1].isalpha() and parts[0] not in ("inf", "nan"):
        raise ScenarioError(
            f"{where}: unknown distribution {parts[0]!r}; choose from {', '.join(DISTRIBUTIONS)}"
        )
    if len(parts) == 3:
        start, stop = parse_number(parts[0], where), parse_number(parts[1], where)
        try:
            count = int(parts[2])
        except ValueError:
            raise ScenarioError(f"{where}: COUNT must be an integer, got {parts[2]!r}") from None
        return Grid(path, start, stop, count)
    raise ScenarioError(f"{where}: expected {forms}")
