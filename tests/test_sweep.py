"""Sweeps: spec validation, equality with the simulator, executors draw for draw (l1sym.simulate.sweep)."""

import json
import re

import numpy as np
import pytest

from l1sym import ConfigError, simulate_config
from l1sym.cli import main
from l1sym.config import sweep_spec_from_dict
from l1sym.simulate.sweep import desired_response, run_sweep

SPEC = {
    "laws": ["original", "dcgain"],
    "draws": 6,
    "seed": 4,
    "t_final": 3.0,
    "batch": 4,
    "random": {
        "f1": {"uniform": [-0.1, 0.1]},
        "f2": {"normal": [0.0, 0.002]},
        "input_gain": {"uniform": [0.7, 1.2]},
        "input_delay": {"uniform": [0.0, 0.003]},
    },
    "grid": {"omega_matched": [20.0, 40.0]},
}


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"draws": 0}, r"draws must be a whole number >= 1; got 0"),
        ({"grid": {"omega_matched": []}}, r"grid.omega_matched must be a non-empty list of values"),
        ({"random": {"f3": 1.0}}, r"unknown key 'f3' in \[random\]; known keys: f1, f2, input_gain, input_delay"),
        ({"grid": {"omega_matchd": [1.0]}}, r"unknown key 'omega_matchd' in \[grid\]; did you mean 'omega_matched'\?"),
        ({"random": {"f1": {"uniform": [1.0, 0.0]}}}, r"random.f1.uniform must be \[lo, hi\] with lo <= hi"),
        ({"random": {"f1": {"gauss": [0.0, 1.0]}}}, r"random.f1 distribution must be one of uniform, normal, choice"),
        ({"random": {"f1": {"normal": [0.0, -1.0]}}}, r"std >= 0"),
        ({"grid": {"Ts": [0.001, -1.0]}}, r"grid.Ts values must be > 0"),
        ({"laws": ["dcgian"]}, r"did you mean 'dcgain'"),
        ({"drawz": 3}, r"unknown key 'drawz' in sweep spec; did you mean 'draws'\?"),
    ],
)
def test_bad_spec_refused_before_any_run(changes, message):
    with pytest.raises(ConfigError, match=message):
        sweep_spec_from_dict({**SPEC, **changes})


def test_each_draw_equals_the_simulator(seed):
    spec = sweep_spec_from_dict({**SPEC, "grid": {}})
    res = run_sweep(seed, spec, executor="serial", progress=False)
    assert len(res.runs) == 12
    for rec in res.runs[:3] + res.runs[6:8]:
        f1, f2, lam, *_, tau = rec["theta"]
        cfg = seed.replace(
            uncertainty={"f1": f1, "f2": f2, "input_gain": np.array([[lam]]), "input_delay": tau},
            simulation={"t_final": 3.0},
        )
        sim = simulate_config(cfg, rec["law"])
        y_model = desired_response(__import__("l1sym").true_plant_from_config(cfg), sim.r, 1e-3, np.zeros(2))
        dev = sim.y - y_model
        # the sweep's plant is the exact ZOH, the simulator's RK4: they agree to integration error
        assert rec["peak_deviation"] == pytest.approx(np.max(np.abs(dev)), rel=1e-8, abs=1e-12)
        assert rec["iae_deviation"] == pytest.approx(np.sum(np.abs(dev)) * 1e-3, rel=1e-8)
        assert rec["max_u_a"] == pytest.approx(np.max(np.abs(sim.u_a)), rel=1e-8)
        assert rec["final_error"] == pytest.approx(np.max(np.abs(sim.r[-1] - sim.y[-1])), rel=1e-6, abs=1e-12)


def _key(res):
    return [(r["point"], r["law"], r["draw"], r["peak_deviation"], r["max_u_a"]) for r in res.runs]


