"""The controller as an FMI 2.0 co-simulation FMU (l1sym.codegen.fmu), checked with FMPy, the standard Python FMI
tool: its validation of the model description, its simulate_fmu, its FMU2Slave instance in a closed loop whose
plant is stepped here, and its CMake build of the FMU's sources."""

import hashlib
import re
import shutil
import zipfile
from pathlib import Path
from xml.etree import ElementTree

import numpy as np
import pytest
import scipy.integrate
from c_harness import GCC, CStep, closed_loop, compile_shared

import l1sym
from l1sym import controller_from_config, load_config, simulate_config
from l1sym.cli import main
from l1sym.codegen.generate import config_hash, generate_config
from l1sym.design.build import design_from_config
from l1sym.design.record import plant_record
from l1sym.plant.true_plant import true_plant_from_config

fmpy = pytest.importorskip("fmpy", reason="FMPy is not installed (pip install fmpy; it is in the test extra)")
from fmpy import read_model_description, simulate_fmu  # noqa: E402
from fmpy.fmi1 import FMICallException, calloc, free  # noqa: E402
from fmpy.fmi2 import (  # noqa: E402
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from fmpy.validation import validate_fmu  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CASES = ROOT / "analysis" / "cases"
#: gcc needed; and every test on one pytest-xdist worker (--dist loadgroup), where the module's FMUs are built once
pytestmark = [pytest.mark.skipif(GCC is None, reason="needs gcc"), pytest.mark.xdist_group("fmu")]


def case(name):
    return l1sym.default_config() if name == "seed" else load_config(CASES / f"{name}.toml")


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    """One FMU per case, generated once: ``name -> (config, GeneratedCode)``."""
    made = {}

    def get(name, **kwargs):
        key = (name, tuple(sorted(kwargs.items())))
        if key not in made:
            cfg = case(name)
            out = tmp_path_factory.mktemp(f"fmu-{name}")
            made[key] = cfg, generate_config(cfg, out, target="fmu", **kwargs)
        return made[key]

    return get


class Instance:
    """An FMPy FMU2Slave of a generated FMU, its log captured: the master side of the co-simulation."""

    def __init__(self, path, tmp, name="c"):
        self.md = read_model_description(str(path))
        self.dir = fmpy.extract(str(path), unzipdir=str(tmp / f"unzip-{name}"))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.log = []
        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(self._logger)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self.callbacks = cb
        self.fmu = FMU2Slave(
            guid=self.md.guid,
            unzipDirectory=self.dir,
            modelIdentifier=self.md.coSimulation.modelIdentifier,
            instanceName=name,
        )
        self.fmu.instantiate(callbacks=cb)
        self.kinds = {
            kind: [v.valueReference for v in self.md.modelVariables if v.name.startswith(kind)]
            for kind in ("x", "r", "u_a.", "u.", "u_dev.", "sigma_hat", "p")
        }
        self.inputs = [v.valueReference for v in self.md.modelVariables if v.causality == "input"]
        self.Ts = float(self.md.defaultExperiment.stepSize)
        self.k = 0

    def _logger(self, env, name, status, category, message):
        self.log.append((status, category.decode(), message.decode()))

    def init(self, x0, r0=None, p0=None):
        f = self.fmu
        f.setupExperiment(startTime=0.0)
        f.enterInitializationMode()
        f.setReal(self.inputs, self.row(x0, r0, p0))
        f.exitInitializationMode()
        self.k = 0
        return 0

    def row(self, x, r=None, p=None):
        n_r = len(self.inputs) - len(x) - (p is not None)
        r = np.zeros(n_r) if r is None else np.atleast_1d(r)
        return [float(v) for v in np.concatenate([x, r, [] if p is None else [p]])]

    def sample(self, x, r, p=None):
        """Inputs of t_k set, the outputs read (the sample), the step to t_(k+1): (u_a, u, sigma_hat)."""
        f = self.fmu
        f.setReal(self.inputs, self.row(x, r, p))
        u_a = np.array(f.getReal(self.kinds["u_a."]))
        u = np.array(f.getReal(self.kinds["u."] or self.kinds["u_dev."]))
        s = np.array(f.getReal(self.kinds["sigma_hat"]))
        f.doStep(self.k * self.Ts, self.Ts)
        self.k += 1
        return u_a, u, s

    # the interface of c_harness.CStep, so that c_harness.closed_loop flies the FMU as it flies the C
    def step(self, x, r):
        u_a, _, s = self.sample(x, r)
        return u_a, s

    def command(self, x, r):
        u_a, u, _ = self.sample(x, r)
        return u_a, u


def recorded_inputs(md, cfg, res):
    """The simulator's rows as FMPy's input signal: x and r (a nonlinear plant's deviations from the trim)."""
    plant = true_plant_from_config(cfg, design_from_config(cfg))
    names = [v.name for v in md.modelVariables if v.causality == "input"]
    cols = np.hstack([res.x - plant.trim, res.r - plant.trim_output])
    sig = np.zeros(len(res.t), dtype=[("time", float)] + [(name, float) for name in names])
    sig["time"] = res.t
    for j, name in enumerate(names[: cols.shape[1]]):
        sig[name] = cols[:, j]
    return sig, names


# -- the model description --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "name",
    [
        "seed",
        *(
            pytest.param(n, marks=pytest.mark.slow)
            for n in ("lateral_beta_phi", "wing_rock", "glider_descent", "seed_digital")
        ),
    ],
)
def test_fmpy_validates_the_fmu(fmus, name):
    """fmpy.validation.validate_fmu: the XML schema, names, start values, causality/variability, units, the
    model structure (every output listed, the initial unknowns complete)."""
    _, gen = fmus(name)
    assert validate_fmu(str(gen.fmu)) == []


