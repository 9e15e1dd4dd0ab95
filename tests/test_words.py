"""Every derived word is a claim: inside / on / outside, the A5 column against the law's line, third-party
warnings, the sampling advice and the zeros of H2 (l1sym.analysis.check, l1sym.zeros, l1sym.io.text)."""

import importlib.util
import json
import warnings
from pathlib import Path

import numpy as np
import pytest

from l1sym import SamplingWarning, design_adaptation, design_model
from l1sym.analysis.check import check_config, sampling_adequacy
from l1sym.config import config_from_dict
from l1sym.io.text import format_check
from l1sym.tolerances import UNIT_CIRCLE_TOL
from l1sym.zeros import circle_side, radius_text

#: H1 = (s^2 + 1) / ((s + 1)(s + 2)(s + 3)) in controllable form: zeros at s = +-1j exactly, so the original law's
#: realisation has poles at +-1j, z = e^(+-1j Ts) on the unit circle (|z| = 1 to rounding).
AXIS = {
    "name": "axis-zeros",
    "plant": {
        "A_p": [[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-6.0, -11.0, -6.0]],
        "B_1": [[0.0], [0.0], [1.0]],
        "C": [[1.0, 0.0, 1.0]],
        "baseline_poles": [-1.0, -2.0, -3.0],
    },
    "controller": {"law": "original", "Ts": 1e-3, "omega_matched": 20.0, "omega_unmatched": 20.0},
    "uncertainty": {"f1": 0.05, "f2": [0.001, 0.0]},
    "check": {"laws": ["original", "dcgain"]},
}


@pytest.fixture(scope="module")
def axis_report():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        rep = check_config(config_from_dict(AXIS))
    return json.loads(json.dumps(rep.to_dict())), [str(w.message) for w in caught]


def test_circle_side_uses_the_one_stated_tolerance():
    tol = UNIT_CIRCLE_TOL
    z = np.array([1 - 9.7e-11, 1 - 2 * tol, 1 + 2 * tol, 1 + 0.5 * tol, np.exp(1j * 0.3), 0.5j, -1.0 - 1e-3])
    assert circle_side(z).tolist() == ["on", "inside", "outside", "on", "on", "inside", "outside"]
    # the radius printed says on which side of 1 it is, where ".9g" would print a bare "1"
    assert f"{1 - 9.7e-11:.9g}" == "1"
    assert radius_text(1 - 9.7e-11) == "1 - 9.7e-11" and radius_text(1 + 3e-12) == "1 + 3e-12"
    assert radius_text(0.995) == "0.995" and radius_text(1.5) == "1.5"


def test_poles_on_the_unit_circle_are_called_on_not_outside(axis_report):
    rep, _ = axis_report
    orig = rep["laws"]["original"]
    poles = np.array([complex(*p) for p in orig["poles"]])
    assert orig["internally_stable"] is False
    # independent: the poles themselves; none beyond 1 + tol, some within tol of 1
    r = np.abs(poles)
    assert np.all(r <= 1 + UNIT_CIRCLE_TOL) and np.any(np.abs(r - 1) <= UNIT_CIRCLE_TOL)
    ev = orig["evidence"]
    assert "outside the unit circle" not in ev and ">= 1" not in ev
    assert "on the unit circle, none outside" in ev
    # the law's poles at s = +-1j: "on the unit circle" beside the s-plane values it names
    assert "the law's realisation has pole(s) on the unit circle, s = 0+1j, 0-1j (the imaginary axis" in ev
    s_law = np.log(np.array([complex(*p) for p in orig["unstable_law_poles"]])) / rep["Ts"]
    np.testing.assert_allclose(np.sort(s_law.imag), [-1.0, 1.0], atol=1e-9)
    np.testing.assert_allclose(s_law.real, 0.0, atol=UNIT_CIRCLE_TOL / rep["Ts"])
    # the table prints the radius with the digits that decide the word
    text = format_check(rep)
    assert "|z|>=1" not in text and "controller poles not inside" in text  # the column's words: tolerance, not >= 1
    row = next(line for line in text.splitlines() if line.startswith("  original "))
    assert f" {radius_text(orig['spectral_radius'])} " in row and radius_text(orig["spectral_radius"]) != "1"


def test_a_radius_just_below_one_is_on_the_circle_in_the_words():
    from l1sym.analysis.check import _radius_words

    rho = 1 - 9.7e-11
    words = _radius_words(rho, np.array([rho, 0.5]))
    assert "outside" not in words.replace("none outside", "") and "1 closed-loop pole(s) on the unit circle" in words
    assert "1 - 9.7e-11" in words
    words = _radius_words(1.003, np.array([1.003, 1 - 1e-12, 0.2]))
    assert "1 closed-loop pole(s) outside the unit circle and 1 on it" in words


def test_the_a5_column_and_the_law_line_agree(axis_report):
    rep, caught = axis_report
    assert rep["assumptions"]["A5"]["holds"] is None  # zeros within the axis band: undecided
    assert "?" in format_check(rep).splitlines()[8]  # the A5 row of the table
    lines = [rep["laws"]["original"]["evidence"], *rep["warnings"], *caught]
    assert not any("Assumption 5 fails" in w for w in lines)
    assert any("Assumption 5 (open left half plane) cannot be confirmed" in w for w in rep["warnings"])


def test_third_party_warnings_are_said_in_l1sym_words(axis_report):
    rep, caught = axis_report
    # scipy's Lyapunov solver warned 'Input "a" has an eigenvalue pair whose sum is very close to or exactly zero'
    # on the reference system with the law's poles at +-1j
    for w in [*rep["warnings"], *caught]:
        assert 'Input "a"' not in w and "perturbing the coefficients" not in w
    l1 = rep["laws"]["original"]["l1_condition"]
    assert l1["holds"] is None
    assert "edge of stability" in l1["evidence"] and "imaginary axis" in l1["evidence"]


# -- sampling advice ----------------------------------------------------------------------------------------------

#: A short period with altitude: x = (alpha rad, q rad/s, h ft), u = elevator; h' = V (theta - alpha) folded into
#: the closed loop as a slow mode.  A_m is Hurwitz (baseline closed), B_2 spans q' and h' (two unmatched directions).
SP_A = np.array([[-1.2, 1.0, 0.0], [-4.0, -1.6, -0.002], [-800.0, 0.0, -0.5]])
SP_B1 = np.array([[-0.12], [-6.0], [0.0]])
SP_B2 = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
SP_C = np.array([[0.0, 0.0, 1.0]])


def _scaled(T):
    """The same plant with its states in other units, x' = T x, and B_2 written as the same unit vectors in the new
    coordinates (the unmatched f2 now per the new units: B_2' = T B_2 D with D diagonal)."""
    Ti = np.linalg.inv(T)
    return design_model(T @ SP_A @ Ti, T @ SP_B1, SP_C @ Ti, SP_B2)


def test_the_sampling_verdict_does_not_depend_on_units():
    ft = design_model(SP_A, SP_B1, SP_C, SP_B2)
    hft = _scaled(np.diag([1.0, 1.0, 0.01]))  # altitude in 100 ft
    deg = _scaled(np.diag([57.29577951308232, 57.29577951308232, 1.0]))  # alpha, q in degrees
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        runs = [sampling_adequacy(design_adaptation(m, 0.02), m) for m in (ft, hft, deg)]
    # the old entry-wise measure moves with the units (an off-diagonal entry maps f_j to sigma_i in their ratio) ...
    devs = [r.worst_deviation for r in runs]
    assert max(devs) / min(devs) > 10
    # ... the verdict's measure, the advised Ts and the words do not
    for r in runs[1:]:
        np.testing.assert_allclose(r.output_leakage, runs[0].output_leakage, rtol=1e-9)
        assert r.Ts_for_target == pytest.approx(runs[0].Ts_for_target, rel=1e-5)
        assert r.adequate == runs[0].adequate


