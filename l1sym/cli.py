"""``l1sym`` command line: argparse and dispatch only (SPEC §6, §7).

The contract every command keeps:

* exit 0: done (a run that diverged is a result, reported as such);
* exit 2: bad input -- one line on stderr naming the field or argument, what was expected and what
  was found; nothing written;
* exit 3: an internal failure -- one line (``internal error: ...; run with --debug for the
  traceback``); nothing written;
* exit 130 / 143: interrupted by SIGINT / SIGTERM; nothing written, no temporary left.

No command exits 1, and a traceback appears only with ``--debug``.  Outputs are all or nothing
(:class:`l1sym.io.files.Outputs`): every target is checked before any work, written to a temporary
beside it, and renamed into place when all of the command's outputs succeeded.

The library's messages name a function's parameters; an error about one carries it
(:attr:`l1sym.errors.L1symError.parameter`) and the command line says the flag it came from instead
(:data:`FLAGS`: ``decimate`` is ``--decimate``, ``loop_break`` is ``--break``).

Start-up: this module imports the standard library and four light modules of l1sym only (:mod:`l1sym.choices`
for the choices the parser offers, :mod:`l1sym.errors`, :mod:`l1sym.formats`, :mod:`l1sym._startup`), so
``l1sym --help``, a command's ``--help`` and a bad argument cost Python and argparse alone; the parser's
converters make Python numbers.  Each command runs in its own module of :mod:`l1sym.commands` (``handle(args,
out)``), which imports what that command needs at its top; :func:`main` imports the chosen command's module after
parsing, by name (:data:`COMMANDS`) -- the one lazy import of the command line.
"""

from __future__ import annotations

import argparse
import importlib
import math
import os
import re
import signal
import sys
import threading
import traceback
import warnings

from ._startup import console_script, release
from .choices import EXECUTORS, LOOP_BREAKS, TARGET_NAMES, law_names
from .errors import (
    EXIT_BAD_INPUT,
    EXIT_INTERNAL,
    EXIT_PIPE,
    InternalError,
    L1symError,
    Terminated,
    UsageError,
)
from .formats import shorten

__all__ = ["main", "build_parser", "FLAGS", "COMMANDS"]

#: The commands, in the order ``l1sym --help`` lists them; ``name`` runs in the module ``l1sym.commands.<name>``.
COMMANDS = ("simulate", "check", "margins", "codegen", "sweep", "tune", "report")


#: Per command: the library's parameter -> the option the command line gave it through.
FLAGS = {
    "simulate": {"decimate": "--decimate"},
    "check": {"at": "--at", "t": "--at-time", "x": "--at-state", "nominal": "--nominal", "allow_jump": "--allow-jump"},
    "margins": {
        "at": "--at",
        "t": "--at-time",
        "x": "--at-state",
        "nominal": "--nominal",
        "allow_jump": "--allow-jump",
        "loop_break": "--break",
    },
    "codegen": {
        "out_dir": "--out",
        "prefix": "--prefix",
        "real": "--real",
        "form": "--form",
        "target": "--target",
        "force": "--force",
        "allow_unstable": "--allow-unstable",
    },
    "sweep": {
        "laws": "--laws",
        "draws": "--draws",
        "decimate": "--decimate",
        "executor": "--executor",
        "workers": "--workers",
        "scheduler": "--scheduler",
        "connect_timeout": "--connect-timeout",
    },
    "tune": {"executor": "--executor", "workers": "--workers", "scheduler": "--scheduler"},
    "report": {"out_dir": "--out", "analysis_dir": "--analysis", "only": "--only", "workers": "--workers"},
}


def flag_text(command: str, exc: L1symError) -> str:
    """The message of ``exc`` as the command line says it.  When it is about a parameter of the command's function
    (``exc.parameter``), that parameter where it leads the message (``decimate 5 keeps ...``) becomes its flag, and
    so do ``name=True`` (a boolean parameter asked for: ``force=True`` is ``--force``) and every
    mention of a parameter whose name cannot be a word of the prose (``loop_break``, ``out_dir``)."""
    text = " ".join(str(exc).split())
    flags = FLAGS.get(command, {})
    if exc.parameter is None or not flags:
        return text
    if exc.parameter in flags:
        name = re.escape(exc.parameter)
        text = re.sub(rf"^{name}(?=[ :])", flags[exc.parameter], text)
    for name, flag in flags.items():
        text = text.replace(f"{name}=True", flag)  # a boolean parameter asked for: its switch
        if "_" in name:
            text = re.sub(rf"(?<![\w.\[-]){re.escape(name)}(?![\w\[])", flag, text)
    return text


