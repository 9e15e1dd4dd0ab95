"""Benchmark of the performance issue: l1sym beside the strongest plain alternative, side by side in one run.

The alternatives (each checked against l1sym's output before it is timed):

* the **fair numpy loop**: the exact-ZOH closed loop as one affine map ``w+ = A w + B u_k`` (the discrete
  closed-loop matrices of :meth:`l1sym.analysis.linearize.LinearLoops.closed_loop_matrices`, built by the
  linearisation, a different code path from the simulator's), one numpy matrix-vector product per sample,
  the input term of every sample and the outputs each one matrix product;
* the **numpy all-draws batch** for Monte Carlo: every draw's loop matrices stacked, all draws advanced together
  by one stacked ``np.matmul`` per sample (``einsum``, timed beside it, is slower);
* python-control's ``forced_response`` (the same linear closed loop) and ``input_output_response`` (as an
  ``nlsys``) as the library anchors.

Whole commands run in their own process the way a user runs them: the console script, byte-compiled modules (the
benchmark lifts ``PYTHONDONTWRITEBYTECODE`` for them), after one warm-up run (the compile and build caches warm)
unless the row says *cold*.

Writes ``reports/performance.md`` (``l1sym report --bench``, or ``python analysis/bench/bench_performance.py``;
``--quick`` for a short smoke run).  Figures are medians of repeats with (min, max); wall time, this machine.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
import tracemalloc
import warnings
from pathlib import Path

import numpy as np

from l1sym.analysis.linearize import linearize_config
from l1sym.config import config_from_dict, default_config
from l1sym.io.files import write_text_atomic
from l1sym.io.report import machine_line, markdown_table
from l1sym.simulate.closed_loop import simulate_config, simulate_loop
from l1sym.threads import single_blas

ROOT = Path(__file__).resolve().parents[2]
CASES = ROOT / "analysis" / "cases"
QUICK = False
#: The Monte Carlo of the issue: the seed case, input delays drawn up to 4 samples (fractional), A_m factors drawn.
MC = {
    "laws": ["dcgain"],
    "draws": 1000,
    "t_final": 9.999,
    "seed": 3,
    "random": {
        "f1": {"uniform": [-0.1, 0.1]},
        "f2": {"normal": [0.0, 0.002]},
        "input_gain": {"uniform": [0.6, 1.2]},
        "input_delay": {"uniform": [0.0, 0.004]},
        "A_m": {"uniform": [0.95, 1.05]},
    },
}
#: The parallel sweep: the same draws, 48 times as many -- 10-12 s serially here (40,000 draws took 9.95-11.2 s over
#: three runs, once under the target's 10 s: the target is a sweep of at least 10 s).
PARALLEL_DRAWS = 48_000


# -- helpers -----------------------------------------------------------------------------------------------------------
def timed(fn, repeats: int = 3):
    """``(value, median, min, max)`` of ``repeats`` wall-clock calls."""
    times, value = [], None
    for _ in range(1 if QUICK else repeats):
        t0 = time.perf_counter()
        value = fn()
        times.append(time.perf_counter() - t0)
    return value, statistics.median(times), min(times), max(times)


def random_case(n: int, m: int, seed: int = 0, t_final: float = 10.0, Ts: float = 2e-3, **tables) -> dict:
    """A random stable n-state m-input design (A_m Hurwitz by construction), as a config dict."""
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n))
    A -= (np.max(np.linalg.eigvals(A).real) + 1.0) * np.eye(n)
    d = {
        "name": f"rand-{n}x{m}",
        "plant": {"A_m": A.tolist(), "B_1": rng.normal(size=(n, m)).tolist(), "C": rng.normal(size=(m, n)).tolist()},
        "controller": {"law": "dcgain", "Ts": Ts, "omega_matched": 30.0, "omega_unmatched": 15.0},
        "uncertainty": {"f1": [0.05] * m, "f2": 0.001},
        "reference": {"t0": 1.0, "amplitude": [1.0] * m},
        "simulation": {"t_final": t_final},
    }
    for key, values in tables.items():
        d[key] = {**d.get(key, {}), **values}
    return d


def toml_text(d: dict) -> str:
    """A config dict as TOML (numbers, strings, lists and one level of tables)."""

    def value(v):
        if isinstance(v, str):
            return f'"{v}"'
        if isinstance(v, dict):
            return "{" + ", ".join(f"{k} = {value(x)}" for k, x in v.items()) + "}"
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(value(x) for x in v) + "]"
        return repr(float(v)) if isinstance(v, float) else repr(v)

    lines = [f'name = "{d["name"]}"'] if "name" in d else []
    lines += [f"{k} = {value(v)}" for k, v in d.items() if k != "name" and not isinstance(v, dict)]
    for table, values in d.items():
        if isinstance(values, dict):
            lines.append(f"[{table}]")
            lines += [f"{k} = {value(v)}" for k, v in values.items()]
    return "\n".join(lines) + "\n"


def fair_inputs(cfg, k: int) -> tuple[np.ndarray, np.ndarray]:
    """``U`` (k x (m + n)): the reference samples and the constant ``[f1; f2]`` of the run; the fair loop's input."""
    from l1sym.plant.signals import reference_samples

    m, n = cfg.plant.B_1.shape[1], cfg.plant.B_1.shape[0]
    u = cfg.uncertainty
    f = np.concatenate(
        [np.broadcast_to(np.asarray(u.f1, float), (m,)), np.broadcast_to(np.asarray(u.f2, float), (n - m,))]
    )
    r = reference_samples(cfg.reference, np.arange(k) * cfg.controller.Ts, m)
    return np.hstack([r, np.tile(f, (k, 1))]), r


def fair_loop(A, B, C, D, U):
    """The fair alternative: the exact closed loop as an affine map, one matrix-vector product per sample."""
    G = U @ B.T  # every sample's input term: one product
    W = np.empty((U.shape[0], A.shape[0]))
    w = np.zeros(A.shape[0])
    for k in range(U.shape[0]):
        W[k] = w
        w = A @ w + G[k]
    return W @ C.T + U @ D.T  # [y, u_a, sigma_hat] of every sample


def fair_check(cfg, k: int):
    """The fair loop's matrices and inputs for ``cfg`` over ``k`` samples, checked against l1sym's run
    (relative difference of y, u_a, sigma_hat returned)."""
    loops = linearize_config(cfg)
    A, B, C, D = loops.closed_loop_matrices()
    U, _ = fair_inputs(cfg, k)
    out = fair_loop(A, B, C, D, U)
    res = simulate_config(cfg.replace(simulation={"t_final": (k - 1) * cfg.controller.Ts}))
    ref = np.hstack([res.y, res.u_a, res.sigma_hat])
    err = float(np.max(np.abs(out - ref)) / max(1.0, np.max(np.abs(ref))))
    if not err < 1e-8:
        raise AssertionError(f"the fair numpy loop disagrees with l1sym by {err:.3g} on {cfg.name}")
    return (A, B, C, D), err