def test_output_leakage_against_the_simulated_steady_state():
    """Independent: the dcgain law flown (design model, constant f, Lambda = I) settles at y - r = H(0)(I - L) f;
    the measure for f along one channel is |y - r| / |H(0) f| of that run."""
    from l1sym.analysis.check import output_leakage, steady_state_offsets

    model = design_model(SP_A, SP_B1, SP_C, SP_B2)
    ad = design_adaptation(model, 0.02)
    per = output_leakage(ad, model)
    H0 = np.hstack([model.H1_dc, model.H2_dc])
    for j in range(3):
        f = np.zeros(3)
        f[j] = 1.0
        ss = steady_state_offsets(model, ad, f)["dcgain"]["y_minus_r"][0]
        assert abs(ss) / abs(H0[0, j]) == pytest.approx(per[j], rel=1e-9)


def test_the_diagonal_case_in_closed_form():
    # diagonal A_s and B commute: L = diag(e^{a_j Ts}), so each channel keeps 1 - e^{a_j Ts} of its effect
    from l1sym.analysis.check import output_leakage

    model = design_model(np.diag([-3.0, -40.0]), [[5.0], [0.0]], [[1.0, 1.0]], B_2=[[0.0], [0.2]])
    ad = design_adaptation(model, 2e-3)
    np.testing.assert_allclose(output_leakage(ad, model), 1 - np.exp(np.array([-3.0, -40.0]) * 2e-3), rtol=1e-12)


def test_advice_that_is_no_rate_to_adopt_says_what_it_measures():
    model = design_model(np.diag([-3.0, -400.0]), [[5.0], [0.0]], [[1.0, 1.0]], B_2=[[0.0], [0.2]])
    with pytest.warns(SamplingWarning) as rec:
        s = sampling_adequacy(design_adaptation(model, 0.01), model)  # 1 - e^{-4} of f2's effect is left
    assert s.adequate is False and s.worst_channel == "f2[0]"
    assert s.worst_output_leakage == pytest.approx(1 - np.exp(-4.0), rel=1e-12)
    assert s.Ts_for_target < 0.1 * s.Ts
    text = next(str(w.message) for w in rec if "uncancelled" in str(w.message))
    assert "not a rate to adopt" in text and "steady-state error of a constant uncertainty" in text
    assert s.notes == (text,) and s.to_dict()["warning"] == text  # the prose apart from the numbers
    # one that is a rate to adopt is advised plainly
    with pytest.warns(SamplingWarning) as rec:
        s = sampling_adequacy(design_adaptation(model, 2.5e-4), model)
    text = next(str(w.message) for w in rec if "uncancelled" in str(w.message))
    assert s.Ts_for_target >= 0.1 * s.Ts and "brings every channel within 1 %" in text


# -- zeros of H2 -------------------------------------------------------------------------------------------------


def test_h2_zeros_per_column_depend_on_the_basis_and_the_whole_does_not():
    from l1sym.analysis.check import h2_transmission_zeros, h2_zeros
    from l1sym.zeros import transmission_zeros

    # a 4-state, 2-input plant: H2 is 2 x 2, so its transmission zeros as a whole exist generically
    rng = np.random.default_rng(7)
    A = np.diag([-1.0, -2.0, -3.0, -4.0]) + 0.3 * rng.standard_normal((4, 4))
    B1 = rng.standard_normal((4, 2))
    C = rng.standard_normal((2, 4))
    B2 = rng.standard_normal((4, 2))
    S = np.array([[1.0, 2.0], [-0.5, 3.0]])
    one, other = design_model(A, B1, C, B2), design_model(A, B1, C, B2 @ S)
    # per column: on a single-output plant each column of B_2 gives a SISO H2_j with zeros, and B_2 S other ones
    siso = design_model(SP_A, SP_B1, SP_C, SP_B2), design_model(SP_A, SP_B1, SP_C, SP_B2 @ S)
    cols, cols_s = ([[complex(*p) for p in col] for col in h2_zeros(m)] for m in siso)
    a, b = np.sort_complex(np.array(cols[0], dtype=complex)), np.sort_complex(np.array(cols_s[0], dtype=complex))
    assert a.size != b.size or not np.allclose(a, b, rtol=1e-6)  # here: none for q' alone, a pair for q' - h'/2
    whole = np.sort_complex(np.array([complex(*p) for p in h2_transmission_zeros(one)]))
    whole_s = np.sort_complex(np.array([complex(*p) for p in h2_transmission_zeros(other)]))
    assert whole.size == 2
    np.testing.assert_allclose(whole_s, whole, rtol=1e-8)
    # independent: the pencil code on the square H2
    np.testing.assert_allclose(
        np.sort_complex(transmission_zeros(A, B2, C, method="pencil")), np.sort_complex(whole), rtol=1e-8
    )
    # and the words say which is which
    rep = {"H2": h2_zeros(one), "H2_transmission": h2_transmission_zeros(one)}
    from l1sym.io.text import _h2_lines

    text = "\n".join(_h2_lines(rep))
    assert "depend on the basis chosen for B_2" in text and "the same for every basis of B_2" in text


# -- the reports' sentences --------------------------------------------------------------------------------------

ROOT = Path(__file__).resolve().parents[1]


