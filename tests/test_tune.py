"""``l1sym tune``: the spec's checks, the parametric loop against the step and the ordinary commands, the two local
methods and when each is used, an unmeetable requirement, the tuned config's text, and the tuned point re-verified
by ``simulate`` and ``margins`` on two plants (the issue's test)."""

from __future__ import annotations

import json
import math
import re
import warnings

import numpy as np
import pytest
from conftest import MIMO, seed_dict

from l1sym.analysis.linearize import controller_matrices, linearize_config
from l1sym.analysis.margins import margins_config
from l1sym.cli import main
from l1sym.config import config_from_dict, default_config, load_config, loads_config
from l1sym.design.build import design_from_config
from l1sym.errors import ConfigError
from l1sym.io.results import run_record
from l1sym.io.tuned import tuned_config_text
from l1sym.simulate.closed_loop import simulate_config
from l1sym.step.builder import controller_from_config
from l1sym.tune import apply_point, tune_config, tune_spec_from_dict
from l1sym.tune.metrics import margin_value, noise_matrices, noise_rms
from l1sym.tune.parametric import ParametricLoop
from l1sym.tune.search import _brief
from l1sym.tune.spec import Variable

CASES = __import__("pathlib").Path(__file__).resolve().parents[1] / "analysis" / "cases"

SPEC = {
    "laws": ["dcgain"],
    "vary": {"omega_matched": [5.0, 200.0], "omega_unmatched": [5.0, 200.0]},
    "objective": {"minimise": "peak_error"},
    "subject_to": {"delay_margin_s": {"min": 0.03}, "gain_margin_db": {"min": 6.0}},
    "search": {"points": 6, "evaluations": 6},
}


def _spec(**changes):
    d = json.loads(json.dumps(SPEC))
    for k, v in changes.items():
        if v is None:
            d.pop(k, None)
        else:
            d[k] = v
    return d


def _quiet(f, *a, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return f(*a, **kw)


# -- the spec ---------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "changes,match",
    [
        (
            {"vary": {"omega_matchd": [5.0, 200.0]}},
            r"unknown key 'omega_matchd' in \[vary\]; did you mean 'omega_matched'",
        ),
        ({"vary": {"omega_matched": [200.0, 5.0]}}, r"vary.omega_matched must be \[lo, hi\] with lo < hi"),
        ({"vary": {"omega_matched": [0.0, 5.0]}}, r"vary.omega_matched values must be in"),
        ({"vary": {"Ts": [1e-3, 20.0]}}, r"vary.Ts values must be in \[1e-07, 10\] s"),
        ({"vary": {"omega_matched": "fast"}}, r"vary.omega_matched must be \[lo, hi\]"),
        ({"vary": {"filter_order": [0, 1]}}, r"vary.filter_order\[0\] must be a whole number in \[1, 8\]"),
        ({"vary": {"filter_order": [1, 1]}}, r"lists a value more than once"),
        ({"vary": {"filter_order": {"choice": [1, 2]}}}, r"vary.filter_order must be a list of the orders to try"),
        ({"vary": {"filter_order": []}}, r"vary.filter_order must list at least one value; got \[\]"),
        ({"vary": {"Ts": {"choose": [1e-3]}}}, r"vary.Ts \(the kind of variation\) must be one of choice"),
        ({"vary": {"L_p": {"diagonal": [[-5.0, 0.0]]}}}, r"vary.L_p.diagonal must give one range per state \(2\)"),
        ({"vary": {}}, r"\[vary\] must be a table naming at least one"),
        ({"vary": None}, r"the tune spec needs its \[vary\] table"),
        ({"objective": {"minimise": "peak_eror"}}, r"objective.minimise must be one of .*did you mean 'peak_error'"),
        ({"objective": {"maximise": "peak_error"}}, r"peak_error is better smaller; use minimise"),
        ({"objective": {"minimise": "peak_error", "maximise": "disk_margin"}}, r"one of minimise or maximise"),
        ({"objective": {"minimise": "l1_norm_condition"}}, r"objective.minimise must be one of"),
        ({"subject_to": {"delay_margin": {"min": 0.03}}}, r"did you mean 'delay_margin_s'"),
        ({"subject_to": {"delay_margin_s": 0.03}}, r"subject_to.delay_margin_s must be \{min = ...\}"),
        ({"subject_to": {"delay_margin_s": {"mn": 0.03}}}, r"unknown key 'mn' in \[subject_to.delay_margin_s\]"),
        ({"subject_to": {"gain_margin_db": {"min": 9.0, "max": 6.0}}}, r"min \(9\) must not exceed max \(6\)"),
        (
            {"subject_to": {"delay_margin_s": {"min": -1.0}}},
            r"delay_margin_s.min = -1 is below any value delay_margin_s takes \(delay_margin_s >= 0\), so the "
            "requirement could not bind",
        ),
        ({"subject_to": {"peak_error": {"max": -0.1}}}, r"peak_error.max = -0.1 is below .* could never hold"),
        ({"subject_to": {"l1_norm_condition": False}}, r"subject_to.l1_norm_condition must be true"),
        ({"laws": ["dcgian"]}, r"laws must be one of .*did you mean 'dcgain'"),
        ({"laws": "dcgain"}, r"laws must be a non-empty list"),
        ({"laws": ["dcgain", "dcgain"]}, r"laws names a law more than once"),
        ({"break": "input"}, r"break must be one of adaptive, actuator, output"),
        ({"search": {"points": 0}}, r"search.points must be a whole number in \[1, 4096\]"),
        ({"search": {"points": 2.5}}, r"search.points must be a whole number"),
        ({"search": {"method": "newton"}}, r"search.method must be one of auto, ipopt, derivative-free"),
        ({"search": {"sensor_noise": -1.0}}, r"search.sensor_noise must be >= 0"),
        ({"search": {"sensor_noise": [1.0]}}, r"search.sensor_noise must give one value per state \(2\)"),
        ({"extra": 1}, r"unknown key 'extra' in tune spec"),
    ],
)
def test_a_wrong_value_in_each_field_is_refused_naming_it(changes, match):
    with pytest.raises(ConfigError, match=match):
        tune_spec_from_dict(_spec(**changes), n=2)


