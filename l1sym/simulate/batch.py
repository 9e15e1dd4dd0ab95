"""A sweep's work, batch by batch: what a worker process (or the sweep's own process) runs.

:mod:`l1sym.simulate.sweep` builds, once per (grid point, law), a :class:`Kit` -- the loop Function, or its affine
form, the plant's Jacobians, the desired response and the reference -- and cuts the draws into tasks that carry
that kit and a share of the draws.  :func:`run_task` runs one task: each batch of draws gets its plant data
(:func:`l1sym.simulate.loop.run_data`: the exact ZOH of every draw at once), then

* an affine loop without trajectories: the C kernel reduces every run to its metrics as it goes
  (:meth:`l1sym.simulate.affine.AffineRunner.metrics`), no rows kept;
* an affine loop with trajectories (``decimate``): the kernel's rows of x, u_a and y, then :func:`metrics`;
* any other loop (RK4 for a scheduled or state-dependent plant): the loop Function ``mapaccum``\\ ed over the
  batch (compiled when allowed), then :func:`metrics`.

A run's numbers depend on its draw only, never on the batch it is in or on the executor: each run has its own
coefficients and its own pattern in the kernel, and the batch's runs never mix.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from ..threads import single_blas
from ..tolerances import DIVERGED_REL, UNIT_CIRCLE_TOL
from .affine import AffineLoop, AffineRunner
from .external import ExternalRunner
from .loop import LoopPlan, row_layout, run_data
from .metrics import diverged_index
from .runner import CHUNK, CHUNK_VM, chunk_function, run_chunks

__all__ = ["Kit", "run_task", "metrics", "run_scale", "diverged_at", "BATCH_BYTES", "MAX_BATCH", "KERNEL_BATCH"]

#: Rows of x and u_a of one batch are kept in memory for the metrics: at most this many bytes.
BATCH_BYTES = 256 * 1024**2
#: Runs side by side in one compiled call (a map over the batch); larger batches measured no faster.
MAX_BATCH = 64
#: Runs per kernel call when the kernel reduces them to metrics (no rows kept): their coefficients and plant data
#: (~1 kB a run for the seed case) are the only memory; larger batches amortise the per-batch Python.
KERNEL_BATCH = 1024


@dataclass(frozen=True)
class Kit:
    """What every task of one (grid point, law) shares, built once by the sweep and shipped to the workers.

    Attributes
    ----------
    plan : LoopPlan
    jacobians : casadi.Function
        The true plant's Jacobians (:meth:`l1sym.plant.true_plant.TruePlant.jacobians`): each draw's plant data.
    form : AffineLoop or None
        The loop's affine form, when the C kernel runs it; else None and ``loop`` runs.
    loop : casadi.Function or None
        The loop Function (``per_run``) for the CasADi path.
    n, m, n_q : plant states, inputs, controller states
    Ts : float
    r : (samples, m) reference samples (then a noisy sensor's samples, the loop's ``r`` input: (samples, m + n));
        r_out : (samples, m) what y tracks (``r`` plus the trim output)
    y_M : (samples, m) desired response shared by the runs, or None: each task carries its starts' own (an
        ``[x0]`` grid: ``y_M`` starts x samples x m and ``y_M_of``, each run's start among them)
    z0 : (n + n_q [+ sensor],) the plant's, the controller's (and a sensor's) initial state shared by the runs, or
        None (as ``y_M``)
    jit : compile the CasADi path;  decimate : keep x, u_a every ``decimate``-th sample (None: metrics only)
    batch : runs per batch asked for by the spec (None: the default)
    external : ``external(batch) -> ExternalStep`` (picklable: ``--sil``'s generated C, built in the worker), or
        None; with it ``loop`` is the plant's alone (``external=True``), ``n_q = 0`` and ``z0`` holds x only
    trim, p_of_t : the plant's trim and ``t -> p`` (scheduled), for the external step
    lti : AffineLoop or None
        The closed loop's affine form (the law's own graph, also with ``--sil``) whose one-sample transition matrix
        gives each run's ``spectral_radius`` and ``stable``; None when the loop is not LTI (no verdict).
    key : the kit's identity among the tasks a process runs (the sweep gives each kit its own): a process keeps what
        it builds for one kit's batches -- the mapped Jacobians and coefficients, the kernel's runner -- for its next
        task of the same kit (:func:`_kept`); "" keeps nothing.
    """

    plan: LoopPlan
    jacobians: ca.Function
    form: AffineLoop | None
    loop: ca.Function | None
    n: int
    m: int
    n_q: int
    Ts: float
    r: np.ndarray
    r_out: np.ndarray
    y_M: np.ndarray | None
    z0: np.ndarray | None
    jit: bool
    decimate: int | None
    batch: int | None
    external: Any = None
    trim: np.ndarray | None = None
    p_of_t: ca.Function | None = None
    lti: AffineLoop | None = None
    key: str = ""

    @property
    def samples(self) -> int:
        return int(self.r.shape[0])

    def batch_size(self, runs: int) -> int:
        """Runs per batch: :data:`KERNEL_BATCH` for the kernel's metrics, else :data:`MAX_BATCH`, at most the spec's
        ``batch`` and what :data:`BATCH_BYTES` of rows (or coefficients) allows."""
        n, m, k = self.n, self.m, self.samples
        if self.form is not None and not self.decimate:
            per_run = 8 * 4 * (self.form.n_z + self.form.n_row + 1) * (self.form.n_z + self.form.n_r + 1)
            B = min(KERNEL_BATCH, BATCH_BYTES // max(1, per_run))
        else:
            B = min(MAX_BATCH, BATCH_BYTES // max(1, (2 * n + 2 * m) * k * 8))
        return int(max(1, min(runs, B, self.batch or B)))


def run_scale(y_model: np.ndarray, r: np.ndarray) -> float:
    """A run's own scale: the largest ``|y_M|`` or ``|r|`` over its samples and outputs (0 for a run that
    neither moves nor is commanded)."""
    vals = np.concatenate([np.abs(np.ravel(y_model)), np.abs(np.ravel(r))])
    vals = vals[np.isfinite(vals)]
    return float(vals.max()) if vals.size else 0.0


def diverged_at(x: np.ndarray, dev: np.ndarray, y_model: np.ndarray, r: np.ndarray) -> int | None:
    """First sample at which a run diverged: a state beyond :data:`l1sym.tolerances.DIVERGED` or not finite, or
    ``|y - y_M|`` beyond :data:`l1sym.tolerances.DIVERGED_REL` times the run's scale (:func:`run_scale`; a run
    of scale 0 by the state bound alone).  ``x`` (k, n), ``dev`` = y - y_M (k, m)."""
    k_abs = diverged_index(x.T)
    scale = run_scale(y_model, r)
    k_rel = None
    if scale > 0:
        over = ~(np.abs(dev) <= DIVERGED_REL * scale).all(axis=1)
        k_rel = int(np.argmax(over)) if over.any() else None
    ks = [k for k in (k_abs, k_rel) if k is not None]
    return min(ks) if ks else None


def metrics(
    x: np.ndarray, u: np.ndarray, y: np.ndarray, r: np.ndarray, y_model: np.ndarray, Ts: float
) -> list[dict[str, Any]]:
    """Per-run metrics from one batch's rows: ``x`` (B, k, n), ``u`` (B, k, m) = u_a, ``y`` (B, k, m); ``r`` (k, m)
    what y tracks; ``y_model`` (k, m) shared, or (B, k, m) one per run.  (The kernel's own reduction,
    :meth:`l1sym.simulate.affine.AffineRunner.metrics`, gives the same numbers without the rows.)"""
    y_model = np.broadcast_to(y_model[None] if y_model.ndim == 2 else y_model, y.shape)
    dev = y - y_model
    err = r[None] - y
    out = []
    for b in range(x.shape[0]):
        k_bad = diverged_at(x[b], dev[b], y_model[b], r)
        sl = slice(0, k_bad) if k_bad is not None else slice(None)
        d, e, ub = dev[b, sl], err[b, sl], u[b, sl]
        out.append(
            {
                "peak_deviation": float(np.max(np.abs(d))) if d.size else float("nan"),
                "iae_deviation": float(np.sum(np.abs(d)) * Ts),
                # a diverged run has no final error: its last sample before the bound is not where it settles
                "final_error": float(np.max(np.abs(e[-1]))) if e.shape[0] and k_bad is None else None,
                "max_u_a": float(np.max(np.abs(ub))) if ub.size else float("nan"),
                "diverged": k_bad is not None,
                "diverged_at_s": k_bad * Ts if k_bad is not None else None,
            }
        )
    return out


def _verdicts(records: list[dict[str, Any]], M: np.ndarray | None) -> None:
    """Each run's ``spectral_radius`` and ``stable`` (``< 1 - UNIT_CIRCLE_TOL``) from its one-sample transition
    matrix ``M`` (runs, n_z, n_z; one shared by every run when its first axis is 1), or None for both when the loop
    is not LTI.  The eigenvalues of the whole stack in one call (a loop over the runs cost 17 % of a 1000-draw seed
    sweep)."""
    rho: list[float | None]
    if M is None or not records:
        rho = [None] * len(records)
    else:
        M = np.asarray(M, dtype=float)
        radii = np.max(np.abs(np.linalg.eigvals(M[: len(records)])), axis=-1, initial=0.0) if M.shape[-1] else None
        rho = (
            [0.0] * len(records)
            if radii is None
            else [float(radii[min(j, radii.size - 1)]) for j in range(len(records))]
        )
    for rec, r in zip(records, rho):
        rec["spectral_radius"] = r
        rec["stable"] = None if r is None else bool(r < 1.0 - UNIT_CIRCLE_TOL)


def _kernel_records(met: dict[str, np.ndarray], Ts: float) -> list[dict[str, Any]]:
    """The kernel's per-run arrays as :func:`metrics` records (the same keys, None and NaN where it has them)."""
    out = []
    for j in range(met["bad"].size):
        bad = int(met["bad"][j])
        ran = bad != 0
        out.append(
            {
                "peak_deviation": float(met["peak"][j]) if ran else float("nan"),
                "iae_deviation": float(met["iae"][j]),
                "final_error": float(met["final"][j]) if bad < 0 else None,
                "max_u_a": float(met["max_u_a"][j]) if ran else float("nan"),
                "diverged": bad >= 0,
                "diverged_at_s": bad * Ts if bad >= 0 else None,
            }
        )
    return out


