"""Shared cases for the tests, and the hypothesis profiles (derandomised in CI, random locally)."""

import importlib
import os
import pkgutil

import numpy as np
import pytest
from hypothesis import settings
from threadpoolctl import threadpool_limits

settings.register_profile("ci", derandomize=True, print_blob=True, deadline=None)
settings.register_profile("dev", print_blob=True, deadline=None)
settings.load_profile("ci" if os.environ.get("CI") else "dev")

import l1sym  # noqa: E402
from l1sym.config import config_from_dict, default_config  # noqa: E402

# Hypothesis also draws constants found in the source of the local modules loaded when a test runs (l1sym's, in
# an editable install).  Under pytest-xdist which modules a worker has loaded would depend on which tests it ran
# before, so even the 'ci' profile's examples would vary from run to run: every l1sym module is loaded here, so
# the pool is the same in every process (tests/test_suite_setup.py checks it).
for _module in pkgutil.walk_packages(l1sym.__path__, "l1sym."):
    if not _module.name.endswith("__main__"):
        importlib.import_module(_module.name)

# Under pytest-xdist (-n, pyproject's addopts) there is a worker per core already: a worker's own numpy/SciPy
# (the tests' references) runs BLAS on one thread, not a pool per worker competing for the same cores (measured
# here: the fast loop took 207 s of CPU and 194 s of wall time, now 140 s and 139 s).  threadpoolctl for the
# libraries loaded by now (numpy's and SciPy's), the variable for those loaded later (slycot's, with
# python-control) and for the commands the tests start.
if os.environ.get("PYTEST_XDIST_WORKER"):
    os.environ["OPENBLAS_NUM_THREADS"] = "1"
    _ONE_BLAS_THREAD = threadpool_limits(limits=1, user_api="blas")

#: A 2-input, 4-state stable closed loop (eigenvalues -1.5 +- 2j, -4, -6 by construction).
MIMO = {
    "name": "mimo-4x2",
    "plant": {
        "A_m": [[-1.5, 2.0, 0.3, 0.0], [-2.0, -1.5, 0.0, 0.2], [0.0, 0.0, -4.0, 1.0], [0.0, 0.0, 0.0, -6.0]],
        "B_1": [[1.0, 0.0], [0.0, 0.5], [1.0, 1.0], [0.0, 2.0]],
        "C": [[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.5]],
    },
    "controller": {
        "law": "dcgain",
        "Ts": 2e-3,
        "omega_matched": 30.0,
        "omega_unmatched": 20.0,
        "L_p": [[-5.0, 0, 0, 0], [0, -5.0, 0, 0], [0, 0, -5.0, 0], [0, 0, 0, -5.0]],
    },
    "uncertainty": {"f1": [0.2, -0.1], "f2": [0.05, 0.02], "input_gain": [[0.8, 0.1], [0.0, 1.2]]},
    "reference": {"signal": "step", "t0": 0.5, "amplitude": [1.0, -0.5]},
    "simulation": {"t_final": 3.0, "x0": [0.1, 0.0, -0.1, 0.0]},
}


@pytest.fixture
def seed():
    return default_config()


@pytest.fixture
def mimo():
    return config_from_dict(MIMO)


def seed_dict(**tables):
    """The seed case as a dict, with some tables changed (for bad-input tests)."""
    d = {
        "name": "seed",
        "plant": {"A_m": [[-10.0, -50.0], [1.0, 0.0]], "B_1": [[2000.0], [0.0]], "C": [[0.0, 1.0]]},
        "controller": {"law": "dcgain", "Ts": 1e-3, "omega_matched": 40.0, "omega_unmatched": 40.0},
        "uncertainty": {"f1": 0.05, "f2": 0.001},
        "reference": {"signal": "step", "t0": 2.0, "amplitude": 1.0},
        "simulation": {"t_final": 10.0, "x0": [0.0, 0.0]},
    }
    for name, values in tables.items():
        if values is None:
            d.pop(name)
        else:
            d[name] = {**d.get(name, {}), **values}
    return d


def assert_allclose(a, b, rtol=0.0, atol=0.0):
    np.testing.assert_allclose(a, b, rtol=rtol, atol=atol)


# -- the fast loop's guard: a report, not a failure (CPU time varies less with the load than wall time, but a
# shared machine still moves it, so nothing here can fail a run) --------------------------------------------------

#: A test not marked ``slow`` that takes more CPU than this is named at the end of the run.  pyproject's marker
#: says ``slow`` is over about a second on a quiet 2-core machine; the limit leaves room for a module fixture built
#: by its first test and for the fast loop's few representatives of a slow capability (at most 3.3 s measured:
#: the closed-pipe ``tune`` in tests/test_tune.py, the 747 SIL run, the beyond-the-class bound, test_margins'
#: two-input design), so the report is empty unless a test grew.
FAST_CPU_LIMIT_S = 4.0


def _cpu_s() -> float:
    """CPU of this process and of its children that have ended (the commands a test runs), in seconds."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_setup(item):
    item._cpu_start = _cpu_s()  # setup, call and teardown together, a module fixture's build included
    yield


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_teardown(item, nextitem):
    yield
    # a user property travels with the teardown report from a pytest-xdist worker to the terminal
    item.user_properties.append(("cpu_s", _cpu_s() - getattr(item, "_cpu_start", _cpu_s())))


def pytest_terminal_summary(terminalreporter):
    over = []
    for reports in terminalreporter.stats.values():
        for r in reports:
            if getattr(r, "when", None) != "teardown" or "slow" in r.keywords:
                continue
            cpu = dict(r.user_properties).get("cpu_s", 0.0)
            if cpu > FAST_CPU_LIMIT_S:
                over.append((cpu, r.nodeid))
    if over:
        terminalreporter.section(f"tests not marked slow over {FAST_CPU_LIMIT_S:g} s of CPU")
        for cpu, nodeid in sorted(over, reverse=True):
            terminalreporter.write_line(f"{cpu:6.2f} s  {nodeid}")