def test_the_progress_line_cuts_a_long_reason_at_a_word_and_says_so():
    why = "not smooth: law 'original': its realisation is computed numerically; delay_margin_s: " + "word " * 40
    brief = _brief(why)
    assert len(brief) < len(why) and brief.endswith(" ... (in full in the summary)")
    head = brief.removesuffix(" ... (in full in the summary)")
    assert why.startswith(head) and why[len(head)] in " ;:,"  # cut between words, not inside one
    assert _brief("smooth") == "smooth"


def test_a_variable_maps_the_unit_interval_onto_its_range():
    v = Variable(key="omega_matched", lo=5.0, hi=200.0)
    assert v.from_unit(0.0) == 5.0 and v.from_unit(1.0) == 200.0  # the ends exactly
    assert v.from_unit(0.5) == pytest.approx(math.sqrt(5.0 * 200.0), rel=1e-12)  # log-spaced
    assert v.to_unit(v.from_unit(0.3)) == pytest.approx(0.3, rel=1e-12)
    c = Variable(key="Ts", choices=(1e-3, 2e-3, 5e-3))
    assert [c.from_unit(u) for u in (0.0, 0.34, 0.99)] == [1e-3, 2e-3, 5e-3]


# -- the parametric loop: the step's Jacobians and the ordinary commands, by a second method ----------------------


def _parametric(cfg, law, variables, theta):
    P = _quiet(ParametricLoop, cfg, law, variables)
    point = {v.label: t for v, t in zip(variables, theta)}
    return P, apply_point(cfg, point, variables)


@pytest.mark.parametrize("case", ["seed", "mimo"])
@pytest.mark.parametrize("law", ["dcgain", "matched"])
def test_parametric_loop_equals_the_step_jacobians_at_random_points(case, law):
    """The graph in theta (bandwidths, diagonal L_p, Ts) against the controller step's own Jacobians and the
    linearised closed loop, at three random points, to 1e-11."""
    rng = np.random.default_rng(1)
    cfg = default_config() if case == "seed" else config_from_dict(MIMO)
    n = 2 if case == "seed" else 4
    variables = [
        Variable(key="omega_matched", lo=5.0, hi=100.0),
        Variable(key="omega_unmatched", lo=5.0, hi=100.0),
        Variable(key="Ts", lo=2e-4, hi=3e-3),
    ] + [Variable(key="L_p", index=i, lo=-30.0, hi=-1.0) for i in range(n)]
    for _ in range(3):
        theta = np.array([rng.uniform(v.lo, v.hi) for v in variables])
        P, pcfg = _parametric(cfg, law, variables, theta)
        K = controller_matrices(_quiet(controller_from_config, pcfg, law))
        got = dict(zip(P.controller_matrices.name_out(), P.controller_matrices(theta)))
        for key in ("A", "B_x", "B_r", "C_u", "D_ux", "D_ur"):
            ref = getattr(K, key)
            assert np.max(np.abs(np.asarray(got[key]) - ref)) <= 1e-11 * max(1.0, np.max(np.abs(ref))), key
        loops = _quiet(linearize_config, pcfg, law)
        assert np.max(np.abs(np.asarray(P.A_cl(theta)) - loops.A_cl)) <= 1e-11 * np.max(np.abs(loops.A_cl))


