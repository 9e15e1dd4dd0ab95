"""ZOH matrices as CasADi expressions against scipy's expm (l1sym.zoh)."""

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from l1sym import zoh_matrices
from l1sym.zoh import zoh_parameters, zoh_sx


@pytest.mark.slow
@settings(max_examples=40, deadline=None)
@given(st.integers(1, 6), st.floats(1e-5, 0.5), st.integers(0, 10_000), st.booleans())
def test_symbolic_zoh_equals_scipy(n, Ts, seed, singular):
    """Random A (stable or not, singular or not) with ||A Ts||_1 <= 2 (a sampled-data design has
    ||A Ts|| well below 1): e^{A Ts} and Phi(Ts) to 1e-12 relative.  (For ||A Ts|| ~ 8 and a growing
    exponential the squarings amplify rounding to ~1e-12: hypothesis found it; such a Ts is refused
    as coarse long before.)"""
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n))
    if singular:
        A[:, 0] = 0.0
    A *= rng.uniform(0.05, 2.0) / max(np.linalg.norm(A, 1) * Ts, 1e-12)
    a = ca.SX.sym("a", n, n)
    rho = np.linalg.norm(A, 1) * Ts
    Ad_s, Phi_s = zoh_sx(a, Ts, rho)
    f = ca.Function("zoh", [a], [Ad_s, Phi_s])
    Ad, Phi = (np.asarray(v) for v in f(A))
    Ad_ref, Phi_ref = zoh_matrices(A, Ts)
    np.testing.assert_allclose(Ad, Ad_ref, rtol=0, atol=1e-12 * max(1.0, np.max(np.abs(Ad_ref))))
    np.testing.assert_allclose(Phi, Phi_ref, rtol=0, atol=1e-12 * max(Ts, np.max(np.abs(Phi_ref))))


def test_parameters_and_bad_bound():
    import math

    for rho in (0.01, 0.5, 3.0, 40.0):
        s, q = zoh_parameters(rho)
        assert rho / 2**s <= 0.5  # scaled into the Taylor disc
        assert 2**s * 0.5 ** (q + 1) / math.factorial(q + 1) * math.exp(0.5) <= 1e-15
    assert zoh_parameters(0.01)[0] == 0  # no squaring for a small norm
    with pytest.raises(ValueError, match="finite bound"):
        zoh_parameters(float("inf"))


def test_it_generates_plain_c(tmp_path):
    """Fixed operation count, no branches: CasADi's code generator takes it (the LTV step will need that)."""
    a = ca.SX.sym("a", 3, 3)
    f = ca.Function("zoh", [a], list(zoh_sx(a, 1e-3, 0.1)))
    cg = ca.CodeGenerator("zoh.c", {"with_header": False})
    cg.add(f)
    src = cg.dump()
    assert "if (" not in src.split("static int casadi_f0")[1].split("return 0;")[0].replace("if (res[", "")


@pytest.mark.parametrize("kind", ["full", "upper", "lower", "diagonal", "large"])
def test_expm_stack_is_scipys_expm_bit_for_bit(kind):
    """:func:`l1sym.zoh.expm_stack` (scipy's compiled expm steps in one loop) gives scipy.linalg.expm's doubles on
    stacks of every branch scipy has: full matrices (its generic branch, with and without squarings), triangular
    ones and diagonal ones (its own special branches), in a stack with leading dimensions, and ones whose squarings
    overflow (inf and NaN where scipy's have them)."""
    import scipy.linalg

    from l1sym.zoh import STACK_MIN, _pade_steps, expm_stack

    rng = np.random.default_rng(3)
    A = rng.normal(size=(3, STACK_MIN, 6, 6)) * np.array([1e-3, 0.3, 20.0])[:, None, None, None]
    A = {
        "full": A,
        "upper": np.triu(A),
        "lower": np.tril(A),
        "diagonal": A * np.eye(6),
        "large": A * 100,
    }[kind]
    assert _pade_steps() is not None  # the fast loop ran (scipy >= 1.13 here), not scipy's own
    with np.errstate(all="ignore"):
        assert np.array_equal(expm_stack(A), scipy.linalg.expm(A), equal_nan=True)
