"""The sampled-data closed loop: the true plant across each sample, the controller at Ts (SPEC §4).

One sample of plant + delay line + controller is one CasADi Function (:mod:`l1sym.simulate.loop`);
it is run in chunks by :mod:`l1sym.simulate.runner` (CasADi's VM, or compiled and cached), so a
long run never loops in Python once per sample.  A run that leaves the bound
:data:`l1sym.tolerances.DIVERGED` or stops being finite is stopped there and reported as diverged
(``diverged_at_s``); nothing after it is a result.
"""

from __future__ import annotations

import dataclasses
import time
import warnings
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from .. import errors
from ..config import BACKENDS, Config, require_config
from ..config.values import as_count, as_vector, check_choice, check_real
from ..design.build import design_from_config
from ..design.graph import ScheduledDesign
from ..design.record import plant_record
from ..errors import ConfigError, ConfigTypeError
from ..plant.sampling import forcing_samples, sample_count
from ..plant.sensor import SensorModel, sensor_model
from ..plant.signals import check_signals, reference_function
from ..plant.true_plant import TruePlant, true_plant_from_config
from ..step.builder import Controller, controller_from_config
from ..threads import single_blas_call
from . import run_cache
from .affine import AffineLoop, AffineRunner, affine_chunk, affine_coefficients, kernel_available
from .external import ExternalRunner
from .loop import MODES, loop_function, plant_jacobians_at, row_layout
from .metrics import FullRateMetrics, diverged_index
from .noise import noise_effect
from .reference import (
    PairwiseSum,
    desired_from_kept,
    desired_output,
    desired_stream,
    reference_defined,
    reference_response,
)
from .runner import CHUNK, CHUNK_VM, backend_for, chunk_function, run_chunks

__all__ = [
    "SimulationResult",
    "simulate_loop",
    "simulate_config",
    "MAX_RESULT_BYTES",
    "result_bytes",
    "diverged_index",
    "check_run_size",
    "check_decimate",
    "RESULT_ROWS",
    "desired_deviation",
]

#: The ``[simulation]`` keys :func:`simulate_config` takes as overrides.
SIMULATE_OVERRIDES = ("x0", "integrator", "substeps", "backend")
#: The row arrays of a run, in the order ``l1sym simulate --json`` writes them (one row per kept sample).
RESULT_ROWS = ("t", "y", "r", "u_a", "sigma_hat", "x", "u")

#: A run whose result rows would take more memory than this is refused before it starts.
MAX_RESULT_BYTES = 4e9
#: Samples of one run at most (a few seconds of the affine kernel, minutes of RK4), however decimated.
MAX_SAMPLES = 100_000_000


@dataclass(frozen=True, kw_only=True)
class SimulationResult:
    """One closed-loop run, one row per (kept) controller sample ``t_k``.

    Attributes
    ----------
    t : (k,) array
    x : (k, n) plant state at ``t_k``
    y : (k, m) output at ``t_k``
    r : (k, m) reference sample (for a nonlinear plant ``y* + r``: the command the absolute output tracks)
    u_a : (k, m) adaptive signal applied from ``t_k`` (before the input delay)
    sigma_hat : (k, n) estimate ``[sigma_1; sigma_2]`` at ``t_k``
    u : (k, m) the plant's actuator input at ``t_k``
    law : str
    Ts : float
    diverged_at_s : float or None
        The first sample time at which a state left the bound or stopped being finite.
    info : dict
        Integrator, backend, substeps, compile-cache use, wall times.
    full_rate_metrics : dict or None
        A decimated run of :func:`simulate_config`: ``t0``, ``signal`` and the ``metrics`` of every sample
        (:func:`~l1sym.run_metrics` gives them), computed while the run streamed.
    noise_effect : dict or None
        A run of :func:`simulate_config` with a noisy ``[sensor]``: the RMS of ``u_a`` and of the command rate
        the noise causes (:func:`~l1sym.simulate.noise.noise_effect`, the JSON's ``metrics.noise``); else None.
    plant_record : dict or None
        A run of :func:`simulate_config`: the config's plant record (names, units, baseline, a nonlinear plant's
        model and trim: ``l1sym.design.record.plant_record``), kept with the build in the build cache, so that
        a cached run's summary and JSON need no design; None for :func:`simulate_loop`.
    deviations : dict or None
        A decimated run of ``simulate_config(..., deviations=True)``: its deviations from the desired response
        (``desired``: ``peak_deviation``, ``iae_deviation``) and the L1 reference system (``reference``: the
        deviations, the largest ``|x|`` and ``|u|``, the rows ``x_ref``, ``u_ref`` of the kept samples) measured
        at every sample as it streamed; else None.
    """

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    r: np.ndarray
    u_a: np.ndarray
    sigma_hat: np.ndarray
    u: np.ndarray
    law: str
    Ts: float
    diverged_at_s: float | None = None
    info: dict[str, Any] = field(default_factory=dict)
    full_rate_metrics: dict[str, Any] | None = field(default=None, repr=False)
    noise_effect: dict[str, Any] | None = field(default=None, repr=False)
    plant_record: dict[str, Any] | None = field(default=None, repr=False)
    deviations: dict[str, Any] | None = field(default=None, repr=False)

    @property
    def diverged(self) -> bool:
        return self.diverged_at_s is not None

    def valid(self) -> slice:
        """The rows before the divergence (every row of a run that did not diverge)."""
        if self.diverged_at_s is None:
            return slice(None)
        return slice(0, int(np.searchsorted(self.t, self.diverged_at_s - 0.5 * self.Ts)))


