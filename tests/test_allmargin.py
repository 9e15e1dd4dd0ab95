"""The margin engine for any loop (l1sym.allmargin): published cases, boundary poles, exact delay margins,
structured multi-loop disk margins.

Every reference value names its source.  Published values are compared at the precision they are published
to (half a unit of their last digit); each case is also compared, to 1e-9 relative or better, with an
*independent* computation written here: the loop evaluated from its polynomials (not its state space) on a
dense grid, crossings refined by Brent's method, or a closed form.
"""

import dataclasses
import math
import os
import warnings

import control as ct
import numpy as np
import pytest
import scipy.signal
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import brentq, minimize_scalar

from l1sym import ConfigError, DimensionError
from l1sym.analysis.allmargin import GainCrossover, allmargin, as_loop, mu_bounds, verify_margins
from l1sym.errors import LoopTypeError

s = ct.tf("s")
#: python-control's disk_margins is new in 0.10.2 (installed here; pyproject allows 0.10.1): the comparisons with it
#: are skipped where it is absent, and its MIMO branch needs slycot (a dependency).
HAS_PC_DISK = hasattr(ct, "disk_margins")


# -- independent references ---------------------------------------------------------------------------------------
class PolyLoop:
    """``L = num / den`` in s (``dt = 0``) or z (``dt > 0``), evaluated by ``np.polyval`` (no state space)."""

    def __init__(self, num, den, dt=0.0):
        self.num, self.den, self.dt = np.atleast_1d(np.squeeze(num)), np.atleast_1d(np.squeeze(den)), dt
        # Horner in extended precision (x86 long double, 64-bit mantissa): an ill-conditioned polynomial (ZOH poles
        # clustered at z = 1) loses ~1e-9 in double, ~1e-12 here
        self._num, self._den = self.num.astype(np.clongdouble), self.den.astype(np.clongdouble)

    def __call__(self, w):
        w = np.asarray(w, dtype=np.longdouble)
        x = 1j * w if self.dt == 0 else np.exp(1j * w * np.longdouble(self.dt))
        with np.errstate(all="ignore"):
            v = np.polyval(self._num, x) / np.polyval(self._den, x)
        return v.astype(complex)

    def grid(self):
        top = math.pi / self.dt if self.dt else 1e4
        w = np.concatenate([np.logspace(-4.00013, math.log10(top), 150_001), np.linspace(1e-4, top, 30_001)])
        w = np.unique(w)
        return w[np.isfinite(self(w))]

    def crossings(self, f):
        w = self.grid()
        v = f(w)
        idx = np.flatnonzero(np.sign(v[:-1]) * np.sign(v[1:]) < 0)
        out = []
        for i in idx:
            a, b = w[i], w[i + 1]
            if abs(self(a)) > 1e6 or abs(self(b)) > 1e6:  # a pole between the points, not a root
                continue
            out.append(brentq(f, a, b, xtol=1e-15, rtol=1e-15))
        return out

    def phase_crossovers(self):
        """[(omega, -1 / L)] where L is real and negative (the Nyquist frequency of a discrete loop included)."""
        ws = self.crossings(lambda w: self(w).imag) + ([math.pi / self.dt] if self.dt else [])
        return [(w, -1.0 / self(w).real) for w in ws if self(w).real < 0]

    def gain_crossovers(self):
        """[(omega, PM deg)]."""
        return [
            (w, (180.0 + math.degrees(np.angle(self(w))) + 180.0) % 360.0 - 180.0)
            for w in self.crossings(lambda w: np.abs(self(w)) - 1.0)
        ]

    def disk_alpha(self):
        """1 / max |S - 1/2| on the dense grid, the peak refined between its neighbours."""
        w = self.grid()
        dev = np.abs(1.0 / (1.0 + self(w)) - 0.5)
        k = int(np.nanargmax(dev))
        f = lambda t: -float(abs(1.0 / (1.0 + self(t)) - 0.5))  # noqa: E731
        lo, hi = w[max(k - 1, 0)], w[min(k + 1, w.size - 1)]
        best = max(dev[k], -minimize_scalar(f, bounds=(lo, hi), method="bounded", options={"xatol": 1e-13}).fun)
        if self.dt == 0:
            best = max(best, abs(1.0 / (1.0 + self(1e12)) - 0.5))  # omega -> inf
        return 1.0 / best


def zoh(num, den, dt):
    """ZOH discretisation of a continuous TF by scipy (as python-control's ``sample`` does), as a PolyLoop."""
    nd, dd, _ = scipy.signal.cont2discrete((num, den), dt, method="zoh")
    return PolyLoop(nd, dd, dt)


def rel(a, b):
    return abs(a - b) / abs(b)


def published(value, text):
    """``value`` agrees with a published number ``text`` to half a unit of its last digit."""
    decimals = len(text.split(".")[1]) if "." in text else 0
    return abs(value - float(text)) <= 0.5 * 10.0**-decimals * (1 + 1e-9)


# -- MATLAB's allmargin / diskmargin example ---------------------------------------------------------------------------
def test_matlab_allmargin_example():
    """MATLAB ``allmargin`` reference page, "Stability Margins of a Transfer Function": L = 25/(s^3+10s^2+10s+10),
    GainMargin 3.6000 at GMFrequency 3.1623, PhaseMargin 29.1104 at PMFrequency 1.7844, DelayMargin 0.2847."""
    r = allmargin(ct.tf(25, [1, 10, 10, 10]), verify=True)
    # closed forms: Im den(j w) = 10 w - w^3 = 0 at w = sqrt(10), where den = 10 - 100 = -90: GM = 90 / 25
    assert rel(r.gain_margin, 3.6) < 1e-12 and rel(r.gain_margin_rad_s, math.sqrt(10)) < 1e-12
    # |den(j w)|^2 = 625 with x = w^2:  x^3 + 80 x^2 - 100 x - 525 = 0
    x = max(v.real for v in np.roots([1, 80, -100, -525]) if abs(v.imag) < 1e-12 and v.real > 0)
    wc = math.sqrt(x)
    den = complex(10 - 10 * x, 10 * wc - wc**3)
    pm = 180.0 + math.degrees(np.angle(25.0 / den))
    assert rel(r.crossover_rad_s, wc) < 1e-12 and rel(r.phase_margin_deg, pm) < 1e-10
    assert rel(r.delay_margin_s, math.radians(pm) / wc) < 1e-10
    for key, text in (
        ("gain_margin", "3.6000"),
        ("gain_margin_rad_s", "3.1623"),
        ("phase_margin_deg", "29.1104"),
        ("crossover_rad_s", "1.7844"),
        ("delay_margin_s", "0.2847"),
    ):
        assert published(getattr(r, key), text), key
    assert r.internally_stable is True and r.gain_margin_lower == 0.0
    assert all(v.ok for v in r.verification) and len(r.verification) >= 5


def test_matlab_diskmargin_example():
    """Disk margin of the same loop: alpha 0.458093 (the value this task was given, from MATLAB's diskmargin page);
    python-control's margin_test.py test_siso_disk_margin: 0.46, 4.05 dB, 25.8 deg (atol 0.1).  Reference: the
    dense polynomial computation below, and python-control's disk_margins on a grid dense at the peak."""
    r = allmargin(ct.tf(25, [1, 10, 10, 10]))
    d = r.disk_margin
    ref = PolyLoop([25], [1, 10, 10, 10]).disk_alpha()
    assert rel(d.alpha, ref) < 1e-9
    assert rel(d.alpha, 0.458093) < 1e-6
    assert abs(20 * math.log10(d.gain_range[1]) - 4.05) < 0.01 and abs(d.phase_deg - 25.8) < 0.05
    if not HAS_PC_DISK:
        pytest.skip("control.disk_margins is absent (python-control < 0.10.2)")
    omega = np.concatenate([np.logspace(-1, 2, 1001), d.rad_s * (1 + np.linspace(-1e-3, 1e-3, 2001))])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pc, _, _ = ct.disk_margins(ct.tf(25, [1, 10, 10, 10]), np.sort(omega), skew=0.0)
    assert rel(d.alpha, float(pc)) < 1e-6


# -- python-control's margin tests (control/tests/margin_test.py) -----------------------------------------------------
def test_python_control_tsys_gain_margin_2():
    """tsys 1/(s^3+2s^2+3s+4): (gm, pm, ...) = (2., inf, 0.4170, 1.7321, nan, 1.6620); closed form: Im den(j w) = 0
    at w = sqrt(3) where den = 4 - 6 = -2."""
    r = allmargin(ct.tf([1], [1, 2, 3, 4]))
    assert rel(r.gain_margin, 2.0) < 1e-12 and rel(r.gain_margin_rad_s, math.sqrt(3)) < 1e-12
    assert r.phase_margin_deg == math.inf and r.gain_crossovers == () and r.delay_margin_s == math.inf
    assert r.to_dict()["phase_margin_deg"] is None and r.to_dict()["delay_margin_s"] is None  # JSON: null


def test_python_control_three_gain_crossovers():
    """tsys 8.75(4s^2+0.4s+1)/((100s+1)(s^2+0.22s+1)(s^2/100+0.008s+1)), returnall: GM [2.2716] at [10.0053],
    PM [97.5941, -157.7844, 134.7359] at [0.0850, 0.9373, 1.0919], compared there with atol 1.5e-2.  The exact
    values (polynomial reference, and python-control's own code) are 97.59398, -157.78448, 134.73257: the table
    is off by 1.2e-4, 8e-5 and 3.3e-3 deg, so it is compared here at python-control's tolerance."""
    num = 8.75 * np.array([4, 0.4, 1.0])
    den = np.polymul(np.polymul([100, 1], [1, 0.22, 1]), [1 / 100.0, 0.008, 1])
    r = allmargin(ct.tf(num, den), verify=True)
    ref = PolyLoop(num, den)
    gcs = ref.gain_crossovers()
    assert len(r.gain_crossovers) == 3
    for mine, (w, pm) in zip(r.gain_crossovers, gcs):
        assert rel(mine.rad_s, w) < 1e-10 and rel(mine.phase_margin_deg, pm) < 1e-10
    for c, pm, w in zip(r.gain_crossovers, [97.5941, -157.7844, 134.7359], [0.0850, 0.9373, 1.0919]):
        assert abs(c.phase_margin_deg - pm) < 1.5e-2 and abs(c.rad_s - w) < 1.5e-2
    np.testing.assert_allclose(
        [c.phase_margin_deg for c in r.gain_crossovers], [97.59398, -157.78448, 134.73257], atol=5e-6
    )
    assert r.phase_margin_deg == r.gain_crossovers[0].phase_margin_deg  # the smallest |PM|
    gm_ref = [k for _, k in ref.phase_crossovers() if k > 1]
    assert rel(r.gain_margin, min(gm_ref)) < 1e-10
    assert published(r.gain_margin, "2.2716") and published(r.gain_margin_rad_s, "10.0053")
    assert all(v.ok for v in r.verification)


