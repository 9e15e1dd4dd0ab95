"""Where an expression is not what CasADi's graph of it says (issue 26, *Bad input is exit 2, with the real
reason*): a kink at the point a loop is linearised at (``abs``, ``min``, ``max`` at their corner), a derivative
that is not finite there, and values CasADi's simplification makes finite (``0*log(phi)``, ``phi/phi``) where the
text, in IEEE-754 arithmetic, is not.  The catalogue cases (exit 2, one line) are in tests/test_boundary.py; here the
functions beneath them, each against a second method.
"""

import math
import warnings

import casadi as ca
import numpy as np
import pytest
from cases import to_toml

from l1sym import ConfigError
from l1sym.analysis.linearize import linearize_config
from l1sym.config import config_from_dict, default_config
from l1sym.design.build import design_from_config
from l1sym.design.expressions import KINK_RTOL, ieee_values, kinks_at, parse_expression
from l1sym.design.model import baseline_gain
from l1sym.errors import StabilityError

KINKED = {
    "name": "kinked",
    "plant": {
        "states": ["phi", "p"],
        "inputs": ["u"],
        "outputs": ["phi"],
        "dynamics": ["p", "-phi - p + TERM + u"],
        "trim": {"phi": 0.0, "p": 0.0, "u": "free"},
        "baseline_poles": [-2.0, -3.0],
    },
    "controller": {"law": "dcgain", "Ts": 0.01, "omega_matched": 20.0, "omega_unmatched": 20.0},
    "simulation": {"t_final": 0.5},
}


def _kinked(term: str, **trim):
    d = {**KINKED, "plant": {**KINKED["plant"], "dynamics": ["p", f"-phi - p + {term} + u"]}}
    d["plant"]["trim"] = {**d["plant"]["trim"], **trim}
    return config_from_dict(d)


def _designed(term: str, **trim):
    config = _kinked(term, **trim)
    design_from_config(config)
    return config


# -- IEEE values of the text --------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "text",
    [
        "sin(t) * exp(-0.1*t) + x[0]**2",
        "atan2(x[1], 1 + t) - sqrt(t + 1)",
        "max(x[0], t) - min(1, x[1]) + abs(x[1])",
        "floor(3*t) + step(x[0] - 0.2) + sign(x[1])",
        "tanh(x[0]) / (2 + cos(t)) + log(1 + t**2)",
    ],
)
def test_ieee_values_equal_casadi_where_the_text_is_defined(text):
    """Second method: CasADi's Function of the same text at 200 random points, where both are defined."""
    rng = np.random.default_rng(3)
    t, x = rng.uniform(0, 5, 200), rng.uniform(-2, 2, (2, 200))
    ts, xs = ca.SX.sym("t"), ca.SX.sym("x", 2)
    f = ca.Function("f", [ts, xs], [parse_expression(text, "f", ts, xs)])
    want = np.asarray(f.map(200)(t.reshape(1, -1), x)).reshape(-1)
    got = ieee_values(text, "f", {"t": t}, x=x)
    np.testing.assert_allclose(got, want, rtol=1e-14, atol=1e-15)


@pytest.mark.parametrize(
    "text, symbols, want, casadi",
    [
        ("0*log(phi)", {"phi": 0.0}, math.nan, 0.0),  # 0 * -inf
        ("phi/phi", {"phi": 0.0}, math.nan, 1.0),  # 0 / 0
        ("phi - phi + 1/phi", {"phi": 0.0}, math.inf, math.inf),  # the same either way
        ("phi**0.5", {"phi": -1.0}, math.nan, math.nan),
        ("phi/phi", {"phi": 2.0}, 1.0, 1.0),
    ],
)
def test_ieee_values_keep_what_casadi_simplifies_away(text, symbols, want, casadi):
    phi = ca.SX.sym("phi")
    f = ca.Function("f", [phi], [parse_expression(text, "f", ca.SX.sym("t"), symbols={"phi": phi})])
    got_casadi = float(f(symbols["phi"]))
    assert got_casadi == casadi or (math.isnan(casadi) and math.isnan(got_casadi))
    got = ieee_values(text, "f", symbols)[0]
    assert got == want or (math.isnan(want) and math.isnan(got))


