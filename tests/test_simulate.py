"""The sampled-data simulator against an independent implementation (SPEC §4)."""

import dataclasses
import json

import numpy as np
import pytest
from reference_impl import config_reference

from l1sym.config import config_from_dict
from l1sym.errors import ConfigError, ConfigTypeError
from l1sym.plant.sampling import split_delay
from l1sym.simulate import run_cache
from l1sym.simulate.closed_loop import simulate_config


def _reference(cfg, law, **kw):
    """l1sym's run and the independent one of the same config."""
    res = simulate_config(cfg, law, **kw)
    return res, config_reference(cfg, law, res.r)


@pytest.mark.parametrize("law", ["none", "matched", "original", "dcgain"])
def test_seed_matches_independent_zoh(seed, law):
    cfg = seed.replace(controller={"L_p": -50.0 * np.eye(2)}, simulation={"t_final": 4.0})
    res, (X, U, S) = _reference(cfg, law)
    np.testing.assert_allclose(res.x, X, atol=1e-8, rtol=0)
    np.testing.assert_allclose(res.u_a, U, atol=1e-8, rtol=0)
    np.testing.assert_allclose(res.sigma_hat, S, atol=1e-8 * 2000, rtol=0)


@pytest.mark.parametrize("law", ["none", "matched", "dcgain"])
def test_two_input_case_matches_independent_zoh(mimo, law):
    res, (X, U, S) = _reference(mimo, law)
    np.testing.assert_allclose(res.x, X, atol=1e-8, rtol=0)
    np.testing.assert_allclose(res.u_a, U, atol=1e-8, rtol=0)


@pytest.mark.parametrize("tau", [3e-3, 2.4e-3, 0.6e-3])
def test_input_delay_exact_whole_and_fractional(seed, tau):
    cfg = seed.replace(uncertainty={"input_delay": tau, "input_gain": 0.7}, simulation={"t_final": 3.0})
    res, (X, U, S) = _reference(cfg, "dcgain")
    np.testing.assert_allclose(res.x, X, atol=1e-8, rtol=0)
    np.testing.assert_allclose(res.u_a, U, atol=1e-8, rtol=0)


def test_split_delay():
    assert split_delay(3e-3, 1e-3) == (3, 0.0)
    d, delta = split_delay(2.4e-3, 1e-3)
    assert d == 2 and delta == pytest.approx(0.4e-3, abs=1e-15)


@pytest.mark.slow
def test_rk4_agrees_with_cvodes_on_nonlinear_uncertainty(seed):
    cfg = seed.replace(
        uncertainty={"f1": "0.05*sin(3*t) + 0.02*x[1]**2", "f2": "0.01*tanh(x[0])"}, simulation={"t_final": 3.0}
    )
    a = simulate_config(cfg, "dcgain")
    b = simulate_config(cfg, "dcgain", integrator="cvodes")
    np.testing.assert_allclose(a.x, b.x, atol=1e-8, rtol=0)
    np.testing.assert_allclose(a.u_a, b.u_a, atol=1e-8, rtol=0)


def test_jit_backend_equals_vm(seed):
    cfg = seed.replace(simulation={"t_final": 2.0})
    a = simulate_config(cfg, "original", backend="vm")
    b = simulate_config(cfg, "original", backend="jit")
    assert b.info["backend"] == "jit"
    np.testing.assert_allclose(a.u_a, b.u_a, atol=1e-13, rtol=0)
    np.testing.assert_allclose(a.x, b.x, atol=1e-13, rtol=0)


def test_rows_are_values_at_sample_times(seed):
    res = simulate_config(seed.replace(simulation={"t_final": 0.05}), "dcgain")
    assert res.t.shape == (51,)
    np.testing.assert_allclose(res.t[1] - res.t[0], 1e-3, rtol=1e-12)
    np.testing.assert_allclose(res.x[0], [0.0, 0.0], atol=0)
    assert res.u_a[0, 0] == 0.0  # filters start at rest and sigma_hat_0 = 0 (xhat_0 = x_0)


def test_delay_longer_than_run_refused(seed):
    cfg = seed.replace(uncertainty={"input_delay": 0.4}, simulation={"t_final": 0.3})
    with pytest.raises(ConfigError, match=r"input_delay \(0.4 s\) must be shorter than the run \(0.3 s\)"):
        simulate_config(cfg, "dcgain")


