"""The exact affine fast path: a sampled loop that is affine in its state, run by a small C kernel.

When the plant is affine with constant coefficients and crosses the sample by its exact (delayed) zero-order
hold, and the controller step is affine (the L1 step is: predictor, piecewise-constant adaptation, filters
and laws are linear), one sample of the loop Function of :mod:`l1sym.simulate.loop` is exactly::

    z_{k+1} = M z_k + N r_k + b (+ c_k on the plant's states),     row_k = C z_k + D r_k + e

:func:`affine_coefficients` reads ``M, N, b, C, D, e`` off that Function -- the one graph --: affine-ness is
decided on its expression graph, the coefficients are its values at unit vectors (a sweep's: symbolic Jacobians
in the run's data).  The recursion then runs in a C kernel (``affine_kernel.c``) in the loop's own coordinates:
both products are *block-sparse* -- blocks of four rows, only the columns where a block has a nonzero entry, four
entries per vector -- so the structure of the loop (plant, predictor, filters, delay line: a third of a
100-state loop's M is zero, a drawn delay uses 1 or 2 of the delay line's columns) costs nothing, and there is
one library per loop *shape*, cached; the coefficients and their patterns are arguments, so a changed design of
the same shape pays no compile.  The kernel keeps the rows of every K-th sample only, watches the plant's states
for divergence, or reduces a sweep's runs to their metrics as they go.

A sweep's runs each have their own plant (:func:`l1sym.simulate.loop.per_run_data`): the kernel steps every run
with its own coefficients and pattern, in groups whose data stay in L1; reduced to their metrics, the runs of one
pattern (a drawn delay's columns of the delay line) go four to a vector instead (the lanes kernel, each run's
numbers the same doubles).
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from ..design.expressions import is_affine
from ..tolerances import DIVERGED
from .cache import compiler, library

__all__ = ["AffineLoop", "AffineRunner", "affine_coefficients", "affine_chunk", "KERNEL", "kernel_available", "padding"]

#: The kernel's C source (``affine_kernel.c``, package data); its shape is defined above it per library.
KERNEL = (Path(__file__).with_name("affine_kernel.c")).read_text()
#: Runs advanced together by the kernel when each has its own coefficients (a sweep's batch): their coefficients
#: stay in L1 while the CPU overlaps their independent chains.
RUN_GROUP = 4
#: -O3 vectorises the block products; the AVX2 clone contracts into FMA.
KERNEL_FLAGS = ("-O3",)
#: Rows per block of the kernel's block-sparse products (one AVX2 register of doubles).
BLOCK = 4
#: Runs per vector of the lanes kernel (a sweep's metrics: runs of one pattern side by side, one AVX2 register).
LANES = 4
#: Per-run metrics of :meth:`AffineRunner.metrics`, in the kernel's layout (see ``affine_kernel.c``).
_METRICS = 6
#: Run-samples per kernel call of :meth:`AffineRunner.simulate` (at least the runner's chunk): its rows go straight
#: into the result, so a call is bounded only by its inputs (8 bytes a sample per reference entry) and by how long a
#: Ctrl-C waits (~2 ms).  At 8,192 samples a call, the calls' Python (the inputs of each, the ctypes call) cost 8.6
#: ns a sample of the seed run, 3.3 at 65,536 (measured).  A forced loop keeps its chunk: the quadrature of its
#: forcing (:func:`l1sym.plant.sampling.forcing_samples`) holds 64 bytes a sample per forced state.
SIMULATE_CALL = 1 << 16


def padding(n_z: int) -> int:
    """The loop state as the kernel holds it: ``n_z`` rounded up to whole blocks of :data:`BLOCK` rows."""
    return max(BLOCK, -(-n_z // BLOCK) * BLOCK)


def affine_chunk(n_z: int, batch: int = 1) -> int:
    """Samples per kernel call when the rows are kept: the chunk's rows for the whole batch within ~1 MB (in cache
    while they are copied out), 2,048 (one run) or 256 (a batch) to 16,384 samples."""
    floor = 2048 if batch <= 1 else 256
    return int(min(16384, max(floor, (1 << 20) // (8 * (padding(n_z) + 8) * max(1, batch)))))


def kernel_available() -> bool:
    """Whether the kernel can be built here (a C compiler on the PATH)."""
    return compiler() is not None


@dataclass(frozen=True)
class AffineLoop:
    """The affine form of a loop Function (:func:`affine_coefficients`).

    :meth:`evaluate` gives ``M, N, b, C, D, e`` (dense) for a run's data ``omega`` (none for a loop with its plant
    inside the graph).  ``n_z`` counts the dynamic state (without ``omega``), ``n_f`` the plant states the forcing
    input ``c`` adds to (0 without one), ``n_param`` the entries of ``omega``.  One of ``loop`` (a loop with its
    plant inside: evaluated numerically, once) and ``coefficients`` (``omega -> (M, N, b, C, D, e)``, symbolic in
    the run's data: a sweep's runs) is set.
    """

    loop: ca.Function | None
    n_z: int
    n_r: int
    n_row: int
    n_f: int
    n_param: int = 0
    coefficients: ca.Function | None = None

    def evaluate(self, omega: np.ndarray | None = None) -> tuple[np.ndarray, ...]:
        """``M, N, b, C, D, e`` for one run (``omega`` None or 1-D), or stacked over runs (leading axis) for
        ``(runs, n_param)``."""
        single = omega is None or np.ndim(omega) == 1
        omega = np.zeros((1, self.n_param)) if omega is None else np.atleast_2d(np.asarray(omega, dtype=float))
        out = self._columns() if self.coefficients is None else self.evaluator(omega.shape[0])(omega)
        return tuple(a[0] for a in out) if single else out

    def evaluator(self, runs: int) -> _Evaluator:
        """``omega (runs, n_param) -> (M, N, b, C, D, e)`` stacked over ``runs`` (:class:`_Evaluator`)."""
        assert self.coefficients is not None  # a form with run data has its coefficients Function
        return _Evaluator(self.coefficients, runs)

    def _columns(self) -> tuple[np.ndarray, ...]:
        """The coefficients read off the loop Function numerically: the map is affine (checked when the form was
        made), so its value at ``(z, r) = 0`` is ``(b, e)`` and its value at a unit vector minus that is a column
        of ``[M N; C D]`` -- one mapped evaluation of ``n_z + n_r + 1`` points.  The subtraction rounds a column
        by at most ``eps |b|``, the rounding the sum ``M z + b`` has anyway."""
        assert self.loop is not None  # a form without run data keeps its loop Function
        nz, m = self.n_z, self.n_r
        K = nz + m + 1
        unit = np.hstack([np.eye(nz + m), np.zeros((nz + m, 1))])
        extra = [np.zeros((self.n_f, K))] if self.n_f else []
        z_next, row = self.loop.map(K)(unit[:nz], np.zeros((1, K)), unit[nz:], *extra)
        out = np.vstack([np.asarray(z_next, dtype=float), np.asarray(row, dtype=float)])
        const = out[:, -1:]
        J = out[:, :-1] - const
        return tuple(a[None] for a in (J[:nz, :nz], J[:nz, nz:], const[:nz], J[nz:, :nz], J[nz:, nz:], const[nz:]))


class _Evaluator:
    """A coefficients Function mapped over ``runs`` once and called through its buffers: building the map at each
    call, and converting CasADi's dense results to numpy, took 8 s of a sweep of 300 runs with a 200-sample delay
    line (1.8 s so)."""

    def __init__(self, coefficients: ca.Function, runs: int):
        self.fun = coefficients.map(runs)
        self.runs, self.n_param = runs, coefficients.size1_in(0)
        self.buf, self._call = self.fun.buffer()
        self.arg = np.zeros((self.n_param, runs), order="F")
        self.res = [np.zeros(self.fun.size_out(i), order="F") for i in range(6)]
        # casadi's stubs ask for a byte count the binding takes from the memoryview, and an ndarray is a Buffer
        # to the type checker only from Python 3.12's typing on
        self.buf.set_arg(0, memoryview(self.arg.reshape(-1, order="F")))  # type: ignore[call-arg, arg-type]
        for i, a in enumerate(self.res):
            self.buf.set_res(i, memoryview(a.reshape(-1, order="F")))  # type: ignore[call-arg, arg-type]
        self.shapes = [coefficients.size_out(i) for i in range(6)]

    def __call__(self, omega: np.ndarray) -> tuple[np.ndarray, ...]:
        self.arg[...] = np.asarray(omega, dtype=float).reshape(self.runs, self.n_param).T
        self._call()
        # each output is [X_1 X_2 ..] (r x runs * c): per run (runs, r, c)
        return tuple(a.reshape(r, self.runs, c).transpose(1, 0, 2).copy() for a, (r, c) in zip(self.res, self.shapes))


def affine_coefficients(loop: ca.Function, n_param: int = 0) -> AffineLoop | None:
    """The affine form of ``loop(z, t, r[, c]) -> (z_next, row)``, or None when the loop is not affine in
    ``(z, r, c)`` with coefficients independent of ``t`` (the last ``n_param`` entries of ``z`` are the run's
    data: constant, carried along, and allowed in the coefficients).

    Whether it is affine is decided on the loop's expression graph (:func:`l1sym.design.expressions.is_affine`:
    structural, exact; a step, floor or sign of the loop's state -- a state-dependent uncertainty, a sensor's
    quantisation -- is not affine).
    For a loop with its plant inside the graph the coefficients are then evaluated numerically, once
    (:meth:`AffineLoop.evaluate`), not expanded as symbolic Jacobians, whose cost grows as the loop's size cubed
    (2.8 s at 196 loop states); with a run's data in ``z`` (a sweep) they are symbolic Jacobians, a Function of the
    data built once and evaluated per run (35 us a run for the seed case, where the numeric columns cost 13 loop
    evaluations a run: 7x more, measured).  With a forcing input ``c`` the loop must add it to the first
    ``len(c)`` entries of ``z_next`` and nowhere else (as :func:`l1sym.simulate.loop.loop_function` builds it, for
    a loop with its plant inside the graph); anything else is None.
    """
    n_all, m = loop.size1_in(0), loop.size1_in(2)
    nz = n_all - n_param
    z, w = ca.SX.sym("z", nz), ca.SX.sym("omega", n_param)
    t, r = ca.SX.sym("t"), ca.SX.sym("r", m)
    c = [ca.SX.sym("c", loop.size1_in(3))] if loop.n_in() == 4 else []
    z_next, row = loop(ca.vertcat(z, w), t, r, *c)
    out = ca.vertcat(z_next[:nz], row)
    var = ca.vertcat(z, r)
    if ca.depends_on(out, t) or not is_affine(out, ca.vertcat(var, *c)):
        return None
    n_f = int(c[0].numel()) if c else 0
    if c and (n_param or not _adds_forcing(loop, nz, m, n_f)):
        return None
    if not n_param:
        return AffineLoop(loop, nz, m, int(row.numel()), n_f)
    J = ca.jacobian(out, var)
    const = ca.substitute(out, var, ca.DM.zeros(var.numel()))
    blocks = [J[:nz, :nz], J[:nz, nz:], const[:nz], J[nz:, :nz], J[nz:, nz:], const[nz:]]
    fun = ca.Function(
        "affine_coefficients", [w], [ca.densify(b) for b in blocks], ["omega"], ["M", "N", "b", "C", "D", "e"]
    )
    return AffineLoop(None, nz, m, int(row.numel()), 0, n_param, fun)


def _adds_forcing(loop: ca.Function, nz: int, m: int, n_f: int) -> bool:
    """Whether the (affine) loop adds its input ``c`` to ``z_next[:n_f]`` and nowhere else: each unit ``c``, minus
    the value at zero, is that unit vector to rounding."""
    K = n_f + 1
    c = np.hstack([np.eye(n_f), np.zeros((n_f, 1))])
    z_next, row = loop.map(K)(np.zeros((nz, K)), np.zeros((1, K)), np.zeros((m, K)), c)
    out = np.vstack([np.asarray(z_next, dtype=float), np.asarray(row, dtype=float)])
    P = out[:, :-1] - out[:, -1:]
    expected = np.vstack([np.eye(n_f), np.zeros((out.shape[0] - n_f, n_f))])
    return bool(np.all(np.abs(P - expected) <= 8 * np.finfo(float).eps * (1.0 + np.abs(out[:, -1:]))))


#: Loops with more states than this would run in real Schur coordinates (``M = Q T Q^T``, T quasi-triangular:
#: half the products per sample, 1.7 against 2.7 us per sample at 100 loop states).  None: never by default.
#: Q is orthogonal, so the norm-wise error is the same, but the coordinates mix states of very different scale
#: (a delay line beside a law's fast states): on the two-input lateral case with the original law and a
#: fractional input delay (17 loop states) u_a came out 2.8e-8 (relative) from the graph's own loop, 3e-14 in
#: the original coordinates.  Accuracy first: ``schur=True`` forces it.
SCHUR_MIN: int | None = None


def _schur(M, N, b, C):
    """``(T, Q^T N, Q^T b, C Q, Q)`` of ``M = Q T Q^T``, per run when the coefficients are stacked."""
    from scipy.linalg import schur  # here: 0.25-0.6 s to import, paid only where it computes

    if M.ndim == 2:
        T, Q = schur(M, output="real")
        return T, Q.T @ N, Q.T @ b.reshape(-1), C @ Q, Q
    parts = [_schur(*(a[i] for a in (M, N, b, C))) for i in range(M.shape[0])]
    return tuple(np.stack([p[k] for p in parts]) for k in range(5))


def _pack(aug: np.ndarray, blocks: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``aug`` (runs, rows, columns of w) in the kernel's block-sparse layout: ``(ptr (runs, blocks + 1), col, val)``.

    Rows are taken in blocks of :data:`BLOCK` (``aug`` is padded with zero rows to ``blocks`` of them); a block
    keeps the columns where one of its rows is not zero, in column order, each as :data:`BLOCK` doubles; ``ptr``
    holds, per run and block, the offset of its first entry (runs one after the other).
    """
    runs, rows, width = aug.shape
    padded = np.zeros((runs, blocks * BLOCK, width))
    padded[:, :rows] = aug
    per_block = padded.reshape(runs, blocks, BLOCK, width)
    mask = np.any(per_block != 0, axis=2)  # (runs, blocks, columns)
    flat = np.concatenate([[0], np.cumsum(mask.sum(axis=2).ravel())]).astype(np.int64)
    ptr = flat[np.arange(runs)[:, None] * blocks + np.arange(blocks + 1)[None, :]]
    r_i, b_i, c_i = np.nonzero(mask)  # run-major, then block, then column: the order of ``flat``
    val = np.ascontiguousarray(per_block[r_i, b_i, :, c_i])  # (entries, BLOCK)
    return np.ascontiguousarray(ptr), c_i.astype(np.int32), val


