"""Jumps in the linearised loop (docs/semantics.rst, *Jumps in the linearised loop*).

``check`` and ``margins`` linearise with the Jacobian, which does not see a step, floor or comparison of the state
(their derivative is zero almost everywhere): the seed case has the same spectral radius with ``f1 = 0.05``,
``0.05 step(x[1] - 0.5)`` and ``0.05 step(x[1])``.  Here: the note that the jumps are inactive with the distance
to each (and none for a smooth loop: its JSON unchanged), the refusal of a point on a jump (API and command line:
exit 2, one line), ``allow_jump``, a floor in a nonlinear plant, and the distance of each operation of JUMPS.
"""

import json
import math
import warnings
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from cases import pendulum

import l1sym
from l1sym import ConfigError
from l1sym.analysis.check import check_config
from l1sym.analysis.linearize import linearize_config, loop_jumps
from l1sym.analysis.margins import margins_config
from l1sym.cli import main
from l1sym.config import config_from_dict
from l1sym.design.expressions import JUMPS, jump_distance, jump_sites, piecewise_constant
from l1sym.tolerances import JUMP_RTOL

SEED_TOML = (Path(l1sym.__file__).parent / "data" / "seed_siso.toml").read_text()
ORIGIN = [0.0, 0.0]
#: The seed case's spectral radius (dcgain), whatever its f1 (a constant and a step have the same Jacobian).
RHO = 0.995012
#: The keys an operating point had before jumps were looked at (a smooth loop's document keeps exactly these).
POINT_KEYS = {"t", "x", "u_a", "u", "p", "nominal", "how", "residual"}


def _seed(f1, f2=0.0):
    return l1sym.default_config().replace(uncertainty={"f1": f1, "f2": f2})


def _toml(tmp_path, f1, f2="0.0"):
    text = SEED_TOML.replace("f1 = 0.05", f"f1 = {f1}").replace("f2 = 0.001", f"f2 = {f2}")
    assert text != SEED_TOML
    path = tmp_path / "case.toml"
    path.write_text(text)
    return str(path)


def _jumps(report, law="dcgain"):
    return report["laws"][law]["operating_point"].get("jumps")


# -- the three f1 of the issue, at the given state x = [0, 0] -----------------------------------------------------


def test_smooth_f1_has_no_note_and_its_json_is_unchanged():
    cfg = _seed("0.05")
    check = check_config(cfg, x=ORIGIN)
    margins = margins_config(cfg, ["original", "dcgain"], x=ORIGIN).to_dict()
    for doc in (check.to_dict(), margins):
        for law in ("original", "dcgain"):
            assert set(doc["laws"][law]["operating_point"]) == POINT_KEYS
        assert '"jumps"' not in json.dumps(doc)
    assert check["laws"]["dcgain"]["spectral_radius"] == pytest.approx(RHO, abs=1e-6)
    # the equilibrium too (the default point), and a plant with an actuator: no jump, no key
    eq = check_config(l1sym.default_config())
    assert all(set(e["operating_point"]) == POINT_KEYS for e in eq["laws"].values() if e["realisable"])


def test_step_away_from_the_point_is_noted_with_its_distance():
    cfg = _seed("0.05*step(x[1] - 0.5)")
    check = check_config(cfg, x=ORIGIN)
    j = _jumps(check)
    assert j["status"] == "inactive"
    assert j["nearest_distance"] == pytest.approx(0.5, abs=1e-15)
    (site,) = j["sites"]  # the if_else's condition is the comparison itself: judged once, as the comparison
    assert site["op"] == "comparison" and site["in"] == ["x'[0]"] and site["at_threshold"] is False
    assert "x[1]" in site["expression"] and "0.5" in site["expression"]
    assert "0.5 from its threshold" in j["detail"]
    # the loop is the one the Jacobian gives, as before
    assert check["laws"]["dcgain"]["spectral_radius"] == pytest.approx(RHO, abs=1e-6)
    margins = margins_config(cfg, ["dcgain"], x=ORIGIN).to_dict()
    assert _jumps(margins, "dcgain") == j
    # the same state moved towards the jump: the distance follows it
    near = _jumps(check_config(cfg, x=[0.0, 0.375]))
    assert near["nearest_distance"] == pytest.approx(0.125, abs=1e-15)


def test_step_at_the_point_is_refused_naming_the_expression_and_the_point():
    cfg = _seed("0.05*step(x[1])")
    for call in (lambda: check_config(cfg, x=ORIGIN), lambda: margins_config(cfg, ["dcgain"], x=ORIGIN)):
        with pytest.raises(ConfigError) as exc:
            call()
        text = str(exc.value)
        assert "\n" not in text
        assert "on a jump" in text and "(0<=x[1])" in text and "x'[0]" in text and "x = [0, 0], t = 0 s" in text
        assert "allow_jump=True" in text
    with pytest.raises(ConfigError, match="on a jump"):
        linearize_config(cfg, "dcgain", x=ORIGIN)
    with pytest.raises(ConfigError, match="on a jump"):
        l1sym.Design(cfg).loops("dcgain", x=ORIGIN)


