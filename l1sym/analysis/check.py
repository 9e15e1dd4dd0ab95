"""``l1sym check``: is the L1 design admissible for this plant, and is each law's loop stable?

:func:`check_config` gathers, for one config,

* Assumptions 1-5 (:mod:`l1sym.analysis.assumptions`), the non-minimum-phase zeros of
  ``H1``, the zeros of ``H2`` and whether ``C2 H1^-1 H2`` is proper;
* sampling adequacy: the leakage matrix ``B^-1 e^{A_s Ts} B``;
* per law: the poles of the full linearised sampled-data loop, its spectral
  radius, the unstable controller poles it inherits, the closed-loop zeros of
  ``r -> y``, ``f1 -> y``, ``f2 -> y`` against the baseline's, and the L1-norm
  condition;

as a :class:`~l1sym.analysis.check_results.ConfigCheck` (attributes; ``.to_dict()`` the JSON, SPEC §6,
``check``); :func:`l1sym.io.text.format_check` renders its JSON.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from typing import Any

import casadi as ca
import numpy as np

from ..config import Config, law_names, require_config
from ..config.sensor import SENSOR_NOT_IN_LOOPS
from ..design.adaptation import Adaptation, design_adaptation
from ..design.blocks import filter_orders
from ..design.build import design_from_config
from ..design.graph import ScheduledDesign
from ..design.laws import LawBlock
from ..design.model import DesignModel
from ..design.original import row_degrees
from ..design.record import plant_record
from ..errors import ConfigError, DimensionError, SamplingWarning, UnstableRealisationWarning
from ..formats import complex_text
from ..step.builder import Controller
from ..threads import single_blas_call
from ..tolerances import AXIS_RTOL, PBH_RTOL, UNIT_CIRCLE_TOL, ZERO_MATCH_RTOL
from ..zeros import circle_side, radius_text, transmission_zeros
from .assumptions import assumption_1, assumption_2, assumption_3, assumption_4, assumption_5, h1_zeros
from .bounds import law_bounds, reference_system
from .check_results import (
    CheckSchedule,
    CheckZeros,
    ConfigCheck,
    L1Condition,
    LawCheck,
    PathZeros,
    SamplingAdequacy,
    frozen_array,
    pairs,
)
from .integrity import loop_consistency, model_consistency, require_consistent
from .l1norm import MAX_STATES, l1_finite, l1_norm
from .linearize import (  # analysis_record, inside_schedule: margins shares them, from linearize (no check import)
    AnalysisPoint,
    LinearLoops,
    analysed_plant,
    analysis_record,
    inside_schedule,
    law_loops,
    unscheduled_kind,
)

__all__ = [
    "output_leakage",
    "sampling_adequacy",
    "steady_state_offsets",
    "original_properness",
    "h2_zeros",
    "h2_transmission_zeros",
    "law_stability",
    "closed_loop_zeros",
    "reference_system",
    "l1_condition",
    "check_config",
    "analysis_record",
    "inside_schedule",
    "pairs",
    "ConfigCheck",
    "LawCheck",
    "L1Condition",
    "SamplingAdequacy",
]


# -- sampling -------------------------------------------------------------------------------------


def _leakage(adaptation: Adaptation, B: np.ndarray, Ts: float) -> np.ndarray:
    import scipy.linalg  # here: 0.25-0.6 s to import, paid only where it computes

    return np.linalg.solve(B, scipy.linalg.expm(adaptation.A_s * Ts) @ B)


def output_leakage(adaptation: Adaptation, model: DesignModel, Ts: float | None = None) -> np.ndarray:
    """Per uncertainty channel j, the fraction of its steady-state effect on y that the sampled estimate leaves
    uncancelled: ``|H(0) (I - L) e_j| / |H(0) e_j|`` with ``L = B^-1 e^(A_s Ts) B`` and ``H(0) = [H1(0) H2(0)]``
    (``nan`` for a channel with no steady-state effect on y).

    Notes
    -----
    With constant f and ``Lambda = I`` the full laws settle at ``y - r = H(0) (I - L) f`` (see
    :func:`steady_state_offsets`), and with no adaptation at ``H(0) f``: the ratio is what sampling costs in
    the units of y.  It is a ratio of two quantities in the same units, so it does not change when a state or
    an uncertainty channel is measured in other units (a state in ft or in 100 ft, f2 per that state), nor with
    the scale of a column of ``B_2``; the entries of ``L - I`` do (an off-diagonal entry maps f_j to sigma_i in
    the ratio of their units).
    """
    import scipy.linalg  # here: 0.25-0.6 s to import, paid only where it computes

    Ts = adaptation.Ts if Ts is None else Ts
    B = model.B
    leak = np.linalg.solve(B, scipy.linalg.expm(adaptation.A_s * Ts) @ B)
    H0 = np.hstack([model.H1_dc, model.H2_dc]) if model.n > model.m else model.H1_dc
    effect = np.linalg.norm(H0, axis=0)
    left = np.linalg.norm(H0 @ (np.eye(model.n) - leak), axis=0)
    tiny = 1e-12 * max(float(np.max(effect)), np.finfo(float).tiny)
    return np.where(effect > tiny, left / np.where(effect > tiny, effect, 1.0), np.nan)


def sampling_adequacy(
    adaptation: Adaptation, model: DesignModel, *, limit: float = 0.05, target: float = 0.01
) -> SamplingAdequacy:
    """Is ``Ts`` fine enough for the estimate: the leakage matrix ``B^-1 e^{A_s Ts} B``, its cost at the output
    (:func:`output_leakage`, the verdict) and the sample time that brings that cost within ``target``.

    Notes
    -----
    With constant f the estimate settles where ``xhat - x = -Phi(Ts) B f``, so
    ``sigma_hat -> B^-1 e^{A_s Ts} B f`` (paper Eq. 20), not f.  An entry of
    that matrix far from the identity's is uncertainty of one channel read as
    another's (for the seed, matched leaking into unmatched), in the ratio of the two channels' units; the
    verdict is judged on the output-referred fraction instead, which does not depend on units.

    Returns
    -------
    SamplingAdequacy
        ``leakage``, ``output_leakage``, ``adequate``, ``Ts_for_target``, ...; the warning also in ``notes``.

    Warns
    -----
    SamplingWarning
        When a channel's output-referred leakage exceeds ``limit``.
    """
    B, Ts = model.B, adaptation.Ts
    leak = adaptation.leakage(B)
    dev = np.abs(leak - np.eye(model.n))
    i, j = np.unravel_index(int(np.argmax(dev)), dev.shape)
    per = output_leakage(adaptation, model)
    known = np.where(np.isnan(per), -np.inf, per)
    k = int(np.argmax(known))
    worst = float(per[k]) if np.isfinite(known[k]) else 0.0
    Ts_target = Ts
    if worst > target:
        lo, hi = 0.0, Ts
        for _ in range(200):
            mid = 0.5 * (lo + hi) if lo > 0 else hi / 2.0
            if np.nanmax(output_leakage(adaptation, model, mid), initial=0.0) > target:
                hi = mid
            else:
                lo = mid
            if lo > 0 and hi - lo <= 1e-6 * hi:
                break
        Ts_target = lo
    channel = f"f1[{k}]" if k < model.m else f"f2[{k - model.m}]"
    notes: tuple[str, ...] = ()
    if worst > limit:
        msg = (
            f"sampling: at steady state the estimate leaves {100 * worst:.3g} % of {channel}'s effect on y "
            f"uncancelled (output-referred leakage of B^-1 e^(A_s Ts) B, limit {100 * limit:g} %)"
        )
        if Ts_target >= 0.1 * Ts:
            msg += f"; Ts <= {Ts_target:.3g} s brings every channel within {100 * target:g} %"
        else:
            msg += (
                f"; {100 * target:g} % would take Ts <= {Ts_target:.3g} s ({Ts / Ts_target:.3g} times faster "
                "sampling), which is what the measure asks, not a rate to adopt: it measures the steady-state "
                "error of a constant uncertainty (sampling.steady_state), which a slower loop, an integrator in "
                "the baseline or a looser check.leakage_limit may accept"
            )
        notes = (msg,)
        warnings.warn(msg, SamplingWarning, stacklevel=2)
    return SamplingAdequacy(
        leakage=frozen_array(leak),
        worst_entry=(int(i), int(j)),
        worst_deviation=float(dev[i, j]),
        output_leakage=frozen_array(per),
        worst_channel=channel,
        worst_output_leakage=worst,
        limit=limit,
        target=target,
        Ts=Ts,
        Ts_for_target=Ts_target,
        adequate=worst <= limit,
        notes=notes,
    )


def steady_state_offsets(
    model: DesignModel, adaptation: Adaptation, f: np.ndarray, Lambda: np.ndarray | None = None
) -> dict[str, dict[str, list[float]]]:
    """Steady state of each law under constant ``f = [f1; f2]``, predicted from the leakage matrix alone.

    Notes
    -----
    At DC every filter is 1, so ``u_a = -M sigma_hat`` with ``M = [I, H1(0)^-1 H2(0)]``
    (``original`` and ``dcgain`` alike), ``M = [I, 0]`` (``matched``), ``M = 0``
    (``none``).  The estimate settles at ``sigma_hat = B^-1 e^{A_s Ts} B f_eff``
    where ``f_eff = [f1 + (Lambda - I) u_a; f2]`` (an input-gain error looks
    matched to the predictor), a linear equation in ``sigma_hat``.  Then
    ``y - r = H1(0) (Lambda u_a + f1) + H2(0) f2``.  With ``L_p = 0`` and
    ``Lambda = I`` this is ``H1(0) (f1 - sigma_1) + H2(0) (f2 - sigma_2)``: the
    whole steady-state error is the leakage's departure from the identity.  An integral baseline
    (``H1(0) = 0``) has no ``original`` or ``dcgain`` entry: those laws refuse it.
    """
    n, m = model.n, model.m
    Lam = np.eye(m) if Lambda is None else Lambda
    leak = adaptation.leakage(model.B)
    E = np.vstack([np.eye(m), np.zeros((n - m, m))])
    maps = {
        "none": np.zeros((m, n)),
        "matched": np.hstack([np.eye(m), np.zeros((m, n - m))]),
    }
    if not model.integral:  # an integral baseline's H1(0) = 0: the laws that invert it are refused
        full = np.hstack([np.eye(m), np.linalg.solve(model.H1_dc, model.H2_dc)]) if n > m else np.eye(m)
        maps.update(original=full, dcgain=full)
    out = {}
    for law, M in maps.items():
        sigma = np.linalg.solve(np.eye(n) + leak @ E @ (Lam - np.eye(m)) @ M, leak @ f)
        u_a = -M @ sigma
        y_minus_r = model.H1_dc @ (Lam @ u_a + f[:m]) + (model.H2_dc @ f[m:] if n > m else 0.0)
        out[law] = {"sigma_hat": sigma.tolist(), "u_a": u_a.tolist(), "y_minus_r": np.atleast_1d(y_minus_r).tolist()}
    return out


# -- zeros of H2 and properness of the original law -------------------------------------------------


def h2_zeros(model: DesignModel) -> list[list[list[float]]]:
    """Zeros of ``H2`` column by column (each unmatched direction), by AB08ND.

    They depend on the basis chosen for the unmatched directions (``B_2``): a column of ``B_2 S`` mixes the
    columns of ``B_2`` and has other zeros.  :func:`h2_transmission_zeros` are those of ``H2`` as a whole, the same
    for every basis of the columns of ``B_2``.
    """
    return [
        pairs(transmission_zeros(model.A_m, model.B_2[:, [j]], model.C, method="ab08nd"))
        for j in range(model.B_2.shape[1])
    ]


def h2_transmission_zeros(model: DesignModel) -> list[list[float]]:
    """Transmission zeros of ``H2 = C (sI - A_m)^-1 B_2`` as one (m x (n - m)) system, by AB08ND: unchanged when
    ``B_2`` is replaced by ``B_2 S`` for any invertible S (the invariant zeros of ``(A_m, B_2 S, C)`` are those of
    ``(A_m, B_2, C)``), so independent of the basis chosen for the unmatched directions."""
    if model.n == model.m:
        return []
    return pairs(transmission_zeros(model.A_m, model.B_2, model.C, method="ab08nd"))


def original_properness(model: DesignModel, filter_order) -> dict[str, Any]:
    """Is ``C2(s) H1(s)^-1 H2(s)`` proper with filters of order ``filter_order`` (one, or one per channel)?

    Row i of ``H1^-1 H2`` whose polynomial part has degree ``d_i`` needs ``k_i >= d_i``
    (:func:`l1sym.design.original.row_degrees`: the descriptor realisation of ``H1^-1 H2``, its infinite
    eigenvalues deflated by orthogonal transformations; no polynomials).  ``order_needed`` is the largest
    ``d_i`` (one order that suffices for every channel).
    """
    m = model.m
    orders = list(filter_orders(filter_order, m))
    given = filter_order if isinstance(filter_order, int) else orders
    if model.n == m:
        return {
            "order_needed": 0,
            "order_needed_per_channel": [0] * m,
            "filter_order": given,
            "filter_order_per_channel": orders,
            "proper": True,
            "failing_channels": [],
            "method": "no unmatched channel",
        }
    needed = [int(d) for d in row_degrees(model)]
    failing = [i + 1 for i in range(m) if orders[i] < needed[i]]
    return {
        "order_needed": max(needed),
        "order_needed_per_channel": needed,
        "filter_order": given,
        "filter_order_per_channel": orders,
        "proper": not failing,
        "failing_channels": failing,
        "method": "polynomial part of H1^-1 H2 per row (descriptor realisation, infinite eigenvalues deflated)",
    }


# -- per-law loops ----------------------------------------------------------------------------------


def _side_words(z: np.ndarray, s: np.ndarray) -> str:
    """Discrete poles ``z`` (their s-plane values ``s``) grouped by :func:`circle_side`, in words that agree with
    the values printed: ``on the unit circle, s = 0+1j, 0-1j (the imaginary axis; ...)``."""
    sides = circle_side(z)
    words = {
        "on": ("on the unit circle", f"the imaginary axis; ||z| - 1| <= {UNIT_CIRCLE_TOL:g}, z = e^(s Ts)"),
        "outside": ("outside the unit circle", "the right half plane"),
    }
    parts = []
    for side, (where, plane) in words.items():
        pick = sides == side
        if np.any(pick):
            parts.append(f"{where}, s = {', '.join(complex_text(v) for v in s[pick])} ({plane})")
    return " and ".join(parts)


def _count_words(z: np.ndarray) -> str:
    """``2 mode(s) on the unit circle are`` / ``1 mode(s) outside the unit circle and 1 on it are``."""
    sides = circle_side(z)
    n_on, n_out = int(np.sum(sides == "on")), int(np.sum(sides == "outside"))
    if n_out:
        return f"{n_out} mode(s) outside the unit circle" + (f" and {n_on} on it" if n_on else "") + " are"
    return f"{n_on} mode(s) on the unit circle are"


def _radius_words(rho: float, poles: np.ndarray) -> str:
    """Why a loop with spectral radius ``rho`` (>= 1 - UNIT_CIRCLE_TOL) is not asymptotically stable, in words
    that agree with ``rho``: poles on the unit circle are not called outside it."""
    sides = circle_side(poles)
    n_on, n_out = int(np.sum(sides == "on")), int(np.sum(sides == "outside"))
    if n_out:
        on = f" and {n_on} on it" if n_on else ""
        return (
            f"spectral radius {rho:.9g} > 1: {n_out} closed-loop pole(s) outside the unit circle{on}; the "
            "sampled-data loop is not internally stable"
        )
    return (
        f"spectral radius {radius_text(rho)}, within {UNIT_CIRCLE_TOL:g} of 1: {n_on} closed-loop pole(s) on the unit "
        "circle, none outside; the sampled-data loop is not asymptotically stable (marginal: a mode that neither "
        "decays nor grows, or grows slowly)"
    )


def law_stability(loops: LinearLoops, law: LawBlock, controller: Controller) -> LawCheck:
    """Internal stability of one law's full sampled-data loop (a realisable :class:`LawCheck` without its zeros,
    L1-norm condition and operating point).

    ``unstable_law_poles`` are the poles ``e^{p Ts}`` of the law's own
    realisation outside the unit circle (for ``original`` on a
    non-minimum-phase plant, ``e^{z Ts}`` of each RHP zero z);
    ``unstable_controller_poles`` those of the whole discrete controller
    ``[x; r] -> u_a``, whose predictor loop shifts them.  ``hidden_from_y`` lists unstable closed-loop poles that
    the output y does not see (PBH test): the loop then shows a tidy y while an
    internal state grows.
    """
    A_cl = loops.A_cl
    poles = np.linalg.eigvals(A_cl)
    rho = float(np.max(np.abs(poles)))
    stable = rho < 1.0 - UNIT_CIRCLE_TOL
    ctrl_poles = np.linalg.eigvals(loops.controller.A) if loops.controller.A.size else np.zeros(0)
    unstable_ctrl = ctrl_poles[np.abs(ctrl_poles) >= 1.0 - UNIT_CIRCLE_TOL]
    law_poles = np.exp(law.block.poles() * controller.Ts)
    unstable_law = law_poles[np.abs(law_poles) >= 1.0 - UNIT_CIRCLE_TOL]
    _, _, C, _ = loops.closed_loop_matrices()
    Cy = C[: loops.m]
    hidden = []
    N = A_cl.shape[0]
    tol = PBH_RTOL * max(1.0, float(np.linalg.norm(np.vstack([A_cl, Cy]), 2)))
    for p in poles[np.abs(poles) >= 1.0 - UNIT_CIRCLE_TOL]:
        if np.linalg.svd(np.vstack([p * np.eye(N) - A_cl, Cy]), compute_uv=False)[-1] <= tol:
            hidden.append(p)
    evidence = []
    if stable:
        evidence.append(f"all {poles.size} closed-loop poles inside the unit circle (spectral radius {rho:.9g})")
    else:
        evidence.append(_radius_words(rho, poles))
    if unstable_law.size:
        s_law = law.block.poles()[np.abs(law_poles) >= 1.0 - UNIT_CIRCLE_TOL]
        evidence.append(f"the law's realisation has pole(s) {_side_words(unstable_law, s_law)}")
    if unstable_ctrl.size:
        s_plane = np.log(unstable_ctrl.astype(complex)) / controller.Ts
        evidence.append(
            f"the controller itself has {unstable_ctrl.size} pole(s) {_side_words(unstable_ctrl, s_plane)}"
            + (
                "; the closed loop stabilises them, but an opened loop (a lost measurement) "
                "drifts, and a Nyquist count must include them"
                if stable
                else ""
            )
        )
    if hidden:
        evidence.append(
            f"{_count_words(np.array(hidden))} unobservable from y: y can look tidy while an "
            "internal state (u_a, the filter states) grows"
        )
    for note in law.notes:
        evidence.append(note)
    return LawCheck(
        realisable=True,
        internally_stable=bool(stable),
        spectral_radius=rho,
        poles=frozen_array(poles, complex),
        unstable_controller_poles=frozen_array(unstable_ctrl, complex),
        unstable_law_poles=frozen_array(unstable_law, complex),
        hidden_from_y=frozen_array(hidden, complex),
        notes=tuple(evidence),
    )


def closed_loop_zeros(loops: LinearLoops, *, rtol: float = ZERO_MATCH_RTOL) -> dict[str, dict[str, Any]]:
    """Zeros of the closed-loop paths ``r -> y``, ``f1 -> y``, ``f2[j] -> y`` (z-plane, AB08ND).

    The invariant zeros of the full realisation are split into ``transmission``
    zeros and ``cancelled`` ones (within ``rtol`` of a closed-loop pole: modes the
    path does not excite or see).
    """
    A, B, C, _ = loops.closed_loop_matrices()
    m, n = loops.m, loops.n
    Cy = C[:m]
    poles = np.linalg.eigvals(A)
    paths = {"r->y": list(range(m)), "f1->y": list(range(m, 2 * m))}
    for j in range(n - m):
        paths[f"f2[{j}]->y"] = [2 * m + j]
    out = {}
    for name, cols in paths.items():
        z = transmission_zeros(A, B[:, cols], Cy, method="ab08nd")
        keep: list[complex] = []
        cancelled: list[complex] = []
        for v in z:
            d = np.abs(poles - v)
            (cancelled if d.size and np.min(d) <= rtol * max(1.0, abs(v)) else keep).append(v)
        out[name] = {"transmission": np.array(keep, dtype=complex), "cancelled": np.array(cancelled, dtype=complex)}
    return out


def _compare_zeros(law: np.ndarray, base: np.ndarray, rtol: float = ZERO_MATCH_RTOL) -> tuple[np.ndarray, np.ndarray]:
    """(added, removed): zeros of ``law`` absent from ``base`` and vice versa."""

    def missing(a, b):
        rest, out = list(b), []
        for v in a:
            d = [abs(v - w) for w in rest]
            if d and min(d) <= rtol * max(1.0, abs(v)):
                rest.pop(int(np.argmin(d)))
            else:
                out.append(v)
        return np.array(out, dtype=complex)

    return missing(law, base), missing(base, law)


# -- L1-norm condition --------------------------------------------------------------------------------


def _axis_modes(G) -> np.ndarray:
    """The modes of ``G`` (a state-space system) within :data:`~l1sym.tolerances.AXIS_RTOL` of the imaginary axis,
    relative to its fastest mode, that reach its output: those :func:`l1sym.analysis.l1norm.l1_finite` calls
    stable when their real part rounds below 0 and unstable when it rounds above (decided on ``A`` shifted right
    past the band)."""
    A = np.atleast_2d(np.asarray(G.A, dtype=float))
    if not A.size:
        return np.zeros(0, dtype=complex)
    lam = np.linalg.eigvals(A)
    band = AXIS_RTOL * max(1.0, float(np.max(np.abs(lam))))
    near = lam[np.abs(lam.real) <= band]
    if not near.size or not l1_finite(A, G.B, G.C) or l1_finite(A + 2 * band * np.eye(A.shape[0]), G.B, G.C):
        return np.zeros(0, dtype=complex)
    return near


def l1_condition(
    model: DesignModel, law: LawBlock, K: tuple[float, float] | None, *, norms: bool = False
) -> L1Condition:
    """The L1-norm condition ``||G_m||_L1 K1 + ||G_um||_L1 K2 < 1``.

    Parameters
    ----------
    model : DesignModel
    law : LawBlock
        The law's realisation (its filters make the reference system).
    K : tuple of float or None
        The Lipschitz bounds ``(K1, K2)``, or None when none is known.
    norms : bool
        Compute the norms even when ``K1 = K2 = 0`` makes the condition hold whatever they are (for ``K_max``).

    Returns
    -------
    L1Condition
        ``holds`` (None: undecided), the norms (``inf`` infinite, None not computed), ``K_max`` (``inf``: any
        bound is tolerated), the evidence in ``notes``.

    Notes
    -----
    Hovakimyan & Cao, *L1 Adaptive Control Theory* (SIAM, 2010), Ch. 3
    (unmatched uncertainties): the condition
    ``||G_m||_L1 + ||G_um||_L1 l_0 < (rho_r - ||H_xm C K_g||_L1 ||r|| - rho_in) / (L_rho rho_r + B_0)``
    with ``l_0 = L2 / L1``.  For f globally Lipschitz in x (bounds K1, K2) the
    right side tends to ``1 / K1`` as ``rho_r -> inf``, which gives the small-gain
    form used here; it is the condition of the continuous reference system
    (``Lambda = I``, no delay).  ``K_max`` is the largest common bound
    ``K1 = K2`` it tolerates.  With ``K1 = K2 = 0`` (f independent of x) the condition holds exactly when both
    norms are finite, i.e. when no unstable mode of the reference system reaches x: that is decided from its
    eigenvectors (``l1sym.analysis.l1norm.l1_finite``) and the norms are not integrated (their cost grows
    with the system's time scales: a 747 altitude loop took 46 s of ``check``).
    """
    formula = "||G_m||_L1 K1 + ||G_um||_L1 K2 < 1 (small-gain form, Hovakimyan & Cao 2010, Ch. 3)"
    G_m, G_um = reference_system(model, law)
    unmatched = model.n > model.m
    if K is not None and K[0] == 0.0 and K[1] == 0.0 and not norms:
        used = [(name, G) for name, G in (("G_m", G_m), ("G_um", G_um)) if name == "G_m" or unmatched]
        infinite = [name for name, G in used if not l1_finite(G.A, G.B, G.C)]
        edge = [] if infinite else [(name, s) for name, G in used if (s := _axis_modes(G)).size]
        zero = (0.0, 0.0)
        if edge:  # a mode within rounding of the imaginary axis that reaches x: finite or not is not decided
            where = "; ".join(f"{name}: s = {', '.join(complex_text(v) for v in s)}" for name, s in edge)
            return L1Condition(
                holds=None,
                formula=formula,
                K=zero,
                value=None,
                notes=(
                    "undecided: the reference system has a mode within rounding of the imaginary axis that "
                    f"reaches x ({where}; |Re s| <= {AXIS_RTOL:g} of its fastest mode): at the edge of stability its "
                    "L1 norm is finite or not by less than the rounding",
                ),
            )
        if infinite:
            return L1Condition(
                holds=False,
                formula=formula,
                K=zero,
                value=0.0,
                notes=(
                    f"{' and '.join(infinite)} has an unstable mode that reaches x (H1^-1 unstable): its L1 norm "
                    "is infinite, so even K1 = K2 = 0 is not tolerated",
                ),
            )
        return L1Condition(
            holds=True,
            formula=formula,
            K=zero,
            value=0.0,
            notes=(
                "K1 = K2 = 0 (f1 and f2 do not depend on x) and no unstable mode of the reference system "
                "reaches x (its norms are finite): 0 < 1 whatever the norms, which were not computed",
            ),
        )
    if G_um.n_states > MAX_STATES:
        return L1Condition(
            holds=None,
            formula=formula,
            notes=(
                f"not computed: the reference system has {G_um.n_states} states, beyond the {MAX_STATES} "
                "the L1-norm routine serves here (its cost grows as states^3: a 50-state plant's "
                "check took 26 s, a 100-state one's 11 min)",
            ),
        )
    try:
        Nm = l1_norm(G_m.A, G_m.B, G_m.C, G_m.D)
        Num = l1_norm(G_um.A, G_um.B, G_um.C, G_um.D) if unmatched else None
    except DimensionError as exc:
        return L1Condition(holds=None, formula=formula, notes=(f"not computed: {exc}",))
    gm, gum = Nm.value, (Num.value if Num else 0.0)
    total = gm + gum
    computed = L1Condition(
        holds=None,
        formula=formula,
        G_m_L1=gm,
        G_m_error_bound=Nm.error_bound,
        G_um_L1=gum if np.isfinite(gum) else math.inf,
        G_um_error_bound=Num.error_bound if Num else 0.0,
        K_max=(1.0 / total if total > 0 else math.inf) if np.isfinite(total) else 0.0,
    )
    if not np.isfinite(total):
        return dataclasses.replace(
            computed,
            holds=False,
            notes=(
                "G_um has an unstable mode that reaches x (H1^-1 unstable): its L1 "
                "norm is infinite, no Lipschitz bound is tolerated",
            ),
        )
    if K is None:
        return dataclasses.replace(
            computed,
            notes=(
                f"no Lipschitz bound known (give check.lipschitz or check.state_box); "
                f"the condition tolerates K1 = K2 < {computed.K_max:.6g}",
            ),
        )
    value = gm * K[0] + gum * K[1]
    return dataclasses.replace(
        computed,
        holds=bool(value < 1.0),
        K=K,
        value=value,
        notes=(
            f"||G_m|| K1 + ||G_um|| K2 = {gm:.6g} x {K[0]:.4g} + {gum:.6g} x {K[1]:.4g} = {value:.6g}"
            f" {'<' if value < 1 else '>='} 1",
        ),
    )


def _g_norms(l1: L1Condition) -> tuple[float, float] | None:
    """``||G_m||_L1``, ``||G_um||_L1`` of an ``l1_condition`` entry with their error bounds (None: not computed)."""
    if l1.G_m_L1 is None or l1.G_um_L1 is None:
        return None
    return l1.G_m_L1 + (l1.G_m_error_bound or 0.0), l1.G_um_L1 + (l1.G_um_error_bound or 0.0)


# -- the whole check ---------------------------------------------------------------------------------


def _depends_any(f) -> bool:
    t, x = ca.SX.sym("t"), ca.SX.sym("x", f.size1_in(1))
    return bool(ca.depends_on(f(t, x), ca.vertcat(t, x)))


@single_blas_call
def check_config(
    config: Config,
    *,
    at: float | None = None,
    nominal: bool = False,
    t: float = 0.0,
    x=None,
    l1_norms: bool = False,
    allow_jump: bool = False,
) -> ConfigCheck:
    """Everything ``l1sym check`` reports for ``config`` (docs: json.rst, ``check``), as attributes.

    Parameters
    ----------
    config : Config
    at : float, optional
        For a scheduled config: analyse the design frozen at p = ``at`` only (LTI-shaped report).
        Without it a scheduled config is analysed at every table node (``schedule.points``).
    nominal : bool
        Analyse the design model with the uncertainty excluded (f = 0, Lambda = I, no delay).
    t : float
        The time the plant's time-varying parts are frozen at, s.
    x : array_like, optional
        The (absolute) plant state to linearise at; default the closed loop's equilibrium for r = 0.
    l1_norms : bool
        Integrate the L1 norms of the reference system (and give ``K_max``) even when ``K1 = K2 = 0`` makes the
        L1-norm condition hold whatever they are (:func:`~l1sym.analysis.check.l1_condition`).
    allow_jump : bool
        Linearise even where the operating point is on a jump of the plant's expressions (refused otherwise:
        docs/semantics.rst, *Jumps in the linearised loop*); each law's ``operating_point.jumps`` says so.

    Returns
    -------
    ConfigCheck
        ``.assumptions``, ``.nmp_zeros``, ``.K_r``, ``.H1_dc``, ``.B_2``, ``.zeros``, ``.sampling`` and per law
        ``.laws[law]`` (:class:`~l1sym.analysis.check_results.LawCheck`: ``internally_stable``,
        ``spectral_radius``, ``poles`` as complex arrays, ``l1_condition``, ...); ``inf`` unbounded, ``None`` not
        computed, prose in ``notes``.  ``.to_dict()`` is the document of ``l1sym check --json`` (and
        ``report["laws"]`` its entry).  Warnings raised on the way (sampling, near cancellations, unstable
        realisations) are re-emitted and also listed in ``warnings``.

    Raises
    ------
    ConfigError
        ``at`` for a config without a schedule, or outside the schedule's range.

    Examples
    --------
    >>> import l1sym
    >>> report = l1sym.check_config(l1sym.default_config())
    >>> sorted(report.laws)
    ['dcgain', 'matched', 'none', 'original']
    >>> report.laws["dcgain"].internally_stable, round(report.laws["dcgain"].spectral_radius, 4)
    (True, 0.995)
    >>> report.laws["dcgain"].l1_condition.K_max is None  # K1 = K2 = 0: the norms were not needed
    True
    >>> report.to_dict()["laws"]["dcgain"]["internally_stable"]
    True
    """
    require_config(config, "check_config")
    point = AnalysisPoint(t=t, x=x, nominal=nominal, allow_jump=allow_jump).for_plant(config.plant.n)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        if config.sensor is not None:
            warnings.warn(SENSOR_NOT_IN_LOOPS, UserWarning, stacklevel=2)
        design = design_from_config(config)
        if at is not None and not design.scheduled:
            raise ConfigError(
                f"at is for a scheduled config (a design with a [schedule] table); {config.name!r} has none ({unscheduled_kind(config)})",
                parameter="at",
            )
        if design.scheduled and at is None:
            assert design.p_range is not None  # a scheduled design has its range
            points = tuple(
                dataclasses.replace(_check(config, design.frozen(p), point.at(float(p)), l1_norms), p=float(p))
                for p in design.nodes
            )
            p_lo, p_hi = design.p_range
            report = ConfigCheck(
                name=config.name,
                Ts=config.controller.Ts,
                schedule=CheckSchedule(variable=design.variable, range=(p_lo, p_hi), points=points),
            )
        else:
            frozen = design
            if design.scheduled:
                p_at = inside_schedule(at, design)
                point, frozen = point.at(p_at), design.frozen(p_at)
            report = _check(config, frozen, point, l1_norms)
    seen = []
    for w in caught:
        text = str(w.message)
        if text not in seen:
            seen.append(text)
            warnings.warn(text, w.category if issubclass(w.category, Warning) else SamplingWarning, stacklevel=2)
    if design.nonlinear is not None and not design.nonlinear.affine:
        seen.append(
            "nonlinear plant: its departure from the design model (F minus its Jacobian at the trim) is not "
            "part of [uncertainty], so A1, A2 and the L1-norm condition do not account for it; only the "
            "simulator flies it"
        )
    return dataclasses.replace(report, warnings=tuple(seen), plant_record=plant_record(config, design))


def _complex(pair_list) -> np.ndarray:
    """``[re, im]`` pairs back as a read-only complex array (exactly: the pairs are the doubles)."""
    return frozen_array([complex(re, im) for re, im in pair_list], complex)


def _check(config: Config, design: ScheduledDesign, at: AnalysisPoint, l1_norms: bool = False) -> ConfigCheck:
    """The check of one LTI (or frozen) design at ``at``."""
    c, chk = config.controller, config.check
    model = design.nominal
    plant = analysed_plant(config, design, at)
    unc = plant.uncertainty
    horizon = config.simulation.t_final
    zeros = h1_zeros(model, axis_rtol=chk.axis_rtol)
    a2 = assumption_2(unc.f1, unc.f2, chk.state_box, horizon)
    assumptions = {
        "A1": assumption_1(unc.f1, unc.f2, horizon),
        "A2": a2,
        "A3": assumption_3(chk.unmodelled, model.n),
        "A4": assumption_4(unc.Lambda, chk),
        "A5": assumption_5(zeros, integral=model.integral),
    }
    adaptation = design_adaptation(model, c.Ts, c.L_p)
    consistency = model_consistency(model, default_B2=config.plant.B_2 is None, zeros=zeros)
    check_zeros = CheckZeros(
        H1=frozen_array(zeros["zeros"], complex),
        H1_ab08nd=frozen_array(zeros["zeros_ab08nd"], complex),
        methods_agree_to=zeros["max_difference"],
        H1_marginal=frozen_array(zeros["classification"].marginal, complex),
        near_cancellations=tuple(frozen_array(np.atleast_1d(p), complex) for p in zeros["near_cancellations"]),
        uncontrollable_modes=frozen_array(zeros["uncontrollable_modes"], complex),
        unobservable_modes=frozen_array(zeros["unobservable_modes"], complex),
        H2=tuple(_complex(z) for z in h2_zeros(model)),
        H2_transmission=_complex(h2_transmission_zeros(model)),
        original_properness=original_properness(model, c.filter_order),
    )
    sampling = sampling_adequacy(adaptation, model, limit=chk.leakage_limit)
    f_const = [np.asarray(f(0.0, np.zeros(model.n))).reshape(-1) for f in (unc.f1, unc.f2)]
    if not any(_depends_any(f) for f in (unc.f1, unc.f2)):
        sampling = dataclasses.replace(
            sampling, steady_state=steady_state_offsets(model, adaptation, np.concatenate(f_const), unc.Lambda)
        )
    K = chk.lipschitz if chk.lipschitz is not None else (tuple(a2.data["K"]) if a2.holds else None)
    laws: dict[str, LawCheck] = {}
    bounds: dict[str, Any] = {}
    base_zeros = None
    known: dict[tuple, Any] = {}  # what the laws' bounds share, computed once (bounds.law_bounds)
    wanted = chk.laws if chk.laws is not None else law_names()
    order = ["none"] + [law for law in wanted if law != "none"]
    for law, controller, point, loops, error in law_loops(config, design, plant, order, at):
        if error is not None:
            laws[law] = LawCheck(realisable=False, notes=(str(error),))
            continue
        if controller.law.unstable:
            warnings.warn(f"law '{law}': {controller.law.notes[0]}", UnstableRealisationWarning, stacklevel=2)
        consistency += loop_consistency(loops, controller)
        entry = law_stability(loops, controller.law, controller)
        zc = closed_loop_zeros(loops)
        if law == "none":
            base_zeros = zc
        paths = {}
        assert base_zeros is not None  # the law "none" comes first
        for path, zz in zc.items():
            added, removed = _compare_zeros(zz["transmission"], base_zeros[path]["transmission"])
            paths[path] = PathZeros(
                zeros=frozen_array(zz["transmission"], complex),
                cancelled=frozen_array(zz["cancelled"], complex),
                added_vs_baseline=frozen_array(added, complex),
                removed_vs_baseline=frozen_array(removed, complex),
            )
        condition = l1_condition(model, controller.law, K, norms=l1_norms)
        entry = dataclasses.replace(entry, closed_loop_zeros=paths, l1_condition=condition, operating_point=point)
        if law in wanted:
            laws[law] = entry
            bounds[law] = law_bounds(config, design, plant, controller, G_norms=_g_norms(condition), known=known)
    require_consistent(consistency, "assumption verdicts or stability")
    return ConfigCheck(
        name=config.name,
        assumptions=assumptions,
        nmp_zeros=frozen_array(zeros["classification"].unstable, complex),
        K_r=frozen_array(model.K_r),
        H1_dc=frozen_array(model.H1_dc),
        B_2=frozen_array(model.B_2),
        zeros=check_zeros,
        sampling=sampling,
        plant={"input_gain": unc.Lambda.tolist(), "input_delay": unc.tau},
        Ts=c.Ts,
        baseline=c.baseline,
        laws=laws,
        bounds=bounds,
        analysis=analysis_record(plant, at),
        consistency=tuple(consistency),
    )