def test_ramp_reference_and_lag(seed):
    from l1sym.simulate.metrics import run_metrics

    cfg = seed.replace(reference={"signal": "ramp"}, uncertainty={"f1": 0.0, "f2": 0.0})
    res = simulate_config(cfg, "none")
    m = run_metrics(res, t0=2.0, signal="ramp")
    # type-1 tracking of a unit ramp by 50/(s^2+10s+50) * ... lag = 10/50 = 0.2 s, plus half a sample of hold
    assert m["channels"][0]["lag_s"] == pytest.approx(0.2 + 0.5e-3, abs=2e-4)


def test_decimated_run_keeps_every_kth_row(seed):
    full = simulate_config(seed)
    dec = simulate_config(seed, decimate=7)
    np.testing.assert_array_equal(dec.t, full.t[::7])
    np.testing.assert_array_equal(dec.u_a, full.u_a[::7])
    np.testing.assert_array_equal(dec.x, full.x[::7])
    with pytest.raises(ConfigError, match="decimate must be a whole number >= 1; got 0"):
        simulate_config(seed, decimate=0)


def _same_metrics(a, b, path="metrics"):
    """Equal metrics: the same doubles, the error integrals (added chunk by chunk when decimated) to 1e-12."""
    if isinstance(a, dict):
        assert a.keys() == b.keys(), path
        for key in a:
            _same_metrics(a[key], b[key], f"{path}.{key}")
    elif isinstance(a, list):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            _same_metrics(x, y, f"{path}[{i}]")
    elif isinstance(a, float) and isinstance(b, float) and np.isnan(a):
        assert np.isnan(b), f"{path}: {a} vs {b}"
    elif path.rsplit(".", 1)[-1] in ("iae", "ise"):
        assert b == pytest.approx(a, rel=1e-12, abs=0.0), path
    else:
        assert a == b, f"{path}: {a!r} vs {b!r}"