#: What a process keeps of the kit it ran last, per thread (a runner's buffers are its own): its mapped Functions
#: and runners, by (kit key, what, batch size); a task of another kit starts afresh (a large loop's runner holds up
#: to BATCH_BYTES of coefficients).  Building them per task took ~10 % of a 1,000-draw task
#: of the seed sweep (the two maps of CasADi Functions, the kernel's library loaded, its buffers), once per task in
#: a worker, where every task brings its kit anew.
_KEPT = threading.local()
#: Entries kept per thread (the kit's batch sizes: its tasks' sizes and their last batches).
KEPT_ENTRIES = 12


def _kept(kit: Kit, what: str, b: int, make, *args, **kwargs):
    """``make(*args, **kwargs)``, kept for the process's next task of the same kit (:data:`_KEPT`; none without
    ``kit.key``)."""
    if not kit.key:
        return make(*args, **kwargs)
    cache = getattr(_KEPT, "entries", None)
    if cache is None or getattr(_KEPT, "kit", None) != kit.key:  # one kit's at a time (a large loop's runner is big)
        cache = _KEPT.entries = OrderedDict()
        _KEPT.kit = kit.key
    key = (kit.key, what, b)
    if key in cache:
        cache.move_to_end(key)
        return cache[key]
    value = cache[key] = make(*args, **kwargs)
    while len(cache) > KEPT_ENTRIES:
        cache.popitem(last=False)
    return value


