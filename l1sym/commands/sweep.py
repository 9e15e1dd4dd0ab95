"""``l1sym sweep``: a Monte Carlo or grid sweep of a case and its per-run metrics."""

from __future__ import annotations

from ..config import load_sweep_spec
from ..design.build import design_from_config
from ..design.record import plant_record
from ..errors import EXIT_OK, ConfigError
from ..io.mat import check_mat_size, output_map, struct_bytes, sweep_struct, write_mat
from ..io.plots import plot_sweep
from ..io.results import sweep_record
from ..io.text import format_sweep
from ..simulate.sweep import run_sweep, write_csv
from .common import load_case, plot_target, say, session
from .sil import sil_step

__all__ = ["handle", "session"]  # session: what l1sym.cli.main runs the command in (commands.common)


def handle(args, out) -> int:
    """Run the command on the parsed ``args``, its files written through ``out``; the exit status."""
    (
        out.add(args.json, "--json"),
        out.add(args.csv, "--csv"),
        out.add(plot_target(args.plot), "--plot"),
        out.add(args.mat, "--mat"),
    )
    config = load_case(args.config)
    spec = load_sweep_spec(args.spec, default_law=config.controller.law)
    changes = {}
    if args.laws:
        changes["laws"] = tuple(args.laws)
    if args.draws is not None:
        changes["draws"] = args.draws
    if args.decimate is not None:
        changes["decimate"] = args.decimate
    try:  # the options through the spec's own checks: --laws dcgain,dcgain is refused as the file's laws are
        spec = spec.replace(**changes)
    except ConfigError as exc:
        raise ConfigError(str(exc), parameter=next(iter(changes))) from None
    result = run_sweep(
        config,
        spec,
        executor=args.executor,
        workers=args.workers,
        scheduler=args.scheduler,
        progress=not args.quiet,
        connect_timeout=args.connect_timeout,
        external=sil_step(args),
    )
    design = design_from_config(config) if args.json or args.plot or args.mat else None
    record = sweep_record(config, design, result) if design is not None else None
    if args.json:
        out.write_json(args.json, record)
    if args.csv:
        with out.open(args.csv) as fh:
            write_csv(result.runs, fh)
    if args.mat:
        assert design is not None  # built above for --mat
        struct = sweep_struct(
            config.name, result, plant_record(config, design), decimate=spec.decimate, output=output_map(config, design)
        )
        check_mat_size(struct_bytes(struct), "--mat of this sweep")
        with out.open(args.mat, "wb") as fh:
            write_mat(fh, "sweep", struct)
    if args.plot:
        plot_sweep(result, args.plot, title=f"{config.name}: {result.info['runs']} runs", outputs=out, names=record)
    say(format_sweep(config.name, result))
    return EXIT_OK
