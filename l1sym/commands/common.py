"""What the commands' modules share: the session every command runs in, the case a command reads, the summary's
lines, the operating point of check and margins and the ``--plot`` target (the ``--sil`` step: :mod:`l1sym.commands.sil`)."""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np

from ..config import Config, default_config, load_config
from ..io.files import Outputs  # orjson loaded with the command's module, under the start-up signal handlers
from ..io.plots import plot_format
from ..threads import single_blas

__all__ = ["session", "say", "load_case", "operating_point", "plot_target"]


@contextmanager
def session() -> Iterator[Outputs]:
    """What a command runs in (:func:`l1sym.cli.main` commits the outputs): NumPy's floating-point warnings off (a
    run that diverges is a result, reported as such), BLAS on one thread, and the command's all-or-nothing
    :class:`~l1sym.io.files.Outputs`."""
    with np.errstate(all="ignore"), single_blas(), Outputs() as out:
        yield out


def say(text: str) -> None:
    """Print a line of a command's summary, flushed; a reader that has gone (piped into ``head``) does not stop the
    command: stdout goes to the null device from then on and the command's files are still written."""
    try:
        print(text, flush=True)
    except BrokenPipeError:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())


def load_case(path) -> Config:
    """The case a command reads: the TOML file ``path``, or the built-in seed case."""
    return default_config() if path is None else load_config(path)


def operating_point(args) -> dict:
    """The operating-point options of check and margins (``--at-state`` as an array: the parser gives floats)."""
    x = None if args.at_state is None else np.array(args.at_state, dtype=float)
    return {"at": args.at, "nominal": args.nominal, "t": args.at_time, "x": x, "allow_jump": args.allow_jump}


def plot_target(path):
    """``--plot``, its format checked by its name before any work (``x.jpg`` is refused, ``x.svg`` is SVG)."""
    if path is not None:
        plot_format(path, "--plot")
    return path
