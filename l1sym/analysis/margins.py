"""Margins of l1sym's sampled-data loops, broken at the adaptive signal, the actuator or the output: the L1
glue around the engine :mod:`l1sym.analysis.allmargin`.

Where the loop is broken is an entry of :data:`~l1sym.analysis.margins.LOOP_BREAKS` (``margins --break``):

* ``adaptive`` (default, the paper's view): at the adaptive signal ``u_a``, the baseline loop closed;
* ``actuator``: at the total plant input (the whole command).  With a digital baseline that is a discrete
  point (the held command) and every margin is the engine's, exactly; with the paper's continuous baseline it
  is a continuous point of a sampled-data loop (:mod:`l1sym.analysis.hybrid`: gain and delay margins of the
  hybrid loop, no phase or disk margin);
* ``output``: at the output y the controller samples (the y-part of its state measurement).

The loop ``L(z)`` comes from :class:`l1sym.analysis.linearize.LinearLoops` (negative feedback, ``dt = Ts``);
every number is made by :func:`l1sym.analysis.allmargin.allmargin` (gain margins decided by closed-loop
eigenvalues between exact candidate gains, phase and delay margins at every gain crossover, balanced disk
margin, multi-loop structured disk margin for m > 1; see that module for the methods and tolerances).

What is L1-specific stays here:

* building the loops from a config, and the consistency checks (:func:`margins_config`);
* the exact delay margin: the plant is known in continuous time, so :func:`~l1sym.analysis.margins.loop_delay_loop` rebuilds the
  sampled plant with an extra fraction of a sample of input delay (the modified z-transform, one channel at a
  time for m > 1; whole samples are ``z^-k`` at the break) and ``delay_margin_s`` is the largest delay the
  closed loop tolerates (:func:`l1sym.analysis.allmargin.crossing_delay_margin`); :func:`loop_delay_model`
  (the closed loop at any delay) is the verification's second method;
  ``delay_margin_freq_s`` is the frequency-domain ``PM / omega`` beside it;
* :func:`verify_margins`, the second-method checks, with that delay model;
* the requirement verdicts (:mod:`l1sym.analysis.requirements`) per law and channel.

The exact delay model delays the plant's input, so it is the delay margin of the break *at* the plant input
(the adaptive break of a continuous baseline, the actuator break of a digital one); at the other discrete
breaks the delay margin is the frequency-domain ``PM / omega`` (exact for whole samples of delay), as
``delay_margin_method`` says.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ..choices import LOOP_BREAKS
from ..config import Config, as_laws, require_config
from ..config.names import plant_names
from ..config.sensor import SENSOR_NOT_IN_LOOPS
from ..config.values import as_flag, check_choice
from ..design.build import design_from_config
from ..design.graph import ScheduledDesign
from ..design.record import plant_record
from ..errors import ConfigError
from ..threads import single_blas_call
from .allmargin import (
    STABLE_TOL,
    VERIFY_REL,
    ChannelMargins,
    Check,
    HybridChannelMargins,
    Loop,
    MultiLoopMargins,
    allmargin,
    verify_multiloop_disk,
)
from .allmargin import verify_margins as _verify_margins
from .allmargin.siso import ESTIMATE_NOTE
from .hybrid import hybrid_margins, verify_hybrid
from .integrity import loop_consistency, model_consistency, require_consistent
from .linearize import (
    AnalysisPoint,
    LinearLoops,
    analysed_plant,
    analysis_record,
    inside_schedule,
    law_loops,
    unscheduled_kind,
)
from .requirements import attach_requirements

__all__ = [
    "LOOP_BREAKS",
    "as_engine_loop",
    "channel_loop",
    "loop_delay_model",
    "loop_delay_loop",
    "loop_margins",
    "verify_margins",
    "margins_config",
    "check_break",
    "ConfigMargins",
    "MarginsSchedule",
    "UnrealisableLaw",
]


def check_break(at: str, loops: LinearLoops | None = None, *, config=None) -> str:
    """``at`` if it is a key of :data:`~l1sym.analysis.margins.LOOP_BREAKS` that applies; else a :class:`~l1sym.errors.ConfigError`
    naming the parameter ``loop_break``."""
    check_choice(at, "loop_break", LOOP_BREAKS, parameter=True)
    if at == "actuator" and config is not None and not config.plant.places_baseline:
        raise ConfigError(
            "loop_break 'actuator' needs the baseline's command: give [plant] as A_p with baseline_poles, "
            "baseline_lqr or k_x (a config given as A_m has its baseline inside A_m, and the total plant input is unknown)",
            parameter="loop_break",
        )
    return at


def as_engine_loop(loops: LinearLoops, at: str = "adaptive") -> Loop:
    """``L(z)`` of ``loops`` broken at ``at`` (a discrete break) as an engine :class:`~l1sym.analysis.allmargin.Loop`."""
    return Loop(*loops.loop_matrices(at), loops.Ts)


def channel_loop(loops: LinearLoops, channel: int, at: str = "adaptive") -> Loop:
    """The loop seen at input ``channel`` with every other channel closed (loop-at-a-time)."""
    return as_engine_loop(loops, at).channel(channel)


def _exact_delay_here(loops: LinearLoops, at: str) -> bool:
    """The plant's input is this break's signal: its exact delay model is this break's delay margin."""
    return at == ("actuator" if loops.baseline == "digital" else "adaptive")