def test_the_validation_fails_on_a_spoiled_description(fmus, tmp_path):
    """The check above can fail: FMPy's validation (lxml against the FMI 2.0 XSD schema it ships, then its own
    checks) reports a description spoiled in each of three ways, each found by the check named."""
    _, gen = fmus("seed")
    xml = zipfile.ZipFile(gen.fmu).read("modelDescription.xml").decode()
    spoiled = {
        "schema": (
            xml.replace('canHandleVariableCommunicationStepSize="false"', 'canHandleVariableStepSize="no"'),
            "attribute 'canHandleVariableStepSize' is not allowed",
        ),
        "model structure": (
            xml.replace('<Unknown index="5"', '<Unknown index="2"', 1),
            'exactly one entry for each variable with causality="output"',
        ),
        "variable names": (xml.replace('name="x.x2"', 'name="x.x1"', 1), '"x.x1" (line 42) is not unique'),
    }
    for what, (text, reason) in spoiled.items():
        assert text != xml, what
        d = tmp_path / what.replace(" ", "_")
        zipfile.ZipFile(gen.fmu).extractall(d)
        (d / "modelDescription.xml").write_text(text, encoding="utf-8")
        problems = validate_fmu(str(d))
        assert any(reason in p for p in problems), (what, problems)


@pytest.mark.slow
def test_the_model_description_carries_the_config(fmus):
    """Names and units from plant.state_names / input_names / output_names / units, the l1sym version, the config's
    SHA-256, Ts as the step size, and every constant equal to the design value it names."""
    cfg, gen = fmus("quadrotor_hover")
    c = controller_from_config(cfg)
    root = ElementTree.fromstring(zipfile.ZipFile(gen.fmu).read("modelDescription.xml"))
    assert root.get("generationTool") == f"l1sym {l1sym.__version__}"
    assert config_hash(cfg) in root.get("description") and root.get("modelName") == cfg.name
    variables = {v.get("name"): v for v in root.iter("ScalarVariable")}
    real = {name: v.find("Real") for name, v in variables.items()}
    p = cfg.plant
    assert [n for n in variables if n.startswith("x.")] == [f"x.{s}" for s in p.state_names]
    assert [n for n in variables if n.startswith("r.")] == [f"r.{y}" for y in p.output_names]
    assert [n for n in variables if n.startswith("u_a.")] == [f"u_a.{u}" for u in p.input_names]
    assert [n for n in variables if n.startswith("u.")] == [f"u.{u}" for u in p.input_names]
    for kind, names in (("x", p.state_names), ("r", p.output_names), ("u_a", p.input_names), ("u", p.input_names)):
        for name in names:
            assert real[f"{kind}.{name}"].get("unit") == p.units[name]
    assert real["sigma_hat[2]"].get("unit") == p.units[p.input_names[1]] and real["sigma_hat[5]"].get("unit") is None
    assert {u.get("name") for u in root.iter("Unit")} == set(p.units.values()) | {"s", "rad/s"}
    assert float(root.find("DefaultExperiment").get("stepSize")) == cfg.controller.Ts
    assert float(real["Ts"].get("start")) == cfg.controller.Ts and real["Ts"].get("unit") == "s"
    for key in ("A_m", "B_1", "C", "B_2", "K_r", "k_x"):
        M = getattr(c.model, key)
        got = [
            [float(real[f"{key}[{i + 1},{j + 1}]"].get("start")) for j in range(M.shape[1])] for i in range(M.shape[0])
        ]
        np.testing.assert_array_equal(np.array(got), M)  # repr round trip: the same doubles
    assert all(variables[n].get("variability") == "constant" for n in variables if n.startswith("A_m["))
    assert variables["x.z"].get("causality") == "input" and variables["u_a.N"].get("causality") == "output"


@pytest.mark.slow
def test_the_guid_follows_the_config_and_the_binary_checks_it(fmus, tmp_path):
    """The GUID is a function of the config's SHA-256 and the generated code's choices: the same config gives the same
    GUID (and the same archive, byte for byte), another law or config another; the binary refuses a wrong GUID."""
    cfg, gen = fmus("seed")
    again = generate_config(cfg, tmp_path / "again", target="fmu")
    assert again.fmu.read_bytes() == gen.fmu.read_bytes()
    guid = read_model_description(str(gen.fmu)).guid
    other_law = generate_config(cfg, tmp_path / "law", target="fmu", law="matched")
    other_cfg = generate_config(cfg.replace(controller={"omega_matched": 41.0}), tmp_path / "cfg", target="fmu")
    guids = {guid, read_model_description(str(other_law.fmu)).guid, read_model_description(str(other_cfg.fmu)).guid}
    assert len(guids) == 3
    assert all(len(g) == 38 and g[0] == "{" and g[-1] == "}" for g in guids)
    md = read_model_description(str(gen.fmu))
    d = fmpy.extract(str(gen.fmu), unzipdir=str(tmp_path / "u"))
    wrong = FMU2Slave(guid="{00000000-0000-0000-0000-000000000000}", unzipDirectory=d, modelIdentifier="l1")
    with pytest.raises(Exception, match="Failed to instantiate"):
        wrong.instantiate()
    right = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier="l1")
    right.instantiate()
    right.freeInstance()


# -- the C --------------------------------------------------------------------------------------------------