@pytest.mark.slow
@pytest.mark.parametrize("how", ["sized", "timed"])
def test_process_pool_equals_serial_draw_for_draw(seed, monkeypatch, how):
    """Both ways to the pool: the sweep's size says that workers pay (spawned before the kits, every task fed to
    it) or only the first task's time does (that task here, the rest on the pool)."""
    import l1sym.simulate.sweep as sweep

    if how == "sized":
        monkeypatch.setattr(sweep, "WORKERS_PAY_S", 0.0)  # workers however little the work
    else:
        monkeypatch.setattr(sweep, "FASTEST_RUN_SAMPLE_S", 0.0)  # the size says nothing
        monkeypatch.setattr(sweep, "WORKERS_PAY_S", 1e-9)  # the first task's time does
    seen = []
    sweep_runs, execute, feed = sweep._sweep_runs, sweep._execute, sweep._feed_pool

    def spy_runs(*args):
        seen.append(("spawned before the kits", args[-2] is not None))
        return sweep_runs(*args)

    def spy_execute(tasks, *args, **kwargs):
        seen.append(("tasks", len(tasks)))
        return execute(tasks, *args, **kwargs)

    def spy_feed(pool, pending, *args):
        seen.append(("fed", len(pending)))
        return feed(pool, pending, *args)

    monkeypatch.setattr(sweep, "_sweep_runs", spy_runs)
    monkeypatch.setattr(sweep, "_execute", spy_execute)
    monkeypatch.setattr(sweep, "_feed_pool", spy_feed)
    spec = sweep_spec_from_dict(SPEC)
    a = run_sweep(seed, spec, executor="serial", progress=False)
    seen.clear()
    b = run_sweep(seed, spec, executor="process", workers=2, progress=False)
    assert b.info["executor"] == "process" and b.info["workers"] == 2 and b.info["executor_note"] is None
    tasks = dict(seen)["tasks"]
    assert tasks > 2
    if how == "sized":
        assert seen == [("spawned before the kits", True), ("tasks", tasks), ("fed", tasks)]
    else:
        assert seen == [("spawned before the kits", False), ("tasks", tasks), ("fed", tasks - 1)]
    assert _key(a) == _key(b)
    # every law sees the same draws (common random numbers)
    th = {(r["point"], r["draw"]): r["theta"] for r in a.runs if r["law"] == "original"}
    assert all(th[(r["point"], r["draw"])] == r["theta"] for r in a.runs if r["law"] == "dcgain")


def test_a_small_sweep_runs_in_its_own_process_and_says_why(seed):
    spec = sweep_spec_from_dict({**SPEC, "grid": {}, "laws": ["dcgain"]})
    res = run_sweep(seed, spec, executor="process", workers=2, progress=False)
    assert res.info["executor"] == "serial" and res.info["executor_requested"] == "process"
    assert re.search(
        r"estimated at [0-9.e-]+ s, less than the 1 s from which process workers pay", res.info["executor_note"]
    )
    one = run_sweep(seed, spec, executor="process", workers=1, progress=False)
    assert one.info["executor"] == "serial" and "one worker" in one.info["executor_note"]
    assert _key(res) == _key(one)


def test_a_run_does_not_depend_on_its_batch(seed):
    """The kernel runs each draw with its own coefficients and pattern: the same draw in batches of 1, 4 and 6
    gives the same doubles."""
    base = {**SPEC, "grid": {}, "laws": ["dcgain"]}
    keys = [
        _key(run_sweep(seed, sweep_spec_from_dict({**base, "batch": b}), executor="serial", progress=False))
        for b in (1, 4, 6)
    ]
    assert keys[0] == keys[1] == keys[2]


@pytest.mark.slow
def test_dask_local_cluster_equals_local_run(seed, monkeypatch):
    import l1sym.simulate.sweep as sweep

    monkeypatch.setattr(sweep, "WORKERS_PAY_S", 0.0)  # the sweep's size says that workers pay: every task to Dask
    distributed = pytest.importorskip("distributed")
    spec = sweep_spec_from_dict({**SPEC, "grid": {}, "draws": 8})
    local = run_sweep(seed, spec, executor="serial", progress=False)
    seen, on_dask, execute = [], sweep._on_dask, sweep._execute
    monkeypatch.setattr(sweep, "_execute", lambda tasks, *a, **k: seen.append(len(tasks)) or execute(tasks, *a, **k))
    monkeypatch.setattr(
        sweep, "_on_dask", lambda dask, pending, *a: seen.append(len(pending)) or on_dask(dask, pending, *a)
    )
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
    ) as cluster:
        remote = run_sweep(seed, spec, executor="dask", scheduler=cluster.scheduler_address, progress=False)
    assert remote.info["executor"] == "dask"
    assert _key(local) == _key(remote)
    assert len(seen) == 2 and seen[0] == seen[1] > 1  # every task sent to the cluster, none run here first


def _listener(reply: bytes):
    """A TCP port on 127.0.0.1 that accepts, optionally sends ``reply``, and then says nothing (not Dask)."""
    import socket
    import threading

    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(4)
    held = []

    def serve():
        while True:
            try:
                c, _ = srv.accept()
            except OSError:
                return
            held.append(c)
            if reply:
                c.sendall(reply)

    threading.Thread(target=serve, daemon=True).start()
    return srv, held