def result_bytes(samples: int, decimate: int, n: int, m: int) -> int:
    """Memory of a run's kept rows (x, y, r, u_a, sigma_hat, u and t)."""
    return (samples // max(decimate, 1) + 1) * (2 * n + 4 * m + 1) * 8


def _runner(loop, plan, plant, backend: str, k: int, stats: dict):
    """The chunk runner of a run: the affine kernel when the loop is affine (``auto``), else the loop Function
    ``mapaccum``ed, compiled (``jit``) or in CasADi's virtual machine.  Returns ``(run, backend, chunk,
    coefficients)``, the last the affine form's ``M, N, b, C, D, e`` for the kernel (else None)."""
    if backend == "auto" and plan.integrator == "exact-zoh" and kernel_available():
        form = affine_coefficients(loop)
        if form is not None:
            chunk = min(k, affine_chunk(form.n_z))
            coefficients = form.evaluate()
            return AffineRunner(form, coefficients, chunk, stats=stats, n_x=plant.n), "affine", chunk, coefficients
    backend = backend_for(backend, k, plan.integrator)
    if backend == "jit" and plan.integrator == "cvodes":
        raise ConfigError(
            "simulation.backend 'jit' needs an integrator other than 'cvodes' (CVODES cannot be compiled)"
        )
    chunk = min(k, CHUNK if backend == "jit" else CHUNK_VM)
    return chunk_function(loop, chunk, backend=backend, stats=stats), backend, chunk, None


def _reference(r, samples, m: int, Ts: float):
    """``(k, reference)``: ``reference(index)`` the (len, m) reference rows of the samples ``index`` (a slice or an
    index array) of ``r``, an array or a callable ``t -> (len(t), m)`` asked for one chunk at a time."""
    if callable(r):
        if samples is None:
            raise ConfigError("simulate_loop with a reference function needs samples", parameter="samples")
        k = int(samples)

        def reference(index):  # a chunk's slice or the kept samples' indices (no arange of the whole run)
            steps = np.arange(*index.indices(k)) if isinstance(index, slice) else np.asarray(index)
            return np.asarray(r(steps * Ts), dtype=float)

        return k, reference
    check_real(r, "r", "a (k, m) array")
    r_arr = np.asarray(r, dtype=float)
    if r_arr.ndim != 2 or r_arr.shape[1] != m:
        raise ConfigError(f"r must be a (k, {m}) array of reference samples; got shape {r_arr.shape}")

    def rows_of(index):
        return r_arr[index]

    return r_arr.shape[0], rows_of


def check_decimate(decimate, k: int) -> int:
    """``decimate`` as a whole number in ``[1, k)`` (it must keep more than ``t = 0`` of a run of ``k`` samples)."""
    if isinstance(decimate, bool) or not isinstance(decimate, (int, np.integer)) or decimate < 1:
        raise ConfigError(f"decimate must be a whole number >= 1; got {decimate!r}", parameter="decimate")
    if decimate >= k:
        raise ConfigError(
            f"decimate {decimate} keeps only t = 0 of the run's {k} samples: it must be below {k}", parameter="decimate"
        )
    return int(decimate)


def _run_arguments(controller, plant, r, samples, x0, integrator, substeps, decimate, backend):
    """The checked arguments of :func:`simulate_loop`: ``(k, reference, x0, substeps)`` (see :func:`_reference`)."""
    if not isinstance(controller, Controller) or not isinstance(plant, TruePlant):
        raise ConfigTypeError(
            f"simulate_loop needs a Controller and a TruePlant; got {type(controller).__name__} and {type(plant).__name__}"
        )
    n, m, Ts = plant.n, plant.m, controller.Ts
    check_choice(backend, "backend", BACKENDS, parameter=True)
    check_choice(integrator, "integrator", MODES, parameter=True)
    if controller.model.n != n or controller.model.m != m:
        raise ConfigError(
            f"the controller is for n = {controller.model.n}, m = {controller.model.m}; the plant has n = {n}, m = {m}"
        )
    k, reference = _reference(r, samples, m, Ts)
    if k < 2:
        raise ConfigError(f"the run must cover at least one sample period (Ts = {Ts:g} s); got {k} sample")
    if plant.tau >= (k - 1) * Ts:
        raise ConfigError(
            f"uncertainty.input_delay ({plant.tau:g} s) must be shorter than the run ({(k - 1) * Ts:g} s)"
        )
    x0 = plant.trim.copy() if x0 is None else as_vector(x0, "x0", n, broadcast=False)
    check_decimate(decimate, k)
    if k > MAX_SAMPLES:
        raise ConfigError(
            f"the run has {k:.3g} samples, more than the limit of {MAX_SAMPLES:.3g}: shorten the run or raise Ts"
        )
    if substeps is not None:
        substeps = as_count(substeps, "substeps", 1, 10_000, parameter=True)
    return k, reference, x0, substeps


@dataclass(frozen=True)
class _Built:
    """What a run's build made: its runner and what the run needs besides the reference."""

    run: Any
    backend: str
    chunk: int
    z0: np.ndarray
    plan: dict[str, Any]
    """``integrator``, ``integrator_reason``, ``substeps``, ``delay_line``, ``loop_states``"""
    n: int
    m: int
    Ts: float
    law: str
    trim_output: np.ndarray
    forcing: tuple[np.ndarray, ca.Function] | None
    """``(A, g)`` of a plant whose forcing varies in t (its samples are computed per chunk), else None."""
    stats: dict[str, Any]
    build_s: float
    coefficients: tuple | None = None
    """The affine form's ``M, N, b, C, D, e`` (the kernel's runs): what the build cache keeps."""
    build_cache: str = "off"
    noise: Any = None
    """``noise(s, e) -> (e - s, n)``: a noisy sensor's samples, appended to the reference rows; else None."""
    record: dict[str, Any] | None = None
    """The config's plant record (``l1sym.design.record.plant_record``) when :func:`simulate_config` built the
    loop from a config: kept with the build, so a cached run's command needs no design."""


def _build(
    controller, plant, k: int, x0, integrator: str, substeps, backend: str, external=None, sensor=None
) -> _Built:
    """The loop of ``controller`` and ``plant``, its runner (:func:`_runner`) and initial state; with ``external``
    (an :class:`~l1sym.simulate.external.ExternalStep`) the plant's loop alone and that step beside it."""
    start = time.perf_counter()
    loop, plan = loop_function(
        controller, plant, integrator=integrator, substeps=substeps, external=external is not None, sensor=sensor
    )
    stats: dict[str, Any] = {}
    if external is None:
        run, backend, chunk, coefficients = _runner(loop, plan, plant, backend, k, stats)
        z0 = np.concatenate(
            [
                x0,
                plant.actuator_state(),
                controller.initial_state(x0 - plant.trim),
                sensor.start(x0) if sensor is not None else np.zeros(0),
                np.zeros(plan.lags * plant.m),
            ]
        )
    else:
        chunk, coefficients, backend = min(k, CHUNK), None, "external"
        p_of_t = plant.p_of_t if controller.scheduled else None
        run = ExternalRunner(loop, external, plant.trim, p_of_t, chunk=chunk, samples=k)
        run.start(np.atleast_2d(x0))
        stats.update(getattr(external, "stats", {}))  # the C build's compile-cache report
        z0 = np.concatenate([x0, plant.actuator_state(), np.zeros(plan.lags * plant.m)])
    forcing = (plant_jacobians_at(plant)["A"], plant.forcing()) if plan.forcing == "samples" else None
    info: dict[str, Any] = {
        "integrator": plan.integrator,
        "integrator_reason": plan.reason,
        "substeps": plan.substeps,
        "delay_line": plan.lags,
        "loop_states": plan.n_z,
    }
    if sensor is not None:
        info["sensor"] = {"states": plan.n_sensor, "noise": bool(plan.n_noise), "seed": sensor.seed}
    built = _Built(
        run,
        backend,
        chunk,
        z0,
        info,
        plant.n,
        plant.m,
        controller.Ts,
        controller.law.name,
        plant.trim_output,
        forcing,
        stats,
        time.perf_counter() - start,
        coefficients,
    )
    return dataclasses.replace(built, noise=sensor.noise) if sensor is not None and sensor.noisy else built


@single_blas_call
def simulate_loop(
    controller: Controller,
    plant: TruePlant,
    r,
    *,
    samples: int | None = None,
    x0=None,
    integrator: str = "auto",
    substeps: int | None = None,
    backend: str = "auto",
    decimate: int = 1,
    external=None,
    sensor: SensorModel | None = None,
) -> SimulationResult:
    """Run the sampled-data loop.

    Parameters
    ----------
    controller : Controller
    plant : TruePlant
    r : (k, m) array, or a callable ``t -> (len(t), m)``
        Reference sample at each ``t_k = k Ts`` (held over the sample); for a nonlinear plant the command of
        the output's deviation from its trim ``y*``.  A callable is asked for one chunk at a time (with
        ``samples`` given), so a decimated run never holds the whole reference.
    samples : int
        Number of samples (with a callable ``r``).
    x0 : (n,) array_like, optional
        Initial plant state (default: the plant's trim); the predictor starts there too.
    integrator : {'auto', 'exact-zoh', 'rk4', 'cvodes'}
        How the plant crosses a sample (``auto``: exact when the plant is affine, else RK4).
    substeps : int, optional
        RK4 steps per sample (default from the plant's fastest mode).
    backend : {'auto', 'vm', 'jit'}
        ``auto``: an affine loop runs in the dense affine kernel (:mod:`l1sym.simulate.affine`), any other
        compiled for long runs; ``jit`` compiles the loop Function (cached by content); ``vm`` evaluates it
        in CasADi's virtual machine.
    decimate : int
        Keep every ``decimate``-th row only (``t_0, t_K, ...``); the loop still runs every sample.
    external : ExternalStep, optional
        Step this controller instead of ``controller.step`` (of the same design: the generated C, see
        :mod:`l1sym.simulate.external`); ``backend`` is then ``external``, a Python loop over the samples.
    sensor : SensorModel, optional
        What the controller reads instead of ``x_k`` (:mod:`l1sym.plant.sensor`; :func:`~l1sym.plant.sensor.sensor_model` of a
        config's ``[sensor]``).

    Returns
    -------
    SimulationResult

    Examples
    --------
    >>> import numpy as np
    >>> import l1sym
    >>> config = l1sym.default_config()
    >>> controller = l1sym.controller_from_config(config)
    >>> plant = l1sym.true_plant_from_config(config)
    >>> result = l1sym.simulate_loop(controller, plant, np.ones((500, 1)), backend="vm")
    >>> result.y.shape, result.law
    ((500, 1), 'dcgain')
    """
    k, reference, x0, substeps = _run_arguments(
        controller, plant, r, samples, x0, integrator, substeps, decimate, backend
    )
    if sensor is not None and not isinstance(sensor, SensorModel):
        raise ConfigTypeError(
            f"sensor must be a SensorModel (l1sym.plant.sensor.sensor_model); got {type(sensor).__name__}"
        )
    built = _build(controller, plant, k, x0, integrator, substeps, backend, external, sensor)
    return _execute(built, k, reference, decimate)


class _Deviations:
    """The deviation metrics of a decimated run, of every sample: the desired response ``y_M`` and the L1 reference
    system run beside the run's chunks (:class:`~l1sym.simulate.reference.ChunkStream`, the doubles of
    ``desired_deviation``'s and :func:`~l1sym.analysis.bounds.run_bounds`' own runs), ``max |y - y_M|``,
    ``sum |y - y_M|`` (numpy's pairwise sum reproduced: :class:`~l1sym.simulate.reference.PairwiseSum`),
    ``max |x_ref - x|``, ``max |u_ref - u|`` and ``max |x|``, ``max |u|`` accumulated per chunk, and the reference
    rows of the kept samples.  Memory: a chunk of each, the kept rows."""

    def __init__(self, k: int, decimate: int, m: int, lay: dict, desired, reference):
        self.k, self.K, self.lay = k, decimate, lay
        self.desired, self.reference = desired, reference
        self.peak, self.x_dev, self.u_dev, self.x_max, self.u_max = -np.inf, -np.inf, -np.inf, 0.0, 0.0
        self.count = 0
        # a run stopped by a divergence: the chunks' sums added (to rounding: the sum's length was not known)
        self.sum = PairwiseSum(k * m) if desired is not None else None
        self.kept: list[np.ndarray] = []

    def feed(self, s: int, block: np.ndarray) -> None:
        e = s + block.shape[0]
        if e <= s:
            return
        self.count = e
        if self.desired is not None:
            stream, y_off = self.desired
            d = np.abs(block[:, self.lay["y"]] - (stream.take(s, e) + y_off))
            self.peak = max(self.peak, float(np.max(d)))
            assert self.sum is not None
            self.sum.add(d)
        if self.reference is not None:
            stream, n, m = self.reference
            ref = stream.take(s, e)
            x, u = block[:, self.lay["x"]], block[:, self.lay["u"]]
            self.x_dev = max(self.x_dev, float(np.max(np.abs(ref[:, :n] - x))))
            self.u_dev = max(self.u_dev, float(np.max(np.abs(ref[:, n : n + m] - u))))
            self.x_max = max(self.x_max, float(np.max(np.abs(x))))
            self.u_max = max(self.u_max, float(np.max(np.abs(u))))
            self._keep(s, ref)

    def _keep(self, s: int, ref: np.ndarray) -> None:
        _, n, m = self.reference
        first = -(-s // self.K) * self.K - s
        self.kept.append(ref[first :: self.K, : n + m].copy())

    def result(self, Ts: float, kept_rows: int) -> dict[str, Any]:
        out: dict[str, Any] = {}
        ran = self.count > 0
        if self.reference is not None:  # a run stopped by a divergence: its reference rows to the end all the same
            stream = self.reference[0]
            for s in range(self.count, self.k, stream.chunk):
                self._keep(s, stream.take(s, min(s + stream.chunk, self.k)))
        if self.desired is not None:
            out["desired"] = {
                "peak_deviation": self.peak if ran else None,
                "iae_deviation": self.sum.total() * Ts if ran and self.sum is not None else None,
            }
        if self.reference is not None:
            _, n, m = self.reference
            rows = np.concatenate(self.kept) if self.kept else np.zeros((0, n + m))
            full = np.full((kept_rows, n + m), np.nan)
            full[: rows.shape[0]] = rows[:kept_rows]
            out["reference"] = {
                "x_ref_deviation": self.x_dev if ran else None,
                "u_ref_deviation": self.u_dev if ran else None,
                "x_max": self.x_max,
                "u_max": self.u_max,
                "x_ref": full[:, :n],
                "u_ref": full[:, n:],
            }
        return out


def _execute(
    built: _Built,
    k: int,
    reference,
    decimate: int,
    metrics: tuple[float, str] | None = None,
    beside: _Deviations | None = None,
) -> SimulationResult:
    """Run a built loop over ``k`` samples of ``reference`` (see :func:`_reference`).  With ``metrics = (t0,
    signal)`` a decimated run also measures every sample as it streams (:class:`FullRateMetrics`): its metrics do
    not depend on ``decimate``."""
    n, m, Ts = built.n, built.m, built.Ts
    start = time.perf_counter()
    lay = row_layout(n, m)
    stream = (
        FullRateMetrics(k=k, Ts=Ts, t0=metrics[0], signal=metrics[1], m=m, n=n) if metrics and decimate > 1 else None
    )

    def chunk_rows(s: int, rows: np.ndarray) -> tuple[np.ndarray, ...]:
        block = rows[0]
        e = s + block.shape[0]
        r = reference(slice(s, e)) + built.trim_output
        return np.arange(s, e) * Ts, block[:, lay["y"]], r, block[:, lay["u_a"]], block[:, lay["sigma_hat"]]

    def loop_r(s: int, e: int) -> np.ndarray:
        r = reference(slice(s, e))
        if built.noise is not None:  # a noisy sensor's samples ride after the reference (the loop's r input)
            r = np.hstack([r, built.noise(s, e)])
        return r.T

    def inputs(s: int, e: int) -> list[np.ndarray]:
        t = np.arange(s, e) * Ts
        cols = [t.reshape(1, -1), loop_r(s, e)]
        if built.forcing is not None:  # c_k = int_0^Ts e^{A (Ts - s)} g(t_k + s) ds, per chunk
            cols.append(forcing_samples(*built.forcing, t, Ts).T)
        return cols

    def kernel_inputs(s: int, e: int) -> list[np.ndarray | None]:  # the affine kernel does not read t
        return [None, *inputs(s, e)[1:]] if built.forcing is not None else [None, loop_r(s, e)]

    diverged: list[int] = []

    def watch(s: int, rows: np.ndarray) -> bool:
        i = diverged_index(rows[0, :, :n].T)  # rows: batch x samples x row; x leads the row
        if beside is not None:  # the samples before a divergence
            beside.feed(s, rows[0] if i is None else rows[0, :i])
        if i is not None:
            diverged.append(s + i)
        elif stream is not None:
            stream.first(s, *chunk_rows(s, rows))
        return i is not None

    # decimation and the divergence watch inside the kernel (a run measured as it streams goes chunk by chunk)
    if built.backend == "affine" and stream is None and beside is None:
        _, rows, bad = built.run.simulate(built.z0, k, kernel_inputs, decimate=decimate)
        diverged = [int(bad[0])] if bad[0] >= 0 else []
        done = diverged[0] + 1 if diverged else k
    else:
        _, rows, done = run_chunks(built.run, built.z0, k, inputs, chunk=built.chunk, decimate=decimate, watch=watch)
    full_rate = None
    if stream is not None and not diverged:
        replay = stream.plan()  # the samples a second pass replays: up to the last chunk that holds a crossing
        if replay:
            if built.backend == "external":  # the outside controller's own state starts again too
                built.run.restart()

            def second(s: int, rows: np.ndarray) -> bool:
                stream.second(s, *chunk_rows(s, rows))
                return False  # the replay runs to its end

            run_chunks(
                built.run,
                built.z0,
                replay,
                inputs,
                chunk=built.chunk,
                decimate=replay,
                keep_rows=slice(0, 1),
                watch=second,
            )
        full_rate = {"t0": stream.t0, "signal": stream.signal, "metrics": stream.result()}
    finished = time.perf_counter()
    rows = rows[0]  # (kept samples, row)
    if diverged:  # nothing after the divergence is a result: its sample is the last row kept
        rows[diverged[0] // decimate + 1 :] = np.nan
    keep = np.arange(0, k, decimate)
    t = keep * Ts
    part = {key: rows[:, sl] for key, sl in lay.items()}  # views of the rows: no copy of a long run
    r_kept = reference(keep) + built.trim_output
    info = {
        **built.plan,
        "backend": built.backend,
        "decimate": decimate,
        "samples": k,
        "samples_run": done,
        "build_s": built.build_s,
        "run_s": finished - start,
        "compile_cache": built.stats.get("cache"),
        "compile_s": built.stats.get("compile_s", 0.0),
        "build_cache": built.build_cache,
        "controller": "c" if built.backend == "external" else "python",
    }
    if built.backend == "external":  # samples at which the C step reported a fault (its state kept, u_a = 0)
        info["controller_real"] = getattr(built.run.step, "real", None)
        info["controller_faults"] = built.run.faults
        info["first_fault_s"] = None if built.run.first_fault is None else built.run.first_fault[1] * Ts
    at = diverged[0] * Ts if diverged else None
    return SimulationResult(
        t=t,
        x=part["x"],
        y=part["y"],
        r=r_kept,
        u_a=part["u_a"],
        sigma_hat=part["sigma_hat"],
        u=part["u"],
        law=built.law,
        Ts=Ts,
        diverged_at_s=at,
        info=info,
        full_rate_metrics=full_rate,
        plant_record=built.record,
        deviations=None if beside is None else beside.result(Ts, len(keep)),
    )


def check_run_size(config, decimate: int = 1) -> int:
    """The run's sample count, refused before any work when its rows would not fit :data:`MAX_RESULT_BYTES`."""
    s, Ts = config.simulation, config.controller.Ts
    k = sample_count(s.t_final, Ts)
    n, m = config.plant.n, config.plant.m
    if k > MAX_SAMPLES:
        raise ConfigError(
            f"simulation.t_final = {s.t_final:g} s at Ts = {Ts:g} s is {k:.3g} samples, more than the "
            f"limit of {MAX_SAMPLES:.3g}: shorten the run or raise Ts"
        )
    dec = check_decimate(decimate, k)
    need = result_bytes(k, dec, n, m)
    if need > MAX_RESULT_BYTES:
        raise ConfigError(
            f"simulation.t_final = {s.t_final:g} s at Ts = {Ts:g} s is {k:.3g} samples, "
            f"whose rows would need {need / 1e9:.3g} GB (limit {MAX_RESULT_BYTES / 1e9:g} GB); "
            "shorten the run, raise Ts or decimate"
        )
    return k


@single_blas_call
def simulate_config(
    config: Config,
    law: str | None = None,
    *,
    decimate: int = 1,
    design: ScheduledDesign | None = None,
    external=None,
    deviations: bool | tuple[str, ...] = False,
    **overrides,
) -> SimulationResult:
    """Build and run the case of a :class:`l1sym.config.Config`.

    A run of an affine loop keeps its build in the build cache (:mod:`l1sym.simulate.run_cache`), keyed by the
    config's canonical document and the law: a repeated run of the same config designs, builds and checks nothing.

    Parameters
    ----------
    config : Config
    law : str, optional
        Overrides ``controller.law``.
    decimate : int
        Keep every ``decimate``-th row.
    design : ScheduledDesign, optional
        The config's design when the caller has built it already (without overrides).
    external : callable, optional
        ``external(controller) -> ExternalStep``: the controller to step instead of the Python step (``--sil``:
        :class:`l1sym.codegen.sil.SILStep`), built from the run's controller; such a run is not kept in the
        build cache.
    deviations : bool or tuple of str
        A decimated run flies the desired response (``"desired"``) and the L1 reference system (``"reference"``,
        where it is defined) beside its chunks and measures its deviations from them at every sample
        (``result.deviations``: what ``desired_deviation`` and :func:`~l1sym.analysis.bounds.run_bounds` give
        then, the doubles of the undecimated run); True: both.  An undecimated run ignores it (its rows are every
        sample).
    **overrides
        ``[simulation]`` keys (``x0``, ``integrator``, ``substeps``, ``backend``), parsed into the config as its
        own keys are (:meth:`l1sym.Config.replace`).

    Returns
    -------
    SimulationResult

    Examples
    --------
    >>> import l1sym
    >>> config = l1sym.default_config().replace(simulation={"t_final": 3.0})
    >>> result = l1sym.simulate_config(config, backend="vm")
    >>> result.t.shape, result.diverged
    ((3001,), False)
    >>> round(float(result.y[-1, 0]), 2)
    1.0
    """
    require_config(config, "simulate_config")
    unknown = sorted(set(overrides) - set(SIMULATE_OVERRIDES))
    if unknown:
        raise ConfigTypeError(
            f"simulate_config got unknown overrides {', '.join(map(repr, unknown))}; the "
            f"[simulation] keys it takes are {', '.join(SIMULATE_OVERRIDES)}"
        )
    if overrides:
        config = config.replace(simulation=overrides)
    k = check_run_size(config, decimate)
    s = config.simulation
    # a sensor's run is not kept: its noise is made per run (the build cache holds the kernel's coefficients only)
    key = run_cache.key(config, law) if external is None and config.sensor is None else None
    built = _cached_build(key, k) if key is not None else None
    if built is not None:  # the build of this very config: nothing to design, build or check again
        _, reference = _reference(reference_function(config.reference, built.m), k, built.m, built.Ts)
        beside = _beside(config, law, design, k, decimate, deviations) if deviations and decimate > 1 else None
        return _execute(built, k, reference, decimate, (config.reference.t0, config.reference.signal), beside)
    with warnings.catch_warnings(record=True) as caught:  # kept with the build, said again on every hit
        warnings.simplefilter("always")
        if design is None:
            design = design_from_config(config)
        controller = controller_from_config(config, law, design=design)
        plant = true_plant_from_config(config, design)
        check_signals(config, plant, k, controller.Ts)
        r_of = reference_function(config.reference, plant.m)
        _, reference, x0, substeps = _run_arguments(
            controller, plant, r_of, k, s.x0, s.integrator, s.substeps, decimate, s.backend
        )
        step = None if external is None else external(controller)
        sensor = sensor_model(config.sensor, plant.n, controller.Ts)
        built = _build(controller, plant, k, x0, s.integrator, substeps, s.backend, step, sensor)
        built = dataclasses.replace(built, record=plant_record(config, design))
    for w in caught:  # said now, as raised (the caller's filters apply)
        warnings.warn(w.message, w.category, stacklevel=3)
    # kept with the build: the design's and the realisation's (a hit loads its library anew, and the compile
    # cache speaks for itself then)
    said = [(w.category.__name__, str(w.message)) for w in caught if _design_warning(w.category)]
    if key is not None and _keep(key, built, said):
        built = dataclasses.replace(built, build_cache="miss")  # not found, and kept now
    beside = _beside(config, law, design, k, decimate, deviations) if deviations and decimate > 1 else None
    result = _execute(built, k, reference, decimate, (config.reference.t0, config.reference.signal), beside)
    if sensor is not None and sensor.noisy:  # what the noise costs: this run minus its twin without noise
        clean = result
        if decimate == 1:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # said once, by this run
                clean = simulate_config(config.replace(sensor={"noise_std": 0.0}), law, design=design)
        result = dataclasses.replace(result, noise_effect=noise_effect(result, clean, decimate=decimate))
    return result


def _beside(config: Config, law: str | None, design, k: int, decimate: int, which) -> _Deviations:
    """The desired response and the L1 reference system (where :func:`reference_defined`) of ``config``'s run, to
    be run beside it (:class:`_Deviations`); ``which``: True (both) or the names of those wanted."""
    which = ("desired", "reference") if which is True else tuple(which)
    unknown = sorted(set(which) - {"desired", "reference"})
    if unknown:
        raise ConfigTypeError(f"deviations takes 'desired' and 'reference'; got {', '.join(map(repr, unknown))}")
    design = design_from_config(config) if design is None else design
    plant = true_plant_from_config(config, design)
    Ts, m = config.controller.Ts, plant.m
    r_of = reference_function(config.reference, m)
    x0 = plant.trim if config.simulation.x0 is None else config.simulation.x0
    desired = desired_stream(plant, r_of, k, Ts, x0) if "desired" in which else None
    ref = None
    if "reference" in which and not design.scheduled:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            controller = controller_from_config(config, law or config.controller.law, design=design)
        if not reference_defined(plant, controller):
            stream, _ = reference_response(plant, controller, r_of, k, x0=config.simulation.x0, stream=True)
            ref = (stream, plant.n, m)
    return _Deviations(k, decimate, m, row_layout(plant.n, m), desired, ref)


def _keep(key: str, built: _Built, said: list[tuple[str, str]]) -> bool:
    """Keep a kernel's build in the build cache (not one whose forcing is sampled per chunk); whether it was."""
    if built.coefficients is None or built.forcing is not None:
        return False
    form = built.run.form
    sizes = {"n": built.n, "m": built.m, "n_z": form.n_z, "n_r": form.n_r, "n_row": form.n_row}
    info = {"plan": built.plan, "Ts": built.Ts, "law": built.law, "trim_output": built.trim_output.tolist()}
    return run_cache.store(key, built.coefficients, sizes, built.z0, {**info, "warnings": said, "record": built.record})


def _design_warning(category: type) -> bool:
    """A warning class of l1sym's own (:mod:`l1sym.errors`): what a build says about the design, kept with it."""
    return getattr(errors, category.__name__, None) is category


def _say_again(kept: list[tuple[str, str]]) -> None:
    """Warn a cached build's ``(category name, message)`` pairs again (:func:`_design_warning` classes)."""
    for name, message in kept:
        category = getattr(errors, name, None)
        category = category if isinstance(category, type) and issubclass(category, Warning) else UserWarning
        warnings.warn(message, category, stacklevel=4)  # past simulate_config and its BLAS wrapper


def _cached_build(key: str, k: int) -> _Built | None:
    """The build kept under ``key`` (:mod:`l1sym.simulate.run_cache`) as a :class:`_Built` with its kernel, or
    None; its warnings are said again."""
    start = time.perf_counter()
    entry = run_cache.load(key) if kernel_available() else None
    if entry is None:
        return None
    coefficients, sizes, z0, info = entry
    _say_again([tuple(w) for w in info["warnings"]])
    form = AffineLoop(None, sizes["n_z"], sizes["n_r"], sizes["n_row"], 0)
    stats: dict[str, Any] = {}
    chunk = min(k, affine_chunk(form.n_z))
    run = AffineRunner(form, coefficients, chunk, stats=stats, n_x=sizes["n"])
    return _Built(
        run,
        "affine",
        chunk,
        z0,
        info["plan"],
        sizes["n"],
        sizes["m"],
        float(info["Ts"]),
        info["law"],
        np.asarray(info["trim_output"], dtype=float),
        None,
        stats,
        time.perf_counter() - start,
        coefficients,
        "hit",
        record=info.get("record"),
    )


def desired_deviation(
    config: Config,
    result: SimulationResult,
    *,
    design: ScheduledDesign | None = None,
    keep: dict | None = None,
    kept: dict | None = None,
) -> dict[str, float | None]:
    """``peak_deviation`` and ``iae_deviation`` of a run: ``max |y - y_M|`` and its integral over the samples
    before any divergence, ``y_M`` the desired response (paper Eq. 2; the sweep's metrics of the same names).  A
    decimated run of ``simulate_config(..., deviations=True)`` measured them at every sample as it ran (the doubles
    of the undecimated run); other decimated results are measured on their kept rows.  ``design``: the config's,
    when the caller has built it.  ``keep`` (a dict) receives what flies ``y_M`` again without a design
    (:func:`~l1sym.simulate.reference.desired_output`'s ``keep``, and ``m``); ``kept``, such a dict, is flown instead
    of building the plant (the same doubles)."""
    if result.deviations is not None and "desired" in result.deviations:  # measured at every sample as it ran
        return dict(result.deviations["desired"])
    k = sample_count(config.simulation.t_final, result.Ts)
    decimate = int(result.info.get("decimate", 1))
    if kept is not None:
        y_M = desired_from_kept(kept, reference_function(config.reference, int(kept["m"])), k, decimate=decimate)
    else:
        plant = true_plant_from_config(config, design)
        x0 = plant.trim if config.simulation.x0 is None else config.simulation.x0
        r_of = reference_function(config.reference, plant.m)
        y_M = desired_output(plant, r_of, k, result.Ts, x0, decimate=decimate, keep=keep)
        if keep:
            keep["m"] = plant.m
    d = np.subtract(result.y[result.valid()], y_M[result.valid()], out=y_M[result.valid()])  # y_M's own rows
    np.abs(d, out=d)
    if not d.size:
        return {"peak_deviation": None, "iae_deviation": None}
    return {"peak_deviation": float(np.max(d)), "iae_deviation": float(np.sum(d) * result.Ts * decimate)}


def __getattr__(name: str):
    """``simulate``, the name earlier releases documented for :func:`simulate_loop`, with a deprecation."""
    if name == "simulate":
        warnings.warn(
            "l1sym.simulate.closed_loop.simulate is deprecated: use l1sym.simulate_loop (the same function)",
            DeprecationWarning,
            stacklevel=2,
        )
        return simulate_loop
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