@pytest.mark.slow
def test_the_fmus_c_is_the_host_c(fmus, tmp_path):
    """sources/<prefix>.c and .h in the FMU are the files `l1sym codegen` writes for the host, byte for byte, and the
    FMU's binary computes what the host C does, bit for bit (u_a, u, sigma_hat on the same rows)."""
    cfg, gen = fmus("lateral_beta_phi")
    host = generate_config(cfg, tmp_path / "host")
    z = zipfile.ZipFile(gen.fmu)
    for name in ("l1.c", "l1.h"):
        assert (
            z.read(f"sources/{name}")
            == (tmp_path / "host" / name).read_bytes()
            == (gen.source.parent / name).read_bytes()
        )
    c = controller_from_config(cfg)
    cs = CStep(compile_shared(host, tmp_path), "l1", "double", c.model.n, c.model.m, c.n_q)
    rng = np.random.default_rng(3)
    X = 0.1 * rng.normal(size=(400, 4)).cumsum(axis=0) / 20
    R = np.where(np.arange(400)[:, None] > 100, [0.0, 0.1], 0.0)
    fm = Instance(gen.fmu, tmp_path)
    fm.init(X[0])
    cs.init(X[0])
    for x, r in zip(X, R):
        u_a, u, s = fm.sample(x, r)
        c_ua, c_s = cs.step(x, r)
        np.testing.assert_array_equal(u_a, c_ua)
        np.testing.assert_array_equal(s, c_s)
    cs.init(X[0])
    fm.fmu.reset()
    fm.init(X[0])
    for x, r in zip(X, R):
        np.testing.assert_array_equal(fm.sample(x, r)[1], cs.command(x, r)[1])
    z.extractall(tmp_path / "z")
    lib = tmp_path / "z" / "binaries" / "linux64" / "l1.so"
    exported = sorted(name for name in _dynamic_symbols(lib) if not name.startswith("_"))
    assert exported and all(name.startswith("fmi2") for name in exported), exported  # the step stays private


@pytest.mark.slow
def test_a_float_fmu_is_the_float_host_c(fmus, tmp_path):
    """``--real float``: the FMU's variables stay fmi2Real (double) and its binary computes what the float host C
    does, bit for bit, on the simulator's rows of the seed case (and within float's rounding of the double run:
    measured 6.6e-6 against a peak u_a of 0.05)."""
    cfg, gen = fmus("seed", real="float")
    assert validate_fmu(str(gen.fmu)) == []
    host = generate_config(cfg, tmp_path / "host", real="float")
    assert zipfile.ZipFile(gen.fmu).read("sources/l1.c") == (tmp_path / "host" / "l1.c").read_bytes()
    c = controller_from_config(cfg)
    cs = CStep(compile_shared(host, tmp_path), "l1", "float", c.model.n, c.model.m, c.n_q)
    res = simulate_config(cfg)
    fm = Instance(gen.fmu, tmp_path)
    fm.init(res.x[0])
    cs.init(res.x[0])
    U = []
    for x, r in zip(res.x, res.r):
        u_a, _, s = fm.sample(x, r)
        c_ua, c_s = cs.step(x, r)
        np.testing.assert_array_equal(u_a, c_ua)
        np.testing.assert_array_equal(s, c_s)
        U.append(u_a)
    err = np.max(np.abs(np.array(U) - res.u_a))
    assert 0 < err <= 1e-3 * np.max(np.abs(res.u_a))  # float, not double: the step really is the float one


def _dynamic_symbols(lib):
    import subprocess

    nm = shutil.which("nm")
    if nm is None:
        pytest.skip("needs nm (binutils)")
    out = subprocess.run([nm, "-D", "--defined-only", str(lib)], capture_output=True, text=True, check=True).stdout
    return [line.split()[-1] for line in out.splitlines() if line.strip()]


@pytest.mark.slow
def test_an_importer_builds_the_sources(fmus, tmp_path):
    """sources/ is buildable: FMPy's own CMake build of the FMU's SourceFiles gives a binary that computes the same
    u_a as the shipped one, bit for bit."""
    if shutil.which("cmake") is None:
        pytest.skip("needs cmake (FMPy builds an FMU's sources with it)")
    from fmpy.build import build_platform_binary

    cfg, gen = fmus("seed")
    d = tmp_path / "rebuilt"
    zipfile.ZipFile(gen.fmu).extractall(d)
    (d / "binaries" / "linux64" / "l1.so").unlink()
    (tmp_path / "build").mkdir()
    build_platform_binary(d, build_dir=tmp_path / "build")
    assert (d / "binaries" / "linux64" / "l1.so").is_file()  # rebuilt from sources/ (it was removed)
    res = simulate_config(cfg.replace(simulation={"t_final": 1.0}))
    md = read_model_description(str(gen.fmu))
    sig, _ = recorded_inputs(md, cfg, res)
    kwargs = dict(start_time=0.0, stop_time=res.t[-1], output_interval=cfg.controller.Ts, input=sig, output=["u_a.u1"])
    a = simulate_fmu(str(gen.fmu), **kwargs)["u_a.u1"]
    b = simulate_fmu(str(d), **kwargs)["u_a.u1"]
    np.testing.assert_array_equal(a, b)


# -- against the simulator -----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "name",
    ["seed", *(pytest.param(n, marks=pytest.mark.slow) for n in ("lateral_beta_phi", "wing_rock", "seed_digital"))],
)
def test_simulate_fmu_reproduces_the_simulators_u_a(fmus, name):
    """fmpy.simulate_fmu fed the simulator's recorded x and r (a nonlinear plant's deviations) reproduces its u_a,
    shifted one row: FMPy records the outputs after each fmi2DoStep, so its row at t_(k+1) is the value held over
    [t_k, t_(k+1)), u_a,k; its row at t_0 is the sample at t_0.

    With the simulator stepping the controller in CasADi's VM the match is exact (the C is CasADi's code of the same
    Function, the same operations in the same order).  The default affine kernel rounds differently, and fed open loop
    the controller's near-integrating modes carry that forward: 1e-12 absolute on the seed case (measured 8.7e-14),
    1e-8 of the peak anywhere (docs/c_api.rst; measured 4.3e-9 on the jet's lateral case)."""
    cfg, gen = fmus(name)
    md = read_model_description(str(gen.fmu))
    outputs = [v.name for v in md.modelVariables if v.name.startswith("u_a.")]
    for backend in ("vm", "auto"):
        res = simulate_config(cfg, backend=backend)
        sig, _ = recorded_inputs(md, cfg, res)
        got = simulate_fmu(
            str(gen.fmu),
            start_time=0.0,
            stop_time=res.t[-1],
            output_interval=cfg.controller.Ts,
            input=sig,
            output=outputs,
        )
        assert len(got) == len(res.t)
        np.testing.assert_array_equal(got["time"], res.t)
        U = np.stack([got[o] for o in outputs], axis=1)
        peak = np.max(np.abs(res.u_a))
        assert peak > 0
        if res.info["backend"] == "vm":
            np.testing.assert_array_equal(U[1:], res.u_a[:-1])
            np.testing.assert_array_equal(np.abs(U[0]), np.abs(res.u_a[0]))  # -0.0 is 0.0
        else:
            atol = 1e-12 if name == "seed" else 1e-8 * peak
            np.testing.assert_allclose(U[1:], res.u_a[:-1], rtol=0, atol=atol)
            np.testing.assert_allclose(U[0], res.u_a[0], rtol=0, atol=atol)


