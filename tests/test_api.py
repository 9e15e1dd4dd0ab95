"""The Python front door, l1sym.Design: every config form, python-control plants, and the same documents as the
command line's --json (the same functions behind both, so the comparison is exact).

Independent checks: the placed baseline's eigenvalues against the requested poles (numpy), the gain margin of
a from_statespace design against closed-loop eigenvalues (python-control's feedback), the API's run against
the command's JSON file, and the C step against the API's rows (docs/c_api.rst, 1e-9).
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import warnings

import control as ct
import numpy as np
import pytest
from cases import to_toml
from conftest import seed_dict

import l1sym
from l1sym import CheckReport, Design, L1symError, MarginsReport, SimulationRun
from l1sym.cli import main
from l1sym.io.text import format_check, format_margins

#: A double integrator with damping (x = [pos, vel], u = force); placed poles -2, -3 give k_x = [3, 2.25]
#: by hand: A_p - B k = [[0, 1], [-2 k1, -0.5 - 2 k2]], char. poly s^2 + (0.5 + 2 k2) s + 2 k1 = s^2 + 5 s + 6.
A_P = [[0.0, 1.0], [0.0, -0.5]]
B_P = [[0.0], [2.0]]
C_P = [[1.0, 0.0]]


def _short(**tables):
    return seed_dict(simulation={"t_final": 3.0}, **tables)


@pytest.fixture(autouse=True)
def _no_warnings_noise():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", l1sym.SamplingWarning)
        yield


def test_every_config_form_gives_one_design(tmp_path):
    d = _short()
    path = tmp_path / "seed.toml"
    path.write_text(to_toml(d))
    designs = [
        Design.from_config(d),
        Design.from_config(path),
        Design.from_config(str(path)),
        Design.from_config(l1sym.load_config(path)),
    ]
    runs = [x.simulate() for x in designs]
    for r in runs[1:]:
        np.testing.assert_array_equal(r.y, runs[0].y)
        np.testing.assert_array_equal(r.u_a, runs[0].u_a)
    assert Design.from_config(d, law="original").law == "original"


def test_a_config_given_as_A_p_has_its_design_model():
    """issue 18: the README example failed for A_p configs (cfg.plant.A_m is None); Design.model is filled."""
    doc = _short()
    doc["plant"] = {"A_p": A_P, "B_1": B_P, "C": C_P, "baseline_poles": [-2.0, -3.0]}
    d = Design.from_config(doc)
    assert d.config.plant.A_m is None
    np.testing.assert_allclose(d.model.k_x, [[3.0, 2.25]], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(np.sort(np.linalg.eigvals(d.model.A_m).real), [-3.0, -2.0], rtol=0, atol=1e-12)
    assert l1sym.transmission_zeros(d.model.A_m, d.model.B_1, d.model.C).size == 0


@pytest.mark.slow
def test_from_statespace_is_the_config_with_the_same_values():
    G = ct.ss(A_P, B_P, C_P, 0.0)
    a = Design.from_statespace(
        G,
        baseline_poles=[-2.0, -3.0],
        Ts=1e-3,
        law="dcgain",
        omega_matched=40.0,
        omega_unmatched=40.0,
        uncertainty={"f1": 0.05},
        simulation={"t_final": 2.0},
    )
    b = Design.from_config(
        {
            "name": "statespace",
            "plant": {"A_p": A_P, "B_1": B_P, "C": C_P, "baseline_poles": [-2.0, -3.0]},
            "controller": {"law": "dcgain", "Ts": 1e-3, "omega_matched": 40.0, "omega_unmatched": 40.0},
            "uncertainty": {"f1": 0.05},
            "simulation": {"t_final": 2.0},
        }
    )
    ra, rb = a.simulate(), b.simulate()
    np.testing.assert_array_equal(ra.x, rb.x)
    ma, mb = a.margins(["dcgain"]), b.margins(["dcgain"])
    assert ma.laws["dcgain"].gain_margin == mb.laws["dcgain"].gain_margin
    # arrays and a tuple are the same plant; complex poles given as complex numbers
    c = Design.from_statespace((np.array(A_P), np.array(B_P), np.array(C_P)), baseline_poles=[-2.0, -3.0], Ts=1e-3)
    np.testing.assert_allclose(c.model.A_m, a.model.A_m, rtol=0, atol=1e-12)
    z = Design.from_statespace(G, baseline_poles=np.array([-2 + 1j, -2 - 1j]), Ts=1e-3)
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(z.model.A_m)), [-2 - 1j, -2 + 1j], atol=1e-12)


def test_without_baseline_poles_the_system_is_A_m():
    A_m = [[-10.0, -50.0], [1.0, 0.0]]
    d = Design.from_statespace(ct.ss(A_m, [[2000.0], [0.0]], [[0.0, 1.0]], 0), Ts=1e-3)
    np.testing.assert_array_equal(d.model.A_m, A_m)
    np.testing.assert_allclose(d.model.K_r, [[0.025]], rtol=1e-12)  # SPEC §1: the seed's K_r


@pytest.mark.slow
def test_statespace_labels_become_the_names_in_every_json():
    G = ct.ss(A_P, B_P, C_P, 0.0, states=["pos", "vel"], inputs=["force"], outputs=["pos_m"])
    d = Design.from_statespace(
        G, baseline_poles=[-2.0, -3.0], Ts=2e-3, units={"pos": "m", "force": "N"}, simulation={"t_final": 1.0}
    )
    run = d.simulate()
    assert run["names"] == {"states": ["pos", "vel"], "inputs": ["force"], "outputs": ["pos_m"]}
    assert run["units"]["states"] == ["m", None]
    assert d.check(["dcgain"])["names"] == run["names"]
    assert d.margins(["dcgain"]).names == run["names"]
    # python-control's default labels (x[0], u[0], y[0]) are not taken as names
    plain = Design.from_statespace(ct.ss(A_P, B_P, C_P, 0.0), baseline_poles=[-2.0, -3.0], Ts=2e-3)
    assert plain.config.plant.state_names is None


def test_simulate_is_the_commands_json(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "c.toml").write_text(to_toml(_short()))
    assert main(["simulate", "c.toml", "--json", "cli.json"]) == 0
    cli_text = capsys.readouterr().out
    run = Design.from_config(tmp_path / "c.toml").simulate()
    assert isinstance(run, SimulationRun)
    cli = json.loads((tmp_path / "cli.json").read_text())
    assert run.keys() == list(cli)
    for key in ("t", "y", "r", "u_a", "sigma_hat", "x", "u"):
        np.testing.assert_allclose(run[key], np.asarray(cli[key]).reshape(run[key].shape), rtol=0, atol=0)
        assert run[key] is getattr(run, key)
    assert run["metrics"] == cli["metrics"]
    assert {k: run[k] for k in ("name", "law", "Ts", "names", "units")} == {
        k: cli[k] for k in ("name", "law", "Ts", "names", "units")
    }
    run.to_json(tmp_path / "api.json")
    api = json.loads((tmp_path / "api.json").read_text())
    api.pop("info"), cli.pop("info")
    assert api == cli

    # the summary is the command's, but for the first line's cache use and wall time (and the "wrote" lines)
    def strip(text):
        lines = [line for line in text.strip().splitlines() if not line.startswith("  wrote ")]
        return [lines[0].split(" (")[0]] + lines[1:]

    assert strip(run.summary()) == strip(cli_text)
    with pytest.raises(KeyError, match="is not a key of l1sym simulate --json"):
        run["ua"]


@pytest.mark.slow
def test_check_and_margins_are_the_commands_json(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "c.toml").write_text(to_toml(_short()))
    d = Design.from_config("c.toml")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert main(["check", "c.toml", "--json", "check.json"]) == 0
        assert main(["margins", "c.toml", "--json", "margins.json", "--break", "output"]) == 0
        report = d.check()
        margins = d.margins(break_="output")
    capsys.readouterr()
    assert isinstance(report, CheckReport) and not isinstance(report, dict)
    assert isinstance(margins, MarginsReport) and margins.loop_break == "output"
    from l1sym.io.files import jsonable

    assert jsonable(report.to_dict()) == json.loads((tmp_path / "check.json").read_text())
    assert dict(report) == report.to_dict()  # read by key, it is the JSON document
    assert jsonable(margins.to_dict()) == json.loads((tmp_path / "margins.json").read_text())
    assert report.summary() == format_check(report.to_dict()) and margins.summary() == format_margins(margins.to_dict())
    margins.to_json(tmp_path / "m2.json")
    assert json.loads((tmp_path / "m2.json").read_text()) == json.loads((tmp_path / "margins.json").read_text())


@pytest.mark.slow
def test_the_loop_is_a_statespace_whose_margin_the_eigenvalues_confirm():
    d = Design.from_statespace(
        ct.ss(A_P, B_P, C_P, 0.0),
        baseline_poles=[-2.0, -3.0],
        Ts=2e-3,
        law="dcgain",
        omega_matched=30.0,
        omega_unmatched=30.0,
    )
    L = d.loop()
    assert isinstance(L, ct.StateSpace) and L.dt == 2e-3
    gm = d.margins(["dcgain"]).laws["dcgain"].gain_margin
    assert gm == pytest.approx(l1sym.allmargin(L).gain_margin, rel=1e-12)
    rho = [max(abs(ct.feedback(g * L, 1).poles())) for g in (0.99 * gm, 1.01 * gm)]
    assert rho[0] < 1.0 < rho[1], rho
    T = d.closed_loop()
    assert T.noutputs == 1 + 1 + 2 and max(abs(T.poles())) < 1.0


def test_simulate_is_the_package_and_simulate_loop_the_function():
    """One name per thing: ``l1sym.simulate`` is the plain subpackage, its single run ``l1sym.simulate_loop``."""
    import types

    import l1sym.simulate.sweep as sweep_module
    from l1sym import simulate, simulate_loop

    assert isinstance(simulate, types.ModuleType) and simulate is l1sym.simulate
    assert l1sym.simulate.sweep is sweep_module
    assert simulate_loop is l1sym.simulate.closed_loop.simulate_loop
    cfg = l1sym.loads_config(to_toml(_short()))
    ctrl = l1sym.controller_from_config(cfg)
    plant = l1sym.true_plant_from_config(cfg)
    r = np.ones((500, 1))
    a = simulate_loop(ctrl, plant, r)
    b = l1sym.simulate_config(cfg.replace(simulation={"t_final": 499 * cfg.controller.Ts}, reference={"t0": 0.0}))
    np.testing.assert_array_equal(a.u_a, b.u_a)


@pytest.mark.slow
def test_the_spellings_earlier_releases_documented_still_run_with_a_deprecation():
    """``l1sym.simulate(...)`` (the package called) and ``l1sym.simulate.closed_loop.simulate`` were documented
    before ``simulate_loop``: both still give the same run, each with a DeprecationWarning naming the new name."""
    import l1sym.simulate.closed_loop as closed_loop

    cfg = l1sym.loads_config(to_toml(_short()))
    ctrl = l1sym.controller_from_config(cfg)
    plant = l1sym.true_plant_from_config(cfg)
    r = np.ones((50, 1))
    reference = l1sym.simulate_loop(ctrl, plant, r)
    with pytest.warns(DeprecationWarning, match="simulate_loop"):
        called = l1sym.simulate(ctrl, plant, r)
    with pytest.warns(DeprecationWarning, match="simulate_loop"):
        old = closed_loop.simulate
    assert old is l1sym.simulate_loop
    np.testing.assert_array_equal(called.u_a, reference.u_a)
    with pytest.raises(AttributeError, match="no attribute 'simulat'"):
        _ = closed_loop.simulat


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler on PATH")
def test_codegen_writes_the_step_that_reproduces_the_rows(tmp_path):
    d = Design.from_statespace(
        ct.ss(A_P, B_P, C_P, 0.0),
        baseline_poles=[-2.0, -3.0],
        Ts=2e-3,
        uncertainty={"f1": 0.1},
        reference={"t0": 0.2},
        simulation={"t_final": 1.0},
    )
    run = d.simulate()
    code = d.codegen(tmp_path / "c", prefix="ctl")
    assert (code.source.name, code.header.name) == ("ctl.c", "ctl.h") and code.source.is_file()
    subprocess.run(["make", "-s", "ctl_example"], cwd=tmp_path / "c", check=True, capture_output=True)
    rows = "\n".join(" ".join(f"{v:.17g}" for v in row) for row in np.hstack([run.x, run.r]))
    out = subprocess.run(
        [str(tmp_path / "c" / "ctl_example")], input=rows, capture_output=True, text=True, check=True
    ).stdout
    np.testing.assert_allclose(np.loadtxt(out.splitlines()).reshape(run.u_a.shape), run.u_a, rtol=0, atol=1e-9)


def test_sweep_is_the_commands_sweep(tmp_path):
    from l1sym.config import load_sweep_spec
    from l1sym.simulate.sweep import run_sweep

    spec = {"laws": ["dcgain"], "draws": 3, "seed": 4, "t_final": 0.3, "random": {"f1": {"uniform": [-0.1, 0.1]}}}
    d = Design.from_config(_short())
    result = d.sweep(spec)
    (tmp_path / "s.toml").write_text(
        'laws = ["dcgain"]\ndraws = 3\nseed = 4\nt_final = 0.3\n[random]\nf1 = {uniform = [-0.1, 0.1]}\n'
    )
    direct = run_sweep(d.config, load_sweep_spec(tmp_path / "s.toml", default_law="dcgain"), executor="serial")
    assert result.info["runs"] == 3 and result.runs == direct.runs


def test_every_error_is_an_l1sym_error():
    """Wrong types and values through each method: L1symError subclasses naming the argument (the catalogue of
    these is API_CASES in tests/test_boundary.py); a sample here for each base class."""
    d = Design.from_config(_short())
    for call, cls in [
        (lambda: d.simulate(law=3), l1sym.ConfigError),
        (lambda: d.margins(laws=[]), TypeError),
        (lambda: d.check(x=[1.0]), l1sym.DimensionError),
        (lambda: Design(None), TypeError),
    ]:
        with pytest.raises(L1symError) as info:
            call()
        assert isinstance(info.value, cls)


#: Junk for every argument here: always refused.
JUNK = [3 + 2j, [], object(), float("nan"), [1.0, 2.0, 3.0], np.ones((2, 2))]
#: Values that mean something for some arguments (a default, a flag, a path or a name, a time, a spec of defaults):
#: each either works or is refused.
MAYBE = [None, "x", {}, -1, True]
#: What each method returns (docs/api.rst).
RESULTS = {
    "simulate": "SimulationRun",
    "check": "CheckReport",
    "margins": "MarginsReport",
    "codegen": "GeneratedCode",
    "loops": "LinearLoops",
    "sweep": "SweepResult",
    "with_law": "Design",
}


#: (method, argument) pairs the junk goes into; check, margins and codegen run their whole analysis (or the C
#: generator) for each value accepted, so those pairs are slow.
JUNK_ARGUMENTS = [
    ("simulate", "law"),
    ("simulate", "t_final"),
    ("simulate", "decimate"),
    ("simulate", "x0"),
    ("simulate", "integrator"),
    ("simulate", "backend"),
    ("check", "laws"),
    ("check", "at"),
    ("check", "nominal"),
    ("check", "t"),
    ("check", "x"),
    ("margins", "laws"),
    ("margins", "break_"),
    ("margins", "verify"),
    ("margins", "x"),
    ("codegen", "out_dir"),
    ("codegen", "prefix"),
    ("codegen", "real"),
    ("codegen", "form"),
    ("codegen", "target"),
    ("loops", "law"),
    ("sweep", "spec"),
    ("with_law", "law"),
]


@pytest.mark.parametrize(
    "method, argument",
    [
        pytest.param(method, argument, marks=pytest.mark.slow)
        if method in ("check", "margins", "codegen")
        else (method, argument)
        for method, argument in JUNK_ARGUMENTS
    ],
)
def test_junk_in_any_argument_is_an_l1sym_error_or_a_result(method, argument, tmp_path, monkeypatch):
    """The adversary: every junk value in every argument is refused with an L1symError naming the argument -- never
    a bare TypeError, ValueError, AttributeError or KeyError from inside; a value that can mean something either
    gives the method's result or is refused the same way."""
    monkeypatch.chdir(tmp_path)
    d = Design.from_config(seed_dict(simulation={"t_final": 0.3}))
    named = re.compile(rf"(?<!\w){re.escape(argument)}(?!\w)")
    for value in JUNK + MAYBE:
        if method == "codegen":
            kwargs = {"out_dir": tmp_path / "c", argument: value} if argument != "out_dir" else {"out_dir": value}
            call = lambda: d.codegen(**kwargs)  # noqa: B023, E731
        elif argument in ("law", "laws", "spec", "out_dir") and method in (
            "simulate",
            "check",
            "margins",
            "loops",
            "sweep",
            "with_law",
        ):
            call = lambda: getattr(d, method)(value)  # noqa: B023, E731
        else:
            call = lambda: getattr(d, method)(**{argument: value})  # noqa: B023, E731
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                result = call()
        except L1symError as exc:
            assert named.search(str(exc)), f"{method}({argument}={value!r}): {exc}"
            continue
        assert not any(value is junk for junk in JUNK), f"{method}({argument}={value!r}) accepted"
        assert type(result).__name__ == RESULTS[method], (method, argument, value, type(result))
