"""Nonlinear plants as expressions (issue 17): the trim, the Jacobian design model, the nonlinear truth flown by
the simulator and the sweep, the analyses at the trim, and names/units everywhere (issue 18, item 1).

Reference values come from closed forms derived by hand in this file, from scipy's ``solve_ivp`` of the same
equations written in numpy here, and from the matrix form of the same linear plant.
"""

from __future__ import annotations

import json
import math
import warnings
from pathlib import Path

import numpy as np
import pytest
import scipy.integrate
import scipy.signal
from cases import A_, B_, C_, D_, PENDULUM, pendulum, to_toml

from l1sym import check_config, load_config, margins_config, simulate_config
from l1sym.cli import main
from l1sym.config import config_from_dict, sweep_spec_from_dict
from l1sym.design.build import design_from_config
from l1sym.plant.true_plant import true_plant_from_config
from l1sym.simulate.sweep import run_sweep
from l1sym.step.builder import controller_from_config

ROOT = Path(__file__).resolve().parents[1]


def F_np(x, u):
    """The pendulum's dynamics in numpy (the independent implementation)."""
    th, q = x
    return np.array([q, -A_ * math.sin(th) - C_ * q + D_ * q * q + B_ * math.cos(th) * u])


# -- the trim and the Jacobian design model -----------------------------------------------------------------


def test_jacobian_design_model_equals_the_hand_derived_one():
    cfg = config_from_dict(PENDULUM)
    th = 0.3
    u = A_ * math.tan(th) / B_  # -a sin(th) + b cos(th) u = 0
    A_p = np.array([[0.0, 1.0], [-A_ * math.cos(th) - B_ * math.sin(th) * u, -C_]])
    B_1 = np.array([[0.0], [B_ * math.cos(th)]])
    C = np.array([[math.cos(th), 0.1]])
    model = design_from_config(cfg).nominal
    np.testing.assert_allclose(model.A_p, A_p, rtol=0, atol=1e-12)
    np.testing.assert_allclose(model.B_1, B_1, rtol=0, atol=1e-12)
    np.testing.assert_allclose(model.C, C, rtol=0, atol=1e-12)
    # the baseline: the poles asked for, and K_r = H1(0)^-1 of the hand-derived loop
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(model.A_m)), [-2 - 1.5j, -2 + 1.5j], atol=1e-12)
    A_m = A_p - B_1 @ model.k_x
    np.testing.assert_allclose(model.K_r, np.linalg.inv(-C @ np.linalg.solve(A_m, B_1)), rtol=1e-12)