def run_task(task: dict[str, Any]) -> dict[str, Any]:
    """Every draw of one task -- a kit, a share of its draws (``theta``: draws x (parameters + 1), the delay last)
    and, when the kit has none, each run's ``z0`` and the ``y_M`` of its start (``y_M_of``) -- in batches, with one BLAS thread (a top-level
    function: it runs in any worker)."""
    with single_blas():
        return _run_task(task)


def _run_task(task: dict[str, Any]) -> dict[str, Any]:
    kit: Kit = task["kit"]
    theta = np.asarray(task["theta"], dtype=float)
    N, k, n, m, Ts = theta.shape[0], kit.samples, kit.n, kit.m, kit.Ts
    B = kit.batch_size(N)
    lay = row_layout(n, m)
    y_rows, u_rows = np.arange(lay["y"].start, lay["y"].stop), np.arange(lay["u_a"].start, lay["u_a"].stop)
    keep = np.r_[np.arange(n + m), y_rows]  # x, u_a, y (the rows of the non-kernel paths)
    t = np.arange(k) * Ts
    runners: dict[int, Any] = {}
    records, traj = [], []
    faults = 0
    for s0 in range(0, N, B):
        sel = theta[s0 : s0 + B]
        b = sel.shape[0]
        exact = kit.plan.integrator == "exact-zoh"  # the Jacobians mapped over the batch (the exact ZOH's only)
        mapped = _kept(kit, "jacobians", b, kit.jacobians.map, b) if exact else None
        omega = run_data(
            kit.jacobians, n, m, kit.plan, sel[:, :-1], sel[:, -1], Ts, n_x=kit.jacobians.size1_in(1), mapped=mapped
        )
        # each run's start and desired response: the kit's, shared, or the task's own (an [x0] grid)
        head = np.tile(kit.z0, (b, 1)) if kit.z0 is not None else np.asarray(task["z0"])[s0 : s0 + b]
        z0 = np.hstack([head, np.zeros((b, kit.plan.lags * m))]).T  # (n_z, b)
        if kit.y_M is not None:
            y_M = kit.y_M
        elif "y_M_of" in task:  # one per start, each run's start given
            y_M = np.asarray(task["y_M"])[np.asarray(task["y_M_of"])[s0 : s0 + b]]
        else:
            y_M = np.asarray(task["y_M"])[s0 : s0 + b]
        coefs = None  # the runs' affine coefficients, for the kernel and the verdicts
        lti = kit.form if kit.form is not None else kit.lti
        if lti is not None and lti.coefficients is not None:
            coefs = _kept(kit, "coefficients", b, lti.evaluator, b)(omega)
        elif lti is not None:
            coefs = lti.evaluate()
        M = None if coefs is None else coefs[0]
        if kit.form is not None and not kit.decimate:
            metric_rows = np.r_[y_rows, u_rows]
            run = _kept(
                kit, "metrics", b, AffineRunner, kit.form, None, k, batch=b, rows=metric_rows, n_x=n, lanes=True
            )
            run.load(coefs)
            if y_M.ndim == 2:
                limit = np.full(b, DIVERGED_REL * run_scale(y_M, kit.r_out))
            else:
                limit = np.array([DIVERGED_REL * run_scale(y_M[j], kit.r_out) for j in range(b)])
            batch_records = _kernel_records(run.metrics(z0, kit.r, y_M, kit.r_out, Ts, dev_limit=limit), Ts)
            _verdicts(batch_records, M)
            records += batch_records
            continue
        if kit.form is not None:  # the kernel's rows of x, u_a and y of every sample
            if b not in runners:
                runners[b] = AffineRunner(kit.form, None, k, batch=b, rows=keep, n_x=n)
            run = runners[b]
            run.load(coefs)
            _, rows, _ = run.simulate(z0, k, lambda s, e: [None, kit.r[s:e].T], watch=False)
        else:
            assert kit.loop is not None  # a kit without the affine form carries its loop Function
            if b not in runners and kit.external is not None:  # the generated C, b states side by side
                runners[b] = ExternalRunner(
                    kit.loop, kit.external(b), kit.trim, kit.p_of_t, chunk=min(k, CHUNK), batch=b, samples=k
                )
            elif b not in runners:
                backend = "jit" if kit.jit and kit.plan.integrator != "cvodes" else "vm"
                chunk = min(k, CHUNK if backend == "jit" else CHUNK_VM)
                runners[b] = chunk_function(kit.loop, chunk, batch=b, backend=backend)
            run = runners[b]
            if kit.external is not None:
                before = run.faults
                run.start(head[:, :n])
            _, rows, _ = run_chunks(
                run,
                np.vstack([z0, omega.T]),
                k,
                lambda s, e: [t[s:e].reshape(1, -1), kit.r[s:e].T],
                chunk=run.chunk,
                batch=b,
                keep_rows=keep,
            )
            if kit.external is not None:
                faults += run.faults - before
        x, u_a, y = rows[..., :n], rows[..., n : n + m], rows[..., n + m :]
        batch_records = metrics(x, u_a, y, kit.r_out, y_M, Ts)
        _verdicts(batch_records, M)
        records += batch_records
        if kit.decimate:
            traj += [rows[j, :: kit.decimate, : n + m].T.tolist() for j in range(b)]
    return {
        "index": task["index"],
        "metrics": records,
        "trajectories": traj if kit.decimate else None,
        "batch": B,
        "integrator": kit.plan.integrator,
        "kernel": "affine" if kit.form is not None else ("c" if kit.external is not None else "casadi"),
        "controller_faults": faults,
    }
