"""What a tune spec can optimise or require: one registry, each metric with the command that reproduces it.

============================ ======== ==========================================================================
metric                       better   what it is, and where the ordinary commands report it
============================ ======== ==========================================================================
``peak_error``               smaller  peak ``|y - y_M|`` of the config's own scenario (its uncertainty, reference),
                                      ``y_M`` the desired response (Eq. 2): ``simulate`` ``metrics.peak_deviation``
``delay_margin_s``           larger   ``margins`` ``laws.<law>.delay_margin_s`` (the worst channel for m > 1)
``gain_margin_db``           larger   ``margins`` ``gain_margin_db`` (the upper one; the worst channel)
``phase_margin_deg``         larger   ``margins`` ``phase_margin_deg`` (the worst channel)
``disk_margin``              larger   ``margins`` ``disk_margin.alpha`` (the multi-loop one for m > 1)
``u_a_noise_rms``            smaller  steady-state RMS of ``u_a`` (worst channel) when each measured state carries
                                      white noise of ``search.sensor_noise`` per sample: the discrete Lyapunov
                                      equation of the linearised closed loop (``l1sym.tune.metrics.noise_rms``)
``l1_norm_margin``           larger   ``check`` ``laws.<law>.l1_condition.K_max``: the largest common Lipschitz
                                      bound the L1-norm condition tolerates
``l1_norm_condition``        (holds)  ``check`` ``laws.<law>.l1_condition.holds`` with the config's constants
``spectral_radius``          smaller  ``check`` ``laws.<law>.spectral_radius`` (every point must be below 1)
============================ ======== ==========================================================================

A margin of a stable loop that ``margins`` reports as ``null`` is unbounded (``inf`` here); a point whose loop is
not internally stable has no margins and is infeasible.
"""

from __future__ import annotations

import math
import warnings
from typing import Any

import numpy as np

from ..analysis.assumptions import assumption_2
from ..analysis.check import l1_condition
from ..analysis.linearize import linearize_config
from ..analysis.margins import margins_config
from ..choices import METRICS, Metric
from ..design.build import design_from_config
from ..errors import L1symError
from ..plant.true_plant import true_plant_from_config
from ..step.builder import controller_from_config
from ..threads import single_blas
from ..tolerances import UNIT_CIRCLE_TOL

__all__ = ["Metric", "METRICS", "objective_names", "margin_value", "noise_rms", "analysis_task", "needs"]


def objective_names() -> tuple[str, ...]:
    """The metrics an objective may name (every metric but the conditions)."""
    return tuple(k for k, m in METRICS.items() if not m.condition)


def needs(metrics) -> set[str]:
    """The sources the metrics need."""
    return {METRICS[k].source for k in metrics}


#: The ``margins`` key that says why a margin is not defined at a break (then ``null`` is not "unbounded").
_UNDEFINED = {"disk_margin": "disk_margin_reason", "phase_margin_deg": "phase_margin_reason"}


def margin_value(entry: dict[str, Any], metric: str) -> float:
    """A margin of one law's ``margins`` entry: the worst channel's for m > 1 (the multi-loop disk margin), ``inf``
    where a stable loop's margin is unbounded (``null``), ``nan`` where the loop is not internally stable or the
    margin is not defined at the break (``phase_margin_reason`` / ``disk_margin_reason``)."""
    if not entry.get("internally_stable"):
        return float("nan")
    reason = _UNDEFINED.get(metric)
    if reason and (reason in entry or any(reason in c for c in entry.get("channels") or [])):
        return float("nan")  # not defined at this break (a continuous point of the sampled-data loop), not unbounded
    if metric == "disk_margin":
        disk = entry.get("disk_margin") or {}
        return float("inf") if disk.get("alpha") is None else float(disk["alpha"])
    rows = entry["channels"] if entry.get("channels") else [entry]
    vals = [float("inf") if c.get(metric) is None else float(c[metric]) for c in rows]
    return min(vals)