def _study(name):
    spec = importlib.util.spec_from_file_location(f"study_{name}", ROOT / "analysis" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_seed_integrator_sentence_comes_from_the_runs():
    seed = _study("seed_section3")
    text = seed.integrator_sentence([{"integrator": "exact-zoh"}, {"integrator": "exact-zoh"}])
    assert "exact zero-order-hold" in text and "RK4" not in text  # main said "CasADi's RK4 integrator" always
    assert "RK4" in seed.integrator_sentence([{"integrator": "rk4"}])
    both = seed.integrator_sentence([{"integrator": "rk4"}, {"integrator": "exact-zoh"}])
    assert "RK4" in both and "zero-order-hold" in both
    # and the seed case's own run is exact-zoh (the sentence's input, measured)
    from l1sym import default_config, simulate_config

    res = simulate_config(default_config().replace(simulation={"t_final": 0.01}), "dcgain")
    assert res.info["integrator"] == "exact-zoh"


def test_the_price_trend_is_read_from_the_numbers():
    seed = _study("seed_section3")
    Ts = [1e-4, 1e-3, 5e-3]
    # the seed's measured shape: the dcgain / original peak ratio grows with Ts (main said "shrinks with Ts")
    assert seed.trend_with_Ts([[1.001, 1.05, 1.4], [1.002, 1.2, 2.6]], Ts) == "grows with Ts"
    assert seed.trend_with_Ts([[1.4, 1.05, 1.001]], Ts) == "shrinks as Ts grows"
    assert seed.trend_with_Ts([[1.4, 1.05, 1.5], [1.6, 1.0, 1.1]], Ts) == "does not move one way with Ts"
    assert seed.trend_with_Ts([[1.4, 1.05, 1.001]], [5e-3, 1e-3, 1e-4]) == "grows with Ts"  # order by Ts, not column


def test_the_matched_only_steady_error_is_split_and_the_split_matches_the_run():
    """Independent: the matched law flown on the seed case settles at the split's total (closed form from the
    leakage matrix), and 99 % of it is leakage (sigma_1 = 0.990 f1 at Ts = 1 ms), not the unmatched f2."""
    seed = _study("seed_section3")
    from l1sym import default_config, design_model_from_config, simulate_config

    base = default_config()
    model = design_model_from_config(base.plant)
    split = seed.matched_split(model, design_adaptation(model, 1e-3), [0.05, 0.001])
    res = simulate_config(base.replace(simulation={"t_final": 6.0}), "matched")
    assert float(res.y[-1, 0] - res.r[-1, 0]) == pytest.approx(split["total"], rel=1e-6)
    assert split["sigma_1_over_f1"] == pytest.approx(np.exp(-10e-3), rel=1e-3)  # ~ e^{-10 Ts}: the 2000-gain row
    assert split["leakage"] / split["total"] == pytest.approx(0.990, abs=2e-3)
    text = seed.matched_sentence(split, split["total"])
    assert "mostly sampling leakage" in text and "99.0 % is sampling leakage" in text
    # where the unmatched part dominates, the sentence says so
    text = seed.matched_sentence(
        {"leakage": 1e-4, "unmatched": 0.02, "total": 0.0201, "sigma_1_over_f1": 0.999}, 0.0201
    )
    assert "mostly the unmatched f2" in text


def test_structure_counts_the_law_pole_copies():
    st = _study("structure")
    Ts = 1e-3
    z = [[6.726, 0.0]]
    one = [[float(np.exp(6.726 * Ts)), 0.0]]
    # the nmp-gamma case: rho = e^{6.726 Ts} once, for two unmatched directions (main wrote "one copy per direction")
    text = st.law_pole_copies(one, Ts, z, 2)
    assert text.startswith("1 copy of the zero for 2 unmatched directions") and "keeps it once" in text
    two = one + [[float(np.exp(6.726 * Ts)) * (1 + 1e-12), 0.0]]
    assert st.law_pole_copies(two, Ts, z, 2) == "2 copies of the zero for 2 unmatched directions"
    other = [[float(np.exp(3.0 * Ts)), 0.0]]
    assert st.law_pole_copies(other, Ts, z, 1).startswith("0 copies")


def test_the_controller_pole_sentence_is_read_from_the_poles():
    """structure.md said "a pole just outside the unit circle" and "the matched law's corresponding pole is
    stable" as written text; the words now come from circle_side on the check's poles."""
    st = _study("structure")
    Ts = 1e-3
    out = float(np.exp(0.01137 * Ts))
    laws = {
        "dcgain": {"unstable_controller_poles": [[out, 0.0]], "internally_stable": True},
        "matched": {"unstable_controller_poles": []},
    }
    text = st.controller_pole_sentence(laws, Ts)
    assert "has 1 pole outside the unit circle (|z| = 1.00001137), s = 0.01137 rad/s, time constant 88 s" in text
    assert "the matched law's controller has every pole inside the unit circle" in text
    assert "The closed loop stabilises it" in text
    # a pole within UNIT_CIRCLE_TOL of the circle is on it, and an unstable loop is not said to stabilise it
    on = 1 - 0.5 * UNIT_CIRCLE_TOL
    laws = {
        "dcgain": {"unstable_controller_poles": [[on, 0.0], [out, 0.0]], "internally_stable": False},
        "matched": {"unstable_controller_poles": [[out, 0.0]]},
    }
    text = st.controller_pole_sentence(laws, Ts)
    assert "1 pole outside the unit circle" in text and "1 pole on the unit circle (|z| = 1 - 5e-11)" in text
    assert "stabilises" not in text and "the matched law's controller has 1 too" in text
    laws = {"dcgain": {"unstable_controller_poles": [], "internally_stable": True}}
    assert st.controller_pole_sentence(laws, Ts).endswith("has every pole inside the unit circle.")


def test_the_nmp_case_counts_one_open_loop_pole_by_two_methods():
    """Independent: the check's controller poles outside the circle (eigenvalues of the controller) and the margin
    engine's open-loop count agree on the NMP case; both reports' sentences say that number."""
    from l1sym import load_config
    from l1sym.analysis.margins import margins_config
    from l1sym.zeros import circle_side

    st, mg = _study("structure"), _study("margins_original_vs_dcgain")
    cfg = load_config(ROOT / "analysis" / "cases" / "nmp_gamma.toml")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check = check_config(cfg)
        e = margins_config(cfg, laws=["dcgain"]).laws["dcgain"].to_dict()
    rep = check.to_dict()  # the study's sentences read the JSON
    z = check.laws["dcgain"].unstable_controller_poles
    n = int(np.sum(circle_side(z) == "outside"))
    assert n == e["open_loop_unstable_poles"] == 1
    assert "has 1 pole outside the unit circle" in st.controller_pole_sentence(rep["laws"], rep["Ts"])
    text = mg.open_loop_sentence(e)
    assert text.startswith("Its open loop has 1 pole outside the unit circle") and "*lower* gain margin" in text
    assert mg.open_loop_sentence({"open_loop_unstable_poles": 0, "gain_margin_lower": None}).endswith(
        "no pole outside the unit circle, and no lower gain margin."
    )
    assert "has 2 poles outside" in mg.open_loop_sentence({"open_loop_unstable_poles": 2, "gain_margin_lower": 0.1})
    # the law sentence: the words follow the verdicts
    text = st.nmp_law_sentence(rep)
    assert "`original` is internally unstable" in text and "`dcgain` is internally stable" in text
    assert "passes the L1-norm condition" in text and "drops Assumption 5 holds here" in text
    flipped = json.loads(json.dumps(rep))
    flipped["laws"]["dcgain"]["internally_stable"] = False
    flipped["laws"]["dcgain"]["l1_condition"]["holds"] = None
    text = st.nmp_law_sentence(flipped)
    assert "`dcgain` is internally unstable" in text and "leaves undecided the L1-norm" in text
    assert "is not borne out here" in text


def test_the_growth_sentence_follows_the_table():
    st = _study("structure")
    # main: "y is *closer* to zero ... hundreds of times larger" whatever the table said
    text = st.growth_sentence([[1.0, 0.02, 0.01, 0.001, 0.679]], 1.0)
    assert "y is *closer* to zero than the dcgain law's" in text and "679 times" in text and "pass it" in text
    text = st.growth_sentence([[1.0, 0.01, 0.02, 0.001, 0.002]], 1.0)
    assert "no closer to zero" in text and "2 times" in text and "pass it" not in text


def test_the_margins_sweep_counts_distinct_points():
    mg = _study("margins_original_vs_dcgain")

    def pt(value, point, peak):
        return {"value": value, "point": point, "gm": 2.0, "dm": 0.04, "alpha": 0.9, "peak": peak, "settle": 0.1}

    base = (40.0, 40.0, 1e-3)
    sweep = {
        law: {
            "omega_unmatched": [pt(20.0, (20.0, 40.0, 1e-3), 1.0), pt(40.0, base, 1.0)],
            "omega_matched": [pt(40.0, base, 1.0), pt(80.0, (40.0, 80.0, 1e-3), 1.0)],
            "Ts": [pt(1e-3, base, 1.0), pt(2e-3, (40.0, 40.0, 2e-3), 1.0)],
        }
        for law in ("original", "dcgain")
    }
    for p in (p for key in sweep["dcgain"].values() for p in key):
        p["peak"] = 1.1  # the dcgain law peaks higher everywhere
    r = mg._ratios(sweep)
    assert len(r["peak"]) == 4  # 6 entries, the base point three times: 4 distinct (main counted 6)
    # and the real sweep: 6 + 6 + 5 values with the base case on each sweep
    assert len(mg.OMEGAS) * 2 + len(mg.SAMPLE_TIMES) - 2 == len(
        {(w, 40.0, 1e-3) for w in mg.OMEGAS}
        | {(40.0, w, 1e-3) for w in mg.OMEGAS}
        | {(40.0, 40.0, t) for t in mg.SAMPLE_TIMES}
    )


def test_a_negative_ramp_lag_is_named_an_offset():
    from l1sym import default_config, run_metrics, simulate_config
    from l1sym.io.text import format_simulation, ramp_text

    # Fig. 10 unaugmented: f1 = 0.05 puts y 1.8 above the unit ramp (main printed "ramp tracking lag -1.8 s")
    cfg = default_config().replace(reference={"signal": "ramp"})
    res = simulate_config(cfg, "none")
    met = run_metrics(res, t0=cfg.reference.t0, signal="ramp")
    lag = met["channels"][0]["lag_s"]
    assert lag == pytest.approx(-1.8, rel=0.01)
    text = format_simulation(cfg.name, "none", res, met, cfg.reference.t0, 0.1)
    assert "lag -" not in text and "y runs 1.8 s ahead of the ramp (steady offset r - y / slope, not a lag)" in text
    assert ramp_text(0.02).startswith("ramp tracking lag 0.02 s")
    assert ramp_text(float("nan")) == "ramp offset / slope n/a"


def test_loop_breaks_have_one_name_in_every_report():
    """'plant input' meant the u_a break in margins.md and wing_rock.md and the actuator in flight_computer.md: the
    studies name a break as l1sym.analysis.margins.LOOP_BREAKS does, never 'the plant input' for u_a."""
    import re

    for script in sorted((ROOT / "analysis").glob("*.py")):
        text = script.read_text()
        assert not re.search(r"plant input u_a|broken at the plant input|loop at the plant input", text), script.name


def test_one_case_with_two_sets_of_margins_says_why():
    fc = _study("flight_computer")
    from l1sym.analysis.margins import LOOP_BREAKS

    e = {"gain_margin": 40.0, "gain_margin_db": 32.04}
    margins = {
        ("seed", "digital", "original", "actuator"): e,
        ("seed", "digital", "original", "adaptive"): {"gain_margin": 49.5, "gain_margin_db": 33.9},
    }
    text = fc.two_breaks_sentence(margins, "seed", "digital", "original")
    assert "33.9 dB at **adaptive**" in text and "32 dB at **actuator**" in text
    assert LOOP_BREAKS["adaptive"] in text and LOOP_BREAKS["actuator"] in text
    assert "two margins of one design, not one margin measured twice" in text


def test_the_index_lines_are_headlines():
    """Every study report opens with a **Headline.** sentence, which the index shows (main showed a first bullet of
    lateral_directional.md and a fragment of wing_rock.md)."""
    from l1sym.io.report import headline

    for name in ("lateral_directional", "wing_rock", "seed_section3", "structure", "margins", "hypersonic"):
        text = (ROOT / "reports" / f"{name}.md").read_text()
        assert any(line.startswith("**Headline.**") for line in text.splitlines()), name
        assert not headline(text).startswith("**"), name


def test_the_headline_sentences_follow_their_numbers():
    wr, lat = _study("wing_rock"), _study("lateral_directional")
    L = wr.LABEL
    good = {L[law]: ["s", L[law], "10.0", "30.0"] for law in wr.LAWS}
    bank_div = {**{L[law]: ["0.35", L[law], 1e-7] for law in wr.LAWS}, L["none"]: ["0.35", L["none"], "diverged at 61"]}
    counts = {"none": 40, "matched": 100, "dcgain": 100, "original": 99}
    text = wr.headline(0.608, good, counts, 100, bank_div, "28.5 dB / 87°")
    assert text.startswith("**Headline.** On the nonlinear wing every L1 law suppresses the 0.608 rad wing rock")
    assert "recover from 99-100 of 100 starts, the baseline alone from 40" in text
    same = {**counts, "original": 100}
    assert "recover from 100 of 100 starts" in wr.headline(0.608, good, same, 100, bank_div, "x")  # not "100-100"
    assert "the baseline alone diverges and dcgain reaches it to 1e-07 rad" in text
    one_fails = {**good, L["original"]: ["s", L["original"], "diverged at 12", "–"]}
    assert "2 of 3 L1 laws suppress" in wr.headline(0.608, one_fails, counts, 100, bank_div, "x")
    nmp = {"original": {"internally_stable": False}, "dcgain": {"internally_stable": True}}
    text = lat.headline(True, 3e-12, 1.8, 7.5, nmp, "9.866")
    assert "reach the same steady state (states 3e-12 apart)" in text and "up to 1.8 times" in text
    assert "original law is internally unstable and the dcgain law stable" in text
    assert "do NOT reach the same" in lat.headline(False, 1e-3, 1.8, 7.5, nmp, "9.866")


# -- figures ----------------------------------------------------------------------------------------------------


def _pz_report(Ts=0.01):
    """A loop with an unstable pole at s = 9.87 cancelled by a disturbance zero on top of it (the 747 lateral case's
    hidden mode), among stable poles whose 90th percentile sets the s-panel's scale."""
    s_poles = np.array([-20.0, -10.5, -1.0 + 1j, -1.0 - 1j, -0.5, 9.87])
    poles = np.exp(s_poles * Ts)
    zeros = np.exp(np.array([-11.0, 0.26, 9.87 + 1e-6]) * Ts)
    law = {
        "realisable": True,
        "internally_stable": False,
        "poles": [[p.real, p.imag] for p in poles],
        "closed_loop_zeros": {"f1->y": {"zeros": [[z.real, z.imag] for z in zeros]}},
    }
    return {"Ts": Ts, "laws": {"original": law}}


def test_the_pole_zero_map_shows_the_unstable_pole_on_top():
    from l1sym.io.plots import pole_zero_figure, pyplot

    fig = pole_zero_figure(_pz_report())
    try:
        az, as_ = fig.axes
        for ax, value in ((az, np.exp(9.87 * 0.01)), (as_, 9.87)):
            top = [ln for ln in ax.get_lines() if ln.get_marker() == "X"]
            assert len(top) == 1
            x = np.asarray(top[0].get_xdata())
            assert x.size == 1 and x[0] == pytest.approx(value, rel=1e-9)
            lo, hi = ax.get_xlim()
            assert lo < x[0] < hi and x[0] < hi - 0.1 * (x[0] - lo) / 10  # inside, not on the frame
            others = [ln.get_zorder() for ln in ax.get_lines() if ln is not top[0]]
            assert top[0].get_zorder() > max(others)  # drawn over the zero that cancels it
        assert "9.87" in az.get_legend().get_texts()[-1].get_text()
    finally:
        pyplot().close(fig)


def _run(t, y, Ts, diverged_at_s=None):
    from l1sym.simulate.closed_loop import SimulationResult

    t = np.asarray(t, dtype=float)
    col = np.asarray(y, dtype=float).reshape(-1, 1)
    return SimulationResult(
        t=t,
        x=np.hstack([col, col]),
        y=col,
        r=np.ones_like(col),
        u_a=0.1 * col,
        sigma_hat=np.hstack([col, col]),
        u=col,
        law="dcgain",
        Ts=Ts,
        diverged_at_s=diverged_at_s,
    )


def test_the_divergence_marker_sits_where_the_cut_curve_ends():
    """wing_rock_engage_08 / wing_rock_bank draw the diverging baseline only until |phi| > 1.6 rad: main put the
    marker at its divergence time, after that curve ended (wing_rock.md: diverged at 61 t-bar, drawn to ~45)."""
    from l1sym.io.plots import DIVERGED_LABEL, pyplot, runs_figure

    Ts = 0.1
    t = np.arange(0.0, 100.0 + Ts / 2, Ts)
    bounded = _run(t, np.sin(0.2 * t), Ts)
    cut = t[t <= 45.0]
    diverging = _run(cut, 0.05 * np.exp(0.08 * cut), Ts, diverged_at_s=61.0)  # drawn until 45, diverged at 61
    fig = runs_figure([("dcgain", bounded), ("baseline only", diverging)], signals=("y",), xlim=(0.0, 100.0))
    try:
        (ax,) = fig.axes
        marks = [ln for ln in ax.get_lines() if str(ln.get_label()).startswith(DIVERGED_LABEL)]
        assert len(marks) == 1
        x = np.asarray(marks[0].get_xdata(), dtype=float)
        assert np.allclose(x, cut[-1])  # where the drawn curve ends, not at 61 after it
        label = marks[0].get_label()
        assert "61" in label and "drawn until 45" in label
    finally:
        pyplot().close(fig)
    # a run drawn to its divergence keeps the mark at the divergence time
    whole = _run(t[t <= 61.0], 0.05 * np.exp(0.08 * t[t <= 61.0]), Ts, diverged_at_s=61.0)
    fig = runs_figure([("dcgain", bounded), ("baseline only", whole)], signals=("y",), xlim=(0.0, 100.0))
    try:
        (mark,) = [ln for ln in fig.axes[0].get_lines() if str(ln.get_label()).startswith(DIVERGED_LABEL)]
        assert np.allclose(mark.get_xdata(), 61.0) and "drawn until" not in mark.get_label()
    finally:
        pyplot().close(fig)


def test_legend_covers_is_a_geometric_check():
    from l1sym.io.plots import legend_covers, pyplot

    plt = pyplot()
    fig, ax = plt.subplots()
    try:
        ax.plot([0.0, 1.0], [0.0, 1.0], label="diagonal")
        ax.set_xlim(0, 1), ax.set_ylim(0, 1)
        fig.canvas.draw()
        assert legend_covers(ax, ax.legend(loc="center"))  # the diagonal runs through the centre
        assert not legend_covers(ax, ax.legend(loc="upper left"))
        assert not legend_covers(ax, ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0)))  # outside the axes
        ax.plot([0.05], [0.95], "o", label="a marker")  # a lone marker in the upper-left corner
        assert legend_covers(ax, ax.legend(loc="upper left"))
    finally:
        plt.close(fig)


