"""What :func:`~l1sym.check_config` returns: values with attributes, and ``.to_dict()`` for the check JSON.

The conventions of the margin engine's results (``l1sym.analysis.allmargin.results``), as python-control's
and scipy's result objects:

* an **unbounded** quantity is ``math.inf`` (an infinite L1 norm, a Lipschitz bound ``K_max`` that any bound
  meets); a ratio that does not exist is ``nan`` (the output leakage of a channel with no steady-state effect
  on y);
* ``None`` means only **not computed** (the norms the L1-norm condition did not need, the loop of a law that
  cannot be realised);
* prose is in ``notes`` (a tuple of sentences), never mixed with the numbers;
* arrays are read-only numpy arrays (complex for poles and zeros, z-plane for the loops' poles).

``.to_dict()`` gives exactly the documented JSON (docs/json.rst, ``check``): complex numbers ``[re, im]``
pairs, arrays lists, ``notes`` joined by ``"; "`` into ``evidence`` (``warning`` for the sampling verdict),
and ``inf`` where the JSON has ``null`` for it (``G_um_L1``, ``K_max``).  The file writers then write the
remaining non-finite numbers as ``null``.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .assumptions import Verdict
from .bounds import THEOREM, TheoremBounds
from .integrity import Consistency
from .linearize import OperatingPoint

__all__ = [
    "pairs",
    "frozen_array",
    "L1Condition",
    "PathZeros",
    "LawCheck",
    "CheckZeros",
    "SamplingAdequacy",
    "CheckSchedule",
    "ConfigCheck",
]


def pairs(z) -> list[list[float]]:
    """Complex numbers as ``[re, im]`` pairs (SPEC §6)."""
    return [[float(np.real(v)), float(np.imag(v))] for v in np.atleast_1d(np.asarray(z, dtype=complex))]


def frozen_array(a, dtype=float) -> np.ndarray:
    """``a`` as a read-only numpy array of ``dtype`` (a copy: the result does not share the caller's memory)."""
    out = np.array(a, dtype=dtype)
    out.setflags(write=False)
    return out


def _joined(notes: tuple[str, ...]) -> str:
    return "; ".join(notes)


# -- the L1-norm condition ------------------------------------------------------------------------------------------
@dataclass(frozen=True, kw_only=True)
class L1Condition:
    """The L1-norm condition ``||G_m||_L1 K1 + ||G_um||_L1 K2 < 1`` of one law
    (``l1sym.analysis.check.l1_condition``; JSON ``laws.<law>.l1_condition``).

    Attributes
    ----------
    holds : bool or None
        The condition holds; None when it cannot be decided (no Lipschitz bound known, norms not computed, a mode
        at the edge of stability): ``notes`` says why.
    formula : str
        The condition in symbols, with its source.
    G_m_L1, G_um_L1 : float or None
        ``||G_m||_L1`` and ``||G_um||_L1`` (``inf`` for an unstable mode that reaches x; ``G_um_L1`` 0 without
        unmatched channels); None when not computed.
    G_m_error_bound, G_um_error_bound : float or None
        The bound on each norm's integration error; None when the norms were not computed.
    K_max : float or None
        The largest common Lipschitz bound ``K1 = K2`` the condition tolerates: ``inf`` when any bound is
        (``||G_m|| + ||G_um|| = 0``), 0 when none is (an infinite norm); None when the norms were not computed.
    K : tuple of float or None
        The Lipschitz bounds ``(K1, K2)`` judged; None when none is known.
    value : float or None
        ``||G_m|| K1 + ||G_um|| K2`` (0 for ``K1 = K2 = 0`` without the norms); None when not computed.
    notes : tuple of str
        The evidence for ``holds``, in words.
    """

    holds: bool | None
    formula: str
    G_m_L1: float | None = None
    G_m_error_bound: float | None = None
    G_um_L1: float | None = None
    G_um_error_bound: float | None = None
    K_max: float | None = None
    K: tuple[float, float] | None = None
    value: float | None = None
    notes: tuple[str, ...] = ()

    @property
    def evidence(self) -> str:
        """``notes`` as the JSON's one sentence."""
        return _joined(self.notes)

    @property
    def norms_computed(self) -> bool:
        """The reference system's L1 norms were integrated (``G_m_L1`` and the others are numbers)."""
        return self.G_m_L1 is not None

    def to_dict(self) -> dict[str, Any]:
        """The JSON's ``l1_condition`` (docs/json.rst): ``null`` for a norm or ``K_max`` not computed, and for an
        infinite ``G_um_L1`` and an unbounded ``K_max``."""
        out: dict[str, Any]
        if self.norms_computed:
            gum = self.G_um_L1
            k_max = self.K_max
            out = {
                "G_m_L1": self.G_m_L1,
                "G_m_error_bound": self.G_m_error_bound,
                "G_um_L1": gum if gum is not None and math.isfinite(gum) else None,
                "G_um_error_bound": self.G_um_error_bound,
                "K_max": None if k_max is None or math.isinf(k_max) else k_max,
                "formula": self.formula,
            }
            if self.K is not None:
                out.update(K=list(self.K), value=self.value)
            out["holds"] = self.holds
        else:
            out = {"G_m_L1": None, "G_um_L1": None, "K_max": None}
            if self.K is not None:
                out.update(K=list(self.K), value=self.value, formula=self.formula, holds=self.holds)
            else:
                out.update(holds=self.holds, formula=self.formula)
        out["evidence"] = self.evidence
        return out


# -- one law's loop -------------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False, kw_only=True)
class PathZeros:
    """The zeros of one closed-loop path (``r->y``, ``f1->y``, ``f2[j]->y``), z-plane, against the baseline's
    (the law ``none``)."""

    zeros: np.ndarray
    """Transmission zeros of the path."""
    cancelled: np.ndarray
    """Invariant zeros within rounding of a closed-loop pole (modes the path does not excite or see)."""
    added_vs_baseline: np.ndarray
    removed_vs_baseline: np.ndarray

    def to_dict(self) -> dict[str, Any]:
        return {
            "zeros": pairs(self.zeros),
            "cancelled": pairs(self.cancelled),
            "added_vs_baseline": pairs(self.added_vs_baseline),
            "removed_vs_baseline": pairs(self.removed_vs_baseline),
        }


_EMPTY = frozen_array([], complex)


def _none() -> np.ndarray:
    return _EMPTY


@dataclass(frozen=True, eq=False, kw_only=True)
class LawCheck:
    """One law's entry of the check (JSON ``laws.<law>``): is its full sampled-data loop internally stable?

    Attributes
    ----------
    realisable : bool
        The law's controller can be built for this config; when not, ``notes`` says why and nothing else is
        computed.
    internally_stable : bool or None
        Every closed-loop pole strictly inside the unit circle (``spectral_radius < 1 - UNIT_CIRCLE_TOL``); None
        for a law that cannot be realised.
    spectral_radius : float or None
        The largest ``|z|`` of the closed-loop poles.
    poles : ndarray of complex
        The discrete closed-loop poles of the full loop (plant, hold, controller).
    unstable_controller_poles, unstable_law_poles : ndarray of complex
        Poles with ``|z| >= 1 - UNIT_CIRCLE_TOL`` of the whole discrete controller and of the law's own
        realisation (``e^(p Ts)``).
    hidden_from_y : ndarray of complex or None
        Closed-loop poles on or outside the unit circle that the output y does not see (PBH test).
    closed_loop_zeros : dict of str to PathZeros or None
        Per path ``r->y``, ``f1->y``, ``f2[j]->y``.
    l1_condition : L1Condition or None
    operating_point : OperatingPoint or None
        Where the loop was linearised.
    notes : tuple of str
        The evidence, in words (the verdict on stability first).
    """

    realisable: bool
    internally_stable: bool | None = None
    spectral_radius: float | None = None
    poles: np.ndarray = field(default_factory=_none)
    unstable_controller_poles: np.ndarray = field(default_factory=_none)
    unstable_law_poles: np.ndarray = field(default_factory=_none)
    hidden_from_y: np.ndarray | None = None
    closed_loop_zeros: dict[str, PathZeros] | None = None
    l1_condition: L1Condition | None = None
    operating_point: OperatingPoint | None = None
    notes: tuple[str, ...] = ()

    @property
    def evidence(self) -> str:
        """``notes`` as the JSON's one sentence."""
        return _joined(self.notes)

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "realisable": self.realisable,
            "internally_stable": self.internally_stable,
            "spectral_radius": self.spectral_radius,
            "poles": pairs(self.poles),
            "unstable_controller_poles": pairs(self.unstable_controller_poles),
            "unstable_law_poles": pairs(self.unstable_law_poles),
        }
        if self.hidden_from_y is not None:
            out["hidden_from_y"] = pairs(self.hidden_from_y)
        out["evidence"] = self.evidence
        if self.closed_loop_zeros is not None:
            out["closed_loop_zeros"] = {path: z.to_dict() for path, z in self.closed_loop_zeros.items()}
        if self.l1_condition is not None:
            out["l1_condition"] = self.l1_condition.to_dict()
        if self.operating_point is not None:
            out["operating_point"] = self.operating_point.as_dict()
        return out


