"""Assumptions, sampling adequacy, per-law stability and the check report (l1sym.analysis.check, l1sym.analysis.assumptions)."""

import json
import math
import warnings

import numpy as np
import pytest
import scipy.linalg
from conftest import MIMO, seed_dict

from l1sym import SamplingWarning, design_adaptation, design_model
from l1sym.analysis.assumptions import assumption_2, assumption_3, assumption_4, assumption_5, h1_zeros
from l1sym.analysis.check import check_config, l1_condition, original_properness, reference_system, sampling_adequacy
from l1sym.analysis.l1norm import l1_norm
from l1sym.cli import main
from l1sym.config import CheckConfig, UnmodelledConfig, config_from_dict
from l1sym.design.laws import build_law
from l1sym.plant.true_plant import uncertainty_from_config

#: The SPEC §6 example: H1 = (4 - 2 s) / ((s + 1)(s + 2)), zero at s = 2, H1(0) = 2, K_r = 0.5.
NMP = {
    "name": "nmp-spec",
    "plant": {"A_m": [[0.0, 1.0], [-2.0, -3.0]], "B_1": [[0.0], [1.0]], "C": [[4.0, -2.0]]},
    "controller": {"Ts": 1e-3, "omega_matched": 20.0, "omega_unmatched": 20.0},
}


def quiet_check(cfg):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return check_config(cfg)


@pytest.mark.slow
def test_seed_report_follows_the_spec(seed):
    rep = json.loads(json.dumps(quiet_check(seed).to_dict()))  # JSON-clean
    assert set(rep["assumptions"]) == {"A1", "A2", "A3", "A4", "A5"}
    assert rep["assumptions"]["A5"]["holds"] is True
    assert rep["assumptions"]["A5"]["transmission_zeros"] == []
    assert rep["nmp_zeros"] == []
    assert rep["K_r"] == [[pytest.approx(0.025, rel=1e-12)]]
    assert rep["H1_dc"] == [[pytest.approx(40.0, rel=1e-12)]]
    np.testing.assert_allclose(rep["B_2"], [[0.0], [1.0]], atol=1e-15)
    for law in ("none", "matched", "original", "dcgain"):
        e = rep["laws"][law]
        assert e["internally_stable"] is True
        assert e["spectral_radius"] < 1.0
        # second method: the spectral radius from the pole list
        assert max(np.hypot(*np.array(e["poles"]).T)) == pytest.approx(e["spectral_radius"], rel=1e-12)


@pytest.mark.slow
def test_nmp_plant_fails_a5_and_original_is_internally_unstable():
    rep = quiet_check(config_from_dict(NMP))
    a5 = rep["assumptions"]["A5"]
    assert a5["holds"] is False
    np.testing.assert_allclose(rep["nmp_zeros"], [[2.0, 0.0]], atol=1e-10)
    orig, dc = rep["laws"]["original"], rep["laws"]["dcgain"]
    assert orig["internally_stable"] is False and orig["spectral_radius"] > 1.0
    # the law's realisation inherits the RHP zero as the pole e^{2 Ts}; the whole controller
    # (predictor loop included) has poles outside the unit circle too
    np.testing.assert_allclose(orig["unstable_law_poles"], [[np.exp(2.0 * 1e-3), 0.0]], rtol=1e-12)
    assert orig["unstable_controller_poles"] and all(np.hypot(*p) > 1 for p in orig["unstable_controller_poles"])
    assert dc["unstable_law_poles"] == []
    assert dc["internally_stable"] is True
    assert orig["l1_condition"]["holds"] is False and orig["l1_condition"]["G_um_L1"] is None


@pytest.mark.slow
def test_check_warns_original_unstable_realisation():
    with pytest.warns(UserWarning, match="non-minimum-phase zeros .*: Assumption 5 fails"):
        check_config(config_from_dict(NMP))


def test_marginal_zeros_are_not_classified():
    # H1 = (s^2 + 4) / (s + 1)^3: zeros at +-2j exactly on the axis -> A5 undecided, never "holds"
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, -3.0, -3.0]])
    model = design_model(A, [[0.0], [0.0], [1.0]], [[4.0, 0.0, 1.0]])
    v = assumption_5(h1_zeros(model))
    assert v.holds is None and "imaginary axis" in v.evidence