def test_parametric_values_are_the_ordinary_commands_and_gradients_their_finite_differences():
    """Seed, dcgain: peak_error against simulate's metrics.peak_deviation, disk and gain margins against margins,
    the noise RMS against the Lyapunov solution of linearize's loop; each gradient against central differences of the
    *ordinary* command (simulate, margins), not of the graph."""
    cfg = default_config().replace(simulation={"t_final": 4.0})
    variables = [Variable(key="omega_matched", lo=5, hi=200), Variable(key="Ts", lo=2e-4, hi=2e-3)]
    theta = np.array([30.0, 8e-4])
    P, pcfg = _parametric(cfg, "dcgain", variables, theta)

    def ordinary(th):
        c = apply_point(cfg, {"omega_matched": th[0], "Ts": th[1]}, variables)
        _, tail = run_record(c, design_from_config(c), "dcgain", _quiet(simulate_config, c, "dcgain"))
        m = _quiet(margins_config, c, ["dcgain"]).to_dict()["laws"]["dcgain"]
        return tail["metrics"]["peak_deviation"], m

    pe0, m0 = ordinary(theta)
    pe, g_pe, _ = P.peak_error(theta)
    alpha, g_alpha = P.disk_margin(theta, m0["disk_margin"]["rad_s"])
    gm, g_gm = P.gain_margin_db(theta, m0["gain_margin_rad_s"])
    assert pe == pytest.approx(pe0, rel=1e-12)
    assert alpha == pytest.approx(m0["disk_margin"]["alpha"], rel=1e-9)
    assert gm == pytest.approx(m0["gain_margin_db"], rel=1e-9)
    assert P.noise_rms(theta)[0] == pytest.approx(noise_rms(_quiet(linearize_config, pcfg, "dcgain"), 1.0), rel=1e-9)
    for j in range(2):
        h = np.zeros(2)
        h[j] = 1e-4 * theta[j]
        (pa, ma), (pb, mb) = ordinary(theta + h), ordinary(theta - h)
        assert g_pe[j] == pytest.approx((pa - pb) / (2 * h[j]), rel=1e-4)
        assert g_alpha[j] == pytest.approx(
            (ma["disk_margin"]["alpha"] - mb["disk_margin"]["alpha"]) / (2 * h[j]), rel=1e-3
        )
        assert g_gm[j] == pytest.approx((ma["gain_margin_db"] - mb["gain_margin_db"]) / (2 * h[j]), rel=1e-4)


def test_noise_rms_against_the_frequency_domain_integral():
    """sigma_u^2 = (1 / 2 pi) int |G(e^jw)|^2 dw over the unit circle (Parseval), by quadrature on 2^16 points,
    against the Lyapunov solution."""
    loops = _quiet(linearize_config, default_config(), "dcgain")
    A, B, C, D = noise_matrices(loops, 0.3)
    w = np.linspace(-np.pi, np.pi, 2**16, endpoint=False)
    N = A.shape[0]
    # G(z) = C (z I - A)^-1 B + D at every point at once: one batched solve, not a Python loop of 2^16
    G = C @ np.linalg.solve(np.exp(1j * w)[:, None, None] * np.eye(N) - A, np.broadcast_to(B, (w.size, *B.shape))) + D
    total = float(np.sum(np.abs(G) ** 2))
    assert noise_rms(loops, 0.3) == pytest.approx(math.sqrt(total / w.size), rel=1e-6)


