"""The generated C in the loop (``simulate --sil``, ``sweep --sil``; issue 24).

The reference is the Python-controller run of the same config (the step Function in CasADi, or the affine
kernel of the whole loop): the C's rows must equal it to 1e-9 of each array's peak in double, and to a
measured bound in float.  The 747 altitude loop with the dcgain law has a controller that is unstable by
itself (a pole at s = +6.2): there an open-loop replay of the C on the simulator's rows diverges, the closed loop
does not -- which is why the claim is made in the closed loop.
"""

import json
import subprocess
import sys
import warnings
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from cases import pendulum
from conftest import MIMO
from test_baselines import integral_case

from l1sym.api import Design
from l1sym.codegen.sil import host_step, sil_source
from l1sym.config import config_from_dict, default_config, load_config
from l1sym.simulate.external import ExternalRunner
from l1sym.simulate.loop import loop_function

ROOT = Path(__file__).resolve().parents[1]
CASES = ROOT / "analysis" / "cases"
ROWS = ("x", "y", "u_a", "sigma_hat", "u")
#: The stated bounds (docs/cli.rst, README): double, every row array, relative to its peak ...
DOUBLE_BOUND = 1e-9
#: ... float, y relative to its peak: 1.1e-5 measured on the LTI cases, 5.0e-4 on the scheduled glider
FLOAT_Y_LTI, FLOAT_Y_ANY = 3e-5, 1e-3


def relative(a, b) -> dict[str, float]:
    """max |a - b| / max |a| per row array of two runs."""
    return {k: float(np.max(np.abs(getattr(a, k) - getattr(b, k))) / np.max(np.abs(getattr(a, k)))) for k in ROWS}


@pytest.fixture(scope="module")
def b747():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # its sampling warning
        return Design.from_config(load_config(CASES / "b747_altitude.toml"))


def test_sil_source_is_the_generated_header_and_source_in_one_unit(seed):
    controller = Design.from_config(seed).controller()
    text = sil_source(controller)
    assert '#include "l1sil.h"' not in text
    assert text.count("int l1sil_step_command(") == 2  # the header's prototype, then the definition
    assert "l1sil_casadi_step" in text


@pytest.mark.xdist_group("sil-b747")
def test_sil_double_equals_the_python_run_where_the_controller_alone_is_unstable(b747):
    controller = b747.controller()
    # the controller alone, q+ = A q + B [x; r]: A = d q_next / d q of the step, at any point (it is linear)
    f = controller.step
    q, x, r = (ca.SX.sym(name, f.size1_in(i)) for i, name in enumerate(("q", "x", "r")))
    A = np.array(ca.Function("A", [q, x, r], [ca.jacobian(f(q, x, r)[0], q)])(0, 0, 0))
    s = np.log(np.abs(np.linalg.eigvals(A))) / controller.Ts
    assert s.max() > 6.0, "the 747 case is here for its controller's unstable pole (s = +6.2)"
    py = b747.simulate()
    c = b747.simulate(sil="double")
    assert c.info["controller"] == "c" and c.info["controller_real"] == "double" and py.info["controller"] == "python"
    assert c.info["controller_faults"] == 0 and not c.diverged
    rel = relative(py, c)
    assert max(rel.values()) < DOUBLE_BOUND, rel
    # the same C replayed open loop on the simulator's own rows: nothing corrects its state, and it diverges
    step = host_step(controller)
    step.init(0, py.x[0])
    ua = np.array([step.step(0, x, r)[0][0] for x, r in zip(py.x, py.r)])
    assert np.max(np.abs(ua - py.u_a[:, 0])) > 1e3 * np.max(np.abs(py.u_a))


@pytest.mark.slow
def test_sil_float_is_the_float_c_within_its_bound(seed, b747):
    for d in (Design.from_config(seed), b747):
        py, c = d.simulate(), d.simulate(sil="float")
        rel = relative(py, c)
        assert c.info["controller_real"] == "float"
        assert rel["y"] > 1e-8  # float arithmetic, not the double step
        assert rel["y"] < FLOAT_Y_LTI and rel["x"] < FLOAT_Y_LTI and rel["u"] < FLOAT_Y_LTI, rel


@pytest.mark.slow
@pytest.mark.parametrize("form", ["mimo", "digital", "scheduled", "nonlinear", "integral"])
def test_sil_every_config_form(form):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        d = Design.from_config(
            {
                "mimo": lambda: config_from_dict(MIMO),
                "digital": lambda: load_config(CASES / "seed_digital.toml"),
                "scheduled": lambda: load_config(CASES / "glider_descent.toml"),
                "nonlinear": lambda: config_from_dict(pendulum()),
                "integral": lambda: config_from_dict(integral_case()),
            }[form]()
        )
        t_final = min(d.config.simulation.t_final, 10.0)
        py = d.simulate(t_final=t_final)
        double, single = d.simulate(t_final=t_final, sil="double"), d.simulate(t_final=t_final, sil="float")
    rel = relative(py, double)
    assert max(rel.values()) < DOUBLE_BOUND, rel
    assert relative(py, single)["y"] < (FLOAT_Y_ANY if form == "scheduled" else FLOAT_Y_LTI)


