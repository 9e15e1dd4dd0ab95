"""``l1sym margins``: gain, phase, delay and disk margins of a case's laws, their verdicts and (``--verify``) their
second-method checks."""

from __future__ import annotations

import warnings

from ..analysis.linearize import linearize_config
from ..analysis.margins import margins_config
from ..errors import EXIT_OK, ConfigError, VerificationFailed
from ..io.plots import plot_loops, plot_schedule
from ..io.text import format_margins
from .common import load_case, operating_point, plot_target, say, session

__all__ = ["handle", "session"]  # session: what l1sym.cli.main runs the command in (commands.common)


def handle(args, out) -> int:
    """Run the command on the parsed ``args``, its files written through ``out``; the exit status."""
    out.add(args.json, "--json"), out.add(plot_target(args.plot), "--plot")
    config = load_case(args.config)
    laws = args.laws or ["original", "dcgain"]
    point = operating_point(args)
    at = args.loop_break
    if args.plot and at == "actuator" and config.controller.baseline == "continuous":
        raise ConfigError(
            "--plot with --break actuator of a continuous baseline: broken at a continuous point the "
            "sampled-data loop has no frequency response to draw (its gain and delay margins are in "
            "the table and the JSON)"
        )
    if args.channel is not None and not args.plot:
        raise ConfigError("--channel selects the channel --plot draws; give --plot FILE.png too")
    report = margins_config(config, laws, verify=args.verify, loop_break=at, **point).to_dict()
    channels = _plot_channels(report, args.channel, at) if args.plot else None
    if args.plot:
        if "schedule" in report:
            plot_schedule(None, report, args.plot, title=f"{config.name}: margins along the schedule", outputs=out)
        else:
            loops = {}
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                for law, e in report["laws"].items():
                    if e.get("realisable"):
                        loops[law] = linearize_config(
                            config,
                            law,
                            nominal=args.nominal,
                            p=args.at,
                            t=args.at_time,
                            x=point["x"],
                            allow_jump=args.allow_jump,
                        )
            plot_loops(
                loops,
                report["laws"],
                args.plot,
                title=f"{config.name}: loop broken at {report['loop_break_where']}",
                outputs=out,
                at=at,
                channels=channels,
            )
    if args.json:
        out.write_json(args.json, report)
    say(format_margins(report))
    if args.verify:
        failed = [v["what"] for e in _law_entries(report) for v in _verifications(e) if not v["ok"]]
        if failed:
            raise VerificationFailed(
                f"{len(failed)} margin(s) failed their second-method check, so nothing is written: {'; '.join(failed)}"
            )
    return EXIT_OK


def _plot_channels(report, channel: str | None, at: str) -> list[int] | None:
    """The channel indices ``--channel`` asks the plot for (None: every channel)."""
    if channel is None:
        return None
    names = (report.get("names") or {}).get("outputs" if at == "output" else "inputs") or []
    if channel in names:
        return [names.index(channel)]
    if channel.isdigit() and int(channel) < len(names):
        return [int(channel)]
    raise ConfigError(
        f"--channel {channel!r} is not a channel of this loop; the channels are "
        f"{', '.join(f'{i} ({n})' for i, n in enumerate(names))}"
    )


def _law_entries(report):
    if "schedule" in report:
        return [e for pt in report["schedule"]["points"] for e in pt["laws"].values()]
    return list(report["laws"].values())


def _verifications(entry):
    out = list(entry.get("verification") or [])
    for c in entry.get("channels") or []:
        out += c.get("verification") or []
    return out