@pytest.mark.parametrize(
    "trim, method, closed_form",
    [
        # one free input, two equations (over-determined, consistent): nlpsol
        ({"theta": 0.3, "q": 0.0, "u": "free"}, "nlpsol", lambda: ([0.3, 0.0], [A_ * math.tan(0.3) / B_])),
        # both states free for the given input (square): the rootfinder; tan(theta) = b u / a
        ({"theta": "free", "q": "free", "u": 0.5}, "rootfinder", lambda: ([math.atan(B_ * 0.5 / A_), 0.0], [0.5])),
        # a state and the input free, the other state given (square)
        ({"theta": -0.2, "q": "free", "u": "free"}, "rootfinder", lambda: ([-0.2, 0.0], [A_ * math.tan(-0.2) / B_])),
    ],
)
def test_trim_solves_F_to_zero_and_equals_the_closed_form(trim, method, closed_form):
    cfg = config_from_dict(pendulum(trim=trim))
    nl = design_from_config(cfg).nonlinear  # the config keeps the trim table; the design solves it
    assert nl.trim.method == method
    x, u = closed_form()
    np.testing.assert_allclose(nl.x_trim, x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(nl.u_trim, u, rtol=0, atol=1e-12)
    assert np.max(np.abs(F_np(nl.x_trim, nl.u_trim[0]))) <= 1e-10
    assert nl.trim.residual <= 1e-10


def test_trim_of_a_cubic_found_from_zero():
    d = pendulum(
        states=["z"],
        inputs=["w"],
        outputs=["z"],
        dynamics=["-z**3 - z + w"],
        trim={"z": "free", "w": 2.0},
        baseline_poles=[-3.0],
        units={},
    )
    d["plant"].pop("parameters")
    d["uncertainty"] = {}
    d["simulation"] = {"t_final": 1.0, "x0": [1.0]}
    nl = design_from_config(config_from_dict(d)).nonlinear
    assert nl.x_trim[0] == pytest.approx(1.0, abs=1e-12)  # z^3 + z - 2 = (z - 1)(z^2 + z + 2)


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"dynamics": ["q"]}, r"plant.dynamics must give one expression per state \(2: theta, q\); got 1"),
        ({"dynamics": ["q", "-a*sin(thet)"]}, r"plant.dynamics\[1\]: unknown symbol 'thet'.*did you mean 'theta'\?"),
        ({"trim": {"theta": 0.3, "u": "free"}}, r"plant.trim misses the state 'q'"),
        (
            {"trim": {"theta": 0.3, "q": 0.0, "u": 0.0}},
            r"plant.trim is not an equilibrium: d\(q\)/dt = -0.59104 there \(plant.dynamics\[1\]\)",
        ),
        ({"outputs": ["theta", "q"]}, r"plant.outputs must give as many outputs as plant.inputs \(1: u\)"),
        ({"outputs": ["theta + u"]}, r"plant.outputs\[0\] = 'theta \+ u' uses the input 'u'"),
        ({"trim": {"theta": "free", "q": "free", "u": "free"}}, r"plant.trim leaves 3 values free"),
        (
            {"trim": {"theta": 3.0, "q": 0.0, "u": "free"}, "dynamics": ["q", "-a*theta + b*0*u"]},
            r"plant.trim: no equilibrium found for the free value u \(nlpsol; residual d\(q\)/dt = -6",
        ),
        ({"A_p": [[0.0, 1.0], [0.0, 0.0]]}, r"plant.A_p belongs to the matrix form"),
        ({"states": ["theta", "t"]}, r"plant.states: 't' is reserved"),
        ({"parameters": {"a": 1.0, "theta": 2.0}}, r"plant.parameters: 'theta' is also in plant.states"),
        ({"trim": {"theta": 0.3, "q": 0.0, "u": "fre"}}, r"plant.trim.u must be a number or \"free\"; got 'fre'"),
        ({"units": {"theta": "rad", "qq": "rad/s"}}, r"unknown key 'qq' in plant.units; did you mean 'q'\?"),
        (
            {"dynamics": ["q", "-a*sqrt(theta - 0.3) + b*u"]},
            r"the Jacobian dF/dx of the plant is not finite at the trim",
        ),
        (
            {"dynamics": ["q", "-a*sin(theta) + b*(u - 0.5)**2"], "trim": {"theta": 0.0, "q": 0.0, "u": 0.5}},
            r"plant.dynamics do not depend on the input 'u' at the trim \(dF/d\(u\) = 0 there\)",
        ),
        ({"outputs": ["q**2"]}, r"plant.outputs\[0\] = 'q\*\*2' does not depend on the states at the trim"),
        (
            {"trim": {"theta": 0.3, "q": 0.0, "u": "free"}, "dynamics": ["q", "-a*sin(theta) + b*log(u)"]},
            r"plant.trim: no equilibrium found for the free value u \(nlpsol; residual d\(q\)/dt = -?inf at u = 0\)",
        ),
    ],
)
def test_bad_nonlinear_plants_are_refused_naming_the_field(changes, message):
    """Refused by the parser (names, expressions, the trim table) or, for what needs the numbers (the trim solved,
    the Jacobians there), when the design is built -- as every command builds it."""
    from l1sym import ConfigError

    with pytest.raises(ConfigError, match=message):
        design_from_config(config_from_dict(pendulum(**changes)))


# -- the nonlinear truth in the simulator ----------------------------------------------------------------------