def test_sweep_sil_equals_the_python_sweep():
    d = Design.from_config(default_config())
    spec = {"laws": ["dcgain", "matched"], "draws": 3, "t_final": 1.0, "random": {"f1": {"uniform": [0.0, 0.1]}}}
    py, c = d.sweep(spec), d.sweep(spec, sil="double")
    assert c.info["controller"] == "c" and py.info["controller"] == "python" and c.info["controller_faults"] == 0
    for a, b in zip(py.runs, c.runs):
        assert a["theta"] == b["theta"] and a["law"] == b["law"]
        for key in ("peak_deviation", "iae_deviation", "final_error", "max_u_a"):
            assert b[key] == pytest.approx(a[key], rel=DOUBLE_BOUND, abs=0), key
        # the per-run verdicts of the law's own loop (the C steps the same law): judged, and the Python sweep's
        assert b["stable"] is a["stable"] is True and b["spectral_radius"] == pytest.approx(a["spectral_radius"])


class FaultyStep:
    """A step that reports a fault at every sample from ``start`` on (u_a = 0, as the C API does)."""

    def __init__(self, n, m, start):
        self.n, self.m, self.start, self.k = n, m, start, 0

    def init(self, b, x0):
        return 0

    def step(self, b, x, r, p=None):
        self.k += 1
        return np.zeros(2 * self.m + self.n), int(self.k > self.start)


def test_external_runner_counts_faults_but_not_in_the_padding(seed):
    d = Design.from_config(seed)
    controller = d.controller()
    from l1sym.plant.true_plant import true_plant_from_config

    plant = true_plant_from_config(d.config)
    loop, _ = loop_function(controller, plant, external=True)
    run = ExternalRunner(loop, FaultyStep(plant.n, plant.m, 7), plant.trim, None, chunk=8, samples=10)
    z = np.zeros(loop.size1_in(0))
    t, r = np.arange(8.0).reshape(1, -1) * controller.Ts, np.zeros((1, 8))
    z, rows = run(z, t, r)
    z, rows = run(z, t + 8 * controller.Ts, r)  # samples 8 .. 15: only 8 and 9 are in the run
    assert run.faults == 3 and run.first_fault == (0, 7)
    assert rows.shape == (1, 8, loop.size1_out(1))


@pytest.mark.slow
def test_cli_simulate_sil_json_and_refusals(tmp_path):
    def cli(*args):
        return subprocess.run(
            [sys.executable, "-m", "l1sym.cli", *args], capture_output=True, text=True, cwd=tmp_path, timeout=300
        )

    proc = cli("simulate", "--sil", "--json", "run.json")
    assert proc.returncode == 0, proc.stderr
    assert "the generated C in the loop (double)" in proc.stdout
    info = json.loads((tmp_path / "run.json").read_text())["info"]
    assert info["controller"] == "c" and info["controller_real"] == "double" and info["backend"] == "external"
    for args in (("simulate", "--real", "float"), ("simulate", "--sil", "--real", "half")):
        proc = cli(*args)
        assert proc.returncode == 2 and proc.stdout == "" and proc.stderr.count("\n") in (1, 3), proc.stderr
    (tmp_path / "spec.toml").write_text(
        'laws = ["dcgain"]\ndraws = 2\nt_final = 0.5\n[random]\nf1 = {uniform = [0, 0.1]}\n'
    )
    proc = cli(
        "sweep",
        "--spec",
        "spec.toml",
        "--sil",
        "--real",
        "float",
        "--executor",
        "serial",
        "--quiet",
        "--json",
        "s.json",
    )
    assert proc.returncode == 0, proc.stderr
    assert json.loads((tmp_path / "s.json").read_text())["info"]["controller_real"] == "float"


@pytest.mark.xdist_group("sil-b747")
def test_sil_diverges_where_the_python_run_does_and_counts_no_fault_after(b747):
    """The original law on the 747 loop is unstable (H1 has a zero at s = +5.6): both runs leave the bound at
    the same sample, and the C's faults (inputs beyond L1_INPUT_MAX) come after it, so none is reported."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        py, c = b747.simulate("original"), b747.simulate("original", sil="double")
    assert py.diverged and c.diverged_at_s == py.diverged_at_s
    assert c.info["controller_faults"] == 0 and c.info["first_fault_s"] is None
    ok = py.result.valid()
    np.testing.assert_allclose(c.y[ok], py.y[ok], rtol=0, atol=1e-6 * np.max(np.abs(py.y[ok])))
