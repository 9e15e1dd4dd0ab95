"""l1sym: L1 adaptive augmentation with the inverse-DC-gain law, as one CasADi graph.

One design (:mod:`l1sym.design`) and one true plant (:mod:`l1sym.plant`) give one controller step
(:mod:`l1sym.step`); from them l1sym makes a sampled-data simulator and sweeps
(:mod:`l1sym.simulate`), linearised loops and their analyses -- zeros, assumptions, internal
stability, margins (:mod:`l1sym.analysis`) -- and C99 code of the same step (:mod:`l1sym.codegen`).
The configuration (:mod:`l1sym.config`) is parsed once into frozen, checked tables that every layer trusts.

:class:`Design` (:mod:`l1sym.api`) is the front door: a case from a config or a ``control.StateSpace``, with
one method per command (``simulate``, ``check``, ``margins``, ``loops``, ``codegen``, ``sweep``).

The names below are loaded when first used (PEP 562): ``import l1sym`` itself loads nothing but this file,
``l1sym.load_config`` the config package alone, ``l1sym.Design`` what a design needs.
``l1sym.simulate`` is the simulation subpackage; its single-run function is :func:`simulate_loop`.
"""

from ._startup import guard as _guard_startup

_guard_startup()  # before numpy, SciPy and CasADi: a Ctrl-C while they load is one line

import importlib as _importlib  # noqa: E402

from ._version import __version__  # noqa: E402

#: Public name -> the module that defines it (imported on first use).
_EXPORTS = {
    "L1symError": "l1sym.errors",
    "ConfigError": "l1sym.errors",
    "ConfigTypeError": "l1sym.errors",
    "LoopTypeError": "l1sym.errors",
    "DimensionError": "l1sym.errors",
    "ExpressionError": "l1sym.errors",
    "RealisationError": "l1sym.errors",
    "StabilityError": "l1sym.errors",
    "InternalError": "l1sym.errors",
    "SamplingWarning": "l1sym.errors",
    "UnstableRealisationWarning": "l1sym.errors",
    "Config": "l1sym.config",
    "default_config": "l1sym.config",
    "load_config": "l1sym.config",
    "loads_config": "l1sym.config",
    "Design": "l1sym.api",
    "DesignModel": "l1sym.design.model",
    "design_model": "l1sym.design.model",
    "design_model_from_config": "l1sym.design.build",
    "baseline_gain": "l1sym.design.model",
    "unmatched_basis": "l1sym.design.model",
    "Adaptation": "l1sym.design.adaptation",
    "design_adaptation": "l1sym.design.adaptation",
    "zoh_matrices": "l1sym.zoh",
    "Block": "l1sym.design.blocks",
    "lowpass": "l1sym.design.blocks",
    "LAWS": "l1sym.design.laws",
    "Law": "l1sym.design.laws",
    "LawBlock": "l1sym.design.laws",
    "build_law": "l1sym.design.laws",
    "register_law": "l1sym.design.laws",
    "unregister_law": "l1sym.design.laws",
    "Controller": "l1sym.step.builder",
    "build_controller": "l1sym.step.builder",
    "controller_from_config": "l1sym.step.builder",
    "Uncertainty": "l1sym.plant.signals",
    "uncertainty_from_config": "l1sym.plant.signals",
    "reference_samples": "l1sym.plant.signals",
    "TruePlant": "l1sym.plant.true_plant",
    "true_plant": "l1sym.plant.true_plant",
    "true_plant_from_config": "l1sym.plant.true_plant",
    "SimulationResult": "l1sym.simulate.closed_loop",
    "simulate_loop": "l1sym.simulate.closed_loop",
    "simulate_config": "l1sym.simulate.closed_loop",
    "run_metrics": "l1sym.simulate.metrics",
    "step_metrics": "l1sym.simulate.metrics",
    "SimulationRun": "l1sym.results",
    "CheckReport": "l1sym.results",
    "MarginsReport": "l1sym.results",
    "transmission_zeros": "l1sym.zeros",
    "l1_norm": "l1sym.analysis.l1norm",
    "check_config": "l1sym.analysis.check",
    "loop_margins": "l1sym.analysis.margins",
    "margins_config": "l1sym.analysis.margins",
    "allmargin": "l1sym.analysis.allmargin",
    "generate": "l1sym.codegen.generate",
    "generate_config": "l1sym.codegen.generate",
}

#: The subpackages and modules reachable as attributes (``l1sym.simulate``, ``l1sym.analysis``, ...).
_SUBMODULES = (
    "analysis",
    "api",
    "cli",
    "codegen",
    "config",
    "design",
    "errors",
    "io",
    "plant",
    "results",
    "simulate",
    "step",
    "tolerances",
    "zeros",
    "zoh",
)

__all__ = ["__version__", *_EXPORTS, "simulate"]


def __getattr__(name: str):
    """Import what a public name needs the first time it is asked for (PEP 562)."""
    if name in _EXPORTS:
        value = getattr(_importlib.import_module(_EXPORTS[name]), name)
    elif name in _SUBMODULES:
        value = _importlib.import_module(f"{__name__}.{name}")
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_EXPORTS, *_SUBMODULES})