def per_sample(cfg, matrices, k: int) -> float:
    """The fair loop's wall time per sample over ``k`` samples (median of repeats)."""
    U, _ = fair_inputs(cfg, k)
    with single_blas():
        _, med, _, _ = timed(lambda: fair_loop(*matrices, U), 3)
    return med / k


def _console() -> list[str]:
    script = Path(sys.executable).with_name("l1sym")
    return [str(script)] if script.exists() else [sys.executable, "-m", "l1sym"]


L1SYM = _console()


def command(argv: list[str], cwd: Path, env: dict | None = None, *, cpu: bool = False) -> tuple[float, ...]:
    """Wall time (s) and peak memory (MB) of one command in its own process, byte-compiled modules allowed; with
    ``cpu``, also its user CPU time (s: on a busy machine the steadier measure of the command's own work)."""
    probe = (
        "import resource, subprocess, sys, time; t = time.perf_counter(); "
        "subprocess.run(sys.argv[1:], check=True, capture_output=True); "
        "ru = resource.getrusage(resource.RUSAGE_CHILDREN); print(time.perf_counter() - t, ru.ru_maxrss, ru.ru_utime)"
    )
    full = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    full.update(env or {})
    out = subprocess.run(
        [sys.executable, "-c", probe, *argv], check=True, capture_output=True, text=True, cwd=cwd, env=full
    )
    wall, rss, user = out.stdout.split()
    return (float(wall), float(rss) / 1024.0, float(user)) if cpu else (float(wall), float(rss) / 1024.0)


def timed_command(argv: list[str], cwd: Path, repeats: int = 3, env: dict | None = None, warm: bool = True):
    """``(median, min, max, peak MB)`` of a command run ``repeats`` times (after one warm-up run)."""
    if warm:
        command(argv, cwd, env)
    runs = [command(argv, cwd, env) for _ in range(1 if QUICK else repeats)]
    walls = [w for w, _ in runs]
    return statistics.median(walls), min(walls), max(walls), max(r for _, r in runs)


def biggest_imports(argv: list[str], cwd: Path, count: int = 3) -> str:
    """The ``count`` top-level imports that cost a process the most (``-X importtime``, cumulative, one run): the
    measured reason a start-up target is not met."""
    full = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    full["PYTHONPROFILEIMPORTTIME"] = "1"
    err = subprocess.run(argv, capture_output=True, text=True, cwd=cwd, env=full).stderr
    top = []
    for line in err.splitlines():
        parts = line.split("|")
        if len(parts) == 3 and parts[0].startswith("import time:") and not parts[2].startswith("  "):
            try:
                top.append((int(parts[1]), parts[2].strip()))
            except ValueError:
                continue
    top.sort(reverse=True)
    return ", ".join(f"{name} {us / 1e6:.2g} s" for us, name in top[:count])


@contextlib.contextmanager
def cold_cache():
    """An empty compile and build cache (``L1SYM_CACHE_DIR``) inside the block, the caller's restored after it."""
    old = os.environ.get("L1SYM_CACHE_DIR")
    with tempfile.TemporaryDirectory() as cache:
        os.environ["L1SYM_CACHE_DIR"] = cache
        try:
            yield cache
        finally:
            if old is None:
                os.environ.pop("L1SYM_CACHE_DIR")
            else:
                os.environ["L1SYM_CACHE_DIR"] = old


def _status(ok: bool, why: str = "") -> str:
    return "met" if ok else ("not met" + (f": {why}" if why else ""))


# -- 1. start-up ---------------------------------------------------------------------------------------------------------
def startup_section(work: Path) -> dict:
    """``import l1sym`` and ``l1sym --help`` in their own processes, beside Python itself and ``import numpy``."""
    py = [sys.executable, "-c"]
    rows = {
        "python -c pass": timed_command(py + ["pass"], work, 7),
        "python -c 'import numpy'": timed_command(py + ["import numpy"], work, 7),
        "python -c 'import l1sym'": timed_command(py + ["import l1sym"], work, 7),
        "l1sym --help": timed_command(L1SYM + ["--help"], work, 7),
    }
    why = {
        "import": biggest_imports(py + ["import l1sym"], work),
        "help": biggest_imports(L1SYM + ["--help"], work),
        "simulate": biggest_imports(L1SYM + ["simulate"], work),
        "sweep": None,
    }
    return {"rows": rows, "why": why}


# -- 2. the seed case, 10^6 samples ----------------------------------------------------------------------------------
def seed_section(work: Path) -> dict:
    base = default_config()
    samples = 10_000 if QUICK else 1_000_000
    long = base.replace(simulation={"t_final": (samples - 1) * 1e-3})
    matrices, err = fair_check(base.replace(simulation={"t_final": 9.999}), 10_000)
    fair_us = 1e6 * per_sample(base, matrices, 20_000 if QUICK else 100_000)
    simulate_config(long)  # warm: the kernel's library and the build are in the cache
    res, med, lo, hi = timed(lambda: simulate_config(long), 3)
    run_ns = 1e9 * res.info["run_s"] / samples
    cfg_path = work / "seed_long.toml"
    cfg_path.write_text(
        (CASES / "seed_siso.toml").read_text().replace("t_final = 10.0", f"t_final = {(samples - 1) * 1e-3!r}")
    )
    whole = timed_command(L1SYM + ["simulate", str(cfg_path)], work)
    with tempfile.TemporaryDirectory() as empty:  # a first run: nothing compiled, nothing built
        cold = command(L1SYM + ["simulate", str(cfg_path)], work, {"L1SYM_CACHE_DIR": empty})
    js = timed_command(L1SYM + ["simulate", str(cfg_path), "--json", "run.json"], work, 2)
    npz = timed_command(L1SYM + ["simulate", str(cfg_path), "--npz", "run.npz"], work)
    return {
        "encoders": encoder_times(res),
        "samples": samples,
        "err": err,
        "fair_us": fair_us,
        "inproc": (med, lo, hi),
        "run_ns": run_ns,
        "build_cache": res.info["build_cache"],
        "compile_cache": res.info["compile_cache"],
        "build_s": res.info["build_s"],
        "whole": whole,
        "cold": cold,
        "json": js,
        "npz": npz,
        "json_mb": (work / "run.json").stat().st_size / 1e6,
        "anchors": library_anchors(base, matrices),
    }


