"""The exact affine fast path (l1sym.simulate.affine) against the CasADi loop, RK4 and an independent loop.

Second methods: ``reference_impl.simulate_reference`` (scipy ``expm`` discretisation of the plant, law and
predictor, SPEC §4 semantics, a Python loop) for exactness; the loop Function compiled as CasADi SX
(``backend = 'jit'``: the same graph, unrolled scalar code) for the kernel; RK4 for the integrator choice.
"""

import os
from pathlib import Path

import numpy as np
import pytest
from conftest import MIMO
from reference_impl import simulate_reference

from l1sym.config import config_from_dict, default_config
from l1sym.plant.true_plant import true_plant_from_config
from l1sym.simulate.affine import BLOCK, AffineRunner, affine_coefficients, padding
from l1sym.simulate.cache import compiler
from l1sym.simulate.closed_loop import simulate_config
from l1sym.simulate.loop import loop_function
from l1sym.step.builder import controller_from_config

pytestmark = pytest.mark.skipif(compiler() is None, reason="the affine kernel needs a C compiler (gcc or cc)")

FIELDS = ("x", "y", "u_a", "sigma_hat", "u")


def _rel(a, b):
    return float(np.max(np.abs(a - b)) / max(1.0, np.max(np.abs(b))))


def _tolerance(cfg, field, res, law=None, base=1e-12):
    """``base``, and for sigma_hat = gain (xhat - x) that times the amplification of the rounding of
    xhat - x by ||gain|| (~ 1 / (Ts |B|)): any two correct implementations differ by that much."""
    if field != "sigma_hat":
        return base
    gain = np.abs(controller_from_config(cfg, law).adaptation.gain).sum(axis=1).max()
    return base * max(1.0, gain * np.max(np.abs(res.x)) / max(1.0, np.max(np.abs(res.sigma_hat))))


def _random_case(n, m, seed=1, **tables):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n))
    A -= (np.max(np.linalg.eigvals(A).real) + 1.0) * np.eye(n)
    d = {
        "name": f"rand-{n}x{m}",
        "plant": {"A_m": A.tolist(), "B_1": rng.normal(size=(n, m)).tolist(), "C": rng.normal(size=(m, n)).tolist()},
        "controller": {"law": "dcgain", "Ts": 2e-3, "omega_matched": 30.0, "omega_unmatched": 15.0},
        "uncertainty": {"f1": [0.05] * m, "f2": 0.001},
        "reference": {"t0": 0.2, "amplitude": [1.0] * m},
        "simulation": {"t_final": 1.0},
    }
    for key, values in tables.items():
        d[key] = {**d[key], **values}
    return config_from_dict(d)


@pytest.mark.parametrize("law", ["none", "matched", "original", "dcgain"])
def test_affine_path_is_exact_against_an_independent_loop(seed, law):
    cfg = seed.replace(controller={"L_p": -50.0 * np.eye(2)}, simulation={"t_final": 4.0})
    res = simulate_config(cfg, law)
    assert res.info["backend"] == "affine" and res.info["integrator"] == "exact-zoh"
    p, c, u = cfg.plant, cfg.controller, cfg.uncertainty
    X, U, S = simulate_reference(
        p.A_m,
        p.B_1,
        p.C,
        law,
        c.Ts,
        c.omega_matched,
        c.omega_unmatched,
        c.L_p,
        np.array([u.f1, u.f2]),
        res.r,
        x0=cfg.simulation.x0,
    )
    assert _rel(res.x, X) < 1e-12
    assert _rel(res.u_a, U) < 1e-12
    assert _rel(res.sigma_hat, S) < _tolerance(cfg, "sigma_hat", res, law)


@pytest.mark.parametrize("case", ["seed", "delay", "mimo", "forcing"])
def test_affine_kernel_equals_the_compiled_casadi_loop(seed, case):
    cfg = {
        "seed": seed.replace(simulation={"t_final": 3.0}),
        "delay": seed.replace(uncertainty={"input_delay": 2.4e-3, "input_gain": 0.7}, simulation={"t_final": 3.0}),
        "mimo": config_from_dict(MIMO),
        "forcing": seed.replace(uncertainty={"f1": "0.05*sin(3*t)", "f2": "0.001*cos(t)"}, simulation={"t_final": 3.0}),
    }[case]
    a = simulate_config(cfg)
    b = simulate_config(cfg, backend="jit")
    assert a.info["backend"] == "affine" and b.info["backend"] == "jit"
    for f in FIELDS:
        assert _rel(getattr(a, f), getattr(b, f)) < _tolerance(cfg, f, a), f