class _Choices:
    """An option's choices (of :mod:`l1sym.choices`), read when a value is checked or the help is shown, not when
    the parser is built: a law registered after :func:`build_parser` (:func:`l1sym.design.laws.register_law`) is a
    choice too.  Give the option a ``metavar`` (argparse lists the choices of one without it while building the
    parser) and ``%(choices)s`` in its help."""

    def __init__(self, load):
        self._load, self._values = load, None

    def _get(self) -> tuple:
        if self._values is None:
            self._values = tuple(self._load())
        return self._values

    def __contains__(self, value) -> bool:
        return value in self._get()

    def __iter__(self):
        return iter(self._get())

    def __len__(self) -> int:
        return len(self._get())


def _law_choices():
    return law_names()  # read when asked: a law registered after the parser was built is a choice too


def _break_choices():
    return LOOP_BREAKS


def _target_choices():
    return TARGET_NAMES


def _executor_choices():
    return EXECUTORS


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (the contract's exit 2), not usage plus message."""

    def error(self, message: str):
        raise UsageError(f"{self.prog}: error: {shorten(message)} (see {self.prog.split()[0]} --help)")


def _laws(text: str) -> list[str]:
    laws = [v.strip() for v in text.split(",") if v.strip()]
    if not laws:
        raise argparse.ArgumentTypeError(f"expected a comma-separated list of laws; got {text!r}")
    for law in laws:
        if law not in law_names():
            raise argparse.ArgumentTypeError(f"unknown law {law!r}; choose from {', '.join(law_names())}")
    return laws


def _count(lo: int):
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number >= {lo}; got {shorten(text, 40)!r}") from None
        if v < lo:
            raise argparse.ArgumentTypeError(f"expected a whole number >= {lo}; got {v}")
        return v

    return parse


def _real(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number; got {shorten(text, 40)!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"expected a finite number; got {text!r}")
    return v


def _time(text: str) -> float:
    v = _real(text)
    if v < 0:
        raise argparse.ArgumentTypeError(f"expected a time >= 0 s (a run starts at t = 0); got {text!r}")
    return v


def _state(text: str) -> tuple[float, ...]:
    """``--at-state``: Python floats (the parser imports no NumPy; the command makes the array)."""
    parts = text.split(",") if "," in text else text.split()
    if any(not s.strip() for s in parts):
        raise argparse.ArgumentTypeError(f"expected numbers separated by commas, none empty; got {shorten(text, 60)!r}")
    try:
        v = tuple(float(s) for s in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected numbers separated by commas; got {shorten(text, 60)!r}") from None
    if not v or not all(math.isfinite(x) for x in v):
        raise argparse.ArgumentTypeError(f"expected finite numbers separated by commas; got {shorten(text, 60)!r}")
    return v


# -- the commands ---------------------------------------------------------------------------------


# -- the parser -----------------------------------------------------------------------------------


def _config_arg(p):
    p.add_argument("config", nargs="?", help="TOML case (default: the built-in seed SISO case)")


def _cache_arg(p):
    p.add_argument(
        "--no-cache",
        action="store_true",
        help="build compiled loops privately, neither reading nor writing the compile cache "
        "($L1SYM_CACHE_DIR, else ~/.cache/l1sym)",
    )


def _point_args(p):
    p.add_argument("--at", type=_real, metavar="P", help="a scheduled config: analyse the design frozen at p = P only")
    p.add_argument(
        "--at-time",
        type=_time,
        default=0.0,
        metavar="T",
        help="freeze the plant's time-varying parts at t = T s (default 0)",
    )
    p.add_argument(
        "--at-state",
        type=_state,
        metavar="X1,X2,...",
        help="linearise at this plant state (default: the closed loop's equilibrium for r = 0)",
    )
    p.add_argument("--nominal", action="store_true", help="analyse the design model, the uncertainty excluded")
    p.add_argument(
        "--allow-jump",
        action="store_true",
        help="linearise even where the operating point is on a jump of the plant's expressions (a step, comparison, "
        "sign, floor at its threshold; refused otherwise), with the side the expression takes there",
    )


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="l1sym", description="L1 adaptive controllers with the inverse-DC-gain law", allow_abbrev=False
    )
    parser.add_argument("--debug", action="store_true", help="print the traceback of an internal error")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    _add = sub.add_parser

    def add_parser(name, **kwargs):  # no abbreviated options: --jsn must not mean --json
        return _add(name, allow_abbrev=False, **kwargs)

    sub.add_parser = add_parser  # type: ignore[method-assign]  # every command's parser: no abbreviations

    _add_simulate(sub)
    _add_check(sub)
    _add_margins(sub)
    _add_codegen(sub)
    _add_sweep(sub)
    _add_tune(sub)
    _add_report(sub)
    return parser


def _add_simulate(sub) -> None:
    """The ``l1sym simulate`` sub-command's options."""
    sim = sub.add_parser("simulate", help="run the sampled-data closed loop")
    _config_arg(sim)
    sim.add_argument(
        "--law", choices=_Choices(_law_choices), metavar="LAW", help="override controller.law (%(choices)s)"
    )
    sim.add_argument(
        "--json",
        metavar="FILE",
        help="write t, y, r, u_a, sigma_hat, x, u, the reference system's x_ref, u_ref and metrics",
    )
    sim.add_argument("--npz", metavar="FILE", help="write the same arrays in numpy's .npz format (np.load)")
    sim.add_argument(
        "--mat",
        metavar="FILE.mat",
        help="write the same as one MATLAB struct 'run' (MAT-file version 5; docs: json.rst)",
    )
    sim.add_argument(
        "--plot", metavar="FILE.png", help="plot y, u_a and sigma_hat (PNG, or SVG or PDF as the name says)"
    )
    sim.add_argument(
        "--decimate",
        type=_count(1),
        default=1,
        metavar="K",
        help="keep every K-th sample only (memory ~ samples / K; metrics of every sample all the same)",
    )
    _sil_args(sim)
    _cache_arg(sim)


def _add_check(sub) -> None:
    """The ``l1sym check`` sub-command's options."""
    chk = sub.add_parser("check", help="assumptions 1-5, zeros, sampling and per-law internal stability")
    _config_arg(chk)
    chk.add_argument("--laws", type=_laws, metavar="L1,L2", help="laws to check (default: check.laws, every law)")
    chk.add_argument("--json", metavar="FILE", help="write the check as JSON (docs: json.rst)")
    chk.add_argument(
        "--plot", metavar="FILE.png", help="pole-zero map of the laws' closed loops (PNG, SVG or PDF by the name)"
    )
    _point_args(chk)


def _add_margins(sub) -> None:
    """The ``l1sym margins`` sub-command's options."""
    mar = sub.add_parser("margins", help="gain, phase, delay and disk margins, with the requirement verdicts")
    _config_arg(mar)
    mar.add_argument("--laws", type=_laws, metavar="L1,L2", help="laws (default: original,dcgain)")
    mar.add_argument(
        "--break",
        dest="loop_break",
        choices=_Choices(_break_choices),
        default="adaptive",
        metavar="BREAK",
        help="where the loop is broken (%(choices)s): adaptive (u_a, default), actuator (the total plant input) or "
        "output (y)",
    )
    mar.add_argument("--json", metavar="FILE", help="write the margins as JSON (docs: json.rst)")
    mar.add_argument(
        "--plot", metavar="FILE.png", help="Bode and Nyquist of the laws' loops overlaid (PNG, SVG or PDF by the name)"
    )
    mar.add_argument(
        "--channel",
        metavar="NAME",
        help="with --plot and m > 1: draw this channel only (its input name, or output name at --break output, "
        "or its 0-based index; default: every channel)",
    )
    mar.add_argument("--verify", action="store_true", help="check every margin by a second method; exit 3 if one fails")
    _point_args(mar)


def _add_codegen(sub) -> None:
    """The ``l1sym codegen`` sub-command's options."""
    gen = sub.add_parser("codegen", help="C99 code of the controller step (the simulator's own Function)")
    _config_arg(gen)
    gen.add_argument("--out", required=True, metavar="DIR", help="directory for <prefix>.c, .h, example, Makefile")
    gen.add_argument("--prefix", default="l1", help="C prefix: foo gives foo_step, FOO_NX (default: l1)")
    gen.add_argument("--real", choices=("double", "float"), default="double", help="floating type (default double)")
    gen.add_argument(
        "--form",
        choices=("graph", "fused"),
        default="graph",
        help="graph: CasADi's code of the step Function (default); fused: dense matrices of its Jacobians",
    )
    gen.add_argument(
        "--law", choices=_Choices(_law_choices), metavar="LAW", help="override controller.law (%(choices)s)"
    )
    gen.add_argument(
        "--target",
        choices=_Choices(_target_choices),
        default="host",
        metavar="TARGET",
        help="host (default); fmu: also <prefix>.fmu, an FMI 2.0 co-simulation FMU (docs: fmu.rst); or a Cortex-M: "
        "cross-compiled and run in QEMU when the toolchain is there (%(choices)s)",
    )
    gen.add_argument("--force", action="store_true", help="overwrite files in --out that l1sym did not generate")
    gen.add_argument(
        "--allow-unstable", action="store_true", help="generate an internally unstable law (its header says so)"
    )


def _sil_args(parser) -> None:
    """``--sil`` and ``--real``: the generated C in the loop instead of the Python step."""
    parser.add_argument(
        "--sil",
        action="store_true",
        help="step the generated C (host build, through the compile cache) in the closed loop instead of the "
        "Python step (info.controller = 'c')",
    )
    parser.add_argument("--real", choices=("double", "float"), help="the --sil build's floating type (default double)")


def _add_sweep(sub) -> None:
    """The ``l1sym sweep`` sub-command's options."""
    swp = sub.add_parser("sweep", help="Monte Carlo and grid sweeps, batched and parallel")
    _config_arg(swp)
    swp.add_argument("--spec", required=True, metavar="SWEEP.toml", help="what to draw and what to grid")
    swp.add_argument("--laws", type=_laws, metavar="L1,L2", help="override the spec's laws")
    swp.add_argument("--draws", type=_count(1), help="override the spec's draws per grid point")
    swp.add_argument(
        "--executor",
        choices=_Choices(_executor_choices),
        default="process",
        metavar="EXECUTOR",
        help="process pool (default), serial, or Dask distributed (--scheduler): %(choices)s",
    )
    swp.add_argument(
        "--workers",
        type=_count(1),
        help="processes computing, this one included (default: the number of cores; never more than the sweep's "
        "tasks, more than the cores only as asked, said in info.executor_note); a sweep too small to pay for them "
        "runs in this process and says so",
    )
    swp.add_argument("--scheduler", metavar="ADDRESS", help="Dask scheduler, e.g. tcp://127.0.0.1:8786")
    swp.add_argument(
        "--connect-timeout",
        type=_real,
        default=10.0,
        metavar="S",
        help="seconds to wait for the Dask scheduler, and for a worker on it (before the sweep, and whenever it "
        "has none left mid-sweep) (default 10)",
    )
    swp.add_argument(
        "--decimate", type=_count(1), metavar="K", help="also keep x and u_a of every run, every K-th sample"
    )
    swp.add_argument("--json", metavar="FILE", help="per-run metrics, summary and run info")
    swp.add_argument("--csv", metavar="FILE", help="per-run metrics as CSV")
    swp.add_argument(
        "--mat",
        metavar="FILE.mat",
        help="per-run metrics, summary and (with --decimate) t, x, u_a, y of every run as one MATLAB struct 'sweep'",
    )
    swp.add_argument(
        "--plot",
        metavar="FILE.png",
        help="metric histograms per grid point (and a heat map for a 2-D grid; PNG, SVG or PDF by the name)",
    )
    swp.add_argument("--quiet", action="store_true", help="no progress bar")
    _sil_args(swp)
    _cache_arg(swp)


def _add_tune(sub) -> None:
    """The ``l1sym tune`` sub-command's options."""
    tun = sub.add_parser("tune", help="find the filter bandwidths, L_p, Ts and filter order a requirement asks for")
    _config_arg(tun)
    tun.add_argument(
        "--spec", required=True, metavar="TUNE.toml", help="what may vary, the objective, the requirements"
    )
    tun.add_argument("--out", required=True, metavar="TUNED.toml", help="the config with the tuned values")
    tun.add_argument("--json", metavar="FILE", help="the search path, the optimum per law, the active constraints")
    tun.add_argument("--plot", metavar="FILE.png", help="the trade-off front (objective vs the binding margin)")
    tun.add_argument("--laws", type=_laws, metavar="L1,L2", help="override the spec's laws")
    tun.add_argument(
        "--law",
        choices=_Choices(_law_choices),
        metavar="LAW",
        help="the law whose optimum --out carries (default: the best that meets the spec): %(choices)s",
    )
    tun.add_argument(
        "--executor",
        choices=_Choices(_executor_choices),
        default="process",
        metavar="EXECUTOR",
        help="the global stage's batch: process pool (default), serial, or Dask (--scheduler): %(choices)s",
    )
    tun.add_argument("--workers", type=_count(1), help="processes (default: the number of cores)")
    tun.add_argument("--scheduler", metavar="ADDRESS", help="Dask scheduler, e.g. tcp://127.0.0.1:8786")
    tun.add_argument("--quiet", action="store_true", help="no progress lines or bars")
    _cache_arg(tun)


def _add_report(sub) -> None:
    """The ``l1sym report`` sub-command's options."""
    rep = sub.add_parser("report", help="run every study in analysis/ and write reports/")
    rep.add_argument("--analysis", default="analysis", help="directory of study scripts (default: analysis)")
    rep.add_argument(
        "--out",
        default="reports",
        help="output directory (default: reports); all or nothing: written only when every study succeeded",
    )
    rep.add_argument("--only", nargs="*", metavar="STUDY", help="run only these studies (file stems)")
    rep.add_argument("--bench", action="store_true", help="also run the benchmarks (analysis/bench/; minutes)")
    rep.add_argument(
        "--full",
        action="store_true",
        help="the studies' long versions (finer grids, longer runs; default: each study within 60 s)",
    )
    rep.add_argument(
        "--workers",
        type=_count(1),
        help="studies run at once, each in its own process, the longest of the last run first (default: the "
        "number of cores; 1: one after the other in this process)",
    )
    _cache_arg(rep)


# -- the contract ---------------------------------------------------------------------------------


def _on_sigterm(signum, frame):
    raise Terminated()


def _one_line_warning(message, category, filename, lineno, file=None, line=None):
    text = " ".join(str(message).split())
    print(f"warning: {shorten(text, 500)}", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``l1sym`` console script (see the module docstring for the exit statuses)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    debug = "--debug" in argv
    try:
        args = build_parser().parse_args(argv)
    except UsageError as exc:
        print(str(exc), file=sys.stderr)
        return EXIT_BAD_INPUT
    command = f"l1sym {args.command}"
    previous, held, no_cache, streams = None, False, None, None
    try:
        # the one lazy import (module docstring): the command's module and what it needs (NumPy, CasADi, orjson,
        # ...), still under the start-up signal handlers (l1sym._startup: a Ctrl-C while an extension initialises
        # is one line)
        run = importlib.import_module(f"l1sym.commands.{args.command}")
        release()  # the start-up handlers off: from here an interrupt is the KeyboardInterrupt below
        previous = signal.signal(signal.SIGTERM, _on_sigterm) if _main_thread() else None
        no_cache = _no_cache(getattr(args, "no_cache", False))
        streams = _Streams()  # a reader gone (| head -1) neither stops the work nor drops its files: exit 141
        with warnings.catch_warnings():
            warnings.simplefilter("default")
            warnings.showwarning = _one_line_warning
            with run.session() as out:  # NumPy's warnings off, BLAS on one thread, the command's Outputs
                out.protect(getattr(args, "config", None), "config file")
                out.protect(getattr(args, "spec", None), "tune spec" if args.command == "tune" else "sweep spec")
                status = run.handle(args, out)
                held = _hold_signals_to_exit()  # from the commit on, the files and the exit status agree
                written = out.commit()
        for name in written:
            print(f"  wrote {name}", flush=True)  # through the guarded stdout: a closed pipe is exit 141
        return EXIT_PIPE if streams.closed else status
    except InternalError as exc:  # l1sym failed on its own account: exit 3, as for any unexpected exception
        if debug:
            traceback.print_exc()
        print(
            f"{command}: internal error: {shorten(flag_text(args.command, exc), 600)}; run with --debug for the "
            "traceback",
            file=sys.stderr,
        )
        return EXIT_INTERNAL
    except L1symError as exc:
        print(f"{command}: error: {shorten(flag_text(args.command, exc), 600)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print(f"{command}: interrupted; nothing written", file=sys.stderr)
        return 130
    except Terminated:
        print(f"{command}: terminated; nothing written", file=sys.stderr)
        return 143
    except Exception as exc:  # noqa: BLE001  (the contract: one line, exit 3, traceback with --debug)
        signal_exc = _signal_cause(exc)
        if signal_exc is not None:  # a Ctrl-C or SIGTERM that arrived inside a C extension's callback
            word, status = ("interrupted", 130) if isinstance(signal_exc, KeyboardInterrupt) else ("terminated", 143)
            print(f"{command}: {word}; nothing written", file=sys.stderr)
            return status
        if debug:
            traceback.print_exc()
        text = " ".join(str(exc).split()) or type(exc).__name__
        print(
            f"{command}: internal error: {type(exc).__name__}: {shorten(text, 400)}; run with --debug for the "
            "traceback",
            file=sys.stderr,
        )
        return EXIT_INTERNAL
    finally:
        if streams is not None:
            streams.restore()
        if no_cache is not None:
            no_cache()
        if previous is not None and not held:
            signal.signal(signal.SIGTERM, previous)


def _signal_cause(exc: BaseException | None) -> BaseException | None:
    """The KeyboardInterrupt or Terminated an exception was raised from, if any: a signal handled while a C
    extension called back into Python (CasADi's ``DM.__array__`` inside NumPy) surfaces as a SystemError whose
    cause is the interrupt."""
    seen = 0
    while exc is not None and seen < 16:
        if isinstance(exc, (KeyboardInterrupt, Terminated)):
            return exc
        exc, seen = exc.__cause__ or exc.__context__, seen + 1
    return None


class _Guarded:
    """A text stream (stdout or stderr) whose reader may go away: the first write or flush that finds the pipe
    closed (EPIPE) marks it so and points its file descriptor at the null device (the buffered text too, so the
    interpreter's last flush cannot fail) -- the command goes on, its outputs are committed, and it exits
    :data:`EXIT_PIPE`."""

    def __init__(self, stream):
        self._stream, self.closed_pipe = stream, False

    def write(self, text):
        if not self.closed_pipe:
            try:
                return self._stream.write(text)
            except BrokenPipeError:
                self._lost()
        return len(text)

    def flush(self):
        if not self.closed_pipe:
            try:
                self._stream.flush()
            except BrokenPipeError:
                self._lost()

    def _lost(self) -> None:
        self.closed_pipe = True
        try:
            null = os.open(os.devnull, os.O_WRONLY)
            try:
                os.dup2(null, self._stream.fileno())
            finally:
                os.close(null)
        except (AttributeError, OSError, ValueError):  # no file descriptor (a test's capture)
            pass

    def __getattr__(self, name):
        return getattr(self._stream, name)


class _Streams:
    """``sys.stdout`` and ``sys.stderr`` guarded (:class:`_Guarded`) for one command; :meth:`restore` flushes
    them and puts the originals back."""

    def __init__(self):
        self._saved = (sys.stdout, sys.stderr)
        sys.stdout, sys.stderr = (_Guarded(s) if s is not None else s for s in self._saved)
        self._guarded = [s for s in (sys.stdout, sys.stderr) if isinstance(s, _Guarded)]

    @property
    def closed(self) -> bool:
        """A reader went away (stdout or stderr) during the command; flushes first."""
        for s in self._guarded:
            s.flush()
        return any(s.closed_pipe for s in self._guarded)

    def restore(self) -> None:
        for s in self._guarded:
            s.flush()
        sys.stdout, sys.stderr = self._saved


def _no_cache(asked: bool):
    """``--no-cache``: ``L1SYM_NO_CACHE=1`` for this command (and the worker processes it starts); returns the
    function that restores the environment."""
    if not asked:
        return lambda: None
    old = os.environ.get("L1SYM_NO_CACHE")
    os.environ["L1SYM_NO_CACHE"] = "1"

    def restore():
        if old is None:
            os.environ.pop("L1SYM_NO_CACHE", None)
        else:
            os.environ["L1SYM_NO_CACHE"] = old

    return restore


def _hold_signals_to_exit() -> bool:
    """When the work is done and the outputs are about to be committed, a process that is only l1sym (the console
    script, ``python -m l1sym``) ignores SIGINT and SIGTERM until it exits: an interrupt from then on would
    report "nothing written", or kill the interpreter's shutdown with 130/143, over complete files; the commit
    itself is renames.  True when it did."""
    main_module = sys.modules.get("__main__")
    spec = getattr(main_module, "__spec__", None)
    whole = console_script() or (spec is not None and spec.name in ("l1sym.cli", "l1sym.__main__"))
    if not (whole and _main_thread()):
        return False
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    return True


def _main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


if __name__ == "__main__":
    sys.exit(main())