@pytest.mark.parametrize(
    "reply, message",
    [
        (b"", r"no Dask scheduler answered within 2 s \(TimeoutError\)"),
        (b"\xff" * 64, r"not a Dask scheduler"),  # a stranger's bytes read as a 3 EiB frame length
        (b"HTTP/1.0 400 Bad Request\r\n\r\n" * 4, r"not a Dask scheduler|no Dask scheduler answered"),
    ],
)
@pytest.mark.slow
def test_dask_address_that_is_not_a_scheduler_fails_within_the_timeout(seed, reply, message):
    """A listener that accepts and stays silent, or answers garbage, is a one-line failure within
    --connect-timeout (Dask's own handshake read has no limit; its garbage is a MemoryError)."""
    import time

    from l1sym.simulate.sweep import _dask_client

    pytest.importorskip("distributed")
    srv, held = _listener(reply)
    try:
        start = time.perf_counter()
        with pytest.raises(ConfigError, match=message):
            _dask_client(f"tcp://127.0.0.1:{srv.getsockname()[1]}", 2.0)
        assert time.perf_counter() - start < 8.0
    finally:
        srv.close()
        for c in held:
            c.close()


def test_seed_reproducible_and_draws_differ(seed):
    spec = sweep_spec_from_dict({**SPEC, "grid": {}, "laws": ["dcgain"]})
    a = run_sweep(seed, spec, executor="serial", progress=False)
    b = run_sweep(seed, spec, executor="serial", progress=False)
    c = run_sweep(
        seed,
        sweep_spec_from_dict({**SPEC, "grid": {}, "laws": ["dcgain"], "seed": 5}),
        executor="serial",
        progress=False,
    )
    assert _key(a) == _key(b) and _key(a) != _key(c)


def test_diverged_runs_are_recorded_and_the_sweep_goes_on(seed):
    # a delay margin of ~41 ms: 20 ms is fine, 60 ms diverges
    spec = sweep_spec_from_dict(
        {"laws": ["dcgain"], "draws": 2, "t_final": 6.0, "random": {"input_delay": {"choice": [0.02, 0.06]}}, "seed": 0}
    )
    res = run_sweep(seed, spec, executor="serial", progress=False)
    by_tau = {round(r["tau"], 3): r for r in res.runs}
    assert 0.06 in by_tau or 0.02 in by_tau
    for tau, r in by_tau.items():
        assert r["diverged"] is (tau == 0.06)
        if r["diverged"]:
            assert 0.0 < r["diverged_at_s"] <= 6.0 and np.isfinite(r["max_u_a"])
    assert res.summary[0]["diverged"] == sum(r["diverged"] for r in res.runs)


@pytest.mark.slow
def test_an_expression_uncertainty_not_drawn_is_flown_as_it_is(seed):
    """f1 = 0.1 sin(t) (not drawn) with drawn input gains: each run is the simulator's run with that gain."""
    cfg = seed.replace(uncertainty={"f1": "0.1*sin(t)"}, simulation={"t_final": 2.0})
    res = run_sweep(
        cfg,
        sweep_spec_from_dict({"draws": 2, "t_final": 2.0, "random": {"input_gain": {"uniform": [0.8, 1.2]}}}),
        executor="serial",
        progress=False,
    )
    assert res.info["theta"] == ["input_gain[0,0]", "input_delay"] and res.info["integrator"] == "rk4"
    for rec in res.runs:
        sim = simulate_config(
            cfg.replace(uncertainty={"input_gain": np.array([[rec["theta"][0]]])}), "dcgain", integrator="rk4"
        )
        assert rec["max_u_a"] == pytest.approx(np.max(np.abs(sim.u_a)), rel=1e-9)


@pytest.mark.slow
def test_cli_sweep(tmp_path, capsys):
    spec = tmp_path / "s.toml"
    spec.write_text(
        'laws = ["dcgain"]\ndraws = 5\nt_final = 1.0\n[random]\nf1 = {uniform = [0.0, 0.1]}\n'
        "[grid]\nomega_matched = [20.0, 40.0]\nTs = [0.001, 0.002]\n"
    )
    out, csv, png = tmp_path / "s.json", tmp_path / "s.csv", tmp_path / "s.png"
    assert (
        main(
            [
                "sweep",
                "--spec",
                str(spec),
                "--executor",
                "serial",
                "--quiet",
                "--json",
                str(out),
                "--csv",
                str(csv),
                "--plot",
                str(png),
            ]
        )
        == 0
    )
    data = json.loads(out.read_text())
    assert len(data["runs"]) == 20 and len(data["summary"]) == 4
    assert csv.read_text().count("\n") == 21 and png.stat().st_size > 10_000
    assert "runs/s" in capsys.readouterr().out
    spec.write_text("draws = 0\n")
    assert main(["sweep", "--spec", str(spec)]) == 2
    assert "draws must be a whole number >= 1" in capsys.readouterr().err


