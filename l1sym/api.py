"""The Python front door: :class:`Design`, one validated case and everything l1sym makes from it.

A :class:`Design` holds a :class:`l1sym.config.Config` (and the design model built from it, once); each method
calls the very function behind the matching command (:func:`~l1sym.simulate.closed_loop.simulate_config`,
:func:`~l1sym.analysis.check.check_config`, :func:`~l1sym.analysis.margins.margins_config`,
:func:`~l1sym.analysis.linearize.linearize_config`, :func:`~l1sym.codegen.generate.generate_config`,
:func:`~l1sym.simulate.sweep.run_sweep`), so a method returns what the command's ``--json`` holds.
:meth:`Design.from_statespace` builds the config from python-control objects or arrays by writing the
TOML tables as a dict and handing them to the config loader: every value is checked there, and an
error names the key the value would have in a config file (``controller.Ts``, ``plant.B_1``).

Examples
--------
>>> import control as ct
>>> import l1sym
>>> G = ct.ss([[0.0, 1.0], [0.0, -0.5]], [[0.0], [2.0]], [[1.0, 0.0]], 0.0)
>>> d = l1sym.Design.from_statespace(G, baseline_poles=[-2.0, -3.0], Ts=2e-3, law="dcgain")
>>> d.config.plant.A_p.shape
(2, 2)
"""

from __future__ import annotations

import dataclasses
import difflib
import os
import re
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from .analysis.assumptions import assumption_5, h1_zeros
from .analysis.bounds import run_bounds
from .analysis.check import check_config
from .analysis.linearize import LinearLoops, linearize_config
from .analysis.margins import LOOP_BREAKS, margins_config
from .codegen.generate import GeneratedCode, generate_config
from .codegen.sil import REALS as SIL_REALS
from .codegen.sil import SILStep
from .config import INTEGRATORS, Config, SweepSpec, as_laws, config_from_dict, law_names, load_config, require_config
from .config.case import to_plain
from .config.names import plant_names
from .config.sweep import load_sweep_spec, sweep_spec_from_dict
from .config.values import as_flag, check_choice, short_repr
from .design.build import design_from_config
from .design.graph import ScheduledDesign
from .design.model import DesignModel
from .errors import ConfigError, ConfigTypeError, DimensionError, StabilityError
from .io.html import design_html
from .io.results import run_record
from .results import CheckReport, MarginsReport, SimulationRun
from .simulate.closed_loop import check_run_size, simulate_config
from .simulate.sweep import SweepResult, run_sweep
from .step.builder import Controller, controller_from_config
from .tune import TuneResult, TuneSpec, load_tune_spec, tune_config, tune_spec_from_dict

__all__ = ["Design"]

#: python-control's default signal names (``x[0]``, ``u[0]``, ``y[0]``): not passed on as l1sym names.
_DEFAULT_LABEL = re.compile(r"^[xuy]\[\d+\]$")
#: The controller keys :meth:`Design.from_statespace` takes as arguments (more through ``controller=``).
_CONTROLLER_KEYS = ("law", "Ts", "omega_matched", "omega_unmatched", "L_p", "filter_order")
_PLANT_KEYS = ("B_2", "state_names", "input_names", "output_names", "units")


def _poles(poles: Any) -> list:
    """Baseline poles as the config writes them: real numbers, or ``[re, im]`` pairs for complex ones."""
    if not isinstance(poles, (list, tuple, np.ndarray)):
        raise ConfigTypeError(
            f"baseline_poles must be a list of poles (numbers, complex numbers or [re, im] pairs); got {poles!r}"
        )
    out = []
    for p in poles.tolist() if isinstance(poles, np.ndarray) else poles:
        p = p.item() if isinstance(p, np.generic) else p
        if isinstance(p, complex):
            out.append([p.real, p.imag] if p.imag != 0 else p.real)
        else:
            out.append(to_plain(p))
    return out


