"""A nonlinear plant's design: its trim solved, its Jacobians there, the baseline placed on them.

The config keeps the plant's text (:class:`~l1sym.config.NonlinearPlantConfig`); :func:`build_model` makes the
model from it -- ``F(t, x, u; p)`` and ``h(t, x; p)`` as CasADi Functions, the trim, and the design model
``A_p = dF/dx``, ``B_1 = dF/du``, ``C = dh/dx`` at the trim (CasADi's exact derivatives) with the baseline
placed on it, as for a matrix config.  The true plant flies ``F`` itself (:mod:`l1sym.plant.true_plant`).

The trim, ``F(0, x*, u*) = 0`` with some values given and the others (``"free"``) solved:

* no value free: the given point is checked to be an equilibrium;
* as many free values as states (a square system): CasADi's ``rootfinder`` (Newton);
* fewer (an over-determined system, e.g. only the input free while both derivatives must vanish): CasADi's
  ``nlpsol`` (IPOPT) on ``min |F|^2``;

then a few Gauss-Newton steps polish the solution to rounding, and it is accepted only if every derivative is
below :data:`l1sym.tolerances.TRIM_TOL` of the size of its terms.  More free values than states is refused
(the trim would not be unique).  Errors name the free variables and the largest residual.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from ..config.nonlinear import NonlinearPlantConfig
from ..config.values import as_matrix
from ..errors import ConfigError
from ..tolerances import DIVERGED, JUMP_RTOL, TRIM_TOL
from .expressions import ieee_values, is_affine, jump_distances, jump_sites, kinks_at, parse_expression
from .model import DesignModel, baseline_model

__all__ = [
    "Trim",
    "NonlinearModel",
    "build_model",
    "model_functions",
    "solve_trim",
    "trim_residuals",
    "design_matrices",
]

#: Gauss-Newton steps after the solver (each one squares the error of a zero-residual solution).
POLISH_STEPS = 8


def model_functions(states, inputs, parameters, dynamics, outputs) -> tuple[ca.Function, ca.Function]:
    """``F(t, x, u, p)`` and ``h(t, x, p)`` from the expression texts the config checked (each parsed once).

    Raises
    ------
    ExpressionError
        An expression that does not parse or uses an unknown name (the config's own check, for texts that did
        not come through it).
    """
    t = ca.SX.sym("t")
    x, u, p = ca.SX.sym("x", len(states)), ca.SX.sym("u", len(inputs)), ca.SX.sym("p", len(parameters))
    symbols = {
        **{s: x[i] for i, s in enumerate(states)},
        **{s: u[i] for i, s in enumerate(inputs)},
        **{s: p[i] for i, s in enumerate(parameters)},
    }
    f = [parse_expression(text, f"plant.dynamics[{i}]", t, symbols=symbols) for i, text in enumerate(dynamics)]
    y = [parse_expression(text, f"plant.outputs[{i}]", t, symbols=symbols) for i, text in enumerate(outputs)]
    F = ca.Function("F", [t, x, u, p], [ca.vertcat(*f)], ["t", "x", "u", "p"], ["xdot"])
    h = ca.Function("h", [t, x, p], [ca.vertcat(*y)], ["t", "x", "p"], ["y"])
    return F, h


@dataclass(frozen=True, kw_only=True)
class Trim:
    """A solved (or checked) trim.

    Attributes
    ----------
    x, u : arrays
        The trim state x* and input u*.
    free : tuple of str
        The names solved for.
    method : str
        ``given`` (checked), ``rootfinder`` (square) or ``nlpsol`` (least squares, over-determined).
    residual : float
        ``max_i |F_i(0, x*, u*)|``.
    """

    x: np.ndarray
    u: np.ndarray
    free: tuple[str, ...]
    method: str
    residual: float


def trim_residuals(F: ca.Function, x, u, p, t: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """``F(t, x, u; p)`` and the size of each row's terms, ``max(1, sum_j |dF_i/dw_j| |w_j|)`` with ``w = [x; u]``
    (what :data:`~l1sym.tolerances.TRIM_TOL` is relative to)."""
    ts, xs, us, ps = (ca.SX.sym(F.name_in(i), F.sparsity_in(i)) for i in range(4))
    f = F(ts, xs, us, ps)
    w = ca.vertcat(xs, us)
    G = ca.Function("trim_scale", [ts, xs, us, ps], [f, ca.densify(ca.jacobian(f, w))])
    g, J = (np.asarray(v, dtype=float) for v in G(t, x, u, p))
    w0 = np.concatenate([np.asarray(x, dtype=float).reshape(-1), np.asarray(u, dtype=float).reshape(-1)])
    # a derivative that is not finite (sqrt at 0) does not count in the size: the residual is judged on the rest,
    # and the design's Jacobian refused with the reason (design_matrices)
    with np.errstate(invalid="ignore", over="ignore"):
        scale = np.maximum(1.0, np.where(np.isfinite(J), np.abs(J), 0.0) @ np.abs(w0))
    return g.reshape(-1), scale


def _worst(F, x, u, p) -> tuple[int, float, bool]:
    g, scale = trim_residuals(F, x, u, p)
    rel = np.where(np.isfinite(g), np.abs(g) / scale, np.inf)
    i = int(np.argmax(rel))
    return i, float(g[i]), bool(rel[i] <= TRIM_TOL)


def solve_trim(F: ca.Function, states, inputs, given: dict[str, float | None], p) -> Trim:
    """Solve (or check) the trim of ``x' = F(t, x, u; p)`` at ``t = 0``.

    Parameters
    ----------
    F : casadi.Function
        ``(t, x, u, p) -> xdot``.
    states, inputs : names
    given : dict
        A value for every state and input; None marks a free one (its initial guess is 0).
    p : parameter values

    Raises
    ------
    ConfigError
        More free values than states; no equilibrium found (naming the free values and the largest residual);
        a given point that is not an equilibrium (naming the derivative that does not vanish).
    """
    names = list(states) + list(inputs)
    n = len(states)
    w0 = np.array([0.0 if (v := given[k]) is None else float(v) for k in names])
    free = [i for i, k in enumerate(names) if given[k] is None]
    free_names = tuple(names[i] for i in free)
    if len(free) > n:
        raise ConfigError(
            f"plant.trim leaves {len(free)} values free ({', '.join(free_names)}) for {n} equations "
            f"(one per state): fix {len(free) - n} of them, the trim is not unique"
        )
    method = "given"
    if free:
        z = ca.SX.sym("z", len(free))
        w = ca.SX(ca.DM(w0))
        for k, i in enumerate(free):
            w[i] = z[k]
        g = F(0.0, w[:n], w[n:], ca.DM(np.asarray(p, dtype=float)))
        if len(free) == n:  # Newton's rootfinder asserts a structurally regular Jacobian (least squares does not)
            _check_structure(g, z, states, free_names)
        method, zs = ("rootfinder", _root(z, g)) if len(free) == n else ("nlpsol", _least_squares(z, g))
        zs = _polish(z, g, zs)
        w0[free] = zs
    x, u = w0[:n], w0[n:]
    i, gi, ok = _worst(F, x, u, p)
    if not ok:
        if not free:
            raise ConfigError(
                f"plant.trim is not an equilibrium: d({states[i]})/dt = {gi:.6g} there "
                f"(plant.dynamics[{i}]); give a point where every derivative vanishes, or mark values "
                '"free" to have them solved'
            )
        at = ", ".join(f"{k} = {w0[j]:.6g}" for k, j in zip(free_names, free))
        raise ConfigError(
            f"plant.trim: no equilibrium found for the free value{'s' * (len(free) > 1)} "
            f"{', '.join(free_names)} ({method}; residual d({states[i]})/dt = {gi:.3g} at {at}); "
            "fix other values or free different ones"
        )
    far = [(k, w0[j]) for k, j in zip(free_names, free) if not abs(w0[j]) <= DIVERGED]
    if far:  # as a given trim value: a run from there would be reported diverged at t = 0
        k, v = far[0]
        raise ConfigError(
            f"plant.trim.{k} is solved to {v:.6g}: its magnitude must be <= {DIVERGED:g}, as a given trim value's (a "
            "state beyond it counts as diverged); scale the state, or fix values nearer the origin"
        )
    res, _ = trim_residuals(F, x, u, p)
    return Trim(x=x, u=u, free=free_names, method=method, residual=float(np.max(np.abs(res))) if res.size else 0.0)


def _check_structure(g: ca.SX, z: ca.SX, states, free_names: tuple[str, ...]) -> None:
    """Refuse free values the equations cannot fix: a Jacobian of structural rank below their number (a free
    value no derivative depends on, two that enter only together) determines no unique trim, whatever the numbers
    (CasADi's rootfinder stopped on its assertion: exit 3)."""
    sp = ca.jacobian(g, z).sparsity()
    rank = ca.sprank(sp)
    if rank >= len(free_names):
        return
    pattern = np.array(ca.DM(sp, 1)) != 0
    unused = [name for j, name in enumerate(free_names) if not pattern[:, j].any()]
    idle = [f"d({states[i]})/dt" for i in range(len(states)) if not pattern[i, :].any()]
    why = []
    if unused:
        why.append(f"no derivative depends on {', '.join(unused)}")
    if idle:
        why.append(f"{', '.join(idle)} depend{'s' * (len(idle) == 1)} on none of them")
    raise ConfigError(
        f"plant.trim: the free values {', '.join(free_names)} cannot all be solved for: the trim equations are "
        f"structurally singular in them (structural rank {rank} of {len(free_names)}"
        + (f"; {'; '.join(why)}" if why else "")
        + "): they do not determine a trim (there is none, or not a unique one); fix other values or free "
        "different ones"
    )


def _root(z: ca.SX, g: ca.SX) -> np.ndarray:
    """A root of the square system ``g(z) = 0`` by CasADi's Newton rootfinder, from ``z = 0``."""
    G = ca.Function("trim_g", [z, ca.SX.sym("unused", 0)], [g])
    solver = ca.rootfinder(
        "trim", "newton", G, {"abstol": 1e-14, "max_iter": 100, "error_on_fail": False, "show_eval_warnings": False}
    )
    try:
        out = np.asarray(solver(np.zeros(z.numel()), np.zeros(0)), dtype=float).reshape(-1)
    except RuntimeError:
        return np.full(z.numel(), np.nan)
    return out


def _least_squares(z: ca.SX, g: ca.SX) -> np.ndarray:
    """``argmin |g(z)|^2`` by CasADi's ``nlpsol`` (IPOPT), from ``z = 0``."""
    opts: dict[str, Any] = {
        "ipopt.print_level": 0,
        "ipopt.sb": "yes",
        "print_time": False,
        "ipopt.tol": 1e-14,
        "ipopt.max_iter": 200,
        "show_eval_warnings": False,
    }
    solver = ca.nlpsol("trim", "ipopt", {"x": z, "f": 0.5 * ca.sumsqr(g)}, opts)
    try:
        return np.asarray(solver(x0=np.zeros(z.numel()))["x"], dtype=float).reshape(-1)
    except RuntimeError:
        return np.full(z.numel(), np.nan)


def _polish(z: ca.SX, g: ca.SX, z0: np.ndarray) -> np.ndarray:
    """Gauss-Newton steps on ``g(z) = 0`` from ``z0`` (least squares for a tall Jacobian); the best point kept."""
    if not np.all(np.isfinite(z0)):
        return z0
    G = ca.Function("trim_gn", [z], [g, ca.densify(ca.jacobian(g, z))])
    best, best_res = z0, np.inf
    zk = z0.copy()
    for _ in range(POLISH_STEPS):
        gk, Jk = (np.asarray(v, dtype=float) for v in G(zk))
        gk = gk.reshape(-1)
        res = float(np.max(np.abs(gk))) if gk.size else 0.0
        if not np.isfinite(res):
            break
        if res < best_res:
            best, best_res = zk.copy(), res
        if res == 0.0:
            break
        step = np.linalg.lstsq(Jk, -gk, rcond=None)[0]
        zk = zk + step
    return best


def design_matrices(
    F: ca.Function, h: ca.Function, x, u, p, *, t: float = 0.0, config: NonlinearPlantConfig | None = None
) -> dict[str, np.ndarray]:
    """``A_p = dF/dx``, ``B_1 = dF/du``, ``C = dh/dx`` at ``(t, x, u; p)`` (CasADi's exact derivatives), and ``F``.

    ``config`` (the plant's text) names the derivative and the expression in the message.

    Raises
    ------
    ConfigError
        A derivative that is not finite there (the dynamics are not differentiable at the trim).
    """
    ts, xs, us, ps = (ca.SX.sym(F.name_in(i), F.sparsity_in(i)) for i in range(4))
    f, y = F(ts, xs, us, ps), h(ts, xs, ps)
    J = ca.Function(
        "design_jacobians",
        [ts, xs, us, ps],
        [ca.densify(ca.jacobian(f, xs)), ca.densify(ca.jacobian(f, us)), ca.densify(ca.jacobian(y, xs)), f],
    )
    out = {k: np.asarray(M, dtype=float) for k, M in zip(("A_p", "B_1", "C", "F"), J(t, x, u, p))}
    for key, what in (("A_p", "dF/dx"), ("B_1", "dF/du"), ("C", "dh/dx")):
        bad = np.argwhere(~np.isfinite(out[key]))
        if bad.size:
            i, j = bad[0]
            named = ""
            if config is not None:
                rows, field = (config.states, "dynamics") if key != "C" else (config.outputs, "outputs")
                cols = config.inputs if key == "B_1" else config.states
                row = f"{rows[i]}'" if key != "C" else f"y[{i}]"
                text = (config.dynamics if key != "C" else config.outputs)[i]
                named = f": d({row})/d({cols[j]}) = {out[key][i, j]:g} (plant.{field}[{i}] = {text!r})"
            raise ConfigError(
                f"the Jacobian {what} of the plant is not finite at the trim (entry ({i + 1}, {j + 1}){named}): "
                "the expressions are not differentiable there; choose another trim"
            )
    return out


def _check_at_trim(nl: NonlinearPlantConfig, F: ca.Function, h: ca.Function, trim: Trim, p0: np.ndarray) -> None:
    """Refuse an expression that is not defined at the trim as written (CasADi's simplification can make its
    graph finite there: ``0*log(phi)``, ``phi/phi`` at ``phi = 0``), and warn of one that is not differentiable
    there (a kink: :func:`~l1sym.design.expressions.kinks_at`), whose design model is CasADi's one-sided choice."""
    values = {
        "t": 0.0,
        **dict(zip(nl.states, trim.x)),
        **dict(zip(nl.inputs, trim.u)),
        **dict(zip(nl.parameters, p0)),
    }
    at = ", ".join(f"{k} = {v:.6g}" for k, v in zip(list(nl.states) + list(nl.inputs), [*trim.x, *trim.u]))
    for field, texts in (("dynamics", nl.dynamics), ("outputs", nl.outputs)):
        for i, text in enumerate(texts):
            v = ieee_values(text, f"plant.{field}[{i}]", values)[0]
            if not np.isfinite(v):
                raise ConfigError(
                    f"plant.{field}[{i}] = {text!r} is not defined at the trim ({at}): as written it is {v:g} "
                    "there (CasADi's graph simplifies it to a number, which the plant does not have); rewrite the "
                    "expression, or choose another trim"
                )
    # named symbols, so the expressions print as the config writes them
    xs = ca.vertcat(*[ca.SX.sym(k) for k in nl.states])
    us = ca.vertcat(*[ca.SX.sym(k) for k in nl.inputs])
    rows = [f"{k}'" for k in nl.states] + [f"y[{i}]" for i in range(len(nl.outputs))]
    expr, w = ca.vertcat(F(0.0, xs, us, p0), h(0.0, xs, p0)), ca.vertcat(xs, us)
    w0 = np.concatenate([trim.x, trim.u])
    sites = jump_sites(expr, w)
    on = [site[1] for site, d in zip(sites, jump_distances(sites, w, w0)) if d is not None and d[0] <= JUMP_RTOL * d[1]]
    if on:
        warnings.warn(
            f"the plant's expressions jump at its trim ({at}): {on[0]} is at its threshold there; the design model "
            "takes the derivative of the side CasADi evaluates (the baseline, the predictor and the laws are "
            "designed on it): choose a trim off the jump for a design model the plant has",
            UserWarning,
            stacklevel=3,
        )
    kink = kinks_at(expr, w, w0, names=(rows, list(nl.states) + list(nl.inputs)))
    if kink is not None:
        which = ", ".join(k["expression"] for k in kink["kinks"])
        lo, hi = kink["slopes"]
        warnings.warn(
            f"the plant is not differentiable at its trim ({at}): {which} is at its corner there, and "
            f"d({kink['row']})/d({kink['variable']}) is {lo:.6g} on one side and {hi:.6g} on the other; the design "
            f"model takes CasADi's {kink['casadi']:.6g} (the baseline, the predictor and the laws are designed on "
            "it): choose a trim off the corner for a design model the plant has",
            UserWarning,
            stacklevel=3,
        )


@dataclass(frozen=True, kw_only=True)
class NonlinearModel:
    """A nonlinear plant built from its config: the expressions as Functions, the trim, the design model there.

    Attributes
    ----------
    config : NonlinearPlantConfig
        The text it was built from.
    F : casadi.Function
        ``(t, x, u, p) -> xdot``.
    h : casadi.Function
        ``(t, x, p) -> y``.
    p0 : (n_p,) array
        Nominal parameter values, in the order of ``config.parameters``.
    trim : Trim
        The operating point the design model is taken at.
    design : DesignModel
        ``A_p = dF/dx``, ``B_1 = dF/du``, ``C = dh/dx`` at the trim, the baseline placed on them.
    """

    config: NonlinearPlantConfig
    F: ca.Function
    h: ca.Function
    p0: np.ndarray
    trim: Trim
    design: DesignModel

    @property
    def n(self) -> int:
        return len(self.config.states)

    @property
    def m(self) -> int:
        return len(self.config.inputs)

    @property
    def parameter_names(self) -> tuple[str, ...]:
        return tuple(self.config.parameters)

    @property
    def x_trim(self) -> np.ndarray:
        return self.trim.x

    @property
    def u_trim(self) -> np.ndarray:
        return self.trim.u

    @property
    def affine(self) -> bool:
        """``F`` and ``h`` affine in ``(x, u)``: the design model is then the plant itself, not an approximation."""
        ts, xs, us, ps = (ca.SX.sym(self.F.name_in(i), self.F.sparsity_in(i)) for i in range(4))
        return is_affine(ca.vertcat(self.F(ts, xs, us, ps), self.h(ts, xs, ps)), ca.vertcat(xs, us))

    @property
    def y_trim(self) -> np.ndarray:
        """``y* = h(0, x*)`` at the nominal parameters."""
        return np.asarray(self.h(0.0, self.x_trim, self.p0), dtype=float).reshape(-1)


def build_model(plant, Ts: float | None = None) -> NonlinearModel:
    """The :class:`NonlinearModel` of a nonlinear :class:`~l1sym.config.PlantConfig`: its Functions, its trim
    solved (:func:`solve_trim`) and its design model there.

    Parameters
    ----------
    plant : PlantConfig
        With ``nonlinear`` set (its baseline -- ``baseline_poles``, ``baseline_lqr`` or ``k_x`` -- and ``B_2`` are
        the design's).
    Ts : float, optional
        A digital baseline's sample time: its LQR is designed in discrete time (:func:`~l1sym.design.model.lqr_gain`).

    Returns
    -------
    NonlinearModel

    Raises
    ------
    ConfigError
        A trim that is no equilibrium or has no solution, a Jacobian that is not finite or beyond the plant's range
        there, an input the dynamics do not depend on, an output that does not depend on the states.
    StabilityError
        Baseline poles that cannot be placed on the Jacobian, a singular ``H1(0)``.
    """
    nl = plant.nonlinear
    F, h = model_functions(nl.states, nl.inputs, nl.parameters, nl.dynamics, nl.outputs)
    p0 = np.array(list(nl.parameters.values()), dtype=float)
    trim = solve_trim(F, nl.states, nl.inputs, nl.trim, p0)
    J = design_matrices(F, h, trim.x, trim.u, p0, config=nl)
    _check_at_trim(nl, F, h, trim, p0)
    for key in ("A_p", "B_1", "C"):
        as_matrix(J[key], f"the Jacobian {key} at the trim", limit="plant")
    for j, name in enumerate(nl.inputs):
        if not np.any(J["B_1"][:, j]):
            raise ConfigError(
                f"plant.dynamics do not depend on the input {name!r} at the trim (dF/d({name}) = 0 there): "
                "the design model would have no such input"
            )
    for i, text in enumerate(nl.outputs):
        if not np.any(J["C"][i]):
            raise ConfigError(
                f"plant.outputs[{i}] = {text!r} does not depend on the states at the trim (dh/dx = 0 "
                "there): the design model could not track it"
            )
    design = baseline_model(J["A_p"], J["B_1"], J["C"], plant.B_2, plant, Ts)
    return NonlinearModel(config=nl, F=F, h=h, p0=p0, trim=trim, design=design)
