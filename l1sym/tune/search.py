"""``l1sym tune``: find the filter bandwidths, predictor gain, sample time and filter order a requirement asks for.

The search, per law:

1. **global**: a Latin-hypercube design of ``search.points`` points over the spec's ranges (log-spaced for the
   bandwidths and Ts; a list's values drawn evenly), plus the config's own point, evaluated as one batch: the
   simulations through the sweep (:func:`l1sym.simulate.sweep.run_sweep` with the points as its design points),
   the analyses (margins, noise, the L1-norm condition) through the sweep's executors
   (:func:`l1sym.simulate.sweep.run_tasks`), so every core or a Dask cluster works on it;
2. **local**: from the best point (feasible and best objective, else the least violation), over the continuous
   variables (the lists fixed there): ``casadi.nlpsol`` with IPOPT when the problem is smooth -- every metric an
   expression of the loop's graph (:mod:`l1sym.tune.parametric`), the law built in the graph, a maximiser that is
   isolated at the start -- with exact values from the ordinary commands and derivatives through the graph; else
   SciPy's derivative-free COBYQA on the same values.  Which one ran, and why, is in the result;
3. **final**: each law's best point evaluated again by the ordinary path (the values ``simulate`` and ``margins``
   report on the tuned config).

A requirement that cannot be met is said so, with the best point found (the least total violation) and the
binding constraint (the one violated most).
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
import warnings
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from ..config import require_config
from ..config.sweep import SweepSpec
from ..config.values import as_count, as_number, check_choice
from ..errors import ConfigError, L1symError
from ..plant.sampling import sample_count
from ..plant.signals import reference_samples
from ..plant.true_plant import true_plant_from_config
from ..simulate import run_cache
from ..simulate.sweep import EXECUTORS, _worker_start, dask_client, run_sweep, run_tasks
from ..step.builder import controller_from_config
from .metrics import METRICS, _l1_constants, analysis_task, needs
from .parametric import ParametricLoop, smooth_reasons
from .spec import Requirement, TuneSpec, Variable

__all__ = [
    "Evaluation",
    "LawResult",
    "TuneResult",
    "tune_config",
    "tune_front",
    "apply_point",
    "ACTIVE_RTOL",
]

#: A requirement is active at the optimum when its slack is within this fraction of its limit.
ACTIVE_RTOL = 1e-2
#: Two maxima within this fraction of each other make the maximiser not isolated (IPOPT's derivative would jump).
ISOLATED_RTOL = 2e-2


@dataclass
class Evaluation:
    """One point of one law, evaluated."""

    law: str
    point: dict[str, float]
    stage: str
    values: dict[str, float] = field(default_factory=dict)
    stable: bool = False
    error: str | None = None
    feasible: bool = False
    violation: float = math.inf
    worst: str | None = None
    """The requirement violated most (normalised), or None."""
    detail: dict[str, Any] = field(default_factory=dict)
    """The analyses' critical frequencies (for the local stage's derivatives)."""

    def as_dict(self) -> dict[str, Any]:
        return {
            "law": self.law,
            "stage": self.stage,
            "point": dict(self.point),
            "values": {k: _finite(v) for k, v in self.values.items()},
            "stable": self.stable,
            "error": self.error,
            "feasible": self.feasible,
            "violation": _finite(self.violation),
            "worst": self.worst,
        }


def _finite(v):
    return float(v) if v is not None and math.isfinite(v) else None


@dataclass
class LawResult:
    """The outcome for one law."""

    law: str
    best: Evaluation
    met: bool
    method: str
    method_why: str
    status: str
    active: list[str]
    binding: str | None
    start: Evaluation | None = None
    front: list[tuple[float, float]] = field(default_factory=list)
    front_metric: str | None = None

    def range_ends(self, spec: TuneSpec) -> dict[str, str]:
        """The continuous variables whose optimum sits at an end of its ``[vary]`` range (``lo`` or ``hi``, within
        1e-6 of the range on the variable's own scale): the range, not the requirements, stopped the search there."""
        out = {}
        for v in spec.variables:
            x = self.best.point.get(v.label)
            if not v.continuous or x is None or not math.isfinite(x):
                continue
            u = v.to_unit(x)
            if u <= 1e-6 or u >= 1 - 1e-6:
                out[v.label] = "lo" if u <= 1e-6 else "hi"
        return out

    def as_dict(self, spec: TuneSpec) -> dict[str, Any]:
        return {
            "met": self.met,
            "optimum": self.best.as_dict(),
            "at_range_end": self.range_ends(spec),
            "start": self.start.as_dict() if self.start else None,
            "local_method": self.method,
            "local_method_why": self.method_why,
            "local_status": self.status,
            "active_constraints": self.active,
            "binding_constraint": self.binding,
            "front_metric": self.front_metric,
            "front": [[_finite(a), _finite(b)] for a, b in self.front],
        }


@dataclass
class TuneResult:
    """Everything ``l1sym tune`` reports (its JSON: :meth:`as_dict`)."""

    name: str
    spec: TuneSpec
    laws: dict[str, LawResult]
    path: list[Evaluation]
    chosen: str | None
    """The law whose optimum the tuned config carries (the best met one; else the least violating)."""
    given: dict[str, Evaluation]
    """The config's own point per law, as given."""
    info: dict[str, Any]

    def as_dict(self) -> dict[str, Any]:
        s = self.spec
        return {
            "name": self.name,
            "spec": {
                "laws": list(s.laws),
                "break": s.loop_break,
                "vary": [
                    {"name": v.label, "range": None if not v.continuous else [v.lo, v.hi], "choices": v.choices}
                    for v in s.variables
                ],
                "objective": {"metric": s.objective, "sense": s.sense},
                "subject_to": [
                    {"metric": r.metric, "min": r.min, "max": r.max, "holds": r.holds} for r in s.requirements
                ],
                "points": s.points,
                "evaluations": s.evaluations,
                "seed": s.seed,
                "method": s.method,
            },
            "chosen_law": self.chosen,
            "laws": {law: r.as_dict(self.spec) for law, r in self.laws.items()},
            "given": {law: e.as_dict() for law, e in self.given.items()},
            "path": [e.as_dict() for e in self.path],
            "info": self.info,
        }


# -- points ---------------------------------------------------------------------------------------------------


def _point_value(v: Variable, value: float):
    return int(value) if v.key == "filter_order" else float(value)


def apply_point(config, point: dict[str, float], variables) -> Any:
    """``config`` with the tuned values of ``point`` (``label -> value``) in ``[controller]``: ``L_p`` a number times
    I, or its diagonal entries (the rest of the diagonal from the config, off-diagonals zero)."""
    n = (config.plant.A_m if config.plant.A_m is not None else config.plant.A_p).shape[0]
    ctrl: dict[str, Any] = {}
    diag = None
    for v in variables:
        value = point[v.label]
        if v.key == "L_p" and v.index is None:
            ctrl["L_p"] = float(value) * np.eye(n)
        elif v.key == "L_p":
            if diag is None:
                base = config.controller.L_p
                diag = np.diag(base).astype(float).copy() if base is not None else np.zeros(n)
            diag[v.index] = float(value)
        else:
            ctrl[v.key] = _point_value(v, value)
    if diag is not None:
        ctrl["L_p"] = np.diag(diag)
    return config.replace(controller=ctrl)


def _sweep_point(config, point: dict[str, float], variables) -> dict[str, Any]:
    """The point as a sweep design point (``[grid]`` keys; ``L_p`` as the whole diagonal or a number)."""
    out: dict[str, Any] = {}
    diag = any(v.key == "L_p" and v.index is not None for v in variables)
    for v in variables:
        if v.key != "L_p":
            out[v.key] = _point_value(v, point[v.label])
    if diag:
        out["L_p"] = [float(x) for x in np.diag(apply_point(config, point, variables).controller.L_p)]
    elif any(v.key == "L_p" for v in variables):
        out["L_p"] = float(point["L_p"])
    return out


def _given_point(config, variables) -> dict[str, float]:
    c = config.controller
    n = (config.plant.A_m if config.plant.A_m is not None else config.plant.A_p).shape[0]
    out = {}
    for v in variables:
        if v.key == "L_p":
            L = np.zeros((n, n)) if c.L_p is None else np.asarray(c.L_p)
            out[v.label] = float(L[0, 0] if v.index is None else L[v.index, v.index])
        elif v.key == "filter_order":
            out[v.label] = float(c.filter_order if isinstance(c.filter_order, int) else c.filter_order[0])
        else:
            out[v.label] = float(getattr(c, v.key))
    return out


def _in_box(point: dict[str, float], variables) -> bool:
    for v in variables:
        x = point[v.label]
        if v.continuous and not (v.lo <= x <= v.hi):
            return False
        if not v.continuous and x not in v.choices:
            return False
    return True


def _design(spec: TuneSpec) -> list[dict[str, float]]:
    """The global stage's Latin hypercube (scipy.stats.qmc), from the spec's seed."""
    from scipy.stats import qmc  # here: scipy.stats (0.2-0.4 s) only when a tune runs

    U = qmc.LatinHypercube(d=len(spec.variables), seed=spec.seed).random(spec.points)
    return [{v.label: v.from_unit(u[i]) for i, v in enumerate(spec.variables)} for u in U]


# -- evaluation ---------------------------------------------------------------------------------------------


#: Evaluations this process made (``peak_error`` of a point, the analyses of a point), by the point's config
#: content (:func:`l1sym.simulate.run_cache.key`) and what else decides them: a second front over the same
#: points (another limit, another margin) evaluates nothing twice.  Every entry is a deterministic computation's
#: result; the oldest go first beyond :data:`MEMO_ENTRIES`.
_MEMO: dict[tuple, Any] = {}
MEMO_ENTRIES = 20_000


def _memo_key(kind: str, config, law: str, *rest) -> tuple | None:
    k = run_cache.key(config, law)
    return None if k is None else (kind, k, *(repr(r) for r in rest))


def _remember(key: tuple, value: Any) -> None:
    _MEMO[key] = value
    while len(_MEMO) > MEMO_ENTRIES:
        del _MEMO[next(iter(_MEMO))]


def _only(res: dict[str, Any], analyses: list[str]) -> dict[str, Any]:
    """A copy of an analysis result with the values :func:`~l1sym.tune.metrics.analysis_task` gives when asked
    for ``analyses`` only (the same keys in the same order)."""
    values = res["values"]
    order = ["spectral_radius"] + [m for m in analyses if METRICS[m].source == "margins"]
    if "u_a_noise_rms" in analyses:
        order.append("u_a_noise_rms")
    if any(METRICS[m].source == "l1" for m in analyses):
        order += ["l1_norm_margin", "l1_norm_condition"]
    detail = dict(res["detail"])
    if not any(METRICS[m].source == "l1" for m in analyses):
        detail.pop("l1_evidence", None)
    return {**res, "values": {k: values[k] for k in order if k in values}, "detail": detail}


class _Evaluator:
    """Evaluates points (batches through the sweep machinery, or one at a time for the local stage), feasibility
    against the spec's requirements, every evaluation kept in the path."""

    def __init__(self, config, spec: TuneSpec, executor: str, workers, scheduler, progress: bool, log):
        self.config, self.spec = config, spec
        self.executor, self.workers, self.scheduler, self.progress = executor, workers, scheduler, progress
        self.log = log
        self.path: list[Evaluation] = []
        self.cache: dict[tuple, Evaluation] = {}
        self.sources = needs(spec.metrics)
        self.count = 0

    def rejudge(self, spec: TuneSpec) -> None:
        """Judge every evaluation again against another spec's requirements (the same metrics)."""
        self.spec = spec
        for e in self.path:
            self._judge(e)

    def key(self, law: str, point: dict[str, float]) -> tuple:
        return (law, *(round(point[v.label], 12) for v in self.spec.variables))

    def batch(self, law: str, points: list[dict[str, float]], stage: str) -> list[Evaluation]:
        """Evaluate ``points`` for ``law`` together: their simulations in one sweep, their analyses as one set of
        tasks on the sweep's executor."""
        out: list[Evaluation | None] = [None] * len(points)
        todo = []
        for i, p in enumerate(points):
            k = self.key(law, p)
            if k in self.cache:
                out[i] = self.cache[k]
                continue
            e = Evaluation(law, dict(p), stage)
            e.error = self._realisable(law, p)
            if e.error is None:
                todo.append((i, e))
            else:
                self._judge(e)
            out[i] = e
        if todo:
            executor = self.executor if len(todo) > 1 else "serial"  # one point: no pool to start
            if "simulation" in self.sources:
                self._simulations(law, [e for _, e in todo], executor)
            analyses = [m for m in self.spec.metrics if METRICS[m].source != "simulation"]
            results = self._analyses(law, [e for _, e in todo], analyses, executor)
            for (_, e), res in zip(todo, results):
                e.values.update(res["values"])
                e.stable = res["stable"]
                e.error = res["error"]
                e.detail = res["detail"]
                self._judge(e)
        done = [e for e in out if e is not None]
        assert len(done) == len(points)  # each point came from the cache or was made above
        for e in done:
            k = self.key(law, e.point)
            if k not in self.cache:
                self.cache[k] = e
                self.path.append(e)
                self.count += 1
        return done

    def _simulations(self, law: str, todo: list[Evaluation], executor: str) -> None:
        """``peak_error`` of each evaluation: from :data:`_MEMO` where this process simulated the point before
        (another front, another limit's spec), the rest in one sweep."""
        keys = [_memo_key("peak_error", apply_point(self.config, e.point, self.spec.variables), law) for e in todo]
        miss = [(e, k) for e, k in zip(todo, keys) if k is None or k not in _MEMO]
        if miss:
            sweep = SweepSpec(
                laws=(law,), points=tuple(_sweep_point(self.config, e.point, self.spec.variables) for e, _ in miss)
            )
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                res = run_sweep(
                    self.config,
                    sweep,
                    executor=executor if len(miss) > 1 else "serial",
                    workers=self.workers,
                    scheduler=self.scheduler,
                    progress=self.progress and len(miss) > 1,
                )
            for run in res.runs:
                e, k = miss[run["point"]]
                value = math.inf if run["diverged"] else float(run["peak_deviation"])
                if k is not None:
                    _remember(k, value)
                e.values["peak_error"] = value
        for e, k in zip(todo, keys):
            if "peak_error" not in e.values:
                assert k is not None  # a point without a key is always simulated (a miss)
                e.values["peak_error"] = _MEMO[k]

    def _analyses(self, law: str, todo: list[Evaluation], analyses: list[str], executor: str) -> list[dict[str, Any]]:
        """:func:`~l1sym.tune.metrics.analysis_task`'s result for each evaluation: from :data:`_MEMO` where this
        process analysed the point before, the rest as one set of tasks on the sweep's executor.  A task computes
        every margin when it computes one (one ``margins`` call gives them all), so a front of another margin at the
        same points finds them; each result keeps only the metrics asked for, in the order asked."""
        wanted = list(analyses)
        if any(METRICS[m].source == "margins" for m in wanted):
            wanted += [m for m, d in METRICS.items() if d.source == "margins" and m not in wanted]
        keys = [
            _memo_key(
                "analyses",
                apply_point(self.config, e.point, self.spec.variables),
                law,
                self.spec.loop_break,
                self.spec.sensor_noise,
                tuple(sorted(wanted)),
            )
            for e in todo
        ]
        miss = [j for j, k in enumerate(keys) if k is None or k not in _MEMO]
        tasks = [
            {
                "config": apply_point(self.config, todo[j].point, self.spec.variables),
                "law": law,
                "metrics": wanted,
                "loop_break": self.spec.loop_break,
                "sensor_noise": self.spec.sensor_noise,
                "index": i,
            }
            for i, j in enumerate(miss)
        ]
        results = run_tasks(
            tasks,
            analysis_task,
            executor=executor if len(tasks) > 1 else "serial",
            workers=self.workers,
            scheduler=self.scheduler,
            progress=self.progress and len(tasks) > 1,
            desc=f"tune {law}: analyses",
        )
        full: list[dict[str, Any] | None] = [None] * len(todo)
        for j, res in zip(miss, results):
            full[j] = res
            kept = keys[j]
            if kept is not None:
                _remember(kept, res)
        for j, k in enumerate(keys):
            if full[j] is None:
                assert k is not None  # a point without a key is always analysed (a miss)
                full[j] = _MEMO[k]
        return [_only(res, analyses) for res in full if res is not None]

    def _realisable(self, law: str, point) -> str | None:
        """Why the point has no controller (None: it has one)."""
        cfg = apply_point(self.config, point, self.spec.variables)
        if sample_count(cfg.simulation.t_final, cfg.controller.Ts) < 2:
            return f"controller.Ts = {cfg.controller.Ts:g} s is longer than the run (simulation.t_final)"
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                controller_from_config(cfg, law)
        except L1symError as exc:
            return " ".join(str(exc).split())[:300]
        return None

    def _judge(self, e: Evaluation) -> None:
        """Feasibility and the normalised violation of every requirement (internal stability always required)."""
        if e.error is not None:
            e.feasible, e.violation, e.worst = False, math.inf, "realisable"
            return
        total, worst, worst_v = 0.0, None, 0.0
        if not e.stable:
            total, worst, worst_v = 1e3, "internally_stable", 1e3
        for r in self.spec.requirements:
            v = r.violation(e.values.get(r.metric, math.nan))
            total += v
            if v > worst_v:
                worst, worst_v = r.metric, v
        obj = e.values.get(self.spec.objective, math.nan)
        if not math.isfinite(obj) and not (self.spec.sense == "max" and obj == math.inf):
            total += 1e3
            worst = worst or self.spec.objective
        e.violation = total
        e.worst = worst
        e.feasible = total == 0.0


def _slack(r: Requirement, v: float) -> float:
    """The normalised distance to the nearer limit (negative: violated)."""
    if r.holds is not None:
        return math.inf if v == 1.0 else -1.0
    out = math.inf
    if r.min is not None:
        out = min(out, (v - r.min) / max(abs(r.min), 1e-12))
    if r.max is not None:
        out = min(out, (r.max - v) / max(abs(r.max), 1e-12))
    return out


def _better(a: Evaluation, b: Evaluation | None, spec: TuneSpec) -> bool:
    """``a`` better than ``b``: feasible before infeasible, then the objective, then the violation."""
    if b is None:
        return True
    if a.feasible != b.feasible:
        return a.feasible
    if a.feasible:
        oa, ob = a.values.get(spec.objective, math.nan), b.values.get(spec.objective, math.nan)
        return oa < ob if spec.sense == "min" else oa > ob
    return a.violation < b.violation


def _best(evals: list[Evaluation], spec: TuneSpec) -> Evaluation:
    best: Evaluation | None = None
    for e in evals:
        if _better(e, best, spec):
            best = e
    assert best is not None, "no evaluation to choose from"  # every caller passes at least its start
    return best


# -- the local stage --------------------------------------------------------------------------------------------


class _Local:
    """The local problem over the continuous variables in the unit cube ``y``: the objective and the requirements
    (and internal stability) as ``g(y) >= 0``, normalised at the start."""

    def __init__(self, ev: _Evaluator, law: str, start: Evaluation):
        self.ev, self.law, self.start = ev, law, start
        spec = ev.spec
        self.cont = [v for v in spec.variables if v.continuous]
        self.fixed = {v.label: start.point[v.label] for v in spec.variables if not v.continuous}
        obj = start.values.get(spec.objective, math.nan)
        self.obj_scale = abs(obj) if math.isfinite(obj) and obj != 0 else 1.0
        self.sign = 1.0 if spec.sense == "min" else -1.0
        self.reqs = list(spec.requirements)
        self.n_g = len(self.reqs) + 1
        self.status = ""

    def point(self, y) -> dict[str, float]:
        p = dict(self.fixed)
        for v, u in zip(self.cont, y):
            p[v.label] = v.from_unit(u)
        return p

    def evaluate(self, y) -> Evaluation:
        return self.ev.batch(self.law, [self.point(y)], "local")[0]

    def values(self, e: Evaluation) -> tuple[float, np.ndarray]:
        """``f`` (normalised, to minimise) and ``g`` (>= 0 where met) of an evaluation; undefined values as a
        violation the solver backs away from."""
        spec = self.ev.spec
        obj = e.values.get(spec.objective, math.nan) if e.error is None else math.nan
        # an undefined objective (no loop, a diverged run) as a bad value the solver backs away from: ten times the
        # start's (the objective is normalised by it)
        f = self.sign * obj / self.obj_scale if math.isfinite(obj) else 10.0
        g = [(1.0 - 1e-9 - e.values.get("spectral_radius", 2.0)) / 1e-2 if e.error is None else -10.0]
        for r in self.reqs:
            v = e.values.get(r.metric, math.nan) if e.error is None else math.nan
            s = _slack(r, v) if v is not None and not math.isnan(v) else -10.0
            g.append(max(min(s, 10.0), -10.0))
        return f, np.array(g)


def _isolated(values: np.ndarray) -> bool:
    """The largest entry has no rival: every other local maximum is below ``1 - ISOLATED_RTOL`` of it."""
    v = np.asarray(values, dtype=float)
    if v.size < 3:
        return True
    peak = float(np.max(v))
    inner = (v[1:-1] >= v[:-2]) & (v[1:-1] >= v[2:])
    maxima = np.sort(np.r_[v[0], v[1:-1][inner], v[-1]])[::-1]
    return maxima.size < 2 or maxima[1] < (1.0 - ISOLATED_RTOL) * peak


def _gradients_at(P, theta, e: Evaluation, spec: TuneSpec) -> tuple[dict[str, np.ndarray], list[str]]:
    """The gradient in theta of every metric of the problem at ``e`` (the parametric loop's), and why any cannot
    be had (a maximiser that is not isolated, a value the graph does not reproduce)."""
    grads, why = {}, []
    detail = e.detail
    for k in set(spec.metrics) | {"spectral_radius"}:
        if k == "peak_error":
            val, g, _ = P.peak_error(theta)
        elif k == "spectral_radius":
            val, g = P.spectral_radius(theta)
        elif k == "u_a_noise_rms":
            val, g = P.noise_rms(theta)
        elif k == "disk_margin":
            w = detail.get("disk_margin_rad_s")
            if w is None or detail.get("channels"):
                why.append("disk_margin: no single critical frequency (unbounded, or a multi-loop margin)")
                continue
            val, g = P.disk_margin(theta, w)
        elif k == "gain_margin_db":
            w = detail.get("gain_margin_rad_s")
            if w is None or detail.get("channels") or not math.isfinite(e.values.get(k, math.inf)):
                why.append("gain_margin_db: no finite phase crossover to differentiate at")
                continue
            val, g = P.gain_margin_db(theta, w)
        else:
            continue
        ref = e.values.get(k)
        if ref is not None and math.isfinite(ref) and abs(val - ref) > 1e-6 * max(1.0, abs(ref)):
            why.append(f"{k}: the graph gives {val:.9g}, the command {ref:.9g} (the maximiser moved)")
            continue
        grads[k] = np.asarray(g, dtype=float)
    return grads, why


def _ipopt(local: _Local, P, max_evals: int) -> Evaluation:
    """IPOPT (``casadi.nlpsol``) on the local problem: the values from the ordinary commands at each iterate, the
    derivatives through the parametric loop's graph at the iterate's maximisers (chain rule through the unit cube's
    log scales)."""
    spec = local.ev.spec
    d = len(local.cont)
    cache: dict[tuple, tuple[Evaluation, float, np.ndarray, np.ndarray | None]] = {}

    def at(y):
        key = tuple(np.round(np.asarray(y, dtype=float), 14))
        if key in cache:
            return cache[key]
        e = local.evaluate(y)
        f, g = local.values(e)
        jac = None
        if e.error is None:
            theta = np.array([v.from_unit(u) for v, u in zip(local.cont, y)])
            ends = [v.ends() for v in local.cont]
            dtheta = np.array([
                v.from_unit(u) * (math.log(hi) - math.log(lo)) if v.log else (hi - lo)
                for v, u, (lo, hi) in zip(local.cont, y, ends)
            ])  # fmt: skip
            grads, _ = _gradients_at(P, theta, e, spec)
            jac = np.zeros((1 + local.n_g, d))
            if spec.objective in grads:
                jac[0] = local.sign * grads[spec.objective] * dtheta / local.obj_scale
            if "spectral_radius" in grads:
                jac[1] = -grads["spectral_radius"] * dtheta / 1e-2
            for i, r in enumerate(local.reqs):
                if r.metric in grads and -10.0 < g[1 + i] < 10.0:
                    v = e.values[r.metric]
                    lo = r.min is not None and (r.max is None or (v - r.min) <= (r.max - v))
                    limit = r.min if lo else r.max
                    assert limit is not None  # a metric's requirement has a min or a max (the spec's parser)
                    scale = max(abs(limit), 1e-12)
                    jac[2 + i] = (1.0 if lo else -1.0) * grads[r.metric] * dtheta / scale
        cache[key] = (e, f, g, jac)
        return cache[key]

    class _F(ca.Callback):
        def __init__(self):
            ca.Callback.__init__(self)
            self.construct("tune_values", {"enable_fd": False})

        def get_n_in(self):
            return 1

        def get_n_out(self):
            return 1

        def get_sparsity_in(self, i):
            return ca.Sparsity.dense(d, 1)

        def get_sparsity_out(self, i):
            return ca.Sparsity.dense(1 + local.n_g, 1)

        def eval(self, arg):
            _, f, g, _ = at(np.array(arg[0]).reshape(-1))
            return [ca.DM(np.r_[f, g])]

        def has_jacobian(self):
            return True

        def get_jacobian(self, name, inames, onames, opts):
            class _J(ca.Callback):
                def __init__(self):
                    ca.Callback.__init__(self)
                    self.construct(name, opts)

                def get_n_in(self):
                    return 2

                def get_n_out(self):
                    return 1

                def get_sparsity_in(self, i):
                    return ca.Sparsity.dense(d, 1) if i == 0 else ca.Sparsity.dense(1 + local.n_g, 1)

                def get_sparsity_out(self, i):
                    return ca.Sparsity.dense(1 + local.n_g, d)

                def eval(self, arg):
                    _, _, _, jac = at(np.array(arg[0]).reshape(-1))
                    return [ca.DM(jac if jac is not None else np.zeros((1 + local.n_g, d)))]

            self._jac = _J()
            return self._jac

    F = _F()
    y = ca.MX.sym("y", d)
    out = F(y)
    # casadi's stubs type nlpsol's problem as SX expressions; it takes MX ones too (as built here)
    nlp: dict[str, Any] = {"x": y, "f": out[0], "g": out[1:]}
    opts: dict[str, Any] = {
        "ipopt.hessian_approximation": "limited-memory",
        "ipopt.max_iter": max(1, max_evals),
        "ipopt.tol": 1e-6,
        "ipopt.acceptable_tol": 1e-4,
        "ipopt.print_level": 0,
        "ipopt.sb": "yes",
        "print_time": False,
    }
    solver = ca.nlpsol("tune", "ipopt", nlp, opts)
    y0 = np.array([v.to_unit(local.start.point[v.label]) for v in local.cont])
    solver(x0=y0, lbx=0.0, ubx=1.0, lbg=0.0, ubg=np.inf)
    local.status = f"ipopt: {solver.stats().get('return_status')} after {solver.stats().get('iter_count')} iterations"
    return _best([c[0] for c in cache.values()] + [local.start], spec)  # the best point IPOPT evaluated


def _derivative_free(local: _Local, max_evals: int) -> Evaluation:
    """SciPy's COBYQA (a derivative-free trust-region method with linear models of the constraints) on the same
    values, in the unit cube."""
    from scipy.optimize import Bounds, NonlinearConstraint, minimize  # here: scipy.optimize only in a local stage

    spec = local.ev.spec
    seen: list[Evaluation] = []

    def fg(y):
        e = local.evaluate(np.clip(y, 0.0, 1.0))
        seen.append(e)
        return local.values(e)

    def objective(y: np.ndarray) -> float:
        return fg(y)[0]

    def constraints(y: np.ndarray) -> np.ndarray:
        return fg(y)[1]

    y0 = np.array([v.to_unit(local.start.point[v.label]) for v in local.cont])
    if max_evals > 0 and len(y0):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = minimize(
                objective,
                y0,
                method="COBYQA",
                bounds=Bounds(np.zeros(len(y0)), np.ones(len(y0))),
                constraints=[NonlinearConstraint(constraints, 0.0, np.inf)],
                options={"maxfev": max_evals, "initial_tr_radius": 0.15, "final_tr_radius": 1e-4},
            )
        local.status = f"cobyqa: {' '.join(str(res.message).split())} ({res.nfev} evaluations)"
    else:
        local.status = "no local stage (search.evaluations = 0 or no continuous variable)"
    return _best(seen + [local.start], spec)


def _brief(why: str, limit: int = 160) -> str:
    """``why`` for the progress line: whole if short, else cut at a word with ``...`` (the summary has it all)."""
    if len(why) <= limit:
        return why
    cut = why.rfind(" ", 0, limit)
    return why[: cut if cut > 0 else limit].rstrip(" ;:,") + " ... (in full in the summary)"


def _method(local: _Local, config, spec: TuneSpec, law: str) -> tuple[str, str, Any]:
    """``(method, why, parametric loop or None)`` for the local stage of ``law`` from its start."""
    if spec.method == "derivative-free":
        return "cobyqa", "search.method = 'derivative-free'", None
    if not local.cont:
        return "none", "no continuous variable to refine (only lists)", None
    why = smooth_reasons(local.ev.config, law, spec.variables, spec.metrics, spec.loop_break)
    if local.start.error is not None:
        why.append(f"the start point has no loop ({local.start.error})")
    P = None
    if not why:
        cfg = apply_point(config, local.start.point, spec.variables)
        P = ParametricLoop(cfg, law, local.cont, sensor_noise=spec.sensor_noise)
        theta = np.array([local.start.point[v.label] for v in local.cont])
        _, miss = _gradients_at(P, theta, local.start, spec)
        why += miss
        if "peak_error" in spec.metrics and not why:
            why += _peak_isolation(P, theta)
        if "disk_margin" in spec.metrics and not why:
            why += _disk_isolation(P, theta, cfg.controller.Ts)
        gains = local.start.detail.get("phase_crossover_gains") or []
        if "gain_margin_db" in spec.metrics and len(gains) > 1 and gains[1] < (1.0 + ISOLATED_RTOL) * gains[0]:
            why.append("gain_margin_db: two phase crossovers with gains within 2 % (the critical one may switch)")
    if why:
        if spec.method == "ipopt":
            raise ConfigError("search.method = 'ipopt' but the problem is not smooth here: " + "; ".join(why))
        return "cobyqa", "not smooth: " + "; ".join(why), None
    return (
        "ipopt",
        "smooth: every metric is an expression of the loop's graph (exact ZOH, the law's filters, the dominant pole, "
        "S(e^jwTs) at its critical frequency) with an isolated maximiser at the start",
        P,
    )


def _disk_isolation(P, theta, Ts: float) -> list[str]:
    """Is the peak of ``|1/(1 + L) - 1/2|`` over the unit circle (the disk margin's critical frequency) isolated at
    ``theta``?  The loop's response on 2,000 log-spaced frequencies up to ``pi / Ts``."""
    F = P._response()
    th = np.asarray(theta, dtype=float)
    dev = []
    for w in np.geomspace(1e-3 * math.pi / Ts, math.pi / Ts, 2000):
        re, im, _ = F(w, th)
        dev.append(abs(1.0 / (1.0 + complex(float(re), float(im))) - 0.5))
    if not _isolated(np.array(dev)):
        return ["disk_margin: two peaks of |S - 1/2| within 2 % of each other (the critical frequency may switch)"]
    return []


def _peak_isolation(P, theta) -> list[str]:
    """Is the worst sample of ``|y - y_M|`` an isolated peak at ``theta``?"""
    th = np.asarray(theta, dtype=float)
    Ts = P.value(th, "Ts")
    k = sample_count(P.config.simulation.t_final, Ts)
    r = reference_samples(P.config.reference, np.arange(k) * Ts, P.m)
    out = [np.asarray(v, dtype=float) for v in P._run_matrices()(th)]
    A, B, c, C = out[:4]
    w, E = P._w0.copy(), np.empty((k, C.shape[0]))
    for i in range(k):
        E[i] = C @ w
        w = A @ w + B @ r[i] + c.reshape(-1)
    if not _isolated(np.max(np.abs(E), axis=1)):
        return ["peak_error: two peaks of |y - y_M| within 2 % of each other (the worst sample may switch)"]
    return []


# -- the whole search -------------------------------------------------------------------------------------------


def tune_config(
    config,
    spec: TuneSpec,
    *,
    executor: str = "process",
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool = True,
    log=None,
) -> TuneResult:
    """Tune ``config`` to ``spec`` (see the module docstring).

    Parameters
    ----------
    config : Config
    spec : TuneSpec
    executor, workers, scheduler
        As for :func:`l1sym.simulate.sweep.run_sweep` (the global stage's batch).
    progress : bool
        Progress bars on stderr.
    log : callable, optional
        Called with one line per stage.

    Returns
    -------
    TuneResult

    Raises
    ------
    ConfigError
        A spec that cannot be evaluated for this config (the L1-norm condition without Lipschitz constants, a
        scheduled design, ``search.method = 'ipopt'`` on a problem that is not smooth).
    """
    require_config(config, "tune_config")
    log = log or (lambda line: None)
    _check(config, spec)
    client = _client(executor, scheduler, workers)
    try:
        return _tune(config, spec, executor, workers, client[0] if client else None, progress, log)
    finally:
        if client is not None and client[1]:
            client[0].close()


def _client(executor: str, scheduler, workers=None):
    """The Dask client of the whole search (one connection for every batch; checked before any work, as are the
    executor and the worker count)."""
    check_choice(executor, "executor", EXECUTORS, parameter=True)
    if workers is not None:
        as_count(workers, "workers", 1, 4096, parameter=True)
    return dask_client(scheduler) if executor == "dask" else None


def _tune(config, spec: TuneSpec, executor, workers, scheduler, progress, log) -> TuneResult:
    start_time = time.perf_counter()
    ev = _Evaluator(config, spec, executor, workers, scheduler, progress, log)
    design = _design(spec)
    given_point = _given_point(config, spec.variables)
    laws: dict[str, LawResult] = {}
    given: dict[str, Evaluation] = {}
    for law in spec.laws:
        log(f"tune {law}: global stage, {len(design)} points (+ the config's own)")
        evals = ev.batch(law, design, "global")
        given[law] = ev.batch(law, [given_point], "given")[0]
        pool = evals + ([given[law]] if _in_box(given_point, spec.variables) else [])
        start = _best(pool, spec)
        local = _Local(ev, law, start)
        method, why, P = _method(local, config, spec, law)
        log(f"tune {law}: local stage by {method} ({_brief(why)})")
        if method == "ipopt":
            best = _ipopt(local, P, spec.evaluations)
        elif method == "cobyqa":
            best = _derivative_free(local, spec.evaluations)
        else:
            best, local.status = start, "no local stage"
        best = _best([e for e in ev.path if e.law == law and _in_box(e.point, spec.variables)] + [best], spec)
        final = _final(ev, law, best)
        laws[law] = _law_result(spec, law, final, start, method, why, local.status, ev)
    chosen = _choose(laws, spec)
    info = {"evaluations": ev.count, "wall_s": time.perf_counter() - start_time, "executor": executor}
    return TuneResult(config.name, spec, laws, ev.path, chosen, given, info)


def tune_front(
    config,
    spec: TuneSpec,
    metric: str,
    limits,
    *,
    executor: str = "process",
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool = True,
    log=None,
) -> dict[str, list[tuple[float, LawResult]]]:
    """The optimum of each law at each limit ``X`` of one requirement -- ``metric >= X`` for a metric that is better
    larger (a margin), ``<= X`` for one better smaller --, the spec's other requirements kept: the front of the
    objective against ``metric``.  One global stage per law serves every limit, and every evaluation is shared
    between the limits' local stages (the same point is never evaluated twice).

    Returns
    -------
    dict
        law -> ``[(X, LawResult), ...]`` in the order of ``limits``.
    """
    require_config(config, "tune_front")
    check_choice(metric, "metric", [k for k, m in METRICS.items() if not m.condition])
    limits = [as_number(x, f"limits[{i}]") for i, x in enumerate(limits)]
    log = log or (lambda line: None)
    others = [r for r in spec.requirements if r.metric != metric]
    larger = METRICS[metric].better == "max"

    def at(x):
        req = Requirement(metric=metric, min=x if larger else None, max=None if larger else x)
        return dataclasses.replace(spec, requirements=tuple(others) + (req,))

    _check(config, at(limits[0]))
    client = _client(executor, scheduler, workers)
    try:
        return _front_laws(
            config, spec, metric, limits, at, executor, workers, client[0] if client else None, progress, log
        )
    finally:
        if client is not None and client[1]:
            client[0].close()


def front_in_child(config, spec: TuneSpec, metric: str, limits, conn) -> None:
    """:func:`tune_front` (``executor="process"``, no progress, warnings silenced) in a process of its own, spawned by
    a caller that computes another front meanwhile (``analysis/tuning.py``); sends ``("ok", (front, seconds))``
    or ``("error", exception)`` through ``conn``.  SIGINT is left to the parent, the process dies with it, one BLAS
    thread (the sweep workers' start-up)."""
    _worker_start(os.getppid())
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            start = time.perf_counter()
            out = tune_front(config, spec, metric, limits, executor="process", progress=False)
        conn.send(("ok", (out, time.perf_counter() - start)))
    except BaseException as exc:  # noqa: BLE001  # the parent raises it
        try:
            conn.send(("error", exc))
        except Exception:  # noqa: BLE001  # one that does not pickle: its type and text
            conn.send(("error", RuntimeError(f"{type(exc).__name__}: {exc}")))
    finally:
        conn.close()


def _front_laws(config, spec, metric, limits, at, executor, workers, scheduler, progress, log):
    ev = _Evaluator(config, at(limits[0]), executor, workers, scheduler, progress, log)
    design = _design(spec)
    out: dict[str, list[tuple[float, LawResult]]] = {}
    for law in spec.laws:
        log(f"tune {law}: global stage, {len(design)} points")
        ev.batch(law, design, "global")
        out[law] = []
        for x in limits:
            ev.rejudge(at(x))
            pool = [e for e in ev.path if e.law == law and _in_box(e.point, spec.variables)]
            start = _best(pool, ev.spec)
            local = _Local(ev, law, start)
            method, why, P = _method(local, config, ev.spec, law)
            log(f"tune {law}: {metric} limit {x:g}, local stage by {method}")
            best = (
                _ipopt(local, P, spec.evaluations)
                if method == "ipopt"
                else (_derivative_free(local, spec.evaluations) if method == "cobyqa" else start)
            )
            best = _best([e for e in ev.path if e.law == law and _in_box(e.point, spec.variables)] + [best], ev.spec)
            out[law].append((x, _law_result(ev.spec, law, best, start, method, why, local.status, ev)))
    return out


def _check(config, spec: TuneSpec) -> None:
    """Refuse up front what cannot be evaluated at any point."""
    if config.schedule is not None:
        raise ConfigError(
            "l1sym tune needs an LTI design: a [schedule] is tuned at one frozen point (schedule.frozen_config)"
        )
    if spec.loop_break == "actuator" and config.plant.A_p is None:
        raise ConfigError("break = 'actuator' needs [plant] as A_p with baseline_poles (the baseline's command)")
    if spec.loop_break == "actuator" and config.controller.baseline == "continuous":
        bad = [k for k in spec.metrics if k in ("phase_margin_deg", "disk_margin")]
        if bad:
            raise ConfigError(
                f"{', '.join(bad)} at break = 'actuator' of a continuous baseline: the loop broken at a continuous "
                "point of the sampled-data loop has no frequency response, so no phase or disk margin (gain and "
                "delay margins are defined there)"
            )
    if "l1_norm_condition" in spec.metrics:
        if _l1_constants(config, true_plant_from_config(config)) is None:
            raise ConfigError(
                "subject_to.l1_norm_condition needs the Lipschitz constants of f: give check.lipschitz, or "
                "check.state_box (Assumption 2 estimates them there)"
            )


def _final(ev: _Evaluator, law: str, best: Evaluation) -> Evaluation:
    """The best point evaluated again by the ordinary path (a fresh evaluation, not the cache)."""
    key = ev.key(law, best.point)
    ev.cache.pop(key, None)
    return ev.batch(law, [best.point], "final")[0]


def _law_result(spec, law, final, start, method, why, status, ev: _Evaluator) -> LawResult:
    active, binding = [], None
    if final.feasible:
        slacks = {r.metric: _slack(r, final.values.get(r.metric, math.nan)) for r in spec.requirements}
        active = [k for k, s in slacks.items() if s <= ACTIVE_RTOL]
        binding = min(slacks, key=lambda k: slacks[k]) if slacks else None
    else:
        binding = final.worst
    front_metric = binding if binding in METRICS and not METRICS[binding].condition else None
    if front_metric is None:
        front_metric = next((r.metric for r in spec.requirements if r.holds is None), None)
    front = _front(ev, law, spec, front_metric) if front_metric else []
    return LawResult(law, final, final.feasible, method, why, status, active, binding, start, front, front_metric)


def _front(ev: _Evaluator, law: str, spec: TuneSpec, metric: str) -> list[tuple[float, float]]:
    """The trade-off front of ``law``: the points that meet every requirement but ``metric``'s, the non-dominated
    ones in (``metric`` larger / smaller as it is better, objective better)."""
    pts = []
    for e in ev.path:
        if e.law != law or e.error is not None or not e.stable:
            continue
        if any(r.violation(e.values.get(r.metric, math.nan)) > 0 for r in spec.requirements if r.metric != metric):
            continue
        x, y = e.values.get(metric, math.nan), e.values.get(spec.objective, math.nan)
        if math.isfinite(x) and math.isfinite(y):
            pts.append((x, y))
    sx = 1.0 if METRICS[metric].better == "max" else -1.0
    sy = 1.0 if spec.sense == "min" else -1.0
    pts.sort(key=lambda p: -sx * p[0])
    front, best_y = [], math.inf
    for x, y in pts:
        if sy * y < best_y:
            front.append((x, y))
            best_y = sy * y
    return front


def _choose(laws: dict[str, LawResult], spec: TuneSpec) -> str | None:
    best = None
    for law, r in laws.items():
        if best is None or _better(r.best, laws[best].best, spec):
            best = law
    return best
