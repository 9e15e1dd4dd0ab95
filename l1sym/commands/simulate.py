"""``l1sym simulate``: one closed-loop run of a case, its summary and (``--json``, ``--npz``, ``--mat``) its rows with
the L1 reference system and the theorem's bounds, or (``--plot``) its figure.  A plain run of a cached build designs
nothing (the plant's record comes with the run: :attr:`l1sym.simulate.closed_loop.SimulationResult.plant_record`);
nor does a repeated undecimated run with files (the desired response, the bound and the reference system kept beside
the build: :func:`l1sym.simulate.run_cache.store_files`)."""

from __future__ import annotations

import time

from ..analysis.bounds import run_bounds
from ..design.build import design_from_config
from ..errors import EXIT_OK, ConfigError
from ..io.files import write_npz, write_run_json
from ..io.mat import MAT_MAX_BYTES, run_struct, write_mat
from ..io.plots import plot_runs
from ..io.results import run_record
from ..io.text import format_simulation
from ..plant.sampling import sample_count
from ..simulate import run_cache
from ..simulate.closed_loop import MAX_RESULT_BYTES, RESULT_ROWS, check_run_size, result_bytes, simulate_config
from ..simulate.sweep import desired_for_run
from .common import load_case, plot_target, say, session
from .sil import sil_step

__all__ = ["handle", "session"]  # session: what l1sym.cli.main runs the command in (commands.common)


def handle(args, out) -> int:
    """Run the command on the parsed ``args``, its files written through ``out``; the exit status."""
    (
        out.add(args.json, "--json"),
        out.add(args.npz, "--npz"),
        out.add(plot_target(args.plot), "--plot"),
        out.add(args.mat, "--mat"),
    )
    config = load_case(args.config)
    law = args.law or config.controller.law
    check_run_size(config, args.decimate)
    if args.json:
        _json_guard(config, args.decimate, MAX_RESULT_BYTES)
    if args.mat:
        _mat_guard(config, args.decimate)
    written = bool(args.json or args.npz or args.mat)  # the files that carry the metrics and the rows
    external = sil_step(args)
    # the files' desired response, bound and reference system of an undecimated run, kept beside the run's build
    # (run_cache.store_files): a repeated run flies them from the kernels kept, no design built
    files_key = (
        run_cache.key(config, law)
        if written and not args.plot and args.decimate == 1 and external is None and config.sensor is None
        else None
    )
    kept = run_cache.load_files(files_key) if files_key is not None else None
    # the files' reference system and the plot's y_M need the design; a plain run's summary needs only the plant's
    # record, which the run carries (a cached build's: no design built)
    design = design_from_config(config) if (written or args.plot) and kept is None else None
    start = time.perf_counter()
    result = simulate_config(config, law, decimate=args.decimate, design=design, external=external, deviations=written)
    wall = time.perf_counter() - start
    keep_desired: dict | None = {} if files_key is not None and kept is None else None
    keep_bounds: dict | None = {} if keep_desired is not None else None
    head, tail = run_record(
        config,
        design,
        law,
        result,
        deviation=written,
        keep=keep_desired,
        kept=None if kept is None else kept["desired"],
    )
    rows = {k: getattr(result, k) for k in RESULT_ROWS}
    if written:  # the L1 reference system beside the run, and the theorem's bound
        reference, bound_metrics, bounds = run_bounds(
            config, law, result, design=design, keep=keep_bounds, kept=None if kept is None else kept["bounds"]
        )
        rows.update(reference or {})
        tail["metrics"].update(bound_metrics)
        tail = {**tail, "bounds": bounds}
    if files_key is not None and keep_desired and keep_bounds and "bounds" in keep_bounds:
        run_cache.store_files(files_key, keep_desired, keep_bounds)
    if args.json:
        with out.open(args.json) as fh:
            write_run_json(fh, head, rows, tail)
    if args.npz:
        with out.open(args.npz, "wb") as fh:
            write_npz(fh, rows)
    if args.mat:
        with out.open(args.mat, "wb") as fh:
            write_mat(fh, "run", run_struct(head, rows, tail))
    if args.plot:
        y_M = desired_for_run(config, result, design)
        title = f"{config.name}: law {law}" + ("" if y_M is not None else " (y_M not drawn: run too long)")
        plot_runs([(law, result)], args.plot, title=title, outputs=out, names=head, y_M=y_M)
    say(
        format_simulation(
            config.name, law, result, tail["metrics"], config.reference.t0, wall, names=head, bounds=tail.get("bounds")
        )
    )
    return EXIT_OK


def _json_guard(config, decimate: int, limit: float) -> None:
    """``--json`` text of a long run: about 20 bytes per number; refused beyond the limit."""
    k = sample_count(config.simulation.t_final, config.controller.Ts)
    n, m = config.plant.n, config.plant.m
    need = (k // decimate + 1) * (3 * n + 5 * m + 1) * 20  # the run's rows and the reference system's x_ref, u_ref
    if need > limit:
        raise ConfigError(
            f"--json of {k:.3g} samples would be about {need / 1e9:.3g} GB of text (limit "
            f"{limit / 1e9:g} GB); use --npz, --decimate K or a shorter run"
        )


def _mat_guard(config, decimate: int) -> None:
    """``--mat`` of a long run: the rows are one MATLAB variable, which holds at most 2 GB."""
    k = sample_count(config.simulation.t_final, config.controller.Ts)
    n, m = config.plant.n, config.plant.m
    need = result_bytes(k, decimate, n, m) + (k // max(decimate, 1) + 1) * (n + m) * 8  # and x_ref, u_ref
    if need > MAT_MAX_BYTES:
        raise ConfigError(
            f"--mat of {k:.3g} samples would be {need / 1e9:.3g} GB in one MATLAB variable (limit "
            f"{MAT_MAX_BYTES / 1e9:.3g} GB); use --decimate K, --npz or a shorter run"
        )