def _matrices(sys: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, list[str]]]:
    """``(A, B, C, labels)`` of a continuous-time ``control.StateSpace`` or an ``(A, B, C[, D])`` tuple; D = 0."""
    labels: dict[str, list[str]] = {}
    if isinstance(sys, (tuple, list)):
        if len(sys) not in (3, 4):
            raise DimensionError(f"a plant given as a tuple must be (A, B, C) or (A, B, C, D); got {len(sys)} entries")
        mats, dt = list(sys) + [None] * (4 - len(sys)), 0
    else:
        import control as ct  # here: python-control (0.5-1 s) only for a plant given as its object

        if isinstance(sys, ct.TransferFunction):
            raise ConfigTypeError(
                "the plant must be a control.StateSpace, not a TransferFunction: the controller reads "
                "the plant state x, so its coordinates must be yours (control.ss(G) would choose a "
                "realisation for you)"
            )
        if not isinstance(sys, ct.StateSpace):
            raise ConfigTypeError(
                f"the plant must be a control.StateSpace or an (A, B, C[, D]) tuple; got "
                f"{type(sys).__name__} (a nonlinear plant is given in a config: [plant] states, "
                "dynamics, trim)"
            )
        mats, dt = [sys.A, sys.B, sys.C, sys.D], sys.dt
        for kind, names in (
            ("state_names", sys.state_labels),
            ("input_names", sys.input_labels),
            ("output_names", sys.output_labels),
        ):
            if not all(_DEFAULT_LABEL.match(s) for s in names):
                labels[kind] = list(names)
    if dt not in (0, None):
        raise ConfigError(
            f"the plant must be continuous-time (dt = 0): l1sym samples it at controller Ts itself; got dt = {dt!r}"
        )
    for i, key in enumerate(("A", "B", "C")):
        if isinstance(mats[i], (str, bytes, dict)) or mats[i] is None:
            raise ConfigTypeError(f"plant {key} must be a matrix of real numbers; got {mats[i]!r}")
    D = mats[3]
    if D is not None:
        D = np.asarray(to_plain(D))
        if D.dtype.kind not in "iuf":
            raise ConfigTypeError(f"plant D must be a matrix of real numbers; got {short_repr(D.tolist())}")
        if D.size and np.any(D != 0):
            raise ConfigError(
                "the plant's D must be zero: the design model y = C x has no feed-through "
                f"(paper Eq. 1); got D = {D.tolist()!r}"
            )
    return mats[0], mats[1], mats[2], labels


def _unknown(kwargs: dict[str, Any], known: list[str]) -> None:
    for key in kwargs:
        near = difflib.get_close_matches(key, known, n=1)
        hint = f"; did you mean {near[0]!r}?" if near else f"; the arguments are {', '.join(known)}"
        raise ConfigTypeError(f"Design.from_statespace got an unknown argument {key!r}{hint}")


def _law(law: Any) -> str | None:
    return None if law is None else check_choice(law, "law", law_names())