# -- the design model's zeros and the sampling ---------------------------------------------------------------------
@dataclass(frozen=True, eq=False, kw_only=True)
class CheckZeros:
    """The zeros of the design model (JSON ``zeros``), s-plane.

    Attributes
    ----------
    H1, H1_ab08nd : ndarray of complex
        The zeros of ``H1 = C (sI - A_m)^-1 B_1`` by two codes (deflated pencil, AB08ND).
    methods_agree_to : float
        The largest distance between the two codes' zeros.
    H1_marginal : ndarray of complex
        The zeros of ``H1`` on the imaginary axis (within ``check.axis_rtol``).
    near_cancellations : tuple of ndarray of complex
        ``(zero, pole)`` pairs within rounding of each other.
    uncontrollable_modes, unobservable_modes : ndarray of complex
    H2 : tuple of ndarray of complex
        The zeros of ``H2`` per column of ``B_2`` (they depend on the basis chosen for ``B_2``).
    H2_transmission : ndarray of complex
        The transmission zeros of ``H2`` as a whole (the same for every basis of ``B_2``).
    original_properness : dict
        Is ``C2 H1^-1 H2`` proper with the config's filter orders (``l1sym.analysis.check.original_properness``).
    """

    H1: np.ndarray
    H1_ab08nd: np.ndarray
    methods_agree_to: float
    H1_marginal: np.ndarray
    near_cancellations: tuple[np.ndarray, ...]
    uncontrollable_modes: np.ndarray
    unobservable_modes: np.ndarray
    H2: tuple[np.ndarray, ...]
    H2_transmission: np.ndarray
    original_properness: dict[str, Any]

    def to_dict(self) -> dict[str, Any]:
        return {
            "H1": pairs(self.H1),
            "H1_ab08nd": pairs(self.H1_ab08nd),
            "methods_agree_to": self.methods_agree_to,
            "H1_marginal": pairs(self.H1_marginal),
            "near_cancellations": [pairs(p) for p in self.near_cancellations],
            "uncontrollable_modes": pairs(self.uncontrollable_modes),
            "unobservable_modes": pairs(self.unobservable_modes),
            "H2": [pairs(z) for z in self.H2],
            "H2_transmission": pairs(self.H2_transmission),
            "original_properness": self.original_properness,
        }


