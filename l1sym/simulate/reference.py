"""The two systems a run is measured against: the L1 reference system and the desired response.

The **desired response** ``y_M`` (paper Eq. 2) is the design model without uncertainty and with ``u_a = 0``
(:func:`desired_response`, :func:`desired_output`); the sweep's and simulate's ``peak_deviation`` is
``max |y - y_M|``.

The **L1 reference system** is the closed loop the adaptive controller tracks, flown beside a run.

The reference system (Hovakimyan & Cao 2010, the non-adaptive closed loop of the L1 theory) is the true plant with
the estimate replaced by the uncertainty itself: the law's block driven by ``f(t, x_ref)`` instead of
``sigma_hat``::

    x_ref' = A_m x_ref + B_1 (K_r r + u_a,ref + f1(t, x_ref)) + B_2 f2(t, x_ref)
    xi'    = A_w xi + B_w f(t, x_ref),      u_a,ref = C_w xi + D_w f(t, x_ref),      f = [f1; f2]

with ``(A_w, B_w, C_w, D_w)`` the law's realisation from ``sigma_hat`` to ``u_a``
(:attr:`l1sym.step.builder.Controller.law`), the reference ``r`` sampled and held as the plant receives it, and
``x_ref(0) = x0``.  It is built from the plant's one expression (:attr:`l1sym.plant.true_plant.TruePlant.rhs` with
``v = u_a,ref``), so it is defined where that expression is the theory's plant: an LTI plant (matrices, or a
nonlinear form whose expressions are affine), the baseline in continuous time, ``Lambda = I`` constant, no input delay (:func:`reference_defined` says why not
otherwise).

It is integrated exactly (zero-order hold of the augmented LTI system) when it is affine in ``(x_ref, xi)`` with
constant coefficients -- the forcing then by Gauss-Legendre when it varies in t, as the simulator does -- and by RK4
with four times the simulator's substeps otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..design.expressions import is_affine
from ..plant.sampling import default_substeps, delayed_zoh, forcing_samples, integrator_step
from ..plant.signals import no_uncertainty
from ..plant.true_plant import TruePlant, true_plant
from ..step.builder import Controller
from ..zoh import zoh_matrices
from .affine import AffineLoop, AffineRunner, affine_chunk, affine_coefficients, kernel_available
from .loop import plant_jacobians_at
from .runner import CHUNK_VM, BufferedCall, chunk_function, run_chunks

__all__ = [
    "ReferenceRun",
    "reference_defined",
    "reference_response",
    "desired_step",
    "desired_response",
    "desired_output",
    "desired_stream",
    "desired_from_kept",
    "reference_from_kept",
    "kept_runner",
    "ChunkStream",
    "PairwiseSum",
]


def _recursion_runner(step: ca.Function, samples: int, kept: dict | None = None):
    """``(run, chunk)``: the affine kernel when the step is affine, else the step ``mapaccum``ed in CasADi's VM.
    ``kept`` (a dict) receives an affine step's :func:`kept_recursion` entries (``coefficients``, ``sizes``)."""
    form = affine_coefficients(step) if kernel_available() else None
    if form is not None:
        chunk = min(samples, affine_chunk(form.n_z))
        coefficients = form.evaluate()
        if kept is not None:
            kept.update(coefficients=coefficients, sizes=(form.n_z, form.n_r, form.n_row, form.n_f))
        return AffineRunner(form, coefficients, chunk), chunk
    chunk = min(samples, CHUNK_VM)
    return chunk_function(step, chunk, backend="vm"), chunk


def kept_runner(kept: dict, samples: int) -> tuple[AffineRunner, int]:
    """``(run, chunk)`` of an affine recursion from what :func:`_recursion_runner` put in ``kept`` (its kernel
    coefficients and sizes, as a cache keeps them): the runner it built, so a run gives its doubles."""
    n_z, n_r, n_row, n_f = (int(v) for v in kept["sizes"])
    chunk = min(samples, affine_chunk(n_z))
    return AffineRunner(AffineLoop(None, n_z, n_r, n_row, n_f), tuple(kept["coefficients"]), chunk), chunk