def test_legends_cover_no_curve_in_the_seed_zoom():
    """seed_fig8_9_zoom.png: main's loc='best' put the y panel's legend over the two laws' curves."""
    from l1sym import default_config, simulate_config
    from l1sym.design.build import design_from_config
    from l1sym.design.record import plant_record
    from l1sym.io.plots import legend_covers, pyplot, runs_figure

    seed = _study("seed_section3")
    base = default_config()
    runs = [(seed.LAW_LABEL[law], simulate_config(base, law)) for law in ("original", "dcgain")]  # Figs. 8-9: 10 s
    names = plant_record(base, design_from_config(base))
    fig = runs_figure(runs, signals=("y", "u_a", "sigma_hat"), xlim=(0.0, 0.6), names=names)
    try:
        assert all(ax.get_legend() is not None and not legend_covers(ax) for ax in fig.axes)
        width = [ax.get_window_extent().width for ax in fig.axes]
        assert min(width) == pytest.approx(max(width)) and fig.get_size_inches()[0] > 8  # widened, panels kept
        ax = fig.axes[0]
        assert legend_covers(ax, ax.legend(loc="best", fontsize=8))  # what main drew: the check can fail here
    finally:
        pyplot().close(fig)


def test_the_simulate_plot_draws_the_desired_response(tmp_path, monkeypatch):
    """`l1sym simulate --plot` drew y, u_a and sigma_hat without y_M (main); y_M is the design model's response, so
    the seed case flown by the baseline alone without uncertainty (independent: the simulator) is y_M itself."""
    from l1sym import cli, default_config, simulate_config
    from l1sym.commands import simulate as simulate_command
    from l1sym.io import plots
    from l1sym.simulate.sweep import desired_for_run

    cfg = default_config().replace(simulation={"t_final": 2.0}, uncertainty={"f1": 0.0, "f2": [0.0]})
    for decimate in (1, 7):
        res = simulate_config(cfg, "none", decimate=decimate)
        y_M = desired_for_run(cfg, res)
        assert y_M.shape == res.y.shape
        np.testing.assert_allclose(y_M, res.y, rtol=1e-9, atol=1e-12)
    seen = {}
    real = plots.plot_runs

    def spy(runs, path, **kw):
        seen.update(kw)
        return real(runs, path, **kw)

    monkeypatch.setattr(simulate_command, "plot_runs", spy)
    monkeypatch.chdir(tmp_path)
    assert cli.main(["simulate", "--plot", "run.png", "--decimate", "10"]) == 0  # the seed case, 10 s
    assert (tmp_path / "run.png").stat().st_size > 0
    res = simulate_config(default_config(), "dcgain", decimate=10)
    np.testing.assert_allclose(seen["y_M"], desired_for_run(default_config(), res), rtol=1e-12)
    assert seen["y_M"].shape == (1001, 1)


