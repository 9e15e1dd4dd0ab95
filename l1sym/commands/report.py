"""``l1sym report``: every study in ``analysis/`` into ``reports/``."""

from __future__ import annotations

from ..errors import EXIT_OK
from ..io.report import run_studies
from .common import say, session

__all__ = ["handle", "session"]  # session: what l1sym.cli.main runs the command in (commands.common)


def handle(args, out) -> int:
    """Run the command on the parsed ``args``, its files written through ``out``; the exit status."""

    def log(line):
        say(line)

    run_studies(
        args.analysis,
        args.out,
        args.only or (),
        bench=args.bench,
        full=args.full,
        log=log,
        outputs=out,
        workers=args.workers,
    )
    return EXIT_OK