@pytest.mark.parametrize(
    "case",
    [
        {},  # the seed's step at t0 = 0
        pytest.param({"reference": {"t0": 3.3, "amplitude": -2.0}}, marks=pytest.mark.slow),  # pre-step, negative
        pytest.param({"reference": {"signal": "ramp"}}, marks=pytest.mark.slow),  # the lag, fitted to the last 10 %
        pytest.param({"simulation": {"backend": "vm"}}, marks=pytest.mark.slow),  # the loop Function's chunks
        pytest.param({"uncertainty": {"f1": "0.5 * sin(3 * t)"}}, marks=pytest.mark.slow),  # u_a never settles
    ],
)
def test_metrics_do_not_depend_on_decimate(seed, mimo, case):
    """Issue 25: the metrics of a run are of every sample, whatever --decimate keeps (the seed at 10^6 samples gave
    overshoot 4.321 % / settling 0.844 s plain, 4.226 % / 0.9 s with --decimate 100).  A decimated run measures
    every sample as it streams (FullRateMetrics: the extremes of each chunk, a second pass over the chunks that
    hold the crossings); on every case and K the figures are run_metrics' of the full-rate rows."""
    from l1sym.simulate.metrics import run_metrics

    for base in (seed, mimo):
        t_final = 5.0 if case else 6.0
        cfg = base.replace(**{"simulation": {"t_final": t_final}, **case})
        if "simulation" in case:
            cfg = cfg.replace(simulation={"t_final": t_final})
        ref = cfg.reference
        full = run_metrics(simulate_config(cfg), t0=ref.t0, signal=ref.signal)
        for K in (2, 7, 100, 1001) if case else (100, 2, 1001):  # the seed at K = 100 first (the case)
            res = simulate_config(cfg, decimate=K)
            assert res.t.size == -(-res.info["samples"] // K)
            _same_metrics(full, run_metrics(res, t0=ref.t0, signal=ref.signal), f"{base.name} K={K}")
            # measured on the kept rows alone they would differ: the test tells the two apart
        coarse = simulate_config(cfg, decimate=100)
        rows_only = run_metrics(dataclasses.replace(coarse, full_rate_metrics=None), t0=ref.t0, signal=ref.signal)
        assert rows_only["channels"][0]["iae"] != pytest.approx(full["channels"][0]["iae"], rel=1e-6)


@pytest.mark.slow
def test_cli_metrics_do_not_depend_on_decimate(tmp_path, monkeypatch):
    """``l1sym simulate --json`` of the seed: the metrics of --decimate 100 and 1000 are those of the plain run."""
    from cases import to_toml

    from l1sym.cli import main
    from l1sym.config import default_config

    monkeypatch.chdir(tmp_path)
    cfg = default_config().replace(simulation={"t_final": 20.0}, reference={"t0": 0.5})
    (tmp_path / "c.toml").write_text(to_toml(cfg.as_document()))
    docs = {}
    for K in (None, 100, 1000):
        extra = [] if K is None else ["--decimate", str(K)]
        assert main(["simulate", "c.toml", "--json", f"run{K}.json", *extra]) == 0
        docs[K] = json.loads((tmp_path / f"run{K}.json").read_text())
    for K in (100, 1000):
        _same_metrics(docs[None]["metrics"], docs[K]["metrics"], f"K={K}")
        assert len(docs[K]["t"]) < len(docs[None]["t"]) // (K // 2)


def test_a_repeated_run_builds_nothing_and_gives_the_same_doubles(seed, tmp_path, monkeypatch):
    """The build cache (l1sym.simulate.run_cache): the second run of a config designs, builds and checks nothing
    (the builders are made to fail), hits the kernel's library too, and gives the same doubles; another config, law
    or override is a miss."""
    import l1sym.design.build as build
    import l1sym.io.results as results
    import l1sym.simulate.closed_loop as cl
    from l1sym.design.record import plant_record
    from l1sym.io.results import run_record

    monkeypatch.setenv("L1SYM_CACHE_DIR", str(tmp_path))
    cfg = seed.replace(simulation={"t_final": 3.0})
    first = cl.simulate_config(cfg)
    assert first.info["build_cache"] == "miss"

    def fail(*args, **kwargs):
        raise AssertionError("built again")

    with monkeypatch.context() as m:
        for module, name in (
            (build, "design_from_config"),
            (cl, "design_from_config"),
            (results, "design_from_config"),
            (cl, "controller_from_config"),
            (cl, "true_plant_from_config"),
            (cl, "check_signals"),
            (cl, "loop_function"),
        ):
            m.setattr(module, name, fail)
        second = cl.simulate_config(cfg, decimate=7)
        # the key is the typed config's canonical document: the same config parsed again from its document (another
        # object, written anew) is the same build
        again = cl.simulate_config(config_from_dict(cfg.as_document()))
        # the plant's record (names, units, baseline) the command's summary and JSON say: kept with the build, so the
        # command builds no design either (run_record without one takes the run's)
        head, _ = run_record(cfg, None, "dcgain", second, deviation=False)
    assert second.plant_record == first.plant_record == plant_record(cfg, build.design_from_config(cfg))
    assert head == run_record(cfg, build.design_from_config(cfg), "dcgain", first, deviation=False)[0]
    assert first.plant_record["k_x_source"] == "A_m" and "names" in first.plant_record
    assert second.info["build_cache"] == "hit" and second.info["compile_cache"] == "hit"
    assert again.info["build_cache"] == "hit" and np.array_equal(again.y, first.y)
    for key in ("x", "y", "u_a", "sigma_hat", "u", "r", "t"):
        assert np.array_equal(getattr(first, key)[::7], getattr(second, key)), key
    assert second.info["loop_states"] == first.info["loop_states"] and second.law == first.law
    for other in (
        cl.simulate_config(cfg.replace(controller={"omega_matched": 41.0})),
        cl.simulate_config(cfg, "matched"),
        cl.simulate_config(cfg, x0=[0.1, 0.0]),
    ):
        assert other.info["build_cache"] == "miss"


@pytest.mark.parametrize("tau", [0.0, 0.0004])
def test_a_repeated_files_run_designs_nothing_and_writes_the_same_files(tau, tmp_path, monkeypatch):
    """``simulate --npz --json`` of a config run before (run_cache.store_files): the desired response, the bound's
    record and the L1 reference system come from the kernels kept with the build -- the design, the controller,
    the true plant and the L1 norms are made to fail -- and the files are those of the first run, bit for bit (the
    arrays) and number for number (the JSON but its timings); with an input delay the reference system is not
    defined and the record alone is kept.  A damaged entry is a miss (designed again, the same files); a decimated
    run keeps none."""
    from cases import to_toml

    import l1sym.analysis.bounds as bounds
    import l1sym.commands.simulate as command
    import l1sym.design.build as build
    import l1sym.io.results as results
    import l1sym.simulate.closed_loop as cl
    from l1sym.cli import main
    from l1sym.config import default_config

    monkeypatch.setenv("L1SYM_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.chdir(tmp_path)
    cfg = default_config().replace(simulation={"t_final": 1.0}, uncertainty={"input_delay": tau})
    (tmp_path / "c.toml").write_text(to_toml(cfg.as_document()))

    def run(tag, *extra):
        assert main(["simulate", "c.toml", "--npz", f"{tag}.npz", "--json", f"{tag}.json", *extra]) == 0
        doc = json.loads((tmp_path / f"{tag}.json").read_text())
        doc.pop("info")
        with np.load(tmp_path / f"{tag}.npz") as z:
            return doc, {k: z[k] for k in z.files}

    def fail(*args, **kwargs):
        raise AssertionError("built again")

    first = run("first")
    (entry,) = (tmp_path / "cache").glob(f"{run_cache.FILES_ENTRY}-*.npz")
    with monkeypatch.context() as m:
        for module, name in (
            (command, "design_from_config"),
            (build, "design_from_config"),
            (bounds, "design_from_config"),
            (results, "design_from_config"),
            (bounds, "controller_from_config"),
            (bounds, "true_plant_from_config"),
            (bounds, "law_bounds"),
            (bounds, "reference_response"),
            (cl, "true_plant_from_config"),
            (cl, "desired_output"),
        ):
            m.setattr(module, name, fail)
        second = run("second")
    again = [second]
    if tau:  # (one of the two: a fast test's CPU)
        entry.write_bytes(entry.read_bytes()[:300])
        again.append(run("third"))
    for doc, arrays in again:
        assert doc == first[0]
        assert sorted(arrays) == sorted(first[1]) and ("x_ref" in arrays) == (tau == 0.0)
        for k, a in arrays.items():
            assert a.dtype == first[1][k].dtype and a.tobytes() == first[1][k].tobytes(), k
    assert "bound_ratio" in first[0]["metrics"] and first[0]["bounds"]["applies"] == (tau == 0.0)
    if tau:
        entry.unlink()
        run("decimated", "--decimate", "7")
        assert not list((tmp_path / "cache").glob(f"{run_cache.FILES_ENTRY}-*.npz"))


def test_a_damaged_build_entry_is_a_miss_and_is_written_again(seed, tmp_path, monkeypatch):
    import l1sym.simulate.closed_loop as cl

    monkeypatch.setenv("L1SYM_CACHE_DIR", str(tmp_path))
    cfg = seed.replace(simulation={"t_final": 1.0})
    a = cl.simulate_config(cfg)
    (entry,) = tmp_path.glob(f"{run_cache.ENTRY}-*.npz")
    entry.write_bytes(entry.read_bytes()[:200])  # a half-written file (a full disk, a killed writer)
    b = cl.simulate_config(cfg)
    c = cl.simulate_config(cfg)
    assert (b.info["build_cache"], c.info["build_cache"]) == ("miss", "hit")
    assert np.array_equal(a.u_a, c.u_a)


def test_a_cache_hit_warns_what_the_build_warned(tmp_path, monkeypatch):
    """The 747's original law is an unstable realisation (H1 has a zero at +3.7): its build warns, and a hit says it
    again (the same category and text)."""
    import warnings
    from pathlib import Path

    import l1sym.simulate.closed_loop as cl
    from l1sym import UnstableRealisationWarning, load_config

    monkeypatch.setenv("L1SYM_CACHE_DIR", str(tmp_path))
    cfg = load_config(Path(__file__).resolve().parents[1] / "analysis" / "cases" / "b747_longitudinal.toml")
    cfg = cfg.replace(simulation={"t_final": 1.0})
    said = []
    for _ in range(2):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            res = cl.simulate_config(cfg, "original")
        said.append((res.info["build_cache"], sorted((w.category.__name__, str(w.message)) for w in caught)))
    assert [s[0] for s in said] == ["miss", "hit"]
    assert said[0][1] == said[1][1] and any(name == UnstableRealisationWarning.__name__ for name, _ in said[1][1])


def test_the_build_cache_is_off_with_the_compile_cache_and_loads_no_link(seed, tmp_path, monkeypatch):
    """``L1SYM_NO_CACHE`` (``--no-cache``) keeps no build either; an entry that is a symbolic link (to a genuine
    entry of this very key) or writable by others is not loaded: a miss, and the build is kept again."""
    import os

    import l1sym.simulate.closed_loop as cl

    monkeypatch.setenv("L1SYM_CACHE_DIR", str(tmp_path / "cache"))
    cfg = seed.replace(simulation={"t_final": 0.5})
    with monkeypatch.context() as m:
        m.setenv("L1SYM_NO_CACHE", "1")
        assert [cl.simulate_config(cfg).info["build_cache"] for _ in range(2)] == ["off", "off"]
    assert cl.simulate_config(cfg).info["build_cache"] == "miss"
    (entry,) = (tmp_path / "cache").glob(f"{run_cache.ENTRY}-*.npz")
    genuine = tmp_path / "genuine.npz"
    entry.rename(genuine)
    entry.symlink_to(genuine)
    assert cl.simulate_config(cfg).info["build_cache"] == "miss" and not entry.is_symlink()
    os.chmod(entry, 0o666)
    assert cl.simulate_config(cfg).info["build_cache"] == "miss"
    assert cl.simulate_config(cfg).info["build_cache"] == "hit"


@pytest.mark.parametrize("n", [0, 1, 7, 8, 127, 128, 129, 136, 1000, 8193, 20001, 300_007])
def test_pairwise_sum_is_numpys_sum_given_in_pieces(n):
    """PairwiseSum: numpy's pairwise sum of n values given in random pieces, the same double (a plain sum of the
    pieces' sums differs in the last bits: the test tells them apart on the longer arrays)."""
    from l1sym.simulate.reference import PairwiseSum

    rng = np.random.default_rng(n)
    for m in (1, 3):
        a = np.abs(rng.standard_normal((n, m))) * 10.0 ** rng.uniform(-3, 3, size=(n, m))
        acc = PairwiseSum(n * m)
        s = 0
        while s < n:
            e = min(n, s + int(rng.integers(1, 3000)))
            acc.add(a[s:e])
            s = e
        assert acc.total() == np.sum(a), (n, m)
    if n >= 8193:
        assert acc.plain != np.sum(a)  # the chunked sum is not the same double: the reproduction is needed


@pytest.mark.slow
@pytest.mark.parametrize("K", [7, 100])
def test_deviations_of_a_decimated_run_are_of_every_sample(K):
    """Issue 25: simulate_config(decimate=K, deviations=True) flies y_M and the L1 reference system beside the
    run: peak/iae_deviation, x_ref/u_ref deviations and bound_ratio are the undecimated run's doubles, the reference
    rows are its rows at the kept samples, and measured on the kept rows alone they would differ."""
    from l1sym.analysis.bounds import run_bounds
    from l1sym.config import default_config
    from l1sym.simulate.closed_loop import desired_deviation

    cfg = default_config().replace(simulation={"t_final": 20.0}, reference={"t0": 0.5})
    law = cfg.controller.law
    full = simulate_config(cfg)
    assert simulate_config(cfg, deviations=True).deviations is None  # every row is kept: measured on them
    dec = simulate_config(cfg, decimate=K, deviations=True)
    assert desired_deviation(cfg, dec) == desired_deviation(cfg, full)
    rows_f, met_f, _ = run_bounds(cfg, law, full)
    rows_d, met_d, _ = run_bounds(cfg, law, dec)
    assert met_d == met_f and met_f["bound_ratio"] is not None
    for key in ("x_ref", "u_ref"):
        assert np.array_equal(rows_f[key][::K], rows_d[key]), key
    only = desired_deviation(cfg, simulate_config(cfg, decimate=100))  # the kept rows alone
    assert only["peak_deviation"] != desired_deviation(cfg, full)["peak_deviation"]
    only_desired = simulate_config(cfg, decimate=K, deviations=("desired",))
    assert set(only_desired.deviations) == {"desired"}
    with pytest.raises(ConfigTypeError, match="deviations"):
        simulate_config(cfg, decimate=K, deviations=("bounds",))


@pytest.mark.slow
def test_deviations_of_a_decimated_diverged_run_cover_the_samples_before_it():
    """A run that diverges: the streamed deviations are of the samples before the divergence, as the undecimated
    run's (the peak the same double, the integral to rounding: its length was not known in advance)."""
    from l1sym.config import default_config
    from l1sym.simulate.closed_loop import desired_deviation

    cfg = default_config().replace(simulation={"t_final": 5.0}, uncertainty={"f1": "50 * x[1]**3"})
    full = simulate_config(cfg)
    assert full.diverged
    dec = simulate_config(cfg, decimate=10, deviations=True)
    assert dec.diverged_at_s == full.diverged_at_s
    a, b = desired_deviation(cfg, full), desired_deviation(cfg, dec)
    assert b["peak_deviation"] == a["peak_deviation"]
    assert b["iae_deviation"] == pytest.approx(a["iae_deviation"], rel=1e-12, abs=0.0)
    from l1sym.analysis.bounds import run_bounds

    rows_f, met_f, _ = run_bounds(cfg, cfg.controller.law, full)
    rows_d, met_d, _ = run_bounds(cfg, cfg.controller.law, dec)
    assert met_d == met_f and met_f["x_ref_deviation"] is not None
    for key in ("x_ref", "u_ref"):  # the reference system's rows to the end, as the undecimated run gives them
        assert np.array_equal(rows_f[key][::10], rows_d[key], equal_nan=True), key