def _reference_run(cfg, k):
    """solve_ivp of F written in numpy, the controller's step held over each sample (its CasADi Function)."""
    controller = controller_from_config(cfg)
    model = controller.model
    nl = controller.design.nonlinear
    xs, us = nl.x_trim, nl.u_trim
    k_x, K_r, B_1, B_2 = model.k_x, model.K_r, model.B_1, model.B_2
    f1, f2, lam = 0.2, 0.05, 0.8
    Ts = cfg.controller.Ts
    x = np.asarray(cfg.simulation.x0, dtype=float)
    q = controller.initial_state(x - xs)
    X = []
    for i in range(k):
        t = i * Ts
        r = np.array([0.1 if t >= 1.0 - 1e-12 else 0.0])
        X.append(x.copy())
        q, u_a, _, _ = (np.asarray(v, dtype=float).ravel() for v in controller.step(q, x - xs, r))

        def rhs(_t, z, u_a=u_a, r=r):
            u = us - k_x @ (z - xs) + K_r @ r + lam * u_a
            return F_np(z, u[0]) + B_1[:, 0] * f1 + B_2[:, 0] * f2

        x = scipy.integrate.solve_ivp(rhs, (t, t + Ts), x, method="DOP853", rtol=1e-12, atol=1e-14).y[:, -1]
    return np.array(X)


@pytest.mark.parametrize("integrator", ["rk4", "cvodes"])
def test_nonlinear_simulation_equals_solve_ivp_with_the_step_held(integrator):
    cfg = config_from_dict(pendulum(trim={"theta": 0.3, "q": 0.0, "u": "free"}))
    cfg = cfg.replace(simulation={"t_final": 3.0, "integrator": integrator})
    res = simulate_config(cfg)
    assert res.info["integrator"] == integrator
    ref = _reference_run(cfg, res.t.size)
    np.testing.assert_allclose(res.x, ref, rtol=0, atol=1e-7)
    # y is the absolute output h(x); r is the command y* + r of the deviation the controller tracks
    np.testing.assert_allclose(res.y[:, 0], np.sin(ref[:, 0]) + 0.1 * ref[:, 1], atol=1e-7)
    y_trim = math.sin(0.3)
    np.testing.assert_allclose(res.r[:, 0], y_trim + np.where(res.t >= 1.0 - 1e-12, 0.1, 0.0), atol=1e-15)
    assert abs(res.y[-1, 0] - res.r[-1, 0]) < 2e-3  # the L1 loop tracks the command on the nonlinear plant


def test_the_plant_input_is_the_trim_input_plus_the_deviation_command():
    cfg = config_from_dict(pendulum())
    res = simulate_config(cfg.replace(simulation={"t_final": 0.5}))
    c = controller_from_config(cfg)
    nl = c.design.nonlinear
    u = nl.u_trim - (res.x - nl.x_trim) @ c.model.k_x.T + 0.8 * res.u_a  # r = 0 before t0
    np.testing.assert_allclose(res.u, u, rtol=0, atol=1e-12)


def test_a_divergence_is_dated_at_the_sample_where_the_state_leaves_the_bound():
    """The run before ``diverged_at_s`` stays within l1sym's bound and the sample at it does not (the time is the
    sample's, not the start of the chunk it falls in)."""
    from l1sym.tolerances import DIVERGED

    cfg = load_config(ROOT / "analysis" / "cases" / "wing_rock.toml")
    res = simulate_config(
        cfg.replace(simulation={"x0": np.array([0.8, 0.0]), "t_final": 300.0}, reference={"amplitude": 0.0}), "none"
    )
    assert res.diverged
    i = int(round(res.diverged_at_s / res.Ts))
    assert np.all(np.abs(res.x[:i]) <= DIVERGED) and not np.all(np.abs(res.x[i]) <= DIVERGED)
    assert i % 2000 != 0  # not a chunk boundary of the virtual machine's runner


# -- a linear plant written in the nonlinear form is the matrix form ------------------------------------------