@pytest.mark.slow
def test_simulate_fmu_of_a_scheduled_design(fmus):
    """The glider's step takes p as an input (here the schedule p = 8 - 0.1 t at the samples)."""
    cfg, gen = fmus("glider_descent")
    cfg = cfg.replace(simulation={"t_final": 5.0})
    res = simulate_config(cfg, backend="vm")
    md = read_model_description(str(gen.fmu))
    sig, names = recorded_inputs(md, cfg, res)
    assert names[-1] == "p"
    sig["p"] = 8.0 - 0.1 * res.t
    got = simulate_fmu(
        str(gen.fmu), stop_time=res.t[-1], output_interval=cfg.controller.Ts, input=sig, output=["u_a.delta_e"]
    )
    np.testing.assert_array_equal(got["u_a.delta_e"][1:], res.u_a[:-1, 0])


@pytest.mark.parametrize("name", ["seed", "seed_digital", pytest.param("lateral_beta_phi", marks=pytest.mark.slow)])
def test_closed_loop_through_the_fmu_equals_simulate(fmus, tmp_path, name):
    """The plant stepped here (its exact zero-order-hold discretisation, scipy's expm), the controller by FMPy's
    FMU2Slave (inputs set at t_k, outputs read, fmi2DoStep): y equals l1sym simulate's to 1e-9 of its peak."""
    cfg, gen = fmus(name)
    c = controller_from_config(cfg)
    res = simulate_config(cfg)
    fm = Instance(gen.fmu, tmp_path)
    X, U = closed_loop(fm, c, cfg, res.r)
    peak = np.max(np.abs(res.y))
    assert np.max(np.abs(X @ c.model.C.T - res.y)) <= 1e-9 * peak
    assert np.max(np.abs(U - res.u_a)) <= 1e-9 * max(np.max(np.abs(res.u_a)), 1e-300)
    assert fm.log == []


@pytest.mark.slow
def test_closed_loop_of_a_nonlinear_plant_through_the_fmu_equals_simulate(fmus, tmp_path):
    """The wing rock trimmed off zero (phi* = 0.2, delta_a* solved), started off the trim, with matched and
    unmatched uncertainty and an input gain of 0.8: its equations written here in numpy from the config's
    parameters, integrated by scipy's solve_ivp (DOP853, rtol 1e-12) over each sample; the controller by FMPy's
    FMU2Slave, fed the deviations x - x* and r - y*; the continuous baseline u = u* - k_x (x - x*) + K_r r_k +
    Lambda u_a,k built from the FMU's own constants (x_trim, u_trim, y_trim, k_x, K_r, B_1, B_2). x, u_a and the
    plant input equal l1sym simulate's (RK4 with its substeps) to 1e-9 of their peaks (measured 1.0e-14 on x, 1.7e-13
    on u_a)."""
    f1, f2, lam = 0.002, 0.001, 0.8
    cfg = case("wing_rock").replace(
        plant={"trim": {"phi": 0.2, "p": 0.0, "delta_a": "free"}},
        uncertainty={"f1": f1, "f2": f2, "input_gain": lam},
        simulation={"t_final": 60.0, "x0": [0.25, 0.0]},
    )
    gen = generate_config(cfg, tmp_path / "wr", target="fmu")
    res = simulate_config(cfg)
    fm = Instance(gen.fmu, tmp_path)
    const = {v.name: float(v.start) for v in fm.md.modelVariables if v.variability == "constant"}
    xs, us, ys = np.array([const["x_trim.phi"], const["x_trim.p"]]), const["u_trim.delta_a"], const["y_trim.phi"]
    assert xs[0] == 0.2 and us != 0.0 and ys == 0.2  # a trim off zero: the deviations are not the states
    k_x = np.array([const["k_x[1,1]"], const["k_x[1,2]"]])
    K_r = const["K_r[1,1]"]
    B_1, B_2 = np.array([const["B_1[1,1]"], const["B_1[2,1]"]]), np.array([const["B_2[1,1]"], const["B_2[2,1]"]])
    th = dict(cfg.plant.nonlinear.parameters)

    def F(x, u):
        phi, p = x
        pdot = th["th1"] * phi + th["th2"] * p + th["th3"] * abs(phi) * p + th["th4"] * abs(p) * p
        return np.array([p, pdot + th["th5"] * phi**3 + th["L_delta"] * u])

    Ts = cfg.controller.Ts
    x = np.array([0.25, 0.0])
    fm.init(x - xs)
    X, UA, U, CMD = [], [], [], []
    for k, r in enumerate(res.r):
        u_a, u_dev, _ = fm.sample(x - xs, r - ys)
        w = us + K_r * (r[0] - ys) + lam * u_a[0]
        X.append(x), UA.append(u_a), U.append(w - k_x @ (x - xs)), CMD.append(us + u_dev[0])

        def rhs(_t, z, w=w):
            return F(z, w - k_x @ (z - xs)) + B_1 * f1 + B_2 * f2

        x = scipy.integrate.solve_ivp(rhs, (k * Ts, (k + 1) * Ts), x, method="DOP853", rtol=1e-12, atol=1e-14).y[:, -1]
    X, UA, U, CMD = np.array(X), np.array(UA), np.array(U), np.array(CMD)
    assert res.info["integrator"] == "rk4" and len(X) == 3001
    assert abs(res.y[-1, 0] - 0.55) < 0.02 and np.max(np.abs(res.u_a)) > 1e-3  # it tracks, and u_a works
    for got, want in ((X, res.x), (UA, res.u_a), (U, res.u[:, 0])):
        assert np.max(np.abs(got - want)) <= 1e-9 * np.max(np.abs(want))
    # the FMU's u is the command before the input gain: u* + u_dev = u* - k_x (x - x*) + K_r r + u_a
    np.testing.assert_allclose(CMD, us - (X - xs) @ k_x + K_r * (res.r[:, 0] - ys) + UA[:, 0], rtol=0, atol=1e-15)
    assert fm.log == []


