"""Margins at a continuous point of the sampled-data loop: the actuator of a continuous baseline.

With the paper's continuous baseline the actuator receives ``u(t) = -k_x x(t) + K_r r + Lambda u_a,k``: the
baseline's feedback is continuous, the adaptive signal is held.  Broken there, the loop is a sampled-data loop
cut at a continuous signal.  Such a loop is linear but periodically time-varying: a sinusoid injected at ``u``
comes back with the aliases ``omega + 2 pi k / Ts`` of itself, so it has no frequency response ``L(j omega)``,
and the phase and disk margins, which are defined on one, are not defined there (``null`` with the reason).
The perturbations themselves are still well defined and are analysed exactly as perturbed hybrid loops:

* **gain margin**: a gain ``k`` at channel ``j`` of the continuous input, ``x' = A0 x + B_u K (U_x x +
  U_v v)`` (``K = diag(1, .., k, .., 1)``), is again an LTI plant with a held input; its exact zero-order hold
  closed with the discrete controller gives the loop's state matrix at the samples, and the loop is stable
  exactly when that matrix is (the plant's state between samples is then bounded).  The gain margins are the
  nearest gains above and below 1 where its spectral radius reaches 1: a scan in ``log k`` in steps of
  :data:`GAIN_STEP` out to :data:`GAIN_LIMIT`, then Brent's method on the spectral radius.  (Not a frequency
  sweep: ``k`` enters through ``e^{(A0 + k ...) Ts}``, so there are no exact candidate gains to test.)
* **delay margin**: a delay ``tau`` at channel ``j`` of ``u`` delays the held part exactly (the modified
  z-transform of :func:`l1sym.plant.sampling.plant_matrices`, as for the plant's own input delay) and the
  continuous baseline feedback ``U_x x(t - tau)``, which makes the loop a delay-differential one; that path
  goes through a chain of [4/4] Pade sections, each spanning at most ``PADE_STEP`` rad of phase at
  :data:`PADE_MARGIN` times the loop's highest characteristic frequency.  The largest stable ``tau`` is found by
  the engine's exact-delay scan (:func:`l1sym.analysis.allmargin.exact_delay_margin`); ``--verify`` repeats the
  closed loops at ``DM (1 -+ 1 %)`` with twice the sections.

Here ``u = command(t, x, v, r)`` is the true plant's actuator input (its Jacobians ``U_x = du/dx``,
``U_v = du/dv`` at the operating point), ``B_u = dF/du = (dF/dv) U_v^-1`` and ``A0 = dF/dx - B_u U_x`` the
plant without its actuator: all from the plant's one graph.  For a digital baseline ``U_x = 0`` and the same
construction gives the discrete actuator break's margins (a test compares them).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..errors import ConfigError, InconsistentModelError
from ..plant.sampling import plant_matrices
from ..zoh import zoh_matrices
from .allmargin import STABLE_TOL, VERIFY_REL, Check, HybridChannelMargins, MultiLoopMargins, allmargin
from .allmargin.constants import PADE_STEP
from .allmargin.delay import exact_delay_margin
from .allmargin.results import worst_channel_summary
from .allmargin.scalar import brentq
from .allmargin.verify import _pade_chain

__all__ = [
    "ActuatorSplit",
    "actuator_split",
    "closed_with",
    "hybrid_margins",
    "verify_hybrid",
    "GAIN_STEP",
    "GAIN_LIMIT",
    "PADE_MARGIN",
    "PHASE_REASON",
    "DISK_REASON",
]

#: Ratio between neighbouring gains of the scan (0.42 dB): an instability window narrower than that, between two
#: stable gains, could be stepped over (a hybrid loop's spectral radius is smooth in k).
GAIN_STEP = 1.05
#: The scan ends at these gains (+-60 dB, the largest requirement l1sym takes): beyond, the margin is reported
#: as unbounded with the bound in ``evidence``.
GAIN_LIMIT = 1e3
#: The Pade chain is sized for this many times the loop's highest characteristic frequency.
PADE_MARGIN = 1.5

PHASE_REASON = (
    "not defined at a continuous point of a sampled-data loop: broken there the loop is periodically "
    "time-varying (an input at omega returns with its aliases omega + 2 pi k / Ts), so it has no "
    "frequency response L(j omega) on which a phase margin is defined; the gain and delay margins are "
    "perturbations of the hybrid loop itself and are given"
)
DISK_REASON = (
    "not defined at a continuous point of a sampled-data loop: the disk margin is defined on the frequency "
    "response L(j omega), which a loop broken at a continuous point of a sampled-data system does not have"
)


@dataclass(frozen=True)
class ActuatorSplit:
    """The continuous plant at the point split at its actuator input ``u``: ``x' = A0 x + B_u u``,
    ``u = U_x x + U_v v`` (``v`` the controller's held output)."""

    A0: np.ndarray
    B_u: np.ndarray
    U_x: np.ndarray
    U_v: np.ndarray


def actuator_split(loops) -> ActuatorSplit:
    """:class:`ActuatorSplit` of a :class:`~l1sym.analysis.linearize.LinearLoops` (from the plant graph's
    Jacobians)."""
    if loops.actuator is None:
        raise ConfigError("the loop was linearised without its actuator's Jacobians")
    U_x, U_v = loops.actuator
    A, B_v = loops.continuous[0], loops.continuous[1]
    if np.linalg.cond(U_v) > 1e12:
        raise ConfigError(
            "loop_break 'actuator' needs an actuator whose input reaches the plant (du/dv invertible); "
            f"du/dv = {np.array2string(U_v, precision=4)} is singular (a zero input or actuator gain)",
            parameter="loop_break",
        )
    B_u = B_v @ np.linalg.inv(U_v)
    return ActuatorSplit(A - B_u @ U_x, B_u, U_x, U_v)


def _pade(tau: float, sections: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    P = _pade_chain(tau, sections)
    return P.A, P.B, P.C, P.D


def closed_with(
    loops, split: ActuatorSplit, channel: int, *, gain: float = 1.0, tau: float = 0.0, sections: int = 0
) -> np.ndarray:
    """State matrix at the samples of the hybrid loop with ``gain`` and an extra delay ``tau`` (s) at ``channel``
    of the continuous actuator input (the delayed feedback through ``sections`` Pade sections)."""
    K = loops.controller
    C_v, D_vx, _ = K.input_rows
    n, m = loops.n, loops.m
    e = np.zeros(m)
    e[channel] = 1.0
    G = np.diag(1.0 + (gain - 1.0) * e)
    A = split.A0 + split.B_u @ G @ split.U_x
    B = split.B_u @ G  # the input is w = U_v v, held (and delayed like v)
    tau0 = float(np.max(np.asarray(loops.tau, dtype=float)))
    taus = np.full(m, tau0)
    if tau > 0:
        taus[channel] += tau
        Ap, Bp, Cp, Dp = _pade(tau, max(1, sections))
        b = B[:, [channel]]  # carries the channel's gain
        u_j = split.U_x[[channel]]
        # the channel's feedback U_x[j] x reaches the plant through the chain instead of directly
        A = np.block([[A + b @ (Dp - 1.0) @ u_j, b @ Cp], [Bp @ u_j, Ap]])
        B = np.vstack([B, np.zeros((Ap.shape[0], m))])
    N = A.shape[0]
    if not np.any(taus):  # no delay line: one exponential (what plant_matrices gives then, at a seventh the cost)
        Ad, Phi = zoh_matrices(A, loops.Ts)
        P_A, P_B, Cx = Ad, Phi @ B, np.eye(N)[:n]
    else:
        P = plant_matrices(A, B, np.zeros((N, m)), np.zeros((N, 1)), loops.Ts, taus if m > 1 else float(taus[0]))
        P_A, P_B, Cx = P.A, P.B_u, P.C_x[:n]
    Bw = P_B @ split.U_v
    return np.block([[P_A + Bw @ D_vx @ Cx, Bw @ C_v], [K.B_x @ Cx, K.A]])


def _rho(M: np.ndarray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(M)))) if M.size else 0.0


