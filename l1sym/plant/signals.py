"""The signals of a config: the uncertainty of the true plant, the reference, the schedule p(t).

Each expression of a config (``f1``, ``f2``, ``input_gain``, ``actuator_gain``, the reference signal,
the schedule) becomes a ``casadi.Function`` here, once; :mod:`l1sym.plant.true_plant` builds the
plant's one expression from them.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..config import ReferenceConfig, UncertaintyConfig
from ..config.expressions import check_expression
from ..config.values import RANGES
from ..design.expressions import ieee_values, parse_expression
from ..design.model import DesignModel
from ..design.schedule import schedule_signal
from ..errors import ConfigError, DimensionError

__all__ = [
    "Uncertainty",
    "no_uncertainty",
    "uncertainty_from_config",
    "reference_samples",
    "reference_function",
    "p_samples",
    "check_signals",
]


@dataclass(frozen=True, kw_only=True)
class Uncertainty:
    """Uncertainty of the true plant.

    Attributes
    ----------
    f1, f2 : casadi.Function
        ``f(t, x)`` -> m (matched) and n - m (unmatched) values.
    Lambda : (m, m) array
        Input-gain uncertainty.
    tau : float
        Input delay, s.
    Lambda_t : casadi.Function or None
        ``Lambda(t)`` when the input gain is an expression in t (a scalar times I); ``Lambda`` is then its value
        at t = 0, which the frozen analyses use.
    actuator_t : casadi.Function or None
        ``lambda(t)``, effectiveness of the whole actuator (None: 1): the true plant is
        ``x' = A_p x + lambda B_1 (-k_x x + K_r r + Lambda u_a) + ...``.
    """

    f1: ca.Function
    f2: ca.Function
    Lambda: np.ndarray
    tau: float = 0.0
    Lambda_t: ca.Function | None = None
    """``Lambda(t)`` when the input gain is an expression in t (a scalar times I); ``Lambda`` is then
    its value at t = 0, which the frozen analyses use."""
    actuator_t: ca.Function | None = None
    """``lambda(t)``, effectiveness of the whole actuator (None: 1): the true plant is
    ``x' = A_p x + lambda B_1 (-k_x x + K_r r + Lambda u_a) + ...``."""


def no_uncertainty(n: int, m: int) -> Uncertainty:
    """``f = 0``, ``Lambda = I``, no delay: the design model's own plant."""
    t, x = ca.SX.sym("t"), ca.SX.sym("x", n)
    zero = [
        ca.Function(name, [t, x], [ca.SX.zeros(size)], ["t", "x"], [name]) for name, size in (("f1", m), ("f2", n - m))
    ]
    return Uncertainty(f1=zero[0], f2=zero[1], Lambda=np.eye(m), tau=0.0)


def _signal_expr(value, name: str, size: int, t: ca.SX, x: ca.SX) -> ca.SX:
    """A number, a list of numbers / strings, or a string, as a (size x 1) SX."""
    if isinstance(value, (int, float)):
        return ca.SX(np.full((size, 1), float(value)))
    items = [value] if isinstance(value, str) else list(value)
    if len(items) == 1 and size != 1:
        items = items * size
    if len(items) != size:
        raise DimensionError(f"{name} must have {size} entries (or one, applied to all); got {len(items)}")
    out = []
    for i, item in enumerate(items):
        label = name if size == 1 else f"{name}[{i}]"
        out.append(parse_expression(item, label, t, x) if isinstance(item, str) else ca.SX(float(item)))
    return ca.vertcat(*out) if out else ca.SX(0, 1)