def _pack_lanes(state: np.ndarray, rows: np.ndarray, blocks: int, row_blocks: int):
    """Runs of one pattern in groups of :data:`LANES` for the lanes kernel (``l1sym_affine_lanes``).

    ``state`` (runs, n_z, width) and ``rows`` (runs, rows, width) are each run's ``[M N b]`` and ``[C D e]``.  Runs
    whose block-sparse patterns (:func:`_pack`'s: the columns each block of :data:`BLOCK` rows keeps) are the same,
    in both, are grouped, four to a group in run order; a pattern's last group is filled up with its last run
    (computed again, its copies ignored).  Returns ``(lane_run (groups * 4,), first_lane (runs,), state, rows)``,
    each of the two packed as ``(ptr (groups, blocks + 1), col, val (entries, BLOCK rows, LANES runs))``: every
    group's entries in :func:`_pack`'s order (block, then column), so each run's products add the same terms in the
    same order as the kernel's own."""
    runs = state.shape[0]

    def blocked(aug, nb):
        padded = np.zeros((runs, nb * BLOCK, aug.shape[2]))
        padded[:, : aug.shape[1]] = aug
        per_block = padded.reshape(runs, nb, BLOCK, aug.shape[2])
        return per_block, np.any(per_block != 0, axis=2)  # (runs, blocks, columns)

    s_blocks, s_mask = blocked(state, blocks)
    r_blocks, r_mask = blocked(rows, row_blocks)
    key = np.concatenate([s_mask.reshape(runs, -1), r_mask.reshape(runs, -1)], axis=1)
    _, pattern = np.unique(key, axis=0, return_inverse=True)
    pattern = np.asarray(pattern).reshape(-1)
    lanes = []
    for p in range(int(pattern.max()) + 1 if runs else 0):
        members = np.flatnonzero(pattern == p)
        fill = -len(members) % LANES
        lanes.append(np.concatenate([members, np.full(fill, members[-1])]))
    lane_run = np.concatenate(lanes).astype(np.int64) if lanes else np.zeros(0, dtype=np.int64)
    first_lane = np.zeros(runs, dtype=np.int64)
    first_lane[lane_run[::-1]] = np.arange(lane_run.size)[::-1]  # each run's first lane
    heads = lane_run[::LANES]  # a run of each group: the group's pattern

    def pack(per_block, mask):
        nb = per_block.shape[1]
        g_mask = mask[heads]  # (groups, blocks, columns)
        flat = np.concatenate([[0], np.cumsum(g_mask.sum(axis=2).ravel())]).astype(np.int64)
        G = heads.size
        ptr = flat[np.arange(G)[:, None] * nb + np.arange(nb + 1)[None, :]]
        g_i, b_i, c_i = np.nonzero(g_mask)
        members = lane_run.reshape(G, LANES)[g_i]  # (entries, lanes)
        val = per_block[members, b_i[:, None], :, c_i[:, None]]  # (entries, lanes, BLOCK)
        return np.ascontiguousarray(ptr), c_i.astype(np.int32), np.ascontiguousarray(val.transpose(0, 2, 1))

    return lane_run, first_lane, pack(s_blocks, s_mask), pack(r_blocks, r_mask)