def test_python_control_gain_margin_300_nonminimum_phase():
    """tsys 0.01(10-s)/((2+s)(1+s)): (300.0, inf, 0.9917, 5.6569, nan, 2.3171)."""
    num, den = 0.01 * np.array([-1.0, 10.0]), np.polymul([1, 2], [1, 1])
    r = allmargin(ct.tf(num, den))
    ((w, k),) = PolyLoop(num, den).phase_crossovers()
    assert rel(r.gain_margin, k) < 1e-10 and rel(r.gain_margin, 300.0) < 1e-10
    assert published(r.gain_margin_rad_s, "5.6569") and r.phase_margin_deg == math.inf


@pytest.mark.slow
@pytest.mark.parametrize(
    "case",
    [
        # (continuous num, den, Ts, published [gm, pm, wpc, wgc] of test_stability_margins_discrete, the rtol that test
        # compares them with (some published digits are truncated: gh-523 b's wpc 9.7635855 is given as 9.76358), and
        # the tolerance against the extended-precision reference: 1e-9, or 5e-9 for gh-523 b, whose fourth-order
        # polynomial has poles at 0.999, 0.95 and 0.9995 +- 0.0009j (python-control marks it poly_is_inaccurate):
        # its double-precision realisation resolves L to ~2e-9)
        ("gh-465", [2], [1, 3, 2, 0], 1e-2, [2.955761, 32.398492, 1.403725, 0.749367], 1e-5, 1e-9),
        ("2/(s+1)^3", [2], [1, 3, 3, 1], 0.1, [3.4927, 65.4212, 1.6283, 0.76625], 1e-4, 1e-9),
        (
            "gh-523 a",
            [1.1 * 4 * np.pi**2],
            [1, 2 * 0.2 * 2 * np.pi, 4 * np.pi**2],
            0.05,
            [2.3842, 18.161, 11.712, 8.7478],
            1e-4,
            1e-9,
        ),
        (
            "gh-523 b",
            [5e4],
            [1.0, 101.0, 10101.0, 10100.0, 10000.0],
            1e-3,
            [18.8766, 26.3564, 9.76358, 2.32933],
            1e-5,
            5e-9,
        ),
    ],
    ids=lambda c: c[0] if isinstance(c, tuple) else None,
)
def test_python_control_discrete_zoh_cases(case):
    """test_stability_margins_discrete: TransferFunction(num, den).sample(dt) (ZOH); gm, pm, wpc, wgc against the
    published values at that test's rtol (gh-465 also to all 7 published digits: GM 2.955761, PM 32.398492), and
    against the extended-precision polynomial reference."""
    name, num, den, dt, pub, pc_rtol, tol = case
    r = allmargin(ct.tf(num, den).sample(dt), verify=True)
    ref = zoh(num, den, dt)
    gm_ref = min(k for _, k in ref.phase_crossovers() if k > 1)
    ((wc, pm_ref),) = ref.gain_crossovers()
    assert rel(r.gain_margin, gm_ref) < tol and rel(r.phase_margin_deg, pm_ref) < tol
    assert rel(r.crossover_rad_s, wc) < tol
    for key, value in zip(("gain_margin", "phase_margin_deg", "gain_margin_rad_s", "crossover_rad_s"), pub):
        assert rel(getattr(r, key), value) < pc_rtol, (key, getattr(r, key), value)
    if name == "gh-465":
        assert published(r.gain_margin, "2.955761") and published(r.phase_margin_deg, "32.398492")
    assert all(v.ok for v in r.verification), [v for v in r.verification if not v.ok]


def test_continuous_twin_of_gh465_has_the_closed_form_gain_margin():
    """2/(s^3+3s^2+2s): Im den(j w) = 2w - w^3 = 0 at w = sqrt(2), den = -3 w^2 = -6: GM = 3 (exact)."""
    r = allmargin(ct.tf([2], [1, 3, 2, 0]))
    assert rel(r.gain_margin, 3.0) < 1e-12 and rel(r.gain_margin_rad_s, math.sqrt(2)) < 1e-12
    assert r.gain_margin_lower == 0.0  # an integrator: stable down to gain 0


# -- Bavafi-Toosi's type-k loops (python-control margin_test.py, tsys_zmoresystems) ------------------------------------
def test_type1_loop():
    """'type1' (s+0.1)/(s(s+1)): margin() = (inf, 144.9032, nan, 0.3162).  Closed form: |L| = 1 at w^4 = 0.01,
    PM = 90 + atan(10 w) - atan(w)."""
    r = allmargin((s + 0.1) / s / (s + 1), verify=True)
    w = 0.1**0.5
    pm = 90 + math.degrees(math.atan(10 * w) - math.atan(w))
    assert r.gain_margin == math.inf and r.gain_margin_lower == 0.0
    assert rel(r.crossover_rad_s, w) < 1e-12 and rel(r.phase_margin_deg, pm) < 1e-12
    assert published(r.phase_margin_deg, "144.9032") and published(r.crossover_rad_s, "0.3162")
    assert all(v.ok for v in r.verification)


def test_type2_loop_gain_margin_unbounded_both_ways():
    """'type2' (s+0.1)/(s^2(s+1)): margin() = (inf, 44.4594, nan, 0.7907).  The closed loop s^3 + s^2 + k s + 0.1 k
    is stable for every k > 0 (Routh: k > 0.1 k), so no gain margin either way (MATLAB reports 0, the gain at the
    double integrator's w = 0)."""
    r = allmargin((s + 0.1) / s**2 / (s + 1), verify=True)
    assert r.gain_margin == math.inf and r.gain_margin_lower == 0.0
    ((w, pm),) = PolyLoop([1, 0.1], [1, 1, 0, 0]).gain_crossovers()
    assert rel(r.phase_margin_deg, pm) < 1e-10
    # the published 44.4594 is 7e-5 off the exact 44.45933 (python-control compares with atol 1e-4)
    assert abs(r.phase_margin_deg - 44.4594) < 1e-4 and abs(r.crossover_rad_s - 0.7907) < 1e-4
    assert all(v.ok for v in r.verification)


def test_type3_loop_lower_gain_margin():
    """'type3' (s+0.1)^2/(s^3(s+1)): margin() = (0.0626, 37.1748, 0.1119, 0.7951) (atol 1.5e-3).  Closed form:
    2 atan(10 w) - atan(w) = 90 deg at 80 w^2 = 1, where L = -16: lower GM 1/16 = 0.0625 exactly."""
    r = allmargin((s + 0.1) * (s + 0.1) / s**3 / (s + 1), verify=True)
    assert rel(r.gain_margin_lower, 1 / 16) < 1e-12 and rel(r.gain_margin_lower_rad_s, 80**-0.5) < 1e-12
    assert r.gain_margin == math.inf
    ((w, pm),) = PolyLoop(np.polymul([1, 0.1], [1, 0.1]), [1, 1, 0, 0, 0]).gain_crossovers()
    assert rel(r.phase_margin_deg, pm) < 1e-10
    # published 37.1748 at 0.7951 with atol 1.5e-3 (the exact PM is 37.17463)
    assert abs(r.phase_margin_deg - 37.1748) < 1.5e-3 and abs(r.crossover_rad_s - 0.7951) < 1.5e-3
    assert all(v.ok for v in r.verification)


@pytest.mark.slow
@pytest.mark.parametrize(
    "name, num, den, tol", [("type1", [1, 0.1], [1, 1, 0], 1e-9), ("type3", [1, 0.2, 0.01], [1, 1, 0, 0, 0], 1e-5)]
)
def test_type_k_loops_sampled(name, num, den, tol):
    """ZOH at Ts = 0.01 (poles on |z| = 1 at z = 1), sampled as a TF as python-control's tests do, against the
    extended-precision polynomial reference; the old engine reported fake lower gain margins here (4.4e-11 and
    8.1e-5; the truth is 0 and ~1/16).  tol for type3: its TF has a triple pole at z = 1 that the rounding of the
    coefficients scatters by 4e-5, and at the lower phase crossover |z - 1| = 1e-3, so cond(zI - A) ~ 1e9 and a
    double-precision realisation resolves L to ~2e-6 (the margin of that TF, computed to 50 digits, is
    0.0625731745; the engine gives 0.0625730411).  Sampled in state space instead, the engine agrees with a
    50-digit computation to 3e-15 (0.0625752853), and it is that system the TF rounds by 3.4e-5."""
    dt = 0.01
    r = allmargin(ct.tf(num, den).sample(dt), verify=True)
    ref = zoh(num, den, dt)
    pcs = [(w, k) for w, k in ref.phase_crossovers() if w > 0.05]  # beyond the scattered copies of the pole
    assert rel(r.gain_margin, min(k for _, k in pcs if k > 1)) < tol
    below = [k for _, k in pcs if k < 1]
    assert r.gain_margin_lower == (pytest.approx(max(below), rel=tol) if below else 0.0)
    ((wc, pm),) = ref.gain_crossovers()
    assert rel(r.phase_margin_deg, pm) < tol
    assert all(v.ok for v in r.verification)
    rs = allmargin(ct.ss(ct.tf(num, den)).sample(dt), verify=True)
    for key in ("gain_margin", "phase_margin_deg"):
        assert rel(getattr(rs, key), getattr(r, key)) < 1e-4
    if below:
        assert rel(rs.gain_margin_lower, 0.0625752853301571) < 1e-12
    assert all(v.ok for v in rs.verification)