def test_margin_value_takes_the_worst_channel_and_unbounded_as_inf():
    entry = {"internally_stable": True, "channels": [{"gain_margin_db": 30.0}, {"gain_margin_db": None}]}
    assert margin_value(entry, "gain_margin_db") == 30.0
    assert margin_value({"internally_stable": True, "gain_margin_db": None}, "gain_margin_db") == math.inf
    assert math.isnan(margin_value({"internally_stable": False}, "delay_margin_s"))
    # not defined at a continuous actuator break: nan, never the 'unbounded' inf
    undefined = {"internally_stable": True, "disk_margin": None, "disk_margin_reason": "continuous point"}
    assert math.isnan(margin_value(undefined, "disk_margin"))


# -- the search -------------------------------------------------------------------------------------------------


@pytest.mark.slow
def test_a_smooth_problem_is_refined_by_ipopt_and_improves_on_the_global_stage():
    """dcgain, minimise peak_error subject to the disk and gain margins: every metric is in the graph, so IPOPT
    (casadi nlpsol) refines, and its point is better than the best of the global stage and meets the spec."""
    cfg = default_config().replace(simulation={"t_final": 4.0})
    spec = tune_spec_from_dict(
        _spec(
            vary={"omega_matched": [5.0, 200.0], "omega_unmatched": [5.0, 200.0], "Ts": [2e-4, 2e-3]},
            subject_to={"disk_margin": {"min": 1.7}, "gain_margin_db": {"min": 12.0}},
            search={"points": 6, "evaluations": 15},
        ),
        n=2,
    )
    res = _quiet(tune_config, cfg, spec, executor="serial", progress=False)
    r = res.laws["dcgain"]
    assert r.method == "ipopt", r.method_why
    assert "ipopt" in r.status
    assert r.met
    assert r.best.values["peak_error"] < r.start.values["peak_error"]
    assert r.best.values["disk_margin"] >= 1.7 and r.best.values["gain_margin_db"] >= 12.0


def _ordinary(cfg, omega: float) -> dict[str, float]:
    """peak_error, delay and gain margins of the seed's dcgain law at ``omega_matched = omega`` by the ordinary
    commands (simulate's peak_deviation, margins), not by the tuner's evaluator."""
    c = cfg.replace(controller={"omega_matched": float(omega)})
    _, tail = run_record(c, design_from_config(c), "dcgain", _quiet(simulate_config, c, "dcgain"))
    m = _quiet(margins_config, c, ["dcgain"]).to_dict()["laws"]["dcgain"]
    return {"peak_error": tail["metrics"]["peak_deviation"], **{k: margin_value(m, k) for k in GRID_LIMITS}}


#: the requirement of each local method, at a level the seed's dcgain law crosses inside [5, 200] rad/s
GRID_LIMITS = {"delay_margin_s": 0.03, "gain_margin_db": 25.0}


@pytest.mark.slow
def test_the_optimum_beats_a_grid_of_the_ordinary_commands_and_lies_where_the_grid_brackets_it():
    """One variable (omega_matched on [5, 200]), minimise peak_error subject to one margin: COBYQA for the delay
    margin, IPOPT for the gain margin.  An independent grid of 13 points evaluated by simulate and margins: the
    tuner's optimum, re-evaluated the same way, meets the requirement, is no worse than the grid's best feasible
    point, and lies between the grid's last feasible point and its first infeasible one (both metrics fall
    monotonically with the bandwidth here: the grid checks that too, so the bracket is the optimum's)."""
    cfg = default_config().replace(simulation={"t_final": 4.0})
    grid = np.geomspace(5.0, 200.0, 13)
    values = [_ordinary(cfg, w) for w in grid]
    for key in ("peak_error", *GRID_LIMITS):
        series = np.array([v[key] for v in values])
        assert np.all(np.diff(series) < 0), (key, series)
    for metric, limit in GRID_LIMITS.items():
        spec = tune_spec_from_dict(
            _spec(
                vary={"omega_matched": [5.0, 200.0]},
                subject_to={metric: {"min": limit}},
                search={"points": 5, "evaluations": 20},
            ),
            n=2,
        )
        r = _quiet(tune_config, cfg, spec, executor="serial", progress=False).laws["dcgain"]
        assert r.method == ("cobyqa" if metric == "delay_margin_s" else "ipopt"), r.method_why
        assert r.met
        w = r.best.point["omega_matched"]
        again = _ordinary(cfg, w)
        assert again["peak_error"] == pytest.approx(r.best.values["peak_error"], rel=1e-9)
        assert again[metric] >= limit * (1 - 1e-6)
        feasible = [i for i, v in enumerate(values) if v[metric] >= limit]
        assert feasible and feasible[-1] + 1 < len(grid), "the limit must be crossed inside the range"
        assert again["peak_error"] <= values[feasible[-1]]["peak_error"]
        assert grid[feasible[-1]] <= w <= grid[feasible[-1] + 1], (metric, w)