def _gain_margin(rho, upward: bool) -> tuple[float | None, str]:
    """The nearest gain beyond 1 (above or below) where ``rho(k)`` reaches 1: scan, then Brent in log k."""
    steps = int(math.ceil(math.log(GAIN_LIMIT) / math.log(GAIN_STEP)))
    sign = 1.0 if upward else -1.0
    prev = 0.0
    for i in range(1, steps + 1):
        lk = sign * min(i * math.log(GAIN_STEP), math.log(GAIN_LIMIT))
        if rho(math.exp(lk)) >= 1.0 - STABLE_TOL:
            root = brentq(lambda s: rho(math.exp(s)) - (1.0 - STABLE_TOL), prev, lk, xtol=1e-13, maxiter=200)
            return math.exp(root), ""
        prev = lk
    side = "larger" if upward else "smaller"
    return None, (
        f"stable for every {side} gain scanned, to {GAIN_LIMIT if upward else 1 / GAIN_LIMIT:g} (steps of "
        f"{20 * math.log10(GAIN_STEP):.2g} dB)"
    )


@dataclass(frozen=True)
class _Scales:
    """What sizes the scans: the loop's highest characteristic frequency (rad/s) and, per channel, a delay."""

    w_max: float
    delays: tuple[float, ...]


def _scales(loops, split: ActuatorSplit) -> _Scales:
    """The continuous plant's modes with and without its actuator and the crossovers of the baseline loop alone
    (where the delayed feedback must be right); per channel the smaller delay margin of the baseline loop alone
    and of the discrete loop broken at the adaptive signal (the scan's scale: the hybrid margin need not lie
    below either, and the scan reaches past them)."""
    m = loops.m
    w = [float(np.max(np.abs(np.linalg.eigvals(M)))) for M in (loops.continuous[0], split.A0) if M.size]
    cands: list[list[float | None]] = [[] for _ in range(m)]
    results = [(allmargin((*loops.loop_matrices("adaptive"), loops.Ts)), True)]
    if np.any(split.U_x):
        results.append((allmargin((split.A0, split.B_u, -split.U_x, np.zeros((m, m)), 0.0)), False))
    for res, discrete in results:
        for j, c in enumerate(res.channels if isinstance(res, MultiLoopMargins) else [res]):
            if not discrete:
                w += [g.rad_s for g in c.gain_crossovers or () if np.isfinite(g.rad_s)]
            cands[j].append(c.delay_margin_freq_s if discrete else c.delay_margin_s)
    delays = tuple(
        min([v for v in cj if v is not None and np.isfinite(v) and v > 0] or [10.0 * loops.Ts]) for cj in cands
    )
    return _Scales(max(w) if w else 1.0 / loops.Ts, delays)