def uncertainty_from_config(u: UncertaintyConfig, model: DesignModel) -> Uncertainty:
    """Size and compile the uncertainty of a config for ``model``.

    Parameters
    ----------
    u : UncertaintyConfig
        A config's ``[uncertainty]`` table (``config.uncertainty``).
    model : DesignModel
        The design model whose ``n`` and ``m`` the uncertainty is sized for.

    Returns
    -------
    Uncertainty
        ``f1``, ``f2`` as CasADi Functions of ``(t, x)``, ``Lambda`` and the input delay.

    Raises
    ------
    DimensionError, ExpressionError, ConfigError

    Examples
    --------
    >>> import l1sym
    >>> config = l1sym.default_config()
    >>> unc = l1sym.uncertainty_from_config(config.uncertainty, l1sym.design_model_from_config(config.plant))
    >>> unc.Lambda, unc.tau
    (array([[1.]]), 0.0)
    >>> float(unc.f1(0.0, [0.0, 0.0]))
    0.05
    """
    n, m = model.n, model.m
    t = ca.SX.sym("t")
    x = ca.SX.sym("x", n)
    f1 = ca.Function("f1", [t, x], [_signal_expr(u.f1, "uncertainty.f1", m, t, x)], ["t", "x"], ["f1"])
    f2 = ca.Function("f2", [t, x], [_signal_expr(u.f2, "uncertainty.f2", n - m, t, x)], ["t", "x"], ["f2"])
    act = None
    ag = u.actuator_gain
    if isinstance(ag, str) or ag != 1.0:
        ts = ca.SX.sym("t")
        g = parse_expression(ag, "uncertainty.actuator_gain", ts) if isinstance(ag, str) else ca.SX(float(ag))
        act = ca.Function("actuator", [ts], [g], ["t"], ["lambda"])
        if model.k_x is None:
            raise ConfigError(
                "uncertainty.actuator_gain needs the plant as A_p with baseline_poles, baseline_lqr or k_x"
            )
    if isinstance(u.input_gain, str):
        ts = ca.SX.sym("t")
        g = parse_expression(u.input_gain, "uncertainty.input_gain", ts)
        lam_t = ca.Function("Lambda", [ts], [g * ca.DM.eye(m)], ["t"], ["Lambda"])
        return Uncertainty(
            f1=f1, f2=f2, Lambda=np.asarray(lam_t(0.0)), tau=float(u.input_delay), Lambda_t=lam_t, actuator_t=act
        )
    gain = np.asarray(u.input_gain, dtype=float)
    if gain.shape == (1, 1):
        gain = gain.item() * np.eye(m)
    if gain.shape != (m, m):
        raise DimensionError(f"uncertainty.input_gain must be a number or ({m}, {m}); got {gain.shape}")
    return Uncertainty(f1=f1, f2=f2, Lambda=gain, tau=float(u.input_delay), actuator_t=act)


def reference_function(ref: ReferenceConfig, m: int):
    """``t -> r(t)`` (len(t) x m) of a config's reference, the expression compiled once.

    ``step``: ``amplitude`` for ``t >= t0``; ``ramp``: ``amplitude (t - t0)`` for ``t >= t0``;
    otherwise an expression string in ``t`` times ``amplitude``.

    Raises
    ------
    ConfigError
        When the expression is not finite at a time asked for (the message names the first).
    """
    amplitude = np.asarray(ref.amplitude, dtype=float).reshape(-1)
    if amplitude.size not in (1, m):
        raise DimensionError(f"reference.amplitude must have {m} entries; got {amplitude.size}")
    amplitude = np.broadcast_to(amplitude, (m,))
    if ref.signal == "step":
        return lambda t: np.outer((np.asarray(t) >= ref.t0).astype(float), amplitude)
    if ref.signal == "ramp":
        return lambda t: np.outer(np.maximum(np.asarray(t) - ref.t0, 0.0), amplitude)
    ts = ca.SX.sym("t")
    f = ca.Function("r", [ts], [parse_expression(ref.signal, "reference.signal", ts)])

    def r_of(t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float).reshape(-1)
        shape = np.asarray(f.map(t.size)(t.reshape(1, -1))).reshape(-1) if t.size else np.zeros(0)
        bad = ~np.isfinite(shape)
        if bad.any():
            raise ConfigError(f"reference.signal {ref.signal!r} is not finite at t = {t[int(np.argmax(bad))]:g} s")
        return np.outer(shape, amplitude)

    return r_of