@pytest.mark.slow
def test_a_delay_margin_requirement_is_refined_derivative_free_and_says_why():
    cfg = default_config().replace(simulation={"t_final": 4.0})
    res = _quiet(tune_config, cfg, tune_spec_from_dict(_spec(), n=2), executor="serial", progress=False)
    r = res.laws["dcgain"]
    assert r.method == "cobyqa" and "delay_margin_s" in r.method_why and "cobyqa" in r.status
    assert r.met and r.best.values["delay_margin_s"] >= 0.03


@pytest.mark.slow
def test_an_unmeetable_requirement_says_so_with_the_best_point_and_the_binding_constraint():
    cfg = default_config().replace(simulation={"t_final": 4.0})
    spec = tune_spec_from_dict(
        _spec(subject_to={"delay_margin_s": {"min": 5.0}}, search={"points": 4, "evaluations": 3}), n=2
    )
    res = _quiet(tune_config, cfg, spec, executor="serial", progress=False)
    r = res.laws["dcgain"]
    assert not r.met and r.binding == "delay_margin_s"
    assert r.best.values["delay_margin_s"] < 5.0
    # the best point found is the least violating one evaluated
    viol = [e.violation for e in res.path if e.law == "dcgain" and e.stage != "given"]
    assert r.best.violation <= min(viol) + 1e-12
    from l1sym.io.text import format_tune

    text = format_tune(res)
    assert "REQUIREMENTS NOT MET (binding: delay_margin_s)" in text and "✗ delay_margin_s >= 5" in text


def test_an_optimum_at_an_end_of_its_range_is_named_in_the_summary_and_the_json():
    """A variable at the end of its [vary] range (the log scale's end for a bandwidth) is named, one inside is not;
    a diverged objective reads 'diverged', an unbounded margin 'unbounded', never inf."""
    from l1sym.io.text import format_tune
    from l1sym.tune.search import Evaluation, LawResult, TuneResult

    spec = tune_spec_from_dict(
        _spec(vary={"omega_matched": [5.0, 200.0], "omega_unmatched": [5.0, 200.0], "L_p": [-50.0, -1.0]}), n=2
    )
    point = {"omega_matched": 200.0 * (1 - 1e-9), "omega_unmatched": 30.0, "L_p": -50.0}
    best = Evaluation(
        law="dcgain",
        point=point,
        stage="final",
        values={"peak_error": math.inf, "gain_margin_db": math.inf},
        stable=False,
    )
    r = LawResult("dcgain", best, False, "none", "", "", [], "internally_stable")
    assert r.range_ends(spec) == {"omega_matched": "hi", "L_p": "lo"}
    res = TuneResult(
        "case", spec, {"dcgain": r}, [best], "dcgain", {}, {"evaluations": 1, "wall_s": 0.1, "executor": "serial"}
    )
    assert res.as_dict()["laws"]["dcgain"]["at_range_end"] == {"omega_matched": "hi", "L_p": "lo"}
    text = format_tune(res)
    assert "omega_matched at the upper end, L_p at the lower end of its [vary] range" in text
    assert "peak_error         diverged" in text and "gain_margin_db     unbounded" in text
    assert "delay_margin_s     not evaluated" in text and not re.search(r"\b(inf|nan)\b", text)


def test_the_l1_condition_requirement_needs_lipschitz_constants():
    cfg = config_from_dict(seed_dict(uncertainty={"f1": "0.05 + 0.001*x[1]*x[1]"}))
    spec = tune_spec_from_dict(_spec(subject_to={"l1_norm_condition": True}), n=2)
    with pytest.raises(ConfigError, match="l1_norm_condition needs the Lipschitz constants"):
        tune_config(cfg, spec, executor="serial", progress=False)


# -- the tuned config's text --------------------------------------------------------------------------------------


