"""The paper's "small price" of the inverse-DC-gain law as a front: the best transient at a delay margin >= X.

Banerjee's Section III compares the two laws at one design point and finds the dcgain law "slightly worse".  A
point says little about a price: the laws may simply sit at different places on the same trade-off.  Here
``l1sym tune`` (:func:`l1sym.tune.tune_front`) finds, for each law and for a range of delay-margin requirements X,
the filter bandwidths (omega_matched, omega_unmatched in [5, 200] rad/s) with the smallest peak |y - y_M| of the
config's own scenario (its uncertainty and reference) subject to ``delay_margin_s >= X`` -- the front of the
transient against robustness -- for the seed case of Section III and the two-input lateral aircraft
(``analysis/cases/lateral_beta_phi.toml``).  Then the same with the disk margin, where the problem is smooth and
IPOPT refines.  Writes ``reports/tuning.md`` and ``reports/tuning_front.png``.  Run by ``l1sym report``, or alone:
``python analysis/tuning.py``.
"""

from __future__ import annotations

import os
import signal
import time
import warnings
from pathlib import Path

from l1sym import default_config, load_config
from l1sym.io.files import write_text_atomic
from l1sym.io.plots import pyplot, save_figure
from l1sym.io.report import machine_line, markdown_table
from l1sym.tune import tune_front, tune_spec_from_dict
from l1sym.tune.search import front_in_child

HERE = Path(__file__).resolve().parent
CASES = HERE / "cases"
LAWS = ("original", "dcgain")
COLORS = {"original": "tab:blue", "dcgain": "tab:red"}


def _spec(points: int, evaluations: int, objective="peak_error", requirement="delay_margin_s", n=2):
    return tune_spec_from_dict(
        {
            "laws": list(LAWS),
            "vary": {"omega_matched": [5.0, 200.0], "omega_unmatched": [5.0, 200.0]},
            "objective": {"minimise": objective},
            "subject_to": {requirement: {"min": 0.0}},
            "search": {"points": points, "evaluations": evaluations, "seed": 1},
        },
        n=n,
    )


def _front(cfg, spec, metric, limits):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        start = time.perf_counter()
        out = tune_front(cfg, spec, metric, limits, executor="process", progress=False)
        return out, time.perf_counter() - start


class _Beside:
    """:func:`_front` of the lateral aircraft in a spawned process while this one computes the seed's fronts (the
    fronts are independent: each is the same computation wherever it runs); :meth:`result` waits for it.  A failure
    or an interrupt here stops it."""

    def __init__(self, cfg, spec, metric, limits):
        import multiprocessing as mp

        from l1sym._startup import WORKER_ENV

        ctx = mp.get_context("spawn")
        self.conn, there = ctx.Pipe(duplex=False)
        marked = os.environ.get(WORKER_ENV)
        os.environ[WORKER_ENV] = str(os.getpid())  # the child ignores SIGINT from its first import of l1sym on
        try:
            held = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})  # until the child ignores it
            try:
                self.proc = ctx.Process(
                    target=front_in_child, args=(cfg, spec, metric, limits, there), name="tuning-lateral"
                )
                self.proc.start()
            finally:
                signal.pthread_sigmask(signal.SIG_SETMASK, held)
        finally:
            if marked is None:
                os.environ.pop(WORKER_ENV, None)
            else:
                os.environ[WORKER_ENV] = marked
        there.close()

    def result(self):
        try:
            status, value = self.conn.recv()
        except EOFError:
            self.proc.join()
            raise RuntimeError(
                f"the lateral front's process ended without a result (exit {self.proc.exitcode})"
            ) from None
        self.proc.join()
        if status == "error":
            raise value
        return value

    def stop(self) -> None:
        if self.proc.is_alive():
            self.proc.terminate()
        self.proc.join()


def _rows(front, metric):
    rows = []
    for law in LAWS:
        for x, r in front[law]:
            e = r.best
            rows.append(
                [
                    law,
                    x,
                    "yes" if r.met else "NO",
                    e.values.get("peak_error", float("nan")),
                    e.values.get(metric, float("nan")),
                    e.point["omega_matched"],
                    e.point["omega_unmatched"],
                    r.method,
                ]
            )
    return rows


