"""Membership sets of the note's fuzzy systems (Sec. IV-A, Eqs. 15-16).

Four set types, each a frozen dataclass with a ``type`` string, a vectorised
``__call__`` and a ``to_dict`` form read back by :func:`set_from_dict`:

* :class:`Gauss` -- the note's Gaussian, Eq. (16): exp(-0.5 ((x - c) / sigma)^2);
* :class:`GaussLeftShoulder` -- 1 for x <= c, the Gaussian above (a left end set
  that "saturates (peaks) at" its centre, Sec. IV-A);
* :class:`GaussRightShoulder` -- 1 for x >= c, the Gaussian below;
* :class:`Sigmoid` -- 1 / (1 + exp(-a (x - c))), the saturating end sets of the authors'
  laboratory code.

All quantities are dimensionless: the sets live on normalised universes.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from flexarm.errors import FuzzyError

__all__ = [
    "GAUSS_REACH",
    "SET_TYPES",
    "SIGMOID_REACH",
    "Gauss",
    "GaussLeftShoulder",
    "GaussRightShoulder",
    "MembershipSet",
    "Sigmoid",
    "set_from_dict",
]


def _check_name(kind: str, name: object) -> None:
    if not isinstance(name, str) or not name:
        raise FuzzyError(f"{kind}: name must be a non-empty string, got {name!r}")


def _check_real(kind: str, name: str, field: str, value: object) -> None:
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise FuzzyError(f"{kind} {name!r}: {field} must be a real number, got {value!r}")
    if not math.isfinite(float(value)):
        raise FuzzyError(f"{kind} {name!r}: {field} must be finite, got {value!r}")


def _check_sigma(kind: str, name: str, sigma: object) -> None:
    _check_real(kind, name, "sigma", sigma)
    if float(sigma) <= 0.0:  # type: ignore[arg-type]
        raise FuzzyError(f"{kind} {name!r}: sigma must be > 0, got {sigma!r}")


# Beyond these distances the membership is exactly 0 or 1 in float64 (exp(-800) == 0.0,
# tanh(40) == 1.0), so clamping there keeps every value exact, maps +-inf to the exact
# limit and keeps huge inputs from overflowing.
GAUSS_REACH = 40.0
"""Distance, in widths sigma, beyond which a Gaussian membership is exactly 0.0."""
SIGMOID_REACH = 80.0
"""Distance, in units of 1/|a|, beyond which a sigmoid membership is exactly 0.0 or 1.0."""


def _gauss(x: ArrayLike, center: float, sigma: float) -> NDArray[np.float64]:
    reach = GAUSS_REACH * sigma
    z = np.clip(np.asarray(x, dtype=float) - center, -reach, reach) / sigma
    return np.exp(-0.5 * z * z)


@dataclass(frozen=True)
class Gauss:
    """Gaussian set of Eq. (16): mu(x) = exp(-0.5 ((x - center) / sigma)^2).

    Attributes:
        name: linguistic value, e.g. ``"PVL"``.
        center: centre c of the set (normalised, dimensionless).
        sigma: width sigma > 0 (normalised, dimensionless).
    """

    name: str
    center: float
    sigma: float
    type: ClassVar[str] = "gauss"

    def __post_init__(self) -> None:
        _check_name("Gauss", self.name)
        _check_real("Gauss", self.name, "center", self.center)
        _check_sigma("Gauss", self.name, self.sigma)

    @property
    def location(self) -> float:
        """The parameter that locates the set: its centre c."""
        return float(self.center)

    def __call__(self, x: ArrayLike) -> NDArray[np.float64]:
        """Membership of ``x`` (any shape), Eq. (16)."""
        return _gauss(x, self.center, self.sigma)

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form, read back by :func:`set_from_dict`."""
        return {"name": self.name, "type": self.type, "center": float(self.center),
                "sigma": float(self.sigma)}