class ChunkStream:
    """A recursion of :func:`run_recursion` run beside another run: ``take(s, e)`` gives the rows of samples
    ``s .. e - 1`` (asked for in order, from 0), running its own chunks as needed -- the very chunks, inputs and
    padding of :func:`run_recursion`, so the rows are its doubles.  Memory: one chunk."""

    def __init__(self, step: ca.Function, z0, inputs, samples: int):
        self.run, self.chunk = _recursion_runner(step, samples)
        self.z = np.asarray(z0, dtype=float).reshape(-1, 1)
        self.inputs, self.samples = inputs, samples
        self.buffers = [np.zeros((rows_in, self.chunk)) for rows_in in self.run.input_rows]
        self.start, self.rows = 0, np.zeros((0, self.run.n_row))  # the rows held: samples start .. start + len

    def _next(self) -> None:
        s = self.start + self.rows.shape[0]
        e = min(s + self.chunk, self.samples)
        for buf, col in zip(self.buffers, self.inputs(s, e)):
            buf[:, : e - s] = col
            buf[:, e - s :] = col[:, -1:]
        z_end, out = self.run(self.z, *self.buffers)
        self.z = z_end.reshape(-1, 1).copy()
        self.start, self.rows = s, out[0, : e - s].copy()

    def take(self, s: int, e: int) -> np.ndarray:
        parts = []
        while s < e:
            if s >= self.start + self.rows.shape[0]:
                self._next()
            stop = min(e, self.start + self.rows.shape[0])
            parts.append(self.rows[s - self.start : stop - self.start])
            s = stop
        return parts[0] if len(parts) == 1 else np.concatenate(parts)


class PairwiseSum:
    """``numpy.sum`` of a contiguous float64 array of ``n`` values given a piece at a time (``add``), the same
    double: numpy's pairwise summation (blocks of at most 128 values, each summed with eight accumulators, halved
    at multiples of 8) reproduced on the block sums.  Memory: three numbers per block (``n / 64`` blocks at most)
    and the values of one unfinished block."""

    def __init__(self, n: int):
        self.n = n
        starts, lengths = np.zeros(1, dtype=np.int64), np.array([n], dtype=np.int64)
        while np.any(lengths > 128):  # numpy's halving, one level at a time, the order kept
            big = lengths > 128
            half = lengths // 2
            half -= half % 8
            left = np.where(big, half, lengths)
            pos = np.repeat(np.arange(lengths.size), 1 + big)
            second = np.zeros(pos.size, dtype=bool)
            second[1:] = pos[1:] == pos[:-1]
            starts = np.where(second, starts[pos] + left[pos], starts[pos])
            lengths = np.where(second, lengths[pos] - left[pos], left[pos])
        self.starts, self.lengths = starts, lengths
        self.ends = starts + lengths
        self.sums = np.zeros(lengths.size)
        self.pending, self.offset, self.next = np.zeros(0), 0, 0
        self.plain = 0.0  # the pieces' sums, for a total over fewer than n values (a run stopped early)
        self.count = 0

    @staticmethod
    def _block_sums(X: np.ndarray) -> np.ndarray:
        """numpy's pairwise_sum of each row of ``X`` (rows of at most 128 values)."""
        L = X.shape[1]
        if L < 8:
            res = np.zeros(X.shape[0])
            for i in range(L):
                res = res + X[:, i]
            return res
        r = X[:, :8].copy()
        full = L - L % 8
        for i in range(8, full, 8):
            r += X[:, i : i + 8]
        res = ((r[:, 0] + r[:, 1]) + (r[:, 2] + r[:, 3])) + ((r[:, 4] + r[:, 5]) + (r[:, 6] + r[:, 7]))
        for i in range(full, L):
            res = res + X[:, i]
        return res

    def add(self, values: np.ndarray) -> None:
        """The next values, in order (a ``(rows, m)`` piece counts row by row, as numpy reads it)."""
        v = np.ascontiguousarray(values, dtype=float).reshape(-1)
        self.plain += float(np.sum(v))
        self.count += v.size
        data = np.concatenate([self.pending, v]) if self.pending.size else v
        end = self.offset + data.size
        stop = int(np.searchsorted(self.ends, end, side="right"))  # the blocks complete now
        if stop > self.next:
            starts = self.starts[self.next : stop] - self.offset
            lengths = self.lengths[self.next : stop]
            for L in np.unique(lengths):
                pick = np.flatnonzero(lengths == L)
                self.sums[self.next + pick] = self._block_sums(data[starts[pick, None] + np.arange(L)])
            used = int(self.ends[stop - 1]) - self.offset
            self.next, self.offset, data = stop, self.offset + used, data[used:]
        self.pending = data.copy()

    def total(self) -> float:
        """``numpy.sum`` of the ``n`` values; of fewer (a run stopped early), the sum of the pieces' sums."""
        if self.count != self.n:
            return self.plain
        it = iter(self.sums.tolist())

        def tree(n: int) -> float:
            if n <= 128:
                return next(it)
            n2 = n // 2
            n2 -= n2 % 8
            return tree(n2) + tree(n - n2)

        return tree(self.n) if self.n else 0.0


