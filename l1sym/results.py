"""What the methods of :class:`l1sym.Design` return: the commands' JSON documents as Python objects.

:class:`CheckReport` and :class:`MarginsReport` hold the documents of ``l1sym check --json`` and ``l1sym
margins --json`` as attributes (``.to_dict()`` is the JSON; docs/json.rst), each with the command's printed
summary and an atomic JSON writer attached.  :class:`SimulationRun` holds a :class:`~l1sym.simulate.closed_loop.SimulationResult`
and the rest of ``l1sym simulate --json`` (``name``, ``law``, ``Ts``, ``names``, ``units``, ``metrics``,
``info``); ``run["y"]`` and ``run.y`` are the same rows.  Every formatter and writer is the command's own
(:mod:`l1sym.io.text`, :mod:`l1sym.io.files`, :mod:`l1sym.io.plots`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from .analysis.check_results import ConfigCheck
from .analysis.margins import ConfigMargins
from .errors import ConfigTypeError
from .io.files import Outputs, write_json_atomic, write_run_json
from .io.html import report_html, simulation_html
from .io.mat import run_struct, write_mat
from .io.plots import plot_runs, runs_png
from .io.text import format_check, format_margins, format_simulation
from .simulate.closed_loop import RESULT_ROWS, SimulationResult

__all__ = ["CheckReport", "MarginsReport", "SimulationRun"]


def _target(path: Any, what: str) -> Path:
    if not isinstance(path, (str, os.PathLike)) or not str(path):
        raise ConfigTypeError(f"{what} must be a file path; got {path!r}")
    return Path(path)


@dataclass(frozen=True, eq=False, kw_only=True)
class CheckReport(ConfigCheck):
    """The document of ``l1sym check --json`` as attributes (:class:`~l1sym.analysis.check_results.ConfigCheck`:
    ``assumptions``, ``nmp_zeros``, ``K_r``, ``H1_dc``, ``B_2``, ``zeros``, ``sampling``, ``laws[law]``
    (``.internally_stable``, ``.spectral_radius``, ``.poles``, ...), ``bounds``, ``names``, ``units``), with the
    command's printed summary and an atomic JSON writer; ``.to_dict()`` is the JSON and ``report["laws"]`` its
    entry."""

    command = "check"

    @classmethod
    def of(cls, check: ConfigCheck) -> CheckReport:
        """The report of a :func:`~l1sym.check_config` result."""
        return cls(**{f.name: getattr(check, f.name) for f in fields(ConfigCheck)})

    def summary(self) -> str:
        """The text ``l1sym check`` prints for this document."""
        return format_check(self.to_dict())

    def __repr__(self) -> str:
        laws = self.laws if self.schedule is None else (self.schedule.points[0].laws if self.schedule.points else {})
        return f"{type(self).__name__}({self.name!r}, laws=[{', '.join(laws or {})}])"

    def _repr_html_(self) -> str:
        """In a notebook: the text ``l1sym check`` prints (:meth:`summary`), its table aligned."""
        return report_html(f"l1sym {self.command}: {self.name}", self.summary())

    def to_json(self, path: str | os.PathLike) -> Path:
        """Write the document as ``l1sym check --json`` does (all or nothing, non-finite numbers ``null``).

        Raises
        ------
        OutputError
            The target cannot be written (a directory, a missing folder, ...).
        """
        return write_json_atomic(_target(path, "path"), self.to_dict())


@dataclass(frozen=True, kw_only=True)
class MarginsReport(ConfigMargins):
    """The document of ``l1sym margins --json`` as attributes (:class:`~l1sym.analysis.margins.ConfigMargins`:
    ``loop_break``, ``laws[law].gain_margin``, ``.phase_margin_deg``, ``.delay_margin_s``, ``.disk_margin``,
    ``.requirements``, ..., ``names``), with the command's printed summary and an atomic JSON writer;
    ``.to_dict()`` is the JSON."""

    command = "margins"

    @classmethod
    def of(cls, margins: ConfigMargins) -> MarginsReport:
        """The report of a :func:`~l1sym.margins_config` result."""
        return cls(**{f.name: getattr(margins, f.name) for f in fields(ConfigMargins)})

    def summary(self) -> str:
        """The text ``l1sym margins`` prints for this document."""
        return format_margins(self.to_dict())

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.name!r}, laws=[{', '.join(self.laws or {})}])"

    def _repr_html_(self) -> str:
        """In a notebook: the text ``l1sym margins`` prints (:meth:`summary`), its table aligned."""
        return report_html(f"l1sym {self.command}: {self.name}", self.summary())

    def to_json(self, path: str | os.PathLike) -> Path:
        """Write the document as ``l1sym margins --json`` does (all or nothing, non-finite numbers ``null``).

        Raises
        ------
        OutputError
            The target cannot be written (a directory, a missing folder, ...).
        """
        return write_json_atomic(_target(path, "path"), self.to_dict())


_ROW_DOCS = {
    "t": "(k,) sample times t_k",
    "y": "(k, m) output at t_k",
    "r": "(k, m) reference sample",
    "u_a": "(k, m) adaptive signal applied from t_k",
    "sigma_hat": "(k, n) estimate [sigma_1; sigma_2]",
    "x": "(k, n) plant state at t_k",
    "u": "(k, m) total plant input at t_k",
}


@dataclass(frozen=True, eq=False, kw_only=True)
class SimulationRun:
    """One run of :meth:`l1sym.Design.simulate`: the rows and the rest of ``l1sym simulate --json``.

    Attributes
    ----------
    result : SimulationResult
        The rows ``t``, ``y``, ``r``, ``u_a``, ``sigma_hat``, ``x``, ``u`` (also attributes of the run).
    head : dict
        ``name``, ``law``, ``Ts``, ``names``, ``units`` (and a nonlinear plant's ``design_model``, ``trim``).
    tail : dict
        ``metrics`` (``diverged``, ``diverged_at_s``, per-channel errors ...) and ``info``.
    t0 : float
        The reference's start, for the summary.
    wall_s : float
        Wall time of the run, s.
    rows : dict
        Rows beside the run's: the L1 reference system's ``x_ref``, ``u_ref`` (empty when not flown).
    """

    result: SimulationResult
    head: dict[str, Any]
    tail: dict[str, Any]
    t0: float
    wall_s: float
    rows: dict[str, Any] = field(default_factory=dict)
    """Rows beside the run's: the L1 reference system's ``x_ref``, ``u_ref`` (empty when not flown)."""

    @property
    def metrics(self) -> dict[str, Any]:
        """The JSON's ``metrics``."""
        return self.tail["metrics"]

    @property
    def info(self) -> dict[str, Any]:
        """The JSON's ``info`` (integrator, backend, samples, wall times)."""
        return self.tail["info"]

    @property
    def law(self) -> str:
        return self.head["law"]

    @property
    def Ts(self) -> float:
        return self.head["Ts"]

    @property
    def diverged(self) -> bool:
        """True when a state left the bound or stopped being finite (``metrics.diverged``)."""
        return self.result.diverged

    @property
    def diverged_at_s(self) -> float | None:
        return self.result.diverged_at_s

    def as_dict(self) -> dict[str, Any]:
        """Every key of ``l1sym simulate --json``, in its order, the rows as numpy arrays."""
        return {**self.head, **{k: getattr(self.result, k) for k in RESULT_ROWS}, **self.rows, **self.tail}

    def keys(self) -> list[str]:
        return list(self.as_dict())

    def __getitem__(self, key: str) -> Any:
        doc = self.as_dict()
        if key not in doc:
            raise KeyError(f"{key!r} is not a key of l1sym simulate --json; the keys are {', '.join(doc)}")
        return doc[key]

    def summary(self) -> str:
        """The text ``l1sym simulate`` prints for this run."""
        return format_simulation(
            self.head["name"],
            self.law,
            self.result,
            self.metrics,
            self.t0,
            self.wall_s,
            names=self.head,
            bounds=self.tail.get("bounds"),
        )

    def to_json(self, path: str | os.PathLike) -> Path:
        """Write ``l1sym simulate --json``'s document, all or nothing."""
        path = _target(path, "path")
        with Outputs() as out:
            out.add(path, "path")
            with out.open(path) as fh:
                write_run_json(
                    fh, self.head, {**{k: getattr(self.result, k) for k in RESULT_ROWS}, **self.rows}, self.tail
                )
            out.commit()
        return path

    def to_mat(self, path: str | os.PathLike) -> Path:
        """Write ``l1sym simulate --mat``'s MATLAB struct ``run`` (docs/json.rst, "MATLAB files"), all or nothing."""
        path = _target(path, "path")
        with Outputs() as out:
            out.add(path, "path")
            with out.open(path, "wb") as fh:
                write_mat(
                    fh, "run", run_struct(self.head, {k: getattr(self.result, k) for k in RESULT_ROWS}, self.tail)
                )
            out.commit()
        return path

    def plot(self, path: str | os.PathLike, *, signals=("y", "u_a", "sigma_hat")) -> Path:
        """The figure of ``l1sym simulate --plot`` (one panel per signal, the plant's names and units)."""
        path = _target(path, "path")
        with Outputs() as out:
            out.add(path, "path")
            plot_runs(
                [(self.law, self.result)],
                path,
                title=f"{self.head['name']}: law {self.law}",
                outputs=out,
                names=self.head,
                signals=tuple(signals),
            )
            out.commit()
        return path

    def __repr__(self) -> str:
        state = f"diverged at {self.diverged_at_s:g} s" if self.diverged else "did not diverge"
        return f"SimulationRun({self.head['name']!r}, law={self.law!r}, {len(self.result.t)} samples, {state})"

    def _repr_html_(self) -> str:
        """In a notebook: the run's outcome, its metrics per output and a small figure of ``y`` (with ``r``) and
        ``u_a`` (the panels of :meth:`plot`)."""
        return simulation_html(
            name=self.head["name"],
            law=self.law,
            Ts=self.Ts,
            result=self.result,
            metrics=self.metrics,
            names=self.head,
            png=runs_png([(self.law, self.result)], names=self.head) if len(self.result.t) > 1 else None,
        )


def _row_property(key: str) -> property:
    return property(lambda self: getattr(self.result, key), doc=_ROW_DOCS[key])


for _key in _ROW_DOCS:
    setattr(SimulationRun, _key, _row_property(_key))
del _key