# -- the FMU as an adversary meets it -------------------------------------------------------------------------


def test_another_step_size_is_refused_with_fmi2error_and_changes_nothing(fmus, tmp_path):
    """fmi2DoStep with h != Ts, or at a time that is not the next sample, returns fmi2Error (FMPy raises), logs why,
    and leaves the instance as it was: the run then continues exactly as one that was never refused."""
    cfg, gen = fmus("seed")
    a, b = Instance(gen.fmu, tmp_path, "a"), Instance(gen.fmu, tmp_path, "b")
    X = np.array([[0.01 * k, -0.002 * k] for k in range(20)])
    for fm in (a, b):
        fm.init(X[0])
    for k, x in enumerate(X):
        if k == 5:
            b.fmu.setReal(b.inputs, b.row(x, [1.0]))
            for t, h in (
                (5 * b.Ts, 2 * b.Ts),
                (5 * b.Ts, 0.5 * b.Ts),
                (6 * b.Ts, b.Ts),
                (4 * b.Ts, b.Ts),
                (5 * b.Ts, -b.Ts),
            ):
                with pytest.raises(FMICallException, match=r"status 3 \(error\)"):
                    b.fmu.doStep(t, h)
            with pytest.raises(FMICallException, match=r"status 3"):
                b.fmu.doStep(5 * b.Ts, float("nan"))
        np.testing.assert_array_equal(np.concatenate(a.sample(x, [1.0])), np.concatenate(b.sample(x, [1.0])))
    messages = [m for s, cat, m in b.log]
    assert all(s == 3 for s, _, _ in b.log) and len(messages) == 6
    assert "communicationStepSize 0.002 s is not the sample time Ts = 0.001 s" in messages[0]
    assert (
        "currentCommunicationPoint 0.006 s is not the next sample time t_k = 0.005 s (startTime + k Ts, k = 5)"
        in messages[2]
    )
    # FMPy's simulate_fmu with another output interval: the first step is refused, an exception, not a crash
    with pytest.raises(FMICallException, match="fmi2DoStep failed with status 3"):
        simulate_fmu(str(gen.fmu), stop_time=1.0, output_interval=0.01)


def test_the_state_machine_is_enforced_without_a_crash(fmus, tmp_path):
    """Calls out of order, unknown value references, outputs and constants set, other variable types: fmi2Error and
    a log line each, never a crash."""
    cfg, gen = fmus("seed")
    fm = Instance(gen.fmu, tmp_path)
    f = fm.fmu
    with pytest.raises(FMICallException):
        f.doStep(0.0, fm.Ts)  # not initialised
    with pytest.raises(FMICallException):
        f.getReal([fm.vr["u_a.u1"]])  # nothing to read before initialisation
    fm.init([0.0, 0.0])
    with pytest.raises(FMICallException):
        f.getReal([10_000])
    with pytest.raises(FMICallException):
        f.setReal([fm.vr["u_a.u1"]], [1.0])
    with pytest.raises(FMICallException):
        f.setReal([fm.vr["Ts"]], [1.0])
    with pytest.raises(FMICallException):
        f.getInteger([0])
    with pytest.raises(FMICallException):
        f.enterInitializationMode()
    assert f.getReal([fm.vr["Ts"], fm.vr["omega_matched"]]) == [1e-3, 40.0]
    f.terminate()
    with pytest.raises(FMICallException):
        f.doStep(0.0, fm.Ts)
    assert len(fm.log) == 8 and all(status == 3 for status, _, _ in fm.log)
    assert "not allowed when the instance is terminated" in fm.log[-1][2]
    f.reset()
    fm.init([0.0, 0.0])
    f.doStep(0.0, fm.Ts)
    f.terminate()
    f.freeInstance()


def test_an_input_fault_skips_the_sample_with_a_warning(fmus, tmp_path):
    """A NaN, an infinity or a huge input: fmi2Warning (FMPy goes on) and one log line; u_a, u and sigma_hat are 0
    for that sample."""
    cfg, gen = fmus("seed")
    fm = Instance(gen.fmu, tmp_path)
    fm.init([0.0, 0.0])
    fm.sample([0.01, 0.0], [1.0])
    for bad in (np.nan, np.inf, -np.inf, 1e300):
        u_a, u, s = fm.sample([bad, 0.0], [1.0])
        assert list(u_a) + list(u) + list(s) == [0.0] * 4
    assert [status for status, _, _ in fm.log] == [1] * 4
    assert fm.log[0][1] == "logStatusWarning"
    assert "the sample at t = 0.001 skipped (an input is not finite or beyond +-L1_INPUT_MAX)" in fm.log[0][2]
    u_a, u, s = fm.sample([0.01, 0.0], [1.0])
    assert np.all(np.isfinite(u)) and u[0] != 0.0 and len(fm.log) == 4


def test_a_faulted_sample_keeps_the_state(fmus, tmp_path):
    """After a faulted sample the next valid one gives what the C step gives after a skipped sample (C API)."""
    cfg, gen = fmus("seed")
    c = controller_from_config(cfg)
    host = generate_config(cfg, tmp_path / "host")
    cs = CStep(compile_shared(host, tmp_path), "l1", "double", c.model.n, c.model.m, c.n_q)
    fm = Instance(gen.fmu, tmp_path)
    X = np.array([[0.02 * np.sin(k), 0.01 * k] for k in range(10)])
    X[4, 0] = np.nan
    fm.init(X[0])
    cs.init(X[0])
    for x in X:
        got = fm.sample(x, [1.0])
        ua, s = cs.step(x, [1.0])
        np.testing.assert_array_equal(got[0], ua)
        np.testing.assert_array_equal(got[2], s)
    assert [s for s, _, _ in fm.log] == [1]


