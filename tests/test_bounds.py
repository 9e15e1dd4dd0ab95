"""The L1 theory's guaranteed bounds (l1sym.analysis.bounds) and the reference system flown beside a run
(l1sym.simulate.reference): every reference value computed independently here (scipy's solve_ivp of the reference
ODE written out by hand, closed forms of the alpha integrals, the theorem's map H_xm C H1^-1 C from transfer
functions), then the guarantee tested against simulated runs on cases the code was not written for."""

from __future__ import annotations

import json
import math
import warnings

import numpy as np
import pytest
import scipy.integrate
import scipy.linalg
from conftest import MIMO, seed_dict
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from l1sym import Design
from l1sym.analysis.bounds import bound_maps, bounds_config, sampling_terms
from l1sym.cli import main
from l1sym.config import config_from_dict, default_config, load_config
from l1sym.design.build import design_from_config
from l1sym.step.builder import controller_from_config

CASES = __import__("pathlib").Path(__file__).resolve().parents[1] / "analysis" / "cases"


def _run(config, law, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return Design.from_config(config).simulate(law, **kw)


# -- the pieces, against closed forms and independent code -------------------------------------------------------


def test_alphas_of_a_scalar_predictor_bound_their_closed_forms():
    """A_s = -a, B = b: alpha_1 = 1, alpha_2 = b (1 - e^-aTs) / a, alpha_3 = e^-aTs (from Phi = (1 - e^-aTs) / a),
    alpha_sigma = e^-aTs (the leakage); the Riemann sums are upper bounds within their inflation e^(a h) - 1 <= 1e-3."""
    a, b, Ts = 40.0, 3.0, 2e-3
    t = sampling_terms(np.array([[-a]]), np.array([[b]]), Ts)
    e = math.exp(-a * Ts)
    exact = {"alpha_1": 1.0, "alpha_2": b * (1 - e) / a, "alpha_3": e, "alpha_sigma": e}
    for key, value in exact.items():
        assert value <= t[key] <= value * (1 + 2e-3), (key, t[key], value)


def test_reference_system_of_the_none_law_is_the_run_itself():
    """With u_a = 0 the reference system is the plant: two codes (the simulator's affine kernel, the reference
    recursion) fly the same x to rounding; the bound is 0 and no ratio is formed against it."""
    run = _run(default_config(), "none")
    assert np.max(np.abs(run["x_ref"] - run.x)) < 1e-9
    assert np.max(np.abs(run["u_ref"] - run.u)) < 1e-12
    assert run.tail["bounds"]["gamma_x"] == 0.0 and run.metrics["bound_ratio"] is None
    assert any("below the rounding" in note for note in run.tail["bounds"]["notes"])


def test_reference_system_of_dcgain_against_solve_ivp_of_the_equations_written_out():
    """The seed's dcgain reference system written by hand (x, the C1 state, the H2 block, the C2 state), integrated
    by scipy's DOP853 sample by sample with r held, against l1sym's exact-ZOH reference rows, to 1e-8."""
    cfg = default_config().replace(simulation={"t_final": 3.0})
    run = _run(cfg, "dcgain")
    A = np.array([[-10.0, -50.0], [1.0, 0.0]])
    B1, B2, C = np.array([2000.0, 0.0]), np.array([0.0, 1.0]), np.array([0.0, 1.0])
    Kr, w1, w2, f1, f2 = 0.025, 40.0, 40.0, 0.05, 0.001
    h1dc = -C @ np.linalg.solve(A, B1)

    def rhs(t, z, r):
        x, q1, h, q2 = z[:2], z[2], z[3:5], z[5]
        u_a = -q1 - q2
        return np.r_[
            A @ x + B1 * (Kr * r + u_a + f1) + B2 * f2, w1 * (f1 - q1), A @ h + B2 * f2, w2 * (C @ h / h1dc - q2)
        ]

    Ts, k = 1e-3, run.t.size
    z, xs = np.zeros(6), []
    for i in range(k):
        xs.append(z[:2].copy())
        r = 1.0 if i * Ts >= 2.0 - 1e-12 else 0.0
        z = scipy.integrate.solve_ivp(rhs, (0, Ts), z, args=(r,), method="DOP853", rtol=1e-12, atol=1e-14).y[:, -1]
    assert np.max(np.abs(np.array(xs) - run["x_ref"])) < 1e-8


@pytest.mark.parametrize("case", ["seed", "lateral_beta_phi"])
def test_M_x_of_the_original_law_is_the_theorems_H_xm_C_H1inv_C(case):
    """For the theorem's law (C1 = C2 = C, L_p = 0) the map of the bound is H_xm(s) C(s) H1(s)^-1 C: evaluated here
    from the design matrices at 12 frequencies against l1sym's realisation of H_xm Lambda B^-1 (sI - A_s) (which
    carries the law block's sign, u_a = -Lambda sigma_hat)."""
    cfg = default_config() if case == "seed" else load_config(CASES / f"{case}.toml")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        design = design_from_config(cfg)
        ctrl = controller_from_config(cfg, "original", design=design)
    M = design.nominal
    maps = bound_maps(M, ctrl.law, ctrl.adaptation.A_s)
    w, n = cfg.controller.omega_matched, M.n
    for om in np.logspace(-1, 3, 12):
        s = 1j * om
        R = np.linalg.inv(s * np.eye(n) - M.A_m)
        H1 = M.C @ R @ M.B_1
        theorem = (R @ M.B_1) * (w / (s + w)) @ np.linalg.solve(H1, M.C)
        assert np.allclose(-maps["M_x"].frequency_response(s), theorem, rtol=1e-8, atol=1e-10 * np.abs(theorem).max())


def test_seed_original_M_x_norm_is_twice_the_bandwidth():
    """Seed: H_xm H1^-1 = [s; 1], so M_x = C(s) [s; 1] [0 1] and ||M_x||_L1 = ||w s / (s + w)||_L1 = 2 w (impulse
    response w delta - w^2 e^-wt)."""
    b = bounds_config(default_config(), ["original"])["laws"]["original"]
    assert b["norms"]["M_x"] == pytest.approx(80.0, rel=1e-8)


# -- the guarantee -----------------------------------------------------------------------------------------------


def _named_cases():
    lateral = load_config(CASES / "lateral_beta_phi.toml").replace(simulation={"t_final": 8.0})
    mimo = config_from_dict(
        {
            **MIMO,
            "controller": {k: v for k, v in MIMO["controller"].items() if k != "L_p"},
            "uncertainty": {"f1": [0.2, -0.1], "f2": [0.05, 0.02]},
        }
    )
    nmp = load_config(CASES / "nmp_gamma.toml").replace(uncertainty={"input_gain": np.eye(1)})
    return [
        (
            # K = 0.002: at Ts = 1 ms the prediction-error gain (288 dcgain, 880 original) times K is >= 1, the
            # theorem needs a shorter Ts: 0.25 ms
            "seed, x-affine f1 (K = 0.002 < K_max), Ts 0.25 ms",
            config_from_dict(
                seed_dict(
                    uncertainty={"f1": "0.05 + 0.002*x[1]"}, controller={"Ts": 2.5e-4}, simulation={"t_final": 4.0}
                )
            ),
            ("dcgain", "original", "matched"),
        ),
        (
            "seed, f1 = 0.05 sin(3t)",
            config_from_dict(seed_dict(uncertainty={"f1": "0.05*sin(3*t)"})),
            ("dcgain", "original"),
        ),
        (
            "seed, Ts 2 ms, w 100",
            default_config().replace(controller={"Ts": 2e-3, "omega_matched": 100.0, "omega_unmatched": 100.0}),
            ("dcgain", "original"),
        ),
        ("lateral beta-phi", lateral, ("dcgain", "original")),
        ("4x2 MIMO", mimo, ("dcgain", "matched")),
        ("nmp gamma, Lambda = I", nmp, ("dcgain",)),
    ]


@pytest.mark.slow
@pytest.mark.parametrize("name,config,laws", _named_cases(), ids=[c[0] for c in _named_cases()])
def test_no_run_exceeds_its_bound_on_cases_the_code_was_not_written_for(name, config, laws):
    for law in laws:
        run = _run(config, law)
        b = run.tail["bounds"]
        assert b["applies"], (name, law, b["reasons"])
        assert not run.metrics["diverged"]
        assert 0.0 < run.metrics["bound_ratio"] <= 1.0, (name, law, run.metrics["bound_ratio"])
        if run.metrics["bound_ratio_u"] is not None:
            assert run.metrics["bound_ratio_u"] <= 1.0, (name, law)


@st.composite
def _stable_plants(draw):
    """Random stable SISO design models (n = 2 or 3, a complex pair and a real pole), constant or slowly varying
    uncertainty, and a sample time and bandwidth in the usual range."""
    n = draw(st.sampled_from([2, 3]))
    re = draw(st.floats(1.0, 6.0))
    im = draw(st.floats(0.5, 6.0))
    real = [[-draw(st.floats(0.5, 8.0))]] if n == 3 else []
    rng = np.random.default_rng(draw(st.integers(0, 2**31)))
    A = scipy.linalg.block_diag(np.array([[-re, im], [-im, -re]]), *real)
    T = rng.normal(size=(n, n)) + 2 * np.eye(n)
    A = T @ A @ np.linalg.inv(T)
    B1 = rng.normal(size=(n, 1))
    Cm = rng.normal(size=(1, n))
    f1 = draw(st.floats(0.01, 0.2)) * draw(st.sampled_from([-1, 1]))  # an uncertainty above rounding
    f2 = draw(st.floats(0.001, 0.02)) * draw(st.sampled_from([-1, 1]))
    timed = draw(st.booleans())
    return {
        "name": "random",
        "plant": {"A_m": A.tolist(), "B_1": B1.tolist(), "C": Cm.tolist()},
        "controller": {
            "Ts": draw(st.sampled_from([2e-4, 5e-4, 1e-3, 2e-3])),
            "omega_matched": draw(st.floats(5.0, 60.0)),
            "omega_unmatched": draw(st.floats(5.0, 60.0)),
        },
        "uncertainty": {"f1": f"{f1}*cos(2*t)" if timed else f1, "f2": f2},
        "reference": {"t0": 0.5},
        "simulation": {"t_final": 3.0},
    }


@pytest.mark.slow
@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(case=_stable_plants(), law=st.sampled_from(["dcgain", "matched"]))
def test_no_run_exceeds_its_bound_on_random_stable_plants(case, law):
    from hypothesis import assume

    from l1sym.errors import L1symError

    try:
        cfg = config_from_dict(case)
        Design.from_config(cfg)
    except L1symError:  # a random plant l1sym refuses (H1(0) singular, B ill-conditioned): not a case
        assume(False)
    run = _run(cfg, law)
    b = run.tail["bounds"]
    assert b["applies"], b["reasons"]
    assert run.metrics["bound_ratio"] <= 1.0


def test_the_bound_falls_with_Ts_at_the_order_the_theorem_states():
    """gamma_0(Ts) -> 0 as Ts -> 0 with alpha_2, alpha_4 = O(Ts) and alpha_1, alpha_3 -> 1: gamma_x is O(Ts), a
    log-log slope of 1 between Ts = 1e-4 and 5e-5 (measured 1.00); the measured deviation falls at the same order."""
    out = {}
    for Ts in (1e-4, 5e-5):
        cfg = default_config().replace(controller={"Ts": Ts}, simulation={"t_final": 3.0})
        for law in ("dcgain", "original"):
            run = _run(cfg, law)
            out[law, Ts] = (run.tail["bounds"]["gamma_x"], run.metrics["x_ref_deviation"])
    for law in ("dcgain", "original"):
        slope = math.log(out[law, 1e-4][0] / out[law, 5e-5][0]) / math.log(2.0)
        assert 0.95 <= slope <= 1.1, (law, slope)
        measured = math.log(out[law, 1e-4][1] / out[law, 5e-5][1]) / math.log(2.0)
        assert 0.9 <= measured <= 1.1, (law, measured)


def test_the_seed_bound_is_not_vacuous():
    """Seed at Ts = 1 ms: the measured deviation from the reference system is 1.3 % of gamma_x for dcgain and 0.11 %
    for the original law (its gamma_x = 2 w gamma_0 grows with the bandwidth); finite and within three decades."""
    for law, lo in (("dcgain", 5e-3), ("original", 5e-4)):
        run = _run(default_config(), law)
        assert lo <= run.metrics["bound_ratio"] <= 1.0, (law, run.metrics["bound_ratio"])


def test_an_uncertainty_beyond_the_class_exceeds_the_bound():
    """The config claims check.lipschitz = 0 (and the bound uses |f(t, 0)| = 0.05), but f1 = 0.05 + tanh(0.2 x1)
    has Lipschitz constant 0.2, beyond the class (the L1-norm condition tolerates 0.012): the run stays bounded and
    its deviation exceeds gamma_x (measured ratio 16 for dcgain, 1.7 for original) -- the check can fail."""
    cfg = config_from_dict(seed_dict(uncertainty={"f1": "0.05 + tanh(0.2*x[0])"}, check={"lipschitz": [0.0, 0.0]}))
    for law in ("dcgain", "original"):
        run = _run(cfg, law)
        assert not run.metrics["diverged"]
        assert run.metrics["bound_ratio"] > 1.0, (law, run.metrics["bound_ratio"])


# -- outside the class: said, not computed --------------------------------------------------------------------


@pytest.mark.parametrize(
    "tables,needle",
    [
        ({"controller": {"L_p": [[-5.0, 0.0], [0.0, -5.0]]}}, "controller.L_p"),
        ({"uncertainty": {"input_gain": 0.8}}, "uncertainty.input_gain"),
        ({"uncertainty": {"input_delay": 0.002}}, "uncertainty.input_delay"),
        ({"uncertainty": {"f1": "0.05 + 0.5*x[1]"}}, "L1-norm condition fails"),
        ({"uncertainty": {"f1": "0.05 + 0.001*x[1]*x[1]"}}, "check.state_box"),
        (  # an L1 norm the routine refuses (a 1e6 rad/s filter on a 5 1/s plant): said, not raised
            {"controller": {"omega_matched": 1e6, "omega_unmatched": 1e6, "Ts": 1e-6}, "simulation": {"t_final": 0.01}},
            "not computed: L1 norm",
        ),
    ],
)
def test_outside_the_class_the_bound_is_null_with_the_reason(tables, needle):
    b = bounds_config(config_from_dict(seed_dict(**tables)), ["dcgain"])["laws"]["dcgain"]
    assert b["applies"] is False and b["gamma_x"] is None
    assert any(needle in r for r in b["reasons"]), b["reasons"]


def test_a_box_the_trajectory_leaves_is_refused():
    """f1 = 0.05 + 0.001 x2^2 on the box |x| <= (1, 0.5): K is estimated there, but the reference system alone
    reaches x2 = 1 (the step), so rho leaves the box and no bound is claimed."""
    cfg = config_from_dict(seed_dict(uncertainty={"f1": "0.05 + 0.001*x[1]*x[1]"}, check={"state_box": [1.0, 0.5]}))
    b = bounds_config(cfg, ["dcgain"])["laws"]["dcgain"]
    assert b["applies"] is False and any("leaves check.state_box" in r for r in b["reasons"]), b["reasons"]


def test_the_original_law_on_a_nmp_plant_has_no_bound():
    nmp = load_config(CASES / "nmp_gamma.toml").replace(uncertainty={"input_gain": np.eye(1)})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        b = bounds_config(nmp, ["original", "dcgain"])["laws"]
    assert b["original"]["applies"] is False and any("unstable" in r for r in b["original"]["reasons"])
    assert b["dcgain"]["applies"] is True and math.isfinite(b["dcgain"]["gamma_x"])


# -- the commands ----------------------------------------------------------------------------------------------


def test_check_and_simulate_json_carry_the_bounds(tmp_path, capsys):
    cfg = tmp_path / "seed.toml"
    cfg.write_text((CASES / "seed_siso.toml").read_text().replace("t_final = 10.0", "t_final = 4.0"))
    assert main(["check", str(cfg), "--json", str(tmp_path / "c.json")]) == 0
    c = json.loads((tmp_path / "c.json").read_text())
    assert set(c["bounds"]["laws"]) == {"none", "matched", "original", "dcgain"}
    assert "Hovakimyan" in c["bounds"]["theorem"]
    assert "guaranteed bounds" in capsys.readouterr().out
    assert main(["simulate", str(cfg), "--json", str(tmp_path / "s.json"), "--decimate", "10"]) == 0
    assert main(["simulate", str(cfg), "--json", str(tmp_path / "every.json")]) == 0
    s = json.loads((tmp_path / "s.json").read_text())
    every = json.loads((tmp_path / "every.json").read_text())
    assert len(s["x_ref"]) == len(s["x"]) == 401 and len(s["u_ref"][0]) == 1
    assert s["x_ref"] == every["x_ref"][::10] and s["u_ref"] == every["u_ref"][::10]  # the kept samples' rows
    dev = np.max(np.abs(np.array(every["x_ref"]) - np.array(every["x"])))  # the deviation is of every sample
    kept = np.max(np.abs(np.array(s["x_ref"]) - np.array(s["x"])))
    assert s["metrics"]["x_ref_deviation"] == dev > kept  # (the kept rows alone miss the peak here)
    assert s["metrics"]["bound_ratio"] == pytest.approx(dev / s["bounds"]["gamma_x"], rel=1e-12)
    assert s["bounds"]["gamma_x"] == pytest.approx(c["bounds"]["laws"]["dcgain"]["gamma_x"], rel=1e-9)
    out = capsys.readouterr().out
    assert "<= gamma_x" in out and "ratio" in out


@pytest.mark.slow
def test_the_readme_worked_example_is_what_the_commands_print(tmp_path, capsys):
    """README's worked example of the bounds: each line it shows is a line check / simulate print on the seed case."""
    readme = (CASES.parents[1] / "README.md").read_text(encoding="utf-8")
    block = readme.split("The guaranteed bounds, worked on the seed case", 1)[1].split("```sh\n", 1)[1].split("```")[0]
    shown = [line for line in block.splitlines() if line and not line.startswith("$ ")]
    assert len(shown) == 4
    seed = str(CASES / "seed_siso.toml")
    assert main(["check", seed]) == 0
    assert main(["simulate", seed, "--json", str(tmp_path / "run.json")]) == 0
    printed = capsys.readouterr().out.splitlines()
    for line in shown:
        assert line in printed, line


def _same(a, b, path=""):
    """Equal JSON-like documents, floats to 1e-12 relative (NaN equal to NaN)."""
    if isinstance(a, dict):
        assert set(a) == set(b), path
        for key in a:
            _same(a[key], b[key], f"{path}.{key}")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            _same(x, y, f"{path}[{i}]")
    elif isinstance(a, float) and isinstance(b, float):
        assert (math.isnan(a) and math.isnan(b)) or a == pytest.approx(b, rel=1e-12, abs=0.0), (path, a, b)
    else:
        assert a == b, (path, a, b)


@pytest.mark.parametrize(
    "case",
    ["seed", "lateral_beta_phi.toml", pytest.param("b747_altitude.toml", marks=pytest.mark.slow)],
)
def test_check_bounds_are_the_bounds_computed_law_by_law_the_slow_way(monkeypatch, case):
    """check's bounds share what the laws have in common (the norm of H_xm, the alpha's of A_s, the desired peak:
    computed once per config) and step the L1 norms many blocks per numpy call; the reference here computes each
    law's bounds on its own, every norm stepped one block at a time: every number agrees to 1e-12 relative."""
    from l1sym.analysis import l1norm
    from l1sym.analysis.bounds import law_bounds
    from l1sym.analysis.check import check_config
    from l1sym.plant.true_plant import true_plant_from_config

    config = default_config() if case == "seed" else load_config(CASES / case)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        fast = check_config(config)["bounds"]["laws"]
        monkeypatch.setattr(l1norm, "_BATCH_BLOCKS", 1)
        design = design_from_config(config)
        plant = true_plant_from_config(config, design)
        slow = {
            law: law_bounds(config, design, plant, controller_from_config(config, law, design=design)).to_dict()
            for law in fast
        }
    assert sum(v is not None for law in fast for v in fast[law]["norms"].values()) >= 12  # norms really computed
    _same(fast, slow)


@pytest.mark.parametrize("cols", [1, 2, 3, 5])
def test_fast_row_reductions_are_numpys_doubles(cols):
    """The desired peak's and run_bounds' reductions (column by column, one temporary) give numpy's own doubles:
    NaN kept, -0.0 read as 0.0, inf kept."""
    from l1sym.analysis.bounds import _largest_abs, _largest_difference, _row_max

    rng = np.random.default_rng(cols)
    a = rng.normal(size=(4000, cols)) * 10.0 ** rng.integers(-300, 300, size=(4000, cols))
    a[5, 0], a[7, -1], a[9] = np.nan, -np.inf, -0.0
    b = rng.normal(size=a.shape)
    assert np.array_equal(_row_max(np.abs(a)), np.max(np.abs(a), axis=1), equal_nan=True)
    assert np.max(np.abs(a), axis=1).tobytes() == _row_max(np.abs(a)).tobytes()
    for x, y in ((a, b), (b, a), (b[10:], b[:-10])):
        ref = float(np.max(np.abs(x - y)))
        assert _largest_difference(x, y) == ref or (math.isnan(ref) and math.isnan(_largest_difference(x, y)))
    for x in (a, b, a[9:10], -b, np.full((3, cols), -0.0)):
        ref, got = float(np.max(np.abs(x))), _largest_abs(x)
        assert math.copysign(1.0, got) == math.copysign(1.0, ref) and (
            got == ref or (math.isnan(ref) and math.isnan(got))
        )