def test_near_cancellation_is_warned():
    # H1 = 1/(s+1) + eps/(s+2): zero at -(2 + eps)/(1 + eps) ~ -2 + eps, against the pole -2 of A_m
    A = np.diag([-1.0, -2.0])
    model = design_model(A, [[1.0], [1.0]], [[1.0, 1e-9]])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        v = assumption_5(h1_zeros(model))
    texts = [str(w.message) for w in caught if issubclass(w.category, SamplingWarning)]
    assert any("nearly cancels the pole -2" in t for t in texts)
    assert any("unobservable from C" in t for t in texts)  # at 1e-9 the PBH test calls it unobservable
    assert v.holds is True and "nearly cancels" in v.evidence


def test_leakage_closed_form_on_a_diagonal_example():
    # diagonal A_s and B commute: B^-1 e^{A_s Ts} B = diag(e^{a_i Ts})
    model = design_model(np.diag([-3.0, -40.0]), [[5.0], [0.0]], [[1.0, 0.0]], B_2=[[0.0], [0.2]])
    adapt = design_adaptation(model, 2e-3, L_p=np.diag([-7.0, 0.0]))
    s = sampling_adequacy(adapt, model, limit=1.0)
    np.testing.assert_allclose(s.leakage, np.diag(np.exp(np.array([-10.0, -40.0]) * 2e-3)), rtol=1e-13, atol=1e-16)
    assert s.worst_entry == (1, 1) and s.adequate is True and s.notes == ()


def test_leakage_closed_form_on_a_triangular_example():
    # A_s = [[a, c], [0, d]], B = diag(b1, b2): B^-1 e^{A_s Ts} B has (1,2) entry
    # c (e^{a Ts} - e^{d Ts}) / (a - d) * b2 / b1 and diagonal e^{a Ts}, e^{d Ts}
    a, c, d, b1, b2, Ts = -3.0, 5.0, -8.0, 2.0, 0.5, 0.01
    model = design_model([[a, c], [0.0, d]], [[b1], [0.0]], [[1.0, 0.0]], B_2=[[0.0], [b2]])
    adapt = design_adaptation(model, Ts)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        s = sampling_adequacy(adapt, model)
    ea, ed = np.exp(a * Ts), np.exp(d * Ts)
    expected = [[ea, c * (ea - ed) / (a - d) * b2 / b1], [0.0, ed]]
    np.testing.assert_allclose(s.leakage, expected, rtol=1e-12, atol=1e-15)
    # the suggested Ts brings the worst channel's output-referred leakage to the 1 % target, not a long way under
    lo = sampling_adequacy(design_adaptation(model, s.Ts_for_target), model)
    assert lo.worst_output_leakage <= 0.01 + 1e-9
    assert lo.worst_output_leakage > 0.0099


@pytest.mark.slow
def test_seed_leakage_is_about_two_and_warned(seed):
    cfg = seed.replace(controller={"L_p": -50.0 * np.eye(2)})
    with pytest.warns(SamplingWarning, match=r"leaves 5\.35 % of f2\[0\]'s effect on y uncancelled"):
        rep = check_config(cfg)
    leak = np.array(rep["sampling"]["leakage"])
    assert leak[1, 0] == pytest.approx(2000.0 * 1e-3 * np.exp(-50e-3), rel=0.02)  # ~ B11/B22 Ts e^{-50 Ts}
    assert rep["sampling"]["adequate"] is False
    assert any("leakage" in w for w in rep["warnings"])


def unc(f1, f2, n=2, m=1):
    model = design_model(np.diag([-1.0, -2.0, -3.0][:n]), np.eye(n)[:, :m], np.eye(n)[:m])
    from l1sym.config import UncertaintyConfig

    u = uncertainty_from_config(UncertaintyConfig(f1=f1, f2=f2), model)
    return u.f1, u.f2