def run_recursion(
    step: ca.Function | None, z0, inputs, samples: int, *, decimate: int = 1, on_chunk=None, kept: dict | None = None
) -> np.ndarray:
    """``z_{k+1}, row_k = step(z_k, t_k, r_k[, c_k])`` over ``samples``, run by the simulator's own runners (the
    affine kernel when the step is affine, else the step ``mapaccum``ed in CasADi's VM, chunk by chunk through
    :func:`l1sym.simulate.runner.run_chunks`), keeping every ``decimate``-th row (``decimate = 0``: none).

    ``inputs(s, e)`` gives the inputs of samples ``s .. e-1`` as arrays with a column per sample;
    ``on_chunk(s, rows)`` (rows ``(e - s) x row``) sees every chunk, kept or not.  ``kept``: with a ``step``, a
    dict that receives an affine step's kernel coefficients and sizes; without one (``step`` None), what such a
    dict received, run instead of a step (:func:`kept_runner`: the same doubles, no CasADi graph built).
    """
    run: AffineRunner | BufferedCall
    if step is None:
        assert kept is not None  # no step: the kept kernel's
        run, chunk = kept_runner(kept, samples)
    else:
        run, chunk = _recursion_runner(step, samples, kept)

    def watch(s, rows):
        if on_chunk is not None:
            on_chunk(s, rows[0])
        return False

    keep = decimate if decimate else samples
    _, rows, _ = run_chunks(run, np.asarray(z0, dtype=float), samples, inputs, chunk=chunk, decimate=keep, watch=watch)
    return rows[0] if decimate else rows[0][:0]


@dataclass(frozen=True)
class ReferenceRun:
    """The reference system at the kept samples of a run.

    Attributes
    ----------
    x_ref : (k, n) array
        Reference-system state at ``t_k``.
    u_ref : (k, m) array
        The reference system's total plant input ``-k_x x_ref + K_r r + u_a,ref`` (the twin of a run's ``u``).
    u_a_ref : (k, m) array
        The reference adaptive signal ``u_a,ref`` (the twin of ``u_a``).
    integrator : str
        ``exact-zoh`` or ``rk4``.
    """

    x_ref: np.ndarray
    u_ref: np.ndarray
    u_a_ref: np.ndarray
    integrator: str


def reference_defined(plant: TruePlant, controller: Controller) -> list[str]:
    """Why the reference system of the theory is not defined for this loop (empty: it is)."""
    unc = plant.uncertainty
    why = []
    if plant.nonlinear is not None and not plant.nonlinear.affine:
        why.append("the plant is nonlinear (its departure from the design model is not an f(t, x) of [uncertainty])")
    if plant.scheduled:
        why.append("the plant is scheduled (LTV); the theory's reference system is LTI")
    if controller.baseline != "continuous":
        why.append("controller.baseline is 'digital' (the theory's baseline acts in continuous time inside A_m)")
    if unc.Lambda_t is not None or not np.allclose(unc.Lambda, np.eye(plant.m), rtol=0.0, atol=0.0):
        why.append("uncertainty.input_gain is not the identity (the reference system here assumes Lambda = I)")
    if unc.actuator_t is not None:
        why.append("uncertainty.actuator_gain is not 1")
    if float(np.max(plant.tau)) > 0:
        why.append("uncertainty.input_delay is not zero")
    if plant.actuator is not None:
        why.append("an [actuator]: the theory's reference system has no actuator dynamics or limits")
    return why