def reference_samples(ref: ReferenceConfig, t: np.ndarray, m: int) -> np.ndarray:
    """``r(t_k)`` for each sample time (k x m); see :func:`reference_function`.

    Parameters
    ----------
    ref : ReferenceConfig
        A config's ``[reference]`` table (``config.reference``).
    t : (k,) array
        The sample times, s.
    m : int
        Number of outputs.

    Returns
    -------
    (k, m) array
        The command at each sample time.

    Examples
    --------
    >>> import numpy as np
    >>> import l1sym
    >>> config = l1sym.default_config()
    >>> r = l1sym.reference_samples(config.reference, np.array([0.0, 1.0, 2.0, 3.0]), 1)
    >>> r.ravel()
    array([0., 0., 1., 1.])
    """
    return reference_function(ref, m)(t)


def p_samples(schedule, t: np.ndarray) -> np.ndarray:
    """``p(t_k)`` at the sample times."""
    return np.asarray(schedule_signal(schedule).map(t.size)(t.reshape(1, -1))).reshape(-1)


#: Sample times checked per call when scanning a signal for non-finite values.
_SCAN = 200_000


def _blocks(samples: int, Ts: float):
    """The sample times in blocks of :data:`_SCAN` (a long run never holds all of them)."""
    for s in range(0, samples, _SCAN):
        yield s, np.arange(s, min(s + _SCAN, samples)) * Ts


def _first_bad(f: ca.Function, samples: int, Ts: float, x0: np.ndarray, limit: float) -> tuple[float, float] | None:
    """``(t, value)`` at the first sample time where an entry of ``f(t, x0)`` is not finite or beyond ``limit``
    in magnitude; None when there is none."""
    mapped: dict[int, ca.Function] = {}  # one map per block length (the last block is shorter)
    for _, tt in _blocks(samples, Ts):
        fm = mapped.setdefault(tt.size, f.map(tt.size)) if tt.size not in mapped else mapped[tt.size]
        vals = np.asarray(fm(tt.reshape(1, -1), np.tile(x0[:, None], (1, tt.size))))
        ok = np.isfinite(vals) & (np.abs(vals) <= limit)
        bad = ~ok.all(axis=0)
        if bad.any():
            i = int(np.argmax(bad))
            return float(tt[i]), float(vals[~ok[:, i], i][0])
    return None


def _refuse(name: str, found: tuple[float, float] | None, key: str | None, where: str = "") -> None:
    """The one-line refusal of an expression that is not finite, or beyond its field's range (``key`` of
    :data:`~l1sym.config.values.RANGES`: the bound a plain number of that field meets), at a sample time."""
    if found is None:
        return
    t, v = found
    if not np.isfinite(v):
        raise ConfigError(f"{name} is not finite at t = {t:g} s{where}: give an expression defined at every sample")
    assert key is not None  # without a range the limit is inf: only a value that is not finite is found
    r = RANGES[key]
    raise ConfigError(
        f"{name} is {v:.6g} at t = {t:g} s{where}: beyond its range {r.text()} ({r.why}), the bound "
        "a number in that field meets"
    )