def _as_nonlinear(text: str) -> dict:
    """The nmp case's A_p, B_1, C written as expressions in named states (repr keeps every digit)."""
    import tomllib

    d = tomllib.loads(text)
    p = d["plant"]
    A, B, C = np.array(p["A_p"]), np.array(p["B_1"]), np.array(p["C"])
    states, inputs = ["alpha", "q", "theta"], ["delta_e"]

    def lin(row, names):
        return " + ".join(f"({float(v)!r})*{s}" for v, s in zip(row, names))

    d["plant"] = {
        "states": states,
        "inputs": inputs,
        "outputs": [lin(C[0], states)],
        "dynamics": [lin(A[i], states) + " + " + lin(B[i], inputs) for i in range(3)],
        "trim": {s: 0.0 for s in states + inputs},
        "baseline_poles": p["baseline_poles"],
    }
    return d


def _numbers(
    a,
    b,
    path="",
    skip=("names", "units", "design_model", "trim", "operating_point", "analysis", "name", "consistency", "k_x_method"),
):
    """Every number of ``a`` equals the one of ``b`` to 1e-10 (relative to max(1, |b|)); strings too
    (``k_x_method`` names where the gain was placed: the test compares it apart)."""
    if isinstance(a, dict):
        assert set(a) - set(skip) == set(b) - set(skip), path
        for k in a:
            if k not in skip:
                _numbers(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, list):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            _numbers(x, y, f"{path}[{i}]")
    elif isinstance(a, float) and isinstance(b, float):
        assert abs(a - b) <= 1e-10 * max(1.0, abs(b)), (path, a, b)
    else:
        assert a == b or (isinstance(a, str) and path.endswith("evidence")), (path, a, b)


@pytest.fixture(scope="module")
def linear_pair():
    text = (ROOT / "analysis" / "cases" / "nmp_gamma.toml").read_text().replace("t_final = 10.0", "t_final = 3.0")
    text = text.replace("Ts = 1e-3", "Ts = 1e-2")  # the exact delay margins at 1e-3 s take 36 s here
    from l1sym import loads_config

    return loads_config(text), config_from_dict(_as_nonlinear(text))


def test_linear_plant_in_the_nonlinear_form_simulates_as_the_matrix_form(linear_pair):
    matrix, nonlinear = linear_pair
    np.testing.assert_allclose(design_from_config(nonlinear).nominal.A_p, matrix.plant.A_p, rtol=0, atol=0)
    a, b = simulate_config(matrix), simulate_config(nonlinear)
    assert a.info["integrator"] == b.info["integrator"] == "exact-zoh"
    for key in ("x", "y", "r", "u_a", "sigma_hat", "u"):
        np.testing.assert_allclose(getattr(b, key), getattr(a, key), rtol=0, atol=1e-10)


@pytest.mark.slow
def test_linear_plant_in_the_nonlinear_form_checks_and_margins_as_the_matrix_form(linear_pair):
    matrix, nonlinear = linear_pair
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ca_, cb = check_config(matrix).to_dict(), check_config(nonlinear).to_dict()
        ma, mb = (
            margins_config(matrix, ("matched", "original", "dcgain")).to_dict(),
            margins_config(nonlinear, ("matched", "original", "dcgain")).to_dict(),
        )
    assert cb["analysis"]["operating_point"] == "trim" and ca_["analysis"]["operating_point"] == "equilibrium"
    _numbers(ca_, cb)
    _numbers(ma, mb)
    for a, b in ((ca_, cb), (ma, mb)):  # the same placement, the nonlinear form's said to be on the trim's Jacobian
        method_a, method_b = _find(a, "k_x_method"), _find(b, "k_x_method")
        assert method_a == "pole placement on (A_p, B_1) (scipy.signal.place_poles)"
        assert method_b == "pole placement on the Jacobian (A_p, B_1) at the trim (scipy.signal.place_poles)"


def _find(doc, key):
    """The value of ``key`` anywhere in a JSON document (the first found, depth first)."""
    if isinstance(doc, dict):
        if key in doc:
            return doc[key]
        for v in doc.values():
            if (found := _find(v, key)) is not None:
                return found
    elif isinstance(doc, list):
        for v in doc:
            if (found := _find(v, key)) is not None:
                return found
    return None