@pytest.mark.parametrize(
    "f1, f2, K",
    [("0.3*x[0]", 0.0, [0.3, 0.0]), ("sin(2*x[1])", "0.5*x[0] - x[1]", [2.0, 1.5]), ("x[0]**2", 0.0, [2 * 0.7, 0.0])],
)
def test_lipschitz_estimates_on_the_box(f1, f2, K):
    v = assumption_2(*unc(f1, f2), [0.7, 0.7], 1.0)
    assert v.holds is True
    np.testing.assert_allclose(v.data["K"], K, rtol=1e-9, atol=1e-12)


def test_lipschitz_undecided_or_false():
    assert assumption_2(*unc("0.3*x[0]", 0.0), None, 1.0).holds is None  # no box
    assert assumption_2(*unc(0.1, "sin(t)"), None, 1.0).holds is True  # no x: K = 0 exactly
    assert assumption_2(*unc("sqrt(abs(x[0]))", 0.0), [1.0, 1.0], 1.0).holds is False  # unbounded slope at 0
    step = assumption_2(*unc("0.1*step(x[0] - 0.123)", 0.0), [1.0, 1.0], 1.0)
    assert step.holds in (None, False) and step.holds is not True


def test_input_gain_assumption():
    omega = CheckConfig(
        input_gain_min=np.array([[0.5, -0.1], [-0.1, 0.6]]), input_gain_max=np.array([[1.3, 0.1], [0.1, 1.2]])
    )
    assert assumption_4(np.array([[0.8, 0.05], [0.0, 1.1]]), omega).holds is True
    assert assumption_4(np.array([[0.8, 0.9], [0.0, 1.1]]), omega).holds is False  # not dominant
    assert assumption_4(np.array([[0.8, 0.0], [0.0, 1.1]]), CheckConfig()).holds is None  # no Omega
    sign_unknown = CheckConfig(input_gain_min=np.array([[-0.2]]), input_gain_max=np.array([[1.2]]))
    assert assumption_4(np.array([[1.0]]), sign_unknown).holds is False


def test_unmodelled_dynamics():
    # x_I' = -4 x_I + 2 x_0, y_I = 3 x_I: L_Z = |3 * 2 / 4| = 1.5
    v = assumption_3(UnmodelledConfig(np.array([[-4.0]]), np.array([[2.0, 0.0]]), np.array([[3.0]])), 2)
    assert v.holds is True and v.data["L_Z"] == pytest.approx(1.5, rel=1e-10)
    bad = assumption_3(UnmodelledConfig(np.array([[0.5]]), np.array([[1.0, 0.0]]), np.array([[1.0]])), 2)
    assert bad.holds is False
    assert assumption_3(None, 2).holds is None


def test_l1_condition_none_law_is_the_baseline_norm(seed):
    from l1sym import design_model_from_config

    model = design_model_from_config(seed.plant)
    law = build_law("none", model, 40.0, 40.0)
    G_m, G_um = reference_system(model, law)
    # with u_a = 0, G_m = (sI - A_m)^-1 B1 exactly
    direct = l1_norm(model.A_m, model.B_1, np.eye(2))
    out = l1_condition(model, law, (0.001, 0.0))
    assert out.G_m_L1 == pytest.approx(direct.value, rel=1e-10)
    assert out.holds is (direct.value * 0.001 < 1)
    assert out.K_max == pytest.approx(1.0 / (out.G_m_L1 + out.G_um_L1), rel=1e-12)