# -- poles on the stability boundary --------------------------------------------------------------------------------
def test_discrete_integrator_loop():
    """0.1/(z - 1) (the old engine raised TypeError): closed-loop pole 1 - 0.1 k reaches -1 at k = 20, at the
    Nyquist frequency; |e^{j th} - 1| = 0.1 at th = 2 asin(0.05), PM = 90 - th/2 (deg)."""
    dt = 0.01
    r = allmargin(ct.tf([0.1], [1, -1], dt), verify=True)
    th = 2 * math.asin(0.05)
    assert rel(r.gain_margin, 20.0) < 1e-12 and rel(r.gain_margin_rad_s, math.pi / dt) < 1e-12
    assert r.gain_margin_lower == 0.0
    assert rel(r.crossover_rad_s, th / dt) < 1e-12
    assert rel(r.phase_margin_deg, 90 - math.degrees(th) / 2) < 1e-12
    assert rel(r.disk_margin.alpha, PolyLoop([0.1], [1, -1], dt).disk_alpha()) < 1e-9
    assert r.open_loop_boundary_poles_rad_s == (0.0,)
    assert all(v.ok for v in r.verification)


@pytest.mark.slow
def test_undamped_plant_loop():
    """2(s + 0.5)/(s^2 + 1): closed loop s^2 + 2k s + 1 + k is stable for every k > 0 (GM unbounded: None, never
    1e16); |L| = 1 at w = sqrt(6) where L = -0.2 - 0.4 sqrt(6) j: PM = atan(2 sqrt 6) = 78.463 deg; alpha
    1.57230 against the dense polynomial reference."""
    L = 2 * (s + 0.5) / (s**2 + 1)
    r = allmargin(L, verify=True)
    assert r.gain_margin == math.inf and r.gain_margin_lower == 0.0 and r.gain_margin_db == math.inf
    assert rel(r.crossover_rad_s, math.sqrt(6)) < 1e-12
    assert rel(r.phase_margin_deg, math.degrees(math.atan(2 * math.sqrt(6)))) < 1e-12
    assert published(r.phase_margin_deg, "78.463")
    ref = PolyLoop([2, 1], [1, 0, 1]).disk_alpha()
    assert rel(r.disk_margin.alpha, ref) < 1e-9 and published(r.disk_margin.alpha, "1.57230")
    assert r.open_loop_boundary_poles_rad_s == (pytest.approx(1.0, rel=1e-12),)
    assert all(v.ok for v in r.verification)
    # and sampled (poles e^{+-j Ts} on the unit circle)
    rd = allmargin(L.sample(0.1), verify=True)
    refd = zoh([2, 1], [1, 0, 1], 0.1)
    assert rel(rd.gain_margin, min(k for _, k in refd.phase_crossovers() if k > 1)) < 1e-9
    assert rel(rd.phase_margin_deg, refd.gain_crossovers()[0][1]) < 1e-9
    assert rel(rd.disk_margin.alpha, refd.disk_alpha()) < 1e-9
    assert all(v.ok for v in rd.verification)


@pytest.mark.slow
def test_double_integrator_loop():
    """(s + 0.5)/s^2: closed loop s^2 + k s + 0.5 k stable for all k > 0; |L| = 1 at w^2 = (1 + sqrt 2)/2,
    PM = atan(2 w).  Sampled at 0.1 s (a Jordan block at z = 1): against the polynomial reference and a
    brute-force gain scan by eigenvalues."""
    r = allmargin((s + 0.5) / s**2, verify=True)
    w = math.sqrt((1 + math.sqrt(2)) / 2)
    assert r.gain_margin == math.inf and r.gain_margin_lower == 0.0
    assert rel(r.phase_margin_deg, math.degrees(math.atan(2 * w))) < 1e-12
    assert rel(r.disk_margin.alpha, PolyLoop([1, 0.5], [1, 0, 0]).disk_alpha()) < 1e-9
    assert all(v.ok for v in r.verification)
    Ld = ((s + 0.5) / s**2).sample(0.1)
    rd = allmargin(Ld, verify=True)
    ref = zoh([1, 0.5], [1, 0, 0], 0.1)
    assert rel(rd.gain_margin, min(k for _, k in ref.phase_crossovers() if k > 1)) < 1e-9
    assert rel(rd.disk_margin.alpha, ref.disk_alpha()) < 1e-9
    loop = as_loop(Ld)
    ks = np.geomspace(1.0, 100.0, 4001)
    first = next(k for k in ks if not loop.stable(k))
    assert first == pytest.approx(rd.gain_margin, rel=2e-3)
    assert all(v.ok for v in rd.verification)


def test_tustin_zero_at_nyquist_gives_no_fake_gain_margin():
    """1/(s + 1) by Tustin at 0.1 s: L(z) = 0.0476 (z + 1)/(z - 0.905), whose zero at z = -1 makes L(-1) rounding
    noise; the closed-loop pole (0.905 - 0.0476 k)/(1 + 0.0476 k) stays inside for every k > 0: GM unbounded (None,
    not -1/L(-1) ~ 1e16).  |L(1)| = 1 exactly: a crossover at omega = 0, PM 180 (as MATLAB reports such ends), and
    max |S - 1/2| = 1/2: alpha 2, gain range [0, inf)."""
    r = allmargin(ct.c2d(ct.ss(ct.tf(1, [1, 1])), 0.1, "tustin"), verify=True)
    assert r.gain_margin == math.inf and r.gain_margin_lower == 0.0
    assert r.gain_crossovers == (GainCrossover(rad_s=0.0, phase_margin_deg=180.0, delay_margin_s=math.inf),)
    assert r.disk_margin.alpha == 2.0 and r.disk_margin.gain_range == (0.0, math.inf)
    assert r.to_dict()["disk_margin"]["gain_range"] == [0.0, None]  # JSON: null for the unbounded end
    assert all(v.ok for v in r.verification)


def test_zero_on_the_boundary_and_unit_feedthrough():
    """s/(s + 1): closed-loop pole -1/(1 + k), stable for every k > 0 though a large gain drives it onto the zero at
    s = 0 (GM None); |L(inf)| = 1: any delay makes the loop neutral, DM 0 at omega = inf, and the Pade check says it
    does not apply (ok False, with the reason)."""
    r = allmargin(ct.tf([1, 0], [1, 1]), verify=True)
    assert r.gain_margin == math.inf and r.delay_margin_s == 0.0
    assert r.gain_crossovers[-1].rad_s == math.inf
    bad = [v for v in r.verification if not v.ok]
    assert len(bad) == 1 and "neutral" in bad[0].reason


def test_nyquist_point_caveat_of_a_discrete_delay_margin():
    """Loop-at-a-time channel 0 of the satellite with C = [1 -2; 0 1], ZOH at 0.1 s: |L| = 1.68 at the Nyquist
    frequency, where a delay acts too and PM / omega (1.93 samples) does not see it: one whole sample of delay
    (z^-1, eigenvalues here) already destabilises.  The engine says so in ``notes`` and reports the whole-sample
    bound, one sample, which its verification confirms (0 samples stable, 1 unstable) -- as an estimate."""
    L = ct.c2d(satellite(np.array([[1.0, -2.0], [0.0, 1.0]])), 0.1)
    ch = allmargin(L, verify=True).channels[0]
    assert "Nyquist frequency" in ch.evidence and "unstable with 1" in ch.evidence
    loop = as_loop(L).channel(0)
    assert loop.with_sample_delay(1).stability() > 1.0 > loop.stability()
    assert ch.delay_margin_s == pytest.approx(0.1, rel=1e-12) and ch.delay_margin_freq_s > 0.19
    (dm_check,) = [v for v in ch.verification if v.what.startswith("delay margin")]
    assert dm_check.ok and dm_check.estimate and "not verified" in dm_check.what


def test_open_loop_unstable_needs_a_minimum_gain():
    """2/(s - 1): closed loop s - 1 + 2k is stable for k > 1/2 only: lower GM 0.5 at w = 0, upper unbounded."""
    r = allmargin(ct.tf([2], [1, -1]), verify=True)
    assert r.open_loop_unstable_poles == 1
    assert rel(r.gain_margin_lower, 0.5) < 1e-12 and r.gain_margin_lower_rad_s == 0.0
    assert r.gain_margin == math.inf
    assert all(v.ok for v in r.verification)


@pytest.mark.parametrize("L", [ct.tf([0.5], [1, -1]), ct.tf([0.1], [1, -1.2], 0.1)], ids=["continuous", "discrete"])
def test_unstable_nominal_loop_gives_null_margins(L):
    r = allmargin(L, verify=True)
    assert r.internally_stable is False
    for key in (
        "gain_margin",
        "gain_margin_lower",
        "phase_margin_deg",
        "delay_margin_s",
        "disk_margin",
        "crossover_rad_s",
    ):
        assert getattr(r, key) is None  # not computed
    assert r.verification == () and "not internally stable" in r.evidence


# -- the exact delay margin of a sampled-data loop --------------------------------------------------------------------
def _zoh_terms(A, B, T):
    """``e^{A T}`` and ``int_0^T e^{A s} ds B`` by one exponential (Van Loan), written here independently."""
    import scipy.linalg

    n, m = A.shape[0], B.shape[1]
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A
    M[:n, n:] = B
    E = scipy.linalg.expm(M * T)
    return E[:n, :n], E[:n, n:]


def sampled_loop_with_delay(A, B, C, K, dt):
    """A continuous plant (A, B, C), ZOH at dt, static feedback u = -K y, and an exact input delay tau
    (tau = d dt + delta: u_{k-d-1} acts on [t_k, t_k + delta), u_{k-d} on [t_k + delta, t_{k+1})).
    Returns L(z) and delay_model(tau, channel)."""
    n = A.shape[0]
    Phi, Gam = _zoh_terms(A, B, dt)
    L = (Phi, Gam, K * C, np.zeros((1, 1)), dt)

    def delay_model(tau, channel=0):
        d = int(math.floor(tau / dt + 1e-12))
        delta = tau - d * dt
        E, G0 = _zoh_terms(A, B, dt - delta)
        _, Gd = _zoh_terms(A, B, delta)
        G1 = E @ Gd
        N = n + d + 1  # state [x; u_{k-1}; ...; u_{k-d-1}]
        Acl = np.zeros((N, N))
        u_row = np.zeros((1, N))
        u_row[0, :n] = -K * C[0]  # u_k = -K C x_k
        Acl[:n, :n] = Phi
        if d == 0:
            Acl[:n] += G0 @ u_row
        else:
            Acl[:n, n + d - 1] += G0[:, 0]
        Acl[:n, n + d] += G1[:, 0]
        Acl[n] = u_row
        for i in range(1, d + 1):
            Acl[n + i, n + i - 1] = 1.0
        return Acl

    return L, delay_model