def _price(front):
    """Per limit: dcgain's best peak over the original's (both met)."""
    out = []
    for (x, ro), (_, rd) in zip(front["original"], front["dcgain"]):
        if ro.met and rd.met:
            out.append((x, rd.best.values["peak_error"] / ro.best.values["peak_error"]))
    return out


def _disk_at(cfg, law, w_m, w_u) -> float:
    """The disk margin of ``law`` at the bandwidths (the tuner's own evaluation: ``margins``)."""
    from l1sym.tune.metrics import analysis_task

    c = cfg.replace(controller={"omega_matched": w_m, "omega_unmatched": w_u})
    task = {"config": c, "law": law, "metrics": ["disk_margin"], "loop_break": "adaptive", "index": 0}
    return analysis_task(task)["values"]["disk_margin"]


def _floor(front) -> float:
    """dcgain's best peak over the limits it meets (the floor it does not get below)."""
    vals = [r.best.values["peak_error"] for _, r in front["dcgain"] if r.met]
    return min(vals) if vals else float("nan")


def _plot(panels, path):
    plt = pyplot()
    fig, axes = plt.subplots(1, len(panels), figsize=(6.2 * len(panels), 4.6), squeeze=False)
    for ax, (title, metric, unit, front) in zip(axes[0], panels):
        for law in LAWS:
            pts = [(x, r.best.values["peak_error"]) for x, r in front[law] if r.met]
            if pts:
                xs, ys = zip(*pts)
                ax.plot(xs, ys, "-o", color=COLORS[law], label=f"{law}: best peak at {metric} >= X")
            miss = [x for x, r in front[law] if not r.met]
            if miss:
                ax.plot(miss, [0] * len(miss), "x", color=COLORS[law], ms=9, label=f"{law}: X not reachable")
        ax.set_xlabel(f"required {metric} X{unit}")
        ax.set_ylabel("best peak |y - y_M| (output units)")
        ax.set_title(title)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    save_figure(fig, path, title="The price of the inverse-DC-gain law as a front (l1sym tune)")