@pytest.mark.slow
@pytest.mark.skipif(__import__("shutil").which("gcc") is None, reason="needs gcc")
def test_linear_plant_in_the_nonlinear_form_generates_the_same_c(linear_pair, tmp_path):
    from c_harness import CStep, c_steps, compile_shared

    from l1sym.codegen.generate import generate_config

    matrix, nonlinear = linear_pair
    run = simulate_config(matrix)
    out = []
    for name, cfg in (("m", matrix), ("n", nonlinear)):
        gen = generate_config(cfg, tmp_path / name, prefix=f"g{name}")
        c = controller_from_config(cfg)
        step = CStep(compile_shared(gen, tmp_path / name), gen.prefix, "double", 3, 1, c.n_q)
        out.append(c_steps(step, run.x, run.r, run.x[0]))
    for a, b in zip(*out):
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-10)
    np.testing.assert_allclose(out[0][0], run.u_a, rtol=0, atol=1e-9)  # and both reproduce the simulated u_a
    assert "DEVIATIONS x - x*" in (tmp_path / "n" / "gn.h").read_text()


# -- analyses at the trim, and the records ---------------------------------------------------------------------


@pytest.mark.slow
def test_check_and_margins_linearise_at_the_trim_and_record_it(tmp_path, capsys):
    path = tmp_path / "p.toml"
    path.write_text(to_toml(PENDULUM))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert main(["check", str(path), "--json", str(tmp_path / "c.json")]) == 0
        text = capsys.readouterr().out
        assert main(["margins", str(path), "--json", str(tmp_path / "m.json"), "--at-state", "0.4,0.1"]) == 0
        assert main(["simulate", str(path), "--json", str(tmp_path / "s.json")]) == 0
    assert "analysed: the true plant linearised at its trim (x*, u*)" in text
    assert "x* : theta = 0.3 rad, q = 0 rad/s" in text and "A_p  = [0 1;" in text
    c, m, s = (json.loads((tmp_path / f).read_text()) for f in ("c.json", "m.json", "s.json"))
    for rep in (c, m, s):
        assert rep["names"] == {"states": ["theta", "q"], "inputs": ["u"], "outputs": ["y1"]}
        assert rep["units"]["states"] == ["rad", "rad/s"] and rep["units"]["inputs"] == ["N m"]
        assert rep["trim"]["free"] == ["u"] and rep["trim"]["u"]["u"] == pytest.approx(A_ * math.tan(0.3) / B_)
        assert rep["design_model"]["A_p"][1][0] == pytest.approx(
            -A_ * math.cos(0.3) - A_ * math.tan(0.3) * math.sin(0.3)
        )
    assert c["laws"]["dcgain"]["operating_point"]["how"] == "trim"
    assert any("not part of [uncertainty]" in w for w in c["warnings"])  # the nonlinearity is not in f1, f2
    assert c["laws"]["dcgain"]["operating_point"]["x"] == [0.3, 0.0]
    assert m["laws"]["dcgain"]["operating_point"]["how"] == "given"
    assert m["analysis"]["operating_point"] == "given"


def test_the_loop_at_another_state_uses_that_states_jacobian():
    from l1sym.analysis.linearize import linearize_config

    cfg = config_from_dict(pendulum())
    at_trim = linearize_config(cfg, "dcgain", nominal=True)
    there = linearize_config(cfg, "dcgain", nominal=True, x=[0.8, 0.0])
    u = A_ * math.tan(0.3) / B_
    c = controller_from_config(cfg)
    u_there = u - c.model.k_x @ (np.array([0.8, 0.0]) - [0.3, 0.0])
    # dF2/dtheta at (0.8, 0) with u = u* - k_x dx (the baseline is part of the true plant)
    expected = -A_ * math.cos(0.8) - B_ * math.sin(0.8) * u_there[0] - B_ * math.cos(0.8) * c.model.k_x[0, 0]
    assert there.A_c[1, 0] == pytest.approx(expected, abs=1e-12)
    assert at_trim.A_c[1, 0] == pytest.approx(c.model.A_m[1, 0], abs=1e-12)


