"""Exact delay margins of a discrete loop whose continuous plant is known, and the gain crossovers they use.

Part of the margin engine :mod:`l1sym.analysis.allmargin` (methods and references there).

An extra input delay ``tau = k dt + delta`` (``k`` whole samples, ``0 <= delta < dt``) at the loop's break point
turns the loop into ``z^-k L_delta(z)``, where ``L_delta`` is the loop with the fractional delay ``delta`` only (the
plant sampled again by the modified z-transform; ``L_dt = z^-1 L_0``).  A closed-loop pole reaches the unit circle
at ``z = e^(j theta)`` exactly when ``e^(-j theta k) L_delta(e^(j theta)) = -1``: at a gain crossover ``theta`` of
``L_delta`` (``|L_delta| = 1``) whose phase to -1, ``phi = arg(-L_delta)``, satisfies ``theta k = phi + 2 pi n``.
So the first destabilising delay is found from the crossovers of ``L_delta`` for ``delta`` in one sample
(:func:`crossing_delay_margin`): the work does not grow with the margin's length in samples -- a scan of the
closed loop's spectral radius does (a delay line of ``tau / dt`` states per trial delay, a trial per fraction
of a sample: hours and a 96 GB allocation for a slow loop sampled fast).  DC (``theta = 0``) is unchanged by a
delay; the Nyquist end (``theta = pi``, ``L_delta(-1)`` real) is a crossing where ``(-1)^k L_delta(-1) = -1``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from .constants import (
    BOUNDARY_GAP,
    DEDUPE_RTOL,
    DELAY_FRACTION_DEPTH,
    DELAY_FRACTION_STEPS,
    DELAY_RTOL,
    DELAY_SCAN_COARSE,
    DELAY_SCAN_FINE,
    DELAY_SCAN_LIMIT,
    DELAY_SCAN_MAX_STEPS,
    DELAY_SCAN_SWITCH,
    EXTREMUM_BAND,
    MAG_NOISE,
)
from .loop import _segment_ids, _sign_roots, as_loop, boundary_frequencies, freqresp, frequency_grid, point_response
from .scalar import brentq, minimize_bounded

__all__ = ["loop_response", "gain_crossings", "crossing_delay_margin", "exact_delay_margin"]


def loop_response(loop, omega: np.ndarray | None = None, *, schur: bool = False) -> dict[str, Any]:
    """``L`` of a single-input loop on its frequency grid: ``w``, ``L`` (finite points only), ``seg`` (segments
    between boundary poles), ``one`` (``L`` at one frequency), ``ends`` (``{omega: L}`` at 0 and pi/dt or inf,
    unless a pole sits there) and ``bf`` (boundary-pole frequencies).  ``schur``: the grid on the Schur form at
    any size (:func:`~l1sym.analysis.allmargin.loop.freqresp`), for a search that reads the grid only to bracket
    the crossovers it refines with ``one``."""
    loop = as_loop(loop)
    dt = loop.dt
    bf, _ = boundary_frequencies(loop)
    w = frequency_grid(loop) if omega is None else np.asarray(omega, dtype=float)
    L = freqresp(loop, w, fast=True, schur=schur)[:, 0, 0]
    fin = np.isfinite(L)  # a grid point numerically on a pole carries no information
    w, L = w[fin], L[fin]
    one = point_response(loop)  # L at one frequency, as freqresp(loop, [t]) gives it; each frequency once

    ends = []
    if not np.any(bf == 0.0):
        ends.append(0.0)
    if dt:
        if not np.any(np.abs(bf - math.pi / dt) <= BOUNDARY_GAP * math.pi / dt):
            ends.append(math.pi / dt)
    else:
        ends.append(math.inf)
    return {"w": w, "L": L, "seg": _segment_ids(w, bf), "one": one, "ends": {e: one(e) for e in ends}, "bf": bf}


def gain_crossings(r: dict[str, Any]) -> list[float]:
    """Frequencies (rad/s) where ``|L| = 1``, from :func:`loop_response`: roots of ``|L|^2 - 1``.

    The peaks and dips of ``|L|`` are located first (every local extremum of the grid near the level, refined
    between its neighbours): a resonance whose peak is ``1 + 1e-6`` crosses twice within 3e-4 rad/s, between
    two grid points, and is found there; a peak within rounding of 1 is a tangent crossover (the pair in one).
    Then the sign changes of ``|L|^2 - 1`` on the grid with the extrema added, refined by Brent's method, and an
    exact end where ``|L| = 1`` to rounding (a crossover no sign change shows)."""
    one = r["one"]
    with np.errstate(over="ignore"):  # |L| beyond 1e154: its square is inf, far from the level either way
        vals = np.abs(r["L"]) ** 2 - 1.0
    w, seg = r["w"], r["seg"]

    def f(t: float) -> float:
        v = abs(one(t))
        return v * v - 1.0 if v < 1e150 else math.inf

    noise = 2.0 * MAG_NOISE
    ext, tangents = _extrema_near_level(f, w, vals, seg, noise)
    if ext:
        w_e = np.array([t for t, _ in ext])
        order = np.argsort(np.concatenate([w, w_e]), kind="stable")
        w = np.concatenate([w, w_e])[order]
        vals = np.concatenate([vals, [v for _, v in ext]])[order]
        seg = _segment_ids(w, r["bf"])
    gx = _sign_roots(f, w, vals, seg, np.full(w.size, noise))
    ends = [e for e, v in r["ends"].items() if abs(abs(v) - 1.0) <= MAG_NOISE]
    return _merge(gx + tangents + [e for e in ends if np.isfinite(e)]) + [e for e in ends if not np.isfinite(e)]


def _merge(values: list[float]) -> list[float]:
    out: list[float] = []
    for v in sorted(values):
        if not out or v - out[-1] > DEDUPE_RTOL * max(abs(v), 1e-300):
            out.append(v)
    return out


def _extrema_near_level(
    f: Callable[[float], float], w: np.ndarray, vals: np.ndarray, seg: np.ndarray, noise: float
) -> tuple[list[tuple[float, float]], list[float]]:
    """Local maxima of ``f`` at or below 0 and local minima at or above 0 (within ``EXTREMUM_BAND``) refined
    between their grid neighbours: ``(points, tangents)``, the refined extrema that cross 0 (as grid points to add,
    so that each side holds a sign change) and those that touch it to rounding (tangent crossovers)."""
    if w.size < 3:
        return [], []
    a, b, c = vals[:-2], vals[1:-1], vals[2:]
    same = (seg[:-2] == seg[1:-1]) & (seg[1:-1] == seg[2:])
    peak = (b >= a) & (b >= c) & (b <= noise) & (b > -EXTREMUM_BAND) & (b - np.minimum(a, c) > noise)
    dip = (b <= a) & (b <= c) & (b >= -noise) & (b < EXTREMUM_BAND) & (np.maximum(a, c) - b > noise)
    points, tangents = [], []
    for i in np.flatnonzero(same & (peak | dip)) + 1:
        sgn = 1.0 if peak[i - 1] else -1.0
        lo, hi = float(w[i - 1]), float(w[i + 1])
        with np.errstate(all="ignore"):
            x, _ = minimize_bounded(_signed(f, -sgn), lo, hi, xatol=1e-13 * max(hi, 1e-300))
        t, v = float(x), float(f(x))
        if not np.isfinite(v) or sgn * v < sgn * vals[i]:
            t, v = float(w[i]), float(vals[i])
        if sgn * v > noise:
            points.append((t, v))
        elif sgn * v >= -noise and sgn * vals[i - 1] < -10 * noise and sgn * vals[i + 1] < -10 * noise:
            tangents.append(t)
    return points, tangents


# -- exact delay margin from the fractional-delay loop ----------------------------------------------------------------
def _crossovers(delay_loop: Callable, delta: float, channel: int, dt: float) -> dict[str, Any]:
    """Crossovers of ``L_delta`` inside (0, pi): ``theta`` (rad per sample) and ``phi = arg(-L)`` in [0, 2 pi);
    and ``L_delta(-1)`` (real) when no pole sits at the Nyquist frequency."""
    # the grid only brackets the crossovers (each refined by Brent's method on the LU-solved L): on the Schur form
    r = loop_response(delay_loop(float(delta), channel), schur=True)
    th = np.array([t * dt for t in gain_crossings(r) if 0.0 < t < math.pi / dt])
    phi = np.array([np.angle(-r["one"](t / dt)) % (2 * math.pi) for t in th])
    nyq = r["ends"].get(math.pi / dt)
    return {"delta": float(delta), "theta": th, "phi": phi, "nyquist": None if nyq is None else float(nyq.real)}


def _pair(a: dict, b: dict) -> list[tuple[int, int]] | None:
    """Crossovers of two neighbouring fractions matched one to one (nearest theta), or None when their counts
    differ or a match is ambiguous (a crossover born or gone between them: the step is split)."""
    ta, tb = a["theta"], b["theta"]
    if ta.size != tb.size:
        return None
    if ta.size == 0:
        return []
    gap = np.min(np.diff(np.concatenate([[0.0], np.sort(ta), [math.pi]])))
    if np.max(np.abs(np.sort(ta) - np.sort(tb))) > 0.25 * gap:
        return None
    ia, ib = np.argsort(ta), np.argsort(tb)
    return list(zip(ia.tolist(), ib.tolist()))


def _branch_candidates(a: dict, b: dict, i: int, j: int, dt: float) -> list[tuple[float, int, int]]:
    """``(tau estimate, k, n)`` where ``(phi + 2 pi n) / theta`` passes the whole number ``k >= 0`` between two
    fractions, on one crossover branch (``phi`` unwrapped along it)."""
    ta, pa, tb = a["theta"][i], a["phi"][i], b["theta"][j]
    pb = b["phi"][j] + 2 * math.pi * round((a["phi"][i] - b["phi"][j]) / (2 * math.pi))
    out = []
    for n in (-1, 0, 1):
        ra, rb = (pa + 2 * math.pi * n) / ta, (pb + 2 * math.pi * n) / tb
        lo, hi = min(ra, rb), max(ra, rb)
        for k in range(max(0, math.ceil(lo)), math.floor(hi) + 1):
            f = 0.5 if ra == rb else (k - ra) / (rb - ra)
            out.append((k * dt + a["delta"] + f * (b["delta"] - a["delta"]), k, n))
    return out


def _nyquist_candidates(a: dict, b: dict, dt: float) -> list[tuple[float, int, int]]:
    """``(tau estimate, k, -1)`` where ``(-1)^k L_delta(-1) = -1`` between two fractions (k = 0 or 1: the
    smallest whole number of that parity)."""
    if a["nyquist"] is None or b["nyquist"] is None:
        return []
    out = []
    for k, target in ((0, -1.0), (1, 1.0)):
        fa, fb = a["nyquist"] - target, b["nyquist"] - target
        if fa * fb <= 0 and fa != fb:
            out.append((k * dt + a["delta"] + fa / (fa - fb) * (b["delta"] - a["delta"]), k, -1))
    return out


def _refine(cross: Callable[[float], dict], dt: float, a: dict, b: dict, k: int, n: int, theta0: float | None) -> float:
    """The fraction in ``[a, b]`` where the crossing condition holds exactly (Brent's method), as a delay;
    ``cross(delta)`` is :func:`_crossovers` of that fraction."""

    def g(delta: float) -> float:
        c = cross(delta)
        if theta0 is None:  # the Nyquist end
            return math.nan if c["nyquist"] is None else c["nyquist"] - (-1.0 if k == 0 else 1.0)
        if c["theta"].size == 0:
            return math.nan
        i = int(np.argmin(np.abs(c["theta"] - theta0)))
        phi = c["phi"][i] + 2 * math.pi * round((phi0 - c["phi"][i]) / (2 * math.pi))
        return c["theta"][i] * k - phi - 2 * math.pi * n

    phi0 = 0.0 if theta0 is None else float(a["phi"][int(np.argmin(np.abs(a["theta"] - theta0)))])
    ga, gb = g(a["delta"]), g(b["delta"])
    if not (np.isfinite(ga) and np.isfinite(gb)) or ga * gb > 0:
        return k * dt + b["delta"]  # no clean bracket (a branch turning at the step's end): the step's end
    if ga == 0:
        return k * dt + a["delta"]
    if gb == 0:
        return k * dt + b["delta"]
    x = brentq(g, a["delta"], b["delta"], xtol=1e-15 * dt, rtol=DELAY_RTOL, maxiter=100)
    return k * dt + float(x)


def crossing_delay_margin(delay_loop: Callable[[float, int], Any], channel: int, dt: float) -> tuple[float | None, str]:
    """Largest extra input delay at ``channel`` that keeps the loop stable, from the crossing condition (see the
    module docstring); the loop must be stable with no extra delay.

    Parameters
    ----------
    delay_loop : callable ``(delta, channel) -> loop``
        The single-input loop at ``channel`` (the other channels closed) with an extra fractional input delay
        ``delta`` in ``[0, dt]`` at that channel (anything :func:`~l1sym.analysis.allmargin.loop.as_loop` takes).
    channel : int
    dt : float
        Sampling time, s.

    Returns
    -------
    (tau or None, evidence)
        None when no delay destabilises the loop (``L_delta`` has no gain crossover for any fraction and the
        Nyquist end never reaches the critical point).
    """
    memo: dict[float, dict[str, Any]] = {}

    def cross(delta: float) -> dict[str, Any]:
        """:func:`_crossovers` of one fraction, each fraction once (the refinement starts from the grid's)."""
        delta = float(delta)
        if delta not in memo:
            memo[delta] = _crossovers(delay_loop, delta, channel, dt)
        return memo[delta]

    grid = [cross(d) for d in np.linspace(0.0, dt, DELAY_FRACTION_STEPS + 1)]
    found: list[tuple[float, dict, dict, int, int, float | None]] = []
    stack = list(zip(grid[:-1], grid[1:], [0] * DELAY_FRACTION_STEPS))
    while stack:
        a, b, depth = stack.pop()
        pairs = _pair(a, b)
        if pairs is None and depth < DELAY_FRACTION_DEPTH:  # a crossover born or gone inside: split the step
            mid = cross(0.5 * (a["delta"] + b["delta"]))
            stack += [(a, mid, depth + 1), (mid, b, depth + 1)]
            continue
        if pairs is None:  # unresolved at the finest step: every branch of either end, conservatively
            pairs = (
                [(i, int(np.argmin(np.abs(b["theta"] - a["theta"][i])))) for i in range(a["theta"].size)]
                if b["theta"].size
                else []
            )
        for i, j in pairs:
            found += [(t, a, b, k, n, float(a["theta"][i])) for t, k, n in _branch_candidates(a, b, i, j, dt)]
        found += [(t, a, b, k, n, None) for t, k, n in _nyquist_candidates(a, b, dt)]
    if not found:
        return None, (
            "no extra delay destabilises the loop: L with any fraction of a sample of delay has no gain "
            "crossover that a whole number of samples puts on -1, and the Nyquist end stays clear"
        )
    found.sort(key=lambda c: c[0])
    best = found[0][0]
    near = [c for c in found if c[0] <= best + dt / DELAY_FRACTION_STEPS]
    taus = [_refine(cross, dt, a, b, k, n, th) for _, a, b, k, n, th in near]
    return float(min(taus)), ""


# -- exact delay margin from closed-loop state matrices ---------------------------------------------------------------
def exact_delay_margin(
    delay_model: Callable[[float, int], np.ndarray],
    channel: int,
    dt: float,
    guess: float | None,
    crossovers: Sequence[tuple[float, float]] = (),
) -> tuple[float | None, str]:
    """Largest extra input delay ``tau`` at ``channel`` for which ``delay_model(t, channel)`` is stable for every
    ``t`` in ``[0, tau)``: a scan of the spectral radius from 0, then Brent's method to DELAY_RTOL.

    Each trial is an eigenvalue problem that grows with the delay; the scan takes at most
    :data:`DELAY_SCAN_MAX_STEPS` trials (beyond, the margin is not decided and ``evidence`` says so).  With the
    fractional-delay loop at hand, :func:`crossing_delay_margin` decides any margin at a cost independent of it.

    A window of destabilising delays can be narrower than a scan step (a resonance peak just above ``|L| = 1``:
    two crossovers a fraction of a rad/s apart, whose delays ``(lag + 2 pi k) / omega`` put ``L`` on -1 within
    a millisecond of each other).  Such a window opens and closes near two of those frequency-domain delays, so
    each pair of them closer than a step, and its midpoint, are trial delays too (``crossovers``).

    Parameters
    ----------
    delay_model : callable ``(tau, channel) -> A_cl`` (discrete closed-loop state matrix)
    channel : int
    dt : float
        Sampling time, s.
    guess : float or None
        The frequency-domain margin PM / omega (sets the scan step); None: no gain crossover.
    crossovers : sequence of (omega, lag)
        The gain crossovers of the loop without extra delay: frequency (rad/s) and the phase lag (rad, in
        ``[0, 2 pi)``) that puts ``L`` on -1 there.

    Returns
    -------
    (tau or None, evidence)
        None when no delay up to the scan limit destabilises the loop (the limit is in ``evidence``).
    """

    def rho(tau: float) -> float:
        A = np.asarray(delay_model(float(tau), channel))
        return float(np.max(np.abs(np.linalg.eigvals(A)))) if A.size else 0.0

    if guess is None or not np.isfinite(guess):
        return None, "no gain crossover: no delay can put L on -1 (|L| never equals 1)"
    h_c = min(dt / DELAY_SCAN_COARSE[0], guess / DELAY_SCAN_COARSE[1])
    h_f = min(dt / DELAY_SCAN_FINE[0], guess / DELAY_SCAN_FINE[1])
    limit = DELAY_SCAN_LIMIT * guess + 10 * dt
    if rho(0.0) >= 1.0:
        return 0.0, "the closed loop of delay_model is not stable at zero extra delay"
    n_coarse = int(DELAY_SCAN_SWITCH * guess / h_c)
    start = n_coarse * h_c
    n_fine = int((limit - start) / h_f) + 1
    if n_coarse + n_fine > DELAY_SCAN_MAX_STEPS:
        return None, (
            f"not decided: the scan would take {n_coarse + n_fine:.3g} eigenvalue problems (limit "
            f"{DELAY_SCAN_MAX_STEPS}) for a margin of about {guess / dt:.3g} samples; the frequency-domain "
            "margin is delay_margin_freq_s"
        )
    grid = np.concatenate([np.arange(1, n_coarse + 1) * h_c, start + np.arange(1, n_fine + 1) * h_f])
    trials = np.unique(np.concatenate([grid, _crossing_trials(crossovers, limit, max(h_c, h_f))]))
    t_prev = 0.0
    for t in trials:
        if rho(t) >= 1.0:
            tau = brentq(lambda x: rho(x) - 1.0, t_prev, float(t), xtol=1e-300, rtol=DELAY_RTOL, maxiter=300)
            return float(tau), ""
        t_prev = float(t)
    return None, (
        f"stable for every extra delay scanned up to {limit:.6g} s (steps of {h_f:.3g} s, and at every delay "
        "that puts a gain crossover on -1)"
    )


def _crossing_trials(crossovers: Sequence[tuple[float, float]], limit: float, step: float) -> np.ndarray:
    """Trial delays for the windows a scan in steps of ``step`` could step over: of the frequency-domain delays
    ``(lag + 2 pi k) / omega`` in ``(0, limit]`` of every crossover (where a window of destabilising delays opens
    or closes), each neighbouring pair closer than ``step``, and its midpoint."""
    taus = []
    for w, lag in crossovers:
        if not (np.isfinite(w) and w > 0 and np.isfinite(lag)):
            continue
        k = np.arange(0, max(0, math.floor((limit * w - lag) / (2 * math.pi))) + 1)
        taus.append((lag + 2 * math.pi * k) / w)
    if not taus:
        return np.zeros(0)
    t = np.unique(np.concatenate(taus))
    t = t[(t > 0) & (t <= limit)]
    close = np.flatnonzero(np.diff(t) < step)
    return np.concatenate([t[close], t[close + 1], 0.5 * (t[close] + t[close + 1])])


def _signed(f, s: float):
    """``t -> s f(t)``."""

    def g(t: float) -> float:
        return s * f(t)

    return g
