"""Linearised sampled-data loops: Jacobians of the true plant's graph and of the controller step (SPEC §5, §7).

At an operating point (default: the closed loop's equilibrium for ``r = 0`` at ``t = 0``, *found*, not
assumed -- with a state-dependent uncertainty it is not the origin), the Jacobians of the true plant's
one expression ``x' = F(t, x, v, r, d)`` give the continuous plant ``(A, B_v, B_r, B_d)``, discretised
exactly (zero-order hold, input delay as a delay line, its fractional part by the modified
z-transform: :func:`l1sym.plant.sampling.delayed_zoh`); the Jacobians of the controller step give the
discrete controller.  Together, as ``control.StateSpace`` objects with ``dt = Ts``:

* :meth:`LinearLoops.loop_at_input` the loop broken at a discrete point (:data:`DISCRETE_BREAKS`): the
  adaptive signal ``u_a`` (baseline loop closed; the default), the actuator (the whole command, a digital
  baseline) or the output ``y`` the controller samples;
* :meth:`LinearLoops.closed_loop` ``[r; f1; f2] -> [y; u_a; sigma_hat]``.

What the plant receives is the controller's :attr:`~l1sym.step.builder.Controller.plant_input`: ``u_a`` with
the paper's continuous baseline (inside the plant), the whole command ``u = -k_x x + K_r r + u_a`` with a
digital baseline; the loop and closed-loop matrices take that row of the step's Jacobians.

Sign convention of the broken loop: ``L(z)`` is returned for *negative* feedback, as python-control's
``feedback`` and ``stability_margins`` expect: the loop closes with ``w = -L w`` at the break.
"""

from __future__ import annotations

import dataclasses
import functools
import re
import warnings
from dataclasses import dataclass
from typing import Any, NamedTuple

import casadi as ca
import numpy as np

from ..config import Config
from ..config.values import RANGES, as_flag, as_number
from ..design.build import design_from_config
from ..design.expressions import jump_distances, jump_sites, kinks_at
from ..design.graph import ScheduledDesign
from ..errors import ConfigError, ConfigTypeError, DimensionError, RealisationError, UnstableRealisationWarning
from ..plant.sampling import PlantMatrices, plant_matrices, whole_sample
from ..plant.signals import no_uncertainty
from ..plant.true_plant import TruePlant, true_plant, true_plant_from_config
from ..simulate.loop import loop_function
from ..step.builder import Controller, controller_from_config
from ..tolerances import EQUILIBRIUM_TOL, JUMP_RTOL

__all__ = [
    "unscheduled_kind",
    "AnalysisPoint",
    "ControllerMatrices",
    "OperatingPoint",
    "LinearLoops",
    "LawLoop",
    "controller_matrices",
    "operating_point",
    "linearize",
    "linearize_config",
    "law_loops",
    "analysis_record",
    "inside_schedule",
    "frozen_in_time",
    "loop_jumps",
    "DISCRETE_BREAKS",
]

#: Where a discrete loop can be broken, and what is injected there.
DISCRETE_BREAKS = {
    "adaptive": "the adaptive signal u_a inside the controller (the baseline loop closed)",
    "actuator": "the total plant input u, the whole command of a digital baseline",
    "output": "the output y the controller samples (the y-part of its state measurement)",
}