def test_a_failed_toolchain_probe_says_why(tmp_path, monkeypatch):
    """flight_computer.md once dropped its Cortex-M table with "arm-none-eabi-gcc or qemu-system-arm is not
    installed here" while both were installed: the note now names each failing program and how it failed."""
    from l1sym.codegen.targets import toolchain_problem

    fc = _study("flight_computer")
    fake = tmp_path / "arm-none-eabi-gcc"
    fake.write_text("#!/bin/sh\necho 'libisl.so.23: cannot open shared object file' >&2\nexit 127\n")
    fake.chmod(0o755)
    monkeypatch.setenv("PATH", str(tmp_path))
    problem = toolchain_problem()
    assert f"{fake} --version exited with status 127: libisl.so.23: cannot open shared object file" in problem
    assert f"qemu-system-arm not found on PATH ({str(tmp_path)!r})" in problem
    rows, note = fc._targets({})
    assert rows is None and note == f"No target figures: {problem}." and "not installed" not in note
    fake.write_text("#!/bin/sh\necho 'arm-none-eabi-gcc 13.2'\n")
    assert toolchain_problem(("arm-none-eabi-gcc",)) is None  # found and answering: no problem to report


def test_the_lateral_sweep_legend_covers_no_line():
    """lateral_sweep.png: main's legend (loc='best', 2 columns) lay over the dcgain lines of the left panel."""
    from l1sym.io.plots import legend_covers, pyplot

    lat = _study("lateral_directional")
    peak = {("original", 5): [3.5e-4, 3.55e-4, 3.7e-4], ("original", 20): [1.1e-4, 1.05e-4, 1.12e-4]}
    peak |= {("original", 80): [6e-5, 5e-5, 3.9e-4], ("dcgain", 5): [1.35e-3, 1.37e-3, 1.42e-3]}
    peak |= {("dcgain", 20): [1.25e-3, 1.26e-3, 1.3e-3], ("dcgain", 80): [1.2e-3, 1.21e-3, 1.28e-3]}
    u_a = {"original": {5: 0.07, 20: 0.28, 80: 1.1}, "dcgain": {5: 0.045, 20: 0.045, 80: 0.045}}
    summary = [
        {
            "design.omega_unmatched": float(w),
            "design.Ts": ts,
            "law": law,
            "peak_deviation": {"worst": peak[law, w][k]},
            "max_u_a": {"worst": u_a[law][w]},
        }
        for (law, w) in peak
        for k, ts in enumerate((1e-3, 4e-3, 16e-3))
    ]
    fig = lat.sweep_lines_figure(summary, "lateral sweep")
    try:
        left, right = fig.axes[:2]
        leg = left.get_legend()
        assert leg is not None and not legend_covers(left)
        renderer = fig.canvas.get_renderer()
        box = leg.get_window_extent(renderer)
        assert not box.overlaps(right.get_window_extent(renderer))  # not over the neighbouring panel
        assert not box.overlaps(left.xaxis.label.get_window_extent(renderer))  # nor over its own axis label
        assert fig.bbox.contains(box.x0, box.y0) and fig.bbox.contains(box.x1, box.y1)  # inside the PNG
        leg.remove()
        fig.tight_layout()  # main's layout: no legend below
        assert legend_covers(left, left.legend(fontsize=7, ncol=2))  # what main drew: the check can fail here
    finally:
        pyplot().close(fig)