def _sections(w_max: float, tau: float, factor: int = 1) -> int:
    return factor * max(1, int(math.ceil(PADE_MARGIN * w_max * tau / PADE_STEP)))


def delay_model(loops, split: ActuatorSplit, w_max: float, *, factor: int = 1):
    """``delay_model(tau, channel) -> A_cl`` of the hybrid loop (``factor`` times the usual Pade sections)."""

    def closed(tau: float, channel: int) -> np.ndarray:
        return closed_with(loops, split, channel, tau=tau, sections=_sections(w_max, tau, factor))

    return closed


def _channel(loops, split: ActuatorSplit, channel: int, dm_model, guess: float) -> HybridChannelMargins:
    rho_k = lambda k: _rho(closed_with(loops, split, channel, gain=k))  # noqa: E731
    upper, why_up = _gain_margin(rho_k, True)
    lower, why_low = _gain_margin(rho_k, False)
    notes = [w for w in (why_up, why_low) if w]
    dm, why = None, ""
    for scale in (1.0, 8.0, 64.0):  # the scan's reach is a few times the guess: widen it before giving up
        dm, why = exact_delay_margin(dm_model, channel, loops.Ts, guess * scale)
        if dm is not None:
            break
    if why:
        notes.append(why)
    if dm is None and why.startswith("stable for every extra delay scanned"):
        dm = math.inf  # stable to the end of the scan (the bound in notes)
    upper = math.inf if upper is None else upper
    return HybridChannelMargins(
        internally_stable=True,
        closed_loop_spectral_radius=rho_k(1.0),
        gain_margin=upper,
        gain_margin_lower=lower or 0.0,
        gain_margin_db=20.0 * math.log10(upper),
        gain_margin_method=(
            f"closed-loop eigenvalues of the hybrid loop with the gain at the continuous input: a "
            f"scan in steps of {20 * math.log10(GAIN_STEP):.2g} dB to +-"
            f"{20 * math.log10(GAIN_LIMIT):.0f} dB, then Brent's method"
        ),
        phase_margin_reason=PHASE_REASON,
        delay_margin_s=dm,
        delay_margin_samples=dm / loops.Ts if dm is not None else None,
        delay_margin_method=(
            "exact delay of the held command (modified z-transform) and the continuous baseline "
            "feedback through [4/4] Pade sections (at most 0.5 rad each at 1.5 times the loop's "
            "highest characteristic frequency): largest tau with the hybrid loop stable on "
            "[0, tau)"
        ),
        disk_margin_reason=DISK_REASON,
        notes=tuple(notes),
    )