@pytest.mark.slow
def test_a_scheduling_variable_out_of_its_range_skips_the_sample(fmus, tmp_path):
    """The glider's p: modelDescription.xml states its range as min / max; a p outside it (or NaN) is an input
    fault, as in the C step: fmi2Warning, one log line, u_a = u = sigma_hat = 0, the state kept, so the next
    valid sample equals the host C's after the same skipped samples, bit for bit."""
    cfg, gen = fmus("glider_descent")
    c = controller_from_config(cfg)
    lo, hi = c.p_range
    md = read_model_description(str(gen.fmu))
    p_var = next(v for v in md.modelVariables if v.name == "p")
    assert (float(p_var.min), float(p_var.max)) == (lo, hi) and lo <= float(p_var.start) <= hi
    host = generate_config(cfg, tmp_path / "host")
    cs = CStep(compile_shared(host, tmp_path), "l1", "double", c.model.n, c.model.m, c.n_q, scheduled=True)
    fm = Instance(gen.fmu, tmp_path)
    X = np.array([[0.01 * np.sin(0.3 * k), 0.002 * k, 0.01 * np.cos(0.2 * k)] for k in range(12)])
    P = np.full(12, 0.5 * (lo + hi))
    P[3], P[5], P[6] = hi + 1e-9 * (hi - lo), lo - 1.0, np.nan
    fm.init(X[0], p0=P[0])
    cs.init(X[0])
    moved = False
    for k, (x, p) in enumerate(zip(X, P)):
        u_a, u, s = fm.sample(x, [0.05], p)
        c_ua, c_s = cs.step(x, [0.05], p)
        np.testing.assert_array_equal(u_a, c_ua)
        np.testing.assert_array_equal(s, c_s)
        if k in (3, 5, 6):
            assert cs.status != 0 and list(u_a) + list(u) + list(s) == [0.0] * (2 * c.model.m + c.model.n)
        else:
            assert cs.status == 0 and np.all(np.isfinite(u)) and np.all(u != 0.0)
            moved |= bool(np.any(u_a != 0.0))
    assert moved  # the valid samples adapt: the comparison is not one of zeros
    assert [status for status, _, _ in fm.log] == [1, 1, 1]
    assert all("skipped" in message and "p outside" in message for _, _, message in fm.log), fm.log


def test_fmu_state_saved_restored_and_serialized(fmus, tmp_path):
    """fmi2GetFMUstate / SetFMUstate / SerializeFMUstate / DeSerializeFMUstate: a run resumed from a saved state
    (also through its bytes) continues bit for bit."""
    cfg, gen = fmus("lateral_beta_phi")
    fm = Instance(gen.fmu, tmp_path)
    rng = np.random.default_rng(1)
    X = 0.01 * rng.normal(size=(30, 4))
    fm.init(X[0])
    for x in X[:10]:
        fm.sample(x, [0.0, 0.1])
    saved = fm.fmu.getFMUstate()
    blob = fm.fmu.serializeFMUstate(saved)
    k = fm.k
    first = [fm.sample(x, [0.0, 0.1]) for x in X[10:]]
    fm.fmu.setFMUstate(saved)
    fm.k = k
    again = [fm.sample(x, [0.0, 0.1]) for x in X[10:]]
    restored = fm.fmu.deSerializeFMUstate(blob)
    fm.fmu.setFMUstate(restored)
    fm.k = k
    third = [fm.sample(x, [0.0, 0.1]) for x in X[10:]]
    for a, b, c in zip(first, again, third):
        for u, v, w in zip(a, b, c):
            np.testing.assert_array_equal(u, v)
            np.testing.assert_array_equal(u, w)
    with pytest.raises(FMICallException):
        fm.fmu.deSerializeFMUstate(blob[:-1])
    fm.fmu.freeFMUstate(saved)
    fm.fmu.freeFMUstate(restored)


def test_outputs_are_held_until_the_next_inputs(fmus, tmp_path):
    """After fmi2DoStep the outputs keep the sample just taken until the inputs of the next point are set; inputs
    set again at the same point take the sample again, from the same controller state."""
    cfg, gen = fmus("seed")
    fm = Instance(gen.fmu, tmp_path)
    f = fm.fmu
    out = fm.kinds["u."] + fm.kinds["sigma_hat"]
    fm.init([0.0, 0.0])
    f.setReal(fm.inputs, [0.0, 0.0, 1.0])
    first = f.getReal(out)
    f.setReal(fm.inputs, [0.0, 0.0, 2.0])  # again at t_0: u = K_r r + u_a with the new r, from the same state
    second = f.getReal(out)
    assert second[0] == pytest.approx(2 * first[0], rel=1e-15) and second[1:] == first[1:] == [0.0, 0.0]
    f.doStep(0.0, fm.Ts)
    assert f.getReal(out) == second  # held over [t_0, t_1)
    f.setReal(fm.inputs, [0.0, 0.0, 2.0])
    third = f.getReal(out)  # the sample at t_1: the predictor has moved off x = 0, sigma_hat with it
    assert third[1] != 0.0 and third[2] != 0.0
    assert f.getReal(out) == third


