"""The batched Pinocchio pass: :meth:`flexarm.arm.Arm.terms` of many rows at once.

The closed loop's right-hand side of N runs (:class:`flexarm.loop.ClosedLoop`) and the
output samples of every run (:func:`flexarm.loop.sample`) read M, C q̇ + g, J and the
kinematics of many states through one :class:`TermsPass`; Pinocchio stays their only
source, row by row.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from flexarm.arm import Arm, ArmTerms

_LOCAL_WORLD_ALIGNED = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

#: Rows of :class:`TermsPass`'s own Pinocchio data for the samples of one arm
#: (:meth:`TermsPass.blocks` takes more rows than that block by block).
TERMS_BLOCK = 64


class TermsPass:
    """:meth:`Arm.terms` of many rows at once, row i by ``arms[i]`` with its own Data.

    The same Pinocchio pass as :meth:`Arm.terms` (``computeAllTerms``, then the frame's
    Jacobian), one row after the other: Pinocchio stays the only source of M, C q̇, J and
    the kinematics, and row i never depends on the others. What the per-row loop does is
    the minimum, since it runs in every right-hand side (:mod:`flexarm.loop`;
    docs/performance.md has the numbers):

    * every row has its own ``pin.Data`` (``model.createData()``), so its M, C q̇ + g and
      the frame's placement stay in Pinocchio's memory until the loop ends, where they
      are read through numpy views made once (``data.M``, ``data.nle`` and
      ``data.oMf[frame].translation`` alias that memory) and stacked once per quantity
      (below), instead of three conversions and copies per row;
    * ``getFrameJacobian`` updates ``data.oMf[frame]`` itself (``oMi[parent] *
      placement``, the arithmetic of ``updateFramePlacement``; a test holds the positions
      equal to :meth:`Arm.terms`'s), so the placement costs no call of its own;
    * the rows' arrays are stacked by :func:`gather`, one ``bytearray`` join of their
      memory (a copy, the same bits as ``np.array`` of the list, ~4× cheaper on
      arrays of a few numbers); CRBA's M (column-major in Pinocchio) is read through
      its transpose, whose memory is in row order, and mirrored from that side;
    * Pinocchio reads each row's (q, q̇) through views made once into two buffers of the
      pass, filled by one copy per call, instead of two views made per row.

    The arms must have the same n and the same task rows (the runs of one batch: an arm
    in the x-z plane and one in the x-y plane have the same m but not the same rows); the
    same arm may appear in many rows (each row still gets its own Data).

    Args:
        arms: one arm per row.

    Raises:
        ValueError: no arm, or arms of different n or task rows.
    """

    def __init__(self, arms: Sequence[Arm]) -> None:
        if not arms:
            raise ValueError("TermsPass needs at least one arm")
        arm0 = arms[0]
        if any(arm.model.nv != arm0.model.nv or arm.task.rows != arm0.task.rows
               for arm in arms):
            raise ValueError("TermsPass: the arms differ in n or in their task rows")
        self._pins = [(arm.model, arm.model.createData(), arm.frame_id) for arm in arms]
        # numpy views of each row's Pinocchio memory (they alias it: no copy per row);
        # M through its transpose where that is in row order (gather joins row-order
        # memory): then the stacked matrices are Mᵀ, whose lower triangle is CRBA's upper
        M0 = self._pins[0][1].M
        self._transposed = bool(M0.T.flags.c_contiguous and not M0.flags.c_contiguous)
        self._M = [data.M.T if self._transposed else data.M for _, data, _ in self._pins]
        self._h = [data.nle for _, data, _ in self._pins]
        self._p = [data.oMf[frame].translation for _, data, frame in self._pins]
        self._buffers(arm0.model.nv)
        rows = np.array(arm0.task.rows)
        # the task rows as a slice where they are contiguous (the planar arm's x, y)
        first = int(rows[0]) if rows.size else 0
        self._rows: slice | np.ndarray = (
            slice(first, first + rows.size)
            if rows.size and np.array_equal(rows, np.arange(first, first + rows.size)) else rows)

    def _buffers(self, n: int) -> None:
        """The rows' (q, q̇) buffers and their row views, made once (see :meth:`__call__`)."""
        self._q, self._dq = np.empty((len(self._pins), n)), np.empty((len(self._pins), n))
        self._q_rows, self._dq_rows = list(self._q), list(self._dq)

    @classmethod
    def of_arm(cls, arm: Arm, rows: int = TERMS_BLOCK) -> TermsPass:
        """A pass of ``rows`` rows (at least one) of one arm: the output samples of a run.

        :meth:`blocks` takes any number of rows through it.
        """
        return cls([arm] * max(1, rows))

    def __len__(self) -> int:
        """The number of rows."""
        return len(self._pins)

    def subset(self, keep: Sequence[bool]) -> TermsPass:
        """The pass of the rows where ``keep`` is true, with their Data (none made anew)."""
        out = copy.copy(self)
        for name in ("_pins", "_M", "_h", "_p"):
            setattr(out, name, [v for v, k in zip(getattr(self, name), keep, strict=True) if k])
        out._buffers(self._q.shape[1])
        return out

    def __call__(self, q: np.ndarray, dq: np.ndarray) -> ArmTerms:
        """The terms of rows 0..N−1 at (q[i], q̇[i]), N = len(q) <= len(self).

        Args:
            q: link positions [rad], (N, n).
            dq: link velocities [rad/s], (N, n).

        Returns:
            ArmTerms whose arrays have a leading axis of N: M (N, n, n), h (N, n),
            J (N, m, n), position (N, m), velocity (N, m); nothing aliases Pinocchio's data.
        """
        if len(q) == 1:
            return self._one(q, dq)
        jacobians: list[np.ndarray] = []
        stored: tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]] = ([], [], [])
        self._pass(q, dq, jacobians, stored)
        return self._terms(dq, jacobians, stored)

    def _one(self, q: np.ndarray, dq: np.ndarray) -> ArmTerms:
        """:meth:`__call__` of one row (a single run's right-hand side).

        The same calls and arithmetic without the stacking: the same bits (tested).
        """
        model, data, frame = self._pins[0]
        pin.computeAllTerms(model, data, q[0], dq[0])
        J = pin.getFrameJacobian(model, data, frame, _LOCAL_WORLD_ALIGNED).reshape(6, -1)
        J = J[self._rows][None]
        M = np.array(data.M, order="C")[None]  # row order, as the stacked pass's
        n = M.shape[1]
        for i in range(1, n):  # CRBA's upper triangle mirrored, as _terms does
            M[:, i, :i] = M[:, :i, i]
        position = data.oMf[frame].translation[self._rows].copy()[None]
        velocity = J[:, :, 0] * dq[:, None, 0]
        for k in range(1, n):
            velocity = velocity + J[:, :, k] * dq[:, None, k]
        return ArmTerms(M, data.nle.copy()[None], J, position, velocity)

    def _pass(self, q: np.ndarray, dq: np.ndarray, jacobians: list[np.ndarray],
              stored: tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]],
              kinematics: bool = False) -> None:
        """Pinocchio at rows 0..N−1 (N <= len(self)), its results appended.

        Each row's frame Jacobian goes to ``jacobians``; copies of the N rows' M (as
        stored, see ``_transposed``), C q̇ + g and frame position, one array each, to
        ``stored``. With ``kinematics``, Pinocchio's ``computeJointJacobians`` in place of
        ``computeAllTerms`` (the forward kinematics and joint Jacobians of its forward
        pass: the same bits of J and the placement, tested; ``computeFrameJacobian`` is
        cheaper but rounds otherwise on a 6-joint arm), and only the positions are stored.
        """
        count, n = q.shape
        frame = _LOCAL_WORLD_ALIGNED
        full = count == len(self._pins)
        # Pinocchio reads row i from views made once into two buffers, filled here by one
        # copy each: iterating over q itself makes two views per row
        self._q[:count], self._dq[:count] = q, dq
        pins = self._pins if full else self._pins[:count]
        q_rows = self._q_rows if full else self._q_rows[:count]
        dq_rows = self._dq_rows if full else self._dq_rows[:count]
        keep, jacobian = jacobians.append, pin.getFrameJacobian
        if kinematics:
            joints = pin.computeJointJacobians
            for (model, data, fid), qi in zip(pins, q_rows, strict=True):
                joints(model, data, qi)
                keep(jacobian(model, data, fid, frame))
            stored[2].append(gather(self._p if full else self._p[:count], (3,)))
            return
        compute = pin.computeAllTerms
        for (model, data, fid), qi, dqi in zip(pins, q_rows, dq_rows, strict=True):
            compute(model, data, qi, dqi)
            keep(jacobian(model, data, fid, frame))
        for out, views, shape in zip(stored, (self._M, self._h, self._p),
                                     ((n, n), (n,), (3,)), strict=True):
            out.append(gather(views if full else views[:count], shape))

    def _terms(self, dq: np.ndarray, jacobians: list[np.ndarray],
               stored: tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]]) -> ArmTerms:
        """The :class:`ArmTerms` of the rows :meth:`_pass` went through, at velocities dq.

        M and h are NaN where the pass was kinematic (nothing stored for them).
        """
        n = dq.shape[1]
        if not stored[0]:
            stored = ([np.full((dq.shape[0], n, n), np.nan)], [np.full(dq.shape, np.nan)],
                      stored[2])
        M, h, p = (parts[0] if len(parts) == 1 else np.concatenate(parts) for parts in stored)
        # (a single joint's Jacobian comes back 1-D: (6,) rows gathered as (6, 1))
        J6 = gather(jacobians, (6, n))
        # CRBA fills the upper triangle: mirror it (as Arm.terms does); read transposed,
        # it is the lower triangle of each stacked Mᵀ, mirrored onto the upper one (the
        # symmetric result is M)
        for i in range(1, n):
            if self._transposed:
                M[:, :i, i] = M[:, i, :i]
            else:
                M[:, i, :i] = M[:, :i, i]
        position = p[:, self._rows]
        J = J6[:, self._rows]
        # J q̇ entry by entry in a fixed order, so that a row does not depend on the others
        velocity = J[:, :, 0] * dq[:, None, 0]
        for k in range(1, n):
            velocity = velocity + J[:, :, k] * dq[:, None, k]
        return ArmTerms(M, h, J, position, velocity)

    def blocks(self, q: np.ndarray, dq: np.ndarray, kinematics: bool = False) -> ArmTerms:
        """:meth:`__call__` for any number of rows, Pinocchio ``len(self)`` rows at a time.

        For a pass whose rows are all one arm (the output samples of a run): row i of
        the result is at (q[i], q̇[i]), whichever block it falls in. Each block's M, h and
        position are copied out of Pinocchio's memory before the next block overwrites it;
        the Jacobians (new arrays) and the arithmetic on the rows are done once, for all.

        Args:
            q: link positions [rad], (N, n).
            dq: link velocities [rad/s], (N, n).
            kinematics: only J, position and velocity (M and h are NaN), by Pinocchio's
                kinematics alone (a half to a quarter of the full pass's cost:
                docs/performance.md, fifth pass).
        """
        size = len(self._pins)
        jacobians: list[np.ndarray] = []
        stored: tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]] = ([], [], [])
        for k in range(0, max(len(q), 1), size):  # (no rows: one empty pass)
            self._pass(q[k : k + size], dq[k : k + size], jacobians, stored, kinematics)
        return self._terms(dq, jacobians, stored)


def gather(views: Sequence[np.ndarray], shape: tuple[int, ...]) -> np.ndarray:
    """``np.array(views).reshape(len(views), *shape)`` for arrays of one type and size.

    By one ``bytearray`` join of their memory where they are float64 (the first is
    checked, not every one: the callers' views are of Pinocchio's memory, float64
    throughout) and in row order (C-contiguous): the same bytes as ``np.array`` in about a
    quarter of its time on arrays of a few numbers (``np.array`` inspects every element as
    a sequence); a test holds both equal. Arrays not in row order go through ``np.array``
    (the join refuses them: numpy exports only row-order memory as bytes).
    """
    if views and views[0].dtype == np.float64:
        try:
            # ndarrays export the buffer protocol, which numpy's stubs do not declare
            joined = bytearray().join(views)  # type: ignore[arg-type]
            return np.frombuffer(joined, dtype=np.float64).reshape(len(views), *shape)
        except (TypeError, ValueError, BufferError):
            pass
    return np.array(views, dtype=np.float64).reshape(len(views), *shape)
