"""Monte Carlo and grid sweeps of the sampled-data loop, batched, on every core (``l1sym sweep``).

A sweep spec (:mod:`l1sym.config.sweep`) draws constant uncertainties per run (``f1``, ``f2``,
``input_gain``, ``input_delay``, factors on ``A_m``) and grids design parameters, for any set of laws.

How it runs: per grid point the true plant is built once with the drawn quantities as parameters
(:func:`l1sym.plant.true_plant.true_plant` with ``vary``); the loop of :mod:`l1sym.simulate.loop` carries
each run's plant data in its state (``per_run``).  Per (grid point, law) the loop, its affine form and the
desired response ``y_M`` are built once, as a :class:`~l1sym.simulate.batch.Kit`; tasks -- the kit and a share of
the draws -- run in :mod:`l1sym.simulate.batch`: an affine plant's draws are discretised exactly, all at once (its
Jacobians mapped over the draws, one stacked matrix exponential), and the C kernel runs them, each with its own
coefficients -- draws of different delays in one batch -- reducing each run to its metrics as it goes; any other
plant (a scheduled LTV one) is integrated by RK4 with each run's parameters.  The first task runs in this
process; when the work left is worth it, the rest goes to a process pool (the default; this process works beside
it), or to Dask's ``distributed``; otherwise the sweep runs on here and says why.  Only per-run metrics come back
(or decimated trajectories when asked).  The draws are made once, in the parent, from ``seed``: every executor
gives the same results draw for draw.
"""

from __future__ import annotations

import collections
import csv
import ctypes
import difflib
import itertools
import multiprocessing as mp
import os
import re
import signal
import sys
import time
import uuid
import warnings
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass
from multiprocessing import resource_tracker
from typing import Any

import numpy as np

from .._startup import WORKER_ENV, signals_held
from ..choices import EXECUTORS
from ..config import Config, require_config
from ..config.entries import PREFIX, check_entries, is_entry
from ..config.names import plant_names
from ..config.sweep import (
    ENTRY_DEFAULTS,
    Distribution,
    SweepSpec,
    check_sweep_memory,
    check_sweep_size,
    sweep_bytes,
)
from ..config.values import as_count, check_choice, check_delay_line
from ..design.build import design_from_config
from ..errors import ConfigError, ConfigTypeError, InternalError
from ..plant.sampling import sample_count
from ..plant.sensor import sensor_model
from ..plant.signals import check_signals, reference_samples
from ..plant.true_plant import true_plant_from_config
from ..step.builder import controller_from_config
from ..threads import single_blas
from .affine import affine_coefficients, kernel_available
from .batch import Kit, run_task
from .cache import compiler
from .closed_loop import check_decimate
from .loop import loop_function
from .reference import desired_step

__all__ = [
    "run_sweep",
    "run_tasks",
    "dask_client",
    "SweepResult",
    "run_task",
    "desired_response",
    "EXECUTORS",
    "METRICS",
    "VERDICTS",
    "VARY",
]

#: Per-run metrics: deviation of y from the desired response y_M (paper Eq. 2: A_m with K_r r, no
#: uncertainty) -- its peak and integral --, final tracking error |r - y|, peak |u_a|, divergence.
METRICS = ("peak_deviation", "iae_deviation", "final_error", "max_u_a", "diverged", "diverged_at_s")
#: Per-run verdicts of a run whose loop is linear time-invariant (affine in its state, coefficients constant): the
#: spectral radius of its one-sample transition matrix and ``stable`` (< 1 - UNIT_CIRCLE_TOL); None otherwise.
VERDICTS = ("spectral_radius", "stable")
#: What a sweep may draw as per-run plant parameters, in the order of a run's ``theta`` (then the delay).
VARY = ("f1", "f2", "input_gain", "A_m")
#: Below this much work left (seconds, estimated from the sweep's first task) a sweep runs on in its own process:
#: a spawned worker needs ~0.5 s (busy machine: 1-2 s) to start Python and import NumPy, CasADi and l1sym before
#: its first task, so less work than this would finish before the workers could help (measured:
#: reports/performance.md).
WORKERS_PAY_S = 1.0
#: Seconds per run-sample below any loop's (the seed loop, the smallest, runs at ~24 ns per run-sample in the lanes
#: kernel, measured): a sweep whose run-samples at this speed already reach :data:`WORKERS_PAY_S` spawns its workers
#: before it builds its kits, and they take tasks from the first one on.
FASTEST_RUN_SAMPLE_S = 10e-9
#: How long a stopping pool waits for the lock on its task pipe (seconds): a living worker holds it for one read of
#: a task (~0.5 MB, milliseconds) or until the stop's sentinel reaches it; only a worker killed while holding it
#: keeps it longer, for ever.
POOL_LOCK_S = 5.0


@dataclass
class SweepResult:
    """Per-run records and per (grid point, law) summaries."""

    runs: list[dict[str, Any]]
    summary: list[dict[str, Any]]
    info: dict[str, Any]


def _apply_design(config: Config, point: dict[str, Any]) -> Config:
    ctrl = {}
    n = config.plant.n
    for key, value in point.items():
        if is_entry(key):  # an entry of the true plant: drawn as a fixed value (:func:`_draw`), not designed on
            continue
        if key == "L_p":  # a number times I, or the diagonal
            value = np.diag(np.asarray(value, dtype=float)) if np.ndim(value) == 1 else value * np.eye(n)
        ctrl[key] = value
    return config.replace(controller=ctrl) if ctrl else config


def _draw(
    spec: SweepSpec, config: Config, n: int, m: int, point_index: int, point: dict[str, Any] | None = None
) -> tuple[np.ndarray, tuple, list]:
    """The draws of one grid point, from the seed: ``theta`` rows (draws x (drawn parameters + 1)) -- the drawn
    blocks of :data:`VARY` in that order, then the plant's drawn and gridded entries (``plant.A_p[i,j]``, the
    point's grid value in every row), then a nonlinear plant's drawn parameters, then the input delay --, the
    keys drawn, and a name per column.

    A key the spec does not draw keeps the config's value or expression (an x-dependent ``f`` too: the plant is
    then integrated); only drawn quantities become per-run parameters.
    """
    rng = np.random.default_rng([spec.seed, point_index])
    N = spec.draws
    cols, vary, names = [], [], []
    for key, size in (("f1", m), ("f2", n - m)):
        dist = spec.random.get(key)
        if dist is None:
            continue
        if isinstance(dist, tuple):
            if len(dist) != size:
                raise ConfigError(f"random.{key} lists {len(dist)} distributions; the plant has {size} entries")
            cols.append(np.stack([dd.sample(rng, N) for dd in dist], axis=1))
        else:
            cols.append(_entries(dist, key, rng, N, size))
        vary.append(key)
        names += [f"{key}[{i}]" for i in range(size)]
    dist = spec.random.get("input_gain")
    if dist is not None:
        gains = (
            np.stack([dd.sample(rng, N) for dd in dist], axis=1)
            if isinstance(dist, tuple)
            else _entries(dist, "input_gain", rng, N, m)
        )
        if gains.shape[1] != m:
            raise ConfigError(f"random.input_gain lists {gains.shape[1]} distributions; the plant has {m} inputs")
        diagonal = np.zeros((N, m * m))
        diagonal[:, :: m + 1] = gains  # each run's diag(g), column-major
        cols.append(diagonal)
        vary.append("input_gain")
        names += [f"input_gain[{i},{j}]" for j in range(m) for i in range(m)]
    dist = spec.random.get("A_m")
    if dist is not None:
        if isinstance(dist, tuple):
            raise ConfigError("random.A_m must be one distribution (a relative factor drawn for every entry)")
        cols.append(_entries(dist, "A_m", rng, N, n * n))
        vary.append("A_m")
        names += [f"A_m[{i},{j}]" for j in range(n) for i in range(n)]
    for name, dist in _entry_draws(spec, config, point or {}).items():
        cols.append(dist.sample(rng, N)[:, None])
        vary.append(name)
        names.append(name)
    for name, dist in _parameter_draws(spec, config).items():
        cols.append(dist.sample(rng, N)[:, None])
        vary.append(name)
        names.append(name)
    dist = spec.random.get("input_delay")
    if dist is None:
        cols.append(np.full((N, 1), float(config.uncertainty.input_delay)))
    else:
        if isinstance(dist, tuple):
            raise ConfigError("random.input_delay must be one distribution (the delay is one number)")
        cols.append(dist.sample(rng, N)[:, None])
    names.append("input_delay")
    return np.hstack(cols), tuple(vary), names