@pytest.mark.slow
def test_a_nonlinear_fmu_takes_deviations_and_states_the_trim(fmus):
    """The wing rock: inputs x_dev.*, r_dev.*, output u_dev.*; the trim as constants equal to the config's trim."""
    cfg, gen = fmus("wing_rock")
    md = read_model_description(str(gen.fmu))
    names = [v.name for v in md.modelVariables]
    assert [n for n in names if "_dev." in n] == ["x_dev.phi", "x_dev.p", "r_dev.phi", "u_dev.delta_a"]
    trim = plant_record(cfg, design_from_config(cfg))["trim"]
    start = {v.name: float(v.start) for v in md.modelVariables if v.variability == "constant"}
    assert start["x_trim.phi"] == trim["x"]["phi"] and start["u_trim.delta_a"] == trim["u"]["delta_a"]
    assert start["y_trim.phi"] == trim["y"][0]
    units = {v.name: v.unit for v in md.modelVariables}
    assert units["x_dev.p"] == "rad/t̄" and units["Ts"] == "t̄"


# -- the command ------------------------------------------------------------------------------------------------


@pytest.mark.slow
def test_cli_codegen_target_fmu(tmp_path, capsys, monkeypatch):
    """`l1sym codegen --target fmu --out DIR` (a relative DIR): the host files and <prefix>.fmu, all written or none;
    a file of the user's named <prefix>.fmu is not overwritten without --force, l1sym's own is."""
    monkeypatch.chdir(tmp_path)
    assert main(["codegen", str(CASES / "short_period.toml"), "--target", "fmu", "--out", "gen", "--prefix", "sp"]) == 0
    out = capsys.readouterr().out
    assert "fmu: FMI 2.0 co-simulation, 3 inputs, 4 outputs" in out and "binaries/linux64 built by" in out
    assert "wrote gen/sp.fmu" in out and "wrote gen/sp.c" in out
    assert validate_fmu(str(tmp_path / "gen" / "sp.fmu")) == []
    assert main(["codegen", str(CASES / "short_period.toml"), "--target", "fmu", "--out", "gen", "--prefix", "sp"]) == 0
    capsys.readouterr()
    fmu = tmp_path / "gen" / "sp.fmu"
    data = bytearray(fmu.read_bytes())
    data[100] ^= 1  # an FMU changed since it was generated is the user's
    fmu.write_bytes(bytes(data))
    assert main(["codegen", str(CASES / "short_period.toml"), "--target", "fmu", "--out", "gen", "--prefix", "sp"]) == 2
    err = capsys.readouterr().err
    assert "holds sp.fmu, which l1sym did not generate" in err and err.count("\n") == 1
    assert fmu.read_bytes() == bytes(data)
    assert (
        main(
            [
                "codegen",
                str(CASES / "short_period.toml"),
                "--target",
                "fmu",
                "--out",
                "gen",
                "--prefix",
                "sp",
                "--force",
            ]
        )
        == 0
    )


def test_the_docs_fmpy_example_is_a_readme_block_that_runs():
    """docs/fmu.rst's "Loading it in FMPy" example is, line for line, a ```python block of README.md, which
    tests/test_examples.py executes: the documented example is the one that runs."""
    text = (ROOT / "docs" / "fmu.rst").read_text(encoding="utf-8")
    head, _, rest = text.partition("Loading it in FMPy\n------------------\n\n.. code-block:: python\n\n")
    assert rest, "docs/fmu.rst has no python code-block under 'Loading it in FMPy'"
    lines = []
    for line in rest.splitlines():
        if line and not line.startswith("   "):
            break
        lines.append(line[3:])
    block = "\n".join(lines).strip() + "\n"
    assert "simulate_fmu(" in block and "validate_fmu(" in block
    readme = re.findall(r"^```python\n(.*?)^```", (ROOT / "README.md").read_text(encoding="utf-8"), re.S | re.M)
    assert block in readme


def test_the_fmu_ships_the_standard_headers_and_their_licence(fmus):
    """sources/ holds the FMI 2.0 headers as FMPy ships them (byte for byte), documentation/licenses the note on
    their source and their BSD licence."""
    _, gen = fmus("seed")
    z = zipfile.ZipFile(gen.fmu)
    c_code = Path(fmpy.__file__).parent / "c-code"
    for name in ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h"):
        data = z.read(f"sources/{name}")
        assert data == (c_code / name).read_bytes()
        note = z.read("documentation/licenses/fmi2-headers.txt").decode()
        assert hashlib.sha256(data).hexdigest() in note
    assert "2-Clause BSD License" in note and "Modelica Association" in note


@pytest.mark.slow
def test_another_prefix_names_every_fmu_identifier(tmp_path):
    """--prefix foo_bar: the model identifier, the binary, the wrapper's macros and includes are foo_bar's; nothing
    says l1 (a scheduled case: p, P_MIN and P_MAX too)."""
    import re

    cfg = case("glider_descent")
    gen = generate_config(cfg, tmp_path / "g", target="fmu", prefix="foo_bar")
    assert gen.fmu == tmp_path / "g" / "foo_bar.fmu"
    z = zipfile.ZipFile(gen.fmu)
    assert "binaries/linux64/foo_bar.so" in z.namelist()
    assert read_model_description(str(gen.fmu)).coSimulation.modelIdentifier == "foo_bar"
    other = re.compile(r"\b(l1|L1)_|\bl1\b")
    for name in ("modelDescription.xml", "sources/foo_bar_fmu.c"):
        text = z.read(name).decode()
        assert not other.findall(text), (name, other.findall(text))
    assert '#include "foo_bar.h"' in z.read("sources/foo_bar_fmu.c").decode()
    assert "or p outside [FOO_BAR_P_MIN, FOO_BAR_P_MAX]" in z.read("sources/foo_bar_fmu.c").decode()