def _reference_functions(plant: TruePlant, controller: Controller):
    """``zdot(t, z, r)``, ``row(t, z, r) -> [x; u; u_a]`` and the sizes of the reference system."""
    n, m = plant.n, plant.m
    blk = controller.law.block
    nw = blk.n_states
    t, z, r = ca.SX.sym("t"), ca.SX.sym("z", n + nw), ca.SX.sym("r", m)
    x, xi = z[:n], z[n:]
    f = ca.vertcat(plant.uncertainty.f1(t, x), plant.uncertainty.f2(t, x))
    u_a = ca.mtimes(ca.DM(blk.D), f) + (ca.mtimes(ca.DM(blk.C), xi) if nw else 0)
    xdot = plant.rhs(t, x, u_a, r, ca.DM.zeros(n), plant.theta0)
    xidot = ca.mtimes(ca.DM(blk.A), xi) + ca.mtimes(ca.DM(blk.B), f) if nw else ca.SX(0, 1)
    u = plant.command(t, x, u_a, r, plant.theta0)
    zdot = ca.Function("reference_rhs", [t, z, r], [ca.vertcat(xdot, xidot)], ["t", "z", "r"], ["zdot"])
    row = ca.Function("reference_row", [t, z, r], [ca.vertcat(x, u, u_a)], ["t", "z", "r"], ["row"])
    return zdot, row, n, m, nw


def reference_response(
    plant: TruePlant,
    controller: Controller,
    r_of,
    samples: int,
    *,
    x0=None,
    decimate: int = 1,
    stream: bool = False,
    keep: dict | None = None,
):
    """Fly the reference system of ``controller``'s law on ``plant`` (see the module docstring).

    Parameters
    ----------
    plant, controller
        The run's plant and controller (:func:`reference_defined` must hold).
    r_of : callable
        ``t -> (len(t), m)`` reference samples, held over each sample.
    samples : int
        Samples of the run (``t_k = k Ts``).
    x0 : (n,) array, optional
        Initial state (default: the plant's trim, zeros).
    decimate : int
        Keep every ``decimate``-th sample, as the run does.
    stream : bool
        Run nothing yet: return ``(ChunkStream, integrator)``, the reference system to be run beside a run, its
        rows ``[x_ref; u_ref; u_a,ref]`` of every sample (``ChunkStream``).
    keep : dict, optional
        Receives, for an exact-ZOH reference system with a constant forcing run by the affine kernel, what
        :func:`reference_from_kept` flies it from again (the kernel's coefficients, the initial state, the forcing:
        numbers only, as a cache keeps them); left empty otherwise.

    Returns
    -------
    ReferenceRun
    """
    why = reference_defined(plant, controller)
    if why:
        raise ValueError("the L1 reference system is not defined here: " + "; ".join(why))
    zdot, row, n, m, nw = _reference_functions(plant, controller)
    Ts = controller.Ts
    x0 = plant.trim if x0 is None else np.asarray(x0, dtype=float).reshape(-1)
    z = np.concatenate([x0, np.zeros(nw)])
    ts, zs, rs = ca.SX.sym("t"), ca.SX.sym("z", n + nw), ca.SX.sym("r", m)
    J = ca.jacobian(zdot(ts, zs, rs), ca.vertcat(zs, rs))
    affine = is_affine(zdot(ts, zs, rs), ca.vertcat(zs, rs), constant_in=ts)  # exactly: no step or floor of z, r
    c = ca.SX.sym("c", n + nw)
    if affine:
        Jn = np.asarray(ca.Function("J", [ts, zs, rs], [ca.densify(J)])(0.0, 0.0, 0.0), dtype=float)
        A_z, B_zr = Jn[:, : n + nw], Jn[:, n + nw :]
        Ad, Phi = zoh_matrices(A_z, Ts)
        g = ca.Function("g", [ts], [zdot(ts, ca.DM.zeros(n + nw), ca.DM.zeros(m))])
        varies = bool(ca.depends_on(g(ts), ts))
        z_next = ca.mtimes(ca.DM(Ad), zs) + ca.mtimes(ca.DM(Phi @ B_zr), rs) + c
        method = "exact-zoh"
    else:
        A0 = np.asarray(ca.Function("J", [ts, zs, rs], [ca.densify(J)])(0.0, z, 0.0), dtype=float)[:, : n + nw]
        wrapped = ca.Function(
            "reference_plant",
            [ts, zs, ca.SX.sym("v", m), rs, ca.SX.sym("d", n + nw), ca.SX.sym("theta", 0)],
            [zdot(ts, zs, rs)],
        )
        F = integrator_step(wrapped, substeps=4 * default_substeps(A0, Ts))
        z_next = F(zs, ts, Ts, rs, ca.DM.zeros(m), ca.DM.zeros(0))
        method = "rk4"
    step = ca.Function("reference_step", [zs, ts, rs, c], [z_next, row(ts, zs, rs)])
    c0 = Phi @ np.asarray(g(0.0)).reshape(-1) if affine and not varies else np.zeros(n + nw)

    def inputs(s, e):
        t = np.arange(s, e) * Ts
        r = np.asarray(r_of(t), dtype=float).reshape(e - s, m)
        cc = forcing_samples(A_z, g, t, Ts) if affine and varies else np.tile(c0, (e - s, 1))
        return [t.reshape(1, -1), r.T, cc.T]

    if stream:
        return ChunkStream(step, z, inputs, samples), method
    record: dict | None = {} if keep is not None and affine and not varies else None
    out = run_recursion(step, z, inputs, samples, decimate=decimate, kept=record)
    if keep is not None and record and "coefficients" in record:
        keep.update(record, z0=z, c0=c0, n=n, m=m, Ts=Ts, method=method)
    return ReferenceRun(out[:, :n], out[:, n : n + m], out[:, n + m :], method)