def test_allow_jump_linearises_on_the_jump_and_says_so():
    cfg = _seed("0.05*step(x[1])")
    with pytest.warns(UserWarning, match="linearised anyway"):
        check = check_config(cfg, x=ORIGIN, allow_jump=True)
    j = _jumps(check)
    assert j["status"] == "at_threshold" and j["nearest_distance"] == 0.0 and j["sites"][0]["at_threshold"]
    assert any("on a jump" in w for w in check["warnings"])
    assert check["laws"]["dcgain"]["spectral_radius"] == pytest.approx(RHO, abs=1e-6)
    with pytest.warns(UserWarning, match="linearised anyway"):
        m = l1sym.Design(cfg).margins(["dcgain"], x=ORIGIN, allow_jump=True).to_dict()
    assert _jumps(m)["status"] == "at_threshold"


def test_within_the_tolerance_is_on_the_jump_and_beyond_it_is_not():
    cfg = _seed("0.05*step(x[1])")
    with pytest.raises(ConfigError, match="on a jump"):
        check_config(cfg, x=[0.0, 0.5 * JUMP_RTOL])
    j = _jumps(check_config(cfg, x=[0.0, 10 * JUMP_RTOL]))
    assert j["status"] == "inactive" and j["nearest_distance"] == pytest.approx(10 * JUMP_RTOL, rel=1e-12)


def test_equilibrium_distance_is_the_equilibrium_state():
    """At its equilibrium (f2 = 0) the seed case is not at x[1] = 0: the sampled loop's leakage holds it at
    4.98e-5, which is the distance reported for step(x[1]) -- read off the smooth case's equilibrium."""
    smooth = linearize_config(_seed("0.05"), "dcgain")
    loops = linearize_config(_seed("0.05*step(x[1])"), "dcgain")
    x1 = smooth.point.x[1]
    assert 4.9e-5 < x1 < 5.1e-5
    assert loops.point.x[1] == pytest.approx(x1, rel=1e-9)
    assert loops.point.jumps["nearest_distance"] == pytest.approx(x1, rel=1e-9)
    assert loops.spectral_radius() == pytest.approx(smooth.spectral_radius(), abs=1e-12)


# -- the command line -------------------------------------------------------------------------------------------