@pytest.mark.slow
def test_a_prefix_naming_an_fmi_header_is_refused(tmp_path, capsys):
    """--prefix fmi2Functions would write sources/fmi2Functions.h over the standard header (gcc then failed on the
    FMU's sources with a page of errors): refused before any work, in one line, in any case of its letters (a
    case-insensitive file system makes FMI2FUNCTIONS.h the same file); nothing is written."""
    from l1sym.errors import ConfigError

    cfg = case("short_period")
    for prefix in ("fmi2Functions", "FMI2FUNCTIONS"):
        with pytest.raises(ConfigError, match=rf"'{prefix}' would name '{prefix}.h', the FMI 2.0 standard header"):
            generate_config(cfg, tmp_path / "g", target="fmu", prefix=prefix)
    assert not (tmp_path / "g").exists()
    args = ["codegen", str(CASES / "short_period.toml"), "--target", "fmu", "--out", str(tmp_path / "c")]
    assert main([*args, "--prefix", "fmi2Functions"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "FMI 2.0 standard header" in err
    assert not (tmp_path / "c").exists()
    assert main([*args, "--prefix", "fmi2"]) == 0  # a prefix that only starts like the standard's names is fine
    assert validate_fmu(str(tmp_path / "c" / "fmi2.fmu")) == []


def test_the_binary_refuses_null_pointers_and_model_exchange(fmus, tmp_path):
    """The fmi2 functions called through ctypes as a careless importer would: model exchange, missing callbacks,
    a NULL name, NULL arrays, an unknown value reference, an infinite step, NULL results, a NULL instance. Each is
    refused with fmi2Error (and, where there is an instance to log through, one log line); nothing crashes, and
    the instance then steps as usual."""
    import ctypes

    _, gen = fmus("seed")
    md = read_model_description(str(gen.fmu))
    lib = ctypes.CDLL(str(Path(fmpy.extract(str(gen.fmu), unzipdir=str(tmp_path / "u"))) / "binaries/linux64/l1.so"))
    log = []
    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(lambda env, name, status, cat, msg: log.append((status, msg.decode())))
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    P, D, U, S = ctypes.c_void_p, ctypes.c_double, ctypes.c_size_t, ctypes.c_char_p
    sig = {
        "fmi2Instantiate": ([S, ctypes.c_int, S, S, P, ctypes.c_int, ctypes.c_int], P),
        "fmi2SetupExperiment": ([P, ctypes.c_int, D, D, ctypes.c_int, D], ctypes.c_int),
        "fmi2EnterInitializationMode": ([P], ctypes.c_int),
        "fmi2ExitInitializationMode": ([P], ctypes.c_int),
        "fmi2SetReal": ([P, P, U, P], ctypes.c_int),
        "fmi2GetReal": ([P, P, U, P], ctypes.c_int),
        "fmi2DoStep": ([P, D, D, ctypes.c_int], ctypes.c_int),
        "fmi2GetRealStatus": ([P, ctypes.c_int, P], ctypes.c_int),
        "fmi2SerializedFMUstateSize": ([P, P, P], ctypes.c_int),
        "fmi2FreeInstance": ([P], None),
    }
    for name, (args, res) in sig.items():
        getattr(lib, name).argtypes, getattr(lib, name).restype = args, res
    guid, cbp = md.guid.encode(), ctypes.addressof(cb)
    assert lib.fmi2Instantiate(b"a", 0, guid, None, cbp, 0, 0) is None  # fmi2ModelExchange
    assert "for co-simulation only" in log[-1][1]
    assert lib.fmi2Instantiate(b"a", 1, guid, None, None, 0, 0) is None  # no callbacks: nothing to log through
    assert lib.fmi2Instantiate(b"a", 1, guid, None, ctypes.addressof(fmi2CallbackFunctions()), 0, 0) is None
    assert lib.fmi2Instantiate(None, 1, guid, None, cbp, 0, 0) is None and "instanceName" in log[-1][1]
    assert lib.fmi2Instantiate(b"a", 1, None, None, cbp, 0, 0) is None and "GUID" in log[-1][1]
    n = len(log)
    c = lib.fmi2Instantiate(b"a", 1, guid, None, cbp, 0, 0)
    assert c and len(log) == n
    assert [lib.fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0), lib.fmi2EnterInitializationMode(c)] == [0, 0]
    assert lib.fmi2ExitInitializationMode(c) == 0
    vr, val = (ctypes.c_uint * 2)(0, 2**31), (ctypes.c_double * 2)()
    calls = [
        (lambda: lib.fmi2SetReal(c, None, 3, None), "vr and value must not be NULL"),
        (lambda: lib.fmi2GetReal(c, None, 2, None), "vr and value must not be NULL"),
        (lambda: lib.fmi2GetReal(c, vr, 2, val), "no variable has value reference 2147483648"),
        (lambda: lib.fmi2DoStep(c, 0.0, float("inf"), 1), "communicationStepSize inf s is not the sample time"),
        (lambda: lib.fmi2GetRealStatus(c, 2, None), "value must not be NULL"),
        (lambda: lib.fmi2SerializedFMUstateSize(c, None, None), "size must not be NULL"),
    ]
    for call, why in calls:
        n = len(log)
        assert call() == 3 and len(log) == n + 1 and why in log[-1][1], (why, log[n:])
    assert lib.fmi2SetReal(None, vr, 1, val) == 3 and lib.fmi2SetReal(c, None, 0, None) == 0
    assert lib.fmi2DoStep(c, 0.0, float(md.defaultExperiment.stepSize), 1) == 0  # refused calls changed nothing
    lib.fmi2FreeInstance(None)
    lib.fmi2FreeInstance(c)


def test_the_model_descriptions_attribute_quoting_is_the_standard_librarys():
    """fmu.xml_attribute is xml.sax.saxutils.quoteattr's algorithm (kept here: saxutils imports urllib.request, HTTP
    and SSL with it): the same text for every string of the characters it treats, ten thousand drawn."""
    import random
    from xml.sax.saxutils import quoteattr

    from l1sym.codegen.fmu import xml_attribute

    rng = random.Random(28)
    alphabet = "ab \"'<>&\n\r\t;#"
    texts = ["", "plain", 'say "hi"', "it's", "both \" and '", "<&>", "&amp;", "a\tb\r\nc"]
    texts += ["".join(rng.choice(alphabet) for _ in range(rng.randint(0, 16))) for _ in range(10_000)]
    assert [xml_attribute(t) for t in texts] == [quoteattr(t) for t in texts]