def library_anchors(cfg, matrices) -> list[list]:
    """python-control on the same linear closed loop (checked against the fair loop): forced_response and
    input_output_response."""
    import control as ct

    A, B, C, D = matrices
    k = 10_000 if QUICK else 100_000
    U, _ = fair_inputs(cfg, k)
    T = np.arange(k) * 1e-3
    cl = ct.ss(A, B, C, D, 1e-3)
    ref = fair_loop(A, B, C, D, U[:2000])
    got = ct.forced_response(cl, T[:2000], U[:2000].T).outputs.T
    if not np.max(np.abs(got - ref)) <= 1e-9 * max(1.0, np.max(np.abs(ref))):
        raise AssertionError("forced_response disagrees with the fair loop")
    _, med, lo, hi = timed(lambda: ct.forced_response(cl, T, U.T), 3)
    rows = [["python-control `forced_response`", k, 1e6 * med / k]]
    nl = ct.nlsys(
        lambda t, z, u, p: A @ z + B @ u,
        lambda t, z, u, p: C @ z + D @ u,
        dt=1e-3,
        states=A.shape[0],
        inputs=B.shape[1],
        outputs=C.shape[0],
    )
    k2 = 2000
    _, med, lo, hi = timed(lambda: ct.input_output_response(nl, T[:k2], U[:k2].T), 3)
    rows.append(["python-control `input_output_response` (nlsys)", k2, 1e6 * med / k2])
    return rows


def encoder_times(res) -> tuple[float, float]:
    """ns per number of orjson and of the standard library's encoder on the run's x and u_a rows."""
    import json

    import orjson

    block = np.ascontiguousarray(np.hstack([res.x, res.u_a, res.sigma_hat])[:200_000])
    (_, t_or, _, _), (_, t_js, _, _) = (
        timed(lambda: orjson.dumps(block, option=orjson.OPT_SERIALIZE_NUMPY), 3),
        timed(lambda: json.dumps(block.tolist(), separators=(",", ":")), 3),
    )
    return 1e9 * t_or / block.size, 1e9 * t_js / block.size


# -- 3. plant size -------------------------------------------------------------------------------------------------------
SIZES = (2, 4, 8, 16, 32, 64)


def size_section() -> dict:
    """Per-sample time, build time and the fair loop's per-sample time for n = 2 ... 64 (10^5 samples)."""
    from l1sym.plant.true_plant import true_plant_from_config
    from l1sym.simulate.affine import AffineRunner, affine_coefficients
    from l1sym.simulate.loop import loop_function
    from l1sym.step.builder import controller_from_config

    rows = []
    k = 10_000 if QUICK else 100_000
    for n in SIZES:
        d = random_case(n, 1 if n == 2 else 2, seed=n, t_final=(k - 1) * 2e-3)
        cfg = config_from_dict(d)
        with cold_cache():  # the first build compiles the kernel's shape
            cold = simulate_config(cfg)
        with single_blas():
            start = time.perf_counter()
            plant, ctrl = true_plant_from_config(cfg), controller_from_config(cfg)
            design_s = time.perf_counter() - start
            r = np.ones((k, plant.m))
            # the loop graph, its affine form and the kernel, not the build cache; the library warm: the first
            # call compiles the shape's kernel into the cache restored after the cold run (that compile is the
            # cold column's), the build is the median of the three calls after it
            simulate_loop(ctrl, plant, r[:200])
            built = statistics.median(simulate_loop(ctrl, plant, r[:200]).info["build_s"] for _ in range(3))
            loop, _ = loop_function(ctrl, plant)
            form = affine_coefficients(loop)
            streamed = AffineRunner(form, form.evaluate(), 64).bytes_per_sample
        res, med, lo, hi = timed(lambda: simulate_config(cfg), 3)  # noqa: B023
        matrices, err = fair_check(cfg.replace(simulation={"t_final": 2.0}), 1001)
        fair = per_sample(cfg, matrices, min(k, 20_000))
        jit = None
        if n <= 16:
            with cold_cache():  # the unrolled loop's own compile, not a cache hit
                sx = simulate_config(cfg, backend="jit")
            jit = (sx.info["compile_s"], 1e6 * sx.info["run_s"] / k)
        rows.append(
            {
                "n": n,
                "nz": res.info["loop_states"],
                "cold_build": cold.info["build_s"],
                "design": design_s,
                "build": built,
                "run_us": 1e6 * res.info["run_s"] / k,
                "fair_us": 1e6 * fair,
                "err": err,
                "jit": jit,
                "kB": streamed / 1e3,
            }
        )
    return {"rows": rows, "k": k}


def rk4_section() -> list[list]:
    """The integrated path (a state-dependent f: not affine) for n = 8, 16, 32: compile and run, cold cache."""
    rows = []
    for n in (8,) if QUICK else (8, 16, 32):
        d = random_case(n, 2, seed=n, t_final=2.0, uncertainty={"f2": "0.001*tanh(x[0])"})
        with cold_cache():
            res = simulate_config(config_from_dict(d), backend="jit")
        rows.append(
            [
                n,
                res.info["integrator"],
                res.info["substeps"],
                res.info["compile_s"],
                1e6 * res.info["run_s"] / res.t.size,
            ]
        )
    return rows


def _numpy_run(M, N, b, C, D, e, r, z):
    """The affine loop's rows over ``r``'s samples, one numpy product per sample."""
    out = np.empty((r.shape[0], C.shape[0]))
    for i in range(r.shape[0]):
        out[i] = C @ z + D @ r[i] + e[:, 0]
        z = M @ z + N @ r[i] + b[:, 0]
    return out


def modal_section() -> list[list]:
    """Why the kernel keeps the loop's own coordinates: the loop run (numpy, 4,000 samples) in block-diagonal
    coordinates (``control.bdschur``, condition bound 1e2) against the same run in its own, u_a's relative
    difference, for two loops."""
    import control as ct

    from l1sym.plant.true_plant import true_plant_from_config
    from l1sym.simulate.affine import affine_coefficients
    from l1sym.simulate.loop import loop_function, row_layout
    from l1sym.step.builder import controller_from_config

    cases = [
        ("lateral (beta, phi), original, delay 1.5 Ts", CASES / "lateral_beta_phi.toml", "original", 0.0015),
        ("random 16-state, dcgain", None, None, 0.0),
    ]
    from l1sym.config import load_config

    rows = []
    for name, path, law, tau in cases:
        cfg = load_config(path) if path else config_from_dict(random_case(16, 2, seed=16))
        cfg = cfg.replace(uncertainty={"input_delay": tau})
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            plant, ctrl = true_plant_from_config(cfg), controller_from_config(cfg, law)
        loop, _ = loop_function(ctrl, plant)
        M, N, b, C, D, e = affine_coefficients(loop).evaluate()
        k = 400 if QUICK else 4000
        r = (np.arange(k)[:, None] * cfg.controller.Ts >= 0.5) * np.ones((1, N.shape[1]))
        z0 = np.zeros(M.shape[0])
        z0[plant.n : plant.n + ctrl.n_q] = ctrl.initial_state()

        ref = _numpy_run(M, N, b, C, D, e, r, z0)
        Lam, T, blocks = ct.bdschur(M, condmax=1e2)
        Ti = np.linalg.inv(T)
        got = _numpy_run(Lam, Ti @ N, Ti @ b, C @ T, D, e, r, Ti @ z0)
        ua = row_layout(plant.n, plant.m)["u_a"]
        err = float(np.max(np.abs(got[:, ua] - ref[:, ua])) / np.max(np.abs(ref[:, ua])))
        rows.append([name, M.shape[0], int(max(blocks)), float(np.linalg.cond(T)), err])
    return rows