def rho(A):
    return float(np.max(np.abs(np.linalg.eigvals(A))))


@pytest.mark.slow
def test_exact_delay_margin_of_a_sampled_second_order_loop():
    """1/(s(s + 1)) under u = -0.5 y, ZOH at 0.1 s: the closed loop is stable at 0.999 DM and unstable at 1.001 DM
    of exact (fractional) input delay, stable on a scan of [0, DM), and PM / omega differs from it."""
    A, B, C = np.array([[0.0, 1.0], [0.0, -1.0]]), np.array([[0.0], [1.0]]), np.array([[1.0, 0.0]])
    L, model = sampled_loop_with_delay(A, B, C, 0.5, 0.1)
    r = allmargin(L, delay_model=model, verify=True)
    dm = r.delay_margin_s
    assert rho(model(0.999 * dm)) < 1 < rho(model(1.001 * dm))
    assert rho(model(dm * (1 - 1e-9))) < 1 < rho(model(dm * (1 + 1e-9)))
    assert all(rho(model(t)) < 1 for t in np.linspace(0, 0.999 * dm, 200))
    assert r.delay_margin_method.startswith("exact") and r.delay_margin_freq_s != dm
    assert abs(dm - r.delay_margin_freq_s) < 0.1 * 0.1  # within a tenth of a sample of the frequency estimate
    assert all(v.ok for v in r.verification)


@pytest.mark.slow
@pytest.mark.parametrize("K, dt", [(0.5, 0.1), (3.0, 0.05), (0.05, 0.02)])
def test_crossing_delay_margin_is_exact_and_cheap_for_long_margins(K, dt):
    """crossing_delay_margin (the fractional-delay loop L_delta, whole samples as z^-k) against the closed loop
    with the delay line written out here: stable at 0.999 DM, unstable at 1.001 DM -- for 6.5, 25 and 1522
    samples of margin (the last one a scan of closed-loop spectral radii would not decide)."""
    from l1sym.analysis.allmargin import crossing_delay_margin

    A, B, C = np.array([[0.0, 1.0], [0.0, -1.0]]), np.array([[0.0], [1.0]]), np.array([[1.0, 0.0]])
    L, model = sampled_loop_with_delay(A, B, C, K, dt)
    Phi, _ = _zoh_terms(A, B, dt)

    def delay_loop(delta, channel):  # state [x; u_{k-1}]: u_{k-1} acts on [t_k, t_k + delta)
        E, G0 = _zoh_terms(A, B, dt - delta)
        _, Gd = _zoh_terms(A, B, delta)
        Ad = np.block([[Phi, E @ Gd], [np.zeros((1, 3))]])
        return Ad, np.vstack([G0, [[1.0]]]), np.hstack([K * C, [[0.0]]]), np.zeros((1, 1)), dt

    dm, ev = crossing_delay_margin(delay_loop, 0, dt)
    assert ev == "" and dm is not None
    assert rho(model(0.999 * dm)) < 1 < rho(model(1.001 * dm))
    assert dm == pytest.approx(allmargin(L).delay_margin_s, rel=0.1)  # near PM / omega, not equal to it


@pytest.mark.slow
@pytest.mark.parametrize("law", ["original", "dcgain"])
def test_exact_delay_margin_of_the_seed_loops(seed, law):
    """The seed (default_config) loops: stable at 0.999 DM, unstable at 1.001 DM of exact input delay, the loop
    rebuilt by linearize(controller, tau=...) (not by the delay model the margin came from).  PM / omega is
    non-conservative for original (1.7e-7 s too large) and conservative for dcgain (4.3e-6 s too small)."""
    from l1sym import controller_from_config
    from l1sym.analysis.linearize import linearize
    from l1sym.analysis.margins import margins_config

    e = margins_config(seed, (law,)).laws[law]
    c = controller_from_config(seed, law)
    dm, dmf = e.delay_margin_s, e.delay_margin_freq_s
    r = lambda t: linearize(c, tau=t).spectral_radius()  # noqa: E731
    assert r(0.999 * dm) < 1 < r(1.001 * dm)
    if law == "original":
        assert 1e-7 < dmf - dm < 3e-7
    else:
        assert 3e-6 < dm - dmf < 6e-6


# -- structured multi-loop disk margins -------------------------------------------------------------------------------
def mu_dense(M):
    """max over phi of rho(diag(1, e^{j phi}) M) for each 2x2 M (k, 2, 2): mu for two complex scalar blocks, by
    brute force over 720 phases (the 2x2 eigenvalues in closed form), refined around the best phase."""
    phi = np.linspace(0, 2 * np.pi, 720, endpoint=False)
    e = np.exp(1j * phi)[None, :]
    tr = M[:, 0, 0, None] + e * M[:, 1, 1, None]
    det = e * (M[:, 0, 0] * M[:, 1, 1] - M[:, 0, 1] * M[:, 1, 0])[:, None]
    disc = np.sqrt(tr**2 - 4 * det)
    r = np.maximum(np.abs(tr + disc), np.abs(tr - disc)) / 2
    out = r.max(axis=1)
    for i in np.argsort(-out)[:3]:
        j = int(np.argmax(r[i]))
        f = lambda p: -float(np.max(np.abs(np.linalg.eigvals(np.diag([1, np.exp(1j * p)]) @ M[i]))))  # noqa: B023, E731
        res = minimize_scalar(f, bounds=(phi[j] - 0.009, phi[j] + 0.009), method="bounded", options={"xatol": 1e-12})
        out[i] = max(out[i], -res.fun)
    return out


def true_alpha(loop, w_peak, span):
    """1 / sup mu(S - I/2) by brute force on a dense grid (plus a fine grid around the engine's peak)."""
    w = np.concatenate(
        [
            np.logspace(span[0], span[1], 2001),
            [0.0],
            w_peak * (1 + np.linspace(-1e-3, 1e-3, 401)) if np.isfinite(w_peak) and w_peak > 0 else [],
        ]
    )
    if loop.dt:
        w = w[w <= math.pi / loop.dt]
    Lw = loop.response(w)
    ok = np.all(np.isfinite(Lw), axis=(1, 2))
    M = np.linalg.inv(np.eye(2)[None] + Lw[ok]) - 0.5 * np.eye(2)[None]
    return 1.0 / mu_dense(M).max()


def satellite(K):
    P = ct.ss([[0, 10], [-10, 0]], np.eye(2), [[1, 10], [-10, 1]], 0)
    return P * ct.ss([], [], [], K)


@pytest.mark.slow
def test_satellite_structured_disk_margin_matlab():
    """MATLAB diskmargin page, "Disk Margins of MIMO Feedback Loop": spinning satellite a = 10, C = [1 -2; 0 1],
    Lo = P C: MMo.DiskMargin = LowerBound 0.3754, UpperBound 0.3762, Frequency 0 (python-control margin_test.py
    test_mimo_disk_margin: 0.3754 +- 0.1).  For two channels D-scaling is exact, so both our bounds meet, inside
    MATLAB's bracket.  The unstructured sigma_max bound is 0.0998 (the figure this task quoted), checked against a
    dense evaluation of sigma_max(S - I/2) here."""
    Lo = satellite(np.array([[1.0, -2.0], [0.0, 1.0]]))
    r = allmargin(Lo, verify=True)
    d = r.disk_margin
    assert 0.3754 <= d.alpha <= d.alpha_upper_bound <= 0.3762
    assert d.alpha_upper_bound / d.alpha - 1 < 1e-9
    assert d.rad_s == 0.0
    assert published(d.alpha_unstructured, "0.0998")
    w = np.concatenate([[0.0], np.logspace(-4, 3, 20001)])
    Lw = as_loop(Lo).response(w)
    sig = np.linalg.norm(np.linalg.inv(np.eye(2)[None] + Lw) - 0.5 * np.eye(2)[None], 2, axis=(1, 2))
    assert rel(d.alpha_unstructured, 1.0 / sig.max()) < 1e-9
    truth = true_alpha(as_loop(Lo), d.rad_s, (-3, 3))
    assert d.alpha <= truth * (1 + 1e-9) and truth <= d.alpha_upper_bound * (1 + 1e-6)
    if HAS_PC_DISK:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            pc, _, _ = ct.disk_margins(Lo, np.concatenate([[0.0], np.logspace(-3, 3, 601)]), skew=0.0)
        assert rel(d.alpha, float(pc)) < 1e-6
    # loop-at-a-time: MATLAB's DMo(1), DMo(2): DiskMargin 2, GainMargin [0 Inf], PhaseMargin [-90 90]
    for ch in r.channels:
        assert ch.disk_margin.alpha == pytest.approx(2.0, rel=1e-9) and ch.gain_margin == math.inf
    assert all(v.ok for v in r.verification)
    assert all(v.ok for ch in r.channels for v in ch.verification)


@pytest.mark.slow
@pytest.mark.parametrize("K", [np.eye(2), np.array([[1.0, -2.0], [0.0, 1.0]])], ids=["K=I", "C=[1 -2; 0 1]"])
@pytest.mark.parametrize("dt", [0.0, 0.1], ids=["continuous", "Ts=0.1"])
def test_satellite_bounds_bracket_the_truth(K, dt):
    """Structured alpha: guaranteed <= brute-force truth <= upper bound, within 5 % of each other; the Ts = 0.1 case
    (open-loop poles e^{+-j} on the unit circle) made the old engine raise TypeError for K = I.  K = I is the loop
    of MATLAB's "MIMO Stability Margins for Spinning Satellite" example (its multi-loop value is not quoted here:
    the truth is the brute-force one; there sigma_max and mu meet at 0.09975)."""
    L = satellite(K)
    if dt:
        L = ct.c2d(L, dt)
    r = allmargin(L, verify=True)
    d = r.disk_margin
    assert d.alpha_upper_bound / d.alpha - 1 < 0.05
    truth = true_alpha(as_loop(L), d.rad_s, (-3, 3 if not dt else math.log10(math.pi / dt)))
    assert d.alpha <= truth * (1 + 1e-9) and truth <= d.alpha_upper_bound * (1 + 1e-6)
    assert d.alpha_unstructured <= d.alpha * (1 + 1e-9)
    if dt == 0.0 and np.allclose(K, np.eye(2)):
        assert rel(d.alpha, d.alpha_unstructured) < 1e-7
    if HAS_PC_DISK:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            omega = np.concatenate([[0.0, d.rad_s], np.logspace(-3, math.log10(math.pi / dt) if dt else 3, 2001)])
            pc, _, _ = ct.disk_margins(L, np.unique(omega[omega <= (math.pi / dt if dt else np.inf)]), skew=0.0)
        assert rel(d.alpha, float(pc)) < 1e-5
    assert all(v.ok for v in r.verification)