class AffineRunner:
    """The C kernel over ``chunk`` samples of ``batch`` runs of an affine loop (:class:`AffineLoop`).

    The coefficients -- one run's ``M, N, b, C, D, e``, shared by the batch, or stacked per run -- are given at
    construction or by :meth:`load` (a sweep loads each batch's into the same runner).  Three ways to run:

    * ``run(z0, t, r[, c], out=)`` -> ``(z_end, rows)``: one chunk, every row of every sample (the calling
      convention of :class:`l1sym.simulate.runner.BufferedCall`, for :func:`l1sym.simulate.runner.run_chunks`);
    * :meth:`simulate`: a whole run, the rows of every ``decimate``-th sample only, stopped where a plant state
      diverges;
    * :meth:`metrics`: a sweep's runs reduced to their metrics as they go, no rows kept.

    ``rows`` selects which of the loop's rows the kernel computes (default all, in order); ``n_x`` is the number of
    plant states (the leading entries of ``z``) watched for divergence.  ``schur=True`` runs the loop in real Schur
    coordinates (fewer products, less componentwise accuracy: see :data:`SCHUR_MIN`); by default it runs in the
    loop's own coordinates.
    """

    #: ``run(..., out=)`` writes a chunk's rows into the caller's buffer (:func:`l1sym.simulate.runner.run_chunks`)
    writes_into = True

    def __init__(
        self,
        form: AffineLoop,
        coefficients: tuple[np.ndarray, ...] | None,
        chunk: int,
        *,
        batch: int = 1,
        stats: dict | None = None,
        schur: bool | None = None,
        rows=None,
        n_x: int = 0,
        lanes: bool = False,
    ):
        self.form, self.chunk, self.batch = form, int(chunk), int(batch)
        self.lanes = bool(lanes)
        self.rows = np.arange(form.n_row) if rows is None else np.asarray(rows, dtype=int).reshape(-1)
        self.n_row = int(self.rows.size)
        self.n_x = int(n_x)
        self.input_rows = [1, form.n_r] + ([form.n_f] if form.n_f else [])
        self.schur = (
            (SCHUR_MIN is not None and form.n_z > SCHUR_MIN and form.n_f == 0) if schur is None else bool(schur)
        )
        self._nzp = padding(form.n_z)
        self._width = self._nzp + form.n_r + 1  # w = [z; r; 1]
        self._w = np.zeros((self.batch, 2, self._width))  # two w per run, read and written in turn by the kernel
        self._w[:, :, -1] = 1.0
        shape = {
            "NZP": self._nzp,
            "NZ": form.n_z,
            "NR": form.n_r,
            "NF": max(form.n_f, 1),
            "NROW": self.n_row,
            "GROUP": RUN_GROUP,
        }
        source = "".join(f"#define {k} {v}\n" for k, v in shape.items()) + KERNEL
        name = f"l1sym_affine_{self._nzp}_{form.n_r}_{form.n_f}_{self.n_row}"
        with library(name, source, flags=KERNEL_FLAGS, stats=stats) as path:
            self._lib = ctypes.CDLL(str(path))
        fn = self._lib.l1sym_affine
        lng, dbl = ctypes.c_long, ctypes.c_double
        p_l, p_i, p_d = ctypes.POINTER(ctypes.c_long), ctypes.POINTER(ctypes.c_int), ctypes.POINTER(ctypes.c_double)
        argtypes: list[Any] = (  # ctypes types of several kinds (the list's type is their join: object)
            [lng] * 5 + [p_l, p_i, p_d] * 2 + [p_d] * 3 + [p_l, lng, dbl, p_d, lng, lng, p_d, lng, p_d, p_d, lng]
        )
        fn.argtypes = argtypes
        fn.restype = None
        lanes_fn = self._lib.l1sym_affine_lanes
        lanes_args: list[Any] = (
            [lng] * 4 + [p_l, p_i, p_d] * 2 + [p_d, p_d, p_l, lng, dbl, p_d, lng, p_l, p_d, p_d, lng]
        )
        lanes_fn.argtypes = lanes_args
        lanes_fn.restype = None
        self._fn, self._lanes_fn, self._pd, self._pl, self._pi = fn, lanes_fn, p_d, p_l, p_i
        self._w_ptr = self._ptr(self._w)
        self._lanes: tuple | None = None
        if coefficients is not None:
            self.load(coefficients)

    def load(self, coefficients: tuple[np.ndarray, ...]) -> None:
        """Set ``M, N, b, C, D, e``: 2-D (one set for the batch) or with a leading axis of ``batch`` runs."""
        form, nz, nzp = self.form, self.form.n_z, self._nzp
        M, N, b, C, D, e = (np.asarray(a, dtype=float) for a in coefficients)
        self.per_run = M.ndim == 3
        if self.per_run and M.shape[0] != self.batch:
            raise ValueError(f"{M.shape[0]} runs' coefficients for a batch of {self.batch}")
        self._Q = None
        if self.schur:
            M, N, b, C, self._Q = _schur(M, N, b, C)
        runs = M.shape[0] if self.per_run else 1
        width = self._width
        state = np.zeros((runs, nz, width))  # [M N b] against w = [z; r; 1]
        state[:, :, :nz] = M.reshape(runs, nz, nz)
        state[:, :, nzp : nzp + form.n_r] = N.reshape(runs, nz, form.n_r)
        state[:, :, -1] = b.reshape(runs, nz)
        rows = np.zeros((runs, form.n_row, width))  # [C D e] against w
        rows[:, :, :nz] = C.reshape(runs, form.n_row, nz)
        rows[:, :, nzp : nzp + form.n_r] = D.reshape(runs, form.n_row, form.n_r)
        rows[:, :, -1] = e.reshape(runs, form.n_row)
        self._state = _pack(state, nzp // BLOCK)
        self._rowmat = _pack(rows[:, self.rows], -(-self.n_row // BLOCK))
        # the kernel's coefficient arguments, made once (a ctypes cast costs microseconds, per call)
        self._coef_ptrs = tuple(
            self._ptr(a, kind)
            for pack in (self._state, self._rowmat)
            for a, kind in zip(pack, (self._pl, self._pi, None))
        )
        self._lanes = None  # each run its own coefficients, for metrics: the lanes kernel's packing too
        if self.lanes and self.per_run and not self.schur:
            self._lanes = _pack_lanes(state, rows[:, self.rows], nzp // BLOCK, -(-self.n_row // BLOCK))

    @property
    def bytes_per_sample(self) -> int:
        """Coefficient bytes the kernel reads per sample and run (the packed values and their columns of both
        products): what bounds a large loop's speed once they no longer fit the CPU's L1 cache."""
        runs = self.batch if self.per_run else 1
        total = sum(v.nbytes + c.nbytes for _, c, v in (self._state, self._rowmat))
        return int(total // runs)

    def _ptr(self, a, kind=None):
        if a is None or not isinstance(a, np.ndarray):  # None, or already a ctypes pointer
            return a
        return a.ctypes.data_as(kind or self._pd)

    def _to_kernel(self, z: np.ndarray) -> np.ndarray:
        """(batch, n_z) loop states in the kernel's coordinates."""
        if self._Q is None:
            return z
        return np.einsum("...ji,...j->...i", self._Q, z) if self.per_run else z @ self._Q

    def _from_kernel(self, zeta: np.ndarray) -> np.ndarray:
        if self._Q is None:
            return zeta
        return np.einsum("...ij,...j->...i", self._Q, zeta) if self.per_run else zeta @ self._Q.T

    def _set_state(self, z0) -> None:
        nz = self.form.n_z
        self._w[:, 0, :nz] = self._to_kernel(np.asarray(z0, dtype=float).reshape(nz, self.batch).T)

    def _state_out(self) -> np.ndarray:
        return self._from_kernel(self._w[:, 0, : self.form.n_z]).T.copy()

    def _call(self, K, k0, R, F, bad, *, nx=0, bound=np.inf, out=None, every=1, kept=0, metrics=None, last=-1):
        """One kernel call over samples ``k0 .. k0 + K - 1`` (``R``, ``F``: their rows, sample-major; ``bad`` and
        ``out`` arrays or their ctypes pointers)."""
        ym, ym_run, r_out, met = metrics if metrics is not None else (None, 0, None, None)
        self._fn(
            K,
            self.batch,
            int(self.per_run),
            k0,
            last,
            *self._coef_ptrs,
            self._ptr(R),
            self._ptr(F),
            self._w_ptr,
            self._ptr(bad, self._pl),
            nx,
            bound,
            self._ptr(out),
            every,
            kept,
            self._ptr(ym),
            ym_run,
            self._ptr(r_out),
            self._ptr(met),
            self.n_row // 2,
        )

    def _inputs(self, K: int, r, c) -> tuple[np.ndarray, np.ndarray | None]:
        R = np.ascontiguousarray(np.asarray(r, dtype=float).reshape(self.form.n_r, -1)[:, :K].T)
        F = None if c is None else np.ascontiguousarray(np.asarray(c, dtype=float).reshape(self.form.n_f, -1)[:, :K].T)
        if self.schur and F is not None:
            raise ValueError("a forced loop runs in its own coordinates (schur=False)")
        return R, F

    def __call__(
        self,
        z0: np.ndarray,
        t: np.ndarray,
        r: np.ndarray,
        c: np.ndarray | None = None,
        *,
        out: np.ndarray | None = None,
    ):
        """``(z_end, rows)`` of one chunk, every row of every sample; ``out`` (C-contiguous ``(batch, chunk,
        n_row)``) receives the rows in place of a new array (a single run's result buffer: no copy)."""
        K = self.chunk
        self._set_state(z0)
        R, F = self._inputs(K, r, c)
        rows = np.empty((self.batch, K, self.n_row)) if out is None else out
        self._call(K, 0, R, F, np.full(self.batch, -1, dtype=np.int64), out=rows, every=1, kept=K)
        return self._state_out(), rows

    def simulate(self, z0, samples: int, inputs, *, decimate: int = 1, watch: bool = True):
        """A whole run (``batch`` runs side by side): ``(z_end, rows, bad)``.

        ``inputs(s, e)`` gives ``[t, r(, c)]`` of samples ``s .. e - 1`` as columns (a kernel call at a time: at
        least the chunk, and :data:`SIMULATE_CALL` run-samples unforced; ``t`` may be None: the kernel does not read
        it); ``rows`` is (batch, kept samples, n_row) with the rows of samples ``0, K, 2K, ...``; with ``watch`` a
        run stops at the first sample where a plant state leaves :data:`l1sym.tolerances.DIVERGED` or is not finite
        (that sample's row is kept, the later ones are NaN) and ``bad`` holds that sample per run (-1: none).
        """
        kept = -(-samples // decimate)
        rows = np.empty((self.batch, kept, self.n_row))
        bad = np.full(self.batch, -1, dtype=np.int64)
        self._set_state(z0)
        step = self.chunk if self.form.n_f else max(self.chunk, SIMULATE_CALL // self.batch)
        nx = self.n_x if watch else 0
        rows_ptr, bad_ptr = self._ptr(rows), self._ptr(bad, self._pl)
        for s in range(0, samples, step):
            e = min(s + step, samples)
            cols = inputs(s, e)
            R, F = self._inputs(e - s, cols[1], cols[2] if len(cols) > 2 else None)
            self._call(e - s, s, R, F, bad_ptr, nx=nx, bound=DIVERGED, out=rows_ptr, every=decimate, kept=kept)
            if np.all(bad >= 0):
                break
        for j in np.flatnonzero(bad >= 0):
            rows[j, bad[j] // decimate + 1 :] = np.nan
        return self._state_out(), rows, bad

    def metrics(
        self, z0, r: np.ndarray, y_M: np.ndarray, r_out: np.ndarray, Ts: float, dev_limit=None, *, lanes: bool = True
    ) -> dict[str, np.ndarray]:
        """A sweep's batch reduced to its metrics in the kernel (the runner built with ``rows`` = y then u_a).

        ``r`` (samples, n_r) the reference, ``y_M`` the desired response (samples, m), shared, or (batch, samples,
        m) one per run; ``r_out`` (samples, m) what ``y`` tracks.  Returns per run (batch,) arrays: ``peak``
        (max |y - y_M|), ``iae`` (sum |y - y_M| Ts), ``max_u_a``, ``final`` (max |r_out - y| at the last sample)
        and ``bad`` (the first diverged sample, -1 for none); the sums and peaks run over the samples before the
        divergence, as :func:`l1sym.simulate.batch.metrics` does on the rows.  ``dev_limit`` (batch,): a run whose
        ``|y - y_M|`` exceeds its entry (> 0) has diverged there too (:func:`l1sym.simulate.batch.diverged_at`).

        In a runner made with ``lanes=True`` (a sweep's), runs with their own coefficients go through the lanes
        kernel (``l1sym_affine_lanes``: the runs of one pattern four to a vector, 1.6-1.9x faster on the seed sweep,
        measured), each run's numbers the same doubles as the kernel's own (``lanes=False`` here: that kernel;
        tests/test_affine.py).
        """
        self._set_state(z0)  # each run's own start (an [x0] grid): without it the kernel ran from the last state
        samples, m = r_out.shape
        y_M = np.ascontiguousarray(y_M, dtype=float)
        ym_run = samples * m if y_M.ndim == 3 else 0
        r_out = np.ascontiguousarray(r_out, dtype=float)
        met = np.zeros((self.batch, _METRICS))
        if dev_limit is not None:
            met[: len(dev_limit), 5] = np.nan_to_num(np.asarray(dev_limit, dtype=float), nan=0.0, posinf=0.0)
        bad = np.full(self.batch, -1, dtype=np.int64)
        R = np.ascontiguousarray(r, dtype=float).reshape(samples, self.form.n_r)
        # calls of ~10^6 run-samples: a Ctrl-C waits for one call at most (a fraction of a second)
        step = max(64, (1 << 20) // max(1, self.batch) // 64 * 64)
        if lanes and self._lanes is not None and self.n_row == 2 * m:  # each run its own coefficients
            met, bad = self._metrics_lanes(z0, R, y_M, ym_run, r_out, met, samples, step)
            samples = 0
        for s in range(0, samples, step):
            e = min(s + step, samples)
            self._call(
                e - s,
                s,
                R[s:e],
                None,
                bad,
                nx=self.n_x,
                bound=DIVERGED,
                metrics=(y_M, ym_run, r_out, met),
                last=samples - 1,
            )
            if np.all(bad >= 0):
                break
        return {
            "peak": met[:, 0],
            "iae": (met[:, 1] + met[:, 2]) * Ts,
            "max_u_a": met[:, 3],
            "final": met[:, 4],
            "bad": bad,
        }

    def _metrics_lanes(self, z0, R, y_M, ym_run, r_out, met, samples: int, step: int):
        """:meth:`metrics` by the lanes kernel (``l1sym_affine_lanes``: runs of one pattern four to a vector, each
        run's numbers the same doubles as the kernel's own): per run ``(met, bad)``."""
        assert self._lanes is not None  # packed by load() (a runner made with lanes=True)
        lane_run, first_lane, (ptr, col, val), (rptr, rcol, rval) = self._lanes
        G = lane_run.size // LANES
        nz, nw = self.form.n_z, self._width
        zw = np.zeros((G, 2, nw, LANES))
        zw[:, :, -1, :] = 1.0
        z = np.asarray(z0, dtype=float).reshape(nz, self.batch)[:, lane_run]  # (n_z, lanes)
        zw[:, 0, :nz, :] = z.reshape(nz, G, LANES).transpose(1, 0, 2)
        lane_met = np.ascontiguousarray(met[lane_run])
        lane_bad = np.full(lane_run.size, -1, dtype=np.int64)
        for s in range(0, samples, step):
            e = min(s + step, samples)
            self._lanes_fn(
                e - s,
                G,
                s,
                samples - 1,
                self._ptr(ptr, self._pl),
                self._ptr(col, self._pi),
                self._ptr(val),
                self._ptr(rptr, self._pl),
                self._ptr(rcol, self._pi),
                self._ptr(rval),
                self._ptr(R[s:e]),
                self._ptr(zw),
                self._ptr(lane_bad, self._pl),
                self.n_x,
                DIVERGED,
                self._ptr(y_M),
                ym_run,
                self._ptr(lane_run, self._pl),
                self._ptr(r_out),
                self._ptr(lane_met),
                self.n_row // 2,
            )
            if np.all(lane_bad >= 0):
                break
        return lane_met[first_lane], lane_bad[first_lane]