def test_plant_parameter_draws_equal_the_simulator_on_the_perturbed_plant(seed):
    """random.A_m: a relative factor on every entry of the true plant's A; the design model stays A_m."""
    spec = sweep_spec_from_dict(
        {"laws": ["dcgain"], "draws": 2, "t_final": 2.0, "seed": 2, "random": {"A_m": {"uniform": [0.8, 1.2]}}}
    )
    res = run_sweep(seed, spec, executor="serial", progress=False)
    import l1sym
    from l1sym.simulate.closed_loop import simulate_loop

    assert len(res.runs) == 2
    for rec in res.runs:
        a = np.array(rec["theta"][0:4]).reshape(2, 2, order="F")  # [a (4), tau]: only A_m is drawn
        ctrl = l1sym.controller_from_config(seed, "dcgain")
        # the true plant x' = (A_m * a) x + ...: as the design plant plus the matched/unmatched f = B^-1 (dA) x
        dA = seed.plant.A_m * (a - 1.0)
        Binv_dA = np.linalg.solve(ctrl.model.B, dA)
        f1 = f"0.05 + ({float(Binv_dA[0, 0])!r})*x[0] + ({float(Binv_dA[0, 1])!r})*x[1]"
        f2 = f"0.001 + ({float(Binv_dA[1, 0])!r})*x[0] + ({float(Binv_dA[1, 1])!r})*x[1]"
        cfg = seed.replace(uncertainty={"f1": f1, "f2": f2}, simulation={"t_final": 2.0})
        t = np.arange(2001) * 1e-3
        sim = simulate_loop(ctrl, l1sym.true_plant_from_config(cfg), np.where(t >= 2.0, 1.0, 0.0)[:, None])
        assert rec["max_u_a"] == pytest.approx(np.max(np.abs(sim.u_a)), rel=1e-7)


def test_a_ctrl_c_while_the_worker_pool_starts_is_raised_not_lost(monkeypatch):
    """SIGINT arriving while the spawned pool starts (seconds on a loaded machine) stops the sweep: the parent holds
    it over the spawn and raises it after; with SIGINT ignored meanwhile, the sweep ran on to its end."""
    import multiprocessing.pool
    import os
    import signal

    from l1sym.simulate.sweep import _start_pool

    start = multiprocessing.pool.Pool.__init__
    made = []

    def pool_interrupted_while_starting(self, *args, **kwargs):
        os.kill(os.getpid(), signal.SIGINT)
        start(self, *args, **kwargs)
        made.append(self)

    monkeypatch.setattr(multiprocessing.pool.Pool, "__init__", pool_interrupted_while_starting)
    with pytest.raises(KeyboardInterrupt):
        _start_pool(1)
    assert made, "the interrupt was raised before the pool was made"  # held over Pool(), not raised inside it
    assert all(p._state == "TERMINATE" for p in made)  # then the pool stopped
    assert signal.pthread_sigmask(signal.SIG_BLOCK, set()) == set()  # the parent's mask restored
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # and its handler