@pytest.mark.slow
def test_l1_mimo_loop_structured_disk_margin(mimo):
    """The 2-input L1 loop of tests/conftest.py (law dcgain): structured bounds bracket the brute-force truth,
    and margins_config reports the same multi-loop margin with its second-method check."""
    from l1sym.analysis.linearize import linearize_config
    from l1sym.analysis.margins import as_engine_loop, margins_config

    loops = linearize_config(mimo, "dcgain")
    loop = as_engine_loop(loops)
    d = allmargin(loop).disk_margin
    assert d.alpha_upper_bound / d.alpha - 1 < 0.05
    truth = true_alpha(loop, d.rad_s, (-3, math.log10(math.pi / loop.dt)))
    assert d.alpha <= truth * (1 + 1e-9) and truth <= d.alpha_upper_bound * (1 + 1e-6)
    assert d.alpha_unstructured <= d.alpha * (1 + 1e-9)
    rep = margins_config(mimo, ("dcgain",), verify=True).laws["dcgain"]
    assert rep.disk_margin.alpha == pytest.approx(d.alpha, rel=1e-12)
    assert len(rep.channels) == 2
    failed = [v.what for v in rep.verification if not v.ok]
    assert not failed and any("multi-loop" in v.what for v in rep.verification)
    # per-channel exact delay margins: each channel stable at 0.999 DM and unstable at 1.001 DM of its own delay
    from l1sym.analysis.margins import loop_delay_model

    model = loop_delay_model(loops)
    for i, ch in enumerate(rep.channels):
        dm = ch.delay_margin_s
        assert rho(model(0.999 * dm, i)) < 1 < rho(model(1.001 * dm, i))


def test_mu_bounds_of_a_diagonal_and_a_rank_one_matrix():
    """Closed forms: mu(diag(a, b)) = max(|a|, |b|); mu(u v^H) = sum |u_i v_i| (rank one, complex scalar blocks)."""
    b = mu_bounds(np.diag([0.3 + 0.4j, -2.0]))
    assert b.lower == pytest.approx(2.0, rel=1e-12) and b.upper == pytest.approx(2.0, rel=1e-9)
    u, v = np.array([1.0, 2.0j, -0.5]), np.array([0.5, 1.0, 3.0 - 1j])
    b = mu_bounds(np.outer(u, v.conj()))
    exact = float(np.sum(np.abs(u * v)))
    assert b.lower == pytest.approx(exact, rel=1e-9) and b.upper == pytest.approx(exact, rel=1e-6)
    assert b.lower <= b.upper * (1 + 1e-12) <= b.sigma * (1 + 1e-12)


# -- verification is not a rubber stamp, inputs are checked ------------------------------------------------------------
def test_verification_catches_wrong_margins():
    L = ct.tf(25, [1, 10, 10, 10])
    good = allmargin(L)
    bad = dataclasses.replace(
        good,
        gain_margin=good.gain_margin * 1.05,
        phase_margin_deg=good.phase_margin_deg * 1.05,
        delay_margin_s=good.delay_margin_s * 1.05,
        disk_margin=dataclasses.replace(good.disk_margin, alpha=good.disk_margin.alpha * 1.05),
    )
    checks = verify_margins(as_loop(L), bad)
    assert {c.what.split(" ")[0] for c in checks if not c.ok} >= {"gain", "phase", "delay", "disk"}


def test_inputs_are_checked():
    with pytest.raises(DimensionError, match="must be square .* got 1 outputs and 2 inputs"):
        allmargin((np.eye(2), np.eye(2), np.ones((1, 2)), np.zeros((1, 2)), 0.0))
    with pytest.raises(ConfigError, match="dt = True"):
        allmargin(ct.tf([1], [1, 2], True))
    with pytest.raises(LoopTypeError, match="control.StateSpace, control.TransferFunction .* got list"):
        allmargin([1, 2, 3])
    with pytest.raises(ConfigError, match="delay_model and delay_loop are for discrete loops"):
        allmargin(ct.tf([1], [1, 1, 1]), delay_model=lambda tau, ch: np.zeros((1, 1)))


def test_transfer_function_state_space_and_tuple_agree():
    tf = ct.tf(25, [1, 10, 10, 10])
    sys = ct.ss(tf)
    a, b, c = allmargin(tf), allmargin(sys), allmargin((sys.A, sys.B, sys.C, sys.D, 0.0))
    for key in ("gain_margin", "phase_margin_deg", "delay_margin_s"):
        assert (
            getattr(b, key) == getattr(c, key) and rel(getattr(a, key), getattr(b, key)) < 1e-12
        )  # a TF is realised in canonical form, the ss as is


# -- a property: margins do not depend on the state coordinates -------------------------------------------------------
CASES = {
    "matlab": ct.ss(ct.tf(25, [1, 10, 10, 10])),
    "gh-465": ct.ss(ct.tf([2], [1, 3, 2, 0]).sample(0.01)),
    "undamped": ct.ss(2 * (s + 0.5) / (s**2 + 1)),
}
REF = {k: allmargin(v) for k, v in CASES.items()}


@settings(max_examples=12, deadline=None, derandomize=bool(os.environ.get("CI")))
@given(name=st.sampled_from(sorted(CASES)), seed=st.integers(0, 2**32 - 1), spread=st.floats(0.0, 2.0))
def test_margins_invariant_under_similarity(name, seed, spread):
    """T = Q1 diag(10^u) Q2 with cond(T) <= 1e2: GM, PM, DM and alpha of (T^-1 A T, T^-1 B, C T, D) agree to 1e-7."""
    sys = CASES[name]
    rng = np.random.default_rng(seed)
    n = sys.A.shape[0]
    Q1, _ = np.linalg.qr(rng.standard_normal((n, n)))
    Q2, _ = np.linalg.qr(rng.standard_normal((n, n)))
    T = Q1 @ np.diag(10.0 ** rng.uniform(-spread / 2, spread / 2, n)) @ Q2
    Ti = np.linalg.inv(T)
    r = allmargin((Ti @ sys.A @ T, Ti @ sys.B, sys.C @ T, sys.D, sys.dt))
    ref = REF[name]
    for key in ("gain_margin", "phase_margin_deg", "delay_margin_s", "crossover_rad_s"):
        if getattr(ref, key) == math.inf:
            assert getattr(r, key) == math.inf, key
        else:
            assert rel(getattr(r, key), getattr(ref, key)) < 1e-7, key
    assert rel(r.disk_margin.alpha, ref.disk_margin.alpha) < 1e-7


def test_a_loop_gain_of_1e300_has_no_finite_gain_margin():
    """1e300 / (s + 1): the closed-loop pole -1 - 1e300 k is in the left half-plane for every k > 0 (closed form),
    so there is no upper gain margin: a pole beyond 1.8e308 that overflows to inf is not read as unstable (no
    'missed crossing' gain margin, no RuntimeWarning)."""
    from l1sym.analysis.allmargin import as_loop

    loop = as_loop(ct.tf([1e300], [1, 1]))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        r = allmargin(ct.tf([1e300], [1, 1]))
        p = loop.closed_poles(1e9)  # the true pole -1e309 overflows: kept in its half-plane at the largest float
    assert r.gain_margin == math.inf and r.gain_margin_db == math.inf and r.internally_stable
    assert "stays stable for every larger gain" in r.evidence
    assert r.delay_margin_s == pytest.approx(math.pi / 2 / 1e300, rel=1e-9)
    assert p.size == 1 and np.isfinite(p[0]) and p[0].real < 0


# -- the engine's hard loops: each against a reference computed here ---------------------------------------------------
@pytest.mark.parametrize("c, a", [(3e8, 1e4), (1e8, 1e4), (3e6, 1e3)])
def test_a_scaled_transfer_function_has_no_fake_gain_margin(c, a):
    """c / (s + a)^2 as a TransferFunction (its canonical form spans 8 decades): the closed loop
    s^2 + 2a s + a^2 + c k has positive coefficients for every k > 0, so by Routh-Hurwitz it is stable for every
    gain and the upper gain margin is unbounded (the engine once reported 1.06e7, 3.18e7 and 1.06e9 and its
    verification, the same eigenvalue computation, confirmed them).  The closed-loop roots by np.roots agree at
    gains up to 1e12, and the verification now fails a fake finite value."""
    L = ct.tf([c], [1, 2 * a, a * a])
    r = allmargin(L, verify=True)
    assert r.gain_margin == math.inf and r.to_dict()["gain_margin"] is None
    for k in (1e3, 1e6, 1e9, 1e12):
        assert np.all(np.roots([1.0, 2 * a, a * a + c * k]).real < 0)
    assert all(v.ok for v in r.verification), [v.what for v in r.verification if not v.ok]
    (unbounded,) = [v for v in r.verification if v.what.startswith("no upper gain margin")]
    assert "relative degree 2" in unbounded.what and "centroid" in unbounded.what
    fake = dataclasses.replace(r, gain_margin=1.0615086e7)
    (check,) = [v for v in verify_margins(as_loop(L), fake) if v.what.startswith("gain margin")]
    assert not check.ok  # stable beyond the claimed margin: the second method says so


def _simulate_with_delay(num, den, tau, t_final, steps_per_delay=200):
    """u(t) = -y(t - tau), y = L u for L = num / den (scipy's realisation), by steps of h = tau / N: the plant state
    over each step by its exact exponential with u held (a zero-order hold of the delayed feedback).  Returns the
    peak |u| over the first and the last delay interval (the delayed loop's growth, independent of the engine)."""
    import scipy.linalg
    import scipy.signal

    A, B, C, D = scipy.signal.tf2ss(num, den)
    n, h, N = A.shape[0], tau / steps_per_delay, steps_per_delay
    E = scipy.linalg.expm(np.block([[A, B], [np.zeros((1, n + 1))]]) * h)
    Ad, Bd = E[:n, :n], E[:n, n:]
    x = np.ones((n, 1))
    hist_x, hist_u = [np.zeros((n, 1))] * N, [0.0] * N  # zero input before t = 0
    us = []
    for _ in range(int(round(t_final / h))):
        u = -((C @ hist_x[-N]).item() + float(D[0, 0]) * hist_u[-N])
        hist_x.append(x.copy())
        hist_u.append(u)
        us.append(abs(u))
        x = Ad @ x + Bd * u
        if abs(u) > 1e12:
            break
    return max(us[N : 2 * N]), max(us[-N:])


