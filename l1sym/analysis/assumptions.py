"""Assumptions 1-5 of the L1 design (paper Section II), each decided with its evidence.

Every function returns a :class:`Verdict`: ``holds`` is ``True``, ``False`` or
``None`` (cannot be decided from what the config gives; ``evidence`` says why
and what would decide it).  A verdict is never ``True`` on a guess: where a
bound is estimated by sampling, ``evidence`` says so and ``scope`` says over
which set.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from ..config import CheckConfig, UnmodelledConfig
from ..design.model import DesignModel
from ..errors import SamplingWarning
from ..formats import complex_text
from ..zeros import classify_zeros, decoupled_modes, near_cancellations, transmission_zeros
from .l1norm import l1_norm

__all__ = [
    "Verdict",
    "assumption_1",
    "assumption_2",
    "assumption_3",
    "assumption_4",
    "assumption_5",
    "h1_zeros",
    "DISCONTINUOUS_OPS",
]

#: CasADi operations that make an expression discontinuous (sampling cannot bound its Lipschitz constant).
DISCONTINUOUS_OPS = {
    getattr(ca, f"OP_{name}")
    for name in (
        "SIGN",
        "FLOOR",
        "CEIL",
        "IF_ELSE_ZERO",
        "LT",
        "LE",
        "EQ",
        "NE",
        "NOT",
        "AND",
        "OR",
        "FMOD",
        "REMAINDER",
    )
}


@dataclass(frozen=True)
class Verdict:
    """The decision on one assumption: ``holds`` (True, False, or None: cannot be decided from the model alone),
    the ``evidence`` in words, and the numbers it rests on (``data``: the JSON's other keys)."""

    holds: bool | None
    evidence: str
    data: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return {"holds": self.holds, "evidence": self.evidence, **self.data}


def _depends(f: ca.Function, k: int) -> bool:
    syms = [ca.SX.sym(f.name_in(i), f.sparsity_in(i)) for i in range(f.n_in())]
    return bool(ca.depends_on(f(*syms), syms[k]))


def _discontinuous(f: ca.Function) -> bool:
    g = f.expand() if not f.is_a("SXFunction") else f
    return any(g.instruction_id(k) in DISCONTINUOUS_OPS for k in range(g.n_instructions()))


def assumption_1(f1: ca.Function, f2: ca.Function, horizon: float, *, samples: int = 2001) -> Verdict:
    """A1: ``|f_i(t, 0)|_inf < B_i`` for all t.

    Exact for uncertainty constant in t; for f depending on t, the bound is the
    maximum over ``samples`` times on ``[0, horizon]`` (the simulated horizon),
    which is the scope of the verdict.
    """
    bounds, timed = [], False
    for f in (f1, f2):
        n = f.size1_in(1)
        if f.size1_out(0) == 0:
            bounds.append(0.0)
            continue
        if _depends(f, 0):
            timed = True
            t = np.linspace(0.0, horizon, samples)
            vals = np.asarray(f.map(samples)(t.reshape(1, -1), np.zeros((n, samples))))
        else:
            vals = np.asarray(f(0.0, np.zeros(n)))
        if not np.all(np.isfinite(vals)):
            return Verdict(False, f"{f.name()}(t, 0) is not finite at some sampled time", {})
        bounds.append(float(np.max(np.abs(vals))))
    scope = f"t in [0, {horizon:g}] s, {samples} samples" if timed else "all t (f does not depend on t)"
    return Verdict(
        True,
        f"|f1(t, 0)| <= {bounds[0]:.6g}, |f2(t, 0)| <= {bounds[1]:.6g} "
        f"({'sampled over the simulated horizon' if timed else 'exact'})",
        {"B": bounds, "scope": scope},
    )


def _box_grid(box: np.ndarray, budget: int = 20000) -> np.ndarray:
    n = box.size
    per = max(3, int(budget ** (1.0 / n)))
    per += (per + 1) % 2  # odd, so the grid contains the origin
    axes = [np.linspace(-d, d, per) for d in box]
    return np.stack([a.reshape(-1) for a in np.meshgrid(*axes, indexing="ij")])


def assumption_2(f1: ca.Function, f2: ca.Function, box, horizon: float, *, seed: int = 0) -> Verdict:
    """A2: ``|f_i(t, X1) - f_i(t, X2)| <= K_i |X1 - X2|`` (inf-norms) on the box ``|x_j| <= delta_j``.

    ``K_i`` is estimated as the largest ``||df_i/dx||_inf`` (CasADi Jacobian) on
    a grid of the box (times 11 instants of ``[0, horizon]`` when f depends on
    t), then checked by difference quotients of random pairs, near and far.
    A sampled maximum is a lower bound of the supremum; the evidence says so.
    Expressions with discontinuous operations of x (step, sign, floor, ...)
    get ``None`` unless a pair already violates the bound (then ``False``).
    """
    n = f1.size1_in(1)
    dep = [_depends(f, 1) and f.size1_out(0) > 0 for f in (f1, f2)]
    if not any(dep):
        return Verdict(True, "f1 and f2 do not depend on x: K1 = K2 = 0 (exact)", {"K": [0.0, 0.0], "scope": "all x"})
    if box is None:
        return Verdict(
            None,
            "f depends on x; give check.state_box (the box |x_i| <= delta_i where the "
            "Lipschitz bound is wanted) to estimate K1, K2",
            {},
        )
    box = np.broadcast_to(np.asarray(box, dtype=float).reshape(-1), (n,))  # one half-width, or one per state
    grid = _box_grid(box)
    times = np.linspace(0.0, horizon, 11) if any(_depends(f, 0) for f in (f1, f2)) else np.zeros(1)
    rng = np.random.default_rng(seed)
    K, notes, quotients = [0.0, 0.0], [], []
    for i, (f, d) in enumerate(zip((f1, f2), dep)):
        if not d:
            continue
        t, x = ca.SX.sym("t"), ca.SX.sym("x", n)
        jac = ca.Function("df_dx", [t, x], [ca.jacobian(f(t, x), x)])
        N = grid.shape[1]
        best = 0.0
        for tk in times:
            J = np.asarray(jac.map(N)(np.full((1, N), tk), grid)).reshape(f.size1_out(0), n, N, order="F")
            if not np.all(np.isfinite(J)):
                k = int(np.argwhere(~np.all(np.isfinite(J), axis=(0, 1)))[0][0])
                return Verdict(
                    False,
                    f"df{i + 1}/dx is unbounded at x = {grid[:, k].round(6).tolist()}, t = {tk:g}: "
                    f"f{i + 1} is not Lipschitz on the box",
                    {},
                )
            best = max(best, float(np.max(np.sum(np.abs(J), axis=1))))
        # difference quotients: far pairs and near pairs (1e-6 of the box) at random points and times
        P = 4000
        X1 = rng.uniform(-1, 1, (n, P)) * box[:, None]
        far = rng.uniform(-1, 1, (n, P)) * box[:, None]
        near = np.clip(X1 + 1e-6 * rng.uniform(-1, 1, (n, P)) * box[:, None], -box[:, None], box[:, None])
        tt = rng.choice(times, P).reshape(1, -1)
        fm = f.map(P)
        f_1 = np.asarray(fm(tt, X1))
        quotient = 0.0
        for X2 in (far, near):
            dx = np.max(np.abs(X1 - X2), axis=0)
            df = np.max(np.abs(f_1 - np.asarray(fm(tt, X2))), axis=0)
            ok = dx > 0
            quotient = max(quotient, float(np.max(df[ok] / dx[ok])) if np.any(ok) else 0.0)
        if quotient > 1.05 * best + 1e-12:
            return Verdict(
                False,
                f"f{i + 1}: a difference quotient of {quotient:.4g} exceeds the largest Jacobian "
                f"norm {best:.4g} on the grid: f{i + 1} is not Lipschitz there (a jump)",
                {},
            )
        if _discontinuous(f):
            notes.append(
                f"f{i + 1} contains discontinuous operations (step, sign, floor, comparisons); "
                "no sampled pair crossed a jump, but sampling cannot rule one out"
            )
        K[i] = best  # the quotients only confirm it (near pairs carry rounding of order 1e-9 relative)
        quotients.append(quotient)
    points = grid.shape[1] * times.size
    data = {
        "K": K,
        "scope": f"|x_i| <= {box.tolist()}" + (f", t in [0, {horizon:g}] s" if times.size > 1 else ""),
        "method": f"max ||df/dx||_inf over {points} grid points, checked by 8000 difference quotients",
        "max_difference_quotient": max(quotients),
    }
    if notes:
        return Verdict(None, "; ".join(notes), data)
    return Verdict(
        True,
        f"K1 ~ {K[0]:.6g}, K2 ~ {K[1]:.6g} on the box (sampled estimates: a sampled maximum is "
        "a lower bound of the supremum)",
        data,
    )


def assumption_3(unmodelled: UnmodelledConfig | None, n: int) -> Verdict:
    """A3: the unmodelled dynamics ``x_I' = A x_I + B x, y_I = C x_I + D x`` are BIBO stable.

    With A Hurwitz, ``L_Z = ||C (sI - A)^-1 B + D||_L1`` is the gain of the bound
    ``||y_I|| <= L_Z ||x|| + B_Z``.
    """
    if unmodelled is None:
        return Verdict(
            None,
            "the design model has no unmodelled dynamics x_I, so A3 cannot be decided from it; "
            "give [check.unmodelled] A, B, C (D) to check them",
            {},
        )
    A, B, C = unmodelled.A, unmodelled.B, unmodelled.C
    D = np.zeros((C.shape[0], n)) if unmodelled.D is None else unmodelled.D
    eig = np.linalg.eigvals(A)
    worst = float(np.max(eig.real))
    if worst >= 0:
        return Verdict(
            False,
            f"the unmodelled dynamics have an eigenvalue at {eig[np.argmax(eig.real)]:.6g} "
            "(not Hurwitz): not BIBO stable with respect to initial conditions",
            {},
        )
    L = l1_norm(A, B, C, D)
    return Verdict(
        True, f"A Hurwitz (slowest mode Re = {worst:.4g}); L_Z = ||H_I||_L1 = {L.value:.6g}", {"L_Z": L.value}
    )


def assumption_4(Lambda: np.ndarray, check: CheckConfig) -> Verdict:
    """A4: Lambda non-singular, strictly row diagonally dominant with known signs, in a known
    compact convex set Omega that contains the nominal ``Lambda_0 = I``.

    Omega is the element-wise box ``[input_gain_min, input_gain_max]``; dominance
    over the whole box is decided exactly from its worst corner per row.
    """
    m = Lambda.shape[0]

    def dominant(L):
        diag = np.abs(np.diag(L))
        off = np.sum(np.abs(L), axis=1) - diag
        return bool(np.all(diag > off)), diag - off

    ok, slack = dominant(Lambda)
    facts = [
        f"configured Lambda {'is' if ok else 'is not'} strictly row diagonally dominant "
        f"(smallest row slack {np.min(slack):.4g})"
    ]
    if not ok or np.any(np.diag(Lambda) <= 0):
        why = "" if ok else "; "
        if np.any(np.diag(Lambda) <= 0):
            why += "a diagonal entry has the opposite sign to the nominal Lambda_0 = I"
        return Verdict(False, facts[0] + why, {})
    lo, hi = check.input_gain_min, check.input_gain_max
    if lo is None or hi is None:  # the config gives both or neither
        return Verdict(
            None,
            facts[0] + "; the set Omega is not given (check.input_gain_min / input_gain_max), "
            "so part (ii) cannot be decided",
            {},
        )
    sign_known = np.all((np.diag(lo) > 0) | (np.diag(hi) < 0))
    min_diag = np.where(np.diag(lo) > 0, np.diag(lo), np.abs(np.diag(hi)))
    max_abs = np.maximum(np.abs(lo), np.abs(hi))
    max_off = np.sum(max_abs, axis=1) - np.diag(max_abs)
    box_dominant = bool(sign_known and np.all(min_diag > max_off))
    nominal_in = bool(np.all(lo <= np.eye(m)) and np.all(np.eye(m) <= hi))
    actual_in = bool(np.all(lo <= Lambda) and np.all(Lambda <= hi))
    facts.append(f"every Lambda in Omega {'is' if box_dominant else 'is not'} dominant with known signs")
    facts.append(f"Lambda_0 = I {'is' if nominal_in else 'is not'} in Omega")
    facts.append(f"the configured Lambda {'is' if actual_in else 'is not'} in Omega")
    holds = box_dominant and nominal_in and actual_in
    return Verdict(holds, "; ".join(facts), {"omega_min": lo.tolist(), "omega_max": hi.tolist()})


def h1_zeros(model: DesignModel, *, axis_rtol: float = 1e-6) -> dict[str, Any]:
    """Transmission zeros of ``H1 = C (sI - A_m)^-1 B1`` by both methods, classified, with caveats.

    Returns
    -------
    dict with ``zeros`` (pencil), ``zeros_ab08nd``, ``max_difference``, the
    classification, ``near_cancellations``, ``uncontrollable_modes``,
    ``unobservable_modes`` and the ``scale`` used.
    """
    A, B, C = model.A_m, model.B_1, model.C
    z_pencil = transmission_zeros(A, B, C, method="pencil")
    z_ab = transmission_zeros(A, B, C, method="ab08nd")
    diff = _set_distance(z_pencil, z_ab)
    poles = np.linalg.eigvals(A)
    scale = float(np.max(np.abs(poles)))
    cls = classify_zeros(z_pencil, scale, axis_rtol=axis_rtol)
    unc, uno = decoupled_modes(A, B, C)
    return {
        "zeros": z_pencil,
        "zeros_ab08nd": z_ab,
        "max_difference": diff,
        "classification": cls,
        "near_cancellations": near_cancellations(z_pencil, poles),
        "uncontrollable_modes": unc,
        "unobservable_modes": uno,
        "scale": scale,
    }


def _set_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Largest distance after matching two zero sets one to one (inf if their sizes differ)."""
    if a.size != b.size:
        return float("inf")
    rest = list(b)
    worst = 0.0
    for z in a:
        d = [abs(z - w) for w in rest]
        k = int(np.argmin(d))
        worst = max(worst, d[k] / max(1.0, abs(z)))
        rest.pop(k)
    return worst


def assumption_5(zeros: dict[str, Any], integral: bool = False) -> Verdict:
    """A5: the transmission zeros of ``H1`` lie in the open left half plane.  ``integral``: the design is an
    integral baseline's (``plant.baseline_integral``), whose ``H1`` has zeros at ``s = 0`` by construction
    (``H1(0) = 0``); a marginal verdict says so."""
    cls = zeros["classification"]
    data = {"transmission_zeros": zeros["zeros"], "methods_agree_to": zeros["max_difference"]}
    notes = []
    if integral:
        notes.append(
            "with plant.baseline_integral H1(0) = 0, so H1 has zeros at s = 0 by construction (the integrator "
            "rejects every constant matched input): A5 cannot hold, the laws that invert H1 are refused and "
            "'matched' needs no inverse"
        )
    if zeros["max_difference"] > 1e-6:
        notes.append(
            f"the pencil and AB08ND zeros differ by {zeros['max_difference']:.3g} (relative): the "
            "zeros are ill-conditioned"
        )
    for z, p in zeros["near_cancellations"]:
        notes.append(
            f"zero {complex_text(z)} nearly cancels the pole {complex_text(p)} of A_m: that mode is almost invisible "
            "through H1, and H1^-1 nearly cancels it"
        )
    for kind, modes in (
        ("uncontrollable from B_1", zeros["uncontrollable_modes"]),
        ("unobservable from C", zeros["unobservable_modes"]),
    ):
        if modes.size:
            notes.append(
                f"modes {', '.join(complex_text(z) for z in modes)} of A_m are {kind}: they are decoupling "
                "zeros of H1 (stable, since A_m is Hurwitz), not transmission zeros; the matched "
                "law cannot act on them"
            )
    for note in notes:
        warnings.warn(f"Assumption 5: {note}", SamplingWarning, stacklevel=3)
    tail = ("; " + "; ".join(notes)) if notes else ""
    if cls.unstable.size:
        return Verdict(
            False,
            f"H1 has non-minimum-phase zeros {', '.join(complex_text(z) for z in cls.unstable)}: "
            f"H1(s)^-1 is unstable, so the original law (Eq. 17) is too{tail}",
            data,
        )
    if cls.marginal.size:
        return Verdict(
            None,
            f"zeros {', '.join(complex_text(z) for z in cls.marginal)} lie within {cls.band:.3g} of the "
            f"imaginary axis: numerically indistinguishable from marginal, so A5 (open left half "
            f"plane) cannot be confirmed{tail}",
            data,
        )
    if not zeros["zeros"].size:
        return Verdict(True, f"H1 has no finite transmission zeros (all at infinity){tail}", data)
    return Verdict(
        True,
        f"all {zeros['zeros'].size} transmission zeros of H1 are in the open left half plane "
        f"(largest real part {np.max(zeros['zeros'].real):.6g}){tail}",
        data,
    )
