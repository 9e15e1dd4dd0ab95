"""The L1 theory's guaranteed performance bounds for the piecewise-constant adaptive law.

For a loop inside the theorem's class, the adaptive closed loop stays within ``gamma_x(Ts)`` of its L1 reference
system (:mod:`l1sym.simulate.reference`) in the state and within ``gamma_u(Ts)`` in the plant input, for all time
(over ``[0, t_final]`` when f depends on t), and both bounds fall as ``O(Ts)``:

.. math::

   \\|x_{ref} - x\\|_{L_\\infty} \\le \\gamma_x(T_s), \\qquad \\|u_{ref} - u\\|_{L_\\infty} \\le \\gamma_u(T_s).

What is implemented (docs/semantics.rst, *Guaranteed bounds*, derives every line):

* the theorem: Hovakimyan & Cao, *L1 Adaptive Control Theory* (SIAM 2010), Chapter 3, the multi-input system
  with nonlinear unmatched uncertainties under the piecewise-constant adaptive law (first published as Xargay,
  Hovakimyan & Cao, ACC 2010, its main theorem): the prediction error ``||x_tilde|| <= gamma_0(Ts)`` with
  ``gamma_0 = (alpha_1 + alpha_3) varsigma + alpha_4 Delta``, ``varsigma = alpha_2 Delta``, and
  ``gamma_x = ||H_xm C H_1^-1 C||_L1 gamma_0 / (1 - ||G_m|| K_1 - ||G_um|| K_2)``, ``gamma_u`` from it;
* written for any law block ``u_a = -Lambda(s) sigma_hat`` and predictor gain, with
  ``M_x = H_xm Lambda B^-1 (sI - A_s)`` (for the theorem's law, ``C1 = C2 = C`` and ``L_p = 0``, this *is*
  ``H_xm C H_1^-1 C``: tests/test_bounds.py checks it) and ``M_u = Lambda B^-1 (sI - A_s)``;
* one term the theorem does not have, because l1sym's controller holds ``u_a`` over the sample where the
  theorem's filter output is continuous: ``|H_xm|_L1 Ts N_d alpha_sigma Delta`` (``hold_x``), also ``O(Ts)``.

Norms are infinity norms of vectors (the largest entry's magnitude) and L1 norms of systems
(:func:`l1sym.analysis.l1norm.l1_norm`, its error bound added); the ``alpha`` integrals are upper Riemann sums
with the growth ``e^{||A|| h}`` inside each step, so every number is an upper bound.

The constants: ``B_i`` (``|f_i(t, 0)| <= B_i``) from Assumption 1 (exact for f constant in t, sampled over
``[0, t_final]`` otherwise); ``K_i`` from ``check.lipschitz`` (given) or Assumption 2 (exact zero when f does not
depend on x, exact when f is affine in x, else a sampled estimate on ``check.state_box``); with a box, the bound
holds only if ``rho = rho_r + gamma_x`` stays inside it, and says so.
"""

from __future__ import annotations

import json
import math
import warnings
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from ..design.blocks import Block
from ..design.build import design_from_config
from ..design.expressions import is_affine
from ..design.laws import LawBlock
from ..design.model import DesignModel
from ..errors import DimensionError, RealisationError
from ..plant.sampling import sample_count
from ..plant.signals import reference_function
from ..plant.true_plant import true_plant_from_config
from ..simulate.reference import reference_defined, reference_from_kept, reference_response, run_recursion
from ..step.builder import controller_from_config
from ..zoh import zoh_matrices
from .assumptions import _depends, assumption_1, assumption_2
from .l1norm import MAX_STATES, l1_norm

__all__ = [
    "THEOREM",
    "TheoremBounds",
    "reference_system",
    "bound_maps",
    "sampling_terms",
    "law_bounds",
    "bounds_config",
    "run_bounds",
]

THEOREM = (
    "Hovakimyan & Cao, L1 Adaptive Control Theory (SIAM 2010), Ch. 3: MIMO systems with nonlinear unmatched "
    "uncertainties, piecewise-constant adaptive law (Xargay, Hovakimyan & Cao, ACC 2010, its main theorem); written for "
    "l1sym's laws and held u_a in docs/semantics.rst"
)
#: Step of the alpha integrals against ``||A_s||_inf``: ``e^{||A|| h} - 1 <= 1e-3`` is the inflation of each step.
ALPHA_STEP = 1e-3
#: Most steps of an alpha integral over one sample (a coarse sample is then bounded with a larger inflation).
ALPHA_MAX_STEPS = 20_000
#: Least steps of an alpha integral over one sample.
ALPHA_MIN_STEPS = 64
#: A bound smaller than this times the run's size is below the rounding of the run-minus-reference difference (the
#: simulator and the reference recursion agree to ~1e-13 of the state where they must be equal: the none law), so
#: no ratio is formed against it.
ROUNDING = 1e-9