@pytest.mark.parametrize(
    "num, den, taus",
    [([2.0, 0.0], [1.0, 1.0], [0.5, 1.0, 7.0]), ([3.0, 30.0], [1.0, 2.0], [0.1])],
    ids=["2s/(s+1)", "3(s+10)/(s+2)"],
)
def test_a_loop_with_more_than_unit_gain_at_infinite_frequency_has_no_delay_margin(num, den, taus):
    """|L(inf)| = 2 and 3: with any delay tau the closed loop 1 + L(s) e^(-s tau) is of neutral type, with roots
    near Re s = ln|L(inf)| / tau > 0, so the delay margin is 0 (the engine reported 7.2552 s and unbounded).
    Reference: a time simulation of the delayed loop, which grows at every delay tried."""
    r = allmargin(ct.tf(num, den), verify=True)
    assert r.internally_stable and r.delay_margin_s == 0.0
    assert "neutral" in r.evidence and "neutral" in r.delay_margin_method
    for tau in taus:
        first, last = _simulate_with_delay(num, den, tau, t_final=20 * tau)
        assert last > 1e4 * max(first, 1e-300), (tau, first, last)  # |L(inf)|^18 = 2.6e5 and 3.9e8
    (check,) = [v for v in r.verification if v.what.startswith("delay margin")]
    assert check.ok and check.outside > 0  # a right-half-plane root of 1 + L e^(-s tau), found by Newton's method


def test_a_discrete_loop_with_a_pole_at_minus_one_gets_its_whole_sample_bound():
    """0.1 / ((z + 1)(z - 0.5)), Ts 0.1: PM / omega is 1.558 samples, but one whole sample of delay already gives
    a closed-loop spectral radius of 1.060 (the roots of z (z + 1)(z - 0.5) + 0.1, by np.roots here).  The Nyquist
    end, where the pole removes |L(-1)| from the grid, is checked too: the delay margin is 1 sample, with the
    reason in the notes."""
    z = ct.tf([1.0, 0.0], [1.0], 0.1)
    r = allmargin(0.1 / ((z + 1) * (z - 0.5)), verify=True)
    den = np.polymul([1.0, 1.0], [1.0, -0.5])
    assert max(abs(np.roots(np.polyadd(den, [0.1])))) < 1.0
    rho1 = max(abs(np.roots(np.polyadd(np.polymul(den, [1.0, 0.0]), [0.1]))))
    assert rho1 == pytest.approx(1.060, abs=5e-4)
    assert r.delay_margin_freq_s / 0.1 == pytest.approx(1.558, abs=5e-4)
    assert r.delay_margin_s == pytest.approx(0.1, rel=1e-12) and r.delay_margin_samples == pytest.approx(1.0)
    assert "pole at z = -1" in r.evidence and "below one sample" in r.evidence
    (check,) = [v for v in r.verification if v.what.startswith("delay margin")]
    assert check.ok and check.estimate and check.outside == pytest.approx(rho1, rel=1e-9)


def _tangent_loop(eps, zeta=0.01, w0=10.0):
    """a w0^2 / (s^2 + 2 zeta w0 s + w0^2) with its resonance peak |L| = 1 + eps."""
    a = (1 + eps) * 2 * zeta * math.sqrt(1 - zeta**2)
    return a, ct.tf([a * w0**2], [1.0, 2 * zeta * w0, w0**2])


@pytest.mark.parametrize("eps", [1e-6, 1e-5, 3e-5])
def test_tangent_crossovers_are_found_and_verified(eps):
    """A resonance peak just above 1: |L|^2 = 1 is a quadratic in x = w^2, x^2 - 2 w0^2 (1 - 2 zeta^2) x +
    w0^4 (1 - a^2) = 0, whose two roots are crossovers 3e-4 rad/s apart at eps = 1e-6 (9.998859 and 9.999141, which
    the grid once missed, reporting an unbounded delay margin).  The phase margins come from the closed form of
    the phase, the delay margin is the smaller PM / omega, and the delayed closed loop's root (Newton's method on
    s^2 + 2 zeta w0 s + w0^2 + a w0^2 e^(-s tau), from j omega) is just left of the axis below it and just right
    above it.  The verification's steps fit inside the window (at eps = 3e-5 it once tested +-1 % and failed)."""
    zeta, w0 = 0.01, 10.0
    a, L = _tangent_loop(eps)
    r = allmargin(L, verify=True)
    x = np.roots([1.0, -2 * w0**2 * (1 - 2 * zeta**2), w0**4 * (1 - a * a)])
    ws = np.sort(np.sqrt(x.real))
    if eps == 1e-6:
        np.testing.assert_allclose(ws, [9.998859, 9.999141], atol=5e-7)
    assert len(r.gain_crossovers) == 2
    np.testing.assert_allclose([c.rad_s for c in r.gain_crossovers], ws, rtol=1e-10)
    pm = [180.0 - math.degrees(math.atan2(2 * zeta * w0 * w, w0**2 - w * w)) for w in ws]
    np.testing.assert_allclose([c.phase_margin_deg for c in r.gain_crossovers], pm, rtol=1e-9)
    dms = [math.radians(p) / w for p, w in zip(pm, ws)]
    assert r.delay_margin_s == pytest.approx(min(dms), rel=1e-9)

    def root(tau, s):
        for _ in range(50):
            e = np.exp(-s * tau)
            f = s * s + 2 * zeta * w0 * s + w0**2 + a * w0**2 * e
            s -= f / (2 * s + 2 * zeta * w0 - tau * a * w0**2 * e)
        return s

    window = abs(dms[0] - dms[1]) / min(dms)
    w_c = ws[int(np.argmin(dms))]
    for sign in (-1, 1):
        s = root(r.delay_margin_s * (1 + sign * 0.1 * window), 1j * w_c)
        assert abs(s.imag - w_c) < 1e-3 and np.sign(s.real) == sign
    if eps == 1e-6:  # the figure: 0.1581 s of delay destabilises (inside the window 0.157952..0.158239)
        assert r.delay_margin_s == pytest.approx(0.157952, abs=5e-7)
        assert root(0.1581, 1j * w_c).real > 0
    assert all(v.ok for v in r.verification), [v.what for v in r.verification if not v.ok]


@pytest.mark.slow
def test_a_sampled_tangent_resonance_has_its_narrow_window_of_destabilising_delays():
    """The tangent pair of item 4, sampled: w0^2 / (s^2 + 2 zeta w0 s + w0^2) under ZOH at 10 ms, scaled so that the
    peak of |L(e^(j w T))| is 1 + 1e-5.  Delays from 0.15265 to 0.15354 s destabilise the loop (a window narrower
    than a tenth of a sample); whole samples do not (15 and 16 are both stable).  The exact scan of delay_model
    stepped over the window and said "stable for every extra delay", and the verification failed right margins
    (a whole sample and a 1 % step past the margin both land beyond the window).  References computed here: the
    crossovers by Brent's method on |C (zI - Phi)^-1 Gamma| - 1, and a brute-force scan of the spectral radius of
    the delay line written out in this file."""
    zeta, w0, dt, eps = 0.01, 10.0, 0.01, 1e-5
    A, B = np.array([[0.0, 1.0], [-(w0**2), -2 * zeta * w0]]), np.array([[0.0], [1.0]])
    C = np.array([[w0**2, 0.0]])
    Phi, Gam = _zoh_terms(A, B, dt)

    def mag(w, K=1.0):
        z = np.exp(1j * w * dt)
        return abs(K * (C @ np.linalg.solve(z * np.eye(2) - Phi, Gam))[0, 0])

    peak = minimize_scalar(lambda w: -mag(w), bounds=(9.9, 10.1), method="bounded", options={"xatol": 1e-12})
    K = (1 + eps) / mag(peak.x)
    L, model = sampled_loop_with_delay(A, B, C, K, dt)
    ws = [brentq(lambda w: mag(w, K) - 1, *ab, xtol=1e-14) for ab in ((9.5, peak.x), (peak.x, 10.5))]
    taus = np.arange(0.1520, 0.1540, 1e-6)
    unstable = taus[[rho(model(t)) >= 1.0 for t in taus]]
    first, last = float(unstable[0]), float(unstable[-1])
    assert 0.1526 < first < 0.1527 and 0.1535 < last < 0.1536
    assert rho(model(15 * dt)) < 1 and rho(model(16 * dt)) < 1  # no whole sample inside the window

    def delay_loop(delta, channel):
        E, G0 = _zoh_terms(A, B, dt - delta)
        _, Gd = _zoh_terms(A, B, delta)
        Ad = np.block([[Phi, E @ Gd], [np.zeros((1, 3))]])
        return Ad, np.vstack([G0, [[1.0]]]), np.hstack([K * C, [[0.0]]]), np.zeros((1, 1)), dt

    alone = allmargin(L, verify=True)
    np.testing.assert_allclose([c.rad_s for c in alone.gain_crossovers], ws, rtol=1e-9)
    exact = [allmargin(L, verify=True, **kw) for kw in ({"delay_loop": delay_loop}, {"delay_model": model})]
    for r in [alone, *exact]:
        assert all(v.ok for v in r.verification), [v.what for v in r.verification if not v.ok]
    (whole,) = [v for v in alone.verification if v.what.startswith("delay margin")]
    assert whole.estimate and "whole samples test the inside only" in whole.what
    dms = [r.delay_margin_s for r in exact]
    assert dms[0] == pytest.approx(dms[1], rel=1e-9)
    assert first - 1e-6 <= dms[0] <= first
    assert all(rho(model(t)) < 1 for t in np.linspace(0.0, dms[0] * (1 - 1e-4), 80))
    # the second method still fails a wrong margin: too small (whole samples), and past the window's start
    for fake, kw in ((0.14, {}), (0.1515, {"delay_model": model})):
        bad = dataclasses.replace(exact[1], delay_margin_s=fake)
        checks = [v for v in verify_margins(as_loop(L), bad, **kw) if v.what.startswith("delay margin")]
        assert not all(v.ok for v in checks), fake