#: What ``output_leakage`` measures, in words (the JSON's ``sampling.measure``).
LEAKAGE_MEASURE = (
    "|H(0) (I - L) e_j| / |H(0) e_j| per channel j: the fraction of its steady-state effect on y "
    "left uncancelled (L the leakage matrix, H(0) = [H1(0) H2(0)]); independent of units"
)


@dataclass(frozen=True, eq=False, kw_only=True)
class SamplingAdequacy:
    """Is ``Ts`` fine enough for the estimate (``l1sym.analysis.check.sampling_adequacy``; JSON ``sampling``).

    Attributes
    ----------
    leakage : ndarray
        ``L = B^-1 e^(A_s Ts) B``: the estimate settles at ``L f`` under constant f.
    worst_entry : tuple of int
        The entry of ``L`` furthest from the identity's, and ``worst_deviation`` its distance (in the ratio of two
        channels' units).
    worst_deviation : float
    output_leakage : ndarray
        Per uncertainty channel, the fraction of its steady-state effect on y left uncancelled (``nan`` for a
        channel with no steady-state effect on y); ``LEAKAGE_MEASURE`` in words.
    worst_channel : str
        ``f1[i]`` or ``f2[i]``, the channel of ``worst_output_leakage``.
    worst_output_leakage : float
    limit, target : float
        The verdict's limit and the fraction ``Ts_for_target`` brings every channel within.
    Ts, Ts_for_target : float
        The sample time, and the one that meets ``target``, s.
    adequate : bool
        ``worst_output_leakage <= limit``.
    steady_state : dict or None
        Each law's predicted steady state under the constant uncertainty
        (``l1sym.analysis.check.steady_state_offsets``); None when the uncertainty depends on t or x.
    notes : tuple of str
        The warning when the sampling is not adequate.
    """

    leakage: np.ndarray
    worst_entry: tuple[int, int]
    worst_deviation: float
    output_leakage: np.ndarray
    worst_channel: str
    worst_output_leakage: float
    limit: float
    target: float
    Ts: float
    Ts_for_target: float
    adequate: bool
    steady_state: dict[str, dict[str, list[float]]] | None = None
    notes: tuple[str, ...] = ()

    measure = LEAKAGE_MEASURE

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "leakage": self.leakage.tolist(),
            "worst_entry": list(self.worst_entry),
            "worst_deviation": self.worst_deviation,
            "measure": self.measure,
            "output_leakage": [None if np.isnan(v) else float(v) for v in self.output_leakage],
            "worst_channel": self.worst_channel,
            "worst_output_leakage": self.worst_output_leakage,
            "limit": self.limit,
            "target": self.target,
            "Ts": self.Ts,
            "Ts_for_target": self.Ts_for_target,
            "adequate": self.adequate,
        }
        if self.notes:
            out["warning"] = _joined(self.notes)
        if self.steady_state is not None:
            out["steady_state"] = self.steady_state
        return out