@pytest.mark.parametrize("command", ["check", "margins"])
def test_cli_refuses_with_exit_2_and_one_line(tmp_path, capsys, command):
    path = _toml(tmp_path, '"0.05*step(x[1])"')
    assert main([command, path, "--at-state", "0,0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "on a jump" in err[0] and "(0<=x[1])" in err[0] and "x = [0, 0]" in err[0]
    assert err[0].endswith("linearise anyway with --allow-jump")  # the library's allow_jump=True, as its flag
    out = tmp_path / "a.json"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert main([command, path, "--at-state", "0,0", "--allow-jump", "--json", str(out)]) == 0
    assert _jumps(json.loads(out.read_text()))["status"] == "at_threshold"


@pytest.mark.parametrize("command", ["check", "margins"])
def test_cli_text_and_json_say_the_jumps_are_inactive(tmp_path, capsys, command):
    path = _toml(tmp_path, '"0.05*step(x[1] - 0.5)"')
    out = tmp_path / "a.json"
    assert main([command, path, "--at-state", "0,0", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    lines = [ln for ln in text.splitlines() if ln.startswith("jumps")]
    assert len(lines) == 1 and "constant near the operating point" in lines[0] and "0.5 from its threshold" in lines[0]
    assert _jumps(json.loads(out.read_text()))["nearest_distance"] == pytest.approx(0.5, abs=1e-15)
    smooth = _toml(tmp_path, "0.05")
    assert main([command, smooth, "--at-state", "0,0"]) == 0
    assert "jumps" not in capsys.readouterr().out


# -- a nonlinear plant -----------------------------------------------------------------------------------------

DYN = "-a*sin(theta) - c*q + d*q**2 + b*cos(theta)*u"


def test_floor_in_a_nonlinear_plant_at_its_trim():
    """The pendulum trimmed at theta = 0.3: floor(4 theta) is 0.2 from its step at theta = 0.25 (1.2 from 1), and
    floor(10 theta) sits on its step at 3."""
    inactive = config_from_dict(pendulum(dynamics=["q", DYN + " + 0.1*floor(4*theta)"]))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        report = check_config(inactive)
    j = _jumps(report)
    assert j["status"] == "inactive" and j["nearest_distance"] == pytest.approx(0.2, abs=1e-12)
    assert j["sites"][0]["op"] == "floor" and j["sites"][0]["in"] == ["x'[1]"]
    on = config_from_dict(pendulum(dynamics=["q", DYN + " + 0.1*floor(10*theta)"]))
    with pytest.raises(ConfigError, match=r"on a jump: floor .*x = \[0\.3, 0\]"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            margins_config(on, ["dcgain"])


def test_a_jump_in_the_output_is_seen():
    """The output's row counts (``y[i]``): a pendulum whose output holds sign(q) at the trim q = 0."""
    cfg = config_from_dict(pendulum(outputs=["sin(theta) + 0.1*q + 0.01*sign(q - 0.5)"]))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        loops = linearize_config(cfg, "dcgain")
    (site,) = loops.point.jumps["sites"]
    assert site["op"] == "sign" and site["in"] == ["y[0]"] and site["distance"] == pytest.approx(0.5, abs=1e-15)


# -- the distances of each operation ---------------------------------------------------------------------------

X = ca.SX.sym("x", 2)


def _distance(expr, at):
    """The distance of the one jump of ``expr`` at ``x = at`` (the scan and the evaluation the loop uses)."""
    ((op, _, args),) = jump_sites(expr, X)
    vals = [float(ca.evalf(ca.substitute(a, X, ca.DM(at)))) for a in args]
    return jump_distance(op, vals, [piecewise_constant(a, X) for a in args])


@pytest.mark.parametrize(
    "expr, at, expected",
    [
        (ca.floor(X[0]), [2.3, 0], 0.3),
        (ca.floor(X[0]), [2.0, 0], 0.0),
        (ca.ceil(X[0]), [-1.75, 0], 0.25),
        (ca.sign(X[0] - 1), [0.25, 0], 0.75),
        (X[0] < X[1], [1.0, 3.5], 2.5),
        (X[0] == 2, [2.0, 0], 0.0),
        (ca.fmod(X[0], 2.0), [0.0, 0], 2.0),  # fmod is continuous at 0: its first jump is at 2
        (ca.fmod(X[0], 2.0), [3.5, 0], 0.5),
        (ca.fmod(X[0], 2.0), [-4.5, 0], 0.5),
        (ca.remainder(X[0], 2.0), [0.0, 0], 1.0),  # round to nearest: jumps at odd multiples of 1
        (ca.copysign(1.5, X[1]), [7.0, -0.125], 0.125),
        (ca.logic_not(X[0]), [0.375, 0], 0.375),
        (ca.if_else(X[0], X[1], 0), [-0.5, 0], 0.5),
    ],
)
def test_distance_of_each_operation(expr, at, expected):
    d, scale = _distance(expr, at)
    assert d == pytest.approx(expected, abs=1e-15)
    assert scale >= 1.0


def test_an_argument_that_changes_only_through_an_inner_jump_is_judged_there():
    """floor(x) < 2 at x = 2.5: the comparison's sides are equal (floor = 2) on the whole of [2, 3), so it does not
    jump there; the floor does, 0.5 away -- the only distance reported."""
    e = ca.if_else(ca.floor(X[0]) < 2, X[1], 0)
    sites = jump_sites(e, X)
    assert [op for op, _, _ in sites] == [ca.OP_FLOOR, ca.OP_LT, ca.OP_IF_ELSE_ZERO]
    judged = []
    for op, _, args in sites:
        vals = [float(ca.evalf(ca.substitute(a, X, ca.DM([2.5, 0])))) for a in args]
        judged.append(jump_distance(op, vals, [piecewise_constant(a, X) for a in args]))
    assert judged[0][0] == pytest.approx(0.5) and judged[1] is None and judged[2] is None
    assert not piecewise_constant(X[0] * ca.floor(X[1]), X)


def test_every_operation_of_jumps_has_a_name_and_a_call_is_not_seen_into():
    from l1sym.analysis.linearize import _JUMP_NAMES

    assert set(_JUMP_NAMES) == set(JUMPS)
    assert jump_distance(ca.OP_CALL, [1.0]) is None  # what a call holds is not seen: no distance, never refused
    assert jump_distance(ca.OP_FLOOR, [0.5], [True]) is None  # a piecewise-constant argument: the inner jump's
    assert math.isclose(jump_distance(ca.OP_FLOOR, [0.5])[0], 0.5)


def test_loop_jumps_of_the_seed_case_is_empty(seed):
    loops = linearize_config(seed, "dcgain")
    assert loop_jumps(l1sym.true_plant_from_config(seed), loops.point) == []
    assert loops.point.jumps == {}
    assert np.isfinite(loops.spectral_radius())


def test_allowed_on_a_jump_the_loop_is_the_side_the_expression_takes():
    """f1 = -0.001 x[0] step(x[1]): a gain on x[0] that switches on at x[1] = 0.  Allowed at x = [0, 0] the loop is
    the right side's (step(0) = 1), the one at x[1] = +1e-6, not the left side's at -1e-6."""
    cfg = _seed("-0.001*x[0]*step(x[1])")
    right = linearize_config(cfg, "dcgain", x=[0.0, 1e-6])
    left = linearize_config(cfg, "dcgain", x=[0.0, -1e-6])
    with pytest.warns(UserWarning, match="as allowed"):
        on = linearize_config(cfg, "dcgain", x=ORIGIN, allow_jump=True)
    np.testing.assert_array_equal(on.A_c, right.A_c)
    assert on.A_c[0, 0] == pytest.approx(left.A_c[0, 0] - 2.0, abs=1e-12)  # B_1 = 2000 times the -0.001 gain
    assert on.spectral_radius() == pytest.approx(right.spectral_radius(), abs=1e-14)
    assert abs(on.spectral_radius() - left.spectral_radius()) > 1e-6