def test_a_discrete_delay_margin_given_alone_is_an_estimate():
    """0.8 / (s (s + 1)) sampled at 0.5 s: PM / omega is 1.2345575 s, and the sampled plant with that much input
    delay (the delay line written out in this file) is already unstable; the exact margin is 1.2342881 s.  Given
    alone, the engine says its figure is an estimate and how to get the exact one, and its verification checks
    whole samples only, marked as an estimate.  Given the fractional-delay loop (delay_loop) it is exact: the
    brute-force closed loop is stable on [0, 0.999 DM] and unstable at 1.001 DM."""
    A, B, C = np.array([[0.0, 1.0], [0.0, -1.0]]), np.array([[0.0], [1.0]]), np.array([[1.0, 0.0]])
    dt = 0.5
    L, model = sampled_loop_with_delay(A, B, C, 0.8, dt)
    r = allmargin(L, verify=True)
    assert r.delay_margin_s == pytest.approx(1.2345575, abs=5e-8)
    assert rho(model(r.delay_margin_s)) > 1.0  # non-conservative: the loop is unstable at the estimate
    assert "estimate" in r.evidence and "delay_loop" in r.evidence and "estimate" in r.delay_margin_method
    (check,) = [v for v in r.verification if v.what.startswith("delay margin")]
    assert check.estimate and "not verified" in check.what and check.to_dict()["estimate"] is True
    Phi, _ = _zoh_terms(A, B, dt)

    def delay_loop(delta, channel):
        E, G0 = _zoh_terms(A, B, dt - delta)
        _, Gd = _zoh_terms(A, B, delta)
        Ad = np.block([[Phi, E @ Gd], [np.zeros((1, 3))]])
        return Ad, np.vstack([G0, [[1.0]]]), np.hstack([0.8 * C, [[0.0]]]), np.zeros((1, 1)), dt

    ex = allmargin(L, delay_loop=delay_loop, verify=True)
    assert ex.delay_margin_s == pytest.approx(1.2342881, abs=5e-8)
    assert all(rho(model(t)) < 1 for t in np.linspace(0.0, 0.999 * ex.delay_margin_s, 60))
    assert rho(model(1.001 * ex.delay_margin_s)) > 1
    assert not any(v.estimate for v in ex.verification) and all(v.ok for v in ex.verification)
    # the closed-loop matrices alone (delay_model) give the same margin by the spectral-radius scan
    assert allmargin(L, delay_model=model).delay_margin_s == pytest.approx(ex.delay_margin_s, rel=1e-9)


def test_a_static_loop_is_ill_posed_where_1_plus_k_L_vanishes():
    """L = -0.5: 1 + k L = 1 - k/2 = 0 at k = 2, where the closed loop is not defined; the engine reported an
    unbounded gain margin.  With a little dynamics, L = -0.5 + eps / (s + 1), the closed-loop pole
    s = -1 - k eps / (1 - k/2) (closed form) is stable below k = 2 and unstable just above: the same margin."""
    r = allmargin(ct.tf([-0.5], [1.0]), verify=True)
    assert r.gain_margin == 2.0 and "ill-posed" in r.evidence
    assert all(v.ok for v in r.verification)
    eps = 1e-3
    pole = lambda k: -1 - k * eps / (1 - k / 2)  # noqa: E731
    assert pole(1.99) < 0 < pole(2.001)
    rd = allmargin(ct.tf([-0.5, -0.5 + eps], [1.0, 1.0]))
    assert rd.gain_margin == pytest.approx(2.0, rel=1e-12)


@pytest.mark.parametrize(
    "L, match",
    [
        ((np.array([[-1.0 + 1j]]), np.ones((1, 1)), np.ones((1, 1)), np.zeros((1, 1)), 0.0), "A must be real"),
        ((np.array([[-1.0]]), np.ones((1, 1)), np.ones((1, 1)), np.zeros((1, 1)), np.True_), "dt = True"),
        ((np.array([[-1.0]]), np.ones((1, 1)), np.ones((1, 1)), np.zeros((1, 1)), "0.1"), "dt must be a real number"),
        ((np.array([[-1.0]]), np.ones((1, 1)), np.ones((1, 1)), np.zeros((1, 1)), 0.1j), "dt must be a real number"),
        ((-np.eye(2), np.ones((3, 1)), np.ones((1, 2)), np.zeros((1, 1)), 0.0), r"B must be \(2, 1\) .* got \(3, 1\)"),
        ((-np.eye(2), np.ones((2, 1)), np.ones((1, 3)), np.zeros((1, 1)), 0.0), r"C must be \(1, 2\) .* got \(1, 3\)"),
        (("abc", np.ones((2, 1)), np.ones((1, 2)), np.zeros((1, 1)), 0.0), "A must be a real matrix"),
        (ct.tf([-1.0], [1.0]), "I \\+ D is singular"),
        (
            ct.tf([[[1, 0, 0], [1]], [[1], [1]]], [[[1, 1], [1, 1]], [[1, 1], [1, 1]]]),
            r"output 0, input 0\) must be proper",
        ),
    ],
    ids=["complex", "numpy.True_", "dt string", "dt complex", "B shape", "C shape", "A string", "L=-1", "improper"],
)
def test_bad_loops_are_l1sym_errors_naming_the_part(L, match):
    """Each once a raw ValueError, TypeError or ZeroDivisionError, or (complex entries, numpy.True_ as dt, dt as
    a string) a silently wrong answer."""
    from l1sym import L1symError

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(L1symError, match=match):
            allmargin(L)


def test_a_zero_denominator_is_an_l1sym_error():
    """python-control refuses a zero denominator at construction; one set afterwards (or by another library)
    reached a ZeroDivisionError inside the conversion."""
    from l1sym import L1symError

    L = ct.tf([[[1.0], [1.0]], [[1.0], [1.0]]], [[[1.0, 1.0], [1.0, 2.0]], [[1.0, 3.0], [1.0, 4.0]]])
    L.den_array[1, 0] = np.array([0.0])
    with pytest.raises(L1symError, match=r"output 1, input 0\) has a zero denominator"):
        allmargin(L)


def test_the_nyquist_end_of_a_sampled_loop_with_more_than_unit_gain_there():
    """The discrete counterpart of a neutral loop: a plant 9 / (s + 9) held at Ts = 0.1 under the controller
    (-2.5 z + 0.75) / (z + 0.935), |L(-1)| = 21 > 1.  A fraction delta of a sample of input delay takes the
    Nyquist end of L from L(-1) to -L(-1) (one whole sample), across -1, so the exact delay margin is below one
    sample, though PM / omega says 3.74 samples.  Given alone the engine bounds it by the first destabilising
    whole sample and says why; given the fractional-delay loop it is exact, against the lifted closed loop with
    the delay written out here (stable on [0, 0.999 DM], unstable at 1.001 DM)."""
    a, T = 9.0, 0.1
    b0, b1, a1 = -2.5, 0.75, 0.935
    Phi, G = _zoh_terms(np.array([[-a]]), np.array([[a]]), T)

    def parts(delta):  # input held: u_{k-1} on [t_k, t_k + delta), u_k on [t_k + delta, t_{k+1})
        E, G0 = _zoh_terms(np.array([[-a]]), np.array([[a]]), T - delta)
        _, Gd = _zoh_terms(np.array([[-a]]), np.array([[a]]), delta)
        return float((E @ Gd)[0, 0]), float(G0[0, 0])

    def closed(tau):  # state [x, u_{k-1}, xc]; u_k = -(b0 x_k + (b1 - b0 a1) xc_k), xc+ = -a1 xc + x
        g1, g0 = parts(tau)
        u = np.array([-b0, 0.0, -(b1 - b0 * a1)])
        A = np.zeros((3, 3))
        A[0] = [float(Phi[0, 0]), g1, 0.0] + g0 * u
        A[1] = u
        A[2] = [1.0, 0.0, -a1]
        return A

    def delay_loop(delta, channel):  # the loop broken at the plant input: u -> b0 x + (b1 - b0 a1) xc
        g1, g0 = parts(delta)
        A = np.array([[float(Phi[0, 0]), g1, 0.0], [0.0, 0.0, 0.0], [1.0, 0.0, -a1]])
        return A, np.array([[g0], [1.0], [0.0]]), np.array([[b0, 0.0, b1 - b0 * a1]]), np.zeros((1, 1)), T

    L0 = delay_loop(0.0, 0)
    alone = allmargin(L0, verify=True)
    Ln = complex(as_loop(L0).response([math.pi / T])[0, 0, 0])
    assert rho(closed(0.0)) < 1.0 and abs(Ln) > 20
    assert alone.delay_margin_freq_s / T == pytest.approx(3.74, abs=0.01)
    assert alone.delay_margin_s == pytest.approx(T) and "below one sample" in alone.evidence
    exact = allmargin(L0, delay_loop=delay_loop, verify=True)
    dm = exact.delay_margin_s
    assert dm < T  # below one sample, as the notes said
    assert all(rho(closed(t)) < 1.0 for t in np.linspace(0.0, 0.999 * dm, 200))
    assert rho(closed(1.001 * dm)) > 1.0
    assert all(v.ok for v in exact.verification)


# the 3 x 3 loop R k / (z - p) at Ts 0.05 whose multi-loop disk margin peak sits at omega = 0 on a flat plateau
MIMO3 = (0.149, 0.435, [[-0.01, -0.45, -0.05], [1.34, -0.52, -1.26], [-1.84, -0.2, -0.35]])


def _mimo3():
    p, k, R = MIMO3
    return p * np.eye(3), k * np.eye(3), np.array(R), np.zeros((3, 3)), 0.05


def _first_destabilising_alpha(A, B, C, phases):
    """The smallest alpha at which the closed loop with the diagonal disk perturbation alpha e^(j phases) at every
    channel (gains F = (1 + delta/2) / (1 - delta/2), complex) has a pole on the unit circle: a scan of alpha in
    steps of 0.02 on the closed-loop eigenvalues, then bisection (None: stable up to alpha = 2)."""
    delta = np.exp(1j * np.asarray(phases))

    def unstable(alpha):
        F = (1 + alpha * delta / 2) / (1 - alpha * delta / 2)
        return np.max(np.abs(np.linalg.eigvals(A - B @ np.diag(F) @ C))) >= 1.0

    prev = 0.0
    for a in np.arange(0.02, 1.999, 0.02):
        if unstable(a):
            lo, hi = prev, a
            for _ in range(40):
                mid = 0.5 * (lo + hi)
                lo, hi = (lo, mid) if unstable(mid) else (mid, hi)
            return hi
        prev = a
    return None