# -- kinks ----------------------------------------------------------------------------------------------------------------
def test_a_kink_at_its_corner_gives_both_sides_slopes():
    x = ca.SX.sym("x", 2)
    k = kinks_at(ca.vertcat(x[1], ca.fabs(x[0])), x, [0.0, 0.0], names=(["a", "b"], ["phi", "p"]))
    assert k is not None and k["kinks"] == [{"op": "abs", "expression": "abs(x_0)"}]
    assert (k["row"], k["variable"]) == ("b", "phi")
    assert k["slopes"] == pytest.approx([-1.0, 1.0], abs=1e-12) and k["casadi"] == 0.0  # sign(0)
    k = kinks_at(ca.vertcat(ca.fmax(x[0], x[1])), x, [1.0, 1.0])
    assert k["slopes"] == pytest.approx([0.0, 1.0]) and k["casadi"] == 0.5 and k["kinks"][0]["op"] == "max"


@pytest.mark.parametrize(
    "expr, point, why",
    [
        (
            lambda x: ca.fabs(x[0]) * x[1] + ca.fabs(x[1]) * x[1],
            [0.0, 0.0],
            "wing rock's terms: derivative 0 each side",
        ),
        (lambda x: ca.fabs(x[0]), [0.1, 0.0], "off the corner"),
        (lambda x: ca.fabs(x[0] ** 2), [0.0, 0.0], "|phi^2| = phi^2 is smooth"),
        (lambda x: x[0] + 1e-6 * ca.fabs(x[0]), [0.0, 0.0], "a slope change below KINK_RTOL"),
        (lambda x: ca.fmin(x[0], x[1]), [1.0, 2.0], "min away from its tie"),
    ],
)
def test_no_kink_where_the_expression_is_differentiable(expr, point, why):
    x = ca.SX.sym("x", 2)
    assert kinks_at(ca.vertcat(expr(x)), x, point) is None, why


def test_the_kink_threshold_is_relative():
    x = ca.SX.sym("x", 1)
    assert kinks_at(x[0] + 2 * KINK_RTOL * ca.fabs(x[0]), x, [0.0]) is not None
    assert kinks_at(x[0] + 0.4 * KINK_RTOL * ca.fabs(x[0]), x, [0.0]) is None


def test_a_trim_on_a_kink_warns_and_its_linearisation_is_refused():
    with pytest.warns(UserWarning, match=r"not differentiable at its trim .* abs\(phi\) is at its corner"):
        config = _designed("abs(phi)")
        with pytest.raises(ConfigError, match=r"the operating point is on a kink: abs\(x\[0\]\)") as err:
            linearize_config(config, "dcgain")
    assert err.value.parameter == "allow_jump"
    with pytest.warns(UserWarning, match="linearised anyway, as allowed"):
        loop = linearize_config(config, "dcgain", allow_jump=True)
    note = loop.point.jumps
    assert note["status"] == "at_threshold" and note["kink"]["slopes"] == pytest.approx([-7.0, -5.0], abs=1e-9)
    assert "kink" in note["detail"]