def hybrid_margins(loops) -> HybridChannelMargins | MultiLoopMargins:
    """Margins of the loop broken at the continuous actuator input (see the module docstring): per channel
    (loop-at-a-time, every other channel closed) and, for m > 1, the worst channel's beside them."""
    split = actuator_split(loops)
    rho = loops.spectral_radius()
    stable = rho < 1.0 - STABLE_TOL
    if not stable:
        return HybridChannelMargins(
            internally_stable=False,
            closed_loop_spectral_radius=rho,
            notes=(
                f"the nominal closed loop is not internally stable (spectral radius {rho:.9g}): margins of an "
                "unstable loop are meaningless",
            ),
        )
    if abs(_rho(closed_with(loops, split, 0)) - rho) > 1e-9:
        raise InconsistentModelError(
            f"refusing to report margins at the actuator: the hybrid loop at unit gain has "
            f"spectral radius {_rho(closed_with(loops, split, 0)):.12g}, the sampled loop "
            f"{rho:.12g}"
        )
    scales = _scales(loops, split)
    dm_model = delay_model(loops, split, scales.w_max)
    chans = [_channel(loops, split, j, dm_model, scales.delays[j]) for j in range(loops.m)]
    if loops.m == 1:
        return replace(chans[0], closed_loop_spectral_radius=rho)
    chans = [replace(c, channel=j) for j, c in enumerate(chans)]
    return MultiLoopMargins(
        internally_stable=True,
        closed_loop_spectral_radius=rho,
        dt=loops.Ts,
        channels=tuple(chans),
        disk_margin=None,
        disk_margin_reason=DISK_REASON,
        phase_margin_reason=PHASE_REASON,
        **worst_channel_summary(chans),
    )


def verify_hybrid(loops, margins, *, rel: float = VERIFY_REL) -> tuple[Check, ...]:
    """Second methods: closed-loop eigenvalues at ``GM (1 -+ rel)`` (and the lower margin), and the delayed loop at
    ``DM (1 -+ rel)`` with twice the Pade sections (the chain's convergence)."""
    if not margins.internally_stable:
        return ()
    split = actuator_split(loops)
    fine = delay_model(loops, split, _scales(loops, split).w_max, factor=2)
    out = []
    chans = margins.channels if isinstance(margins, MultiLoopMargins) else [margins]
    for j, c in enumerate(chans):

        def check(what, a, b, stable_a=True):
            ok = (a < 1.0 - STABLE_TOL) == stable_a and (b >= 1.0 - STABLE_TOL) == stable_a
            out.append(  # noqa: B023
                Check(
                    what=what,
                    ok=bool(ok),
                    measure="spectral_radius",
                    inside=a,
                    outside=b,
                    channel=j if loops.m > 1 else None,  # noqa: B023
                )
            )

        rho_k = lambda k: _rho(closed_with(loops, split, j, gain=k))  # noqa: B023, E731
        gm = c.gain_margin
        if gm and np.isfinite(gm):
            check(
                f"gain margin {gm:.6g} at the continuous input: hybrid closed loop at GM x (1 -+ {rel:g})",
                rho_k(gm * (1 - rel)),
                rho_k(gm * (1 + rel)),
            )
        gl = c.gain_margin_lower
        if gl:
            check(
                f"lower gain margin {gl:.6g} at the continuous input: hybrid closed loop at GM_low x (1 +- {rel:g})",
                rho_k(gl * (1 + rel)),
                rho_k(gl * (1 - rel)),
            )
        dm = c.delay_margin_s
        if dm and np.isfinite(dm):
            check(
                f"delay margin {dm:.6g} s at the continuous input: hybrid loop at DM x (1 -+ {rel:g}), twice the "
                "Pade sections",
                _rho(fine(dm * (1 - rel), j)),
                _rho(fine(dm * (1 + rel), j)),
            )
    return tuple(out)
