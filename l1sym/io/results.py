"""The documents the commands write, beyond what the analyses return: a run's ``simulate --json`` keys around its
rows, and a sweep's ``sweep --json``."""

from __future__ import annotations

from typing import Any

from ..config import Config
from ..design.build import design_from_config
from ..design.graph import ScheduledDesign
from ..design.record import plant_record
from ..simulate.closed_loop import SimulationResult, desired_deviation
from ..simulate.metrics import run_metrics
from ..simulate.sweep import SweepResult

__all__ = ["run_record", "sweep_record"]


def run_record(
    config: Config,
    design: ScheduledDesign | None,
    law: str,
    result: SimulationResult,
    *,
    deviation: bool = True,
    keep: dict | None = None,
    kept: dict | None = None,
) -> tuple[dict[str, Any], dict[str, Any]]:
    """The keys of ``l1sym simulate --json`` other than the rows, as ``(head, tail)``.

    Parameters
    ----------
    config : Config
    design : ScheduledDesign or None
        The config's design (its names, and a nonlinear plant's model and trim: :func:`plant_record`); None: the
        record :func:`~l1sym.simulate.closed_loop.simulate_config` kept with the run
        (:attr:`~l1sym.simulate.closed_loop.SimulationResult.plant_record`: a cached run's, no design built), or
        the config's design is built.
    law : str
    result : SimulationResult
    deviation : bool
        Include ``metrics.peak_deviation`` and ``iae_deviation`` (the desired response flown beside the run:
        :func:`~l1sym.simulate.closed_loop.desired_deviation`, 0.3 s per 10^6 samples, so only when reported; of
        every sample when the run was made with ``simulate_config(..., deviations=True)``).
    keep, kept : dict, optional
        :func:`~l1sym.simulate.closed_loop.desired_deviation`'s: what flies the desired response again without a
        design is put in ``keep``; ``kept`` is flown instead (``simulate``'s files cache).

    Returns
    -------
    head, tail : dict
        ``head`` is written before the rows (``name``, ``law``, ``Ts`` and the plant's ``names``, ``units``, ...),
        ``tail`` after them (``metrics``, ``info``).
    """
    metrics = run_metrics(result, t0=config.reference.t0, signal=config.reference.signal)
    if deviation:
        metrics.update(desired_deviation(config, result, design=design, keep=keep, kept=kept))
    if result.noise_effect is not None:  # a noisy [sensor]: what its noise costs the actuator
        metrics["noise"] = result.noise_effect
    if design is None and result.plant_record is not None:
        record = result.plant_record
    else:
        record = plant_record(config, design if design is not None else design_from_config(config))
    head = {"name": config.name, "law": law, "Ts": result.Ts, **record}
    return head, {"metrics": metrics, "info": result.info}


def sweep_record(config: Config, design: ScheduledDesign, result: SweepResult) -> dict[str, Any]:
    """The document of ``l1sym sweep --json``: ``name``, ``info``, ``summary``, ``runs`` and the plant's record."""
    return {
        "name": config.name,
        "info": result.info,
        "summary": result.summary,
        "runs": result.runs,
        **plant_record(config, design),
    }