def _entry_draws(spec: SweepSpec, config: Config, point: dict[str, Any]) -> dict[str, Distribution]:
    """The plant entries of a grid point, by their ``theta`` name (``plant.A_p[1,2]``): ``[random.plant]``'s
    distributions and the point's ``[grid.plant]`` values (fixed), each checked against the plant."""
    drawn = {PREFIX + name: dist for name, dist in (spec.random.get("plant") or {}).items()}
    gridded = {key: Distribution("fixed", (float(v),)) for key, v in point.items() if is_entry(key)}
    check_entries(list(drawn), config.plant, "random.plant", config.schedule)
    check_entries(list(gridded), config.plant, "grid.plant", config.schedule)
    return {**drawn, **gridded}


def _entries(dist: Distribution, key: str, rng: np.random.Generator, N: int, size: int) -> np.ndarray:
    """``N`` draws of a key's ``size`` entries from one distribution: one draw per run shared by every entry, or
    an independent draw per entry (``dist.entries``, else the key's default :data:`ENTRY_DEFAULTS`)."""
    if not size:
        return np.zeros((N, 0))
    if (dist.entries or ENTRY_DEFAULTS[key]) == "each":
        return dist.sample(rng, N * size).reshape(N, size)
    return np.tile(dist.sample(rng, N)[:, None], (1, size))


def draw_sharing(spec: SweepSpec, n: int, m: int) -> dict[str, str]:
    """How each drawn key of several entries is drawn, in words (the sweep's ``info.drawn`` and its text)."""
    sizes = {"f1": m, "f2": n - m, "input_gain": m, "A_m": n * n}
    out = {}
    for key, size in sizes.items():
        dist = spec.random.get(key)
        if dist is None or size < 2:
            continue
        if isinstance(dist, tuple):
            out[key] = f"a distribution per entry ({size})"
        elif (dist.entries or ENTRY_DEFAULTS[key]) == "each":
            out[key] = f'an independent draw per entry ({size}; entries = "each")'
        else:
            out[key] = f'one draw shared by its {size} entries (entries = "shared")'
    return out