def loop_delay_model(loops: LinearLoops):
    """``delay_model(tau, channel) -> A_cl``: the closed loop of ``loops`` with ``tau`` s of extra exact input
    delay at ``channel`` (every channel for m = 1), on top of the delay the loops were built with: the
    continuous plant's Jacobians discretised again (:meth:`~l1sym.analysis.linearize.LinearLoops.with_delay`)."""
    m = loops.m
    tau0 = np.broadcast_to(np.asarray(loops.tau, dtype=float), (m,))

    def closed(tau: float, channel: int) -> np.ndarray:
        taus = tau0.copy()
        taus[channel] += tau
        return loops.with_delay(float(taus[0]) if m == 1 else taus).A_cl

    return closed


def loop_delay_loop(loops: LinearLoops, at: str = "adaptive"):
    """``delay_loop(delta, channel) -> Loop``: the loop at ``channel`` (the others closed) with ``delta`` s of extra
    exact input delay there (a fraction of a sample; whole samples are ``z^-k`` at the break), on top of the
    delay the loops were built with (:meth:`~l1sym.analysis.linearize.LinearLoops.with_delay`), broken at ``at``."""
    m = loops.m
    tau0 = np.broadcast_to(np.asarray(loops.tau, dtype=float), (m,))

    def delayed(delta: float, channel: int) -> Loop:
        taus = tau0.copy()
        taus[channel] += delta
        return channel_loop(loops.with_delay(float(taus[0]) if m == 1 else taus), channel, at)

    return delayed