@dataclass(frozen=True)
class GaussLeftShoulder:
    """Left end set: mu(x) = 1 for x <= center, the Gaussian of Eq. (16) above.

    Attributes:
        name: linguistic value, e.g. ``"NVH"``.
        center: the point where the set saturates (normalised, dimensionless).
        sigma: width sigma > 0 of the Gaussian flank (normalised, dimensionless).
    """

    name: str
    center: float
    sigma: float
    type: ClassVar[str] = "gauss-left-shoulder"

    def __post_init__(self) -> None:
        _check_name("GaussLeftShoulder", self.name)
        _check_real("GaussLeftShoulder", self.name, "center", self.center)
        _check_sigma("GaussLeftShoulder", self.name, self.sigma)

    @property
    def location(self) -> float:
        """The parameter that locates the set: its saturation point c."""
        return float(self.center)

    def __call__(self, x: ArrayLike) -> NDArray[np.float64]:
        """Membership of ``x`` (any shape): 1 left of the centre, Eq. (16) right of it."""
        x = np.asarray(x, dtype=float)
        return np.where(x <= self.center, 1.0, _gauss(x, self.center, self.sigma))

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form, read back by :func:`set_from_dict`."""
        return {"name": self.name, "type": self.type, "center": float(self.center),
                "sigma": float(self.sigma)}


@dataclass(frozen=True)
class GaussRightShoulder:
    """Right end set: mu(x) = 1 for x >= center, the Gaussian of Eq. (16) below.

    Attributes:
        name: linguistic value, e.g. ``"PVH"``.
        center: the point where the set saturates (normalised, dimensionless).
        sigma: width sigma > 0 of the Gaussian flank (normalised, dimensionless).
    """

    name: str
    center: float
    sigma: float
    type: ClassVar[str] = "gauss-right-shoulder"

    def __post_init__(self) -> None:
        _check_name("GaussRightShoulder", self.name)
        _check_real("GaussRightShoulder", self.name, "center", self.center)
        _check_sigma("GaussRightShoulder", self.name, self.sigma)

    @property
    def location(self) -> float:
        """The parameter that locates the set: its saturation point c."""
        return float(self.center)

    def __call__(self, x: ArrayLike) -> NDArray[np.float64]:
        """Membership of ``x`` (any shape): Eq. (16) left of the centre, 1 right of it."""
        x = np.asarray(x, dtype=float)
        return np.where(x >= self.center, 1.0, _gauss(x, self.center, self.sigma))

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form, read back by :func:`set_from_dict`."""
        return {"name": self.name, "type": self.type, "center": float(self.center),
                "sigma": float(self.sigma)}


@dataclass(frozen=True)
class Sigmoid:
    """Sigmoid end set: mu(x) = 1 / (1 + exp(-a (x - c))).

    ``a > 0`` saturates to the right (a right end set), ``a < 0`` to the left.

    Attributes:
        name: linguistic value, e.g. ``"PVH"``.
        a: slope, nonzero (per normalised unit).
        c: inflection point, where mu = 0.5 (normalised, dimensionless).
    """

    name: str
    a: float
    c: float
    type: ClassVar[str] = "sigmoid"

    def __post_init__(self) -> None:
        _check_name("Sigmoid", self.name)
        _check_real("Sigmoid", self.name, "a", self.a)
        _check_real("Sigmoid", self.name, "c", self.c)
        if float(self.a) == 0.0:
            raise FuzzyError(f"Sigmoid {self.name!r}: a must be nonzero, got {self.a!r}")

    @property
    def location(self) -> float:
        """The parameter that locates the set: its inflection point c."""
        return float(self.c)

    def __call__(self, x: ArrayLike) -> NDArray[np.float64]:
        """Membership of ``x`` (any shape), written with tanh so that it never overflows."""
        reach = SIGMOID_REACH / abs(self.a)
        d = np.clip(np.asarray(x, dtype=float) - self.c, -reach, reach)
        return 0.5 + 0.5 * np.tanh(0.5 * self.a * d)

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form, read back by :func:`set_from_dict`."""
        return {"name": self.name, "type": self.type, "a": float(self.a), "c": float(self.c)}


MembershipSet = Gauss | GaussLeftShoulder | GaussRightShoulder | Sigmoid
"""Any of the four membership set types."""

SET_TYPES: dict[str, type[MembershipSet]] = {
    cls.type: cls for cls in (Gauss, GaussLeftShoulder, GaussRightShoulder, Sigmoid)
}
"""The set classes by their ``type`` string."""

_FIELDS: dict[str, tuple[str, ...]] = {
    "gauss": ("center", "sigma"),
    "gauss-left-shoulder": ("center", "sigma"),
    "gauss-right-shoulder": ("center", "sigma"),
    "sigmoid": ("a", "c"),
}


def set_from_dict(data: object, path: str = "set") -> MembershipSet:
    """Build a membership set from its :meth:`to_dict` form, validating every field.

    Args:
        data: a mapping ``{"name", "type", ...parameters}``.
        path: where ``data`` sits in a larger document, used in error messages.

    Returns:
        The set.

    Raises:
        FuzzyError: naming ``path`` and the field, for a wrong type, a missing or unknown
            key, or a bad value.
    """
    if not isinstance(data, Mapping):
        raise FuzzyError(f"{path}: expected a mapping, got {type(data).__name__}")
    kind = data.get("type")
    if kind not in SET_TYPES:
        raise FuzzyError(f"{path}.type: must be one of {sorted(SET_TYPES)}, got {kind!r}")
    params = _FIELDS[kind]
    allowed = {"name", "type", *params}
    unknown = sorted(str(k) for k in data if k not in allowed)
    if unknown:
        raise FuzzyError(f"{path}: unknown key(s) {unknown} for a {kind!r} set")
    for key in ("name", *params):
        if key not in data:
            raise FuzzyError(f"{path}.{key}: missing")
        value = data[key]
        if key != "name" and (isinstance(value, bool) or not isinstance(value, int | float)):
            raise FuzzyError(f"{path}.{key}: must be a number, got {value!r}")
    try:
        return SET_TYPES[kind](data["name"], *(float(data[key]) for key in params))
    except FuzzyError as exc:
        raise FuzzyError(f"{path}: {exc}") from None
