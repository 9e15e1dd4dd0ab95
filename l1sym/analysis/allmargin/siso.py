"""Single-input margins: gain (decided by closed-loop eigenvalues), phase, delay (frequency-domain or exact), disk.

Part of the margin engine :mod:`l1sym.analysis.allmargin` (methods and references there)."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from ...errors import ConfigError, DimensionError
from .constants import DEDUPE_RTOL, GAIN_MAX, GAIN_MIN, MAG_NOISE, NYQUIST_SCAN_SAMPLES, PHASE_NOISE
from .delay import crossing_delay_margin, exact_delay_margin, gain_crossings, loop_response
from .loop import (
    Loop,
    _refine_peak,
    _sign_roots,
    _wrap_deg,
    as_loop,
    boundary_frequencies,
    disk_from_alpha,
    is_stable,
    is_unstable,
    require_well_posed,
    stability_measure,
)
from .results import ChannelMargins, GainCrossover, PhaseCrossover
from .scalar import brentq

#: ``delay_margin_method`` of each way the delay margin is made.
DELAY_METHODS = {
    "continuous": "PM / omega at each gain crossover (exact for a continuous loop)",
    "neutral": (
        "|L(inf)| > 1: with any delay tau > 0 the closed loop is of neutral type, with roots near "
        "Re s = ln|L(inf)| / tau > 0, so the delay margin is 0"
    ),
    "estimate": (
        "PM / omega at each gain crossover (the delay as e^(-j omega tau) on L): an estimate for a discrete loop "
        "given alone, exact for whole samples of delay"
    ),
    "delay_loop": (
        "exact input delay (delay_loop): the first tau = k dt + delta at which z^-k L_delta puts a closed-loop pole "
        "on the unit circle"
    ),
    "delay_model": "exact input delay (delay_model): largest tau with the closed loop stable on [0, tau)",
}

#: What ``evidence`` says of a discrete loop's frequency-domain delay margin, and how to get the exact one.
ESTIMATE_NOTE = (
    "delay_margin_s is an estimate: PM / omega turns L(e^(j omega dt)) by e^(-j omega tau), which is exact for "
    "whole samples of delay (z^-d) but not for a fraction of a sample, which acts on the sampled plant that a "
    "discrete L alone does not describe; give delay_loop (the loop with a fractional input delay) for the exact "
    "margin"
)


@dataclass(frozen=True)
class _GainMargins:
    upper: float  # inf: unbounded
    lower: float  # 0: none
    upper_rad_s: float
    lower_rad_s: float
    critical: tuple[float, ...]  # frequencies where the upper margin is reached
    crossings: tuple[tuple[float, float], ...]  # (frequency, Re L) where L is real


# -- single-input margins -------------------------------------------------------------------------------------------
def siso_margins(
    loop,
    *,
    delay_model: Callable | None = None,
    channel: int = 0,
    omega: np.ndarray | None = None,
    delay_loop: Callable | None = None,
) -> ChannelMargins:
    """All margins of one single-input loop (see the module docstring for the methods).

    Parameters
    ----------
    loop : Loop or anything :func:`~l1sym.analysis.allmargin.loop.as_loop` takes, single input
    delay_model : callable, optional
        ``delay_model(tau, channel) -> A_cl`` of the closed loop with an extra exact input delay ``tau`` at
        ``channel`` (discrete loops); makes ``delay_margin_s`` the exact largest stable delay.
    channel : int
        Passed to ``delay_model`` and ``delay_loop``.
    omega : array, optional
        The frequency grid (default :func:`~l1sym.analysis.allmargin.loop.frequency_grid`).
    delay_loop : callable, optional
        ``delay_loop(delta, channel) -> loop``: this loop with an extra fractional input delay ``delta`` in
        ``[0, dt]`` at ``channel``; makes ``delay_margin_s`` exact at a cost independent of its length
        (:func:`l1sym.analysis.allmargin.delay.crossing_delay_margin`; preferred over ``delay_model``).

    Returns
    -------
    ChannelMargins
    """
    loop = as_loop(loop)
    if loop.m != 1:
        raise DimensionError(f"siso_margins needs a single-input loop; got {loop.m} inputs (use allmargin)")
    require_well_posed(loop)
    dt = loop.dt
    if (delay_model is not None or delay_loop is not None) and not dt:
        raise ConfigError(
            "delay_model and delay_loop are for discrete loops (a closed-loop state matrix or a loop "
            "per delay); a continuous loop's delay margin PM / omega is already exact"
        )
    loop = loop.balanced()
    poles = loop.closed_poles(1.0)
    meas = stability_measure(poles, dt)
    bf, n_unstable = boundary_frequencies(loop)
    head = {
        "internally_stable": is_stable(poles, dt),
        ("closed_loop_spectral_radius" if dt else "closed_loop_max_real_part"): meas,
        "open_loop_unstable_poles": n_unstable,
        "open_loop_boundary_poles_rad_s": tuple(float(f) for f in bf),
        "dt": dt,
        "channel": None,
    }
    if not head["internally_stable"]:
        what = "spectral radius" if dt else "largest real part of the poles"
        return ChannelMargins(
            **head,
            notes=(
                f"the nominal closed loop is not internally stable ({what} {meas:.9g}): margins of an "
                "unstable loop are meaningless and are not reported",
            ),
        )
    notes: list[str] = []
    r = loop_response(loop, omega)
    gm = _gain_margins(loop, r, n_unstable, notes)
    gcs = _gain_crossovers(r)
    worst = min(gcs, key=lambda c: abs(c.phase_margin_deg)) if gcs else None
    dm_freq = min((c.delay_margin_s for c in gcs), default=math.inf)
    dm, method = _delay_margin(loop, r, dm_freq, delay_model, delay_loop, channel, notes, crossing_lags(gcs))
    if not gcs:
        notes.append(
            "no gain crossover (|L| < 1 at every frequency or > 1 at every one): the phase margin is unbounded"
        )
    if gm.upper == math.inf:
        notes.append("no finite upper gain margin: the loop stays stable for every larger gain")
    return ChannelMargins(
        **head,
        gain_margin=gm.upper,
        gain_margin_lower=gm.lower,
        gain_margin_db=20.0 * math.log10(gm.upper),
        gain_margin_rad_s=gm.upper_rad_s,
        gain_margin_lower_rad_s=gm.lower_rad_s,
        phase_crossover_rad_s=gm.critical,
        phase_crossovers=tuple(
            PhaseCrossover(rad_s=float(t), gain=-1.0 / re)
            for t, re in sorted(gm.crossings)
            if re != 0 and np.isfinite(re) and (GAIN_MIN <= abs(1.0 / re) <= GAIN_MAX)
        ),
        gain_crossovers=tuple(gcs),
        phase_margin_deg=worst.phase_margin_deg if worst else math.inf,
        crossover_rad_s=worst.rad_s if worst else math.nan,
        delay_margin_s=dm,
        delay_margin_freq_s=dm_freq,
        delay_margin_method=method,
        disk_margin=_disk_margin(r, bf),
        delay_margin_samples=(dm / dt if dm is not None else None) if dt else None,
        notes=tuple(notes),
    )


def _gain_margins(loop: Loop, r: dict, n_unstable: int, notes: list[str]) -> _GainMargins:
    """The upper and lower gain margins of a stable loop, decided by closed-loop eigenvalues between the
    candidate gains ``-1/Re L`` at the phase crossings (and the grid's ends); the gain ``-1/D`` at which the
    closed loop is ill-posed bounds the interval too."""
    dt = loop.dt
    w, L, seg, one, L_end = r["w"], r["L"], r["seg"], r["one"], r["ends"]
    phase_x = _sign_roots(lambda t: one(t).imag, w, L.imag, seg, PHASE_NOISE * np.abs(L))
    crossings = [(t, one(t).real) for t in phase_x] + [(e, v.real) for e, v in L_end.items()]
    pairs: list[tuple[float, float]] = []
    dropped: list[tuple[float, float]] = []
    for t, re in crossings:
        if re < 0 and np.isfinite(re):
            k = -1.0 / re
            (pairs if GAIN_MIN <= k <= GAIN_MAX else dropped).append((k, t))
    pairs.sort()
    ks: list[float] = []
    cand_w: dict[float, float] = {}
    for k, t in pairs:
        if not ks or k - ks[-1] > DEDUPE_RTOL * k:
            ks.append(k)
            cand_w[k] = t
    above = [c for c in ks if c > 1.0 * (1 + DEDUPE_RTOL)]
    below = [c for c in reversed(ks) if c < 1.0 * (1 - DEDUPE_RTOL)]
    upper = math.inf
    for i, c in enumerate(above):
        nxt = above[i + 1] if i + 1 < len(above) else 2.0 * c
        if not loop.stable(math.sqrt(c * nxt)):
            upper = c
            break
    if upper == math.inf and is_unstable(loop.closed_poles(GAIN_MAX), dt):
        # every candidate above 1 kept the loop stable, yet it is clearly unstable at GAIN_MAX (not merely a pole
        # driven onto a zero on the boundary): a crossing was missed by the grid; find the gain by eigenvalues
        lo = 2.0 * above[-1] if above else 1.0
        f = lambda lk: loop.stability(math.exp(lk)) - (1.0 if dt else 0.0)  # noqa: E731
        try:
            upper = math.exp(brentq(f, math.log(lo), math.log(GAIN_MAX), xtol=1e-13))
            notes.append(
                f"upper gain margin {upper:.6g} found by closed-loop eigenvalues, not at a phase crossover "
                "of the grid (a crossing the grid missed)"
            )
            cand_w[upper] = math.nan
        except ValueError:
            notes.append(
                f"the loop is unstable at the gain {GAIN_MAX:g} but the gain where it becomes so was not "
                "found between the candidates"
            )
    if upper == math.inf and any(k > GAIN_MAX for k, _ in dropped):
        notes.append(
            f"phase crossings with |L| < 1/{GAIN_MAX:g} ignored (below rounding); the loop is stable at "
            f"the gain {GAIN_MAX:g}"
        )
    lower = 0.0
    for i, c in enumerate(below):
        nxt = below[i + 1] if i + 1 < len(below) else 0.5 * c
        if not loop.stable(math.sqrt(c * nxt)):
            lower = c
            break
    # 1 + k D = 0: the closed loop is not defined at that gain (its poles pass through infinity), so the stable
    # interval around k = 1 ends there even when no eigenvalue test between the candidates sees it (a static L)
    d = float(loop.D[0, 0])
    if d < 0:
        k_ill = -1.0 / d
        where = math.inf if not dt else math.nan
        if 1.0 < k_ill < upper:
            upper = k_ill
            cand_w[upper] = where
            notes.append(f"1 + k L = 0 at infinite frequency for k = {k_ill:.6g}: the closed loop is ill-posed there")
        elif lower < k_ill < 1.0:
            lower = k_ill
            cand_w[lower] = where
            notes.append(f"1 + k L = 0 at infinite frequency for k = {k_ill:.6g}: the closed loop is ill-posed there")
    if lower == 0.0 and n_unstable:
        notes.append(f"the open loop has {n_unstable} unstable pole(s), yet no lower gain margin above {GAIN_MIN:g}")
    crit = tuple(
        float(t) for t, re in crossings if upper < math.inf and re < 0 and abs(-1.0 / re - upper) <= 1e-9 * upper
    )
    return _GainMargins(
        upper=upper,
        lower=lower,
        upper_rad_s=cand_w.get(upper, math.nan),
        lower_rad_s=cand_w.get(lower, math.nan) if lower else math.nan,
        critical=crit,
        crossings=tuple(crossings),
    )


def _gain_crossovers(r: dict) -> list[GainCrossover]:
    """Phase and frequency-domain delay margins at every gain crossover (an exact end where |L| = 1 to
    rounding included: MATLAB reports PM there)."""
    one = r["one"]
    gcs = []
    for t in gain_crossings(r):
        v = one(t)
        pm = _wrap_deg(180.0 + math.degrees(np.angle(v)))
        lag = math.radians(pm % 360.0)  # phase lag (rad) that puts L on -1
        if t == 0:
            dmt = 0.0 if lag == 0 else math.inf  # a delay does nothing at omega = 0
        elif not np.isfinite(t):
            dmt = 0.0  # |L(inf)| = 1: any delay rotates the high-frequency end onto -1 (a neutral loop)
        else:
            dmt = lag / t
        gcs.append(GainCrossover(rad_s=float(t), phase_margin_deg=pm, delay_margin_s=dmt))
    return gcs


def crossing_lags(gcs) -> list[tuple[float, float]]:
    """``(omega, lag)`` of each finite gain crossover: the phase lag in ``[0, 2 pi)`` that puts ``L`` on -1 there
    (a delay ``(lag + 2 pi k) / omega`` does)."""
    return [(c.rad_s, math.radians(c.phase_margin_deg % 360.0)) for c in gcs if np.isfinite(c.rad_s) and c.rad_s > 0]


def _delay_margin(
    loop: Loop,
    r: dict,
    dm_freq: float,
    delay_model,
    delay_loop,
    channel: int,
    notes: list[str],
    crossovers: Sequence[tuple[float, float]] = (),
):
    """``(delay_margin_s, method)``: exact from ``delay_loop`` or ``delay_model`` when given; 0 for a continuous
    loop with ``|L(inf)| > 1``; else the frequency-domain ``PM / omega`` -- for a discrete loop an estimate, also
    bounded by the whole samples of delay that destabilise where ``|L| >= 1`` at the Nyquist frequency."""
    dt = loop.dt
    if not dt:
        d_inf = abs(float(loop.D[0, 0]))
        if d_inf > 1.0 + MAG_NOISE:
            notes.append(
                f"|L(inf)| = {d_inf:.6g} > 1: any delay tau > 0 makes the closed loop a neutral delay system "
                f"with infinitely many roots near Re s = ln({d_inf:.6g}) / tau > 0, so the delay margin is 0 "
                f"(PM / omega, {dm_freq:.6g} s, does not see it)"
            )
            return 0.0, DELAY_METHODS["neutral"]
        return dm_freq, DELAY_METHODS["continuous"]
    if delay_loop is not None:
        dm, ev = crossing_delay_margin(delay_loop, channel, dt)
        if ev:
            notes.append(ev)
        return (math.inf if dm is None else dm), DELAY_METHODS["delay_loop"]
    if delay_model is not None:
        dm, ev = exact_delay_margin(
            delay_model, channel, dt, dm_freq if np.isfinite(dm_freq) else None, crossovers=crossovers
        )
        if ev:
            notes.append(ev)
        if dm is None and ev.startswith("no gain crossover"):
            dm = math.inf
        return dm, DELAY_METHODS["delay_model"]
    # a discrete loop given alone: PM / omega, and the Nyquist end, where a delay acts too and PM / omega does
    # not see it (|L| >= 1 there, or an open-loop pole at z = -1)
    dm = dm_freq
    w_nyq = math.pi / dt
    L_nyq = r["ends"].get(w_nyq)
    pole_at_nyquist = bool(np.any(np.abs(r["bf"] - w_nyq) <= 1e-9 * w_nyq))
    if pole_at_nyquist or (L_nyq is not None and abs(L_nyq) >= 1.0):
        d_max = NYQUIST_SCAN_SAMPLES if not np.isfinite(dm_freq) else min(math.ceil(dm_freq / dt), NYQUIST_SCAN_SAMPLES)
        first = next((d for d in range(1, d_max + 1) if not loop.with_sample_delay(d).stable()), None)
        where = (
            "the open loop has a pole at z = -1 (the Nyquist frequency)"
            if pole_at_nyquist
            else f"|L| = {abs(L_nyq):.4g} >= 1 at the Nyquist frequency"
        )
        txt = (
            f"{where}, where a delay acts too and PM / omega does not see it: for a sampled continuous plant a "
            "fraction of a sample of delay takes that end of L from L(-1) to -L(-1), across -1, so the exact "
            "delay margin there is below one sample"
        )
        if first is not None and first * dt < dm_freq:
            txt += (
                f"; whole samples of delay (z^-d, eigenvalues): unstable with {first}, so delay_margin_s is "
                f"{first} sample(s), not PM / omega = {dm_freq / dt:.4g} samples"
            )
            dm = first * dt
        notes.append(txt)
    notes.append(ESTIMATE_NOTE)
    return dm, DELAY_METHODS["estimate"]


def _disk_margin(r: dict, bf: np.ndarray):
    """The balanced disk margin: ``alpha = 1 / max |1/(1 + L) - 1/2|``, the peak refined between grid points."""
    w, L, seg, one, L_end = r["w"], r["L"], r["seg"], r["one"], r["ends"]
    with np.errstate(divide="ignore", invalid="ignore"):  # L = -1 exactly is a closed-loop pole on the boundary
        dev_vals = np.abs(1.0 / (1.0 + L) - 0.5)
    dev = lambda t: float(abs(1.0 / (1.0 + one(t)) - 0.5))  # noqa: E731
    extra = [(e, float(abs(1.0 / (1.0 + v) - 0.5))) for e, v in L_end.items()]
    t_peak, peak = _refine_peak(dev, w, dev_vals, seg, extra)
    if bf.size:
        peak = max(peak, 0.5)  # S -> 0 at a boundary pole: |S - 1/2| -> 1/2 there
    return disk_from_alpha(1.0 / peak if peak > 0 else math.inf, rad_s=t_peak)