def test_affine_path_equals_rk4(seed):
    cfg = seed.replace(uncertainty={"input_delay": 1.5e-3}, simulation={"t_final": 3.0})
    a = simulate_config(cfg)
    b = simulate_config(cfg, integrator="rk4", substeps=8)
    assert b.info["integrator"] == "rk4"
    for f in FIELDS:
        assert _rel(getattr(a, f), getattr(b, f)) < _tolerance(cfg, f, a, base=1e-9), f


def test_schur_coordinates_change_nothing_but_rounding():
    """A 12-state 2-input dcgain loop (n_z = 12 + 12 + 14) run in Schur coordinates (forced), in the
    original ones, and as CasADi SX."""
    cfg = _random_case(12, 2)
    a = simulate_config(cfg)
    b = simulate_config(cfg, backend="jit")
    for f in FIELDS:
        assert _rel(getattr(a, f), getattr(b, f)) < _tolerance(cfg, f, a, base=1e-10), f
    plant, ctrl = true_plant_from_config(cfg), controller_from_config(cfg)
    loop, _ = loop_function(ctrl, plant)
    form = affine_coefficients(loop)
    coeffs = form.evaluate()
    z0 = np.concatenate([np.zeros(plant.n), ctrl.initial_state(), np.zeros(0)])
    t, r = np.zeros((1, 500)), np.ones((2, 500))
    runs = [AffineRunner(form, coeffs, 500, schur=flag) for flag in (True, False)]
    assert runs[0].schur and not runs[1].schur
    (za, ra), (zb, rb) = (run(z0, t, r) for run in runs)
    # orthogonal coordinates round differently by a few ulps a sample, grown by the loop's transient
    assert _rel(ra, rb) < 1e-11 and _rel(za, zb) < 1e-11


def test_batch_with_per_run_coefficients_equals_single_runs(seed):
    """The kernel's batch mode (each run its own M) equals each run on its own."""
    from l1sym.simulate.loop import per_run_data

    plant, ctrl = true_plant_from_config(seed, vary=("f1", "f2", "input_gain")), controller_from_config(seed)
    assert plant.n_theta == 3
    loop, plan = loop_function(ctrl, plant, lags=3, per_run=True)
    form = affine_coefficients(loop, plan.per_run)
    theta = np.array(
        [
            [0.05, 0.001, 1.0],
            [-0.1, 0.002, 0.7],
            [0.02, -0.001, 1.2],
            [0.0, 0.0, 0.9],
            [0.03, 0.003, 1.1],
            [-0.02, 0.0, 0.8],
        ]
    )
    tau = np.array([0.0, 1.3e-3, 2.9e-3, 0.4e-3, 2.0e-3, 1.0e-3])
    B = len(tau)  # more runs than the kernel's group (RUN_GROUP = 4)
    omega = per_run_data(plant, plan, theta, tau, ctrl.Ts)
    z0 = np.concatenate([np.zeros(2), ctrl.initial_state(), np.zeros(3)])
    t, r = np.zeros((1, 400)), np.ones((1, 400))
    batch = AffineRunner(form, form.evaluate(omega), 400, batch=B)
    # runs of different delays use different columns of the delay line: each its own block pattern
    assert batch.per_run and len({tuple(np.diff(p)) for p in batch._state[0]}) > 1
    zb, rows = batch(np.tile(z0[:, None], (1, B)), t, r)
    for j in range(B):
        single = AffineRunner(form, tuple(c[j] for c in form.evaluate(omega)), 400)
        zs, rs = single(z0, t, r)
        assert _rel(rows[j], rs[0]) < 1e-13 and _rel(zb[:, j], zs[:, 0]) < 1e-13