def reference_from_kept(kept: dict, r_of, samples: int, *, decimate: int = 1) -> ReferenceRun:
    """:func:`reference_response` flown from what its ``keep`` received (no plant, controller or CasADi graph):
    the same kernel, coefficients, inputs and chunks, so the same doubles."""
    n, m, Ts = int(kept["n"]), int(kept["m"]), float(kept["Ts"])
    c0 = np.asarray(kept["c0"], dtype=float)

    def inputs(s, e):
        t = np.arange(s, e) * Ts
        r = np.asarray(r_of(t), dtype=float).reshape(e - s, m)
        return [t.reshape(1, -1), r.T, np.tile(c0, (e - s, 1)).T]

    out = run_recursion(None, kept["z0"], inputs, samples, decimate=decimate, kept=kept)
    return ReferenceRun(out[:, :n], out[:, n : n + m], out[:, n + m :], str(kept["method"]))


# -- the desired response (paper Eq. 2) ---------------------------------------------------------------------


def desired_step(plant: TruePlant, Ts: float) -> tuple[ca.Function, np.ndarray, np.ndarray]:
    """One sample of the desired system ``x' = A_m x + B_1 K_r r`` (the design model with its continuous baseline):
    ``(step(x, t, r) -> (x_next, y), x_offset, y_offset)``.

    Exact ZOH for an affine design model, RK4 for a scheduled one.  For a nonlinear plant the design model is its
    Jacobian at the trim: the step runs on ``x - x*`` and ``y_M = y* + C (x - x*)`` (the offsets returned).
    """
    if plant.nonlinear is not None:
        step, _, _ = desired_step(true_plant(plant.design, no_uncertainty(plant.n, plant.m)), Ts)
        return step, plant.trim, plant.trim_output
    nominal = plant.design_response_plant()  # the design model with its continuous baseline, either way
    n, m = nominal.n, nominal.m
    xs, ts, rs = ca.SX.sym("x", n), ca.SX.sym("t"), ca.SX.sym("r", m)
    if nominal.affine:
        J = plant_jacobians_at(nominal, x=np.zeros(n))
        zd = delayed_zoh(J["A"], J["B_v"], J["B_r"], J["B_d"], Ts, 0.0)
        x_next = ca.mtimes(ca.DM(zd.Ad[0]), xs) + ca.mtimes(ca.DM(zd.Br[0]), rs) + ca.DM(zd.Phi[0] @ J["F"])
    else:
        F = integrator_step(nominal.rhs, substeps=default_substeps(plant_jacobians_at(nominal)["A"], Ts))
        x_next = F(xs, ts, Ts, rs, ca.DM.zeros(m), nominal.theta0)
    step = ca.Function("ym", [xs, ts, rs], [x_next, nominal.output(ts, xs)])
    return step, np.zeros(n), np.zeros(m)