def run(out_dir: Path, progress: bool = True, full: bool = False) -> Path:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    seed = default_config().replace(simulation={"t_final": 5.0})
    lateral = load_config(CASES / "lateral_beta_phi.toml").replace(simulation={"t_final": 10.0})
    p_seed, p_lat = (24, 12) if not full else (64, 32)
    e_seed, e_lat = (10, 5) if not full else (30, 15)
    dm_seed = [0.01, 0.02, 0.03, 0.05, 0.08] + ([0.12, 0.2] if full else [])
    dm_lat = [0.05, 0.08, 0.12] + ([0.2] if full else [])
    disk_seed = [1.6, 1.8] + ([1.7, 1.85] if full else [])
    # the lateral front beside the seed's two (which share their evaluations: the same points, one process)
    beside = _Beside(lateral, _spec(p_lat, e_lat, n=4), "delay_margin_s", dm_lat)
    try:
        seed_dm, t1 = _front(seed, _spec(p_seed, e_seed), "delay_margin_s", dm_seed)
        seed_disk, t3 = _front(seed, _spec(p_seed, e_seed, requirement="disk_margin"), "disk_margin", disk_seed)
        corner = {law: _disk_at(seed, law, 200.0, 200.0) for law in LAWS}
        lat_dm, t2 = beside.result()
    finally:
        beside.stop()
    _plot(
        [
            ("seed (Section III)", "delay_margin_s", " (s)", seed_dm),
            ("lateral beta-phi (two inputs)", "delay_margin_s", " (s)", lat_dm),
            ("seed, disk margin (IPOPT for dcgain)", "disk_margin", "", seed_disk),
        ],
        out_dir / "tuning_front.png",
    )
    price_seed, price_lat = _price(seed_dm), _price(lat_dm)
    at30 = next((p for x, p in price_seed if x == 0.03), float("nan"))

    def span(prices):
        vals = [p for _, p in prices]
        return f"{min(vals):.3g}-{max(vals):.3g}" if vals else "n/a (no X met by both)"

    header = [
        "law",
        "X",
        "met",
        "best peak abs(y - y_M)",
        "margin achieved",
        "omega_matched",
        "omega_unmatched",
        "method",
    ]
    why = {law: seed_dm[law][0][1].method_why for law in LAWS}
    disk_method = {law: seed_disk[law][0][1].method for law in LAWS}
    md = [
        "# The price of the inverse-DC-gain law, as a front",
        "",
        f"**Headline.** At equal delay margin the dcgain law's best transient costs {span(price_seed)} times the "
        f"original's on the seed case ({at30:.3g} at DM >= 30 ms): the paper's 'slight worsening', as a front; at "
        f"equal disk margin it costs {span(_price(seed_disk))} times, and on the lateral aircraft {span(price_lat)} "
        f"times at equal delay margin (its best peak stays near {_floor(lat_dm):.2g} whatever the bandwidths): the "
        "price depends on the plant and on the margin required.",
        "",
        "Generated by `analysis/tuning.py` (`l1sym report`) with `l1sym tune` (`l1sym.tune.tune_front`): for each "
        "law and each required delay margin X, the bandwidths omega_matched and omega_unmatched in [5, 200] rad/s "
        "with the smallest peak |y - y_M| (the config's own uncertainty and reference; y_M the desired response, "
        "Eq. 2) subject to `delay_margin_s >= X` at the adaptive break. Each front shares one global stage per law "
        f"(a Latin hypercube of {p_seed} points on the seed, {p_lat} on the aircraft) and then refines locally from "
        f"the best point at each X ({e_seed} / {e_lat} evaluations). Every number is an evaluation of `l1sym "
        "simulate` (metrics.peak_deviation) and `l1sym margins` at the point shown; `l1sym tune --out` writes any "
        "of them as a config.",
        "",
        "![fronts](tuning_front.png)",
        "",
        "## Seed case (Section III), delay margin",
        "",
        markdown_table(header, _rows(seed_dm, "delay_margin_s")),
        "",
        "dcgain / original, best peak at the same X: "
        + ", ".join(f"X = {x:g} s: {p:.3g}" for x, p in price_seed)
        + f". ({t1:.0f} s.)",
        "",
        f"Local method: {seed_dm['dcgain'][0][1].method} for both laws. Why: original -- {why['original']}; "
        f"dcgain -- {why['dcgain']}.",
        "",
        "## Lateral aircraft (two inputs; margins of the worst channel)",
        "",
        markdown_table(header, _rows(lat_dm, "delay_margin_s")),
        "",
        "dcgain / original: " + ", ".join(f"X = {x:g} s: {p:.3g}" for x, p in price_lat) + f". ({t2:.0f} s.)",
        "",
        f"Here the price is not slight: dcgain's best peak stays near {_floor(lat_dm):.2g} rad (beta, phi) whatever "
        "the bandwidths, where the original law gets an order of magnitude lower. The unmatched uncertainty "
        "(f2 in beta_dot and phi_dot) is what differs: the original law cancels its effect on y dynamically "
        "(C2 H1^-1 H2), dcgain only at DC (C2 H1(0)^-1 H2), so its transient keeps a part no filter bandwidth "
        "removes. In absolute terms both are small (a few hundredths of a degree).",
        "",
        "## Seed case, disk margin: the smooth problem",
        "",
        "With the disk margin (alpha) in place of the delay margin every metric is an expression of the loop's "
        "graph (|S(e^jwTs)| at the critical frequency, the worst sample of the run), so the dcgain law is refined "
        f"by IPOPT with derivatives through the graph (method used: dcgain {disk_method['dcgain']}, original "
        f"{disk_method['original']}: the original law's realisation is numerical). At the box's corner "
        f"(200, 200) rad/s the disk margin is {corner['dcgain']:.3g} for dcgain and {corner['original']:.3g} for "
        "the original law: dcgain's falls with omega_matched, so alpha >= X caps its matched bandwidth and its "
        "optimum lies on that constraint.",
        "",
        markdown_table(header, _rows(seed_disk, "disk_margin")),
        "",
        "dcgain / original: "
        + ", ".join(f"alpha >= {x:g}: {p:.3g}" for x, p in _price(seed_disk))
        + f". ({t3:.0f} s.)",
        "",
        f"Machine: {machine_line()}.",
        "",
    ]
    return write_text_atomic(out_dir / "tuning.md", "\n".join(md))


if __name__ == "__main__":
    print(run(HERE.parent / "reports"))