def loop_margins(
    loops: LinearLoops, *, exact_delay: bool = True, at: str = "adaptive"
) -> ChannelMargins | MultiLoopMargins | HybridChannelMargins:
    """Margins of the loop broken at ``at`` (a key of :data:`~l1sym.analysis.margins.LOOP_BREAKS`): per channel,
    plus the multi-loop disk margin.

    Parameters
    ----------
    loops : LinearLoops
    exact_delay : bool
        ``delay_margin_s`` the exact largest input delay (:func:`~l1sym.analysis.margins.loop_delay_loop`; default) where the break is
        at the plant's input, or the frequency-domain ``PM / omega`` (``delay_margin_freq_s`` is reported
        either way).
    at : str
        The break.  ``actuator`` of a continuous baseline is a continuous point
        (:func:`l1sym.analysis.hybrid.hybrid_margins`).

    Returns
    -------
    ChannelMargins, MultiLoopMargins or HybridChannelMargins
        As :func:`~l1sym.allmargin` (m = 1: one channel; m > 1: the channels, the multi-loop
        disk margin and the worst channel's margins), with the spectral radius of the whole sampled-data loop.

    Notes
    -----
    For m = 1 the result is the one channel's margins; its ``.to_dict()`` gives them as the top-level entries
    (docs: json.rst, ``margins``).

    Examples
    --------
    >>> import l1sym
    >>> from l1sym.analysis.linearize import linearize_config
    >>> loops = linearize_config(l1sym.default_config(), "dcgain")
    >>> margins = l1sym.loop_margins(loops, exact_delay=False)
    >>> margins.phase_margin_deg > 30
    True
    """
    check_break(at)
    if at not in loops.discrete_breaks():
        return hybrid_margins(loops)
    exact = exact_delay and _exact_delay_here(loops, at)
    out = allmargin(as_engine_loop(loops, at), delay_loop=loop_delay_loop(loops, at) if exact else None)
    if not exact and out.internally_stable:
        plant_break = "actuator" if loops.baseline == "digital" else "adaptive"
        if exact_delay:
            why = f"; at the {at} break a delay is not one of the plant's input, so no exact delay model applies"
            note = (
                "delay_margin_s is an estimate: PM / omega, exact for whole samples of delay; a fraction of a "
                f"sample at the {at} break is not a delay of the plant's input, which l1sym models exactly (the "
                f"{plant_break} break's delay margin is exact)"
            )
        else:
            why = ""
            note = (
                "delay_margin_s is an estimate: PM / omega, exact for whole samples of delay (exact_delay=False asked "
                "for the frequency-domain figure; the default is the exact delay margin)"
            )

        def noted(c):
            method = c.delay_margin_method + why if c.delay_margin_method else c.delay_margin_method
            return replace(
                c, delay_margin_method=method, notes=tuple(note if n == ESTIMATE_NOTE else n for n in c.notes)
            )

        out = replace(out, channels=tuple(noted(c) for c in out.channels)) if loops.m > 1 else noted(out)
    rho = loops.spectral_radius()
    return replace(
        out, closed_loop_spectral_radius=rho, internally_stable=bool(rho < 1.0 - STABLE_TOL) and out.internally_stable
    )


def verify_margins(
    loops: LinearLoops,
    margins: ChannelMargins | MultiLoopMargins | HybridChannelMargins,
    *,
    rel: float = VERIFY_REL,
    at: str = "adaptive",
) -> tuple[Check, ...]:
    """Cross-check every margin by a second method (:func:`l1sym.analysis.allmargin.verify_margins`; at a
    continuous break :func:`l1sym.analysis.hybrid.verify_hybrid`).

    Each check has ``what``, the spectral radii just inside and outside the margin, and ``ok``.  The delay
    checks rebuild the loop with the extra input delay, exactly as the simulator applies it (whole samples and
    the fractional remainder).  For m > 1 every check carries its ``channel``, and the multi-loop disk margin
    is checked last.
    """
    if not margins.internally_stable:
        return ()
    if at not in loops.discrete_breaks():
        return verify_hybrid(loops, margins, rel=rel)
    dm = loop_delay_model(loops) if _exact_delay_here(loops, at) else None
    loop = as_engine_loop(loops, at)
    if loops.m == 1:
        assert isinstance(margins, ChannelMargins)  # one channel at a sampled break
        return _verify_margins(loop, margins, delay_model=dm, channel=0, rel=rel)
    assert isinstance(margins, MultiLoopMargins)  # m > 1
    checks: list[Check] = []
    for i, ch in enumerate(margins.channels):
        assert isinstance(ch, ChannelMargins)  # a sampled break's channels (hybrid ones are at continuous breaks)
        checks += [
            replace(c, channel=i) for c in _verify_margins(loop.channel(i), ch, delay_model=dm, channel=i, rel=rel)
        ]
    if margins.disk_margin is not None:
        checks += verify_multiloop_disk(loop, margins.disk_margin, rel=rel)
    return tuple(checks)