# -- sweep verdicts -------------------------------------------------------------------------------------------


def test_a_sweep_never_calls_an_unstable_run_stable():
    """A 747 sweep said "0 diverged" while one draw's loop had spectral radius 1.00345.  Here the seed case with
    the input gain drawn in [1, 40] (the dcgain loop loses stability near 27): each run's spectral radius from
    the simulated loop's affine form, against l1sym check's linearisation of that draw (independent code)."""
    from l1sym import default_config
    from l1sym.config import sweep_spec_from_dict
    from l1sym.io.text import format_sweep
    from l1sym.simulate.sweep import run_sweep

    seed = default_config()
    spec = {"laws": ["dcgain"], "draws": 8, "seed": 3, "random": {"input_gain": {"uniform": [1.0, 40.0]}}}
    res = run_sweep(seed, sweep_spec_from_dict({**spec, "t_final": 0.05}), executor="serial", progress=False)
    unstable = 0
    for r in res.runs:
        g = r["theta"][0]
        cfg = seed.replace(uncertainty={"input_gain": np.array([[g]])}, check={"laws": ["dcgain"]})
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            rho = check_config(cfg)["laws"]["dcgain"]["spectral_radius"]
        assert r["spectral_radius"] == pytest.approx(rho, rel=1e-9)
        assert r["stable"] is bool(rho < 1 - UNIT_CIRCLE_TOL)
        unstable += not r["stable"]
    assert unstable == 1  # draw 2, input gain 32.25: rho = 1.1014
    row = res.summary[0]
    assert row["unstable"] == 1 and row["diverged"] == 0  # 0.05 s: not grown past any bound yet (main: "0 diverged")
    assert row["spectral_radius_max"] == pytest.approx(max(r["spectral_radius"] for r in res.runs))
    line = format_sweep("seed", res).splitlines()[1]
    assert "8 runs, 1 unstable (spectral radius 1.1014" in line and "0 diverged" in line


def test_divergence_is_judged_on_the_runs_own_scale():
    from l1sym.simulate.batch import diverged_at as _diverged_at
    from l1sym.simulate.batch import run_scale
    from l1sym.tolerances import DIVERGED, DIVERGED_REL

    k = 50
    r = np.ones((k, 1))  # a unit command
    y_M = np.linspace(0.0, 1.0, k).reshape(-1, 1)
    dev = 1e-3 * np.exp(0.3 * np.arange(k)).reshape(-1, 1)  # growing, states still far below DIVERGED
    x = np.hstack([dev, dev])
    assert run_scale(y_M, r) == 1.0 and np.max(np.abs(x)) < 1e-2 * DIVERGED
    first = int(np.argmax(np.abs(dev[:, 0]) > DIVERGED_REL))
    assert _diverged_at(x, dev, y_M, r) == first > 0  # main: diverged only once |x| > 1e6
    # a run commanded 1000 times larger is still within its own scale
    assert _diverged_at(x, dev, 1e3 * y_M, 1e3 * r) is None
    # a run with no command and no motion of y_M: the state bound alone
    zero = np.zeros((k, 1))
    assert _diverged_at(x, dev, zero, zero) is None
    assert _diverged_at(np.full((k, 2), 2 * DIVERGED), dev, zero, zero) == 0


def test_the_kernel_and_the_rows_judge_divergence_alike():
    """The C kernel reduces a run to its metrics without rows (main's #28); it judged divergence by |x| > 1e6
    alone while the rows' metrics also judge |y - y_M| against the run's own scale.  The unstable draw of the
    sweep above, run 0.5 s: the kernel (no trajectories) and the rows (decimate) give the same divergence
    time and the same metrics before it, and the deviation stopped within DIVERGED_REL of the run's scale."""
    from l1sym import default_config
    from l1sym.config import sweep_spec_from_dict
    from l1sym.simulate.sweep import run_sweep
    from l1sym.tolerances import DIVERGED_REL

    seed = default_config().replace(reference={"signal": "step", "t0": 0.0, "amplitude": 1.0})  # scale 1 from t = 0
    spec = {"laws": ["dcgain"], "draws": 8, "seed": 3, "t_final": 0.5}
    spec["random"] = {"input_gain": {"uniform": [1.0, 40.0]}}
    a = run_sweep(seed, sweep_spec_from_dict(spec), executor="serial", progress=False)
    b = run_sweep(seed, sweep_spec_from_dict({**spec, "decimate": 10}), executor="serial", progress=False)
    assert a.info["kernel"] == b.info["kernel"] == "affine"
    bad = [j for j, r in enumerate(a.runs) if r["diverged"]]
    assert bad == [2] and a.runs[2]["stable"] is False
    for ra, rb in zip(a.runs, b.runs):
        assert ra["diverged_at_s"] == rb["diverged_at_s"]
        assert ra["peak_deviation"] == pytest.approx(rb["peak_deviation"], rel=1e-12)
        assert ra["spectral_radius"] == pytest.approx(rb["spectral_radius"], rel=1e-12)
    # a unit step from t = 0: diverged on |y - y_M| > 100, before a state reaches 1e6 (at 0.168 s)
    assert a.runs[2]["diverged_at_s"] < 0.16 and a.runs[2]["peak_deviation"] <= DIVERGED_REL


def test_the_summary_line_gives_the_real_sample_counts():
    from l1sym import default_config
    from l1sym.config import sweep_spec_from_dict
    from l1sym.io.text import format_sweep
    from l1sym.simulate.sweep import run_sweep

    spec = sweep_spec_from_dict(
        {"laws": ["dcgain"], "draws": 2, "seed": 1, "t_final": 0.2, "grid": {"Ts": [1e-3, 2e-3]}, "random": {}}
    )
    res = run_sweep(default_config(), spec, executor="serial", progress=False)
    head = format_sweep("seed", res).splitlines()[0]
    assert head.startswith("seed: 4 runs of 201, 101 samples (the grid points in order)")  # main: "per-point"
    assert [p["samples_per_run"] for p in res.info["points"]] == [201, 101]


def test_a_loop_that_is_not_lti_gets_no_stability_word():
    from l1sym.io.text import format_sweep
    from l1sym.simulate.sweep import SweepResult, summarize

    runs = [
        {"point": 0, "law": "dcgain", "diverged": False, "spectral_radius": None, "stable": None, **m}
        for m in ({"peak_deviation": 0.1, "iae_deviation": 0.01, "final_error": 0.0, "max_u_a": 0.2},) * 3
    ]
    info = {"runs": 3, "samples_per_run": 11, "executor": "serial", "workers": None, "wall_s": 1.0, "runs_per_s": 3}
    res = SweepResult(runs, summarize(runs), info)
    assert res.summary[0]["unstable"] is None and res.summary[0]["spectral_radius_max"] is None
    assert "3 runs, stability not judged (loop not LTI), 0 diverged" in format_sweep("nl", res)