def test_kernel_metrics_equal_the_metrics_of_the_loop_functions_rows(seed):
    """The fast path (the C kernel reducing each run to its metrics as it goes, no rows kept) against the reference
    path (the loop Function in CasADi's VM, its rows, then the metrics in numpy): every metric to 1e-12 relative,
    the divergence (a 60 ms delay is past the delay margin) at the same sample, and with A_m drawn."""
    spec = sweep_spec_from_dict(
        {
            "laws": ["dcgain", "original"],
            "draws": 5,
            "seed": 7,
            "t_final": 4.0,
            "random": {
                "f1": {"uniform": [-0.1, 0.1]},
                "input_gain": {"uniform": [0.7, 1.2]},
                "A_m": {"uniform": [0.95, 1.05]},
                "input_delay": {"choice": [0.0, 0.0017, 0.0043, 0.06]},
            },
        }
    )
    fast = run_sweep(seed, spec, executor="serial", progress=False)
    ref = run_sweep(seed, spec, executor="serial", progress=False, jit=False)
    assert fast.info["kernel"] == "affine" and ref.info["kernel"] == "casadi"
    assert any(r["diverged"] for r in ref.runs) and not all(r["diverged"] for r in ref.runs)
    # peak and final error are differences of y (~ the reference's amplitude, 1 here) and its target: 1e-12 of that
    # scale or of themselves (a diverging run's); the integral of the deviation, of the scale times t_final
    scale = {"peak_deviation": 1.0, "final_error": 1.0, "iae_deviation": 4.0, "max_u_a": 0.0}
    for a, b in zip(fast.runs, ref.runs):
        assert (a["draw"], a["law"], a["diverged"], a["diverged_at_s"]) == (
            b["draw"],
            b["law"],
            b["diverged"],
            b["diverged_at_s"],
        )
        for key in ("peak_deviation", "iae_deviation", "max_u_a", "final_error"):
            if b[key] is None:
                assert a[key] is None, key
            else:
                tol = 1e-12 * max(scale[key], abs(b[key]))
                assert abs(a[key] - b[key]) <= tol, (key, a[key], b[key])


@pytest.mark.parametrize(
    "signal_exc, status, word", [(KeyboardInterrupt(), 130, "interrupted"), (None, 143, "terminated")]
)
def test_an_interrupt_inside_a_c_callback_is_an_interrupt(monkeypatch, capsys, signal_exc, status, word):
    """A Ctrl-C handled while CasADi's DM.__array__ ran inside NumPy surfaced as 'SystemError: ... returned a result
    with an exception set' (exit 3, found interrupting a sweep whose own process works beside its workers); its
    cause is the interrupt: exit 130 (SIGTERM's Terminated: 143), nothing written."""
    import l1sym.commands.check as check
    from l1sym.errors import Terminated

    cause = signal_exc if signal_exc is not None else Terminated()

    def interrupted(args, out):
        try:
            raise cause
        except BaseException as exc:
            raise SystemError("<function DM.__array__> returned a result with an exception set") from exc

    monkeypatch.setattr(check, "handle", interrupted)
    assert main(["check"]) == status
    assert capsys.readouterr().err.strip() == f"l1sym check: {word}; nothing written"


def test_desired_responses_of_many_starts_in_one_evaluation_equal_each_start_alone(seed):
    """An [x0] grid's desired responses come from one mapped evaluation: the same doubles as one start at a time
    (the linear seed and the nonlinear wing rock, whose design model is its Jacobian at the trim)."""
    from pathlib import Path

    from l1sym import load_config
    from l1sym.plant.signals import reference_samples
    from l1sym.plant.true_plant import true_plant_from_config

    wing = load_config(Path(__file__).resolve().parents[1] / "analysis" / "cases" / "wing_rock.toml")
    for cfg in (seed, wing):
        plant = true_plant_from_config(cfg)
        Ts, k = cfg.controller.Ts, 300
        r = reference_samples(cfg.reference, np.arange(k) * Ts, plant.m)
        starts = plant.trim + 0.05 * np.arange(1, 4)[:, None] * np.ones((3, plant.n))
        many = desired_response(plant, r, Ts, starts)
        assert many.shape == (3, k, plant.m)
        for j, s in enumerate(starts):
            assert np.array_equal(many[j], desired_response(plant, r, Ts, s))


def test_desired_response_of_the_sweep_is_the_chunked_one_of_simulate(seed):
    """The sweep's desired response (many starts, one CasADi evaluation) and simulate's (one start, the chunked
    runners) run the same step (reference.desired_step): equal to rounding on a linear plant, a nonlinear one (its
    Jacobian at the trim) and a scheduled one (RK4)."""
    import warnings
    from pathlib import Path

    from l1sym import load_config
    from l1sym.plant.signals import reference_samples
    from l1sym.plant.true_plant import true_plant_from_config
    from l1sym.simulate import reference

    cases = Path(__file__).resolve().parents[1] / "analysis" / "cases"
    for cfg in (seed, load_config(cases / "wing_rock.toml"), load_config(cases / "glider_descent.toml")):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            plant = true_plant_from_config(cfg)
        Ts, k = cfg.controller.Ts, 2000
        r = reference_samples(cfg.reference, np.arange(k) * Ts, plant.m)
        x0 = plant.trim + 0.01
        chunked = reference.desired_response(plant, r, Ts, x0)
        np.testing.assert_allclose(
            desired_response(plant, r, Ts, x0), chunked, rtol=1e-12, atol=1e-12 * np.max(np.abs(chunked))
        )
        assert np.max(np.abs(chunked - chunked[0])) > 1e-3 * np.max(np.abs(chunked))  # the response moves