def test_the_tuned_config_changes_only_the_tuned_lines_and_reads_back():
    source = (CASES / "seed_siso.toml").read_text()
    values = {"law": "original", "omega_matched": 55.123, "L_p": [[-3.0, 0.0], [0.0, -4.5]], "filter_order": 2}
    text = tuned_config_text(source, values, {k: "from a test" for k in values}, ["header line"])
    back = loads_config(text)
    assert back.controller.omega_matched == 55.123 and back.controller.filter_order == 2
    assert np.array_equal(back.controller.L_p, np.array([[-3.0, 0.0], [0.0, -4.5]]))
    assert back.controller.law == "original"
    before, after = source.splitlines(), text.splitlines()[1:]
    changed = [a for a in after if a not in before]
    assert all("from a test" in a for a in changed) and len(changed) == 4
    assert text.startswith("# header line\n")
    assert "was: omega_matched = 40.0" in text
    # everything else reads back as it was
    orig = loads_config(source)
    assert back.uncertainty == orig.uncertainty and back.reference == orig.reference


def test_the_tuned_config_adds_a_controller_table_and_multiline_values():
    source = 'name = "x"\n[plant]\nA_m = [[-1.0, 0.0],\n       [0.0, -2.0]]\nB_1 = [[1.0], [1.0]]\nC = [[1.0, 0.0]]\n'
    text = tuned_config_text(source, {"Ts": 2e-3}, {}, [])
    assert loads_config(text).controller.Ts == 2e-3 and "[controller]" in text
    source2 = source + "[controller]\nL_p = [[-1.0, 0.0],\n       [0.0, -1.0]]  # two lines\nTs = 1e-3\n"
    text2 = tuned_config_text(source2, {"L_p": [[-7.0, 0.0], [0.0, -8.0]]}, {}, [])
    assert np.array_equal(loads_config(text2).controller.L_p, [[-7.0, 0.0], [0.0, -8.0]])
    assert loads_config(text2).controller.Ts == 1e-3


def test_an_inline_controller_table_is_refused_not_silently_kept():
    source = 'name = "x"\ncontroller = {Ts = 1e-3}\n[plant]\nA_m = [[-1.0]]\nB_1 = [[1.0]]\nC = [[1.0]]\n'
    with pytest.raises(ConfigError):
        tuned_config_text(source, {"Ts": 2e-3}, {}, [])


# -- the command, and the tuned point re-verified by the ordinary commands ---------------------------------------


def _spec_toml(d) -> str:
    """A spec dict as TOML: top-level keys, then one table each (dict values as inline tables)."""
    from l1sym.io.tuned import toml_value

    def val(v):
        if isinstance(v, dict):
            return "{" + ", ".join(f"{k} = {val(x)}" for k, x in v.items()) + "}"
        return toml_value(v)

    lines = [f"{k} = {val(v)}" for k, v in d.items() if not isinstance(v, dict)]
    for table, values in d.items():
        if isinstance(values, dict):
            lines += [f"[{table}]"] + [f"{k} = {val(v)}" for k, v in values.items()]
    return "\n".join(lines) + "\n"


def _write_spec(path, **changes):
    path.write_text(_spec_toml(_spec(**changes)))
    return path


def _reverify(tmp_path, cfg_path, law, metrics):
    """``simulate`` and ``margins`` on TUNED.toml against the tuner's reported values (to 1e-9 relative)."""
    t = json.loads((tmp_path / "tune.json").read_text())
    reported = t["laws"][law]["optimum"]["values"]
    assert t["tuned_law"] == law
    assert main(["simulate", str(tmp_path / "tuned.toml"), "--json", str(tmp_path / "s.json")]) == 0
    assert main(["margins", str(tmp_path / "tuned.toml"), "--laws", law, "--json", str(tmp_path / "m.json")]) == 0
    s = json.loads((tmp_path / "s.json").read_text())
    m = json.loads((tmp_path / "m.json").read_text())["laws"][law]
    assert s["law"] == law
    assert s["metrics"]["peak_deviation"] == pytest.approx(reported["peak_error"], rel=1e-9)
    for k in metrics:
        assert margin_value(m, k) == pytest.approx(reported[k], rel=1e-9), k
    tuned = load_config(tmp_path / "tuned.toml").controller
    point = t["laws"][law]["optimum"]["point"]
    assert tuned.omega_matched == point["omega_matched"]
    return t


