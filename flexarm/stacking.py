"""Many runs as the rows of one array: components stacked per row, rows grouped by kind.

The closed loop (:mod:`flexarm.loop`) evaluates N runs at once. A component whose
methods are element-wise (a joint model, the reference model, a controller's law) serves
all of its rows as one object whose quantities are stacked per row (:func:`stacked_fields`,
:func:`stack_fields`); rows whose components differ in anything else are grouped
(:func:`law_groups`, :func:`fixed_fields`, :func:`same_trajectory`). A law is held to
this once per run, before integration (:func:`check_stacking`).
"""

from __future__ import annotations

import copy
import dataclasses
import warnings
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Any

import numpy as np

from flexarm.controllers.base import (
    Controller,
    InstantController,
    Observation,
    law_at,
    stack_observations,
)
from flexarm.errors import ControllerError
from flexarm.parameters import parameters


def stack_fields(components: Sequence[Any]) -> Any:
    """One dataclass whose quantities (:func:`stacked_fields`) are stacked per run, (N, k).

    The joint models, reference models and controllers of a loop's rows (equal in their
    other fields: :func:`flexarm.loop.batch_key`, :func:`law_groups`); their element-wise
    methods then evaluate all rows at once. A field given as a scalar in some rows and as
    k values in others is broadcast to k values (the joint models', element-wise; the
    controllers of one call have the same shapes, :func:`law_groups`).
    """
    first = components[0]
    out = copy.copy(first)
    for name in stacked_fields(first):
        values = [np.asarray(getattr(c, name), dtype=float) for c in components]
        value = np.array(np.broadcast_arrays(*values) if len({v.shape for v in values}) > 1
                         else values)
        object.__setattr__(out, name, value[:, None] if value.ndim == 1 else value)
    return out


def stacked_fields(component: Any) -> tuple[str, ...]:
    """The fields of a dataclass that :func:`stack_fields` stacks: its quantities.

    A declared parameter of kind ``"number"`` or ``"numbers"`` whose default is a float
    (:mod:`flexarm.parameters`: a quantity with a unit, whatever type it is given as),
    and an undeclared field that holds floats (a float, a float array, a tuple of floats:
    what a component derives from its parameters). Never a flag, a string, a parameter
    whose default is an int (a count, an order), an int field, a table or an object.
    """
    declared = parameters(type(component))
    out = []
    for f in dataclasses.fields(component):
        value, p = getattr(component, f.name), declared.get(f.name)
        quantity = (_floats(value) if p is None else
                    p.kind in ("number", "numbers") and _floats(p.default) and _numeric(value))
        if quantity:
            out.append(f.name)
    return tuple(out)


def law_groups(controllers: Sequence[Controller]) -> list[tuple[Controller, slice | np.ndarray]]:
    """The rows' controllers as (controller, its rows) with one :meth:`Controller.law` each.

    Rows whose controllers are of one class and the same but for the values of their
    float quantities (:func:`stacked_fields`, of the same shapes) share one call, on their
    controllers' :func:`stack_fields`; every other field and attribute must be equal, or
    the same object where it does not take part in equality (a bound arm). An
    :class:`~flexarm.controllers.base.InstantController` is never stacked: it shares a
    call only with rows of the same object, which it evaluates row by row. A group of one
    object (one row, or rows of the very same controller) is that controller, unstacked.
    """
    groups: list[list[int]] = []
    for i, c in enumerate(controllers):
        for rows in groups:
            if _same_kind(controllers[rows[0]], c):
                rows.append(i)
                break
        else:
            groups.append([i])
    out: list[tuple[Controller, slice | np.ndarray]] = []
    for rows in groups:
        first = controllers[rows[0]]
        if len(rows) == 1:
            out.append((first, slice(rows[0], rows[0] + 1)))
        elif all(controllers[r] is first for r in rows):  # one object: nothing to stack
            out.append((first, np.array(rows)))
        else:
            out.append((stack_fields([controllers[r] for r in rows]), np.array(rows)))
    return out


def _same_kind(a: Controller, b: Controller) -> bool:
    """Whether two controllers can share one stacked call of their law (:func:`law_groups`).

    Their float quantities have the same shapes (a scalar and k values are evaluated
    apart: a law may reduce over them), and every other attribute is equal: the other
    fields (by identity where they do not take part in equality) and what ``bind`` set
    outside the fields.
    """
    if a is b:
        return True
    if (type(a) is not type(b) or isinstance(a, InstantController)
            or not dataclasses.is_dataclass(a)):
        return False
    stacked = set(stacked_fields(a))
    if stacked != set(stacked_fields(b)):
        return False
    fields = {f.name: f for f in dataclasses.fields(a)}
    for name in set(vars(a)) | set(vars(b)):
        x, y = getattr(a, name, None), getattr(b, name, None)
        if name in stacked:
            if np.shape(x) != np.shape(y):
                return False
        elif not (x is y or ((name not in fields or fields[name].compare) and _equal(x, y))):
            return False
    return True