# -- the document of margins_config -------------------------------------------------------------------------------
@dataclass(frozen=True, kw_only=True)
class UnrealisableLaw:
    """A law whose controller cannot be realised for this config (``notes`` says why): no loop, no margins."""

    realisable: bool = False
    internally_stable: None = None
    gain_margin: None = None
    phase_margin_deg: None = None
    delay_margin_s: None = None
    disk_margin: None = None
    notes: tuple[str, ...] = ()
    requirements: dict[str, Any] | None = None

    @property
    def evidence(self) -> str:
        return "; ".join(self.notes)

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"realisable": False, "internally_stable": None, "evidence": self.evidence}
        if self.requirements is not None:
            out["requirements"] = self.requirements
        return out


LawMargins = ChannelMargins | MultiLoopMargins | HybridChannelMargins | UnrealisableLaw


@dataclass(frozen=True, kw_only=True)
class MarginsSchedule:
    """A scheduled config's margins at every table node: the scheduling ``variable``, the ``range`` p covers and
    one :class:`ConfigMargins` per node (each with its ``p``)."""

    variable: str
    range: tuple[float, float]
    points: tuple[ConfigMargins, ...]

    def to_dict(self) -> dict[str, Any]:
        return {"variable": self.variable, "range": list(self.range), "points": [p.to_dict() for p in self.points]}


@dataclass(frozen=True, kw_only=True)
class ConfigMargins:
    """What :func:`~l1sym.margins_config` returns: the document of ``l1sym margins --json`` (docs/json.rst,
    ``margins``) as attributes; ``.to_dict()`` is that JSON.

    Attributes
    ----------
    loop_break, loop_break_where : str
        Where the loop is opened (a key of :data:`LOOP_BREAKS`), and in words.
    name : str
    Ts : float
    baseline : str
    laws : dict of str to ChannelMargins, MultiLoopMargins, HybridChannelMargins or UnrealisableLaw
        Per law (None for a scheduled config analysed at every node: see ``schedule``).  Each law's entry has
        ``realisable``, its margins (the worst channel's for m > 1, beside ``channels``), ``requirements``
        (the verdict of the config's ``[requirements]``), ``operating_point`` and, with ``verify``,
        ``verification``.
    plant, analysis : dict
        The plant's ``input_gain`` and ``input_delay``; where the loops were linearised.
    consistency : tuple of dict
        The model's own consistency checks.
    schedule : MarginsSchedule or None
        A scheduled config at every table node.
    p : float or None
        The scheduling variable of a node (in ``schedule.points``).
    plant_record : dict
        ``names``, ``units`` (and for a nonlinear plant ``design_model``, ``trim``).
    """

    loop_break: str
    loop_break_where: str
    name: str
    Ts: float
    baseline: str
    laws: dict[str, LawMargins] | None = None
    plant: dict[str, Any] | None = None
    analysis: dict[str, Any] | None = None
    consistency: tuple[dict[str, Any], ...] | None = None
    schedule: MarginsSchedule | None = None
    p: float | None = None
    plant_record: dict[str, Any] = field(default_factory=dict)

    @property
    def names(self) -> dict[str, Any] | None:
        """The plant's signal names (``states``, ``inputs``, ``outputs``)."""
        return self.plant_record.get("names")

    def to_dict(self) -> dict[str, Any]:
        """The margins JSON (docs/json.rst, ``margins``)."""
        out: dict[str, Any] = {} if self.p is None else {"p": self.p}
        out.update(
            loop_break=self.loop_break,
            loop_break_where=self.loop_break_where,
            name=self.name,
            Ts=self.Ts,
            baseline=self.baseline,
        )
        if self.schedule is not None:
            out["schedule"] = self.schedule.to_dict()
        else:
            out["laws"] = {law: e.to_dict() for law, e in (self.laws or {}).items()}
            out["plant"] = self.plant
            out["analysis"] = self.analysis
            out["consistency"] = list(self.consistency or ())
        return {**out, **self.plant_record}