@pytest.mark.slow
def test_matrix_configs_take_names_and_units(tmp_path, capsys):
    from conftest import seed_dict

    d = seed_dict(
        plant={
            "state_names": ["rate", "angle"],
            "input_names": ["elevator"],
            "output_names": ["angle"],
            "units": {"angle": "rad", "rate": "rad/s", "elevator": "deg"},
        },
        simulation={"t_final": 2.5},
    )
    path = tmp_path / "c.toml"
    path.write_text(to_toml(d))
    assert main(["simulate", str(path), "--json", str(tmp_path / "s.json"), "--plot", str(tmp_path / "s.png")]) == 0
    out = capsys.readouterr().out
    assert "angle: final tracking error" in out and " rad," in out
    s = json.loads((tmp_path / "s.json").read_text())
    assert s["names"]["states"] == ["rate", "angle"] and s["units"]["outputs"] == ["rad"]
    assert "trim" not in s
    default = seed_dict(simulation={"t_final": 2.5})
    path.write_text(to_toml(default))
    assert main(["check", str(path), "--json", str(tmp_path / "c.json")]) == 0
    c = json.loads((tmp_path / "c.json").read_text())
    assert c["names"] == {"states": ["x1", "x2"], "inputs": ["u1"], "outputs": ["y1"]}
    assert c["units"]["states"] == [None, None] and c["units"]["t"] == "s"


@pytest.mark.slow
def test_plot_labels_carry_names_and_units(tmp_path):
    from l1sym.design.record import plant_record
    from l1sym.io import plots

    cfg = config_from_dict(pendulum())
    res = simulate_config(cfg.replace(simulation={"t_final": 0.3}))
    seen = {}
    original = plots.save_figure

    def capture(fig, path, **kw):
        seen["labels"] = [ax.get_ylabel() for ax in fig.axes]
        seen["x"] = fig.axes[-1].get_xlabel()
        seen["legend"] = [t.get_text() for t in fig.axes[2].get_legend().get_texts()]
        return original(fig, path, **kw)

    plots.save_figure = capture
    try:
        plots.plot_runs(
            [("dcgain", res)],
            tmp_path / "r.png",
            names=plant_record(cfg, design_from_config(cfg)),
            signals=("y", "u_a", "sigma_hat", "x"),
        )
    finally:
        plots.save_figure = original
    # sigma_hat's matched entries are in the input's unit (u_a cancels them), its unmatched ones along B_2
    assert seen["labels"] == ["output y1", "adaptive signal u_a [N m]", "estimate σ̂ (matched entries [N m])", "state x"]
    assert seen["legend"] == ["dcgain matched u", "dcgain unmatched 1"]
    assert seen["x"] == "t [s]"


# -- the sweep draws the parameters by name -----------------------------------------------------------------------


def test_sweep_draws_parameters_by_name_and_each_run_is_that_plant():
    cfg = config_from_dict(pendulum()).replace(simulation={"t_final": 2.0})
    spec = sweep_spec_from_dict(
        {
            "laws": ["dcgain"],
            "draws": 3,
            "seed": 2,
            "t_final": 2.0,
            "random": {"parameters": {"b": {"uniform": [1.0, 2.0]}, "d": {"choice": [0.0, 0.6]}}},
        }
    )
    res = run_sweep(cfg, spec, executor="serial", progress=False)
    assert res.info["theta"] == ["b", "d", "input_delay"]
    assert len({tuple(r["theta"]) for r in res.runs}) == 3
    for rec in res.runs:
        b, d, _ = rec["theta"]
        ref = _simulate_with_parameters(cfg, b, d)  # the design stays the nominal one; the truth has b, d
        assert rec["max_u_a"] == pytest.approx(np.max(np.abs(ref.u_a)), rel=1e-9)
        assert rec["final_error"] == pytest.approx(np.max(np.abs(ref.r[-1] - ref.y[-1])), rel=1e-7, abs=1e-12)
    nominal = _simulate_with_parameters(cfg, B_, D_)
    assert all(abs(r["max_u_a"] - np.max(np.abs(nominal.u_a))) > 1e-6 for r in res.runs)


