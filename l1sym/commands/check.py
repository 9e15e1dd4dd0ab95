"""``l1sym check``: assumptions, zeros, sampling and per-law internal stability of a case."""

from __future__ import annotations

import warnings

from ..analysis.check import check_config
from ..errors import EXIT_OK
from ..io.plots import plot_pole_zero, plot_schedule
from ..io.text import format_check
from .common import load_case, operating_point, plot_target, say, session

__all__ = ["handle", "session"]  # session: what l1sym.cli.main runs the command in (commands.common)


def handle(args, out) -> int:
    """Run the command on the parsed ``args``, its files written through ``out``; the exit status."""
    out.add(args.json, "--json"), out.add(plot_target(args.plot), "--plot")
    config = load_case(args.config)
    if args.laws:
        config = config.replace(check={"laws": tuple(args.laws)})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # they are listed in the summary and the JSON
        report = check_config(config, **operating_point(args))
    doc = report.to_dict()
    if args.plot:
        if report.schedule is not None:
            plot_schedule(
                doc, None, args.plot, title=f"{config.name}: zeros and stability along the schedule", outputs=out
            )
        else:
            plot_pole_zero(doc, args.plot, title=f"{config.name}: closed-loop poles and disturbance zeros", outputs=out)
    if args.json:
        out.write_json(args.json, doc)
    say(format_check(doc))
    return EXIT_OK