@dataclass(frozen=True, kw_only=True)
class TheoremBounds:
    """The theorem's bounds for one law of one config (``check`` JSON ``bounds.laws.<law>``).

    ``None`` means "not computed" (the loop is outside the theorem's class: ``reasons`` says why); ``inf`` means
    the theorem gives no finite bound (an unstable or improper map: ``notes`` says which).
    """

    law: str
    applies: bool
    """The loop is in the theorem's class and every condition of it holds (then ``gamma_x`` is a number)."""
    reasons: tuple[str, ...] = ()
    """Why ``applies`` is false."""
    gamma_x: float | None = None
    """Bound on ``max_t ||x_ref(t) - x(t)||_inf``."""
    gamma_u: float | None = None
    """Bound on ``max_t ||u_ref(t) - u(t)||_inf``, u the total plant input (``||k_x|| gamma_x + gamma_u_a``)."""
    gamma_u_a: float | None = None
    """Bound on ``max_t ||u_a,ref(t) - u_a(t)||_inf``."""
    gamma_0: float | None = None
    """Bound on the prediction error ``||xhat - x||_inf``."""
    rho_r: float | None = None
    """Bound on ``||x_ref||_inf`` (the reference system is bounded: its lemma)."""
    reference_vs_desired_x: float | None = None
    """Bound on ``||x_ref - x_M||_inf``, ``x_M`` the desired response (paper Eq. 2)."""
    derivation: str | None = None
    """``theorem`` (the original law, the theorem's own) or ``theorem's proof, this law's reference system`` (the
    other laws: the proof carries over, docs/semantics.rst); None when not computed."""
    terms: dict[str, Any] = field(default_factory=dict)
    norms: dict[str, Any] = field(default_factory=dict)
    constants: dict[str, Any] = field(default_factory=dict)
    notes: tuple[str, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        return {
            "applies": self.applies,
            "reasons": list(self.reasons),
            "gamma_x": self.gamma_x,
            "gamma_u": self.gamma_u,
            "gamma_u_a": self.gamma_u_a,
            "gamma_0": self.gamma_0,
            "rho_r": self.rho_r,
            "reference_vs_desired_x": self.reference_vs_desired_x,
            "derivation": self.derivation,
            "terms": dict(self.terms),
            "norms": dict(self.norms),
            "constants": dict(self.constants),
            "notes": list(self.notes),
        }


# -- the reference system and the maps of the bound ---------------------------------------------------------


def reference_system(model: DesignModel, law: LawBlock) -> tuple[Block, Block]:
    """``G_m`` (f1 -> x) and ``G_um`` (f2 -> x) of the continuous reference system (sigma_hat = f).

    ``x = H_xm (u_a + f1) + H_xum f2`` with ``u_a = law(s) [f1; f2]``, so
    ``G = H_xm law(s) + [H_xm, H_xum]``; ``H_xm = (sI - A_m)^-1 B1``,
    ``H_xum = (sI - A_m)^-1 B2``.  For ``original``: ``G_m = H_xm (I - C1)``,
    ``G_um = (I - H_xm C2 H1^-1 C) H_xum``.
    """
    n, m = model.n, model.m
    eye = np.eye(n)
    direct = Block(model.A_m, model.B, eye, np.zeros((n, n)))
    G = law.block.then(Block(model.A_m, model.B_1, eye, np.zeros((n, m)))) + direct
    cols = lambda k: slice(0, m) if k == 0 else slice(m, n)  # noqa: E731
    G_m, G_um = (Block(G.A, G.B[:, cols(k)], G.C, G.D[:, cols(k)]) for k in (0, 1))
    return G_m, G_um


def bound_maps(model: DesignModel, law: LawBlock, A_s: np.ndarray) -> dict[str, Any]:
    """The maps from the prediction error to the deviations, and the law's rate.

    Returns
    -------
    dict
        ``M_x`` (Block): ``x_tilde -> x_ref - x`` part, ``H_xm Lambda(s) B^-1 (sI - A_s)``, always proper;
        ``M_u`` (Block or None): ``Lambda(s) B^-1 (sI - A_s)``, None when improper (the law has a feed-through);
        ``rate`` (Block): ``sigma_hat -> d/dt`` of the law's filtered output inside a sample (``C_w A_w, C_w B_w``);
        ``H_xm`` (Block).

    Notes
    -----
    With ``W = Lambda B^-1 = (A_w, B_t, C_w, D_t)`` (``B_t = B_w B^-1``, ``D_t = D_w B^-1``, the law block giving
    ``-Lambda``, the sign is immaterial to the norms), ``W(s)(sI - A_s) = C_w (sI - A_w)^-1 (A_w B_t - B_t A_s)
    + (C_w B_t - D_t A_s) + D_t s``; ``H_xm D_t s = B_1 D_t + (sI - A_m)^-1 A_m B_1 D_t``, so ``M_x`` is proper
    with feed-through ``B_1 D_t`` whatever the law.
    """
    blk = law.block
    n, m = model.n, model.m
    Binv = np.linalg.inv(model.B)
    Bt, Dt = blk.B @ Binv, blk.D @ Binv
    V = Block(blk.A, blk.A @ Bt - Bt @ A_s, blk.C, blk.C @ Bt - Dt @ A_s)
    H_xm = Block(model.A_m, model.B_1, np.eye(n), np.zeros((n, m)))
    M_x = V.then(H_xm) + Block(model.A_m, model.A_m @ model.B_1 @ Dt, np.eye(n), model.B_1 @ Dt)
    proper = not np.any(Dt != 0.0)
    rate = Block(blk.A, blk.B, blk.C @ blk.A, blk.C @ blk.B)
    return {"M_x": M_x, "M_u": V if proper else None, "rate": rate, "H_xm": H_xm}


def _inf_norms(M: np.ndarray) -> np.ndarray:
    """Induced infinity norms of a stack of matrices (the largest row sum of magnitudes)."""
    return np.max(np.sum(np.abs(M), axis=-1), axis=-1)


def _exponential_grid(A: np.ndarray, Ts: float) -> tuple[np.ndarray, float, float]:
    """``e^{A t_j}`` at ``t_j = j h`` over ``[0, Ts]``, the step ``h`` and the growth ``e^{||A|| h}`` of one step."""
    import scipy.linalg  # here: 0.25-0.6 s to import, paid only where it computes

    n = A.shape[0]
    a_norm = float(np.max(np.sum(np.abs(A), axis=1))) if n else 0.0
    steps = int(min(ALPHA_MAX_STEPS, max(ALPHA_MIN_STEPS, math.ceil(a_norm * Ts / ALPHA_STEP))))
    h = Ts / steps
    E_h = scipy.linalg.expm(A * h)
    E = np.empty((steps + 1, n, n))
    E[0] = np.eye(n)
    for j in range(steps):
        E[j + 1] = E_h @ E[j]
    return E, h, math.exp(a_norm * h)


def _integral(E: np.ndarray, h: float, grow: float, X: np.ndarray, Y: np.ndarray | None = None) -> float:
    """``int_0^Ts ||Y e^{A t} X||_inf dt``, an upper Riemann sum (``Y`` default I)."""
    M = E[:-1] @ X
    if Y is not None:
        M = Y @ M
    return float(h * grow * np.sum(_inf_norms(M)))


def sampling_terms(A_s: np.ndarray, B: np.ndarray, Ts: float) -> dict[str, float]:
    """The alpha's of the prediction-error bound, upper bounds (infinity norms).

    ``alpha_1 = max_{s<=Ts} ||e^{A_s s}||``, ``alpha_2 = alpha_4 = int_0^Ts ||e^{A_s t} B|| dt``,
    ``alpha_3 = int_0^Ts ||e^{A_s t} Phi(Ts)^-1 e^{A_s Ts}|| dt`` and ``alpha_sigma = int_0^Ts
    ||B^-1 Phi(Ts)^-1 e^{A_s Ts} e^{A_s t} B|| dt`` (the estimate's bound, for the hold term).

    Each integrand is sampled at ``t_j = j h`` and bounded on ``[t_j, t_j + h]`` by ``e^{||A_s|| h}`` times its value
    at ``t_j`` (``||e^{A t} X|| <= e^{||A|| (t - t_j)} ||e^{A t_j} X||``): an upper Riemann sum, not a quadrature.
    """
    E, h, grow = _exponential_grid(A_s, Ts)
    Ad, Phi = zoh_matrices(A_s, Ts)
    P = np.linalg.solve(Phi, Ad)  # Phi(Ts)^-1 e^{A_s Ts}
    a2 = _integral(E, h, grow, B)
    return {
        "alpha_1": float(np.max(_inf_norms(E)) * grow),
        "alpha_2": a2,
        "alpha_3": _integral(E, h, grow, P),
        "alpha_4": a2,
        "alpha_sigma": _integral(E, h, grow, B, np.linalg.solve(B, P)),
        "steps": E.shape[0] - 1,
    }


def _mul(a: float, b: float) -> float:
    """``a b`` with ``0 inf = 0`` (an infinite norm times a zero constant contributes nothing)."""
    return 0.0 if a == 0.0 or b == 0.0 else a * b


def _norm(blk: Block | None, known: dict[tuple, Any] | None = None) -> float:
    """``||blk||_L1`` plus its error bound (inf for an unstable or missing map).

    ``known`` holds what was computed for this config's laws so far (:func:`_once`), the norms keyed by the
    realisation's matrices: a map the laws share, ``H_xm``, is integrated once, not once per law."""
    if blk is None:
        return math.inf
    if blk.n_states > MAX_STATES:
        raise DimensionError(f"a map of the bound has {blk.n_states} states, beyond the {MAX_STATES} served here")

    def compute() -> float:
        N = l1_norm(blk.A, blk.B, blk.C, blk.D)
        return float(N.value + N.error_bound) if math.isfinite(N.value) else math.inf

    return _once(known, ("L1", *_content(blk.A, blk.B, blk.C, blk.D)), compute)


def _content(*arrays) -> tuple:
    """A key of arrays by their content (shape and bytes)."""
    return tuple((a.shape, a.tobytes()) for a in (np.ascontiguousarray(x, dtype=float) for x in arrays))


def _once(known: dict[tuple, Any] | None, key: tuple, compute):
    """``compute()``, or what it gave for ``key`` before in ``known`` (the terms a config's laws share, each computed
    once: the same numbers as computing it per law)."""
    if known is None:
        return compute()
    if key not in known:
        known[key] = compute()
    return known[key]


def _columns(blk: Block, cols: slice) -> Block:
    return Block(blk.A, blk.B[:, cols], blk.C, blk.D[:, cols])


# -- the constants of the class ------------------------------------------------------------------------------


def _constants(plant, check, horizon: float) -> tuple[dict[str, Any], list[str]]:
    """``B``, ``K``, the box and where each came from; and what keeps them from being known."""
    unc = plant.uncertainty
    why: list[str] = []
    a1 = assumption_1(unc.f1, unc.f2, horizon)
    timed = any(_depends(f, 0) and f.size1_out(0) > 0 for f in (unc.f1, unc.f2))
    out: dict[str, Any] = {"horizon_s": horizon if timed else None}
    if not a1.holds:
        why.append(f"Assumption 1 does not hold: {a1.evidence}")
        return out, why
    out["B"] = [float(b) for b in a1.data["B"]]
    out["B_source"] = (
        f"Assumption 1, sampled over t in [0, {horizon:g}] s (a sampled maximum: assumed to be the supremum)"
        if timed
        else "Assumption 1, exact (f does not depend on t)"
    )
    depends_x = [_depends(f, 1) and f.size1_out(0) > 0 for f in (unc.f1, unc.f2)]
    if check.lipschitz is not None:
        out["K"] = [float(k) for k in check.lipschitz]
        out["K_source"] = "check.lipschitz (given: assumed)"
        out["box"] = None if check.state_box is None else [float(v) for v in np.asarray(check.state_box).reshape(-1)]
        return out, why
    if not any(depends_x):
        out.update(K=[0.0, 0.0], K_source="exact: f does not depend on x", box=None)
        return out, why
    if all(_affine_in_x(f) for f, d in zip((unc.f1, unc.f2), depends_x) if d):
        K = [_constant_jacobian_norm(f) if d else 0.0 for f, d in zip((unc.f1, unc.f2), depends_x)]
        out.update(K=K, K_source="exact: f is affine in x (the norm of its constant Jacobian)", box=None)
        return out, why
    a2 = assumption_2(unc.f1, unc.f2, check.state_box, horizon)
    if a2.holds is not True:
        why.append(f"no Lipschitz constant (give check.lipschitz, or check.state_box): {a2.evidence}")
        return out, why
    out["K"] = [float(k) for k in a2.data["K"]]
    out["K_source"] = f"Assumption 2 on check.state_box ({a2.data.get('method', 'sampled')}: an estimate, assumed)"
    out["box"] = [float(v) for v in np.asarray(check.state_box).reshape(-1)]
    return out, why


def _affine_in_x(f: ca.Function) -> bool:
    t, x = ca.SX.sym("t"), ca.SX.sym("x", f.size1_in(1))
    return is_affine(f(t, x), x, constant_in=t)  # exactly: a step of x has no Lipschitz constant


def _constant_jacobian_norm(f: ca.Function) -> float:
    t, x = ca.SX.sym("t"), ca.SX.sym("x", f.size1_in(1))
    J = np.asarray(ca.Function("J", [t, x], [ca.densify(ca.jacobian(f(t, x), x))])(0.0, 0.0), dtype=float)
    return float(np.max(np.sum(np.abs(J), axis=1))) if J.size else 0.0


def _desired_peak(model: DesignModel, config, plant, Ts: float) -> float:
    """``sup_t ||x_M(t)||_inf`` over the run (absolute: the trim plus the design model's deviation), bounded between
    samples: ``x_M(t_k + s) = e^{A_m s} x_M(t_k) +
    Phi(s) B_1 K_r r_k``, so ``||x_M(t)|| <= alpha_1(A_m) ||x_M(t_k)|| + int_0^Ts ||e^{A_m t} B_1 K_r|| dt ||r_k||``."""
    k = sample_count(config.simulation.t_final, Ts)
    r_of = reference_function(config.reference, model.m)
    x0 = plant.trim if config.simulation.x0 is None else np.asarray(config.simulation.x0, dtype=float)
    x0 = x0 - plant.trim  # the design model runs on the deviation from the trim (zero for a matrix plant)
    Ad, Phi = zoh_matrices(model.A_m, Ts)
    BK = model.B_1 @ model.K_r
    E, h, grow = _exponential_grid(model.A_m, Ts)
    alpha_1m = float(np.max(_inf_norms(E)) * grow)
    br = _integral(E, h, grow, BK)
    xs, ts, rs = ca.SX.sym("x", model.n), ca.SX.sym("t"), ca.SX.sym("r", model.m)
    x_next = ca.mtimes(ca.DM(Ad), xs) + ca.mtimes(ca.DM(Phi @ BK), rs)
    step = ca.Function("xm", [xs, ts, rs], [x_next, ca.vertcat(xs, rs)])
    worst = [0.0]

    def inputs(s, e):
        t = np.arange(s, e) * Ts
        return [t.reshape(1, -1), np.asarray(r_of(t), dtype=float).T]

    def on_chunk(s, rows):
        a = np.abs(rows)
        peak = alpha_1m * _row_max(a[:, : model.n]) + br * _row_max(a[:, model.n :])
        worst[0] = max(worst[0], float(np.max(peak)))

    run_recursion(step, x0, inputs, k, decimate=0, on_chunk=on_chunk)
    return float(worst[0] + np.max(np.abs(plant.trim)))


def _row_max(a: np.ndarray) -> np.ndarray:
    """``np.max(a, axis=1)`` of a few columns, column by column (the same doubles: a maximum is exact, a NaN kept):
    numpy's reduction along a row of two or three values is several times slower than an elementwise maximum over
    the rows (the desired peak takes it for every sample of a run)."""
    if a.shape[1] == 0:
        return np.max(a, axis=1)  # numpy's own error for an empty row
    out = a[:, 0].copy()
    for j in range(1, a.shape[1]):
        np.maximum(out, a[:, j], out=out)
    return out


def _as_json(doc: dict[str, Any]) -> dict[str, Any] | None:
    """``doc`` through JSON (a fresh copy, as a cache gives it back; floats exactly, inf and NaN kept), or None
    when it is not JSON (then it is not kept)."""
    try:
        return json.loads(json.dumps(doc, allow_nan=True))
    except (TypeError, ValueError):
        return None


def _largest_abs(a: np.ndarray) -> float:
    """``float(np.max(np.abs(a)))`` from the largest and minus the smallest entry (the same double, NaN kept; abs:
    +0.0 for an array of -0.0): no temporary of the array's size."""
    return abs(float(max(np.max(a), -np.min(a))))


def _largest_difference(a: np.ndarray, b: np.ndarray) -> float:
    """``float(np.max(np.abs(a - b)))`` with one temporary (a run's rows: 10^6 and more)."""
    d = np.subtract(a, b)
    return float(np.max(np.abs(d, out=d)))


# -- the bound -------------------------------------------------------------------------------------------------


def _bound_norms(
    model: DesignModel, law: LawBlock, maps: dict[str, Any], G_norms, known: dict[tuple, Any] | None = None
) -> dict[str, float]:
    """The L1 norms of the bound: the reference system's ``G_m``, ``G_um`` (given, or computed), the maps ``M_x``,
    ``M_u``, ``H_xm``, the law's matched and unmatched columns and its output rate (``known``: see :func:`_norm`)."""
    m = model.m
    if G_norms is None:
        G_m, G_um = reference_system(model, law)
        G_norms = (_norm(G_m, known), _norm(G_um, known) if model.n > m else 0.0)
    blk = law.block
    return {
        "G_m": G_norms[0],
        "G_um": G_norms[1],
        "M_x": _norm(maps["M_x"], known),
        "M_u": _norm(maps["M_u"], known),
        "H_xm": _norm(maps["H_xm"], known),
        "law_matched": _norm(_columns(blk, slice(0, m)), known),
        "law_unmatched": _norm(_columns(blk, slice(m, model.n)), known) if model.n > m else 0.0,
        "law_rate": _norm(maps["rate"], known) if blk.n_states else 0.0,
    }


def law_bounds(
    config,
    design,
    plant,
    controller,
    *,
    G_norms: tuple[float, float] | None = None,
    known: dict[tuple, Any] | None = None,
) -> TheoremBounds:
    """The theorem's bounds for ``controller``'s law flying ``plant`` (see the module docstring).

    Parameters
    ----------
    config : Config
        For ``check`` (Lipschitz constants, box), the reference and the run length.
    design, plant, controller
        Built from ``config`` (an LTI design).
    G_norms : (float, float), optional
        ``||G_m||_L1``, ``||G_um||_L1`` with their error bounds when the caller has them (``check``).
    known : dict, optional
        What was computed so far for this config, design and plant (one dict across its laws, filled in): the
        terms the laws share -- the norm of ``H_xm``, the alpha's of ``A_s``, the desired response's peak -- are
        computed once.

    Returns
    -------
    TheoremBounds
    """
    law = controller.law.name
    model = design.nominal
    reasons = reference_defined(plant, controller)
    A_s = controller.adaptation.A_s
    if np.any(controller.adaptation.L_p != 0):
        reasons.append(
            "controller.L_p is not zero: the theorem's predictor has no L_p, and l1sym's predictor takes its "
            "L_p (xhat - x) term with the sampled x_k"
        )
    if config.sensor is not None:  # the theorem's controller reads x(t_k) itself
        reasons.append("a [sensor] model: the theorem's controller reads the plant's state exactly")
    if reasons:
        return TheoremBounds(law=law, applies=False, reasons=tuple(reasons))
    consts, why = _constants(plant, config.check, config.simulation.t_final)
    if why:
        return TheoremBounds(law=law, applies=False, reasons=tuple(why), constants=consts)
    Ts, m = controller.Ts, model.m
    K1, K2 = consts["K"]
    B1, B2 = consts["B"]
    notes: list[str] = []
    maps = bound_maps(model, controller.law, A_s)
    try:
        norms = _bound_norms(model, controller.law, maps, G_norms, known)
    except DimensionError as exc:  # an L1 norm the routine does not serve (too many states, time scales too far)
        return TheoremBounds(law=law, applies=False, reasons=(f"not computed: {exc}",), constants=consts)
    terms = dict(_once(known, ("alpha", Ts, *_content(A_s, model.B)), lambda: sampling_terms(A_s, model.B, Ts)))
    a1, a2, a3, a4 = (terms[f"alpha_{i}"] for i in (1, 2, 3, 4))
    g = (a1 + a3) * a2 + a4  # gamma_0 = g Delta
    h = Ts * norms["law_rate"] * terms["alpha_sigma"]  # ||u_a held - u_a continuous|| <= h Delta
    lam = _mul(norms["G_m"], K1) + _mul(norms["G_um"], K2)
    terms.update({"lambda": lam, "gamma_0_per_Delta": g, "hold_per_Delta": h})
    if not lam < 1.0:
        return TheoremBounds(
            law=law,
            applies=False,
            reasons=(
                f"the L1-norm condition fails: ||G_m|| K1 + ||G_um|| K2 = {lam:.6g} >= 1 (the reference system "
                "is not known to be bounded)",
            ),
            terms=terms,
            norms=norms,
            constants=consts,
        )
    Bbar, Kbar = max(B1, B2 if model.n > m else 0.0), max(K1, K2 if model.n > m else 0.0)
    rho_in = _once(known, ("desired_peak", Ts), lambda: _desired_peak(model, config, plant, Ts))
    rho_r = (rho_in + _mul(norms["G_m"], B1) + _mul(norms["G_um"], B2)) / (1.0 - lam)
    ref_desired = _mul(norms["G_m"], B1 + K1 * rho_r) + _mul(norms["G_um"], B2 + K2 * rho_r)
    a_x = (_mul(norms["M_x"], g) + _mul(norms["H_xm"], h)) / (1.0 - lam)
    if math.isfinite(a_x) and a_x * Kbar >= 1.0:
        return TheoremBounds(
            law=law,
            applies=False,
            reasons=(
                f"Ts = {Ts:g} s is too long for the Lipschitz bound: the prediction-error gain {a_x:.4g} times "
                f"K = {Kbar:.4g} is >= 1 (the theorem asks for Ts with gamma_0(Ts) small enough)",
            ),
            terms=terms,
            norms=norms,
            constants=consts,
            rho_r=rho_r,
        )
    Delta = Bbar + Kbar * rho_r
    gamma_x = _mul(a_x, Delta) / (1.0 - a_x * Kbar) if math.isfinite(a_x) else math.inf
    Delta += Kbar * gamma_x if math.isfinite(gamma_x) else 0.0
    gamma_0 = g * Delta
    hold = h * Delta
    terms.update(Delta=Delta, varsigma=a2 * Delta, hold_u=hold, hold_x=_mul(norms["H_xm"], hold) / (1.0 - lam))
    law_gain = _mul(norms["law_matched"], K1) + _mul(norms["law_unmatched"], K2)
    gamma_u_a = _mul(law_gain, gamma_x) + _mul(norms["M_u"], gamma_0) + hold
    k_x = np.zeros((m, model.n)) if model.k_x is None else model.k_x
    gamma_u = _mul(float(np.max(np.sum(np.abs(k_x), axis=1))), gamma_x) + gamma_u_a
    if not math.isfinite(norms["M_x"]):
        notes.append(
            "M_x = H_xm Lambda B^-1 (sI - A_s) is unstable (the law's realisation has right-half-plane poles): "
            "the theorem gives no bound"
        )
    if maps["M_u"] is None:
        notes.append(
            "M_u = Lambda B^-1 (sI - A_s) is improper (the law passes sigma_hat straight through, as "
            "C2 H1^-1 H2 does at this filter order): the theorem bounds x, not the input; a filter order one "
            "higher makes it proper"
        )
    applies, reasons = math.isfinite(gamma_x), [] if math.isfinite(gamma_x) else list(notes)
    if consts.get("box") is not None and math.isfinite(gamma_x):
        rho = rho_r + gamma_x
        edge = float(np.min(consts["box"]))
        if rho > edge:
            applies = False
            reasons.append(
                f"rho_r + gamma_x = {rho:.4g} leaves check.state_box (its smallest half-width {edge:.4g}), "
                "where the Lipschitz constants hold"
            )
    if law != "original":
        notes.append(
            f"{law}: the theorem is stated for the original law; its proof uses the law only through the reference "
            "system's L1-norm condition and the norms of M_x and M_u, so it carries over with this law's own "
            "reference system (docs/semantics.rst)"
        )
    return TheoremBounds(
        law=law,
        applies=applies,
        reasons=tuple(reasons),
        gamma_x=gamma_x if applies else None,
        gamma_u=gamma_u if applies and math.isfinite(gamma_u) else None,
        gamma_u_a=gamma_u_a if applies and math.isfinite(gamma_u_a) else None,
        gamma_0=gamma_0 if applies else None,
        rho_r=rho_r,
        reference_vs_desired_x=ref_desired,
        derivation=("theorem" if law == "original" else "theorem's proof, this law's reference system")
        if applies
        else None,
        terms=terms,
        norms=norms,
        constants=consts,
        notes=tuple(notes),
    )


def bounds_config(config, laws=None) -> dict[str, Any]:
    """``check`` JSON ``bounds`` for a config: the theorem and one :class:`TheoremBounds` per law."""
    design = design_from_config(config)
    out: dict[str, Any] = {"theorem": THEOREM, "laws": {}}
    if design.scheduled:
        out["reason"] = "a scheduled (LTV) design: the theorem is for an LTI reference system"
        return out
    plant = true_plant_from_config(config, design)
    known: dict[tuple, Any] = {}
    for law in laws or config.check.laws:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                controller = controller_from_config(config, law, design=design)
            except RealisationError as exc:  # a law that cannot be realised here: said so, not raised
                out["laws"][law] = TheoremBounds(law=law, applies=False, reasons=(f"not realisable: {exc}",)).to_dict()
                continue
        out["laws"][law] = law_bounds(config, design, plant, controller, known=known).to_dict()
    return out


def run_bounds(
    config, law: str, result, *, design=None, keep: dict | None = None, kept: dict | None = None
) -> tuple[dict[str, np.ndarray] | None, dict[str, Any], dict[str, Any]]:
    """The reference rows of a run and what ``simulate`` reports about its bound (``design``: the config's
    :class:`~l1sym.design.graph.ScheduledDesign` when the caller has built it).  A decimated run of
    ``simulate_config(..., deviations=True)`` flew the reference system beside it and measured the deviations at
    every sample (``result.deviations``): they and its kept rows are used, the undecimated run's doubles; otherwise
    the reference system is flown here and compared on the run's rows.  ``keep`` (a dict) receives what gives
    these three again without a design -- the bound's record (``bounds``) and what flies the reference system
    (``reference``: :func:`~l1sym.simulate.reference.reference_response`'s ``keep``, None where it is not defined)
    -- when they are numbers only (a run not streamed, a reference system the affine kernel runs); ``kept``, such a
    dict, is used instead of the design, the controller and the L1 norms (the same doubles).

    Returns
    -------
    rows : dict or None
        ``x_ref``, ``u_ref`` at the run's kept samples (None where the reference system is not defined).
    metrics : dict
        ``bound_ratio`` (``max_k ||x_ref - x||_inf / gamma_x``), ``bound_ratio_u``, ``x_ref_deviation``,
        ``u_ref_deviation`` (``None`` where not computed).
    bounds : dict
        The :class:`TheoremBounds` record of the run's law.
    """
    metrics: dict[str, Any] = {
        "bound_ratio": None,
        "bound_ratio_u": None,
        "x_ref_deviation": None,
        "u_ref_deviation": None,
    }
    k = sample_count(config.simulation.t_final, config.controller.Ts)
    decimate = int(result.info.get("decimate", 1))
    valid = result.valid()
    streamed = (getattr(result, "deviations", None) or {}).get("reference")
    if kept is not None:  # the record and the reference system's kernel of this config and law, kept before
        record = dict(json.loads(json.dumps(kept["bounds"])))  # a fresh copy: the notes below are appended to it
        if kept["reference"] is None:
            return None, metrics, record
        m = int(kept["reference"]["m"])
        ref = reference_from_kept(kept["reference"], reference_function(config.reference, m), k, decimate=decimate)
    else:
        design = design_from_config(config) if design is None else design
        if design.scheduled:
            return None, metrics, TheoremBounds(law=law, applies=False, reasons=("a scheduled (LTV) design",)).to_dict()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            controller = controller_from_config(config, law, design=design)
        plant = true_plant_from_config(config, design)
        record = law_bounds(config, design, plant, controller).to_dict()
        if reference_defined(plant, controller):
            if keep is not None and streamed is None and _as_json(record) is not None:
                keep.update(bounds=_as_json(record), reference=None)
            return None, metrics, record
        if streamed is None:
            ref_keep: dict | None = {} if keep is not None else None
            ref = reference_response(
                plant,
                controller,
                reference_function(config.reference, plant.m),
                k,
                x0=config.simulation.x0,
                decimate=decimate,
                keep=ref_keep,
            )
            if keep is not None and ref_keep and _as_json(record) is not None:
                keep.update(bounds=_as_json(record), reference=ref_keep)
    if streamed is not None:  # measured at every sample while the run streamed (simulate_config deviations=True)
        x_ref, u_ref = streamed["x_ref"], streamed["u_ref"]
        dx, du = streamed["x_ref_deviation"], streamed["u_ref_deviation"]
        largest = {"x": streamed["x_max"], "u": streamed["u_max"]}
    else:
        x_ref, u_ref = ref.x_ref, ref.u_ref
        x, u = result.x[valid], result.u[valid]  # views (valid is a slice)
        dx = _largest_difference(x_ref[valid], x) if x.size else None
        du = _largest_difference(u_ref[valid], u) if u.size else None
        largest = {"x": _largest_abs(x) if x.size else 0.0, "u": _largest_abs(u) if u.size else 0.0}
    metrics.update(x_ref_deviation=dx, u_ref_deviation=du)
    for key, dev, gamma, big in (
        ("bound_ratio", dx, record["gamma_x"], largest["x"]),
        ("bound_ratio_u", du, record["gamma_u"], largest["u"]),
    ):
        if not record["applies"] or dev is None or gamma is None:
            continue
        floor = ROUNDING * max(1.0, big)
        if gamma > floor:
            metrics[key] = dev / gamma
        else:
            record["notes"].append(
                f"{key}: the bound ({gamma:.3g}) is below the rounding of the two runs' difference ({floor:.3g}): "
                "no ratio (the theorem is in exact arithmetic)"
            )
    return {"x_ref": x_ref, "u_ref": u_ref}, metrics, record