def check_stacking(controller: Controller, obs: Observation, z: np.ndarray) -> None:
    """Hold a law on stacked rows to its contract once, before integration.

    Two rows that differ in their instant (copies of ``obs`` with every state, term and
    signal nudged by one step and by two, off the start's zeros) and, for a dataclass, in
    the law's quantities (a copy with each :func:`stacked_fields` value × 1.01, or 1e-3
    where it is 0), evaluated stacked as a batch would (:func:`stack_fields`), must give
    each row what its own law gives alone, bit for bit: what makes a run in a batch the
    same run alone (docs/controllers.md, "A law on stacked rows"). Inputs the law cannot
    take alone (it raises there, e.g. a nudged quantity out of its range) are not judged:
    the check retries with the law's own quantities, then passes. An
    :class:`~flexarm.controllers.base.InstantController` is its own rows: not checked.

    Raises:
        ControllerError: naming the law and what differs, or what the stacked call raised
            where every row alone did not.
    """
    if isinstance(controller, InstantController):
        return
    rows = [_nudged(obs, 1.0), _nudged(obs, 2.0)]  # off the start's zeros (rest, no error)
    z = np.asarray(z)
    zs = np.array([z * 1.01 + 1e-3, z * 1.02 + 2e-3]).reshape(2, -1)
    tried: list[Controller] = (
        [_nudged_quantities(controller)] if dataclasses.is_dataclass(controller) else [])
    for other in [*tried, controller]:
        try:
            with _quiet():
                alone = [law_at(law, row, zz) for law, row, zz in
                         ((controller, rows[0], zs[0]), (other, rows[1], zs[1]))]
            break
        except Exception:  # noqa: BLE001 - not judged: the law cannot take these inputs alone
            continue
    else:
        return  # the nudged instant is outside what the law takes alone: nothing to judge
    both_rows = stack_observations(rows)
    stacked = controller if other is controller else stack_fields([controller, other])
    who = f"controller {controller.name!r} ({type(controller).__qualname__})"
    rule = ("row i of a law's results must depend on row i alone, its quantities broadcast "
            "against the rows when stacked, and its sums run in the same order for any "
            "number of rows (element-wise products or np.einsum, not a BLAS matrix product "
            "such as @ or np.dot across rows); docs/controllers.md, \"A law on stacked "
            "rows\"; or write it for one instant (InstantController)")
    try:
        with _quiet():
            both = stacked.law(both_rows, zs)
    except Exception as exc:
        raise ControllerError(f"{who}: its law on two stacked rows raised "
                              f"{type(exc).__name__}: {exc}; {rule}") from exc
    for k, what in enumerate(("torque", "state derivative", "logs")):
        for r in (0, 1):
            if not np.array_equal(np.asarray(both[k])[r], alone[r][k], equal_nan=True):
                raise ControllerError(f"{who}: on two stacked rows its law's {what} of row "
                                      f"{r} is not what that row gives alone; {rule}")


def _nudged(obs: Observation, k: float) -> Observation:
    """``obs`` with every state, link term and signal moved by k small steps (M symmetric)."""
    a = obs.arm
    arm = dataclasses.replace(a, M=a.M * (1 + 1e-3 * k), h=a.h + 1e-3 * k,
                              J=a.J * (1 + 1e-3 * k), position=a.position + 1e-3 * k,
                              velocity=a.velocity - 1e-3 * k)
    return dataclasses.replace(
        obs, t=obs.t + 0.1 * k, q=obs.q + 0.01 * k, dq=obs.dq + 0.01 * k,
        qm=obs.qm - 0.01 * k, dqm=obs.dqm - 0.01 * k, arm=arm,
        y_ref=obs.y_ref * (1 + 1e-3 * k) + 1e-3 * k,
        dy_ref=obs.dy_ref * (1 + 1e-3 * k) + 1e-3 * k, p_d=obs.p_d + 1e-3 * k,
        v_d=obs.v_d - 1e-3 * k)


def _nudged_quantities(controller: Controller) -> Controller:
    """A copy of ``controller`` with each stacked quantity × 1.01 (1e-3 where it is 0)."""
    other = copy.copy(controller)
    for name in stacked_fields(controller):
        value = np.asarray(getattr(controller, name), float)
        object.__setattr__(other, name, np.where(value == 0.0, 1e-3, value * 1.01))
    return other


@contextmanager
def _quiet() -> Iterator[None]:
    """No floating-point warnings (the check's synthetic inputs may leave a law's range)."""
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        yield


def _equal(x: Any, y: Any) -> bool:
    """Equality of two field values, arrays entry by entry; False where it cannot tell."""
    if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
        return bool(np.array_equal(x, y))
    try:
        return bool(x == y)
    except Exception:  # noqa: BLE001 - e.g. a table of arrays ("truth value ambiguous")
        return False


def fixed_fields(component: Any) -> tuple[Any, ...]:
    """The class and the fields of a dataclass that do not stack (rows must agree on them)."""
    stacked = stacked_fields(component)
    return (type(component),) + tuple(
        (f.name, getattr(component, f.name)) for f in dataclasses.fields(component)
        if f.name not in stacked)


def _numeric(value: Any) -> bool:
    """A number, an array of numbers, or a tuple of numbers (not a flag)."""
    if isinstance(value, tuple):
        return bool(value) and all(_number(v) for v in value)
    if isinstance(value, np.ndarray):
        return value.dtype.kind in "iuf"
    return _number(value)


def _number(value: Any) -> bool:
    return not isinstance(value, bool | np.bool_) and isinstance(
        value, int | float | np.floating | np.integer)


def _floats(value: Any) -> bool:
    """A float, a float array, or a tuple of floats."""
    if isinstance(value, tuple):
        return bool(value) and all(isinstance(v, float | np.floating) for v in value)
    if isinstance(value, np.ndarray):
        return value.dtype.kind == "f"
    return isinstance(value, float | np.floating)


def same_trajectory(a: Any, b: Any) -> bool:
    """The same object, or equal dataclasses (arrays compared entry by entry)."""
    if a is b:
        return True
    if type(a) is not type(b) or not dataclasses.is_dataclass(a):
        return False
    for f in dataclasses.fields(a):
        if f.compare:
            x, y = getattr(a, f.name), getattr(b, f.name)
            if not _equal(x, y):
                return False
    return True