# -- 4. Monte Carlo ---------------------------------------------------------------------------------------------------------
def numpy_batch(cfg, spec, product: str = "matmul"):
    """The all-draws-as-one-array numpy batch of ``spec``'s draws on ``cfg``: every draw's exact loop matrices
    (``M, N, b`` and the rows of y, ``C, D, e``: l1sym's per-run data in its affine form) stacked, all draws advanced
    together by one stacked product per sample (``product``: ``matmul`` or ``einsum``); returns the matrices' set-up
    time, the loop's time and the per-draw peak |y - y_M| for the check against the sweep."""
    from l1sym.plant.sampling import sample_count
    from l1sym.plant.signals import reference_samples
    from l1sym.simulate.affine import affine_coefficients
    from l1sym.simulate.loop import loop_function, per_run_data, row_layout
    from l1sym.simulate.sweep import _draw, _plant_and_controller, desired_response

    t0 = time.perf_counter()
    n, m = cfg.plant.B_1.shape
    theta, vary, _ = _draw(spec, cfg, n, m, 0)
    plant, ctrl = _plant_and_controller(cfg, spec.laws[0], vary)
    lags = int(np.floor(theta[:, -1].max() / ctrl.Ts + 1e-9)) + 1
    loop, plan = loop_function(ctrl, plant, lags=lags, per_run=True)
    form = affine_coefficients(loop, plan.per_run)
    M, N, b, C, D, e = form.evaluate(per_run_data(plant, plan, theta[:, :-1], theta[:, -1], ctrl.Ts))
    k = sample_count(spec.t_final, ctrl.Ts)
    r = reference_samples(cfg.reference, np.arange(k) * ctrl.Ts, m)
    y_M = desired_response(plant, r, ctrl.Ts, np.zeros(n))
    lay = row_layout(n, m)
    Cy, Dy, ey = C[:, lay["y"]], D[:, lay["y"]], e[:, lay["y"], 0]
    W = np.zeros((theta.shape[0], form.n_z))
    W[:, n : n + ctrl.n_q] = ctrl.initial_state()
    b = b[:, :, 0]
    setup = time.perf_counter() - t0
    peak = np.zeros((theta.shape[0], m))
    with single_blas():
        t0 = time.perf_counter()
        if product == "matmul":
            for i in range(k):
                y = np.matmul(Cy, W[:, :, None])[:, :, 0] + Dy @ r[i] + ey
                peak = np.maximum(peak, np.abs(y - y_M[i]))
                W = np.matmul(M, W[:, :, None])[:, :, 0] + N @ r[i] + b
        else:
            for i in range(k):
                y = np.einsum("dij,dj->di", Cy, W) + np.einsum("dij,j->di", Dy, r[i]) + ey
                peak = np.maximum(peak, np.abs(y - y_M[i]))
                W = np.einsum("dij,dj->di", M, W) + np.einsum("dij,j->di", N, r[i]) + b
        loop_s = time.perf_counter() - t0
    return setup, loop_s, peak.max(axis=1), int(form.n_z)


def sweep_section(work: Path) -> dict:
    from l1sym.config import sweep_spec_from_dict
    from l1sym.simulate.sweep import run_sweep

    cfg = default_config()
    mc = {**MC, "draws": 100} if QUICK else MC
    spec = sweep_spec_from_dict(mc)
    res, med, lo, hi = timed(lambda: run_sweep(cfg, spec, executor="serial", progress=False), 3)
    draw_samples = spec.draws * res.info["samples_per_run"]
    setup, loop_s, peak, nz = numpy_batch(cfg, spec, "matmul")
    _, loop_einsum, peak_e, _ = numpy_batch(cfg, spec, "einsum")
    sweep_peak = np.array([rec["peak_deviation"] for rec in res.runs])
    err = float(max(np.max(np.abs(p - sweep_peak)) for p in (peak, peak_e)) / np.max(np.abs(sweep_peak)))
    if not err < 1e-8:
        raise AssertionError(f"the numpy batch disagrees with the sweep by {err:.3g}")
    spec_path = work / "mc.toml"
    spec_path.write_text(toml_text(mc))
    whole = timed_command(L1SYM + ["sweep", "--spec", str(spec_path), "--quiet"], work)
    imports = biggest_imports(L1SYM + ["sweep", "--spec", str(spec_path), "--quiet"], work)
    lines = subprocess.run(
        L1SYM + ["sweep", "--spec", str(spec_path), "--quiet"], capture_output=True, text=True, cwd=work
    ).stdout.splitlines()
    said = next((line for line in lines if "ran in this process" in line), lines[0])
    mem = []
    for draws in (50, 100) if QUICK else (100, 400, 1600):
        s = sweep_spec_from_dict({**MC, "draws": draws, "t_final": 2.0})
        tracemalloc.start()
        run_sweep(cfg, s, executor="serial", progress=False)
        _, top = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        mem.append([draws, top / 1e6, top / 1e3 / draws])
    return {
        "inproc": (med, lo, hi),
        "ns": 1e9 * med / draw_samples,
        "draws": spec.draws,
        "nz": nz,
        "numpy_setup": setup,
        "numpy_loop": loop_s,
        "numpy_einsum": loop_einsum,
        "err": err,
        "whole": whole,
        "note": said.strip(),
        "imports": imports,
        "mem": mem,
    }


def _dask_cluster(workers: int):
    """A local Dask cluster of ``workers`` single-threaded worker processes, and its address."""
    from distributed import LocalCluster

    return LocalCluster(
        n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
    )