def _simulate_with_parameters(cfg, b, d=None, x0=None, law=None):
    """The run of ``cfg``'s design against its plant with parameters b (and d) replaced, from ``x0``."""
    import dataclasses

    from l1sym.plant.signals import reference_function
    from l1sym.simulate.closed_loop import simulate_loop

    vary = ("b",) if d is None else ("b", "d")
    plant = true_plant_from_config(cfg, vary=vary)
    plant = dataclasses.replace(plant, theta0=np.array([b] if d is None else [b, d]))
    c = controller_from_config(cfg, law)
    k = int(round(cfg.simulation.t_final / cfg.controller.Ts)) + 1
    return simulate_loop(
        c, plant, reference_function(cfg.reference, 1), samples=k, x0=cfg.simulation.x0 if x0 is None else x0
    )


@pytest.mark.slow
def test_sweep_over_initial_states_runs_each_from_its_own_state():
    from l1sym.simulate.sweep import desired_response

    cfg = config_from_dict(pendulum()).replace(simulation={"t_final": 1.5})
    spec = sweep_spec_from_dict(
        {
            "laws": ["none", "dcgain"],
            "draws": 2,
            "seed": 3,
            "t_final": 1.5,
            "batch": 3,
            "random": {"parameters": {"b": {"uniform": [1.2, 1.8]}}},
            "x0": {"theta": [0.1, 0.6], "q": [0.0, -0.3]},
        }
    )
    res = run_sweep(cfg, spec, executor="serial", progress=False)
    assert len(res.runs) == 2 * 2 * 2 * 2
    assert sorted({tuple(r["x0"]) for r in res.runs}) == [(0.1, -0.3), (0.1, 0.0), (0.6, -0.3), (0.6, 0.0)]
    plant = true_plant_from_config(cfg)
    for rec in res.runs[::3]:
        ref = _simulate_with_parameters(cfg, rec["theta"][0], x0=np.array(rec["x0"]), law=rec["law"])
        y_M = desired_response(plant, ref.r - plant.trim_output, ref.Ts, np.array(rec["x0"]))
        assert rec["max_u_a"] == pytest.approx(np.max(np.abs(ref.u_a)), rel=1e-9, abs=1e-15)
        assert rec["peak_deviation"] == pytest.approx(np.max(np.abs(ref.y - y_M)), rel=1e-9)
        assert rec["final_error"] == pytest.approx(np.max(np.abs(ref.r[-1] - ref.y[-1])), rel=1e-7)
    with pytest.raises(
        __import__("l1sym").ConfigError,
        match=r"x0.thta: not a state of the plant \(theta, q\); "
        r"did you mean 'theta'\?",
    ):
        run_sweep(
            cfg,
            sweep_spec_from_dict({"laws": ["none"], "t_final": 0.1, "x0": {"thta": [0.1]}}),
            executor="serial",
            progress=False,
        )


@pytest.mark.parametrize(
    "spec, message",
    [
        (
            {"random": {"parameters": {"bb": {"uniform": [1.0, 2.0]}}}},
            r"random.parameters.bb: not a parameter .*did you mean 'b'",
        ),
        ({"random": {"A_m": {"uniform": [0.9, 1.1]}}}, r"random.A_m draws factors on the entries of A_m"),
    ],
)
def test_sweep_refuses_what_a_nonlinear_plant_does_not_have(spec, message):
    from l1sym import ConfigError

    cfg = config_from_dict(pendulum())
    with pytest.raises(ConfigError, match=message):
        run_sweep(
            cfg,
            sweep_spec_from_dict({"laws": ["dcgain"], "draws": 2, "t_final": 0.2, **spec}),
            executor="serial",
            progress=False,
        )