@single_blas_call
def margins_config(
    config: Config,
    laws=("original", "dcgain"),
    *,
    verify: bool = False,
    at: float | None = None,
    nominal: bool = False,
    t: float = 0.0,
    x=None,
    exact_delay: bool = True,
    loop_break: str = "adaptive",
    allow_jump: bool = False,
) -> ConfigMargins:
    """Margins of each law's loop for a config (docs: json.rst, ``margins``).

    The loop is the Jacobian linearisation of the true plant at the operating point (default: the
    closed loop's equilibrium for r = 0 at t = 0); ``nominal`` analyses the design model alone.  A
    scheduled config is analysed at every table node (``schedule.points``) or, with ``at``, at one p.
    ``loop_break`` is where the loop is opened (:data:`~l1sym.analysis.margins.LOOP_BREAKS`); each law (and channel) gets the
    verdict of the config's ``[requirements]``.  With ``verify`` each law also gets its second-method
    ``verification``.  ``exact_delay = False`` reports the frequency-domain ``PM / omega`` as
    ``delay_margin_s`` (:func:`loop_margins`): the exact delay margin rebuilds the loop for every trial delay,
    seconds for a long delay line at a small Ts.  An operating point on a jump of the plant's expressions (a step,
    comparison, sign or floor at its threshold) is refused unless ``allow_jump``; each law's
    ``operating_point.jumps`` says how far the point is from the loop's jumps (docs/semantics.rst, *Jumps in the
    linearised loop*).

    Parameters
    ----------
    config : Config
    laws : sequence of str
        The laws to analyse.
    verify : bool
        Check every margin by a second method (``verification`` per law).
    at : float, optional
        For a scheduled config: analyse the design frozen at p = ``at`` only.
    nominal : bool
        Analyse the design model with the uncertainty excluded.
    t : float
        The time the plant's time-varying parts are frozen at, s.
    x : array_like, optional
        The (absolute) plant state to linearise at; default the closed loop's equilibrium for r = 0.
    exact_delay : bool
        ``delay_margin_s`` the exact delay margin (default) or the frequency-domain ``PM / omega``.
    loop_break : str
        Where the loop is opened, a key of :data:`~l1sym.analysis.margins.LOOP_BREAKS`.
    allow_jump : bool
        Linearise even where the operating point is on a jump of the plant's expressions (refused otherwise:
        docs/semantics.rst, *Jumps in the linearised loop*); each law's ``operating_point.jumps`` says so.

    Returns
    -------
    ConfigMargins
        ``.laws[law]`` has the margins as attributes (``gain_margin``, ``phase_margin_deg``,
        ``delay_margin_s``, ``disk_margin.alpha``, ...; ``inf`` unbounded, ``None`` not computed);
        ``.to_dict()`` is the JSON of ``l1sym margins --json``.

    Examples
    --------
    >>> import l1sym
    >>> m = l1sym.margins_config(l1sym.default_config(), ["dcgain"])
    >>> e = m.laws["dcgain"]
    >>> bool(e.internally_stable), round(e.gain_margin_db, 1), round(e.phase_margin_deg, 1)
    (True, 28.5, 87.4)
    """
    require_config(config, "margins_config")
    if config.sensor is not None:
        warnings.warn(SENSOR_NOT_IN_LOOPS, UserWarning, stacklevel=2)
    laws = as_laws(laws)
    verify, exact_delay = as_flag(verify, "verify"), as_flag(exact_delay, "exact_delay")
    check_break(loop_break, config=config)
    point = AnalysisPoint(t=t, x=x, nominal=nominal, allow_jump=allow_jump).for_plant(config.plant.n)
    design = design_from_config(config)
    if at is not None and not design.scheduled:
        raise ConfigError(
            f"at is for a scheduled config (a design with a [schedule] table); {config.name!r} has none ({unscheduled_kind(config)})",
            parameter="at",
        )
    options: dict[str, Any] = dict(verify=verify, exact_delay=exact_delay, loop_break=loop_break)
    if design.scheduled and at is None:
        assert design.p_range is not None  # a scheduled design has its range
        p_lo, p_hi = design.p_range
        points = tuple(
            replace(_margins(config, design.frozen(p), laws, point.at(float(p)), **options), p=float(p))
            for p in design.nodes
        )
        return ConfigMargins(
            loop_break=loop_break,
            loop_break_where=LOOP_BREAKS[loop_break],
            name=config.name,
            Ts=config.controller.Ts,
            baseline=config.controller.baseline,
            schedule=MarginsSchedule(variable=design.variable, range=(p_lo, p_hi), points=points),
            plant_record=plant_record(config, design),
        )
    frozen = design
    if design.scheduled:
        p_at = inside_schedule(at, design)
        point, frozen = point.at(p_at), design.frozen(p_at)
    return replace(_margins(config, frozen, laws, point, **options), plant_record=plant_record(config, design))