@dataclass(frozen=True, kw_only=True)
class ControllerMatrices:
    """``q+ = A q + B_x x + B_r r``, ``u_a = C_u q + D_ux x + D_ur r``, ``sigma_hat = C_s q + D_sx x + D_sr r``,
    the total command ``u = C_c q + D_cx x + D_cr r``; ``plant_input`` names the one the plant receives."""

    A: np.ndarray
    B_x: np.ndarray
    B_r: np.ndarray
    C_u: np.ndarray
    D_ux: np.ndarray
    D_ur: np.ndarray
    C_s: np.ndarray
    D_sx: np.ndarray
    D_sr: np.ndarray
    C_c: np.ndarray
    D_cx: np.ndarray
    D_cr: np.ndarray
    Ts: float
    plant_input: str = "u_a"

    @property
    def input_rows(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(C_v, D_vx, D_vr)`` of the plant's input ``v`` (``u_a`` or the total command ``u``)."""
        if self.plant_input == "u":
            return self.C_c, self.D_cx, self.D_cr
        return self.C_u, self.D_ux, self.D_ur


def controller_matrices(controller: Controller, q0=None, x0=None, r0=None, p=None) -> ControllerMatrices:
    """Jacobians of the controller step at ``(q0, x0, r0)`` (default zeros; ``p`` for a scheduled step)."""
    step = controller.step
    q, x, r = (ca.SX.sym(name, step.size1_in(i)) for i, name in enumerate(("q", "x", "r")))
    args: list[ca.SX | ca.DM] = [q, x, r]
    if controller.scheduled:
        if p is None:
            raise ConfigError("the Jacobians of a scheduled step need p (freeze the controller, or give p)")
        args.append(ca.DM(float(p)))
    q_next, u_a, sigma_hat, u = step(*args)
    J = ca.Function(
        "step_jacobian", [q, x, r], [ca.jacobian(ca.vertcat(q_next, u_a, sigma_hat, u), ca.vertcat(q, x, r))]
    )
    point = [
        np.zeros(step.size1_in(i)) if v is None else np.asarray(v, dtype=float) for i, v in enumerate((q0, x0, r0))
    ]
    M = np.array(ca.densify(J(*point)).full())
    m = controller.model.m
    rows = np.cumsum([0, q.numel(), m, controller.model.n, m])
    cols = np.cumsum([0, q.numel(), x.numel(), r.numel()])
    names = ("A", "B_x", "B_r", "C_u", "D_ux", "D_ur", "C_s", "D_sx", "D_sr", "C_c", "D_cx", "D_cr")
    mats = [M[rows[i] : rows[i + 1], cols[j] : cols[j + 1]] for i in range(4) for j in range(3)]
    return ControllerMatrices(**dict(zip(names, mats)), Ts=controller.Ts, plant_input=controller.plant_input)


def frozen_in_time(plant: TruePlant, t: float) -> TruePlant:
    """The plant with its time argument frozen at ``t`` (its uncertainty, gains and schedule at ``t``)."""
    tt = ca.DM(float(t))

    def freeze(f: ca.Function) -> ca.Function:
        syms = [ca.SX.sym(f.name_in(i), f.sparsity_in(i)) for i in range(f.n_in())]
        return ca.Function(f.name(), syms, f.call([tt] + syms[1:]), f.name_in(), f.name_out())

    into = None if plant.actuator_command is None else freeze(plant.actuator_command)
    return dataclasses.replace(
        plant,
        rhs=freeze(plant.rhs),
        command=freeze(plant.command),
        output=freeze(plant.output),
        actuator_command=into,
    )


def unscheduled_kind(config: Config) -> str:
    """What a config without a ``[schedule]`` is, in words (``--at`` refused on it): an LTI design, or a nonlinear
    plant linearised at its trim (it was called LTI)."""
    return "a nonlinear plant, linearised at its trim" if config.plant.nonlinear is not None else "an LTI design"


@dataclass(frozen=True, kw_only=True)
class AnalysisPoint:
    """Where a loop is to be analysed, as asked (``check`` and ``margins``, ``--at-time``, ``--at-state``,
    ``--at``, ``--nominal``); :func:`operating_point` finds the point itself from it.

    Attributes
    ----------
    t : float
        The time the plant's time-varying parts are frozen at, s.
    x : (n,) array or None
        The plant state to linearise at (absolute); None: the closed loop's equilibrium (a nonlinear plant's trim).
    p : float or None
        The scheduling value a scheduled design is frozen at (None for an LTI design).
    nominal : bool
        The design model with the uncertainty excluded.
    allow_jump : bool
        Linearise even where the point is on a jump of the loop's expressions (:func:`loop_jumps`; refused
        otherwise), with the Jacobian of the side the expression takes there, and say so.

    Raises
    ------
    ConfigError
        A time that is not a finite number >= 0, a state that is not finite numbers of magnitude <= 1e6 (as a
        run's ``x0``), ``nominal`` not a boolean.
    """

    t: float = 0.0
    x: np.ndarray | None = None
    p: float | None = None
    nominal: bool = False
    allow_jump: bool = False

    def __post_init__(self):
        object.__setattr__(self, "t", as_number(self.t, "t"))
        object.__setattr__(self, "allow_jump", as_flag(self.allow_jump, "allow_jump"))
        if self.t < 0:  # the command line's --at-time refuses it too
            raise ConfigError(f"t must be a time >= 0 s (a run starts at t = 0); got {self.t:g}", parameter="t")
        object.__setattr__(self, "nominal", as_flag(self.nominal, "nominal"))
        if self.p is not None:
            object.__setattr__(self, "p", as_number(self.p, "at"))
        if self.x is not None:
            try:
                x = np.asarray(self.x, dtype=float).reshape(-1)
            except (TypeError, ValueError):
                raise ConfigTypeError(f"x must be finite numbers; got {self.x!r}", parameter="x") from None
            if not x.size or not np.all(np.isfinite(x)):
                raise ConfigError(f"x must be finite numbers; got {x.tolist()}", parameter="x")
            limit = RANGES["simulation.x0"]  # as a run's x0: a point beyond it is one no run can reach
            if float(np.max(np.abs(x))) > limit.hi:
                raise ConfigError(
                    f"x: entries must have magnitude <= {limit.hi:g} ({limit.why}); got {float(np.max(np.abs(x))):g}",
                    parameter="x",
                )
            x.flags.writeable = False
            object.__setattr__(self, "x", x)

    def for_plant(self, n: int) -> AnalysisPoint:
        """This point, its state checked against a plant of ``n`` states."""
        if self.x is not None and self.x.size != n:
            raise DimensionError(f"x must have {n} entries (the plant's states); got {self.x.size}", parameter="x")
        return self

    def at(self, p: float | None) -> AnalysisPoint:
        """This point with the scheduling value ``p``."""
        return dataclasses.replace(self, p=p)


@dataclass(frozen=True, kw_only=True)
class OperatingPoint:
    """Where the loop is linearised.

    Attributes
    ----------
    t : time the plant is frozen at, s
    x : plant state
    u_a : the controller's adaptive output held there
    q : the controller's state
    v : what the plant receives there (``u_a``, or the whole command with a digital baseline; default ``u_a``)
    p : the scheduling value of a frozen scheduled design (None otherwise)
    nominal : the design model with the uncertainty excluded (``--nominal``)
    how : ``equilibrium`` (solved; ``residual`` its error), ``trim`` (a nonlinear plant's trim; ``residual``
        the largest ``|x'|`` there with the uncertainty in) or ``given``
    x_a : the actuators' states there (None without ``[actuator]``; at rest at their command for a given state)
    actuator : what the linearisation assumes of the actuators' limits there (None without ``[actuator]``)
    jumps : the jumps of the loop's expressions and how far the point is from them (:func:`loop_jumps`; ``{}``
        none, None not looked at yet)
    """

    t: float
    x: np.ndarray
    u_a: np.ndarray
    q: np.ndarray
    p: float | None = None
    nominal: bool = False
    how: str = "equilibrium"
    residual: float = 0.0
    v: np.ndarray | None = None
    x_a: np.ndarray | None = None
    actuator: dict[str, Any] | None = None
    jumps: dict[str, Any] | None = None

    @property
    def plant_input(self) -> np.ndarray:
        return self.u_a if self.v is None else self.v

    @property
    def full_x(self) -> np.ndarray:
        """The true plant's state there: ``x`` then the actuators' ``x_a``."""
        return self.x if self.x_a is None else np.concatenate([self.x, self.x_a])

    def as_dict(self) -> dict[str, Any]:
        return {
            "t": self.t,
            "x": self.x.tolist(),
            "u_a": self.u_a.tolist(),
            "u": self.plant_input.tolist(),
            "p": self.p,
            "nominal": self.nominal,
            "how": self.how,
            "residual": self.residual,
            **({"actuator": self.actuator} if self.actuator is not None else {}),
            **({"jumps": self.jumps} if self.jumps else {}),
        }


def operating_point(
    controller: Controller, plant: TruePlant, at: AnalysisPoint | None = None, *, max_iter: int = 50
) -> OperatingPoint:
    """The closed loop's equilibrium for ``r = 0`` with the plant frozen at ``at.t`` (or the state ``at.x``; a
    nonlinear plant's trim unless a state is given).

    The equilibrium is the fixed point ``z = loop(z, t, 0)`` of the sampled loop (plant, delay line,
    controller), solved by Newton's method on the loop map's Jacobian (one step for an affine plant).  A
    nonlinear plant is linearised at its trim ``(x*, u*)`` with ``u_a = 0``, where its design model was taken.

    Parameters
    ----------
    controller : Controller
    plant : TruePlant
    at : AnalysisPoint, optional
        Where to look (default: t = 0, the equilibrium).
    max_iter : int
        Newton steps at most.

    Returns
    -------
    OperatingPoint

    Raises
    ------
    ConfigError
        A state of the wrong length; no equilibrium (a singular loop, e.g. a pure integrator without feedback),
        or Newton's method did not converge (the message gives the residual); the point on an actuator's limit, or
        on a jump of the loop's expressions (:func:`loop_jumps`) unless ``at.allow_jump``.
    """
    point = _operating_point(controller, plant, at, max_iter)
    point = point if plant.actuator is None else _with_actuator(plant, point)
    return _with_jumps(plant, point, allow=at is not None and at.allow_jump)


def _operating_point(controller: Controller, plant: TruePlant, at: AnalysisPoint | None, max_iter: int):
    at = (at or AnalysisPoint()).for_plant(plant.n)
    n, m, t, p, nx = plant.n, plant.m, at.t, at.p, plant.n_x
    if at.x is not None:
        x = np.array(at.x)
        q = controller.initial_state(x - plant.trim)
        return OperatingPoint(
            t=float(t),
            x=x,
            u_a=np.zeros(m),
            q=q,
            p=p,
            nominal=at.nominal,
            how="given",
            v=_plant_input(controller, q, x - plant.trim, p, u_a_zero=True),
        )
    if plant.nonlinear is not None:  # at the trim every deviation is zero, the plant's input too
        f = plant.rhs(t, plant.full_trim, np.zeros(m), np.zeros(m), np.zeros(n), plant.theta0)
        return OperatingPoint(
            t=float(t),
            x=plant.trim.copy(),
            u_a=np.zeros(m),
            q=controller.initial_state(np.zeros(n)),
            p=p,
            nominal=at.nominal,
            how="trim",
            residual=float(np.max(np.abs(np.asarray(f, dtype=float)))),
            x_a=plant.actuator_state() if plant.actuator is not None else None,
        )
    frozen = frozen_in_time(plant, t)
    loop, plan = loop_function(controller, frozen, integrator="auto")
    nz = plan.n_z
    zs = ca.SX.sym("z", nz)
    extra = [ca.DM.zeros(loop.size1_in(3))] if loop.n_in() == 4 else []
    z_next = loop(zs, t, ca.DM.zeros(m), *extra)[0]
    G = ca.Function("residual", [zs], [z_next - zs, ca.jacobian(z_next - zs, zs)])
    z = np.concatenate([plant.full_trim, controller.initial_state(np.zeros(n)), np.zeros(plan.lags * m)])
    res = np.inf
    for _ in range(max_iter):
        g, J = (np.asarray(v, dtype=float) for v in G(z))
        g = g.reshape(-1)
        res = float(np.max(np.abs(g)) / max(1.0, float(np.max(np.abs(z)))))
        if res <= EQUILIBRIUM_TOL:
            break
        try:
            step = np.linalg.solve(J, -g)
        except np.linalg.LinAlgError:
            raise ConfigError(
                "the closed loop has no isolated equilibrium at r = 0 (its sampled map is singular); "
                "give the operating state explicitly"
            ) from None
        z = z + step
        if not np.all(np.isfinite(z)):
            break
    if not res <= EQUILIBRIUM_TOL:
        raise ConfigError(
            f"no equilibrium of the closed loop found at r = 0, t = {t:g} s (Newton residual {res:.3g}); "
            "give the operating state explicitly"
        )
    xq = z[:n]
    q = z[nx : nx + controller.n_q]
    args = [q, xq - plant.trim, np.zeros(m)] + ([p] if controller.scheduled else [])
    u_a = np.asarray(controller.step(*args)[1], dtype=float).reshape(-1)
    return OperatingPoint(
        t=float(t),
        x=xq,
        u_a=u_a,
        q=q,
        p=p,
        nominal=at.nominal,
        how="equilibrium",
        residual=res,
        v=_plant_input(controller, q, xq - plant.trim, p),
        x_a=z[n:nx] if nx > n else None,
    )


#: A command this close to an actuator's position limit (relative to the limits' span) counts as on it: the
#: linearisation is then not of the loop that flies (the limit is a corner of the actuator's map).
LIMIT_RTOL = 1e-9


def _with_actuator(plant: TruePlant, point: OperatingPoint) -> OperatingPoint:
    """``point`` with the actuators' state (at rest at their command where the point gives none), checked to be
    off every limit; what the linearisation assumes of them is recorded (``actuator``).

    Raises
    ------
    ConfigError
        The command into an actuator on (or beyond) a position limit at the point: a limit is not linear.
    """
    act = plant.actuator
    assert act is not None and plant.actuator_command is not None  # a plant with [actuator] has both
    m = plant.m
    x0 = np.concatenate([point.x, np.zeros(act.n_a)])
    u_c = np.asarray(
        plant.actuator_command(point.t, x0, point.plant_input, np.zeros(m), plant.theta0), dtype=float
    ).reshape(-1)
    x_a = point.x_a if point.x_a is not None else act.initial_state(u_c)
    span = np.where(np.isfinite(act.hi - act.lo), act.hi - act.lo, 1.0)
    for i in range(m):
        lo, hi = act.lo[i], act.hi[i]
        if u_c[i] <= lo + LIMIT_RTOL * span[i] or u_c[i] >= hi - LIMIT_RTOL * span[i]:
            raise ConfigError(
                f"the operating point is on an actuator limit: input {i} is commanded {u_c[i]:.6g}, its limits are "
                f"[{lo:g}, {hi:g}]; a limit is not linear, so the loop has no linearisation there (give another "
                "operating point, or limits that leave it inside)"
            )
    note = {
        "model": act.model,
        "command": u_c.tolist(),
        "limits": "inactive at the operating point" if act.limited else "none",
    }
    if act.limited:
        note["limits_detail"] = (
            "the command into every actuator is inside its position limits and its rate (zero there) below the "
            "rate limit: the linearised loop holds while they stay inactive"
        )
    return dataclasses.replace(point, x_a=np.asarray(x_a, dtype=float), actuator=note)


#: The name of each operation of :data:`l1sym.design.expressions.JUMPS` in the loop's words.
_JUMP_NAMES = {
    ca.OP_FLOOR: "floor",
    ca.OP_CEIL: "ceil",
    ca.OP_SIGN: "sign",
    ca.OP_FMOD: "fmod",
    ca.OP_REMAINDER: "remainder",
    ca.OP_COPYSIGN: "copysign",
    ca.OP_LT: "comparison",
    ca.OP_LE: "comparison",
    ca.OP_EQ: "comparison",
    ca.OP_NE: "comparison",
    ca.OP_NOT: "not",
    ca.OP_AND: "and",
    ca.OP_OR: "or",
    ca.OP_IF_ELSE_ZERO: "if_else",
    ca.OP_CALL: "call",
}


def _shown(e) -> str:
    """A CasADi expression in the configs' words (``x_1`` -> ``x[1]``)."""
    return re.sub(r"\b([xvrd])_(\d+)\b", r"\1[\2]", str(e))


def _loop_rows(plant: TruePlant, point: OperatingPoint):
    """The expressions the linearised loop is taken of, ``[(label, column)]`` -- the plant's ``x'``, its output
    ``y`` and the command ``u`` (into the actuator with ``[actuator]``), frozen at ``point.t`` -- and their
    symbols ``(x, v, r, d)``."""
    frozen = frozen_in_time(plant, point.t)
    xs, vs = ca.SX.sym("x", plant.n_x), ca.SX.sym("v", plant.m)
    rs, ds = ca.SX.sym("r", plant.m), ca.SX.sym("d", plant.n)
    th = ca.DM(plant.theta0)
    into = frozen.command if frozen.actuator_command is None else frozen.actuator_command
    rows = [
        ("x'", ca.SX(frozen.rhs(point.t, xs, vs, rs, ds, th))),
        ("y", ca.SX(frozen.output(point.t, xs[: plant.n]))),
        ("u", ca.SX(into(point.t, xs, vs, rs, th))),
    ]
    return rows, (xs, vs, rs, ds)


def loop_kink(plant: TruePlant, point: OperatingPoint, rows=None) -> dict[str, Any] | None:
    """Where the loop's expressions (those of :func:`loop_jumps`) are not differentiable at ``point``: a kink
    (``abs``, ``min``, ``max``) at its corner that changes a slope (:func:`~l1sym.design.expressions.kinks_at`),
    with the rows and variables named as in :func:`loop_jumps` (``x'[i]``, ``y[i]``, ``u[i]``; ``x[j]``,
    ``v[j]``); None where they are differentiable there.  ``rows``: :func:`_loop_rows` of the point, when made."""
    rows, syms = rows or _loop_rows(plant, point)
    expr = ca.vertcat(*[e for _, e in rows])
    labels = [f"{label}[{i}]" for label, e in rows for i in range(e.numel())]
    w = ca.vertcat(*syms)
    variables = [f"{n}[{j}]" for n, sym in zip("xvrd", syms) for j in range(sym.numel())]
    w0 = np.concatenate([point.full_x, point.plant_input, np.zeros(plant.m), np.zeros(plant.n)])
    kink = kinks_at(expr, w, w0, names=(labels, variables))
    if kink is not None:
        kink["kinks"] = [{**k, "expression": _shown(k["expression"])} for k in kink["kinks"]]
    return kink


def loop_jumps(plant: TruePlant, point: OperatingPoint, rows=None) -> list[dict[str, Any]]:
    """The jumps of the expressions the linearised loop is taken of, and how far ``point`` is from each.

    The expressions: the true plant's ``x' = F(t, x, v, r, d)`` (uncertainty, actuators and a nonlinear plant's ``F``
    in it), its output ``y`` and the command ``u`` (into the actuator with ``[actuator]``), frozen at ``point.t``
    (a ``[sensor]`` is not in the linearised loops).  A jump is an operation of
    :data:`l1sym.design.expressions.JUMPS` acting on ``(x, v, r, d)`` (:func:`~l1sym.design.expressions.jump_sites`,
    the one scan); its arguments are evaluated at the point by a CasADi Function of them and their distance to the
    nearest point where it jumps is :func:`~l1sym.design.expressions.jump_distance` (``None`` for a call of another
    Function: what it holds is not seen).  One entry per jump (the same one reached from several rows once):
    ``op``, ``expression`` (the argument's, as CasADi prints it), ``in`` (the rows holding it: ``x'[i]``, ``y[i]``,
    ``u[i]``), ``distance``, ``scale`` (``max(1, |arguments|)``), ``at_threshold`` (``distance <= JUMP_RTOL *
    scale``); the nearest first.
    """
    rows, (xs, vs, rs, ds) = rows or _loop_rows(plant, point)
    w = ca.vertcat(xs, vs, rs, ds)
    found: dict[str, dict[str, Any]] = {}
    for label, expr in rows:
        expr = ca.SX(expr)
        for i in range(expr.numel()):
            for op, node, args in jump_sites(expr[i], w):
                shown = _shown(args[0] if op == ca.OP_IF_ELSE_ZERO else node)
                key = f"{op}:{shown}"
                if key not in found:
                    found[key] = {"op": op, "node": node, "expression": shown, "in": [], "args": args}
                row = f"{label}[{i}]"
                if row not in found[key]["in"]:
                    found[key]["in"].append(row)
    if not found:
        return []
    w0 = np.concatenate([point.full_x, point.plant_input, np.zeros(plant.m), np.zeros(plant.n)])
    sites = [(site["op"], site["node"], site["args"]) for site in found.values()]
    out = []
    for site, judged in zip(found.values(), jump_distances(sites, w, w0)):
        if site["op"] == ca.OP_CALL:  # what it holds is not seen: no distance, never refused
            out.append({"op": "call", "expression": site["expression"], "in": site["in"], "distance": None})
            out[-1].update(scale=None, at_threshold=None)
            continue
        if judged is None:
            continue  # every argument piecewise constant: its thresholds are the inner jumps'
        distance, scale = judged
        out.append(
            {
                "op": _JUMP_NAMES[site["op"]],
                "expression": site["expression"],
                "in": site["in"],
                "distance": distance,
                "scale": scale,
                "at_threshold": bool(distance <= JUMP_RTOL * scale),
            }
        )
    return sorted(out, key=lambda e: np.inf if e["distance"] is None else e["distance"])


def _where(point: OperatingPoint) -> str:
    return f"x = [{', '.join(f'{v:.6g}' for v in point.x)}], t = {point.t:g} s"


def _with_jumps(plant: TruePlant, point: OperatingPoint, *, allow: bool = False) -> OperatingPoint:
    """``point`` with the jumps of the loop's expressions recorded (``jumps``: ``{}`` when there is none), checked
    to be off each of them (:func:`loop_jumps`).

    Raises
    ------
    ConfigError
        The point on a jump (its argument within :data:`~l1sym.tolerances.JUMP_RTOL` of its threshold) and not
        ``allow``: the loop has no linearisation there, its Jacobian is one side's.
    """
    rows = _loop_rows(plant, point)
    sites, kink = loop_jumps(plant, point, rows), loop_kink(plant, point, rows)
    if kink is not None:
        lo, hi = kink["slopes"]
        said = (
            f"the operating point is on a kink: {', '.join(k['expression'] for k in kink['kinks'])} is at its corner "
            f"at {_where(point)}, where d {kink['row']}/d {kink['variable']} is {lo:.6g} on one side and {hi:.6g} "
            "on the other"
        )
        if not allow:
            raise ConfigError(
                f"{said}; the loop is not differentiable there (CasADi's derivative, {kink['casadi']:.6g}, is neither "
                "side's), so its poles and margins mean nothing: give an operating state x off the kink, or "
                "linearise anyway with allow_jump=True",
                parameter="allow_jump",
            )
        warnings.warn(
            f"{said}; linearised anyway, as allowed, with CasADi's {kink['casadi']:.6g}", UserWarning, stacklevel=3
        )
    if not sites and kink is None:
        return dataclasses.replace(point, jumps={})
    on = [s for s in sites if s["at_threshold"]]
    seen = [s for s in sites if s["distance"] is not None]
    if on:
        s = on[0]
        said = (
            f"the operating point is on a jump: {s['op']} {s['expression']} (in {', '.join(s['in'])}) is at its "
            f"threshold ({s['distance']:.3g} from it) at {_where(point)}"
        )
        if not allow:
            raise ConfigError(
                f"{said}; the loop has no linearisation there (its Jacobian is one side's), so its poles and margins "
                "mean nothing: give an operating state x off the jump, or linearise anyway with allow_jump=True",
                parameter="allow_jump",
            )
        warnings.warn(
            f"{said}; linearised anyway, as allowed, with the side the expression takes there",
            UserWarning,
            stacklevel=3,
        )
        detail = (
            f"the operating point is on {len(on)} jump(s) of the loop's expressions, linearised anyway (allow_jump) "
            "with the Jacobian of the side each takes there: the loop's poles and margins are that side's only"
        )
        status = "at_threshold"
    else:
        near = (
            f"; the nearest, {seen[0]['op']} {seen[0]['expression']} (in {', '.join(seen[0]['in'])}), is "
            f"{seen[0]['distance']:.6g} from its threshold"
            if seen
            else ""
        )
        unseen = len(sites) - len(seen)
        detail = (
            f"the loop's expressions hold {len(sites)} jump(s), constant near the operating point{near}"
            + (f"; {unseen} call(s) of another Function not seen into" if unseen else "")
            + ": the linearised loop holds while none is crossed"
        )
        status = "inactive"
    if kink is not None:  # allowed (refused above otherwise)
        status = "at_threshold"
        detail = (
            f"the operating point is on a kink of the loop's expressions ({kink['kinks'][0]['expression']}), "
            f"linearised anyway (allow_jump) with CasADi's derivative there, {kink['casadi']:.6g}, between the "
            f"sides' {kink['slopes'][0]:.6g} and {kink['slopes'][1]:.6g}" + (f"; {detail}" if sites else "")
        )
    note = {
        "status": status,
        "nearest_distance": seen[0]["distance"] if seen else None,
        "detail": detail,
        "sites": sites,
        **({"kink": kink} if kink is not None else {}),
    }
    return dataclasses.replace(point, jumps=note)


def _plant_input(controller: Controller, q, x, p, *, u_a_zero: bool = False) -> np.ndarray:
    """The plant's input at a point: the step's ``u_a`` or total command ``u`` (its baseline part alone when
    ``u_a_zero``: a given state is linearised with the adaptive signal at rest)."""
    m = controller.model.m
    out = controller.step(q, x, np.zeros(m), *([p] if controller.scheduled else []))
    u_a, u = (np.asarray(out[i], dtype=float).reshape(-1) for i in (1, 3))
    if controller.plant_input == "u_a":
        return np.zeros(m) if u_a_zero else u_a
    return u - u_a if u_a_zero else u


@dataclass(frozen=True, kw_only=True)
class LinearLoops:
    """The linearised sampled-data loop of one law, as matrices and ``control.StateSpace``.

    Attributes
    ----------
    controller : ControllerMatrices
    plant : PlantMatrices
        The sampled plant from the plant graph's Jacobians (state ``[x; delay line]``).
    C_y : (m, n) array
        ``dy/dx`` at the point.
    law : str
    point : OperatingPoint
    """

    controller: ControllerMatrices
    plant: PlantMatrices
    C_y: np.ndarray
    law: str
    point: OperatingPoint | None = None
    continuous: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
    """The continuous plant ``(dF/dx, dF/dv, dF/dr, dF/dd)`` at the point: what the consistency checks
    discretise again and the exact delay margin rebuilds with more delay."""
    tau: float | np.ndarray = 0.0
    """The input delay the sampled plant was built with, s (one, or one per channel)."""
    actuator: tuple[np.ndarray, np.ndarray] | None = None
    """``(du/dx, du/dv)`` of the plant's actuator input ``u = command(t, x, v, r)`` at the point: where the loop
    is broken at the continuous plant input (:mod:`l1sym.analysis.hybrid`)."""

    @property
    def baseline(self) -> str:
        """``continuous`` (the plant receives ``u_a``) or ``digital`` (the whole command)."""
        return "digital" if self.controller.plant_input == "u" else "continuous"

    def _continuous(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        assert self.continuous is not None, "these loops were built without their continuous plant"
        return self.continuous

    @property
    def A_c(self) -> np.ndarray:
        return self._continuous()[0]

    @property
    def B_c(self) -> np.ndarray:
        return self._continuous()[3]

    def with_delay(self, tau) -> LinearLoops:
        """The same loop with another input delay (one, or one per channel), the plant discretised again (the
        whole sample's ``e^{A Ts}``, ``Phi(Ts)`` once per loop: they do not depend on the delay)."""
        A, B_v, B_r, B_d = self._continuous()
        P = plant_matrices(A, B_v, B_r, B_d, self.Ts, tau, measured=self.n, whole=self._whole_sample)
        return dataclasses.replace(self, plant=P, tau=tau)

    @functools.cached_property
    def _whole_sample(self) -> tuple[np.ndarray, np.ndarray]:
        """``(e^{A Ts}, Phi(Ts))`` of the continuous plant (:func:`l1sym.plant.sampling.whole_sample`), once: the
        exact delay margin asks :meth:`with_delay` for ~36 delays per channel."""
        return whole_sample(self._continuous()[0], self.Ts)

    @property
    def Ts(self) -> float:
        return self.plant.Ts

    @property
    def n(self) -> int:
        return self.C_y.shape[1]

    @property
    def m(self) -> int:
        return self.C_y.shape[0]

    @property
    def A_cl(self) -> np.ndarray:
        K, P = self.controller, self.plant
        C_v, D_vx, _ = K.input_rows
        return np.block([[P.A + P.B_u @ D_vx @ P.C_x, P.B_u @ C_v], [K.B_x @ P.C_x, K.A]])

    def poles(self) -> np.ndarray:
        """Closed-loop poles (z-plane) of the full loop: plant, delay line, predictor, filters."""
        return np.linalg.eigvals(self.A_cl)

    def spectral_radius(self) -> float:
        return float(np.max(np.abs(self.poles())))

    def closed_loop_matrices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(A, B, C, D)`` from ``[r; f1; f2] -> [y; u_a; sigma_hat]``."""
        K, P = self.controller, self.plant
        n, m, nq = self.n, self.m, K.A.shape[0]
        Cx = P.C_x
        B = np.block([[P.B_r + P.B_u @ K.input_rows[2], P.B_f], [K.B_r, np.zeros((nq, n))]])
        C = np.block([[self.C_y @ Cx, np.zeros((m, nq))], [K.D_ux @ Cx, K.C_u], [K.D_sx @ Cx, K.C_s]])
        D = np.block([[np.zeros((m, m + n))], [K.D_ur, np.zeros((m, n))], [K.D_sr, np.zeros((n, n))]])
        return self.A_cl, B, C, D

    def discrete_breaks(self) -> tuple[str, ...]:
        """The :data:`DISCRETE_BREAKS` of this loop: the actuator is a discrete point for a digital baseline only
        (a continuous baseline's plant input is continuous: :mod:`l1sym.analysis.hybrid`)."""
        return ("adaptive", "actuator", "output") if self.baseline == "digital" else ("adaptive", "output")

    def loop_matrices(self, at: str = "adaptive") -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(A, B, C, D)`` of ``L(z)`` broken at ``at`` (a key of :data:`DISCRETE_BREAKS`), negative feedback.

        State ``[plant with delay line; controller]``, ``v = C_v q + D_vx x`` the plant input:

        * ``adaptive``: ``w`` replaces ``u_a`` in ``v`` (the baseline part ``v - u_a`` stays closed), the loop
          returns ``-u_a``;
        * ``actuator``: ``w`` replaces ``v`` itself, the loop returns ``-v`` (a digital baseline's command);
        * ``output``: the controller measures ``x_m = (I - C^+ C) x + C^+ w`` (``C^+`` the pseudo-inverse of
          ``C = dy/dx``; for outputs that select states, ``w`` replaces their measurement), the loop returns
          ``-y``.
        """
        if at not in self.discrete_breaks():
            raise ValueError(
                f"no discrete break {at!r} for a {self.baseline} baseline; "
                f"choose from {', '.join(self.discrete_breaks())}"
            )
        K, P = self.controller, self.plant
        C_v, D_vx, _ = K.input_rows
        nq, Cx, Bu = K.A.shape[0], P.C_x, P.B_u
        if at == "output":
            Cp = np.linalg.pinv(self.C_y)
            Pi = np.eye(self.n) - Cp @ self.C_y
            A = np.block([[P.A + Bu @ D_vx @ Pi @ Cx, Bu @ C_v], [K.B_x @ Pi @ Cx, K.A]])
            B = np.vstack([Bu @ D_vx @ Cp, K.B_x @ Cp])
            C = -np.hstack([self.C_y @ Cx, np.zeros((self.m, nq))])
        elif at == "actuator":
            A = np.block([[P.A, np.zeros((P.A.shape[0], nq))], [K.B_x @ Cx, K.A]])
            B = np.vstack([Bu, np.zeros((nq, Bu.shape[1]))])
            C = -np.hstack([D_vx @ Cx, C_v])
        else:
            A = np.block([[P.A + Bu @ (D_vx - K.D_ux) @ Cx, Bu @ (C_v - K.C_u)], [K.B_x @ Cx, K.A]])
            B = np.vstack([Bu, np.zeros((nq, Bu.shape[1]))])
            C = -np.hstack([K.D_ux @ Cx, K.C_u])
        return A, B, C, np.zeros((C.shape[0], B.shape[1]))

    def closed_loop(self):
        """``[r; f1; f2] -> [y; u_a; sigma_hat]`` as a ``control.StateSpace``."""
        import control as ct  # here: python-control (0.5-1 s) only for the objects it returns

        n, m = self.n, self.m
        return ct.ss(
            *self.closed_loop_matrices(),
            self.Ts,
            inputs=_names("r", m) + _names("f1", m) + _names("f2", n - m),
            outputs=_names("y", m) + _names("u_a", m) + _names("sigma_hat", n),
            name=f"closed_loop_{self.law}",
        )

    def loop_at_input(self, at: str = "adaptive"):
        """``L(z)`` broken at ``at`` (default the adaptive signal: from ``u_a`` back to ``-u_a``) as a
        ``control.StateSpace``."""
        import control as ct  # here: python-control (0.5-1 s) only for the objects it returns

        m = self.m
        signal = {"adaptive": "u_a", "actuator": "u", "output": "y"}[at]
        return ct.ss(
            *self.loop_matrices(at),
            self.Ts,
            inputs=_names(signal, m),
            outputs=_names(f"-{signal}", m),
            name=f"loop_{self.law}_{at}",
        )


def _names(prefix: str, k: int) -> list[str]:
    return [f"{prefix}[{i}]" for i in range(k)]


def linearize(
    controller: Controller,
    plant: TruePlant | None = None,
    point: OperatingPoint | None = None,
    *,
    tau: float | None = None,
    allow_jump: bool = False,
) -> LinearLoops:
    """Linearise the sampled-data loop of ``controller`` on ``plant`` at ``point`` (default: the equilibrium).

    Parameters
    ----------
    controller : Controller
        An LTI controller (freeze a scheduled one first: :meth:`~l1sym.Controller.frozen`).
    plant : TruePlant, optional
        Its plant (a scheduled one frozen at the same p: :meth:`~l1sym.TruePlant.frozen`); default the design model
        itself (no uncertainty).
    point : OperatingPoint, optional
    tau : float or (m,) array, optional
        The input delay to use instead of the plant's (one, or one per channel; the delay margin varies it).
    allow_jump : bool
        For a ``point`` whose jumps were not looked at (its ``jumps`` None): linearise even on a jump
        (``loop_jumps``).

    Returns
    -------
    LinearLoops

    Raises
    ------
    ConfigError
        The point on an actuator's limit, or on a jump of the loop's expressions (unless allowed).
    """
    if plant is None:
        plant = true_plant(controller.design, no_uncertainty(controller.model.n, controller.model.m))
    if controller.scheduled or plant.scheduled:
        raise ConfigError("linearize a frozen design: controller.frozen(p) and plant.frozen(p)")
    if point is None:
        point = operating_point(controller, plant)
    if plant.baseline != controller.baseline:
        raise ConfigError(f"the controller's baseline is {controller.baseline!r} and the plant's {plant.baseline!r}")
    frozen = frozen_in_time(plant, point.t)
    v0, r0 = point.plant_input, np.zeros(plant.m)
    if plant.actuator is not None and point.x_a is None:
        point = _with_actuator(plant, point)
    if point.jumps is None:
        point = _with_jumps(plant, point, allow=allow_jump)
    J = frozen.jacobians()(point.t, point.full_x, v0, r0, np.zeros(plant.n), plant.theta0)
    A, B_v, B_r, B_d = (np.asarray(M, dtype=float) for M in J[:4])
    actuator = _command_jacobians(frozen, point.t, point.full_x, v0, r0, plant.theta0)
    tau = plant.tau if tau is None else tau
    P = plant_matrices(A, B_v, B_r, B_d, controller.Ts, tau, measured=plant.n)
    xs = ca.SX.sym("x", plant.n)
    C_y = np.asarray(ca.Function("dy", [xs], [ca.jacobian(frozen.output(point.t, xs), xs)])(point.x), dtype=float)
    K = controller_matrices(controller, point.q, point.x - plant.trim, np.zeros(plant.m))
    return LinearLoops(
        controller=K,
        plant=P,
        C_y=C_y,
        law=controller.law.name,
        point=point,
        continuous=(A, B_v, B_r, B_d),
        tau=tau,
        actuator=actuator,
    )


def _command_jacobians(plant: TruePlant, t, x, v, r, theta) -> tuple[np.ndarray, np.ndarray]:
    """``(du/dx, du/dv)`` of the plant's actuator input ``u = command(t, x, v, r, theta)`` at a point (with
    ``[actuator]`` of the command into the actuator, ``actuator_command``: the break ``actuator`` is there)."""
    xs, vs = ca.SX.sym("x", plant.n_x), ca.SX.sym("v", plant.m)
    into = plant.command if plant.actuator_command is None else plant.actuator_command
    u = into(t, xs, vs, r, theta)
    J = ca.Function("command_jacobians", [xs, vs], [ca.jacobian(u, xs), ca.jacobian(u, vs)])
    du_dx, du_dv = (np.asarray(ca.densify(M), dtype=float) for M in J(x, v))
    return du_dx, du_dv


def linearize_config(
    config: Config,
    law: str | None = None,
    *,
    nominal: bool = False,
    p: float | None = None,
    t: float = 0.0,
    x=None,
    allow_jump: bool = False,
) -> LinearLoops:
    """:func:`linearize` for a config: its controller and true plant (the design model alone when ``nominal``), a
    scheduled design frozen at ``p`` (default: its nominal p).

    Parameters
    ----------
    config : Config
    law : str, optional
        Default: the config's.
    nominal : bool
        The design model alone, the uncertainty excluded.
    p : float, optional
        A scheduled design's scheduling value.
    t, x : optional
        The operating point's time and (absolute) state; default the closed loop's equilibrium at t = 0.
    allow_jump : bool
        Linearise even on a jump of the plant's expressions (``AnalysisPoint.allow_jump``).

    Returns
    -------
    LinearLoops
    """
    design = design_from_config(config)
    if design.scheduled:
        p = design.p_nominal if p is None else float(p)
        assert p is not None  # a scheduled design has its nominal p
        design = design.frozen(p)
    at = AnalysisPoint(t=t, x=x, p=p, nominal=nominal, allow_jump=allow_jump)
    controller = controller_from_config(config, law, design=design)
    plant = analysed_plant(config, design, at)
    return linearize(controller, plant, operating_point(controller, plant, at))


def analysed_plant(config: Config, design: ScheduledDesign, at: AnalysisPoint) -> TruePlant:
    """The true plant of ``config`` on ``design`` as ``at`` asks for it (the design model alone when nominal)."""
    plant = true_plant_from_config(config, design)
    return plant.without_uncertainty() if at.nominal else plant


def analysis_record(plant, at: AnalysisPoint) -> dict[str, Any]:
    """The ``analysis`` entry of check and margins: what was analysed and where it was linearised (``given``:
    a state asked for, ``trim``: a nonlinear plant's, ``equilibrium``: the one found)."""
    how = "given" if at.x is not None else ("trim" if plant.nonlinear is not None else "equilibrium")
    return {
        "nominal": at.nominal,
        "operating_point_t": at.t,
        "state_given": at.x is not None,
        "operating_point": how,
    }


def inside_schedule(at: float | None, design: ScheduledDesign) -> float:
    """``at`` as a value of the scheduled design's variable, inside its range."""
    assert design.p_range is not None  # a scheduled design has its range
    lo, hi = design.p_range
    if not (isinstance(at, (int, float)) and np.isfinite(at) and lo <= at <= hi):
        raise ConfigError(
            f"at must be a value of {design.variable} in the design's range [{lo:g}, {hi:g}]; got {at!r}",
            parameter="at",
        )
    return float(at)


class LawLoop(NamedTuple):
    """One law's linearised loop, or why it has none (``error``: the law is not realisable)."""

    law: str
    controller: Controller | None = None
    point: OperatingPoint | None = None
    loops: LinearLoops | None = None
    error: Exception | None = None


def law_loops(config: Config, design: ScheduledDesign, plant: TruePlant, laws, at: AnalysisPoint):
    """For each law of ``laws``: its controller on ``design``, the operating point of the loop with
    ``plant`` at ``at`` and the loop linearised there (:class:`LawLoop`), in order.  A law that cannot be
    realised (:class:`l1sym.errors.RealisationError`) comes back with ``error``; an unstable realisation's
    warning is left to the caller, which reports it (``controller.law.unstable``)."""
    for law in laws:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UnstableRealisationWarning)
                controller = controller_from_config(config, law, design=design)
        except RealisationError as exc:
            yield LawLoop(law, error=exc)
            continue
        point = operating_point(controller, plant, at)
        yield LawLoop(law, controller, point, linearize(controller, plant, point))