def check_signals(config, plant, samples: int, Ts: float) -> None:
    """Refuse a reference, uncertainty, gain or schedule expression that is not finite at a sample time (at
    ``x0``) or leaves the range a plain number of its field must keep (:data:`~l1sym.config.values.RANGES`),
    and a schedule p(t) that leaves its design's range during the run (block by block: the run's times are
    never held at once).

    Raises
    ------
    ConfigError
        Naming the field and the first time it fails.
    """
    r_of = reference_function(config.reference, plant.m)
    r_max = RANGES["reference.amplitude"].hi
    for _, tt in _blocks(samples, Ts):  # raises naming the first time the reference is not finite
        rk = r_of(tt)
        big = np.nonzero(~(np.abs(rk) <= r_max).all(axis=1))[0]
        if big.size:
            v = rk[big[0]][~(np.abs(rk[big[0]]) <= r_max)][0]
            _refuse(
                "reference.signal (times reference.amplitude)", (float(tt[big[0]]), float(v)), "reference.amplitude"
            )
    unc = plant.uncertainty
    x0 = plant.trim if config.simulation.x0 is None else np.asarray(config.simulation.x0, dtype=float)
    for name, f in (("uncertainty.f1", unc.f1), ("uncertainty.f2", unc.f2)):
        if f.size1_out(0) == 0:
            continue
        found = _first_bad(f, samples if _depends_on_t(f) else 1, Ts, x0, RANGES[name].hi)
        _refuse(name, found, name, " (at the initial state)")
    tx = ca.SX.sym("x", plant.n)
    for name, g in (
        ("uncertainty.input_gain", unc.Lambda_t),
        ("uncertainty.actuator_gain", unc.actuator_t),
        ("schedule.p", plant.p_of_t),
    ):
        if g is None:
            continue
        ts = ca.SX.sym("t")
        f = ca.Function("g", [ts, tx], [ca.vec(g(ts))])
        key = name if name in RANGES else None  # schedule.p: its design's range, below
        _refuse(name, _first_bad(f, samples, Ts, x0, RANGES[key].hi if key else np.inf), key)
    check_texts(config, samples, Ts, x0)
    if plant.scheduled:
        lo, hi = plant.design.p_range
        for s, tt in _blocks(samples, Ts):  # noqa: B007
            pk = np.asarray(plant.p_of_t.map(tt.size)(tt.reshape(1, -1))).reshape(-1)
            out = np.nonzero((pk < lo - 1e-12) | (pk > hi + 1e-12))[0]
            if out.size:
                i = out[0]
                where = "the table" if config.schedule.range is None else "schedule.range"
                raise ConfigError(
                    f"schedule.p = {pk[i]:.6g} at t = {tt[i]:g} s is outside {where} [{lo:g}, {hi:g}]; "
                    "extend schedule.nodes, or set schedule.extrapolate = true with a schedule.range"
                )


def _texts(config) -> list[tuple[str, str]]:
    """``(field, text)`` of every expression string among the run's signals (reference, uncertainty, schedule)."""
    out = []
    if config.reference.signal not in ("step", "ramp"):
        out.append(("reference.signal", config.reference.signal))
    unc = config.uncertainty
    for key in ("f1", "f2", "input_gain", "actuator_gain"):
        v = getattr(unc, key)
        if isinstance(v, str):
            out.append((f"uncertainty.{key}", v))
        elif isinstance(v, tuple):
            out += [(f"uncertainty.{key}[{i}]", item) for i, item in enumerate(v) if isinstance(item, str)]
    schedule = getattr(config, "schedule", None)
    if schedule is not None and isinstance(schedule.p, str):
        out.append(("schedule.p", schedule.p))
    return out


def check_texts(config, samples: int, Ts: float, x0: np.ndarray) -> None:
    """Refuse a signal's expression that is not defined, as written, at a sample time (at ``x0``), though its
    CasADi graph is finite there: CasADi simplifies while it builds (``0*log(t)`` is 0, ``t/t`` is 1), IEEE-754
    arithmetic on the text does not (:func:`~l1sym.design.expressions.ieee_values`).

    Raises
    ------
    ConfigError
        Naming the field, the first time and the value as written.
    """
    x0 = np.asarray(x0, dtype=float).reshape(-1, 1)
    for name, text in _texts(config):
        uses = check_expression(text, name, n_x=x0.shape[0])
        for _, tt in _blocks(samples if "t" in uses else 1, Ts):
            v = ieee_values(text, name, {"t": tt}, x=x0)
            bad = ~np.isfinite(v)
            if bad.any():
                i = int(np.argmax(bad))
                where = " (at the initial state)" if "x" in uses else ""
                raise ConfigError(
                    f"{name} = {text!r} is not defined at t = {tt[i]:g} s{where}: as written it is {v[i]:g} there "
                    "(CasADi's graph simplifies it to a number, which the expression does not have); give an "
                    "expression defined at every sample"
                )


def _depends_on_t(f: ca.Function) -> bool:
    t, x = ca.SX.sym("t"), ca.SX.sym("x", f.size1_in(1))
    return bool(ca.depends_on(f(t, x), t))
