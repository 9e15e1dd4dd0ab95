"""Expression strings into CasADi: the tree :mod:`l1sym.config.expressions` parsed and checked, walked into ``SX``.

The config checks every expression when it is read; the design, the plant's signals and the schedule build their
CasADi graphs here, through the same walk, so a text the config accepted translates with the same checks.

:func:`is_affine` decides, for every place that flies or bounds a graph by its affine form (the true plant, the
sampled loop's exact kernel, a sweep's verdicts, the reference system, a nonlinear plant's design model, the L1
bounds' Lipschitz constant), whether an expression is affine in given variables *exactly*: CasADi's ``is_linear``
alone takes ``floor``, ``step()`` or a comparison of a state for linear (their derivative is zero almost everywhere).
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from typing import Any

import casadi as ca
import numpy as np

from ..config.expressions import Translator, parse_tree
from ..errors import ExpressionError
from ..tolerances import JUMP_RTOL

__all__ = [
    "CASADI_FUNCTIONS",
    "JUMPS",
    "KINKS",
    "ieee_values",
    "is_affine",
    "kinks_at",
    "jump_distance",
    "jump_distances",
    "jump_sites",
    "jumps_in",
    "parse_expression",
    "piecewise_constant",
]

#: The expressions' functions on CasADi values (:data:`l1sym.config.expressions.FUNCTIONS`, in that order).
CASADI_FUNCTIONS: dict[str, Callable[..., Any]] = {
    "sin": ca.sin,
    "cos": ca.cos,
    "tan": ca.tan,
    "asin": ca.asin,
    "acos": ca.acos,
    "atan": ca.atan,
    "atan2": ca.atan2,
    "sinh": ca.sinh,
    "cosh": ca.cosh,
    "tanh": ca.tanh,
    "exp": ca.exp,
    "log": ca.log,
    "sqrt": ca.sqrt,
    "abs": ca.fabs,
    "sign": ca.sign,
    "floor": ca.floor,
    "ceil": ca.ceil,
    "min": ca.fmin,
    "max": ca.fmax,
    "step": lambda a: ca.if_else(a >= 0, 1, 0),
}


def _call(fn: str, args: list[Any]) -> Any:
    return CASADI_FUNCTIONS[fn](*args)


#: The expressions' functions on arrays, IEEE-754 throughout: NaN or inf where a value is not defined.
IEEE_FUNCTIONS: dict[str, Callable[..., Any]] = {
    "sin": np.sin,
    "cos": np.cos,
    "tan": np.tan,
    "asin": np.arcsin,
    "acos": np.arccos,
    "atan": np.arctan,
    "atan2": np.arctan2,
    "sinh": np.sinh,
    "cosh": np.cosh,
    "tanh": np.tanh,
    "exp": np.exp,
    "log": np.log,
    "sqrt": np.sqrt,
    "abs": np.abs,
    "sign": np.sign,
    "floor": np.floor,
    "ceil": np.ceil,
    "min": np.minimum,
    "max": np.maximum,
    "step": lambda a: np.where(a >= 0, 1.0, 0.0),
}


def _ieee_number(fn: str, args: list[float]) -> float:
    return float(IEEE_FUNCTIONS[fn](*(np.array([a]) for a in args))[0])


def ieee_values(text: Any, name: str, symbols: dict[str, Any], x: np.ndarray | None = None) -> np.ndarray:
    """``text`` evaluated as written, in IEEE-754 arithmetic, at ``k`` points: NaN or inf where it is not defined.

    CasADi simplifies a graph while it builds it (``0*x`` is 0, ``x/x`` is 1, ``x - x`` is 0), so a translated
    expression can be finite where the text is not: ``0*log(phi)`` at ``phi = 0`` is ``0 * -inf``, NaN, as written,
    and CasADi's 0.  The walk is the config's (:class:`~l1sym.config.expressions.Translator`), on numpy arrays.

    Parameters
    ----------
    text : str
        An expression the config checked.
    name : str
        Field name used in error messages.
    symbols : dict
        Name -> its values at the points, ``(k,)`` (``t`` among them when the text uses it; a scalar is
        broadcast).
    x : (n, k) array, optional
        The state at the points, for ``x[i]``.

    Returns
    -------
    (k,) array
    """
    arrays = {key: np.atleast_1d(np.asarray(v, dtype=float)) for key, v in symbols.items()}
    xs = None if x is None else np.atleast_2d(np.asarray(x, dtype=float))
    k = max([a.size for a in arrays.values()] + ([xs.shape[1]] if xs is not None else []) + [1])
    arrays = {key: np.broadcast_to(a, (k,)).copy() for key, a in arrays.items()}
    state = None if xs is None else (xs.shape[0], lambda i: np.broadcast_to(xs[i], (k,)).copy())
    tree, shown = parse_tree(text, name)
    with np.errstate(all="ignore"):
        walker = Translator(
            name, shown, arrays, state, call=lambda fn, a: IEEE_FUNCTIONS[fn](*a), number_call=_ieee_number
        )
        value = walker.walk(tree)
    return np.broadcast_to(np.asarray(value, dtype=float), (k,)).copy()


def _number_call(fn: str, args: list[float]) -> float:
    out = CASADI_FUNCTIONS[fn](*args)
    return out if isinstance(out, float) else float(ca.evalf(ca.SX(out)))


def parse_expression(
    text: Any, name: str, t: ca.SX, x: ca.SX | None = None, *, symbols: dict[str, Any] | None = None
) -> ca.SX:
    """Translate ``text`` into a scalar CasADi expression of ``t`` (and ``x``, and named ``symbols``).

    Parameters
    ----------
    text : str
        An expression as :func:`l1sym.config.expressions.check_expression` reads it.
    name : str
        Field name used in error messages.
    t, x : casadi.SX
        The symbols the expression may use.
    symbols : dict, optional
        More names (a nonlinear plant's states, inputs and parameters) -> CasADi scalars or numbers.

    Raises
    ------
    ExpressionError
        As :func:`~l1sym.config.expressions.check_expression`.
    """
    tree, shown = parse_tree(text, name)
    names = {"t": t, **(symbols or {})}
    state = None if x is None else (x.numel(), lambda i: x[i])
    try:
        value = Translator(name, shown, names, state, call=_call, number_call=_number_call).walk(tree)
    except TypeError as exc:  # an operation CasADi cannot make of its operands
        raise ExpressionError(f"{name}: bad call in {shown!r} ({exc})") from None
    except RecursionError:
        raise ExpressionError(f"{name}: the expression nests too deeply") from None
    return ca.SX(value) if isinstance(value, float) else value


#: CasADi operations whose value jumps where an argument crosses a point (the arguments that matter, why).  Their
#: derivative is zero (or one) almost everywhere, so CasADi's ``is_linear`` and a constant Jacobian take them for
#: affine in any argument; a graph with one of them acting on a variable is not affine.
JUMPS = {
    ca.OP_FLOOR: ("x", "integer-valued: a step at every whole number"),
    ca.OP_CEIL: ("x", "integer-valued: a step at every whole number"),
    ca.OP_SIGN: ("x", "-1, 0 or 1: a step at 0 (config: sign())"),
    ca.OP_FMOD: ("x, y", "a sawtooth: derivative 1 in x, a jump wherever x / y crosses a whole number"),
    ca.OP_REMAINDER: ("x, y", "a sawtooth, as fmod (the quotient rounded to nearest)"),
    ca.OP_COPYSIGN: ("x, y", "takes the sign of y: a jump where y crosses 0"),
    ca.OP_LT: ("x, y", "a comparison: 0 or 1"),
    ca.OP_LE: ("x, y", "a comparison: 0 or 1 (config: step(a) is if_else(0 <= a, 1, 0))"),
    ca.OP_EQ: ("x, y", "a comparison: 0 or 1"),
    ca.OP_NE: ("x, y", "a comparison: 0 or 1"),
    ca.OP_NOT: ("x", "logical: 0 or 1 by the truth of x"),
    ca.OP_AND: ("x, y", "logical: 0 or 1 by the truth of x and y"),
    ca.OP_OR: ("x, y", "logical: 0 or 1 by the truth of x and y"),
    ca.OP_IF_ELSE_ZERO: (
        "condition",
        "selects y or 0 by the truth of the condition (if_else, step()); in y it is y "
        "times that 0/1, which is_linear judges",
    ),
    ca.OP_CALL: ("any", "a call of another Function (an external one): what it holds is not seen here"),
}
# Not listed: the kinks ``fabs``, ``fmin``, ``fmax`` (abs, min, max) are continuous and piecewise linear; their
# derivatives hold a sign or a comparison of their argument, so ``is_linear`` rejects them wherever the argument
# depends on the variables (tested).  Where a linearisation is taken on one, :func:`kinks_at` says so.
#: The arguments that matter of an operation in :data:`JUMPS` (positions in its inputs; default all).
_WHICH = {ca.OP_IF_ELSE_ZERO: (0,)}

#: CasADi operations that are continuous with a derivative that jumps where an argument crosses a point (the
#: config's name): ``abs(a)`` at ``a = 0``, ``min(a, b)`` and ``max(a, b)`` at ``a = b``.  CasADi differentiates
#: them to one value there (``sign(0) = 0`` for ``abs``: the mean of the two sides).
KINKS = {ca.OP_FABS: "abs", ca.OP_FMIN: "min", ca.OP_FMAX: "max"}

#: How much the Jacobian on the two sides of a kink must differ, relative to ``max(1, |entry|)``, for the
#: expression to count as not differentiable at a point (a kink that changes no slope by more is immaterial).
KINK_RTOL = 1e-3


def jump_sites(expr, variables, ops=None) -> list[tuple[int, Any, list[Any]]]:
    """Each operation of :data:`JUMPS` in ``expr`` acting on an argument depending on ``variables``, in the order of
    evaluation: ``(op, node, arguments)``, ``node`` its result and ``arguments`` the ones that matter
    (:data:`JUMPS`; a call's own result), as SX expressions of ``expr``'s symbols; empty when there is none.

    The walk follows the instructions of the SX Function ``variables -> expr`` (other symbols are its free
    parameters): an operation on constants, or on other symbols (``t``, a sweep's parameters) only, does not count.
    Whether an argument depends on ``variables`` is CasADi's structural dependency (the sparsity of its Jacobian,
    which, unlike the Jacobian itself, counts every operation).  A smooth graph calling no other Function
    (``is_smooth``, in CasADi) holds no jump: it is not walked, so the common case costs no Python loop.

    Parameters
    ----------
    expr : casadi.SX
    variables : casadi.SX
        Symbols only (a vector of them, or a ``vertcat`` of such vectors).
    ops : dict, optional
        The operations looked for (default :data:`JUMPS`; :data:`KINKS` for the kinks).
    """
    expr, variables = ca.SX(expr), ca.SX(variables)
    ops = JUMPS if ops is None else ops
    f = ca.Function("jumps_in", [variables], [expr], {"allow_free": True})
    # is_smooth counts every operation of JUMPS but a call (and none of KINKS: fabs, fmin, fmax are "smooth")
    if ops is JUMPS and expr.is_smooth() and not f.find_functions():
        return []
    found = [k for k in range(f.n_instructions()) if f.instruction_id(k) in ops]
    nodes = f.instructions_sx()
    sites, args, owner = [], [], []
    for k in found:
        op, node = f.instruction_id(k), nodes[k]
        if op == ca.OP_CALL:  # the call's outputs depend on what its inputs do
            picked = [node]
        else:
            picked = [node.dep(i) for i in _WHICH.get(op, range(node.n_dep()))]
        sites.append((op, node, picked))
        args += picked
        owner += [len(sites) - 1] * len(picked)
    if not args:
        return []
    sp = ca.jacobian_sparsity(ca.vertcat(*args), variables)
    hit = {owner[i] for i in set(sp.row())}
    return [site for i, site in enumerate(sites) if i in hit]


def jump_distances(sites, variables, point) -> list[tuple[float, float] | None]:
    """:func:`jump_distance` of each site of :func:`jump_sites` (``(op, node, arguments)``) at ``point``: the
    arguments evaluated by one CasADi Function of ``variables``, each judged with its piecewise-constant flag
    (:func:`piecewise_constant`); None for a call of another Function, or where every argument is piecewise
    constant (its thresholds are the inner jumps')."""
    if not sites:
        return []
    variables = ca.SX(variables)
    f = ca.Function("jump_arguments", [variables], [ca.vertcat(*[a for _, _, args in sites for a in args])])
    vals = np.asarray(f(np.asarray(point, dtype=float).reshape(-1)), dtype=float).reshape(-1)
    out, k = [], 0
    for op, _, args in sites:
        a = vals[k : k + len(args)]
        k += len(args)
        out.append(jump_distance(op, a.tolist(), [piecewise_constant(arg, variables) for arg in args]))
    return out


def jumps_in(expr, variables) -> list[int]:
    """The CasADi operation codes (``ca.OP_*``, keys of :data:`JUMPS`) that act on an argument
    depending on ``variables`` in ``expr``, one entry per such operation, in the order of evaluation; empty when
    there is none (:func:`jump_sites`, their codes).

    Parameters
    ----------
    expr : casadi.SX
    variables : casadi.SX
        Symbols only (a vector of them, or a ``vertcat`` of such vectors).
    """
    return [op for op, _, _ in jump_sites(expr, variables)]


def piecewise_constant(arg, variables) -> bool:
    """Whether ``arg`` depends on ``variables`` through jumps only (its Jacobian in them is the constant 0: CasADi
    differentiates ``floor``, a comparison or ``sign`` to the constant 0): an argument that changes only where an
    inner jump does (``floor(x) < 2``, ``step(x)`` as ``if_else``'s condition), so its own threshold is crossed only
    there."""
    return bool(ca.jacobian(ca.SX(arg), ca.SX(variables)).is_zero())


def jump_distance(op: int, values: list[float], constant: list[bool] | None = None) -> tuple[float, float] | None:
    """How far the arguments of a jump ``op`` (of :data:`JUMPS`; ``values`` those of :func:`jump_sites` at a point)
    are from the nearest point where it jumps, and the size of what is compared: ``(distance, scale)``, the
    distance in the units of the argument (the first, for ``fmod``).  ``constant`` flags the arguments that are
    piecewise constant (:func:`piecewise_constant`: their own thresholds are crossed only where an inner jump is,
    which is judged there); None when no argument counts, or for a call (what it holds is not seen).

    Where each jumps: ``floor``/``ceil`` at a whole number; ``sign``, ``not``, ``if_else``'s condition, ``and``,
    ``or`` where an argument crosses 0 (its truth); a comparison where its two sides are equal; ``copysign`` where
    ``y`` crosses 0; ``fmod(x, y)`` where ``x / y`` crosses a whole number other than 0 (``fmod`` is continuous at
    ``x = 0``), ``remainder`` where it crosses a half-integer.
    """
    flags = list(constant) if constant is not None else [False] * len(values)
    if op == ca.OP_CALL or all(flags):
        return None
    vals = [float(v) for v in values]
    scale = max([1.0] + [abs(v) for v in vals])
    if op in (ca.OP_FLOOR, ca.OP_CEIL):
        return abs(vals[0] - round(vals[0])), scale
    if op in (ca.OP_LT, ca.OP_LE, ca.OP_EQ, ca.OP_NE):
        return abs(vals[0] - vals[1]), scale
    if op == ca.OP_COPYSIGN:
        return None if flags[1] else (abs(vals[1]), scale)
    if op in (ca.OP_FMOD, ca.OP_REMAINDER):
        x, y = vals
        if y == 0:
            return 0.0, scale
        q = x / y
        if op == ca.OP_REMAINDER:
            return abs(y) * abs(q - (math.floor(q) + 0.5)), scale
        k = round(q) if round(q) != 0 else (1 if q >= 0 else -1)
        return abs(y) * abs(q - k), scale
    # sign, not, and, or, if_else's condition: the truth of each argument that is not itself piecewise constant
    return min(abs(v) for v, c in zip(vals, flags) if not c), scale


def is_affine(expr, variables, constant_in=None) -> bool:
    """Whether ``expr`` is affine in ``variables``, exactly: ``expr = A w + g`` with ``A`` free of ``variables``
    (and of ``constant_in``, when given) for every value of them.

    CasADi's ``is_linear`` (a structural test on the graph's derivative) *and* no operation of :data:`JUMPS` acting
    on a variable (:func:`jumps_in`): ``is_linear`` alone counts ``floor(x)``, ``x < 1`` or
    ``step(x)`` as linear, and ``fmod(x, 2)`` as ``x``.  The coefficients' freedom from ``constant_in`` is read off
    the derivative in ``constant_in`` (``A' w + g'``: free of ``w`` iff ``A' = 0``) for a smooth graph, else off the
    directional derivative ``A s`` for a symbolic ``s`` (a step in ``constant_in`` has derivative zero: ``A`` holding
    ``step(t - 1)`` would pass the first test).  A jump in other symbols only (``t``, a sweep's
    parameters) leaves ``expr`` affine in ``variables``: ``step(t - 1)`` is a forcing, ``step(t - 1) x`` a
    coefficient that varies (not constant in ``t``).

    Parameters
    ----------
    expr : casadi.SX
    variables : casadi.SX
        Symbols only.
    constant_in : casadi.SX, optional
        Symbols the coefficients must not depend on (the time ``t`` of a plant flown by its exact hold).
    """
    expr, variables = ca.SX(expr), ca.SX(variables)
    if not ca.is_linear(expr, variables) or jumps_in(expr, variables):
        return False
    if constant_in is None:
        return True
    if expr.is_smooth():  # d expr / d constant_in = A' w + g' holds no variable iff A' = 0 (cheaper: a scalar seed)
        return not ca.depends_on(ca.jacobian(ca.vec(expr), constant_in), variables)
    s = ca.SX.sym("s", variables.numel())  # a step in constant_in has derivative zero: look at A s itself
    return not ca.depends_on(ca.jtimes(ca.vec(expr), ca.vec(variables), s), constant_in)


def kinks_at(expr, variables, point, names=None) -> dict[str, Any] | None:
    """The kinks (:data:`KINKS`) of ``expr`` that ``point`` is on and that make ``expr`` not differentiable there.

    A kink counts where its arguments are at its corner (``|a|`` or ``|a - b|`` within
    :data:`~l1sym.tolerances.JUMP_RTOL` of ``max(1, |arguments|)``) and the Jacobian of ``expr`` just off the
    point on either side differs: for each variable ``w_j`` the Jacobians at ``point +- h e_j`` (``h = 1e-6 max(1,
    |w_j|)``) compared entry by entry, a difference beyond :data:`KINK_RTOL` of ``max(1, |entry|)``.  So
    ``abs(phi)`` at ``phi = 0`` counts (slopes -1 and 1), ``abs(phi) * p`` at ``phi = p = 0`` does not (its
    derivative is 0 on both sides: it is differentiable there).

    Parameters
    ----------
    expr : casadi.SX
        A column of expressions.
    variables : casadi.SX
        Symbols only.
    point : array
        Their values.
    names : (rows, columns), optional
        Names of ``expr``'s rows and of the variables, for ``row`` and ``variable`` (default ``[i]``).

    Returns
    -------
    dict or None
        None where ``expr`` is differentiable at ``point`` (no kink there, or none that changes a slope); else
        ``kinks`` (each kink at its corner: ``op`` -- ``abs``, ``min``, ``max`` -- and ``expression``, the
        operation as CasADi prints it), ``row`` and ``variable`` (the derivative whose two sides differ most),
        ``slopes`` (that derivative just below and just above the point) and ``casadi`` (the one CasADi takes).
    """
    expr, variables = ca.vec(ca.SX(expr)), ca.SX(variables)
    w0 = np.asarray(point, dtype=float).reshape(-1)
    sites = jump_sites(expr, variables, KINKS)
    if not sites:
        return None
    args = ca.Function("kink_arguments", [variables], [ca.vertcat(*[a for _, _, picked in sites for a in picked])])
    vals = np.asarray(args(w0), dtype=float).reshape(-1)
    on, k = [], 0
    for op, node, picked in sites:
        a = vals[k : k + len(picked)]
        k += len(picked)
        distance = abs(a[0]) if op == ca.OP_FABS else abs(a[0] - a[1])
        if distance <= JUMP_RTOL * max([1.0] + [abs(v) for v in a]):
            on.append((op, node, picked))
    if not on:
        return None
    J = ca.Function("kink_jacobian", [variables], [ca.densify(ca.jacobian(expr, variables))])
    at = np.asarray(J(w0), dtype=float)
    rows, cols = names if names is not None else ([f"[{i}]" for i in range(at.shape[0])], None)
    cols = cols if cols is not None else [f"[{j}]" for j in range(at.shape[1])]
    worst = None
    for j in range(w0.size):
        h = 1e-6 * max(1.0, abs(w0[j]))
        below, above = (np.asarray(J(w0 + s * h * np.eye(w0.size)[j]), dtype=float) for s in (-1.0, 1.0))
        gap = np.abs(above - below) / np.maximum(1.0, np.maximum(np.abs(above), np.abs(below)))
        i = int(np.argmax(gap))
        r, c = np.unravel_index(i, gap.shape)
        if gap.flat[i] > KINK_RTOL and (worst is None or gap.flat[i] > worst[0]):
            worst = (gap.flat[i], r, c, below[r, c], above[r, c], at[r, c])
    if worst is None:
        return None
    _, r, c, lo, hi, mid = worst
    kinks: list[dict[str, str]] = []
    for op, node, _ in on:
        shown = re.sub(r"\bf(abs|min|max)\(", r"\1(", str(node))  # as the config writes them
        entry = {"op": KINKS[op], "expression": shown if len(shown) <= 80 else shown[:70] + "..."}
        if entry not in kinks:
            kinks.append(entry)
    return {"kinks": kinks, "row": rows[r], "variable": cols[c], "slopes": [float(lo), float(hi)], "casadi": float(mid)}