@pytest.mark.slow
def test_the_tuned_point_is_reproduced_by_simulate_and_margins_on_the_seed(tmp_path, capsys):
    cfg = tmp_path / "seed.toml"
    cfg.write_text((CASES / "seed_siso.toml").read_text().replace("t_final = 10.0", "t_final = 4.0"))
    spec = _write_spec(tmp_path / "tune.toml", laws=["original", "dcgain"])
    argv = ["tune", str(cfg), "--spec", str(spec), "--out", str(tmp_path / "tuned.toml"), "--json",
            str(tmp_path / "tune.json"), "--plot", str(tmp_path / "front.png"), "--executor", "serial", "--quiet"]  # fmt: skip
    assert _quiet(main, argv) == 0
    out = capsys.readouterr().out
    assert "requirements met" in out and "tuned config: law" in out
    t = json.loads((tmp_path / "tune.json").read_text())
    _reverify(tmp_path, cfg, t["tuned_law"], ["delay_margin_s", "gain_margin_db"])
    assert set(t["laws"]) == {"original", "dcgain"} and (tmp_path / "front.png").stat().st_size > 10_000
    for law in ("original", "dcgain"):
        r = t["laws"][law]
        assert r["front"] and r["front_metric"] == "delay_margin_s" and r["binding_constraint"] == "delay_margin_s"
    assert any(e["stage"] == "global" for e in t["path"]) and any(e["stage"] == "local" for e in t["path"])


@pytest.mark.slow
def test_the_tuned_point_is_reproduced_by_simulate_and_margins_on_the_lateral_aircraft(tmp_path):
    """Two inputs, the worst channel's margins: the dcgain law's bandwidths tuned for the lateral aircraft."""
    cfg = tmp_path / "lateral.toml"
    cfg.write_text((CASES / "lateral_beta_phi.toml").read_text().replace("t_final = 60.0", "t_final = 5.0"))
    spec = _write_spec(
        tmp_path / "tune.toml",
        vary={"omega_matched": [5.0, 60.0]},
        subject_to={"delay_margin_s": {"min": 0.05}},
        search={"points": 3, "evaluations": 3},
    )
    argv = ["tune", str(cfg), "--spec", str(spec), "--out", str(tmp_path / "tuned.toml"), "--json",
            str(tmp_path / "tune.json"), "--executor", "serial", "--quiet"]  # fmt: skip
    assert _quiet(main, argv) == 0
    _reverify(tmp_path, cfg, "dcgain", ["delay_margin_s"])


def test_tune_refuses_bad_input_in_one_line(tmp_path, capsys):
    spec = _write_spec(tmp_path / "tune.toml")
    cfg = tmp_path / "seed.toml"
    cfg.write_text((CASES / "seed_siso.toml").read_text())
    for argv, needle in (
        (
            ["tune", str(cfg), "--spec", str(tmp_path / "none.toml"), "--out", str(tmp_path / "t.toml")],
            "does not exist",
        ),
        (["tune", str(cfg), "--spec", str(spec), "--out", str(cfg)], "must not overwrite an input"),
        (["tune", str(cfg), "--spec", str(spec), "--out", str(spec)], "must not overwrite an input"),
        (["tune", str(cfg), "--spec", str(spec), "--out", str(tmp_path / "no" / "t.toml")], "--out"),
        (["tune", str(cfg), "--spec", str(spec), "--out", str(tmp_path / "t.toml"), "--law", "original"], "--law"),
        (["tune", str(cfg), "--spec", str(spec)], "--out"),
        (
            ["tune", str(cfg), "--spec", str(spec), "--out", str(tmp_path / "t.toml"), "--laws", "dcgain,dcgain"],
            "--laws: laws names a law more than once",
        ),
        (["tune", str(cfg), "--spec", str(spec), "--out", str(tmp_path / "t.toml"), "--workers", "0"], "--workers"),
    ):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert needle in err and len(err.strip().splitlines()) == 1, (argv, err)
    assert not (tmp_path / "t.toml").exists()