def _study():
    import importlib.util

    spec = importlib.util.spec_from_file_location("wing_rock_study", ROOT / "analysis" / "wing_rock.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow
def test_wing_rock_limit_cycle_and_the_baselines_bank_limit():
    """The unforced limit cycle against the source notes' own scipy run (|phi| = 0.6076 rad, period 56.137 t-bar,
    /work/notes/lit/wing_rock.md section 5), and the baseline's steady bank angle against the closed form: at p = 0
    the baseline alone settles where omega_n^2 (phi - r) = th5 phi^3, and has no such point beyond r_max."""
    study = _study()
    cfg = load_config(ROOT / "analysis" / "cases" / "wing_rock.toml")
    op = study.unforced(cfg)
    assert op["amplitude"] == pytest.approx(0.6076, abs=1e-4) and op["period"] == pytest.approx(56.137, abs=0.01)
    phi_m, r_max = study._r_max(cfg)
    th5, wn2 = cfg.plant.nonlinear.parameters["th5"], 0.01
    assert r_max == pytest.approx(2 / 3 * math.sqrt(wn2 / (3 * th5)), rel=1e-6)
    r = 0.2
    root = min(z.real for z in np.roots([-th5 / wn2, 0.0, 1.0, -r]) if abs(z.imag) < 1e-12 and z.real > 0)
    held = simulate_config(cfg.replace(reference={"amplitude": r}, simulation={"t_final": 600.0}), "none")
    assert held.y[-1, 0] == pytest.approx(root, abs=1e-6)
    lost = simulate_config(cfg.replace(reference={"amplitude": 1.05 * r_max}, simulation={"t_final": 600.0}), "none")
    assert lost.diverged
    kept = simulate_config(cfg.replace(reference={"amplitude": 1.05 * r_max}, simulation={"t_final": 600.0}), "dcgain")
    assert not kept.diverged and kept.y[-1, 0] == pytest.approx(1.05 * r_max, abs=1e-5)


def test_wing_rock_case_loads_and_its_trim_is_the_origin():
    cfg = load_config(ROOT / "analysis" / "cases" / "wing_rock.toml")
    design = design_from_config(cfg)
    nl = design.nonlinear
    assert cfg.plant.nonlinear.free == nl.trim.free == ("delta_a",)
    assert np.all(nl.x_trim == 0.0) and nl.u_trim[0] == pytest.approx(0.0, abs=1e-15)
    p = cfg.plant.nonlinear.parameters
    np.testing.assert_allclose(design.nominal.A_p, [[0.0, 1.0], [p["th1"], p["th2"]]], atol=1e-15)


@pytest.mark.slow
def test_every_command_takes_the_nonlinear_form(tmp_path, capsys):
    text = (ROOT / "analysis" / "cases" / "wing_rock.toml").read_text().replace("t_final = 300.0", "t_final = 5.0")
    path = tmp_path / "wr.toml"
    path.write_text(text)
    (tmp_path / "spec.toml").write_text(
        'laws = ["none", "dcgain"]\ndraws = 3\nt_final = 2.0\n[random]\n'
        "input_gain = {uniform = [0.8, 1.2]}\n[random.parameters]\n"
        "L_delta = {uniform = [0.5, 1.5]}\n[x0]\nphi = [0.1, 0.5]\n"
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for argv in (
            ["simulate", str(path), "--json", str(tmp_path / "s.json"), "--plot", str(tmp_path / "s.png")],
            ["check", str(path), "--json", str(tmp_path / "c.json"), "--plot", str(tmp_path / "c.png")],
            ["margins", str(path), "--json", str(tmp_path / "m.json"), "--plot", str(tmp_path / "m.png")],
            [
                "sweep",
                str(path),
                "--spec",
                str(tmp_path / "spec.toml"),
                "--executor",
                "serial",
                "--quiet",
                "--json",
                str(tmp_path / "w.json"),
            ],
            ["codegen", str(path), "--out", str(tmp_path / "gen"), "--force"],
        ):
            assert main(argv) == 0, (argv, capsys.readouterr().err)
    w = json.loads((tmp_path / "w.json").read_text())
    assert w["info"]["theta"] == ["input_gain[0,0]", "L_delta", "input_delay"] and len(w["runs"]) == 2 * 3 * 2
    assert w["names"]["states"] == ["phi", "p"] and w["trim"]["free"] == ["delta_a"]
    assert "x* = [phi = 0, p = 0]" in (tmp_path / "gen" / "l1.h").read_text()