@dataclasses.dataclass(frozen=True, eq=False)
class Design:
    """One L1 design case: a validated :class:`~l1sym.config.Config`, and what the commands make of it.

    Build it with :meth:`from_config` (a TOML file, a parsed dict or a ``Config``) or
    :meth:`from_statespace` (a ``control.StateSpace`` or arrays).  Each method is one command:

    ======================  ==========================  ===============================================
    method                  command                     returns
    ======================  ==========================  ===============================================
    :meth:`simulate`        ``l1sym simulate --json``   :class:`~l1sym.results.SimulationRun`
    :meth:`check`           ``l1sym check --json``      :class:`~l1sym.results.CheckReport` (attributes)
    :meth:`margins`         ``l1sym margins --json``    :class:`~l1sym.results.MarginsReport` (attributes)
    :meth:`loops`           (behind ``margins``)        :class:`~l1sym.analysis.linearize.LinearLoops`
    :meth:`loop`            (behind ``margins``)        ``control.StateSpace``, the loop at ``u_a``
    :meth:`closed_loop`     (behind ``check``)          ``control.StateSpace``, [r; f1; f2] -> [y; u_a; σ̂]
    :meth:`codegen`         ``l1sym codegen``           :class:`~l1sym.codegen.generate.GeneratedCode`
    :meth:`sweep`           ``l1sym sweep --json``      :class:`~l1sym.simulate.sweep.SweepResult`
    :meth:`tune`            ``l1sym tune --json``       :class:`~l1sym.tune.search.TuneResult`
    ======================  ==========================  ===============================================

    Parameters
    ----------
    config : Config
        The case, as :func:`l1sym.load_config` returns it.
    source : Path, optional
        The file the config was read from (:meth:`from_config` of a path): no method writes over it.

    Raises
    ------
    ConfigTypeError
        ``config`` is not a :class:`~l1sym.config.Config`.

    See Also
    --------
    l1sym.design.graph.ScheduledDesign : the design model as a function of the scheduling variable.

    Examples
    --------
    >>> import l1sym
    >>> design = l1sym.Design.from_config(l1sym.default_config(), law="dcgain")
    >>> design.law
    'dcgain'
    >>> run = design.simulate(t_final=3.0)
    >>> run.result.diverged
    False
    """

    config: Config
    source: Path | None = dataclasses.field(default=None, repr=False)
    """The file the config was read from (:meth:`from_config` of a path): no method writes over it."""
    _scheduled: ScheduledDesign = dataclasses.field(init=False, repr=False)
    """The config's design model (:func:`l1sym.design.build.design_from_config`), built once when the case is made:
    a non-Hurwitz ``A_m``, unplaceable poles, a singular ``H1(0)``, a nonlinear plant without a trim are refused
    here, not at first use."""

    def __post_init__(self):
        require_config(self.config, "Design")
        object.__setattr__(self, "_scheduled", design_from_config(self.config))

    # -- construction ---------------------------------------------------------------------------------

    @classmethod
    def from_config(cls, source: Config | str | os.PathLike | dict, *, law: str | None = None) -> Design:
        """A design from a config: a :class:`~l1sym.config.Config`, a TOML file's path, or a dict shaped like
        a parsed TOML document (``{"plant": {...}, "controller": {...}}``).

        Parameters
        ----------
        source : Config, str, path-like or dict
        law : str, optional
            Overrides ``controller.law``.

        Returns
        -------
        Design

        Raises
        ------
        ConfigError
            The file does not exist or does not parse, or a value is bad (the message names its key).
        ConfigTypeError
            ``source`` is none of the accepted types.
        DimensionError, StabilityError
            Matrices whose shapes do not agree, an ``A_m`` that is not Hurwitz, unplaceable baseline poles.
        """
        path = None
        if isinstance(source, Config):
            config = source
        elif isinstance(source, (str, os.PathLike)):
            config = load_config(source)
            path = Path(source)
        elif isinstance(source, dict):
            config = config_from_dict(to_plain(source), source=str(source.get("name", "config")))
        else:
            raise ConfigTypeError(
                f"Design.from_config needs a Config, a path to a TOML file or a dict of its tables; "
                f"got {type(source).__name__}"
            )
        return cls(config.with_law(law) if law is not None else config, source=path)

    @classmethod
    def from_statespace(
        cls,
        sys: Any,
        *,
        baseline_poles=None,
        Ts: float | None = None,
        law: str | None = None,
        omega_matched: float | None = None,
        omega_unmatched: float | None = None,
        L_p=None,
        filter_order=None,
        B_2=None,
        state_names=None,
        input_names=None,
        output_names=None,
        units: dict[str, str] | None = None,
        name: str = "statespace",
        controller: dict[str, Any] | None = None,
        **tables: dict[str, Any],
    ) -> Design:
        """A design from a python-control plant ``xdot = A x + B u, y = C x`` (or the arrays).

        With ``baseline_poles`` the system is the open-loop plant ``(A_p, B_1, C)`` and the baseline is
        placed (``k_x = place(A_p, B_1, poles)``, ``A_m = A_p - B_1 k_x``); without, its ``A`` is taken as
        ``A_m``, a closed loop with the baseline already in it (it must be Hurwitz).

        Parameters
        ----------
        sys : control.StateSpace or tuple
            Continuous time, ``D = 0``; or ``(A, B, C)`` / ``(A, B, C, D)``.  Its state, input and output
            labels, when they are not python-control's defaults, become the names of the states, inputs
            and outputs.
        baseline_poles : list of complex, optional
            The desired baseline closed-loop poles (conjugates both listed).
        Ts, law, omega_matched, omega_unmatched, L_p, filter_order : optional
            The ``[controller]`` keys (docs/config.rst); None leaves the default.
        B_2, state_names, input_names, output_names, units : optional
            The further ``[plant]`` keys.
        name : str
            The case's name (headers, summaries).
        controller : dict, optional
            Further ``[controller]`` keys.
        **tables : dict
            Other tables of a config by name: ``uncertainty``, ``reference``, ``simulation``, ``check``, ...,
            each a dict of its keys, e.g. ``uncertainty={"f1": 0.05}``.

        Returns
        -------
        Design

        Raises
        ------
        ConfigError
            A bad value; the message names its config key (``controller.Ts``, ``plant.baseline_poles``).
        ConfigTypeError
            ``sys`` is not a StateSpace or a tuple of arrays, or an argument is unknown.
        DimensionError
            Shapes that do not agree.
        StabilityError
            ``A_m`` (the system itself, without ``baseline_poles``) not Hurwitz, or unstable baseline poles.
        """
        A, B, C, labels = _matrices(sys)
        plant: dict[str, Any] = {"B_1": B, "C": C}
        if baseline_poles is None:
            plant["A_m"] = A
        else:
            plant.update(A_p=A, baseline_poles=_poles(baseline_poles))
        given = dict(B_2=B_2, state_names=state_names, input_names=input_names, output_names=output_names, units=units)
        plant.update({**labels, **{k: v for k, v in given.items() if v is not None}})
        if controller is not None and not isinstance(controller, dict):
            raise ConfigTypeError(f"controller must be a dict of [controller] keys; got {controller!r}")
        ctrl = dict(controller or {})
        args = dict(
            law=law,
            Ts=Ts,
            omega_matched=omega_matched,
            omega_unmatched=omega_unmatched,
            L_p=L_p,
            filter_order=filter_order,
        )
        twice = [k for k, v in args.items() if v is not None and k in ctrl]
        if twice:  # neither may silently win over the other
            raise ConfigError(
                f"controller key(s) {', '.join(twice)} given twice, as an argument and in controller=; give each once"
            )
        ctrl.update({k: v for k, v in args.items() if v is not None})
        others = [f.name for f in dataclasses.fields(Config) if f.name not in ("name", "plant", "controller")]
        _unknown(
            {k: v for k, v in tables.items() if k not in others},
            ["baseline_poles", *_CONTROLLER_KEYS, *_PLANT_KEYS, "name", "controller", *others],
        )
        doc = {"name": name, "plant": plant, "controller": ctrl, **tables}
        config = config_from_dict(to_plain(doc), source=name if isinstance(name, str) else "statespace")
        try:
            return cls(config)
        except StabilityError as exc:
            if baseline_poles is not None:
                raise
            raise StabilityError(
                f"{exc} (without baseline_poles the system is taken as A_m, the closed loop with "
                "the baseline in it; for an open-loop plant give baseline_poles=[...])"
            ) from None

    def with_law(self, law: str) -> Design:
        """The same design with another adaptive law (``none``, ``matched``, ``original``, ``dcgain``)."""
        return Design(self.config.with_law(_law(law)), source=self.source)

    # -- what it is -------------------------------------------------------------------------------------

    @property
    def name(self) -> str:
        """The case's name."""
        return self.config.name

    @property
    def law(self) -> str:
        """The config's adaptive law (the default of every method's ``law``)."""
        return self.config.controller.law

    @property
    def Ts(self) -> float:
        """The controller's sample time, s."""
        return self.config.controller.Ts

    @property
    def model(self) -> DesignModel:
        """The :class:`~l1sym.design.model.DesignModel` (``A_m``, ``B_1``, ``C``, ``B_2``, ``K_r``, ``H1_dc``, and
        ``A_p``, ``k_x`` with a baseline); a scheduled design's at its nominal point."""
        return self._scheduled.nominal

    def controller(self, law: str | None = None) -> Controller:
        """The :class:`~l1sym.step.builder.Controller` of ``law`` (default: the config's): ``.step`` is the
        ``casadi.Function`` the simulator steps and the C code computes."""
        return controller_from_config(self.config, _law(law), design=self._scheduled)

    def __repr__(self) -> str:
        M = self.config.plant
        return f"Design({self.name!r}, n={M.n}, m={M.m}, law={self.law!r}, Ts={self.Ts:g})"

    def _repr_html_(self) -> str:
        """In a notebook: the law, Ts, the design matrices with the plant's names, and the zeros of ``H1`` (the
        non-minimum-phase ones marked, as ``check`` classifies them)."""
        design = self._scheduled
        model = design.nominal
        zeros = h1_zeros(model, axis_rtol=self.config.check.axis_rtol)
        with warnings.catch_warnings():  # its caveats are in the verdict's evidence, shown in the table
            warnings.simplefilter("ignore")
            a5 = assumption_5(zeros)
        plant = self.config.plant
        if plant.nonlinear is not None:
            where = "the Jacobians at the trim"
        elif design.scheduled:
            where = f"scheduled on {design.variable}: the model at {design.variable} = {design.p_nominal:g}"
        else:
            where = None
        return design_html(
            name=self.name,
            law=self.law,
            Ts=self.Ts,
            model=model,
            names=plant_names(plant),
            zeros=zeros["zeros"],
            nmp=zeros["classification"].unstable,
            a5_holds=a5.holds,
            a5_evidence=a5.evidence,
            where=where,
        )

    # -- the commands ---------------------------------------------------------------------------------

    def simulate(
        self,
        law: str | None = None,
        *,
        t_final: float | None = None,
        decimate: int = 1,
        x0=None,
        integrator: str | None = None,
        backend: str | None = None,
        reference: bool = True,
        sil: str | None = None,
    ) -> SimulationRun:
        """Run the sampled-data closed loop (``l1sym simulate``).

        Parameters
        ----------
        law : str, optional
            Default: the config's.
        t_final : float, optional
            Overrides ``simulation.t_final``, s.
        decimate : int
            Keep every ``decimate``-th sample.
        x0, integrator, backend : optional
            Override ``simulation.x0``, ``simulation.integrator``, ``simulation.backend``.
        reference : bool
            Fly the L1 reference system beside the run (rows ``x_ref``, ``u_ref``, ``metrics.bound_ratio`` and the
            theorem's ``bounds``: :mod:`l1sym.analysis.bounds`), as ``l1sym simulate --json`` does.
        sil : {'double', 'float'}, optional
            Step the generated C of that floating type in the closed loop instead of the Python step (the
            command's ``--sil --real``; :mod:`l1sym.codegen.sil`); ``info['controller']`` is then ``'c'``.

        Returns
        -------
        SimulationRun
            The rows ``t``, ``y``, ``r``, ``u_a``, ``sigma_hat``, ``x``, ``u`` (``x_ref``, ``u_ref``) and the
            ``metrics``: the keys of the command's JSON (``run.as_dict()``, ``run.to_json(path)``, ``run.summary()``).

        Raises
        ------
        ConfigError
            A bad override (the message names its key, ``simulation.t_final``) or a run too long to hold.
        """
        if integrator is not None:
            check_choice(integrator, "integrator", INTEGRATORS, parameter=True)
        changes = {
            k: v for k, v in (("t_final", t_final), ("x0", x0), ("integrator", integrator), ("backend", backend))
        }
        changes = {k: v for k, v in changes.items() if v is not None}
        config = self.config.replace(simulation=changes) if changes else self.config
        law = _law(law) or config.controller.law
        check_run_size(config, decimate)
        start = time.perf_counter()
        external = None if sil is None else SILStep(check_choice(sil, "sil", SIL_REALS, parameter=True))
        wanted = ("desired", "reference") if as_flag(reference, "reference") else ("desired",)
        result = simulate_config(
            config, law, decimate=decimate, design=self._scheduled, external=external, deviations=wanted
        )
        wall = time.perf_counter() - start
        head, tail = run_record(config, self._scheduled, law, result)
        rows = {}
        if as_flag(reference, "reference"):
            ref_rows, bound_metrics, bounds = run_bounds(config, law, result, design=self._scheduled)
            rows = ref_rows or {}
            tail["metrics"].update(bound_metrics)
            tail = {**tail, "bounds": bounds}
        return SimulationRun(result=result, head=head, tail=tail, t0=config.reference.t0, wall_s=wall, rows=rows)

    def check(
        self,
        laws=None,
        *,
        at: float | None = None,
        nominal: bool = False,
        t: float = 0.0,
        x=None,
        allow_jump: bool = False,
    ) -> CheckReport:
        """Assumptions 1-5, zeros, sampling and per-law internal stability: ``l1sym check --json``.

        Parameters
        ----------
        laws : list of str, optional
            Default: ``check.laws`` (every law).
        at : float, optional
            A scheduled design frozen at p = ``at``.
        nominal : bool
            The design model alone (no uncertainty).
        t, x : optional
            The operating point: time and (absolute) plant state; default the closed loop's equilibrium.
        allow_jump : bool
            Linearise even where the operating point is on a jump of the plant's expressions (a
            :class:`~l1sym.errors.ConfigError` otherwise; docs/semantics.rst, *Jumps in the linearised loop*).

        Returns
        -------
        CheckReport
            The document as attributes (``.laws["dcgain"].internally_stable``, ``.nmp_zeros``, ...; ``inf``
            unbounded, ``None`` not computed, prose in ``notes``); ``.to_dict()`` is the JSON (docs/json.rst,
            ``check``), ``report["laws"]`` its entry.

        Examples
        --------
        >>> import l1sym
        >>> report = l1sym.Design.from_config(l1sym.default_config()).check(["dcgain"])
        >>> report
        CheckReport('seed-siso', laws=[dcgain])
        >>> report.laws["dcgain"].internally_stable, report.nmp_zeros.size
        (True, 0)
        """
        config = self.config if laws is None else self.config.replace(check={"laws": as_laws(laws)})
        return CheckReport.of(check_config(config, at=at, nominal=nominal, t=t, x=x, allow_jump=allow_jump))

    def margins(
        self,
        laws=("original", "dcgain"),
        *,
        break_: str = "adaptive",
        verify: bool = False,
        at: float | None = None,
        nominal: bool = False,
        t: float = 0.0,
        x=None,
        allow_jump: bool = False,
    ) -> MarginsReport:
        """Gain, phase, delay and disk margins of each law's loop: ``l1sym margins --json``.

        Parameters
        ----------
        laws : list of str
        break_ : {'adaptive', 'actuator', 'output'}
            Where the loop is opened (the command's ``--break``): at the adaptive signal ``u_a``, at the
            actuator (the total command, baseline included) or at the measured output.
        verify : bool
            Re-check every margin by a second method (``verification`` per law).
        at, nominal, t, x, allow_jump : optional
            As for :meth:`check`.

        Returns
        -------
        MarginsReport
            The document as attributes (``.laws[law].gain_margin``, ``.phase_margin_deg``, ...; unbounded
            ``inf``); ``.to_dict()`` is the JSON (docs/json.rst, ``margins``).

        Raises
        ------
        ConfigError
            An unknown break, or a break the config cannot have (``actuator`` without a baseline).
        """
        check_choice(break_, "break_", LOOP_BREAKS, parameter=True)
        return MarginsReport.of(
            margins_config(
                self.config,
                as_laws(laws),
                verify=as_flag(verify, "verify"),
                loop_break=break_,
                at=at,
                nominal=nominal,
                t=t,
                x=x,
                allow_jump=allow_jump,
            )
        )

    def loops(
        self,
        law: str | None = None,
        *,
        at: float | None = None,
        nominal: bool = False,
        t: float = 0.0,
        x=None,
        allow_jump: bool = False,
    ) -> LinearLoops:
        """The linearised sampled-data loops of ``law`` (:class:`~l1sym.analysis.linearize.LinearLoops`).

        Parameters
        ----------
        law : str, optional
        at, nominal, t, x, allow_jump : optional
            As for :meth:`check` (``at``: a scheduled design frozen there, default its nominal p).

        Returns
        -------
        LinearLoops
            ``.loop_at_input()`` and ``.closed_loop()`` are ``control.StateSpace`` with ``dt = Ts``.
        """
        return linearize_config(self.config, _law(law), nominal=nominal, p=at, t=t, x=x, allow_jump=allow_jump)

    def loop(self, law: str | None = None, **point):
        """``L(z)``, the loop broken at the plant input ``u_a`` (negative feedback), a ``control.StateSpace``;
        ``point`` as for :meth:`loops`.  Its margins are ``l1sym.allmargin(L)``."""
        return self.loops(law, **point).loop_at_input()

    def closed_loop(self, law: str | None = None, **point):
        """The closed loop ``[r; f1; f2] -> [y; u_a; sigma_hat]``, a ``control.StateSpace`` with ``dt = Ts``;
        ``point`` as for :meth:`loops`."""
        return self.loops(law, **point).closed_loop()

    def codegen(
        self,
        out_dir: str | os.PathLike,
        *,
        law: str | None = None,
        prefix: str = "l1",
        real: str = "double",
        form: str = "graph",
        target: str = "host",
        force: bool = False,
        allow_unstable: bool = False,
    ) -> GeneratedCode:
        """Write the controller step's C99 into ``out_dir`` (``l1sym codegen``; docs/c_api.rst).

        Parameters
        ----------
        out_dir : str or path-like
            Created if missing; files l1sym did not write are not overwritten without ``force``, and the
            config file this design was read from (:attr:`source`) never.
        law, prefix, real, form, target, force, allow_unstable :
            As the command's options.

        Returns
        -------
        GeneratedCode
            The paths written (``.files``), the measured stack, the strict compiles' verdicts.
        """
        if not isinstance(out_dir, (str, os.PathLike)) or not str(out_dir):
            raise ConfigTypeError(f"out_dir must be a directory path; got {out_dir!r}", parameter="out_dir")
        return generate_config(
            self.config,
            Path(out_dir),
            law=_law(law),
            prefix=prefix,
            real=real,
            form=form,
            target=target,
            force=as_flag(force, "force"),
            allow_unstable=as_flag(allow_unstable, "allow_unstable"),
            inputs=[self.source] if self.source is not None else (),
        )

    def sweep(
        self,
        spec,
        *,
        executor: str = "serial",
        workers: int | None = None,
        progress: bool = False,
        sil: str | None = None,
    ) -> SweepResult:
        """Monte Carlo draws and grids (``l1sym sweep``; the spec's keys in docs/config.rst).

        Parameters
        ----------
        spec : SweepSpec, dict or path
            A spec object, a dict of its TOML keys, or a spec file.
        executor : {'serial', 'process', 'dask'}
            ``serial`` by default here (the command's default is ``process``).
        workers : int, optional
        progress : bool
            A progress bar on stderr.
        sil : {'double', 'float'}, optional
            Every run steps the generated C of that type (the command's ``--sil --real``).

        Returns
        -------
        SweepResult
            ``.runs`` (per-run metrics), ``.summary``, ``.info``: the command's JSON.
        """
        if isinstance(spec, dict):
            spec = sweep_spec_from_dict(to_plain(spec), default_law=self.law)
        elif isinstance(spec, (str, os.PathLike)):
            spec = load_sweep_spec(spec, default_law=self.law)
        elif not isinstance(spec, SweepSpec):
            raise ConfigTypeError(f"spec must be a SweepSpec, a dict of its keys or a path; got {type(spec).__name__}")
        return run_sweep(
            self.config,
            spec,
            executor=executor,
            workers=workers,
            progress=as_flag(progress, "progress"),
            external=None if sil is None else SILStep(check_choice(sil, "sil", SIL_REALS, parameter=True)),
        )

    def tune(self, spec, *, executor: str = "serial", workers: int | None = None, progress: bool = False) -> TuneResult:
        """The filter bandwidths, ``L_p``, ``Ts`` and filter order that optimise the spec's objective subject to its
        requirements (``l1sym tune``; the spec's keys in docs/config.rst, *Tune spec*).

        Parameters
        ----------
        spec : TuneSpec, dict or path
            A spec object, a dict of its TOML keys, or a spec file.
        executor : {'serial', 'process', 'dask'}
            The global stage's batch (``serial`` by default here; the command's default is ``process``).
        workers : int, optional
        progress : bool
            Progress bars on stderr.

        Returns
        -------
        TuneResult
            ``.laws`` (per law: ``best``, ``met``, ``method``, ``active``, ``binding``, ``front``), ``.path``,
            ``.as_dict()`` (the command's JSON); :func:`l1sym.tune.apply_point` turns an optimum into a config.
        """
        n = self.config.plant.n
        if isinstance(spec, dict):
            spec = tune_spec_from_dict(to_plain(spec), default_law=self.law, n=n)
        elif isinstance(spec, (str, os.PathLike)):
            spec = load_tune_spec(spec, default_law=self.law, n=n)
        elif not isinstance(spec, TuneSpec):
            raise ConfigTypeError(f"spec must be a TuneSpec, a dict of its keys or a path; got {type(spec).__name__}")
        return tune_config(
            self.config, spec, executor=executor, workers=workers, progress=as_flag(progress, "progress")
        )