def test_the_sampling_sentence_follows_the_verdicts_measure():
    """structure.md: 'names the Ts that brings every entry within 1 % of the identity: 0.001 s' beside an entry of
    1.99 (the advice is on the output-referred leakage, which is 0.6 % there)."""
    from l1sym import default_config, design_model_from_config

    st = _study("structure")
    model = design_model_from_config(default_config().plant)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        s = sampling_adequacy(design_adaptation(model, 1e-3), model).to_dict()  # the study reads the JSON
    assert s["worst_deviation"] > 1.9 and s["worst_output_leakage"] < 0.01  # the entry and the measure disagree
    text = st.sampling_sentence(s)
    assert "worst entry is (2,1) = 1.9900 (the identity's is 0)" in text
    assert f"at most {100 * s['worst_output_leakage']:.3g} % ({s['worst_channel']}), within its 5 % limit" in text
    assert text.endswith("already within 1 % at this Ts.") and "every entry within 1 %" not in text
    coarse = {**s, "worst_output_leakage": 0.08, "adequate": False, "Ts_for_target": 1.2e-4}
    text = st.sampling_sentence(coarse)
    assert "above its 5 % limit" in text and text.endswith("within 1 %: 0.00012 s.")


def test_the_python_control_sentence_follows_its_table():
    """margins.md said python-control's gain margins were 'still stable at 1.01 times that gain' for rows where
    this python-control gave 27.44 and 26.77 with rho = 1.006 and 1.005 there: the sentence is read from the rows."""
    mg = _study("margins_original_vs_dcgain")
    pi_ts = float(np.pi / 1e-3)

    def row(gm, wpc, pm, wgc, fgm, rho, ours_gm, ours_wpc, ours_pm, ours_wgc):
        keys = ("gm", "wpc", "pm", "wgc", "fgm", "rho_pc", "ours_gm", "ours_wpc", "ours_pm", "ours_wgc")
        vals = (gm, wpc, pm, wgc, fgm, rho, ours_gm, ours_wpc, ours_pm, ours_wgc)
        return {**dict(zip(keys, vals)), "gain_crossovers": 1, "nyquist": pi_ts}

    inf = float("inf")
    raw = [  # the table of reports/margins.md as this machine's python-control gives it
        row(1.459, 45.13, 66.89, 92.26, inf, 0.99513, 51.57, pi_ts, 92.03, 39.21),
        row(27.44, 1070.0, 22.03, 695.5, 27.39, 1.00605, 27.39, 1070.0, 90.71, 36.37),
        row(inf, float("nan"), 88.91, 39.24, inf, None, 49.55, pi_ts, 88.91, 39.24),
        row(26.77, 1070.0, 42.75, 597.9, 26.76, 1.00538, 26.76, 1070.0, 87.37, 37.33),
    ]
    text = mg.python_control_sentence(raw)
    assert text.startswith("python-control's default method reports gain margins of 1.46 on 1 of 4 loops")
    assert "its gain margin agrees with l1sym's within 1 % on 2 of 4 (at 1070 rad/s)" in text
    assert "it finds no gain margin on 1 where l1sym's is 49.5" in text
    assert "phase margins of 22–66.9° at 92.26–695.5 rad/s on 3 of 4 loops" in text
    assert "misses the phase crossover 2 of the loops have exactly at ω = π/Ts" in text
    # python-control 0.10.2 as main's sentence had it: every finite GM a false one
    raw[1]["gm"], raw[1]["rho_pc"], raw[3]["gm"], raw[3]["rho_pc"] = 14.04, 0.99507, 2.237, 0.99501
    text = mg.python_control_sentence(raw)
    assert "gain margins of 1.46–14 on 3 of 4 loops" in text and "agrees" not in text


def test_the_seed_margin_sentence_compares_what_it_is_given():
    mg = _study("margins_original_vs_dcgain")
    Ts = 1e-3

    def law(gm, wpc, pm, wgc, dm, alpha):
        return {
            "gain_margin": gm,
            "phase_crossover_rad_s": [wpc],
            "phase_margin_deg": pm,
            "crossover_rad_s": wgc,
            "delay_margin_s": dm,
            "disk_margin": {"alpha": alpha},
        }

    o = law(49.55, np.pi / Ts, 88.91, 39.24, 0.0395, 1.9)
    d = law(26.76, 1070.0, 87.37, 37.33, 0.0409, 1.8)  # reports/margins.md's seed case
    text = mg.seed_sentence(o, d, Ts)
    assert "costs about 5.4 dB of gain margin, because the dcgain loop's phase falls through −180° at 1070" in text
    assert (
        "Phase margins are alike" in text and "slightly *larger* (40.9 ms vs 39.5 ms): its crossover is lower" in text
    )
    # the other way round the words turn with the numbers (main's were fixed text)
    text = mg.seed_sentence(d, o, Ts)
    assert "gains about 5.4 dB" in text and "because" not in text and "slightly *smaller*" in text


def _sweep_axes(monkeypatch, runs, tmp_path):
    from types import SimpleNamespace

    from l1sym.io import plots

    axes = []
    orig = plots.save_figure
    monkeypatch.setattr(plots, "save_figure", lambda fig, path, **kw: axes.extend(fig.axes) or orig(fig, path, **kw))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # main: "No artists with labels found to put in legend" on an empty panel
        plots.plot_sweep(SimpleNamespace(runs=runs), tmp_path / "sw.png")
    return axes


def _bars(ax, *, hatched: bool) -> float:
    return sum(p.get_height() for p in ax.patches if bool(p.get_hatch()) is hatched and p.get_height() > 0)


def test_sweep_histograms_per_grid_point_on_log_bins_with_real_counts(monkeypatch, tmp_path):
    """Main pooled the grid points into one histogram per metric on 40 linear bins: 20 healthy runs spread over
    three decades sat in the first bin beside one unstable outlier drawn as if it were fine, and a grid point
    whose runs all diverged left an empty panel (and matplotlib's legend warning)."""
    metrics = ("peak_deviation", "iae_deviation", "final_error", "max_u_a")
    healthy = np.geomspace(1e-3, 1.0, 20)
    runs = [
        {"point": 0, "law": "dcgain", "design.Ts": 1e-3, "diverged": False, "stable": True, **dict.fromkeys(metrics, v)}
        for v in healthy
    ]
    runs.append(
        {
            "point": 0,
            "law": "dcgain",
            "design.Ts": 1e-3,
            "diverged": False,
            "stable": False,
            **dict.fromkeys(metrics, 1e3),
        }
    )
    runs += [
        {"point": 1, "law": "dcgain", "design.Ts": 2e-3, "diverged": True, "stable": False, **dict.fromkeys(metrics)}
    ] * 5
    axes = _sweep_axes(monkeypatch, runs, tmp_path)
    assert len(axes) == 2 * len(metrics)  # a row per grid point (main: 4 panels, pooled)
    first, second = axes[:4], axes[4:]
    for ax in first:
        assert ax.get_xscale() == "log"  # 1e-3 .. 1e3: six decades
        assert _bars(ax, hatched=False) == 20 and _bars(ax, hatched=True) == 1  # the real counts, apart
        labels = [t.get_text() for t in ax.get_legend().get_texts()]
        assert labels == ["dcgain: 20 stable", "dcgain: 1 unstable (loop not asymptotically stable)"]
    assert "Ts = 0.001 s" in first[0].get_ylabel() and "21 in all" in first[0].get_ylabel()
    for ax in second:  # every run diverged: said, not an empty panel
        assert ax.get_legend() is None and not ax.patches
        assert "no run to draw" in ax.texts[0].get_text() and "5 runs, all diverged" in ax.texts[0].get_text()
    # the bins' own rule: log only where the positive values span more than LOG_BINS_RATIO
    from l1sym.io.plots import LOG_BINS_RATIO, histogram_bins

    edges, log = histogram_bins(np.array([1.0, 2.0, 50.0]))
    assert not log and edges[0] == 1.0 and edges[-1] == 50.0
    edges, log = histogram_bins(np.array([1.0, 2.0, 1.01 * LOG_BINS_RATIO]))
    assert log and np.allclose(np.diff(np.log(edges)), np.log(edges[1] / edges[0]))
    edges, _ = histogram_bins(np.array([0.2, 0.2]))  # one value: a bin around it, not a zero-width range
    assert edges[0] < 0.2 < edges[-1]