@pytest.mark.parametrize("law_name", ["none", "matched", "dcgain", "original"])
def test_l1_condition_with_zero_lipschitz_bounds_is_decided_without_the_norms(law_name):
    """K1 = K2 = 0: the condition holds exactly when the reference system's norms are finite; the norms are then
    not integrated.  Second method: the norms integrated anyway (``norms=True``) and the eigenvalues of the
    reference system (Hurwitz: finite).  The NMP gamma case's original law has H1^-1 unstable: infinite."""
    from pathlib import Path

    from l1sym import design_model_from_config, load_config

    cfg = load_config(Path(__file__).resolve().parents[1] / "analysis" / "cases" / "nmp_gamma.toml")
    model = design_model_from_config(cfg.plant)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the original law's unstable realisation: the point of the case
        law = build_law(law_name, model, 20.0, 20.0)
    quick = l1_condition(model, law, (0.0, 0.0))
    full = l1_condition(model, law, (0.0, 0.0), norms=True)
    # not computed: None, at the attribute and in the JSON alike
    assert quick.G_m_L1 is None and quick.G_um_L1 is None and quick.K_max is None and not quick.norms_computed
    assert quick.to_dict()["G_m_L1"] is None and quick.to_dict()["K_max"] is None
    assert full.G_m_L1 is not None and full.norms_computed
    assert quick.holds is full.holds
    hurwitz = all(np.max(np.linalg.eigvals(G.A).real) < 0 for G in reference_system(model, law))
    assert quick.holds is (law_name != "original") and (hurwitz or law_name == "original")
    if law_name == "original":
        # an infinite norm is inf at the attribute (unbounded), null in the JSON; no bound is tolerated then
        assert "infinite" in quick.evidence and full.G_um_L1 == math.inf and full.K_max == 0.0
        assert full.to_dict()["G_um_L1"] is None and full.to_dict()["K_max"] == 0.0
    else:
        assert "not computed" in quick.evidence and 0 < full.K_max < math.inf


def test_l1_finite_decides_as_the_norm_does():
    """l1_finite against the integral's own verdict on systems with stable, visible unstable and hidden unstable
    modes (an unstable mode with no input or no output reaching it: finite)."""
    from l1sym.analysis.l1norm import l1_finite

    rng = np.random.default_rng(5)
    for trial in range(12):
        n = 4
        A = rng.normal(size=(n, n)) - 3.0 * np.eye(n)
        B, C = rng.normal(size=(n, 2)), rng.normal(size=(2, n))
        if trial % 3:
            A[0, :] = 0.0
            A[:, 0] = 0.0
            A[0, 0] = 0.5  # an unstable mode, decoupled from the rest
            if trial % 3 == 1:
                B[0, :] = 0.0  # hidden from the input
            else:
                C[:, 0] = 0.0  # hidden from the output
        if trial % 4 == 3:
            B[0, :] = 1.0
            C[:, 0] = 1.0  # excited and seen: infinite
        assert l1_finite(A, B, C) is bool(np.isfinite(l1_norm(A, B, C).value)), trial


def test_the_747_check_decides_its_l1_conditions_without_integrals():
    """The 747 longitudinal case (slow phugoid and altitude modes beside 20 rad/s filters, K1 = K2 = 0): the
    verdicts, and no norm integrated."""
    from pathlib import Path

    from l1sym import load_config

    cfg = load_config(Path(__file__).resolve().parents[1] / "analysis" / "cases" / "b747_longitudinal.toml")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rep = check_config(cfg)
    assert rep["assumptions"]["A2"]["holds"] is True and rep["assumptions"]["A5"]["holds"] is False
    dc, orig = rep["laws"]["dcgain"], rep["laws"]["original"]
    assert dc["internally_stable"] is True and orig["internally_stable"] is False
    assert dc["l1_condition"]["holds"] is True and dc["l1_condition"]["G_m_L1"] is None
    assert orig["l1_condition"]["holds"] is False


def test_properness_per_channel_matches_polynomial_degrees():
    # H1 = 1/(s+1)^2 (relative degree 2), H2 entries relative degree 1 -> H1^-1 H2 improper by 1 (closed form)
    A = np.array([[-2.0, -1.0], [1.0, 0.0]])
    model = design_model(A, [[0.0], [1.0]], [[1.0, 0.0]])
    siso = original_properness(model, 1)
    assert siso["order_needed"] == 1 and siso["order_needed_per_channel"] == [1] and siso["proper"]
    # two decoupled copies of the same plant: the same degree on each channel
    AA = scipy.linalg.block_diag(A, A)
    B1 = np.zeros((4, 2))
    B1[1, 0] = 1.0
    B1[3, 1] = 1.0
    C = np.zeros((2, 4))
    C[0, 0] = 1.0
    C[1, 2] = 1.0
    mimo = original_properness(design_model(AA, B1, C), [1, 1])
    assert mimo["order_needed_per_channel"] == [1, 1] and mimo["proper"] and mimo["failing_channels"] == []