def test_off_the_kink_the_trim_is_the_plants_and_nothing_is_said():
    """The same plant trimmed at phi = 0.5 (u solved): smooth there, no warning, linearised, no kink noted."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        config = _kinked("abs(phi)", phi=0.5)
        loop = linearize_config(config, "dcgain")
    assert "kink" not in (loop.point.jumps or {})


def test_the_wing_rock_is_differentiable_at_its_trim():
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "analysis" / "cases" / "wing_rock.toml").read_text()
    from l1sym.config import loads_config

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        loop = linearize_config(loads_config(text), "dcgain")
    assert "kink" not in (loop.point.jumps or {})


# -- the trim and the signals as written --------------------------------------------------------------------------------
@pytest.mark.parametrize("term", ["0*log(phi)", "phi/phi", "0*sqrt(phi - 1)"])
def test_an_expression_not_defined_at_the_trim_is_refused(term):
    with pytest.raises(
        ConfigError, match=r"plant.dynamics\[1\] = .* is not defined at the trim .* as written it is nan"
    ):
        _designed(term)


def test_an_infinite_derivative_at_the_trim_names_it():
    """The trim itself is an equilibrium (the residual 0): it was refused as "no equilibrium found"."""
    with pytest.raises(ConfigError, match=r"not finite at the trim \(entry \(2, 1\): d\(p'\)/d\(phi\) = inf"):
        _designed("sqrt(phi)")


@pytest.mark.parametrize(
    "table, text, words",
    [
        ("f1", "0.05 + 0*log(t - 0.3)", r"uncertainty.f1 = .* is not defined at t = 0 s"),  # NaN for t < 0.3 as written
        ("f2", "0.001*x[1]/x[1]", r"uncertainty.f2 = .* is not defined at t = 0 s \(at the initial state\)"),
    ],
)
def test_a_signal_not_defined_as_written_is_refused_before_the_run(table, text, words):
    from l1sym.simulate.closed_loop import simulate_config

    config = default_config().replace(uncertainty={table: text}, simulation={"t_final": 1.0})
    with pytest.raises(ConfigError, match=words):
        simulate_config(config)


def test_a_signal_defined_everywhere_runs_as_before():
    """``0*log(1 + t)`` is defined at every sample: the run equals the one with the term left out, bit for bit."""
    from l1sym.simulate.closed_loop import simulate_config

    base = default_config().replace(simulation={"t_final": 1.0})
    a = simulate_config(base.replace(uncertainty={"f1": "0.05 + 0*log(1 + t)"}))
    b = simulate_config(base.replace(uncertainty={"f1": "0.05 + 0*t"}))
    np.testing.assert_array_equal(a.y, b.y)


# -- a pole placement that rounding defeats ------------------------------------------------------------------------------
def test_poles_that_cannot_be_placed_accurately_are_refused_with_the_reason():
    """40 poles with one input: scipy's gain is computed, but its closed loop (eigenvalues computed here, the
    second method) is unstable; it was reported as "A_m must be Hurwitz"."""
    rng = np.random.default_rng(1)
    A, B = rng.normal(size=(40, 40)) / np.sqrt(40), rng.normal(size=(40, 1))
    poles = [-1.0 - 0.5 * i for i in range(40)]
    import scipy.signal

    k = scipy.signal.place_poles(A, B, poles).gain_matrix
    assert np.max(np.linalg.eigvals(A - B @ k).real) > 0  # what the message says
    with pytest.raises(StabilityError, match=r"cannot be placed accurately .*placing 40 poles with 1 input"):
        baseline_gain(A, B, poles)
    # a well-posed placement of the same size still works
    k = baseline_gain(np.diag(np.arange(1.0, 41.0)), np.eye(40), poles)
    assert np.sort(np.linalg.eigvals(np.diag(np.arange(1.0, 41.0)) - k).real) == pytest.approx(sorted(poles))


def test_the_toml_of_the_kinked_case_runs_on_the_command_line(tmp_path, capsys):
    """Off the corner the command line runs the plant with no warning (the catalogue has the refusals)."""
    from l1sym.cli import main

    d = {**KINKED, "plant": {**KINKED["plant"], "dynamics": ["p", "-phi - p + abs(phi) + u"]}}
    d["plant"]["trim"] = {"phi": 0.5, "p": 0.0, "u": "free"}
    (tmp_path / "k.toml").write_text(to_toml(d))
    assert main(["simulate", str(tmp_path / "k.toml")]) == 0
    assert "warning" not in capsys.readouterr().err


def test_every_function_of_the_expressions_has_its_ieee_twin_equal_to_casadis():
    """One entry per config function, in the same order, and each equal to CasADi's at points inside its domain."""
    from l1sym.config.expressions import FUNCTION_ARGS, FUNCTIONS
    from l1sym.design.expressions import CASADI_FUNCTIONS, IEEE_FUNCTIONS

    assert tuple(IEEE_FUNCTIONS) == tuple(CASADI_FUNCTIONS) == FUNCTIONS
    rng = np.random.default_rng(7)
    a, b = rng.uniform(0.05, 0.95, 50), rng.uniform(-0.9, 0.9, 50)  # inside asin/acos/log/sqrt's domains
    for fn in FUNCTIONS:
        text = f"{fn}(x[0])" if FUNCTION_ARGS[fn] == 1 else f"{fn}(x[0], x[1])"
        ts, xs = ca.SX.sym("t"), ca.SX.sym("x", 2)
        f = ca.Function("f", [ts, xs], [parse_expression(text, "f", ts, xs)])
        want = np.asarray(f.map(50)(np.zeros((1, 50)), np.vstack([a, b]))).reshape(-1)
        np.testing.assert_allclose(
            ieee_values(text, "f", {"t": 0.0}, x=np.vstack([a, b])), want, rtol=1e-15, err_msg=fn
        )
