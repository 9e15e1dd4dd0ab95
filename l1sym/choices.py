"""The names the command line offers as choices: the laws, the loop breaks, the code-generation targets, the
sweep executors and the metrics a tune spec optimises or requires (:data:`METRICS`, described in
:mod:`l1sym.tune.metrics`).

They are defined here, once, below every module that acts on them, so that ``l1sym --help`` and the parsing of a
command's arguments read them without importing NumPy, SciPy or CasADi; the modules that realise them
(:mod:`l1sym.design.laws`, :mod:`l1sym.analysis.margins`, :mod:`l1sym.codegen.targets`, :mod:`l1sym.simulate.sweep`)
import them from here.  Only the standard library is imported.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = [
    "PAPER_LAWS",
    "law_names",
    "add_law_name",
    "remove_law_name",
    "LOOP_BREAKS",
    "TARGET_NAMES",
    "EXECUTORS",
    "Metric",
    "METRICS",
]

#: The laws of the paper (SPEC §3), in the order the commands list them.
PAPER_LAWS = ("none", "matched", "original", "dcgain")

_law_names: list[str] = list(PAPER_LAWS)


def law_names() -> tuple[str, ...]:
    """The law names a config may use: the paper's, then the registered ones in the order they were added."""
    return tuple(_law_names)


def add_law_name(name: str) -> None:
    """Accept ``name`` as a law (called by :func:`l1sym.design.laws.register_law`)."""
    if name not in _law_names:
        _law_names.append(name)


def remove_law_name(name: str) -> None:
    """Stop accepting ``name`` (a registered law's; the paper's stay)."""
    if name in _law_names and name not in PAPER_LAWS:
        _law_names.remove(name)


#: ``margins --break``: where the loop is opened, as the JSON's ``loop_break_where`` says it.
LOOP_BREAKS = {
    "adaptive": "the adaptive signal u_a (baseline loop closed)",
    "actuator": "the actuator: the total plant input u (the whole command)",
    "output": "the output y the controller samples",
}

#: ``codegen --target``: the keys of :data:`l1sym.codegen.targets.TARGETS`, in its order (that module checks it).
TARGET_NAMES = ("host", "fmu", "cortex-m4", "cortex-m7")

#: ``sweep --executor`` and ``tune --executor``: how a batch of runs is spread.
EXECUTORS = ("process", "serial", "dask")


@dataclass(frozen=True)
class Metric:
    """One entry of :data:`METRICS`."""

    name: str
    source: str
    """``simulation`` (the sweep), ``margins``, ``noise``, ``l1`` or ``stability``."""
    better: str
    """``min`` or ``max`` (a condition: ``holds``)."""
    unit: str
    doc: str
    condition: bool = False
    smooth: bool = False
    """Differentiable through the parametric loop's graph (:mod:`l1sym.tune.parametric`) at an isolated maximiser;
    a metric that is not is refined by a derivative-free method."""
    not_smooth_why: str = ""
    lowest: float | None = None
    """The least value the metric takes wherever it is defined (``None``: no such floor is claimed); a requirement
    below it is refused (``min``: it could not bind, ``max``: it could never hold)."""


METRICS: dict[str, Metric] = {
    m.name: m
    for m in (
        Metric(
            "peak_error", "simulation", "min", "", "peak |y - y_M| of the config's scenario", smooth=True, lowest=0.0
        ),
        Metric(
            "delay_margin_s",
            "margins",
            "max",
            "s",
            "the exact delay margin of the sampled-data loop",
            lowest=0.0,
            not_smooth_why="the exact delay margin is the first of a search over delay lines (its whole-sample part "
            "jumps), not an expression of the graph",
        ),
        Metric("gain_margin_db", "margins", "max", "dB", "the upper gain margin", smooth=True, lowest=0.0),
        Metric(
            "phase_margin_deg",
            "margins",
            "max",
            "deg",
            "the phase margin",
            not_smooth_why="the phase margin is the least over gain crossovers, which appear and vanish",
        ),
        Metric("disk_margin", "margins", "max", "", "the balanced disk margin alpha", smooth=True, lowest=0.0),
        Metric("u_a_noise_rms", "noise", "min", "", "RMS of u_a from white sensor noise", smooth=True, lowest=0.0),
        Metric(
            "l1_norm_margin",
            "l1",
            "max",
            "",
            "K_max of the L1-norm condition",
            not_smooth_why="an L1 norm is an integral of |impulse response| computed outside the graph",
        ),
        Metric(
            "l1_norm_condition",
            "l1",
            "holds",
            "",
            "the L1-norm condition holds",
            condition=True,
            not_smooth_why="a condition (true or false) has no derivative",
        ),
        Metric("spectral_radius", "stability", "min", "", "the closed loop's spectral radius", smooth=True, lowest=0.0),
    )
}