def desired_stream(plant: TruePlant, r_of, samples: int, Ts: float, x0) -> tuple[ChunkStream, np.ndarray]:
    """``y_M`` of :func:`desired_output` to be run beside a run: ``(stream, y_offset)``, ``y_M`` of samples ``s ..
    e - 1`` being ``stream.take(s, e) + y_offset`` (the doubles of :func:`desired_output`)."""
    step, x_off, y_off = desired_step(plant, Ts)

    def inputs(s, e):
        t = np.arange(s, e) * Ts
        return [t.reshape(1, -1), np.asarray(r_of(t), dtype=float).T]

    return ChunkStream(step, np.asarray(x0, dtype=float) - x_off, inputs, samples), y_off


def _desired_run(
    plant: TruePlant | None, Ts: float, x0, command, samples: int, decimate: int, keep: dict | None = None
) -> np.ndarray:
    """``y_M`` of one start, chunk by chunk (:func:`desired_step`, :func:`run_recursion`); ``command(s, e)`` gives
    the command of samples ``s .. e-1`` as ``(e - s) x m``.  ``keep``: as :func:`desired_output`'s; with ``plant``
    None, a ``keep`` filled before, flown again (:func:`desired_from_kept`)."""

    def inputs(s, e):
        return [(np.arange(s, e) * Ts).reshape(1, -1), np.asarray(command(s, e), dtype=float).T]

    if plant is None:
        assert keep is not None  # desired_from_kept
        return run_recursion(None, keep["z0"], inputs, samples, decimate=decimate, kept=keep) + keep["y_off"]
    step, x_off, y_off = desired_step(plant, Ts)
    z0 = np.asarray(x0, dtype=float) - x_off
    record: dict | None = {} if keep is not None else None
    out = run_recursion(step, z0, inputs, samples, decimate=decimate, kept=record) + y_off
    if keep is not None and record and "coefficients" in record:
        keep.update(record, z0=z0, y_off=np.asarray(y_off, dtype=float), Ts=Ts)
    return out


def desired_response(plant: TruePlant, r: np.ndarray, Ts: float, x0: np.ndarray) -> np.ndarray:
    """``y_M`` at the samples (k x m), from ``r`` (k x m, the command: a nonlinear plant's deviation from its trim
    output), run in chunks (:func:`desired_step`, :func:`run_recursion`).

    :func:`l1sym.simulate.sweep.desired_response` is the same response of the same step, evaluated for many
    initial states in one CasADi call over the whole run (a sweep's ``[x0]`` grid); this one runs one start through
    the simulator's chunked runners.  They agree to rounding (the affine kernel's arithmetic against CasADi's VM)."""
    r = np.asarray(r, dtype=float)
    return _desired_run(plant, Ts, x0, lambda s, e: r[s:e], r.shape[0], 1)


def desired_output(
    plant: TruePlant, r_of, samples: int, Ts: float, x0, *, decimate: int = 1, keep: dict | None = None
) -> np.ndarray:
    """``y_M`` at every ``decimate``-th sample of a run of ``samples``, in chunks (a long run's reference is never
    held whole); ``r_of(t)`` gives the command (len(t) x m).  ``keep`` (a dict) receives, for a step the affine
    kernel runs, what :func:`desired_from_kept` flies it from again (numbers only, as a cache keeps them)."""
    return _desired_run(plant, Ts, x0, lambda s, e: r_of(np.arange(s, e) * Ts), samples, decimate, keep)


def desired_from_kept(kept: dict, r_of, samples: int, *, decimate: int = 1) -> np.ndarray:
    """:func:`desired_output` flown from what its ``keep`` received (no plant or CasADi graph): the same doubles."""
    Ts = float(kept["Ts"])
    return _desired_run(None, Ts, None, lambda s, e: r_of(np.arange(s, e) * Ts), samples, decimate, kept)