@pytest.mark.slow
def test_mimo_original_is_checked(mimo):
    """The 2-input case's H1 has the zeros -6.21 and -0.938 (minimum phase): the original law is
    realisable and its loop internally stable, like dcgain's."""
    rep = quiet_check(mimo)
    assert rep["laws"]["original"]["realisable"] is True
    assert rep["laws"]["original"]["internally_stable"] is True
    assert rep["laws"]["original"]["unstable_law_poles"] == []
    assert rep["laws"]["dcgain"]["internally_stable"] is True
    assert len(rep["laws"]["dcgain"]["closed_loop_zeros"]) == 2 + MIMO["plant"]["A_m"].__len__() - 2


@pytest.mark.slow
def test_cli_check_json_and_plot(tmp_path, capsys):
    cfg = tmp_path / "nmp.toml"
    cfg.write_text('name = "nmp"\n[plant]\nA_m = [[0.0, 1.0], [-2.0, -3.0]]\nB_1 = [[0.0], [1.0]]\nC = [[4.0, -2.0]]\n')
    out, png = tmp_path / "c.json", tmp_path / "pz.png"
    assert main(["check", str(cfg), "--laws", "original,dcgain", "--json", str(out), "--plot", str(png)]) == 0
    rep = json.loads(out.read_text())
    assert set(rep["laws"]) == {"original", "dcgain"}
    assert rep["laws"]["original"]["internally_stable"] is False
    assert png.stat().st_size > 10_000
    text = capsys.readouterr().out
    assert "A5        ✗" in text and "original  ✗" in text


def test_cli_check_bad_laws(capsys):
    assert main(["check", "--laws", "orignal"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown law 'orignal'" in err[0]


def test_check_table_bad_input():
    from l1sym import ConfigError

    with pytest.raises(ConfigError, match="given together"):
        config_from_dict(seed_dict(check={"input_gain_min": [[0.5]]}))
    with pytest.raises(ConfigError, match="state_box must be positive"):
        config_from_dict(seed_dict(check={"state_box": [1.0, -1.0]}))
    with pytest.raises(ConfigError, match="did you mean 'state_box'"):
        config_from_dict(seed_dict(check={"state_bx": [1.0, 1.0]}))


@pytest.mark.parametrize(
    "case, L_p, Lam", [("seed", 0.0, 1.0), ("seed", -50.0, 1.0), ("seed", -10.0, 0.7), ("mimo", -5.0, None)]
)
def test_steady_state_from_leakage_equals_the_linear_loops_dc_gain(case, L_p, Lam, seed, mimo):
    """The leakage-only prediction of sigma_hat and y - r vs the DC gain of the linearised closed loop."""
    import control as ct

    from l1sym import controller_from_config, true_plant_from_config
    from l1sym.analysis.check import steady_state_offsets
    from l1sym.analysis.linearize import linearize

    cfg = seed if case == "seed" else mimo
    n, m = (2, 1) if case == "seed" else (4, 2)
    changes = {"controller": {"L_p": L_p * np.eye(n)}}
    if Lam is not None:
        changes["uncertainty"] = {"input_gain": np.array([[Lam]])}
    cfg = cfg.replace(**changes)
    f = np.array([0.05, 0.001]) if case == "seed" else np.array([0.2, -0.1, 0.05, 0.02])
    for law in ("none", "matched", "dcgain"):
        c = controller_from_config(cfg, law)
        u = uncertainty_from_config(cfg.uncertainty, c.model)
        pred = steady_state_offsets(c.model, c.adaptation, f, u.Lambda)[law]
        dc = ct.dcgain(linearize(c, true_plant_from_config(cfg)).closed_loop())
        f_cols = dc[:, m:]  # inputs [r; f1; f2]
        np.testing.assert_allclose(pred["y_minus_r"], f_cols[:m] @ f, rtol=1e-8, atol=1e-12)
        np.testing.assert_allclose(pred["u_a"], f_cols[m : 2 * m] @ f, rtol=1e-8, atol=1e-12)
        np.testing.assert_allclose(pred["sigma_hat"], f_cols[2 * m :] @ f, rtol=1e-8, atol=1e-12)