@pytest.mark.slow
def test_the_three_channel_disk_margin_peak_is_converged():
    """A 3 x 3 loop whose mu(S - I/2) is flat at low frequency: l1sym reported the guaranteed alpha 0.426570 while
    its own alpha_upper_bound, 0.427368454, was exact (the loss was in the search over frequency: grid points kept
    loose Osborne bounds).  Two references computed here: (1) an eigenvalue search for the smallest destabilising
    diagonal disk perturbation (alpha along every direction e^(j phi) by closed-loop eigenvalues, minimised over
    the phases, no frequency grid at all), and (2) mu by D-scaling (Nelder-Mead from several starts), exact for three
    complex scalar blocks (Packard and Doyle, Section 6), on a grid with its peak refined.  Both bounds and both
    references agree to 1e-8, and the second-method check passes."""
    from scipy.optimize import minimize, minimize_scalar

    A, B, C, D, dt = _mimo3()
    r = allmargin((A, B, C, D, dt), verify=True)
    d = r.disk_margin
    assert d.alpha == pytest.approx(d.alpha_upper_bound, rel=1e-9)
    # (1) the eigenvalue search, over a grid of the two free phases, then polished
    grid = np.linspace(0.0, 2 * np.pi, 12, endpoint=False)
    alphas = {(a, b): _first_destabilising_alpha(A, B, C, [0.0, a, b]) for a in grid for b in grid}
    start = min((k for k, v in alphas.items() if v is not None), key=lambda k: alphas[k])
    res = minimize(
        lambda ph: _first_destabilising_alpha(A, B, C, [0.0, *ph]) or 2.0,
        start,
        method="Nelder-Mead",
        options={"xatol": 1e-8, "fatol": 1e-13, "maxiter": 300},
    )
    assert res.fun == pytest.approx(d.alpha, rel=1e-8)
    # (2) D-scaling mu on a grid (DC and 120 log points to pi/Ts), its peak refined

    def mu_d(w):
        Lw = as_loop((A, B, C, D, dt)).response([w])[0]
        M = np.linalg.inv(np.eye(3) + Lw) - 0.5 * np.eye(3)
        f = lambda y: np.linalg.norm(np.diag(np.exp(np.r_[0, y])) @ M @ np.diag(np.exp(-np.r_[0, y])), 2)  # noqa: E731
        starts = [np.zeros(2), np.array([1.0, -1.0])]
        opts = {"xatol": 1e-12, "fatol": 1e-15, "maxiter": 4000}
        return min(minimize(f, s0, method="Nelder-Mead", options=opts).fun for s0 in starts)

    ws = np.concatenate([[0.0], np.logspace(-3, math.log10(math.pi / dt), 120)])
    mus = np.array([mu_d(w) for w in ws])
    k = int(np.argmax(mus))
    peak = max(mus[k], -minimize_scalar(lambda w: -mu_d(w), bounds=(0.0, ws[k + 1]), method="bounded").fun)
    assert 1.0 / peak == pytest.approx(d.alpha, rel=1e-8)
    assert d.alpha == pytest.approx(0.427368454, abs=5e-10)
    assert all(v.ok for v in r.verification)


def test_bad_keyword_arguments_are_l1sym_errors_naming_them():
    from l1sym import L1symError

    L = ct.tf([0.1], [1.0, -0.5], 0.1)
    with pytest.raises(L1symError, match="verify must be True or False; got str 'no'"):
        allmargin(L, verify="no")  # a non-empty string was read as True
    with pytest.raises(L1symError, match="delay_model must be a function"):
        allmargin(L, delay_model=3)
    with pytest.raises(L1symError, match=r"delay_loop\(0, 0\) did not return a loop"):
        allmargin(L, delay_loop=lambda delta, channel: "x")


# -- the engine's own scalar searches and one-point response: SciPy's and freqresp's values to the last bit ---------
def _scalar_cases(count: int):
    """Smooth functions of one variable (polynomials, sines, exponentials, shifted cubics) with random brackets."""
    rng = np.random.default_rng(28)
    for trial in range(count):
        c = rng.normal(size=6)
        kind = trial % 4
        if kind == 0:
            f = lambda x, c=c: float(np.polyval(c, x))  # noqa: E731
        elif kind == 1:
            f = lambda x, c=c: math.sin(3 * c[0] * x + c[1]) + 0.3 * c[2]  # noqa: E731
        elif kind == 2:
            f = lambda x, c=c: math.exp(c[0] * x) - abs(c[1]) - 0.5  # noqa: E731
        else:
            f = lambda x, c=c: (x - c[0]) ** 3 * abs(c[1]) + 1e-3 * c[2]  # noqa: E731
        a, b = sorted(rng.uniform(-3.0, 3.0, size=2))
        yield f, float(a), float(b)


def _outcome(search, f, a: float, b: float, **tolerances):
    try:
        return "root", search(f, a, b, **tolerances)
    except (ValueError, RuntimeError) as exc:
        return type(exc).__name__, None


def test_engine_brentq_is_scipys_to_the_last_bit():
    """The engine's Brent root search (no scipy.optimize import on the margins path) returns SciPy's root bit for
    bit, or fails as SciPy does (one sign at both ends), at every tolerance the engine uses."""
    from l1sym.analysis.allmargin.scalar import brentq as engine_brentq

    roots = 0
    for f, a, b in _scalar_cases(500):
        for xtol, rtol, maxiter in ((1e-300, 4 * np.finfo(float).eps, 200), (1e-15, 1e-12, 100), (1e-13, 8.9e-16, 100)):
            tolerances = dict(xtol=xtol, rtol=rtol, maxiter=maxiter)
            ours, scipys = (_outcome(search, f, a, b, **tolerances) for search in (engine_brentq, brentq))
            assert ours == scipys, (a, b, xtol, rtol)
            roots += ours[0] == "root"
    assert roots > 400  # most brackets hold a root: the comparison is of roots, not of refusals
    with pytest.raises(ValueError, match="NaN"):
        engine_brentq(lambda x: math.nan if x > 0.5 else x - 0.7, 0.0, 1.0)


def test_engine_bounded_minimum_is_scipys_to_the_last_bit():
    """The engine's bounded Brent minimum search gives SciPy's ``minimize_scalar(method="bounded")`` x and f(x) bit
    for bit, at the engine's tolerances (1e-13 and 1e-14 of the upper bound) and SciPy's default."""
    from l1sym.analysis.allmargin.scalar import minimize_bounded

    for f, a, b in _scalar_cases(500):
        for xatol in (1e-5, 1e-13 * max(b, 1e-300), 1e-14 * max(abs(b), 1e-300)):
            res = minimize_scalar(f, bounds=(a, b), method="bounded", options={"xatol": xatol})
            assert minimize_bounded(f, a, b, xatol=xatol) == (float(res.x), float(res.fun))


def test_point_response_is_freqresps_value_to_the_last_bit():
    """``point_response`` (the root searches' L at one frequency) equals ``freqresp`` at that one frequency bit for
    bit: continuous and discrete, on a pole (inf), at infinity (D), a static loop."""
    from l1sym.analysis.allmargin.loop import freqresp, point_response

    rng = np.random.default_rng(3)
    for n, dt in ((1, 0.0), (5, 0.0), (8, 0.01), (30, 0.002), (45, 0.0)):
        A = rng.normal(size=(n, n)) - 2.0 * np.eye(n)
        loop = as_loop((A, rng.normal(size=(n, 1)), rng.normal(size=(1, n)), rng.normal(size=(1, 1)), dt))
        one = point_response(loop)
        top = math.pi / dt if dt else 1e4
        for w in [0.0, top, *rng.uniform(0.0, top, size=40)]:
            assert one(w) == complex(freqresp(loop, [w])[0, 0, 0])
            assert one(w) == complex(freqresp(loop, [w])[0, 0, 0])  # the second call: the first's value
    integ = as_loop((np.zeros((1, 1)), np.ones((1, 1)), np.ones((1, 1)), np.zeros((1, 1)), 0.0))
    on_pole = point_response(integ)(0.0)
    assert math.isinf(on_pole.real) and repr(on_pole) == repr(complex(freqresp(integ, [0.0])[0, 0, 0]))  # on the pole
    assert point_response(integ)(math.inf) == 0.0  # L(inf) = D
    static = as_loop((np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.full((1, 1), 0.5), 0.1))
    assert point_response(static)(1.0) == 0.5
    with pytest.raises(DimensionError, match="single-input"):
        point_response(as_loop((np.eye(2) * -1, np.eye(2), np.eye(2), np.zeros((2, 2)), 0.0)))


def _pole_groups_one_by_one(p):
    """The grouping written as one comparison at a time (the engine's form before it was vectorised)."""
    from l1sym.analysis.allmargin.constants import POLE_GROUP_TOL

    groups, sums = [], []
    for v in p:
        for i, g in enumerate(groups):
            c = sums[i] / len(g)
            if abs(v - c) <= POLE_GROUP_TOL * max(1.0, abs(c)):
                g.append(v)
                sums[i] += v
                break
        else:
            groups.append([v])
            sums.append(v)
    return [(complex(np.mean(g)), len(g)) for g in groups]


def test_pole_groups_are_the_one_by_one_grouping():
    """The vectorised pole grouping gives the groups, means and multiplicities of the one-comparison-at-a-time
    loop, bit for bit: distinct poles, multiple poles with rounding scatter, a delay line's poles at 0."""
    from l1sym.analysis.allmargin.loop import _pole_groups

    rng = np.random.default_rng(11)
    for trial in range(300):
        n = int(rng.integers(1, 60))
        base = rng.normal(size=n) + 1j * rng.normal(size=n) * (trial % 2)
        k = int(rng.integers(0, n))
        base[:k] = base[0] + rng.normal(scale=10.0 ** rng.uniform(-9, -3), size=k) * (1 + 1j)  # a cluster
        p = np.concatenate([base, np.zeros(int(rng.integers(0, 5))), np.conj(base[: n // 3])])
        rng.shuffle(p)
        assert _pole_groups(p) == _pole_groups_one_by_one(p)