def noise_rms(loops, sigma) -> float:
    """Steady-state RMS of ``u_a`` (the worst channel) with white noise of standard deviation ``sigma`` (per state)
    on every sample of the controller's measured ``x``.

    The closed loop ``z+ = A z + B v``, ``u_a = C z + D v`` (:class:`~l1sym.analysis.linearize.LinearLoops`' state:
    the plant with its delay line, then the controller) has ``E[u_a u_a'] = C P C' + D D'`` with
    ``P = A P A' + B B'`` (the discrete Lyapunov equation); ``inf`` when the loop is not stable.
    """
    import scipy.linalg  # here: 0.25-0.6 s to import, paid only where it computes

    A, B, C, D = noise_matrices(loops, sigma)
    if np.max(np.abs(np.linalg.eigvals(A))) >= 1.0:
        return float("inf")
    P = scipy.linalg.solve_discrete_lyapunov(A, B @ B.T)
    S = C @ P @ C.T + D @ D.T
    return float(math.sqrt(max(0.0, float(np.max(np.diag(S))))))


def noise_matrices(loops, sigma):
    """``(A, B, C, D)`` from the measurement noise ``v`` (n, scaled by ``sigma``) to ``u_a`` (see :func:`noise_rms`)."""
    K, P = loops.controller, loops.plant
    n = loops.n
    S = np.diag(np.broadcast_to(np.asarray(sigma, dtype=float), (n,)))
    _, D_vx, _ = K.input_rows
    B = np.vstack([P.B_u @ D_vx @ S, K.B_x @ S])
    C = np.hstack([K.D_ux @ P.C_x, K.C_u])
    return loops.A_cl, B, C, K.D_ux @ S


def _l1_constants(config, plant):
    """The Lipschitz constants ``check`` uses for the L1-norm condition (``check.lipschitz``, else Assumption 2's)."""
    chk = config.check
    if chk.lipschitz is not None:
        return chk.lipschitz
    a2 = assumption_2(plant.uncertainty.f1, plant.uncertainty.f2, chk.state_box, config.simulation.t_final)
    return tuple(a2.data["K"]) if a2.holds else None


def analysis_task(task: dict[str, Any]) -> dict[str, Any]:
    """The analysis metrics of one point and law (a top-level function: it runs in any sweep worker).

    ``task``: ``config`` (the point applied), ``law``, ``metrics`` (names), ``loop_break``, ``sensor_noise``,
    ``index``.  Returns ``index``, ``values`` (metric -> float; ``nan`` where the loop is not stable), ``stable``,
    ``error`` (why the point has no loop: not realisable, no equilibrium, ...), ``detail`` (the margins entry's
    critical frequencies, for the local refinement).
    """
    out: dict[str, Any] = {"index": task["index"], "values": {}, "stable": False, "error": None, "detail": {}}
    with single_blas(), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            _analyse(task, out)
        except L1symError as exc:
            out["error"] = " ".join(str(exc).split())[:300]
    return out


def _analyse(task: dict[str, Any], out: dict[str, Any]) -> None:
    config, law, wanted = task["config"], task["law"], task["metrics"]
    loops = linearize_config(config, law)
    rho = loops.spectral_radius()
    out["stable"] = bool(rho < 1.0 - UNIT_CIRCLE_TOL)
    out["values"]["spectral_radius"] = rho
    if any(METRICS[k].source == "margins" for k in wanted):
        entry = margins_config(config, [law], loop_break=task["loop_break"]).to_dict()["laws"][law]
        for k in wanted:
            if METRICS[k].source == "margins":
                out["values"][k] = margin_value(entry, k)
        disk = entry.get("disk_margin") or {}
        out["detail"] = {
            "gain_margin_rad_s": entry.get("gain_margin_rad_s"),
            "phase_crossover_gains": sorted(
                abs(c["gain"]) for c in entry.get("phase_crossovers") or [] if c.get("gain") and c["gain"] > 1.0
            ),
            "disk_margin_rad_s": disk.get("rad_s"),
            "channels": len(entry.get("channels") or []),
        }
    if "u_a_noise_rms" in wanted:
        out["values"]["u_a_noise_rms"] = noise_rms(loops, task.get("sensor_noise", 1.0)) if out["stable"] else math.nan
    if any(METRICS[k].source == "l1" for k in wanted):
        design = design_from_config(config)
        controller = controller_from_config(config, law, design=design)
        K = _l1_constants(config, true_plant_from_config(config, design))
        cond = l1_condition(design.nominal, controller.law, K)
        out["values"]["l1_norm_margin"] = math.nan if cond.K_max is None else float(cond.K_max)
        out["values"]["l1_norm_condition"] = math.nan if cond.holds is None else float(bool(cond.holds))
        out["detail"]["l1_evidence"] = cond.evidence