def _parameter_draws(spec: SweepSpec, config: Config) -> dict[str, Distribution]:
    """The spec's ``[random.parameters]``, each name checked against the plant's ``[plant.parameters]``."""
    draws = spec.random.get("parameters") or {}
    if not draws:
        return {}
    nl = config.plant.nonlinear
    if nl is None or not nl.parameters:
        raise ConfigError("[random.parameters] draws a nonlinear plant's [plant.parameters]; this plant has none")
    for name in draws:
        if name not in nl.parameters:
            close = difflib.get_close_matches(name, list(nl.parameters), n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise ConfigError(
                f"random.parameters.{name}: not a parameter of the plant ({', '.join(nl.parameters)}){hint}"
            )
    return draws


def _plant_and_controller(config: Config, law: str, vary: tuple = (), design=None):
    """The true plant (``vary``: its drawn parameters) and the law's controller; ``design``: the config's, built
    here unless given (a sweep builds it once per grid point)."""
    design = design_from_config(config) if design is None else design
    plant = true_plant_from_config(config, design, vary=vary)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        controller = controller_from_config(config, law, design=design)
    return plant, controller


def desired_response(plant, r: np.ndarray, Ts: float, x0: np.ndarray) -> np.ndarray:
    """``y_M`` at the samples (k x m): the design model without uncertainty and with ``u_a = 0`` (paper Eq. 2);
    for ``x0`` (S x n), S initial states, (S x k x m) in one evaluation.

    The step is :func:`l1sym.simulate.reference.desired_step`'s (exact ZOH for an affine design model, RK4 for a
    scheduled one; for a nonlinear plant the design model is its Jacobian at the trim: ``y_M = y* + C x_M`` from
    ``x_M(0) = x0 - x*``), the same step that :func:`l1sym.simulate.reference.desired_output` runs for
    ``simulate``.  The evaluation differs on purpose: here the step is ``mapaccum``ed over the whole run and mapped
    over the initial states in one CasADi call (an ``[x0]`` grid's responses at once: one evaluation per state
    cost a sweep over a grid of 91 of them 20 s), so a start gives the same doubles alone as among many; there a
    single long run goes chunk by chunk through the simulator's runners (the affine kernel), never held whole.
    The two agree to rounding (tests/test_sweep.py: 1e-12 relative).
    """
    step, x_off, y_off = desired_step(plant, Ts)
    k = r.shape[0]
    t = np.arange(k) * Ts
    acc = step.mapaccum("ym_acc", k)
    x0 = np.asarray(x0, dtype=float) - x_off
    if x0.ndim == 1:
        _, y = acc(x0, t.reshape(1, -1), r.T)
        return np.asarray(y, dtype=float).T + y_off
    S = x0.shape[0]
    _, y = acc.map(S)(x0.T, np.tile(t.reshape(1, -1), (1, S)), np.tile(r.T, (1, S)))
    return np.asarray(y, dtype=float).reshape(-1, S, k).transpose(1, 2, 0) + y_off  # [y(start 1) y(start 2) ..]


#: Longest run whose desired response :func:`desired_for_run` computes (one mapaccum: 2e6 samples of the seed case
#: took 5.4 s on the shared 2-core test machine).
DESIRED_MAX_SAMPLES = 2_000_000


def desired_for_run(config: Config, result, design=None) -> np.ndarray | None:
    """``y_M`` (paper Eq. 2) at the rows ``result`` kept (decimated runs included): the design model flown on the
    config's reference at the full rate from ``simulation.x0`` (the trim without one); None beyond
    :data:`DESIRED_MAX_SAMPLES`.  ``design``: the config's, built here unless given."""
    Ts = result.Ts
    rows = np.rint(np.asarray(result.t, dtype=float) / Ts).astype(int)
    k = int(rows[-1]) + 1 if rows.size else 0
    if k == 0 or k > DESIRED_MAX_SAMPLES:
        return None
    plant = true_plant_from_config(config, design)
    r = reference_samples(config.reference, np.arange(k) * Ts, plant.m)
    x0 = plant.trim if config.simulation.x0 is None else np.asarray(config.simulation.x0, dtype=float)
    return desired_response(plant, r, Ts, x0)[rows]


def run_sweep(
    config: Config,
    spec: SweepSpec,
    *,
    executor: str = "process",
    workers: int | None = None,
    scheduler: str | None = None,
    jit: bool | None = None,
    progress: bool = True,
    connect_timeout: float = 10.0,
    external=None,
) -> SweepResult:
    """Run every (grid point, law, draw) of ``spec`` on ``config``.

    Parameters
    ----------
    executor : {'process', 'serial', 'dask'}
    workers : processes for ``process`` (default: the number of cores); tasks per law and grid point
    scheduler : Dask scheduler address for ``dask`` (``tcp://host:port``), or a ``distributed.Client``
    jit : compile the batched loops to C (default: when a C compiler is on the PATH)
    connect_timeout : seconds to wait for the Dask scheduler before giving up
    external : ``--sil``'s :class:`l1sym.codegen.sil.SILStep` (``external.prepare(controller)`` gives a picklable
        ``recipe(batch) -> ExternalStep``): every run steps it instead of the Python step, a Python loop per
        sample (:mod:`l1sym.simulate.external`); ``info.controller`` is then ``c``
    """
    require_config(config, "run_sweep")
    if not isinstance(spec, SweepSpec):
        raise ConfigTypeError(
            f"run_sweep needs a SweepSpec (from load_sweep_spec or sweep_spec_from_dict); got {type(spec).__name__}"
        )
    check_choice(executor, "executor", EXECUTORS, parameter=True)
    if workers is not None:
        workers = as_count(workers, "workers", 1, 4096, parameter=True)
    if scheduler is not None and executor != "dask":  # it was silently ignored
        raise ConfigError(
            f"scheduler is for executor 'dask'; with executor {executor!r} the sweep would not use it",
            parameter="scheduler",
        )
    # before any work; the timeout is also how long the sweep waits without a worker (one killed mid-sweep)
    client = (*_dask_client(scheduler, connect_timeout), connect_timeout) if executor == "dask" else None
    # distributed's loggers quiet while the sweep runs on Dask: a client that lost its scheduler logs its
    # reconnection's tracebacks (36 lines before the one of l1sym)
    with _quiet_dask() if client is not None else nullcontext():
        try:
            return _run(config, spec, executor, workers, client, jit, progress, external)
        finally:
            if client is not None and client[1]:
                client[0].close()


def _point_runs(spec: SweepSpec, config: Config, plant, theta: np.ndarray, k: int):
    """The runs of one grid point: ``theta`` per run, each run's initial state (None: all start at the config's)
    and the desired response: k x m shared, or ``(y_M, start)``: one per initial state (starts x k x m) and each
    run's start (runs,), never one per run (1000 draws x 100 starts of 10^4 samples were 8 GB).

    With ``[x0]`` every initial state of the product of its lists runs every draw (state-major).
    """
    Ts = config.controller.Ts
    r = reference_samples(config.reference, np.arange(k) * Ts, plant.m)
    x0 = plant.trim if config.simulation.x0 is None else np.asarray(config.simulation.x0, dtype=float)
    if not spec.x0:
        return theta, None, desired_response(plant, r, Ts, x0)
    states = list(plant_names(config.plant).states)
    for name in spec.x0:
        if name not in states:
            close = difflib.get_close_matches(name, states, n=1)
            raise ConfigError(
                f"x0.{name}: not a state of the plant ({', '.join(states)})"
                + (f"; did you mean {close[0]!r}?" if close else "")
            )
    rows = []
    for values in itertools.product(*spec.x0.values()):
        s = x0.copy()
        for name, v in zip(spec.x0, values):
            s[states.index(name)] = v
        rows.append(s)
    starts = np.array(rows)
    y_M = desired_response(plant, r, Ts, starts)
    N = theta.shape[0]
    which = np.repeat(np.arange(len(starts)), N)
    return np.tile(theta, (len(starts), 1)), starts[which], (y_M, which)


def _check_point(spec: SweepSpec, config: Config, plant, theta: np.ndarray, k: int, t_final: float) -> None:
    """Refuse a grid point whose runs cannot be made, before any work: a run shorter than one sample, a delay as
    long as the run or longer than the delay line may hold, an expression that is not finite or out of its
    field's range, an x0 of the wrong length (the checks ``simulate`` makes)."""
    Ts = config.controller.Ts
    if k < 2:
        raise ConfigError(f"the sweep's t_final ({t_final:g} s) must cover at least one sample period (Ts = {Ts:g} s)")
    if spec.decimate:  # as simulate's --decimate (a sweep took 1e9 and kept t = 0 alone)
        check_decimate(spec.decimate, k)
    name = "random.input_delay" if "input_delay" in spec.random else "uncertainty.input_delay"
    if np.any(theta[:, -1] >= t_final):
        raise ConfigError(f"{name} draws delays as long as the run ({t_final:g} s)")
    check_delay_line(float(theta[:, -1].max()), Ts, name)
    check_signals(config, plant, k, Ts)


def _kit(
    cfg: Config, law: str, vary: tuple, lags: int, jit: bool, spec: SweepSpec, r, y_M, x0s, external=None, design=None
) -> Kit:
    """The :class:`~l1sym.simulate.batch.Kit` of one (grid point, law): the loop built once, its affine form when
    the kernel can run it, the reference and what every run starts from (shared, or None: per run, in the
    tasks); with ``external`` the plant's loop alone and the recipe of the step beside it.  ``design``: the grid
    point's (built here unless given)."""
    plant, controller = _plant_and_controller(cfg, law, vary, design)
    sensor = sensor_model(cfg.sensor, plant.n, controller.Ts)
    loop, plan = loop_function(controller, plant, lags=lags, per_run=True, external=external is not None, sensor=sensor)
    form = None
    if external is not None:
        x0 = plant.trim if cfg.simulation.x0 is None else np.asarray(cfg.simulation.x0, dtype=float)
        # the verdicts from the law's own closed loop (the generated C steps the same law: --sil)
        lti = None
        if plan.integrator == "exact-zoh":
            law_loop, law_plan = loop_function(controller, plant, lags=lags, per_run=True)
            lti = affine_coefficients(law_loop, law_plan.per_run)
        return Kit(
            plan=plan,
            jacobians=plant.jacobians(),
            form=None,
            loop=loop,
            n=plant.n,
            m=plant.m,
            n_q=0,
            Ts=controller.Ts,
            r=r,
            r_out=r + plant.trim_output,
            y_M=y_M if x0s is None else None,
            z0=np.concatenate([x0, plant.actuator_state()]) if x0s is None else None,
            jit=bool(jit),
            decimate=spec.decimate,
            batch=spec.batch,
            external=external.prepare(controller),
            trim=plant.trim,
            p_of_t=plant.p_of_t if controller.scheduled else None,
            lti=lti,
            key=uuid.uuid4().hex,
        )
    # an LTI loop's affine form gives each run's stability verdict, also where the loop Function runs it (None for a
    # loop that is not exactly affine: a quantising sensor's floor, a step of the state; no Jacobian verdict then)
    lti = affine_coefficients(loop, plan.per_run) if plan.integrator == "exact-zoh" else None
    if jit and kernel_available():
        form = lti
    x0 = plant.trim if cfg.simulation.x0 is None else np.asarray(cfg.simulation.x0, dtype=float)
    # a noisy sensor's samples ride after the reference: every run sees the [sensor] seed's noise
    r_in = np.hstack([r, sensor.noise(0, r.shape[0])]) if sensor is not None and sensor.noisy else r
    return Kit(
        plan=plan,
        jacobians=plant.jacobians(),
        form=form,
        loop=None if form is not None else loop,
        n=plant.n,
        m=plant.m,
        n_q=controller.n_q,
        Ts=controller.Ts,
        r=r_in,
        r_out=r + plant.trim_output,
        y_M=y_M if x0s is None else None,
        z0=_start(x0, controller, plant, sensor) if x0s is None else None,
        jit=bool(jit),
        decimate=spec.decimate,
        batch=spec.batch,
        lti=lti,
        key=uuid.uuid4().hex,  # a worker keeps what it builds for this kit's batches for its next task of it
    )


def _starts(cfg: Config, law: str, vary: tuple, x0s: np.ndarray, external=None, design=None) -> np.ndarray:
    """Each run's ``[x0; q0]`` (runs x (n + n_q)) for an ``[x0]`` grid: the controller starts at its run's state
    (``x0`` alone with an external step, which starts its own)."""
    plant, controller = _plant_and_controller(cfg, law, vary, design)
    if external is not None:  # the plant's and its actuators' states: the external step starts its own
        xa0 = plant.actuator_state()
        return np.stack([np.concatenate([x, xa0]) for x in np.asarray(x0s, dtype=float)])
    sensor = sensor_model(cfg.sensor, plant.n, controller.Ts)
    return np.stack([_start(x, controller, plant, sensor) for x in x0s])


def _start(x0: np.ndarray, controller, plant, sensor) -> np.ndarray:
    """``[x0; x_a0; q0; sensor0]``: a run's plant, actuators, controller and sensor (at rest at ``x0``) before its
    first sample."""
    parts = [x0, plant.actuator_state(), controller.initial_state(x0 - plant.trim)]
    return np.concatenate(parts + ([sensor.start(x0)] if sensor is not None else []))


#: Draws per task at most when the kernel's tasks go to several processes: the pool's end waits for the tasks in
#: flight (two per worker), so a task of a fifth of a second or less (512 seed draws of 10^4 samples) keeps that
#: wait short, and a task of 256-1024 draws costs the same per draw (measured, the kit's maps and runner kept by the
#: process between its tasks).
PARALLEL_TASK_DRAWS = 512


def _task_size(kit: Kit, total: int, workers: int) -> int:
    """Draws per task: at most a batch; for the kernel at least 4 tasks per process when there are enough draws
    (balance: its tasks cost little to start), and at most :data:`PARALLEL_TASK_DRAWS` with several processes;
    for the loop Function as few as the batch and the processes allow (each task builds and compiles its mapped
    loop, ~0.3 s), split evenly."""
    batch = kit.batch_size(total)
    if kit.form is not None and not kit.decimate:
        tasks = max(-(-total // batch), 4 * workers if workers > 1 else 1)
        if workers > 1:
            tasks = max(tasks, -(-total // PARALLEL_TASK_DRAWS))
    else:
        tasks = max(-(-total // batch), min(total, workers))
    return max(1, -(-total // tasks))


def _run(
    config: Config,
    spec: SweepSpec,
    executor: str,
    workers: int | None,
    client,
    jit: bool | None,
    progress: bool,
    external=None,
) -> SweepResult:
    """:func:`run_sweep` once the executor is reachable."""
    if jit is None:
        jit = compiler() is not None
    t_final = spec.t_final or config.simulation.t_final
    workers = workers or os.cpu_count() or 1
    # a sweep whose size alone says that workers pay spawns them now: their start-up (Python, NumPy, CasADi,
    # SciPy, l1sym: ~0.7 s) overlaps this process's design and kits, not its tasks (measured)
    runs = spec.draws * spec.starts() * len(spec.design_points()) * len(spec.laws)
    pays = runs * sample_count(t_final, config.controller.Ts) * FASTEST_RUN_SAMPLE_S >= WORKERS_PAY_S
    pool = None
    if executor == "process" and pays and min(workers - 1, runs - 1) > 0:
        pool = _start_pool(min(workers - 1, runs - 1))
    try:
        return _sweep_runs(
            config, spec, executor, workers, client, jit, progress, external, t_final, pool, pays and runs > 1
        )
    except BaseException:
        if pool is not None:  # (a pool that _execute stopped or closed already: stopping it again does nothing)
            _stop_pool(pool)
        raise


def _sweep_runs(config, spec, executor, workers, client, jit, progress, external, t_final, pool, sized) -> SweepResult:
    """:func:`_run` with the workers (if any) already starting: the kits, the tasks and their results (``sized``:
    the sweep's size says that workers pay, so no first task times it)."""
    tasks: list[dict[str, Any]] = []
    meta: list[dict[str, Any]] = []
    points: list[dict[str, Any]] = []
    held = 0.0
    for pi, point in enumerate(spec.design_points()):
        cfg = _apply_design(config, point)
        design = design_from_config(cfg)  # once per grid point: its plant here, its laws' kits below
        plant = true_plant_from_config(cfg, design)
        n, m, Ts = plant.n, plant.m, cfg.controller.Ts
        k = sample_count(t_final, Ts)
        check_sweep_size(spec, k)
        held += sweep_bytes(spec, k, n, m)
        check_sweep_memory(spec, held)
        theta, vary, theta_names = _draw(spec, cfg, n, m, pi, point)
        _check_point(spec, cfg, plant, theta, k, t_final)
        lags = int(np.floor(theta[:, -1].max() / Ts + 1e-9)) + 1
        theta, x0s, y_M = _point_runs(spec, cfg, plant, theta, k)
        r = reference_samples(cfg.reference, np.arange(k) * Ts, m)
        points.append({"point": pi, "design": point, "samples_per_run": k, "Ts": Ts, "theta": theta_names})
        drawn = draw_sharing(spec, n, m)
        total = theta.shape[0]
        for law in spec.laws:
            kit = _kit(cfg, law, vary, lags, jit, spec, r, y_M, x0s, external, design)
            starts = None if x0s is None else _starts(cfg, law, vary, x0s, external, design)
            per = _task_size(kit, total, 1 if executor == "serial" else workers)
            for b0 in range(0, total, per):
                sel = slice(b0, min(b0 + per, total))
                task = {"kit": kit, "theta": theta[sel], "index": len(tasks)}
                if starts is not None:  # the desired responses of the task's starts (a view) and each run's
                    y_all, which = y_M
                    lo, hi = which[sel.start], which[sel.stop - 1] + 1
                    task.update(z0=starts[sel], y_M=y_all[lo:hi], y_M_of=which[sel] - lo)
                tasks.append(task)
                meta.append(
                    {
                        "point": pi,
                        "design": point,
                        "law": law,
                        "draws": list(range(sel.start, sel.stop)),
                        "theta": theta[sel],
                        "x0": None if x0s is None else x0s[sel],
                    }
                )
    start = time.perf_counter()
    results, ran = _execute(tasks, executor, workers, client, progress, pool=pool, sized=sized)
    wall = time.perf_counter() - start
    runs = []
    for res, mt in zip(results, meta):  # (the task's columns as lists once: 40,000 runs' records took 0.5 s so)
        head = {"point": mt["point"], **{f"design.{k}": v for k, v in mt["design"].items()}, "law": mt["law"]}
        thetas = mt["theta"].tolist()
        x0s = None if mt["x0"] is None else mt["x0"].tolist()
        trajectories = res.get("trajectories")
        for j, met in enumerate(res["metrics"]):
            th = thetas[j]
            rec = {**head, "draw": mt["draws"][j], "tau": th[-1], "theta": th, **met}
            if x0s is not None:
                rec["x0"] = x0s[j]
            if trajectories:
                rec["trajectory"] = trajectories[j]
            runs.append(rec)
    info = {
        "executor": ran["executor"],
        "executor_requested": executor,
        "executor_note": ran["note"],
        "workers": ran["workers"],
        "jit": jit,
        "wall_s": wall,
        "runs": len(runs),
        "runs_per_s": len(runs) / wall if wall > 0 else None,
        "t_final": t_final,
        "samples_per_run": points[0]["samples_per_run"] if len({p["samples_per_run"] for p in points}) == 1 else None,
        "points": points,
        "theta": points[0]["theta"],
        "drawn": drawn,
        "batch": max((r["batch"] for r in results), default=None),
        "integrator": results[0]["integrator"] if results else None,
        "kernel": results[0]["kernel"] if results else None,
        "controller": "python" if external is None else "c",
        # every run flies the [sensor]; with noise all of them see its seed's noise (common random numbers)
        "sensor": None if config.sensor is None else {"seed": config.sensor.seed, "common_noise": True},
    }
    if external is not None:
        info["controller_real"] = getattr(external, "real", None)
        info["controller_faults"] = sum(r.get("controller_faults", 0) for r in results)
    return SweepResult(runs, summarize(runs), info)


def run_tasks(
    tasks: list[dict[str, Any]],
    fn,
    *,
    executor: str = "process",
    workers: int | None = None,
    scheduler=None,
    progress: bool = True,
    connect_timeout: float = 10.0,
    desc: str = "tasks",
) -> list[Any]:
    """``fn(task)`` for every task (a dict with its ``index`` in ``tasks``; ``fn`` a top-level function returning
    a dict with that ``index``) on the sweep's executors: serially, in a process pool of ``workers`` (one BLAS
    thread each), or on a Dask scheduler; results in the tasks' order.  ``l1sym tune`` runs its design points'
    analyses this way."""
    check_choice(executor, "executor", EXECUTORS, parameter=True)
    if workers is not None:
        workers = as_count(workers, "workers", 1, 4096, parameter=True)
    client = (*_dask_client(scheduler, connect_timeout), connect_timeout) if executor == "dask" else None
    try:
        return _execute(tasks, executor, workers or os.cpu_count() or 1, client, progress, fn, desc)[0]
    finally:
        if client is not None and client[1]:
            client[0].close()


#: A pool worker's one-BLAS-thread context, entered by :func:`_worker_start` and left with the process.
_WORKER_BLAS: Any = None


def _worker_start(parent: int) -> None:
    """Worker start-up: one BLAS thread (with a thread per core in every worker, two workers on two cores
    ran 3x slower than one, measured); SIGINT left to the parent (it stops the pool); on Linux the worker
    is killed when its parent dies, however it dies (prctl PR_SET_PDEATHSIG), and quits at once if the
    parent died while it was starting.  The worker starts with SIGINT blocked (the parent's mask while it
    spawned): ignoring it discards a Ctrl-C held meanwhile, and it is unblocked only then."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    if sys.platform.startswith("linux"):
        try:
            ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, int(signal.SIGKILL))  # PR_SET_PDEATHSIG = 1
        except OSError:
            pass
    if os.getppid() != parent:
        os._exit(0)
    global _WORKER_BLAS
    _WORKER_BLAS = single_blas()  # entered for the worker's life (a bare call of the context manager did nothing)
    _WORKER_BLAS.__enter__()
    # the draws' exact discretisation (l1sym.zoh) imports it in the first task: 0.3 s, here while the parent still
    # builds its kits (a pool spawned by _run) rather than when the worker could run its first task
    import scipy.linalg  # noqa: F401


def _work(task: dict[str, Any]) -> int:
    """A task's work in run-samples (its cost is proportional to them within a kit); a task that is not a
    sweep's (``l1sym tune``'s analyses of a design point) counts as one unit, all alike."""
    if "kit" not in task:
        return 1
    return int(task["theta"].shape[0]) * task["kit"].samples


def _execute(
    tasks: list[dict[str, Any]],
    executor: str,
    workers: int,
    dask,
    progress: bool,
    fn=run_task,
    desc: str = "sweep tasks",
    pool=None,
    sized: bool = False,
) -> tuple[list[Any], dict[str, Any]]:
    """Every task's result (by index) and how they ran: ``{"executor", "workers", "note"}``; ``fn(task)`` is the
    sweep's runs (:func:`~l1sym.simulate.batch.run_task`) or ``l1sym tune``'s analyses of its design points.

    The first task runs here, timed; the work left is estimated from it.  When it is below
    :data:`WORKERS_PAY_S` (or one process was asked for) the sweep goes on here and ``note`` says why; otherwise
    the rest goes to the executor: ``process`` spawns ``workers - 1`` processes, never more than the tasks left,
    and this one works beside them (it takes tasks from the other end of the queue; ``note`` says when fewer
    workers than asked were started, or more than the cores), ``dask`` sends them to the cluster.  A ``pool``
    spawned by the caller (:func:`_run`: a sweep whose size says that workers pay) is fed at once, without the
    timed first task; it is this function's from then on (stopped on any error, closed at the end).  So is a
    Dask cluster when the caller says so (``sized``): every task goes to it at once.
    """
    results: list[Any] = [None] * len(tasks)
    bar = _bar(len(tasks), progress, desc)

    def here(task: dict[str, Any]) -> None:
        results[task["index"]] = fn(task)
        bar.update(1)

    ran: dict[str, Any] = {"executor": "serial", "workers": None, "note": None}
    try:
        pending = list(tasks)
        if executor == "serial" or not pending:
            for task in pending:
                here(task)
            return results, ran
        if pool is not None:  # spawned by the caller: the sweep's size said that workers pay
            _on_pool(pool, pending, here, results, bar, fn, ran, workers, len(tasks))
            pool = None  # closed and joined
            return results, ran
        if executor == "dask" and sized:
            _on_dask(dask, pending, fn, results, bar, ran)
            return results, ran
        start = time.perf_counter()
        first = pending.pop(0)
        here(first)
        spent = time.perf_counter() - start
        left = spent * sum(_work(t) for t in pending) / max(1, _work(first))
        if executor == "process" and workers == 1:
            ran["note"] = "one worker asked for: the sweep ran in this process"
        elif left < WORKERS_PAY_S:
            ran["note"] = (
                f"ran in this process: the work left after the first task ({spent:.2g} s) was estimated at "
                f"{left:.2g} s, less than the {WORKERS_PAY_S:g} s from which {executor} workers pay their start-up"
            )
        if ran["note"] is not None:
            for task in pending:
                here(task)
        elif executor == "process":
            # never a process without a task: this one and one per task left at most
            pool = _start_pool(min(workers - 1, len(pending)))
            _on_pool(pool, pending, here, results, bar, fn, ran, workers, len(tasks))
            pool = None  # closed and joined
        else:
            _on_dask(dask, pending, fn, results, bar, ran)
    finally:
        if pool is not None:  # an error or a signal while the workers were busy: stop them now, not after their tasks
            _stop_pool(pool)
        bar.close()
    return results, ran


def _on_dask(dask, pending: list[dict[str, Any]], fn, results: list[Any], bar, ran: dict[str, Any]) -> None:
    """Run ``pending`` on the Dask cluster of ``dask`` (its client, whether it is ours, its timeout)."""
    ran.update(executor="dask", workers=len(dask[0].scheduler_info().get("workers", {})) or None)
    futures = dask[0].map(fn, pending, pure=False)
    # (run_sweep's and run_tasks' clients carry the timeout: how long to wait without a worker)
    for res in _dask_completed(dask[0], futures, dask[2] if len(dask) > 2 else 10.0):
        results[res["index"]] = res
        bar.update(1)


def _on_pool(pool, pending, here, results: list[Any], bar, fn, ran: dict[str, Any], workers: int, tasks: int) -> None:
    """Run ``pending`` on ``pool``'s workers and this process (:func:`_feed_pool`); ``ran`` says how, with a note
    when fewer workers than asked were started, or more than the cores."""
    children = pool._processes
    ran.update(executor="process", workers=children + 1)
    cores = os.cpu_count() or 1
    if children + 1 < workers:
        ran["note"] = (
            f"{children + 1} of the {workers} workers asked for: the sweep had {tasks} tasks "
            "(a worker without one is not started)"
        )
    elif workers > cores:
        ran["note"] = f"{workers} workers on {cores} cores, as asked: they share the cores"
    _feed_pool(pool, pending, here, results, bar, fn)


_POOL: list[type] = []


def _pool_class() -> type:
    """``multiprocessing.Pool`` whose ``terminate()`` cannot wait for ever on its own task handler (made at the
    first sweep with workers: ``multiprocessing.pool`` is not imported with l1sym).

    ``terminate()`` sets the pool's threads to stop, then drains the task pipe so that the task handler, which
    may be blocked writing a task (a sweep's task is ~0.5 MB pickled, the pipe holds 64 KiB), gets to see the
    stop and leave; it joins the task handler after the workers are stopped.  CPython's drain
    (``Pool._help_stuff_finish``, 3.8 to 3.13) stops at the first moment the pipe is empty: a task handler that
    had taken the next task before the stop and was pickling it then wrote it into a pipe that no process read
    any more, and ``terminate()`` joined it for ever -- the hang of a Ctrl-C to a sweep (2 of 30 stressed
    Ctrl-Cs in the first 80 ms after the workers appeared; py-spy: the main thread in ``Pool._terminate_pool``'s
    ``task_handler.join()``, the task handler in ``Connection._send``; reproduced at will by holding the task
    handler's first write until the stop, tests/test_signals.py).  This drain goes on until the task handler
    has left.  The pipe's read lock is taken first as CPython does (no worker takes a task meanwhile), with a
    deadline: a worker killed while it held it (by the out-of-memory killer, say) never gives it back, and the
    workers are stopped anyway.
    """
    if not _POOL:
        import multiprocessing.pool

        class Pool(multiprocessing.pool.Pool):
            @staticmethod
            def _help_stuff_finish(inqueue, task_handler, size):  # noqa: ARG004
                inqueue._rlock.acquire(timeout=POOL_LOCK_S)
                while task_handler.is_alive():
                    if inqueue._reader.poll(0.05):
                        inqueue._reader.recv_bytes()

        _POOL.append(Pool)
    return _POOL[0]


def _start_pool(children: int):
    """A ``multiprocessing.Pool`` of ``children`` spawned workers (:func:`_pool_class`), started with SIGINT
    blocked.

    ``multiprocessing.Pool`` rather than ``concurrent.futures``: on an error, SIGINT or SIGTERM its
    ``terminate()`` stops the workers at once and drains its own task queue, where the executor's feeder thread
    was measured blocked on a pipe to dead workers, hanging the command after a SIGTERM.
    """
    # the workers are spawned with SIGINT blocked: they inherit the mask (fork and exec keep it), so a Ctrl-C to
    # the group reaches the parent only, even a worker still starting its interpreter; the parent holds a Ctrl-C
    # or SIGTERM meanwhile and raises it once the pool is made (signals_held: its handlers swapped, since a mask does
    # not hold a signal that another thread receives).  SIGTERM is not blocked: it is how terminate() stops a
    # worker.  multiprocessing's resource tracker is started first: its start unblocks SIGINT and SIGTERM in the
    # calling thread, and started by the pool's first lock (inside Pool()) it undid the mask before the workers
    # were spawned -- a Ctrl-C then printed the traceback of a worker importing site or the editable finder
    # (25 of 47 stressed Ctrl-Cs in the first 0.2 s after the workers appeared)
    if os.name == "posix":
        resource_tracker.ensure_running()
    # and with l1sym._startup.WORKER_ENV naming this process: a worker ignores SIGINT from its first import of l1sym
    # on (the spawn imports l1sym.cli and the task's modules before the initializer runs)
    marked = os.environ.get(WORKER_ENV)
    pool = None
    try:
        with signals_held(blocked=(signal.SIGINT,)):
            try:
                os.environ[WORKER_ENV] = str(os.getpid())
                pool = _pool_class()(
                    children, initializer=_worker_start, initargs=(os.getpid(),), context=mp.get_context("spawn")
                )
            finally:
                if marked is None:
                    os.environ.pop(WORKER_ENV, None)
                else:
                    os.environ[WORKER_ENV] = marked
    except BaseException:  # a signal held over the spawn, raised once the pool is made: the workers stop with it
        if pool is not None:
            _stop_pool(pool)
        raise
    return pool


def _stop_pool(pool) -> None:
    """Stop the workers now, whatever they are doing (a pool stopped or closed and joined before: nothing)."""
    pool.terminate()
    pool.join()


def _feed_pool(pool, pending: list[dict[str, Any]], here, results: list[Any], bar, fn=run_task) -> None:
    """Run ``pending`` on ``pool``'s workers and this process: the workers take tasks from the front of the queue,
    this process from the back, until none is left.  Each worker has two tasks in flight, the one it runs and the
    next, and a finished task's successor is sent from the pool's result thread at once (sent between this
    process's own tasks, a worker waited for them: 1.2 s idle in a 5.6 s sweep, measured).  A Pool replaces a
    worker that died (killed by the out-of-memory killer, say) and would wait for its task for ever; here that is
    an error.  On any error, SIGINT or SIGTERM the pool is stopped at once (the caller's ``finally``); otherwise it
    is closed and joined.
    """
    import queue as queues  # (only a sweep with workers needs it)
    import threading

    lock = threading.Lock()
    left = collections.deque(pending)
    done: queues.SimpleQueue = queues.SimpleQueue()  # (index, result, exception) of each finished task
    sent = [0]

    def send() -> None:  # the next task from the front to a worker, if any (main thread and result thread)
        with lock:
            if not left:
                return
            task = left.popleft()
            sent[0] += 1
        index = task["index"]
        try:
            pool.apply_async(
                fn,
                (task,),
                callback=lambda res: finished(index, res, None),
                error_callback=lambda exc: finished(index, None, exc),
            )
        except Exception as exc:  # noqa: BLE001  (the pool stopped meanwhile: the main thread raises it)
            done.put((index, None, exc))

    def finished(index: int, res: Any, exc: BaseException | None) -> None:  # in the pool's result thread
        done.put((index, res, exc))
        if exc is None:
            send()

    received = 0

    def receive(item) -> None:
        nonlocal received
        index, res, exc = item
        received += 1
        if exc is not None:
            raise exc  # a worker's exception, raised here
        results[index] = res
        bar.update(1)

    pids = {p.pid for p in getattr(pool, "_pool", [])}
    for _ in range(2 * pool._processes):
        send()
    while True:
        while True:
            try:
                item = done.get_nowait()
            except queues.Empty:
                break
            receive(item)
        with lock:
            task = left.pop() if left else None
            finished_all = task is None and received == sent[0]
        if task is not None:
            here(task)
            continue
        if finished_all:
            break
        try:
            receive(done.get(timeout=0.5))
        except queues.Empty:
            if pids and {p.pid for p in getattr(pool, "_pool", [])} != pids:
                raise RuntimeError(
                    "a sweep worker process died while running (killed, e.g. by the out-of-memory killer?); "
                    "fewer draws per batch (spec batch) or fewer workers need less memory"
                ) from None
    pool.close()
    pool.join()


def _count_unstable(rs: list[dict[str, Any]]) -> int | None:
    """Runs whose LTI loop is not asymptotically stable; None when no run of the group has a verdict."""
    judged = [r.get("stable") for r in rs if r.get("stable") is not None]
    return int(sum(not v for v in judged)) if judged else None


def summarize(runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per (grid point, law): worst case, mean and percentiles of each metric, the diverged count and, apart,
    the unstable count (None where the loop is not LTI: no verdict) with the largest spectral radius."""
    groups: dict[tuple, list] = {}
    for r in runs:
        groups.setdefault((r["point"], r["law"]), []).append(r)
    out = []
    for (point, law), rs in sorted(groups.items()):
        diverged = np.array([bool(r["diverged"]) for r in rs], dtype=bool)
        row = {
            "point": point,
            "law": law,
            **{k: v for k, v in rs[0].items() if k.startswith("design.")},
            "runs": len(rs),
            "diverged": int(diverged.sum()),
            # counted apart from diverged: an unstable loop may not have grown past the bounds by t_final
            "unstable": _count_unstable(rs),
            "spectral_radius_max": max(
                (r["spectral_radius"] for r in rs if r.get("spectral_radius") is not None), default=None
            ),
        }
        for metric in ("peak_deviation", "iae_deviation", "final_error", "max_u_a"):
            # None (a run without the metric) is NaN here, dropped below with the runs' own NaN
            v = np.array([r[metric] for r in rs], dtype=float)[~diverged]
            v = v[np.isfinite(v)]
            if v.size:
                row[metric] = {
                    "worst": float(v.max()),
                    "mean": float(v.mean()),
                    **{f"p{q}": float(np.percentile(v, q)) for q in (50, 95, 99)},
                }
            else:
                row[metric] = None
        out.append(row)
    return out


def _bar(total: int, progress: bool, desc: str = "sweep tasks"):
    from tqdm import tqdm  # here: the progress bar's import (40 ms) only when a sweep runs

    return tqdm(total=total, desc=desc, disable=not progress, file=sys.stderr)


def _dask_client(scheduler, timeout: float = 10.0) -> tuple[Any, bool]:
    """A ``distributed.Client`` on ``scheduler`` (an address or a client), given up after ``timeout`` s.

    An address is probed first (:func:`_probe_scheduler`): Dask's own handshake waits without a limit on a
    peer that accepts the connection and stays silent, and reads a stranger's bytes as a frame length.
    """
    try:
        from distributed import Client  # optional: pip install 'l1sym[dask]'
    except ImportError:
        raise ConfigError(
            "executor 'dask' needs Dask's distributed: pip install 'l1sym[dask]'", parameter="executor"
        ) from None
    if scheduler is None:
        raise ConfigError("executor 'dask' needs a scheduler address (e.g. tcp://127.0.0.1:8786)", parameter="executor")
    if not isinstance(scheduler, str):
        return _with_a_worker(scheduler, False, timeout)
    # scheme://host[:port], one trailing / allowed (the same address); a host is a name, IPv4 or [IPv6]: an
    # address Dask cannot parse (tcp://h:87:86) or a port out of range (99999) was reported as a timeout or as
    # "not a Dask scheduler"
    address = re.fullmatch(r"([a-z]+)://(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9._-]+)(?::(\d{1,5}))?/?", scheduler)
    if address is None:
        raise ConfigError(
            f"scheduler must be an address such as tcp://127.0.0.1:8786 (scheme://host:port); got {scheduler!r}",
            parameter="scheduler",
        )
    if address.group(3) is not None and not 1 <= int(address.group(3)) <= 65535:
        raise ConfigError(
            f"scheduler {scheduler!r}: port {int(address.group(3))} is not a TCP port (1 to 65535)",
            parameter="scheduler",
        )
    scheduler = scheduler.rstrip("/")
    if not scheduler.startswith(("tcp://", "ws://")):
        raise ConfigError(
            f"scheduler {scheduler!r}: the command line reaches a scheduler by tcp:// or ws:// only "
            "(tls, wss, ucx and inproc need security settings, a transport or the same process; pass a "
            "distributed.Client to run_sweep instead)",
            parameter="scheduler",
        )
    if not (0.0 < timeout <= 3600.0):
        raise ConfigError(f"connect_timeout must be in (0, 3600] s; got {timeout:g}", parameter="connect_timeout")
    import logging  # with Dask's distributed (optional) only: its loggers quietened while connecting

    quiet = logging.getLogger("distributed")
    level = quiet.level
    quiet.setLevel(logging.CRITICAL)
    try:
        _probe_scheduler(scheduler, timeout)
    finally:
        quiet.setLevel(level)
    quiet.setLevel(logging.CRITICAL)
    try:
        client = Client(scheduler, timeout=timeout)
    except (OSError, TimeoutError) as exc:
        raise ConfigError(
            f"scheduler {scheduler}: no Dask scheduler answered within {timeout:g} s ({type(exc).__name__})",
            parameter="scheduler",
        ) from None
    except ValueError as exc:
        raise ConfigError(f"scheduler {scheduler!r} is not a usable address: {exc}", parameter="scheduler") from None
    finally:
        quiet.setLevel(level)
    return _with_a_worker(client, True, timeout)


def _with_a_worker(client, owned: bool, timeout: float) -> tuple[Any, bool]:
    """``(client, owned)`` once the scheduler has a worker, waited for ``timeout`` s: a scheduler without one
    takes the tasks and waits for ever (the client closed, when ours, and ConfigError)."""
    try:
        client.wait_for_workers(1, timeout=timeout)
    except (OSError, TimeoutError):
        address = getattr(getattr(client, "scheduler", None), "address", None) or "?"
        if owned:
            client.close()
        raise ConfigError(
            f"scheduler {address}: no Dask worker joined it within {timeout:g} s (start one: dask worker {address})",
            parameter="scheduler",
        ) from None
    return client, owned


def _probe_scheduler(address: str, timeout: float) -> None:
    """Connect to ``address`` and complete Dask's handshake within ``timeout`` s, or raise ConfigError.

    Runs on a private event loop in a thread of its own (the caller may be inside a running loop); the
    whole exchange is under one deadline, so a silent listener fails in ``timeout`` s, and anything that
    is not a Dask peer (an HTTP server, random bytes read as a frame length) fails as such.
    """
    import asyncio  # with Dask's distributed (optional) only: no event loop for the other executors
    from concurrent.futures import ThreadPoolExecutor

    from distributed.comm import connect  # optional: only with executor 'dask'

    async def probe():
        comm = await asyncio.wait_for(connect(address, timeout=timeout), timeout)
        await comm.close()

    with ThreadPoolExecutor(1) as pool:
        try:
            pool.submit(asyncio.run, probe()).result()
        except (OSError, TimeoutError) as exc:
            if isinstance(exc, asyncio.TimeoutError) or "Timed out" in str(exc) or "refused" in str(exc).lower():
                raise ConfigError(
                    f"scheduler {address}: no Dask scheduler answered within {timeout:g} s ({type(exc).__name__})",
                    parameter="scheduler",
                ) from None
            raise ConfigError(
                f"scheduler {address}: not a Dask scheduler ({type(exc).__name__}: {str(exc)[:120]})",
                parameter="scheduler",
            ) from None
        except Exception as exc:  # noqa: BLE001  (a stranger's bytes: MemoryError, a decode error, ...)
            raise ConfigError(
                f"scheduler {address}: not a Dask scheduler (its reply is not Dask's handshake: {type(exc).__name__})",
                parameter="scheduler",
            ) from None


def dask_client(scheduler, timeout: float = 10.0):
    """``(client, owned)``: a ``distributed.Client`` on ``scheduler`` (an address, probed first, or a client), and
    whether the caller must close it (see :func:`_dask_client`)."""
    return _dask_client(scheduler, timeout)


@contextmanager
def _quiet_dask():
    """``distributed``'s loggers quiet (critical only): each of them, since Dask's configuration gives some
    (``distributed.client``) a level of their own."""
    import logging

    names = ["distributed"] + [n for n in logging.root.manager.loggerDict if n.startswith("distributed.")]
    levels = {n: logging.getLogger(n).level for n in names}
    for n in names:
        logging.getLogger(n).setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        for n, level in levels.items():
            logging.getLogger(n).setLevel(level)


def _dask_completed(client, futures, grace: float):
    """The results of ``futures`` as they finish; InternalError when the scheduler has had no worker for ``grace`` s
    with tasks left (its only worker killed: the tasks would wait for ever) or cannot be reached (killed itself) --
    also while a finished task's result is being fetched: a scheduler gone cancels the future, a worker gone with
    the result leaves it to be computed again, so the fetch waits at most a second at a time between the checks."""
    from concurrent.futures import CancelledError

    from distributed import wait  # optional: only with executor 'dask'

    pending, alone_since = set(futures), None

    def gone(exc):
        return InternalError(
            f"the Dask scheduler went away with {len(pending)} of {len(futures)} tasks unfinished "
            f"({type(exc).__name__})"
        )

    def still_served(unfinished: int) -> None:
        """Raise once the scheduler has had no worker for ``grace`` s (the tasks, and a finished task's result
        kept by a lost worker, would wait for ever); else note when it lost its last."""
        nonlocal alone_since
        try:
            workers = len(client.scheduler_info().get("workers", {}))
        except Exception as exc:  # noqa: BLE001
            raise gone(exc) from None
        if workers:
            alone_since = None
        elif alone_since is None:
            alone_since = time.monotonic()
        elif time.monotonic() - alone_since >= grace:
            raise InternalError(
                f"the Dask scheduler has had no worker for {grace:g} s (its workers were lost) with "
                f"{unfinished} of {len(futures)} tasks unfinished"
            )

    while pending:
        try:
            done, pending = wait(pending, timeout=min(1.0, grace), return_when="FIRST_COMPLETED")
        except TimeoutError:
            done = set()
        except Exception as exc:  # noqa: BLE001  (the connection's own error, whatever it is)
            raise gone(exc) from None
        for fut in done:
            if fut.status == "cancelled":  # the client lost its scheduler
                raise gone(ConnectionError())
            while True:  # a result held by a worker lost before the fetch is computed again: by a worker, if any
                try:
                    res = fut.result(timeout=min(1.0, grace))
                    break
                except CancelledError as exc:  # lost between the wait and the fetch (FutureCancelledError)
                    raise gone(exc) from None
                except TimeoutError:
                    still_served(len(pending) + 1)  # this one unfinished again
            yield res
        if done or not pending:
            alone_since = None
            continue
        still_served(len(pending))


def write_csv(runs: list[dict[str, Any]], fh) -> None:
    """Per-run metrics as CSV on the text file ``fh`` (one row per run; trajectories are not written)."""
    keys = [k for k in runs[0] if k not in ("trajectory", "theta")] if runs else []
    w = csv.DictWriter(fh, fieldnames=keys + ["theta"], extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for r in runs:
        w.writerow({**{k: r[k] for k in keys}, "theta": " ".join(f"{v:.17g}" for v in r["theta"])})