def test_x0_grid_kernel_metrics_start_each_run_at_its_own_state():
    """The kernel's metrics path of an [x0] grid equals the loop Function's (jit off): each run starts at its x0
    (it once ran every run from the same state, so x2 = 0.1 had the final error of x2 = 0 to the last digit)."""
    from l1sym.config import default_config, sweep_spec_from_dict
    from l1sym.simulate.sweep import run_sweep

    spec = sweep_spec_from_dict(
        {
            "laws": ["dcgain"],
            "draws": 1,
            "t_final": 1.0,
            "random": {"f1": {"uniform": [0.0, 0.1]}},
            "x0": {"x2": [0.0, 0.1]},
        }
    )
    kernel = run_sweep(default_config(), spec, executor="serial", jit=True, progress=False)
    loop = run_sweep(default_config(), spec, executor="serial", jit=False, progress=False)
    assert kernel.info["kernel"] == "affine" and loop.info["kernel"] == "casadi"
    for a, b in zip(kernel.runs, loop.runs):
        assert a["x0"] == b["x0"]
        for key in ("peak_deviation", "iae_deviation", "final_error", "max_u_a"):
            assert a[key] == pytest.approx(b[key], rel=1e-9), (a["x0"], key)
    assert abs(kernel.runs[0]["final_error"] - kernel.runs[1]["final_error"]) > 1e-4


def test_run_tasks_runs_any_top_level_function_on_the_pool(monkeypatch):
    """``run_tasks`` (``l1sym tune``'s analyses) on main's here-and-pool executor: a function that is not the sweep's,
    on tasks with no work estimate of their own (one unit each), results in the tasks' order, the pool really used."""
    import l1sym.simulate.sweep as sw

    monkeypatch.setattr(sw, "WORKERS_PAY_S", 0.0)
    tasks = [{"index": i, "v": i * i} for i in range(7)]
    assert [r["v"] for r in sw.run_tasks(tasks, dict, executor="process", workers=2, progress=False)] == [
        i * i for i in range(7)
    ]
    results, ran = sw._execute(tasks, "process", 2, None, False, dict, "t")
    assert ran == {"executor": "process", "workers": 2, "note": None}
    assert [r["index"] for r in results] == list(range(7))


def _blas_threads(_):
    from threadpoolctl import threadpool_info

    return [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]


def test_a_pool_worker_runs_blas_on_one_thread():
    """The worker's start-up limits BLAS for the worker's life (a bare call of the context manager did nothing:
    every worker kept a BLAS thread per core)."""
    import multiprocessing as mp
    import os

    from l1sym.simulate import sweep

    with mp.get_context("spawn").Pool(1, initializer=sweep._worker_start, initargs=(os.getpid(),)) as pool:
        threads = pool.map(_blas_threads, [0])[0]
    assert threads and all(n == 1 for n in threads), threads


class _LostResult:
    """A future that finished on a worker which is gone before its result is fetched: distributed computes it
    again, on a worker, and with none its ``result()`` waits (here: 30 s without a timeout, then a failure)."""

    status = "finished"

    def result(self, timeout=None):
        import time

        if timeout is None:
            time.sleep(30)
            raise RuntimeError("waited for a result no worker will compute")
        time.sleep(timeout)
        raise TimeoutError


def test_a_dask_result_lost_with_its_worker_ends_the_sweep_within_the_grace(monkeypatch):
    """The fetch of a finished task whose worker was lost waited for ever (a CI run of the lost-worker case hung
    for 120 s): it waits a second at a time, and ends as the tasks do once the scheduler has had no worker."""
    import time

    distributed = pytest.importorskip("distributed")
    from l1sym.errors import InternalError
    from l1sym.simulate import sweep

    lost = _LostResult()
    monkeypatch.setattr(distributed, "wait", lambda futures, **kw: ({lost}, set()))

    class NoWorker:
        def scheduler_info(self):
            return {"workers": {}}

    start = time.monotonic()
    with pytest.raises(InternalError, match=r"no worker for 0.2 s \(its workers were lost\) with 1 of 1 tasks"):
        list(sweep._dask_completed(NoWorker(), [lost], 0.2))
    assert time.monotonic() - start < 5