def machine_scaling(work: Path, rounds: int = 3) -> dict:
    """What two processes get from the two cores here, now: the same serial sweep (a fifth of the parallel one's
    draws) alone, then two copies at once, alternately; ``scaling`` = 2 x alone / both, the median over the rounds
    -- the ceiling of any two-process speed-up of this work on this machine in this run (a virtual machine's cores
    are not always its own: two copies have run from 1.0x to 1.9x one, measured)."""
    spec_path = work / "scaling.toml"
    spec_path.write_text(toml_text({**MC, "draws": (4000 if QUICK else PARALLEL_DRAWS) // 5}))
    argv = L1SYM + ["sweep", "--spec", str(spec_path), "--quiet", "--executor", "serial"]
    command(argv, work)  # warm
    alone, both = [], []
    for _ in range(1 if QUICK else rounds):
        alone.append(command(argv, work)[0])
        start = time.perf_counter()
        procs = [
            subprocess.Popen(argv, cwd=work, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL) for _ in range(2)
        ]
        if any(p.wait() for p in procs):
            raise RuntimeError("a copy of the scaling sweep failed")
        both.append(time.perf_counter() - start)
    ratios = [2 * a / b for a, b in zip(alone, both)]
    return {
        "alone": statistics.median(alone),
        "both": statistics.median(both),
        "scaling": statistics.median(ratios),
        "range": (min(ratios), max(ratios)),
        "rounds": len(ratios),
    }


def parallel_section(work: Path) -> dict:
    """A sweep of >= 10 s serially: serial, on 2 processes and on a 2-worker Dask cluster, each a whole command."""
    draws = 4000 if QUICK else PARALLEL_DRAWS
    spec_path = work / "parallel.toml"
    spec_path.write_text(toml_text({**MC, "draws": draws}))
    sweep = L1SYM + ["sweep", "--spec", str(spec_path), "--quiet"]
    out = {"draws": draws}
    out["machine"] = machine_scaling(work)
    out["serial"] = timed_command(sweep + ["--executor", "serial"], work, 3)
    # the runs' own time, as the command says it ("serial, 10.1 s (...)"): the rest of the command is its start-up
    # and finish, serial whatever the executor
    line = subprocess.run(sweep + ["--executor", "serial"], capture_output=True, text=True, cwd=work).stdout
    found = re.search(r", serial, ([0-9.]+) s \(", line)
    out["serial_runs"] = float(found.group(1)) if found else None
    out["process"] = timed_command(sweep + ["--executor", "process", "--workers", "2"], work, 3)
    said = subprocess.run(sweep + ["--workers", "2"], capture_output=True, text=True, cwd=work).stdout.splitlines()
    out["process_line"] = said[0]
    try:
        cluster = _dask_cluster(2)
    except Exception as exc:  # noqa: BLE001  (no distributed here: the row says so)
        out["dask"] = None
        out["dask_why"] = f"{type(exc).__name__}: {exc}"
        return out
    with cluster:
        dask = sweep + ["--executor", "dask", "--scheduler", cluster.scheduler_address]
        out["dask"] = timed_command(dask, work, 3)  # the warm-up run imports l1sym in the workers
        out["dask_line"] = subprocess.run(dask, capture_output=True, text=True, cwd=work).stdout.splitlines()[0]
    return out


# -- 5. decimation, margins, check, report ------------------------------------------------------------------------------------
def decimation_rows() -> list[list]:
    cfg = default_config().replace(simulation={"t_final": 999.999 if not QUICK else 99.999})
    rows = []
    for K in (1, 10, 100, 1000):
        tracemalloc.start()
        res = simulate_config(cfg, decimate=K)
        _, top = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        rows.append([K, res.t.size, top / 1e6])
    return rows


def margins_section(work: Path) -> dict:
    from l1sym.analysis.allmargin import allmargin
    from l1sym.analysis.margins import loop_margins, margins_config

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cmd = timed_command(L1SYM + ["margins"], work, 5)
        imports = biggest_imports(L1SYM + ["margins"], work)
        _, med, lo, hi = timed(lambda: margins_config(default_config(), ("original", "dcgain")), 5)
        loops = linearize_config(config_from_dict(random_case(32, 2, seed=32)))
        L = loops.loop_at_input()
        _, am, am_lo, am_hi = timed(lambda: allmargin(L), 5)
        _, lm, lm_lo, lm_hi = timed(lambda: loop_margins(loops), 3)
    return {
        "command": cmd,
        "inproc": (med, lo, hi),
        "allmargin32": (am, am_lo, am_hi),
        "loop32": (lm, lm_lo, lm_hi),
        "nz32": loops.A_cl.shape[0],
        "imports": imports,
    }


def check_section(work: Path) -> list[list]:
    """``l1sym check`` on every case of ``analysis/cases`` and the built-in seed: whole commands."""
    cases = [("seed (built-in)", [])] + [(p.stem, [str(p)]) for p in sorted(CASES.glob("*.toml"))]
    if QUICK:
        cases = cases[:2]
    rows = []
    for name, arg in cases:
        med, lo, hi, mb = timed_command(L1SYM + ["check", *arg], work, 3)
        _, _, user = command(L1SYM + ["check", *arg, "--json", "check.json"], work, cpu=True)
        rep = json.loads((work / "check.json").read_text())
        points = rep["schedule"]["points"] if "schedule" in rep else [rep]
        integrated = any(
            law["l1_condition"].get("G_m_L1") is not None for point in points for law in point["laws"].values()
        )
        bounds = sum(
            v is not None and v != 0.0
            for point in points
            for law in point.get("bounds", {}).get("laws", {}).values()
            for v in law["norms"].values()
        )
        norms = ("condition integrated" if integrated else "condition decided from the modes (K = 0)") + (
            f"; bounds: {bounds} finite nonzero norms" if bounds else "; bounds: no finite nonzero norm"
        )
        rows.append([name, med, lo, hi, user, mb, norms])
    return rows


def report_section(work: Path) -> dict:
    """``l1sym report`` (the studies, not the benchmarks) into a scratch folder, whole command, warm caches: the
    index it writes gives each study's time."""
    out = work / "report"
    if QUICK:
        return {"wall": None, "studies": []}
    argv = L1SYM + ["report", "--out", str(out), "--analysis", str(ROOT / "analysis")]
    wall, _ = command(argv, work)
    index = (out / "README.md").read_text()
    studies = []
    for line in index.splitlines():
        if line.startswith("- [") and "](" in line and ") (" in line:
            title = line[3 : line.index("](")]
            studies.append([title, line[line.index(") (") + 3 : line.index(" s)")]])
    shutil.rmtree(out, ignore_errors=True)
    return {"wall": wall, "studies": studies}


def npz_row(npz: tuple, plain: tuple) -> list[str]:
    """The ``--npz`` target's row: the write is the difference of the two commands' medians (``(median, min, max,
    ...)`` each); a difference below zero is the runs' spread, not a write time, and the row says it was not
    measured rather than calling a negative time met."""
    name, wanted = "`--npz` (the write, beyond the plain command)", "<= 0.3 s"
    write = npz[0] - plain[0]
    if write < 0:
        return [
            name,
            wanted,
            f"whole {npz[0]:.3g} s, under the plain command's {plain[0]:.3g} s (min {plain[1]:.3g}, max {plain[2]:.3g})",
            "not measured: the write is within the spread of the runs",
        ]
    return [name, wanted, f"{write:.3g} s (whole {npz[0]:.3g} s)", _status(write <= 0.3)]


# -- the report -----------------------------------------------------------------------------------------------------------------
def targets(st: dict, seed: dict, size: dict, swp: dict, par: dict, dec: list, mg: dict, chk: list, rep: dict):
    """The issue's targets, one row each: what was wanted, what was measured, met or not with the reason."""
    fair_1m = seed["fair_us"] * 1e-6 * seed["samples"]
    whole = seed["whole"][0]
    startup = st["rows"]["l1sym --help"][0]
    ratio_inproc = seed["fair_us"] * 1e3 / seed["run_ns"]
    row = {r["n"]: r for r in size["rows"]}
    mc_ratio = swp["numpy_loop"] / swp["whole"][0]
    out = []

    def add(name, wanted, measured, ok, why=""):
        out.append([name, wanted, measured, _status(ok, why)])

    imp = st["rows"]["python -c 'import l1sym'"][0]
    bare, numpy_s = st["rows"]["python -c pass"][0], st["rows"]["python -c 'import numpy'"][0]
    add("`import l1sym`", "<= 0.15 s", f"{imp:.3g} s", imp <= 0.15, f"its biggest imports: {st['why']['import']}")
    add(
        "`l1sym --help`",
        "<= 0.2 s",
        f"{startup:.3g} s (Python alone {bare:.2g} s, with NumPy {numpy_s:.2g} s)",
        startup <= 0.2,
        f"its biggest imports: {st['why']['help']}",
    )
    add(
        f"`simulate`, seed, {seed['samples']:.0e} samples, whole command",
        ">= 4x the fair numpy loop",
        f"{fair_1m / whole:.1f}x ({whole:.3g} s vs {fair_1m:.3g} s; build cache {seed['build_cache']}, first run "
        f"{seed['cold'][0]:.3g} s)",
        fair_1m / whole >= 4,
        f"the run in-process is {seed['inproc'][0]:.2g} s; the rest is start-up: `l1sym --help` alone "
        f"{startup:.2g} s; the command's biggest imports: {st['why']['simulate']}",
    )
    add(
        "... the run in-process, per sample",
        "<= 40 ns",
        f"{seed['run_ns']:.3g} ns ({ratio_inproc:.0f}x the fair loop)",
        seed["run_ns"] <= 40,
    )
    for n, wanted in ((32, 3.0), (64, 1.0)):
        r = row.get(n)
        if r is None:
            continue
        ratio = r["fair_us"] / r["run_us"]
        add(
            f"{n}-state plant ({r['nz']} loop states), per sample",
            f">= {wanted:g}x the fair numpy loop",
            f"{ratio:.2f}x ({r['run_us']:.3g} vs {r['fair_us']:.3g} us)",
            ratio >= wanted,
            f"each sample reads {r['kB']:.3g} kB of block-sparse coefficients ({r['kB'] / r['run_us']:.3g} GB/s); "
            "a block-diagonal form with fewer products loses accuracy (section 3)",
        )
    if 64 in row:
        r = row[64]
        add(
            f"affine build at {r['nz']} loop states",
            "<= 0.5 s",
            f"{r['build']:.3g} s (loop graph, affine form, kernel; the design {r['design']:.3g} s beside it)",
            r["build"] <= 0.5,
        )
    add(
        f"Monte Carlo {swp['draws']} x 10^4 (delays to 4 samples, A_m drawn), whole `sweep` command",
        ">= 4x the numpy all-draws batch",
        f"{mc_ratio:.2f}x ({swp['whole'][0]:.3g} s vs {swp['numpy_loop']:.3g} s)",
        mc_ratio >= 4,
        f"the sweep itself in-process is {swp['inproc'][0]:.3g} s ({swp['numpy_loop'] / swp['inproc'][0]:.1f}x; "
        f"{swp['numpy_einsum'] / swp['whole'][0]:.1f}x the einsum batch as a command); the rest is start-up, its "
        f"biggest imports: {swp['imports']}",
    )
    add(
        "... serial, per draw-sample, in-process",
        "<= 40 ns",
        f"{swp['ns']:.3g} ns",
        swp["ns"] <= 40,
    )
    s_med = par["serial"][0]
    for key, label in (("process", "2 worker processes"), ("dask", "a 2-worker Dask cluster")):
        if par.get(key) is None:
            add(
                f"parallel sweep ({par['draws']} x 10^4), {label}",
                ">= 1.7x serial",
                "not run",
                False,
                par.get("dask_why", ""),
            )
            continue
        sp = s_med / par[key][0]
        why = "the serial run is under 10 s here" if s_med < 10 else ""
        runs = par.get("serial_runs")
        if not why and runs is not None and runs < s_med:  # Amdahl: the command's own part is serial
            fixed = s_med - runs
            why = (
                f"the most 2 workers could give is {s_med / (fixed + runs / 2):.2f}x ({fixed:.2g} s of the serial "
                f"command is its start-up and finish, serial with any executor; its runs {runs:.3g} s)"
            )
        mach = par.get("machine")
        if not why.startswith("the serial") and mach is not None and mach["scaling"] < 1.7:
            why += (
                f"{'; ' if why else ''}and two independent serial sweeps ran at {mach['scaling']:.2f}x one's throughput "
                f"on this machine in this run ({mach['range'][0]:.2f}-{mach['range'][1]:.2f}x over "
                f"{mach['rounds']} rounds: section 4), the ceiling of any 2-process speed-up here"
            )
        add(
            f"parallel sweep ({par['draws']} x 10^4, {s_med:.3g} s serial), {label}",
            ">= 1.7x serial",
            f"{sp:.2f}x ({par[key][0]:.3g} s)",
            sp >= 1.7 and s_med >= 10,
            why,
        )
    small = "ran in this process" in swp["note"]
    add(
        "a sweep too small for workers says so",
        "runs serially, says why",
        swp["note"][:140] + ("..." if len(swp["note"]) > 140 else ""),
        small,
    )
    add(
        "`margins`, seed, whole command",
        "<= 0.5 s",
        f"{mg['command'][0]:.3g} s",
        mg["command"][0] <= 0.5,
        f"computing them in-process is {mg['inproc'][0]:.2g} s, the rest SciPy's import",
    )
    worst = max(chk, key=lambda r: r[1])
    b747 = next((r for r in chk if r[0] == "b747_altitude" and r is not worst), None)  # the named case
    add(
        f"`check`, every case ({len(chk)}), whole command",
        "<= 5 s each",
        f"worst {worst[1]:.3g} s ({worst[0]}, user CPU {worst[4]:.2g} s)"
        + (f"; b747_altitude {b747[1]:.3g} s (user CPU {b747[4]:.2g} s)" if b747 is not None else ""),
        worst[1] <= 5,
    )
    if rep["wall"] is not None:
        total = sum(float(t) for _, t in rep["studies"])
        add(
            "`l1sym report` (the studies)",
            "<= 60 s",
            f"{rep['wall']:.3g} s",
            rep["wall"] <= 60,
            f"its {len(rep['studies'])} studies take {total:.0f} s in all, each serial inside: two cores cannot do them "
            f"in under {total / 2:.0f} s",
        )
    js, npz = seed["json"], seed["npz"]
    add(
        f"`--json` of {seed['samples']:.0e} samples",
        "<= 3 s, <= 400 MB",
        f"{js[0]:.3g} s, {js[3]:.0f} MB",
        js[0] <= 3 and js[3] <= 400,
    )
    out.append(npz_row(npz, seed["whole"]))
    first, last = dec[0], dec[-1]
    scaling = (first[2] - last[2]) / max(dec[1][2] - last[2], 1e-9)
    add(
        "`--decimate K` memory",
        "~ samples / K",
        f"{last[2]:.3g} MB fixed + {first[2] - last[2]:.3g} MB / K (the part above the fixed one falls "
        f"{scaling:.1f}x for 10x K)",
        scaling >= 8,
    )
    add(
        "`allmargin` of a 32-state loop, in-process",
        "<= 0.2 s",
        f"{mg['allmargin32'][0]:.3g} s",
        mg["allmargin32"][0] <= 0.2,
    )
    add(
        "a repeated `simulate` builds and compiles nothing",
        "build and kernel cache hits",
        f"build {seed['build_cache']}, kernel {seed['compile_cache']} ({seed['build_s']:.2g} s)",
        seed["build_cache"] == "hit" and seed["compile_cache"] == "hit",
    )
    return out


def report(st, seed, size, rk4, modal, swp, par, dec, mg, chk, rep, load: tuple[float, float]) -> str:
    fmt = lambda v: "" if v is None else v  # noqa: E731
    goals = targets(st, seed, size, swp, par, dec, mg, chk, rep)
    met = sum(row[-1] == "met" for row in goals)
    seed_rows = [
        [
            "l1sym, in-process (build + run)",
            seed["samples"],
            *seed["inproc"],
            1e9 * seed["inproc"][0] / seed["samples"],
        ],
        ["l1sym, the run alone", seed["samples"], seed["run_ns"] * 1e-9 * seed["samples"], None, None, seed["run_ns"]],
        [
            "fair numpy loop (per-sample cost x samples)",
            seed["samples"],
            seed["fair_us"] * 1e-6 * seed["samples"],
            None,
            None,
            seed["fair_us"] * 1e3,
        ],
    ]
    seed_rows += [[name, k, us * 1e-6 * seed["samples"], None, None, us * 1e3] for name, k, us in seed["anchors"]]
    cmd_rows = [
        ["`l1sym simulate` (build cache warm)", *seed["whole"]],
        ["`l1sym simulate`, first run (empty caches)", seed["cold"][0], None, None, seed["cold"][1]],
        ["`l1sym simulate --json`", *seed["json"]],
        ["`l1sym simulate --npz`", *seed["npz"]],
    ]
    size_rows = [
        [
            r["n"],
            r["nz"],
            r["run_us"],
            r["fair_us"],
            r["fair_us"] / r["run_us"],
            r["build"],
            r["design"],
            r["cold_build"],
            r["kB"],
            "n/a" if r["jit"] is None else f"{r['jit'][1]:.3g} us, compile {r['jit'][0]:.3g} s",
            f"{r['err']:.1e}",
        ]
        for r in size["rows"]
    ]
    mc_rows = [
        ["`l1sym sweep` (whole command)", *swp["whole"][:3], swp["draws"] * 1e4 / swp["whole"][0] / 1e6],
        ["`run_sweep`, serial, in-process", *swp["inproc"], swp["draws"] * 1e4 / swp["inproc"][0] / 1e6],
        [
            "numpy all-draws batch, `matmul` (loop only)",
            swp["numpy_loop"],
            None,
            None,
            swp["draws"] * 1e4 / swp["numpy_loop"] / 1e6,
        ],
        [
            "numpy all-draws batch, `einsum` (loop only)",
            swp["numpy_einsum"],
            None,
            None,
            swp["draws"] * 1e4 / swp["numpy_einsum"] / 1e6,
        ],
    ]
    par_rows = [["serial", *par["serial"][:3], 1.0]]
    for key, label in (("process", "process pool, 2 workers"), ("dask", "Dask, 2-worker local cluster")):
        if par.get(key) is not None:
            par_rows.append([label, *par[key][:3], par["serial"][0] / par[key][0]])
    st_rows = [[name, *v[:3]] for name, v in st["rows"].items()]
    text = [
        "# Performance",
        "",
        "Generated by `analysis/bench/bench_performance.py` (`l1sym report --bench`): every figure measured in this "
        "run, side by side, wall time, median of repeats (min, max). Each alternative is checked against l1sym's "
        "output before it is timed. Whole commands are the console script in its own process, byte-compiled, after "
        f"a warm-up run unless marked first run. Load average (1 min) at the start {load[0]:.2f}, at the end "
        f"{load[1]:.2f} (2 cores).",
        "",
        f"**Headline.** {met} of {len(goals)} targets met; not met: "
        + ("; ".join(row[0].replace("`", "") for row in goals if row[-1].startswith("not met")) or "none")
        + "."
        + "".join(
            f" Not measured: {row[0].replace('`', '')} ({row[-1].split(': ', 1)[-1]})."
            for row in goals
            if row[-1].startswith("not measured")
        ),
        "",
        "## Targets",
        "",
        markdown_table(["target", "wanted", "measured", "status"], goals),
        "## 1. Start-up",
        "",
        markdown_table(["process", "median s", "min", "max"], st_rows),
        "## 2. The seed case",
        "",
        "The **fair numpy loop** is the exact-ZOH closed loop as one affine map, `w+ = A w + B u_k`, with the "
        "discrete closed-loop matrices of the linearisation (a code path apart from the simulator's), one "
        "matrix-vector product per sample; it agrees with l1sym to "
        f"{seed['err']:.1e} (relative, y, u_a and sigma_hat over 10^4 samples).",
        "",
        markdown_table(
            ["implementation", "samples", "s", "min", "max", "ns / sample"], [[fmt(v) for v in r] for r in seed_rows]
        ),
        "l1sym's loop is its graph's affine form (`z+ = M z + N r + b`, read off the loop Function) run by a small "
        "C kernel (`l1sym/simulate/affine_kernel.c`): block-sparse products (blocks of 4 rows, only the columns a "
        "block uses), the rows of every kept sample written straight into the result, one library per loop shape. "
        "A repeated run of the same config loads its build -- the affine coefficients, keyed by the config's "
        "content -- and builds nothing (`l1sym/simulate/run_cache.py`).",
        "",
        "Whole commands (own process; peak memory of the process):",
        "",
        markdown_table(["command", "median s", "min", "max", "peak MB"], [[fmt(v) for v in r] for r in cmd_rows]),
        f"The JSON file is {seed['json_mb']:.0f} MB; its rows are streamed in blocks. orjson writes "
        f"{seed['encoders'][0]:.3g} ns per number against {seed['encoders'][1]:.3g} ns for the standard library's "
        "C encoder on the same rows.",
        "",
        "## 3. Plant size",
        "",
        f"Random stable n-state designs (1 input for n = 2, else 2), dcgain, {size['k']:.0e} samples. Build: the "
        "loop graph, its affine form and the kernel (warm library, median of 3); design: the design, controller and true plant "
        "before it; cold: a first `simulate_config` with empty caches (compiles the kernel's shape). `jit` is the "
        "loop as unrolled CasADi SX compiled by gcc (the path of integrated plants).",
        "",
        markdown_table(
            [
                "n",
                "loop states",
                "l1sym us / sample",
                "fair numpy us / sample",
                "ratio",
                "build s",
                "design s",
                "cold s",
                "kernel kB / sample",
                "jit (SX)",
                "fair vs l1sym",
            ],
            size_rows,
        ),
        "Per sample the kernel streams the loop's M, block-sparse (plant, predictor and filters are coupled "
        "through sigma_hat: most of a large L1 loop's M is nonzero), from L2 when it outgrows L1. Why not a modal "
        "or block-diagonal form (fewer products per sample): the same loops run in numpy in their own coordinates "
        "and in `control.bdschur` coordinates (condition bound 1e2), u_a's relative difference over "
        f"{400 if QUICK else 4000} samples:",
        "",
        markdown_table(["loop", "loop states", "largest block", "cond(T)", "u_a difference"], modal),
        "The fast paths must agree with the reference to 1e-12: the kernel keeps the loop's own coordinates.",
        "",
        "Integrated plants (a state-dependent f, so not affine: RK4, unrolled SX, cold cache):",
        "",
        markdown_table(["n", "integrator", "substeps", "compile s", "run us / sample"], rk4),
        "## 4. Monte Carlo",
        "",
        f"{swp['draws']} draws x 10^4 samples of the seed case (f1, f2, Lambda, A_m factors and the input delay, up to "
        f"4 samples, drawn: {swp['nz']} loop states). The numpy batch holds every draw's exact loop matrices (set-up "
        f"{swp['numpy_setup']:.2g} s, not counted) and advances all draws by one stacked product per sample; both "
        f"forms agree with the sweep's peak |y - y_M| to {swp['err']:.1e}. The sweep's kernel steps every draw with "
        "its own coefficients and pattern (different delays in one batch) and reduces it to its metrics as it goes.",
        "",
        markdown_table(["run", "median s", "min", "max", "M draw-samples / s"], [[fmt(v) for v in r] for r in mc_rows]),
        f"What the command says: `{swp['note']}`",
        "",
        "Peak Python memory of a serial sweep (tracemalloc, 2 s runs) against its draws:",
        "",
        markdown_table(["draws", "peak MB", "kB per draw"], swp["mem"]),
        f"### Parallel: {par['draws']} draws x 10^4 samples, whole `sweep` commands",
        "",
        markdown_table(["executor", "median s", "min", "max", "speed-up"], par_rows),
        "The process pool spawns one worker beside the sweep's own process, which works too (two processes on two "
        "cores); the Dask cluster's two workers are warm (the first run imported l1sym in them). "
        + (f"The process run says: `{par['process_line']}`." if par.get("process_line") else ""),
        "",
        (
            f"What two processes get from this machine's two cores in this run: the same serial sweep of "
            f"{par['draws'] // 5} draws took {par['machine']['alone']:.3g} s alone and {par['machine']['both']:.3g} s "
            f"for two copies at once, {par['machine']['scaling']:.2f}x the throughput of one (median of the rounds; "
            f"{par['machine']['range'][0]:.2f}-{par['machine']['range'][1]:.2f}x): the ceiling of a two-process "
            "speed-up of this work here."
            if par.get("machine")
            else ""
        ),
        "",
        "## 5. Check, margins, decimation, report",
        "",
        markdown_table(["`l1sym check`", "median s", "min", "max", "user CPU s", "peak MB", "L1 norms"], chk),
        "With K1 = K2 = 0 (f independent of x) the L1-norm condition is decided from the reference system's modes; "
        "the norms that are integrated (the condition's, the guaranteed bounds') are stepped in blocks of 64 steps, "
        "32 blocks per numpy call, and a norm the laws share (H_xm), the alpha's of A_s and the desired peak are "
        "computed once per config. User CPU is of the `--json` run.",
        "",
        markdown_table(
            ["margins", "median s", "min", "max"],
            [
                ["`l1sym margins` (seed, both laws), whole command", *mg["command"][:3]],
                ["`margins_config`, seed, both laws, in-process", *mg["inproc"]],
                [f"`allmargin` of a 32-state 2-input loop ({mg['nz32']} loop states)", *mg["allmargin32"]],
                ["`loop_margins` of that loop, exact delay margins", *mg["loop32"]],
            ],
        ),
        "Peak Python memory (tracemalloc) of a seed run against K (`--decimate K`):",
        "",
        markdown_table(["K", "rows kept", "peak MB"], dec),
    ]
    if rep["wall"] is not None:
        text += [
            f"`l1sym report` (studies only, warm caches) took {rep['wall']:.3g} s; its studies:",
            "",
            markdown_table(["study", "s"], rep["studies"]),
        ]
    text += [
        "The generated C step is timed in `reports/codegen.md` and on the Cortex-M targets in `reports/targets.md`.",
        "",
        f"Machine: {machine_line()}.",
        "",
    ]
    return "\n".join(text)


def run(out_dir: Path) -> Path:
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        print("  performance: start-up", flush=True)
        st = startup_section(work)
        print("  performance: the seed case", flush=True)
        seed = seed_section(work)
        print("  performance: plant size", flush=True)
        size = size_section()
        rk4 = rk4_section()
        modal = modal_section()
        print("  performance: Monte Carlo", flush=True)
        swp = sweep_section(work)
        print("  performance: parallel sweeps", flush=True)
        par = parallel_section(work)
        print("  performance: decimation, margins, check", flush=True)
        dec = decimation_rows()
        mg = margins_section(work)
        chk = check_section(work)
        print("  performance: l1sym report", flush=True)
        rep = report_section(work)
    text = report(st, seed, size, rk4, modal, swp, par, dec, mg, chk, rep, (load0, os.getloadavg()[0]))
    return write_text_atomic(Path(out_dir) / "performance.md", text)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="short runs, one repeat (a smoke test of the script)")
    ap.add_argument("--out", default=str(ROOT / "reports"))
    a = ap.parse_args()
    QUICK = a.quick
    print(run(Path(a.out)).read_text())