@pytest.mark.parametrize("command", ["margins", "tune"])
def test_piped_into_head_the_files_are_still_written(tmp_path, command):
    """The reader of stdout has gone before the summary is printed (``| head -1`` that got its line, or ``| true``):
    the command still writes its files and exits 141, 128 + SIGPIPE (issue 26's contract: a closed pipe is neither
    success nor loss; the summary goes nowhere).  The pipe is closed before the
    command prints, so every write of the summary meets a broken pipe, deterministically."""
    import subprocess
    import sys

    spec = _write_spec(tmp_path / "tune.toml", search={"points": 2, "evaluations": 0})
    out = tmp_path / ("m.json" if command == "margins" else "tuned.toml")
    argv = {
        "margins": ["margins", "--json", str(out)],
        "tune": ["tune", "--spec", str(spec), "--out", str(out), "--executor", "serial", "--quiet"],
    }[command]
    proc = subprocess.Popen([sys.executable, "-m", "l1sym", *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()  # the reader is gone
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=600) == 141, err
    assert out.is_file() and out.stat().st_size > 100
    assert "Traceback" not in err and "BrokenPipe" not in err


def test_points_of_a_config_without_L_p():
    """vary L_p's diagonal on a config that gives no L_p: the config's own point is zeros, a tuned point is the
    diagonal (the rest zero)."""
    from l1sym.tune.search import _given_point

    cfg = load_config(CASES / "lateral_beta_phi.toml")
    variables = [Variable(key="L_p", index=i, lo=-20.0, hi=-1.0) for i in range(4)]
    assert _given_point(cfg, variables) == {f"L_p[{i}]": 0.0 for i in range(4)}
    point = {f"L_p[{i}]": -float(i + 1) for i in range(4)}
    assert np.array_equal(apply_point(cfg, point, variables).controller.L_p, np.diag([-1.0, -2.0, -3.0, -4.0]))


def test_the_readme_tune_spec_is_examples_tune_toml_and_reads():
    """The README's worked tune spec is examples/tune.toml (its [search] sizes aside), and the file is a valid spec
    for the seed case: the variables, objective and requirements the README's text describes."""
    import tomllib

    from l1sym.tune.spec import load_tune_spec

    root = CASES.parents[1]
    readme = (root / "README.md").read_text()
    block = re.search(r"A tune spec \(`examples/tune.toml`.*?```toml\n(.*?)```", readme, re.S)
    assert block is not None
    shown = tomllib.loads(block.group(1))
    given = tomllib.loads((root / "examples" / "tune.toml").read_text())
    assert set(given) - set(shown) == {"search"} and {k: given[k] for k in shown} == shown
    spec = load_tune_spec(root / "examples" / "tune.toml", n=default_config().plant.n)
    assert spec.laws == ("original", "dcgain") and spec.objective == "peak_error"
    assert sorted(q.text() for q in spec.requirements) == ["delay_margin_s >= 0.03", "gain_margin_db >= 6"]


def test_a_second_front_over_the_same_points_evaluates_nothing_twice_and_finds_the_same():
    """Issue 28: the evaluations a process made are kept by the point's config content (l1sym.tune.search._MEMO): a
    front of another margin over the same global design simulates and analyses none of those points again (one
    ``margins`` call gives every margin), and its result is the one found with nothing kept."""
    from l1sym.tune import search
    from l1sym.tune.search import tune_front

    cfg = default_config().replace(simulation={"t_final": 2.0})

    def spec(requirement):
        return tune_spec_from_dict(
            {
                "laws": ["dcgain"],
                "vary": {"omega_matched": [5.0, 200.0], "omega_unmatched": [5.0, 200.0]},
                "objective": {"minimise": "peak_error"},
                "subject_to": {requirement: {"min": 0.0}},
                "search": {"points": 4, "evaluations": 2, "seed": 1, "method": "derivative-free"},
            },
            n=2,
        )

    def front():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            out = tune_front(cfg, spec("disk_margin"), "disk_margin", [1.5], executor="serial", progress=False)
        return [(x, r.as_dict(spec("disk_margin"))) for x, r in out["dcgain"]]

    search._MEMO.clear()
    alone = front()
    search._MEMO.clear()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        tune_front(cfg, spec("delay_margin_s"), "delay_margin_s", [0.01], executor="serial", progress=False)
    kept = dict(search._MEMO)
    calls = []
    real = search.run_tasks

    def counting(tasks, *args, **kwargs):
        calls.extend(t["config"] for t in tasks)
        return real(tasks, *args, **kwargs)

    search.run_tasks = counting
    try:
        again = front()
    finally:
        search.run_tasks = real
    assert again == alone
    design = search._design(spec("disk_margin"))
    analysed = {search._memo_key("peak_error", c, "dcgain") for c in calls}
    for p in design:  # the global stage's points: kept from the first front, not analysed again
        k = search._memo_key("peak_error", apply_point(cfg, p, spec("disk_margin").variables), "dcgain")
        assert k in kept and k not in analysed