@pytest.mark.parametrize("shared_y_M", [True, False])
def test_lanes_kernel_gives_each_run_the_kernels_own_metrics_bit_for_bit(seed, shared_y_M):
    """The lanes kernel (runs of one block pattern four to a vector: a sweep's metrics) against the kernel's own
    metrics mode (one run at a time): every metric and divergence sample the same doubles, over runs of several
    patterns (delays of 0 to 3.4 samples, counts not multiples of four: spare lanes filled), with runs that diverge
    at different samples (a 60 ms delay past the delay margin; a |y - y_M| limit that one run's transient
    crosses), each its own y_M or one shared, and a call boundary inside the 64-sample blocks of the sums."""
    from l1sym.simulate.loop import per_run_data, row_layout

    plant, ctrl = true_plant_from_config(seed, vary=("f1", "f2", "input_gain")), controller_from_config(seed)
    loop, plan = loop_function(ctrl, plant, lags=62, per_run=True)
    form = affine_coefficients(loop, plan.per_run)
    rng = np.random.default_rng(5)
    B = 11
    theta = np.column_stack([rng.uniform(-0.1, 0.1, B), rng.normal(0, 0.002, B), rng.uniform(0.6, 1.2, B)])
    tau = np.array([0.0, 0.0, 1.3e-3, 2.9e-3, 1.3e-3, 3.4e-3, 0.06, 1.0e-3, 2.0e-3, 0.0, 2.0e-3])
    omega = per_run_data(plant, plan, theta, tau, ctrl.Ts)
    k, n, m = 4000, plant.n, plant.m
    lay = row_layout(n, m)
    rows = np.r_[np.arange(lay["y"].start, lay["y"].stop), np.arange(lay["u_a"].start, lay["u_a"].stop)]
    run = AffineRunner(form, None, k, batch=B, rows=rows, n_x=n, lanes=True)
    run.load(form.evaluate(omega))
    assert run._lanes is not None
    lane_run, first, _, _ = run._lanes
    assert lane_run.size % 4 == 0 and lane_run.size > B and len(set(lane_run.tolist())) == B  # spare lanes
    assert np.all(lane_run[first] == np.arange(B))
    t = np.arange(k) * ctrl.Ts
    r = np.where(t >= 0.1, 1.0, 0.0)[:, None]
    y_M = 0.9 * r * (1 - np.exp(-(t[:, None] - 0.1).clip(0) * 20))
    if not shared_y_M:
        y_M = y_M[None] * rng.uniform(0.9, 1.1, (B, 1, 1))
    z0 = np.zeros((form.n_z, B))
    z0[n : n + ctrl.n_q] = ctrl.initial_state()[:, None]
    limit = np.zeros(B)
    limit[3] = 0.05  # its |y - y_M| passes 0.05 in the transient: diverged there by the limit
    limit[4] = 1e3
    runs = {flag: run.metrics(z0, r, y_M, r, ctrl.Ts, dev_limit=limit, lanes=flag) for flag in (True, False)}
    for key in ("peak", "iae", "max_u_a", "final", "bad"):
        assert np.array_equal(runs[True][key], runs[False][key], equal_nan=True), key
    bad = runs[False]["bad"]
    assert bad[6] > 0 and bad[3] > 0 and bad[3] != bad[6] and np.sum(bad >= 0) == 2  # two diverged, apart


@pytest.mark.parametrize(
    "f1, affine",
    [("0.05", True), ("0.05*sin(2*t)", True), ("0.02*x[1]", True), ("0.02*x[1]**2", False), ("0.05*tanh(x[0])", False)],
)
def test_integrator_and_kernel_chosen_by_the_plant(seed, f1, affine):
    cfg = seed.replace(uncertainty={"f1": f1}, simulation={"t_final": 0.5})
    res = simulate_config(cfg)
    assert (res.info["integrator"] == "exact-zoh") is affine
    assert (res.info["backend"] == "affine") is affine
    loop, plan = loop_function(controller_from_config(cfg), true_plant_from_config(cfg))
    assert (affine_coefficients(loop) is not None) is affine


def test_scheduled_plant_is_integrated(seed):
    from pathlib import Path

    from l1sym.config import load_config

    cfg = load_config(Path(__file__).resolve().parents[1] / "analysis" / "cases" / "glider_descent.toml")
    res = simulate_config(cfg.replace(simulation={"t_final": 0.2}))
    assert res.info["integrator"] == "rk4" and res.info["backend"] != "affine"


@pytest.mark.slow
def test_kernel_library_is_one_per_shape(tmp_path, monkeypatch, seed):
    """A second runner of the same shape hits the cache, so does another design of that shape (the
    coefficients are arguments); another shape builds its own library."""
    monkeypatch.setenv("L1SYM_CACHE_DIR", str(tmp_path))
    stats = []
    for cfg in (seed, seed.replace(controller={"omega_matched": 70.0}), config_from_dict(MIMO)):
        st = {}
        loop, _ = loop_function(controller_from_config(cfg), true_plant_from_config(cfg))
        form = affine_coefficients(loop)
        AffineRunner(form, form.evaluate(), 64, stats=st)
        stats.append(st["cache"])
    assert stats == ["miss", "hit", "miss"]
    assert len(list(tmp_path.glob("l1sym_affine_*.so"))) == 2