# -- the whole check ---------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False, kw_only=True)
class CheckSchedule:
    """A scheduled config's check at every table node: the scheduling ``variable``, the ``range`` p covers and one
    :class:`ConfigCheck` per node (each with its ``p``)."""

    variable: str
    range: tuple[float, float]
    points: tuple[ConfigCheck, ...]

    def to_dict(self) -> dict[str, Any]:
        return {"variable": self.variable, "range": list(self.range), "points": [p.to_dict() for p in self.points]}


@dataclass(frozen=True, eq=False, kw_only=True)
class ConfigCheck:
    """What :func:`~l1sym.check_config` returns: the document of ``l1sym check --json`` (docs/json.rst, ``check``)
    as attributes; ``.to_dict()`` is that JSON.

    Frozen: no attribute can be reassigned (nor one of the results inside it), and the arrays are read-only; the
    dicts that hold them (``laws``, ``assumptions``, ...) are plain dicts.

    For a scheduled config analysed at every table node, ``schedule`` holds one :class:`ConfigCheck` per node and
    the attributes of the LTI document are None here (not computed for the whole schedule).

    Read by key, it is the JSON document, as the dict ``check_config`` returned before it had attributes:
    ``check["laws"]`` (any top-level key) is ``check.to_dict()["laws"]``, plain lists and dicts; ``check.get``,
    ``key in check``, iteration over the keys and ``dict(check)`` work as for that dict.  That access is read-only
    and builds the document each time (in a loop, read the attributes or one ``to_dict()``).

    Attributes
    ----------
    name : str
    Ts : float
        The sample time, s.
    assumptions : dict of str to Verdict
        ``A1`` ... ``A5``, each with ``holds`` (True, False or None: cannot be decided from the model alone) and
        ``evidence``.
    nmp_zeros : ndarray of complex
        The zeros of ``H1`` in the closed right half plane.
    K_r, H1_dc, B_2 : ndarray
        The feed-forward gain, ``H1(0)`` and the unmatched basis used.
    zeros : CheckZeros
    sampling : SamplingAdequacy
    plant : dict
        The plant's ``input_gain`` and ``input_delay`` as analysed.
    baseline : str
    laws : dict of str to LawCheck
        Per law checked.
    bounds : dict of str to TheoremBounds
        The L1 theory's guaranteed bounds per law (JSON ``bounds.laws``; :attr:`theorem` the citation).
    analysis : dict
        What was analysed and where it was linearised.
    consistency : tuple of Consistency
        The model's own consistency checks.
    warnings : tuple of str or None
        The warnings raised on the way (None for a node of ``schedule``: the whole check lists them).
    schedule : CheckSchedule or None
        A scheduled config at every table node.
    p : float or None
        The scheduling variable of a node (in ``schedule.points``).
    plant_record : dict
        ``names``, ``units``, ``k_x`` ... (and for a nonlinear plant ``design_model``, ``trim``).
    """

    name: str
    Ts: float
    assumptions: dict[str, Verdict] | None = None
    nmp_zeros: np.ndarray | None = None
    K_r: np.ndarray | None = None
    H1_dc: np.ndarray | None = None
    B_2: np.ndarray | None = None
    zeros: CheckZeros | None = None
    sampling: SamplingAdequacy | None = None
    plant: dict[str, Any] | None = None
    baseline: str | None = None
    laws: dict[str, LawCheck] | None = None
    bounds: dict[str, TheoremBounds] | None = None
    analysis: dict[str, Any] | None = None
    consistency: tuple[Consistency, ...] | None = None
    warnings: tuple[str, ...] | None = None
    schedule: CheckSchedule | None = None
    p: float | None = None
    plant_record: dict[str, Any] = field(default_factory=dict)

    #: The citation of the bounds (JSON ``bounds.theorem``).
    theorem = THEOREM

    @property
    def names(self) -> dict[str, Any] | None:
        """The plant's signal names (``states``, ``inputs``, ``outputs``)."""
        return self.plant_record.get("names")

    @property
    def units(self) -> dict[str, Any] | None:
        """The plant's signal units (``time``, ``states``, ``inputs``, ``outputs``)."""
        return self.plant_record.get("units")

    def __post_init__(self) -> None:
        if self.schedule is None:
            missing = [k for k in _LTI_FIELDS if getattr(self, k) is None]
            if missing:
                raise TypeError(
                    f"{type(self).__name__} is the document of one design (every one of {', '.join(_LTI_FIELDS)}) "
                    f"or of a schedule (schedule=CheckSchedule(...)); got neither: {', '.join(missing)} missing"
                )
        elif self.laws is not None:
            raise TypeError(f"{type(self).__name__} of a schedule has its laws per node (schedule.points), not laws")

    def to_dict(self) -> dict[str, Any]:
        """The check JSON (docs/json.rst, ``check``)."""
        out: dict[str, Any] = {} if self.p is None else {"p": self.p}
        out["name"] = self.name
        if self.schedule is not None:
            out.update(Ts=self.Ts, schedule=self.schedule.to_dict())
        else:
            assert self.assumptions is not None and self.zeros is not None and self.sampling is not None
            assert self.nmp_zeros is not None and self.K_r is not None and self.H1_dc is not None
            assert self.B_2 is not None and self.laws is not None and self.bounds is not None
            out.update(
                assumptions={k: _verdict_json(v) for k, v in self.assumptions.items()},
                nmp_zeros=pairs(self.nmp_zeros),
                K_r=self.K_r.tolist(),
                H1_dc=self.H1_dc.tolist(),
                B_2=self.B_2.tolist(),
                zeros=self.zeros.to_dict(),
                sampling=self.sampling.to_dict(),
                plant=self.plant,
                Ts=self.Ts,
                baseline=self.baseline,
                laws={law: e.to_dict() for law, e in self.laws.items()},
                bounds={"theorem": self.theorem, "laws": {law: b.to_dict() for law, b in self.bounds.items()}},
                analysis=self.analysis,
                consistency=[c.as_dict() for c in self.consistency or ()],
            )
        if self.warnings is not None:
            out["warnings"] = list(self.warnings)
        return {**out, **self.plant_record}

    def __repr__(self) -> str:
        laws = self.laws if self.schedule is None else (self.schedule.points[0].laws if self.schedule.points else {})
        at = "" if self.p is None else f", p={self.p:g}"
        return f"{type(self).__name__}({self.name!r}{at}, laws=[{', '.join(laws or {})}])"

    def keys(self) -> list[str]:
        """The top-level keys of the JSON document, in its order."""
        return list(self.to_dict())

    def __getitem__(self, key: str) -> Any:
        """The JSON document's entry ``key`` (``to_dict()[key]``: plain lists and dicts)."""
        if not isinstance(key, str):
            raise TypeError(
                f"a check result is indexed by a key of its JSON document (a str); got {type(key).__name__} {key!r}"
            )
        doc = self.to_dict()
        if key not in doc:
            raise KeyError(f"{key!r} is not a key of the check's JSON document here; the keys are {', '.join(doc)}")
        return doc[key]

    def get(self, key: str, default: Any = None) -> Any:
        """The JSON document's entry ``key``, or ``default`` where the document has none."""
        doc = self.to_dict()
        return doc.get(key, default) if isinstance(key, str) else default

    def __contains__(self, key: object) -> bool:
        return isinstance(key, str) and key in self.to_dict()

    def __iter__(self) -> Iterator[str]:
        """The JSON document's top-level keys (as iterating over the dict did)."""
        return iter(self.to_dict())


#: The attributes of the document of one design (None only in the document of a schedule).
_LTI_FIELDS = ("assumptions", "nmp_zeros", "K_r", "H1_dc", "B_2", "zeros", "sampling", "laws", "bounds")


def _verdict_json(v: Verdict) -> dict[str, Any]:
    d = v.as_dict()
    if "transmission_zeros" in d:
        d["transmission_zeros"] = pairs(d["transmission_zeros"])
    return d