def _channel_names(loop_break: str, record: dict[str, Any], m: int) -> list[str] | None:
    """The name of each channel of the loop at this break: the plant's inputs, or its outputs at ``output``."""
    names = (record.get("names") or {}).get("outputs" if loop_break == "output" else "inputs")
    return list(names) if names and len(names) == m else None


def _named(entry, names: list[str] | None):
    if names is None or not isinstance(entry, MultiLoopMargins):
        return entry
    return replace(entry, channels=tuple(replace(c, name=names[i]) for i, c in enumerate(entry.channels)))


def _with_requirements(entry, req, loop_break: str):
    """``entry`` with the verdict of ``req`` (:func:`l1sym.analysis.requirements.attach_requirements`, which
    judges the JSON of each channel and of the law)."""
    doc = entry.to_dict()
    attach_requirements(doc, req, loop_break)
    if isinstance(entry, MultiLoopMargins):
        chans = tuple(replace(c, requirements=d["requirements"]) for c, d in zip(entry.channels, doc["channels"]))
        return replace(entry, channels=chans, requirements=doc["requirements"])
    return replace(entry, requirements=doc["requirements"])


def _margins(
    config: Config,
    design: ScheduledDesign,
    laws,
    at: AnalysisPoint,
    *,
    verify: bool,
    exact_delay: bool = True,
    loop_break: str = "adaptive",
) -> ConfigMargins:
    """The margins of each law's loop on one LTI (or frozen) design at ``at``."""
    c = config.controller
    req = config.requirements.requirement
    plant = analysed_plant(config, design, at)
    unc = plant.uncertainty
    record = plant_names(config.plant).as_json()
    entries: dict[str, LawMargins] = {}
    consistency = model_consistency(design.nominal, default_B2=config.plant.B_2 is None)
    for law, controller, point, loops, error in law_loops(config, design, plant, laws, at):
        if error is not None:
            entries[law] = _with_requirements(UnrealisableLaw(notes=(str(error),)), req, loop_break)
            continue
        consistency += loop_consistency(loops, controller)
        entry = replace(loop_margins(loops, exact_delay=exact_delay, at=loop_break), realisable=True)
        if controller.law.unstable:
            entry = replace(entry, notes=entry.notes + tuple(controller.law.notes))
        if verify:
            entry = replace(entry, verification=verify_margins(loops, entry, at=loop_break))
        entry = _with_requirements(_named(entry, _channel_names(loop_break, record, loops.m)), req, loop_break)
        entries[law] = replace(entry, operating_point=point.as_dict())
    require_consistent(consistency, "margins")
    return ConfigMargins(
        loop_break=loop_break,
        loop_break_where=LOOP_BREAKS[loop_break],
        name=config.name,
        Ts=c.Ts,
        baseline=c.baseline,
        laws=entries,
        plant={"input_gain": unc.Lambda.tolist(), "input_delay": unc.tau},
        analysis=analysis_record(plant, at),
        consistency=tuple(c.as_dict() for c in consistency),
    )