@pytest.mark.parametrize("n_z", [1, 3, 4, 8, 16, 24, 25, 100])
def test_padding_covers_the_state_in_whole_blocks(n_z):
    nzp = padding(n_z)
    assert nzp >= n_z and nzp % BLOCK == 0 and nzp - n_z < BLOCK


def test_simulate_runs_blas_on_one_thread(monkeypatch):
    """The rows' products are small: with OpenBLAS threads a busy 2-core machine ran them 40x slower
    (l1sym.threads); simulate itself must hold one BLAS thread while it runs, whoever calls it -- here a caller
    with two (not the one of a pytest-xdist worker, tests/conftest.py), which it gets back after."""
    from threadpoolctl import threadpool_info, threadpool_limits

    import l1sym.simulate.closed_loop as cl

    seen = []
    original = AffineRunner.simulate

    def recording(self, *args, **kwargs):
        seen.extend(p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas")
        return original(self, *args, **kwargs)

    monkeypatch.setattr(AffineRunner, "simulate", recording)
    with threadpool_limits(limits=2, user_api="blas"):
        cl.simulate_config(default_config().replace(simulation={"t_final": 0.1}))
        after = {p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"}
    assert seen and set(seen) == {1}
    assert after == {2}


def test_a_blas_loaded_inside_single_blas_runs_on_one_thread_there():
    """SciPy's own OpenBLAS is loaded when scipy.linalg is first imported, which l1sym does where it computes (not at
    start-up): loaded inside single_blas it runs on one thread there, and gets the caller's thread count after it;
    OPENBLAS_NUM_THREADS is as it was (a fresh process: nothing of SciPy loaded before)."""
    import subprocess
    import sys

    code = (
        "import os, sys, numpy, threadpoolctl\n"
        "from l1sym.threads import single_blas\n"
        "assert 'scipy.linalg' not in sys.modules\n"
        "counts = lambda: sorted(i['num_threads'] for i in threadpoolctl.threadpool_info() if i['user_api'] == 'blas')\n"
        "with threadpoolctl.threadpool_limits(limits=2, user_api='blas'):\n"
        "    with single_blas():\n"
        "        import scipy.linalg\n"
        "        inside = counts()\n"
        "    print(inside, counts(), os.environ.get('OPENBLAS_NUM_THREADS'))\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["[1,", "1]", "[2,", "2]", "None"], out.stdout


@pytest.mark.parametrize("decimate", [1, 7, 1000])
def test_rows_decimated_in_the_kernel_equal_the_chunked_rows(decimate):
    """A run's rows kept by the kernel itself (every K-th sample, straight into the result) are the same doubles
    as the rows of every sample, chunk by chunk, thinned afterwards (:func:`run_chunks`): whole chunks and the
    partial last one alike."""
    from l1sym.simulate.runner import run_chunks

    cfg = default_config().replace(simulation={"t_final": 9.0})  # 9,001 samples: several chunks + a part
    plant, ctrl = true_plant_from_config(cfg), controller_from_config(cfg)
    loop, _ = loop_function(ctrl, plant)
    form = affine_coefficients(loop)
    run = AffineRunner(form, form.evaluate(), 2048, n_x=plant.n)
    z0 = np.concatenate([np.zeros(plant.n), ctrl.initial_state(), np.zeros(0)])
    k = 9001
    r = np.where(np.arange(k) * 1e-3 >= 2.0, 1.0, 0.0)[None, :]

    def inputs(s, e):
        return [np.zeros((1, e - s)), r[:, s:e]]

    _, kernel_rows, bad = run.simulate(z0, k, inputs, decimate=decimate)
    _, chunk_rows, done = run_chunks(run, z0, k, inputs, chunk=2048, decimate=decimate)
    assert bad[0] == -1 and done == k
    assert kernel_rows.shape == chunk_rows.shape == (1, -(-k // decimate), form.n_row)
    assert np.array_equal(kernel_rows, chunk_rows)


def test_kernel_stops_a_diverged_run_where_the_watch_does(seed):
    """A loop that diverges: the kernel's own watch stops at the sample the rows' watch finds, keeps that row and
    NaN after it, as the CasADi path does."""
    cfg = seed.replace(uncertainty={"input_delay": 0.06}, simulation={"t_final": 6.0})  # past the delay margin
    a, b = simulate_config(cfg), simulate_config(cfg, backend="vm")
    assert a.info["backend"] == "affine" and a.diverged and b.diverged
    assert a.diverged_at_s == b.diverged_at_s
    i = int(round(a.diverged_at_s / cfg.controller.Ts))
    assert np.isnan(a.x[i + 1 :]).all() and np.isfinite(a.x[i]).all()
    assert _rel(a.x[: i - 50], b.x[: i - 50]) < 1e-9


def test_a_fractional_delay_on_the_lateral_original_loop_equals_the_graphs_loop():
    """The two-input lateral case, original law, input delay 1.5 Ts (17 loop states): the
    kernel's run equals the loop Function evaluated by CasADi's VM to rounding (Schur coordinates gave 2.8e-8)."""
    from l1sym.config import load_config

    path = Path(__file__).resolve().parent.parent / "analysis" / "cases" / "lateral_beta_phi.toml"
    cfg = load_config(path).replace(simulation={"t_final": 1.0}, uncertainty={"input_delay": 0.0015})
    a, b = simulate_config(cfg, "original"), simulate_config(cfg, "original", backend="vm")
    assert a.info["backend"] == "affine" and a.info["loop_states"] > 16
    assert np.max(np.abs(a.u_a - b.u_a)) <= 1e-12 * np.max(np.abs(b.u_a))


def _captured_run(cfg):
    """The affine runner ``simulate_config(cfg)`` ran, with its coefficients, start, inputs and length (caught on
    the way: a cached build's form has no loop Function to evaluate them again)."""
    from l1sym.simulate import affine

    seen: dict = {}
    simulate, load = affine.AffineRunner.simulate, affine.AffineRunner.load

    def spy(self, z0, samples, inputs, **kw):
        seen.update(run=self, z0=z0, samples=samples, inputs=inputs)
        return simulate(self, z0, samples, inputs, **kw)

    def spy_load(self, coefficients):
        seen["coefficients"] = coefficients
        return load(self, coefficients)

    affine.AffineRunner.simulate, affine.AffineRunner.load = spy, spy_load
    try:
        res = simulate_config(cfg)
    finally:
        affine.AffineRunner.simulate, affine.AffineRunner.load = simulate, load
    assert res.info["backend"] == "affine" and "run" in seen
    return seen


@pytest.mark.parametrize(
    "case, decimate, rows",
    [("forced", 1, None), ("forced", 7, None), ("noisy", 3, [0, 1, 2, 3]), ("diverging", 1, None)],
)
def test_one_run_loop_gives_the_batch_loops_doubles(seed, monkeypatch, case, decimate, rows):
    """The kernel's own loop for one run (``one_run``: a batch of one, rows kept) against its batch loop (a batch of
    two runs of the same coefficients, each the same doubles as the other): every row, the last state and the
    divergence sample bit for bit, run in one call and in calls of 1,001 samples (a call boundary inside the
    decimation, calls of odd length; a forced loop runs in calls of its chunk, 1,001, either way), with a forcing
    input (a time-varying f1), a noisy sensor's samples among the inputs, rows a whole block (4 of them) or a partial
    last block (all 7), and a run that diverges (60 ms delay)."""
    from l1sym.simulate import affine

    cfg = {
        "forced": seed.replace(uncertainty={"f1": "0.05*sin(2*t)"}, simulation={"t_final": 4.0}),
        "noisy": seed.replace(sensor={"noise_std": 0.01}, simulation={"t_final": 4.0}),
        "diverging": seed.replace(uncertainty={"input_delay": 0.06}, simulation={"t_final": 6.0}),
    }[case]
    seen = _captured_run(cfg)
    form, k, inputs = seen["run"].form, seen["samples"], seen["inputs"]
    assert (form.n_f > 0) == (case == "forced")
    z0 = np.asarray(seen["z0"], dtype=float).reshape(-1)
    coefficients = seen["coefficients"]
    out = {}
    for calls in ("one", "short"):
        if calls == "short":
            monkeypatch.setattr(affine, "SIMULATE_CALL", 0)  # calls of the runner's chunk
        for batch in (1, 2):
            run = AffineRunner(form, coefficients, 1001, batch=batch, rows=rows, n_x=seen["run"].n_x)
            out[calls, batch] = run.simulate(np.tile(z0[:, None], (1, batch)), k, inputs, decimate=decimate)
    z_one, rows_one, bad_one = out["one", 1]
    assert rows_one.shape == (1, -(-k // decimate), 7 if rows is None else 4)
    assert (bad_one[0] > 0) == (case == "diverging")
    for (calls, batch), (z, r, bad) in out.items():
        for j in range(batch):
            assert np.array_equal(r[j], rows_one[0], equal_nan=True), (calls, batch, j)
            assert np.array_equal(z[:, j], z_one[:, 0]) and bad[j] == bad_one[0], (calls, batch, j)