def test_a_large_grid_draws_its_worst_points_and_says_so(monkeypatch, tmp_path):
    from l1sym.io import plots

    metrics = ("peak_deviation", "iae_deviation", "final_error", "max_u_a")
    # the limit is read when the figure is drawn: 3 shown of 6 is the same rule as 12 of 15, at 12 panels, not 48
    monkeypatch.setattr(plots, "MAX_HIST_POINTS", 3)
    n = plots.MAX_HIST_POINTS + 3
    runs = [
        {"point": p, "law": "dcgain", "design.Ts": 1e-3 * (p + 1), "diverged": False, "stable": True}
        | dict.fromkeys(metrics, float(p + 1) * (1 + 0.1 * k))
        for p in range(n)
        for k in range(3)
    ]
    titles = []
    orig = plots.save_figure
    monkeypatch.setattr(
        plots, "save_figure", lambda fig, path, **kw: titles.append(kw["title"]) or orig(fig, path, **kw)
    )
    axes = _sweep_axes(monkeypatch, runs, tmp_path)
    rows = [ax.get_ylabel() for ax in axes if ax.get_ylabel()]
    assert len(axes) == 4 * plots.MAX_HIST_POINTS
    assert rows[0].startswith("Ts = 0.004 s") and rows[-1].startswith(f"Ts = {1e-3 * n:g} s")  # the worst, in order
    assert f"the {plots.MAX_HIST_POINTS} grid points of {n} with the largest worst peak deviation" in titles[0]


# -- one distribution for several entries ----------------------------------------------------------------------


def test_one_distribution_for_several_entries_is_shared_or_each_and_says_which():
    """A single distribution for a two-input plant's f1 and input gain was one draw tiled over the channels, said
    nowhere; ``entries = "each"`` (refused on main) draws each channel independently, ``"shared"`` as before."""
    from l1sym import default_config
    from l1sym.config import load_config, sweep_spec_from_dict
    from l1sym.io.text import format_sweep
    from l1sym.simulate.sweep import _draw, draw_sharing, run_sweep

    lateral = load_config(Path(__file__).parents[1] / "analysis" / "cases" / "lateral_beta_phi.toml")
    n, m = lateral.plant.n, lateral.plant.m
    assert (n, m) == (4, 2)
    base = {"laws": ["dcgain"], "draws": 400, "seed": 5}
    u = {"uniform": [-0.1, 0.1]}
    shared = sweep_spec_from_dict({**base, "random": {"f1": u, "input_gain": {"uniform": [0.5, 1.5]}}})
    each = sweep_spec_from_dict(
        {
            **base,
            "random": {"f1": {**u, "entries": "each"}, "input_gain": {"uniform": [0.5, 1.5], "entries": "each"}},
        }
    )
    th_s, _, names = _draw(shared, lateral, n, m, 0)
    th_e, _, names_e = _draw(each, lateral, n, m, 0)
    assert names == names_e and names[:2] == ["f1[0]", "f1[1]"]
    g = [names.index("input_gain[0,0]"), names.index("input_gain[1,1]")]
    np.testing.assert_array_equal(th_s[:, 0], th_s[:, 1])  # shared: one draw for both channels
    np.testing.assert_array_equal(th_s[:, g[0]], th_s[:, g[1]])
    for a, b, lo, hi in ((0, 1, -0.1, 0.1), (g[0], g[1], 0.5, 1.5)):  # each: independent, same distribution
        assert np.all((th_e[:, [a, b]] >= lo) & (th_e[:, [a, b]] <= hi))
        assert abs(np.corrcoef(th_e[:, a], th_e[:, b])[0, 1]) < 0.2  # 400 draws: |r| ~ 0.05 when independent
        assert np.mean(th_e[:, a] != th_e[:, b]) == 1.0
    assert draw_sharing(shared, n, m) == {
        "f1": 'one draw shared by its 2 entries (entries = "shared")',
        "input_gain": 'one draw shared by its 2 entries (entries = "shared")',
    }
    assert draw_sharing(each, n, m)["f1"] == 'an independent draw per entry (2; entries = "each")'
    # A_m keeps its default (each entry its own factor), the very numbers main drew
    a_m = sweep_spec_from_dict({**base, "draws": 3, "random": {"A_m": {"uniform": [0.9, 1.1]}}})
    seed = default_config()
    th, _, names = _draw(a_m, seed, 2, 1, 0)
    main_draws = np.random.default_rng([5, 0]).uniform(0.9, 1.1, 3 * 4).reshape(3, 4)
    np.testing.assert_array_equal(th[:, [names.index(f"A_m[{i},{j}]") for j in range(2) for i in range(2)]], main_draws)
    # the sweep says it: info.drawn and the text's second line
    res = run_sweep(seed, a_m.replace(draws=2, t_final=0.01), executor="serial", progress=False)
    assert res.info["drawn"] == {"A_m": 'an independent draw per entry (4; entries = "each")'}
    assert (
        format_sweep("seed", res).splitlines()[1] == '  drawn: A_m an independent draw per entry (4; entries = "each")'
    )


@pytest.mark.parametrize(
    "random, says",
    [
        ({"input_delay": {"uniform": [0.0, 0.01], "entries": "each"}}, "it is one number"),
        ({"f1": [{"uniform": [0.0, 0.1], "entries": "each"}]}, "a list gives one distribution per entry already"),
        ({"f1": {"uniform": [0.0, 0.1], "entries": "both"}}, "random.f1.entries"),
        ({"f1": {"entries": "each"}}, "must be a number or one of"),
    ],
)
def test_entries_where_it_means_nothing_is_refused(random, says):
    from l1sym.config import sweep_spec_from_dict
    from l1sym.errors import ConfigError

    with pytest.raises(ConfigError) as exc:
        sweep_spec_from_dict({"random": random})
    assert says in str(exc.value)


def test_the_controller_pole_column_shows_the_digits_its_word_depends_on(axis_report):
    """The 747's check printed '1' in the 'controller poles not inside' column for z = 1 + 2.6e-9 (s = 2.6e-7 in
    the right half plane, called outside on the line below)."""
    from l1sym.io.text import circle_list

    z = float(np.exp(2.58794e-07 * 0.01))
    assert circle_list([[z, 0.0]]) == "1 + 2.6e-09" and circle_side(z)[0] == "outside"
    assert circle_list([[1.07152, 0.0], [-1.5, 0.0]]) == "1.07152, -1.5"  # far from the circle: as before
    w = (1 + 5e-9) * np.exp(0.3j)
    assert circle_list([[w.real, w.imag]]) == "0.955336+0.29552j (|z| = 1 + 5e-09)"
    assert circle_list([]) == "none"
    rep = json.loads(json.dumps(axis_report[0]))
    rep["laws"]["dcgain"]["unstable_controller_poles"] = [[z, 0.0]]  # the 747's pole in this report's table
    row = next(ln for ln in format_check(rep).splitlines() if ln.startswith("  dcgain "))
    assert " 1 + 2.6e-09 " in row  # main: ' 1 ', beside a line that calls it outside
