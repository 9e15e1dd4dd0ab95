"""Plots, one style: every figure l1sym draws (commands and studies) is made here.

Matplotlib runs on the Agg backend, imported on first use (``import l1sym`` does not load it).
"""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["pyplot", "save_figure", "plot_runs", "plot_pole_zero", "plot_loops", "plot_sweep"]


def pyplot():
    """``matplotlib.pyplot`` on the Agg backend (imported on first use)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def save_figure(fig, path: str | Path, *, title: str = "", dpi: int = 110, outputs=None) -> Path:
    """Title (as a suptitle), tight layout, save as PNG, close: every figure's ending.

    With ``outputs`` (an :class:`l1sym.io.files.Outputs`) the PNG goes to its temporary (renamed when the
    command commits); otherwise it is written at once, all or nothing, its folder made if missing.
    """
    from .files import Outputs

    plt = pyplot()
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    try:
        if outputs is not None:
            fig.savefig(outputs.path(path), dpi=dpi, format="png")
        else:
            path.parent.mkdir(parents=True, exist_ok=True)
            with Outputs() as out:
                fig.savefig(out.path(path), dpi=dpi, format="png")
                out.commit()
    finally:
        plt.close(fig)
    return path


def _entry_names(sig: str, count: int, names: dict[str, Any] | None) -> list[str]:
    """Legend suffixes of a signal's entries: the plant's names when given, else ``[j]``."""
    if names is None:
        return [f"[{j}]" for j in range(count)]
    kinds = {"y": "outputs", "u_a": "inputs", "u": "inputs", "x": "states"}
    if sig in kinds:
        return [f" {v}" for v in names["names"][kinds[sig]]]
    inputs = names["names"]["inputs"]
    return [f" matched {inputs[j]}" if j < len(inputs) else f" unmatched {j - len(inputs) + 1}" for j in range(count)]


def _axis_label(sig: str, names: dict[str, Any] | None) -> str:
    """The y label of a signal's panel, with its unit when every entry shares one."""
    base = {"y": "output y", "u_a": "adaptive signal u_a", "sigma_hat": "estimate sigma_hat", "x": "state x",
            "u": "plant input u"}[sig]
    kinds = {"y": "outputs", "u_a": "inputs", "u": "inputs", "x": "states"}
    if names is None or sig not in kinds:
        return base
    units = set(names["units"][kinds[sig]])
    entries = names["names"][kinds[sig]]
    head = f"{base.rsplit(' ', 1)[0]} {entries[0]}" if len(entries) == 1 and sig in ("y", "x") else base
    return f"{head} [{units.pop()}]" if len(units) == 1 and None not in units else head


def plot_runs(runs: Sequence[tuple[str, Any]], path: str | Path, *, title: str = "",
              signals: Sequence[str] = ("y", "u_a", "sigma_hat"), xlim=None, outputs=None,
              names: dict[str, Any] | None = None) -> Path:
    """Plot several :class:`~l1sym.simulate.SimulationResult` runs, one panel per signal.

    Parameters
    ----------
    runs : sequence of (label, result)
    path : output PNG
    signals : which of ``y``, ``u_a``, ``sigma_hat``, ``x``, ``u`` to draw; the
        reference is drawn with ``y``.
    names : the plant's ``names`` and ``units`` record (:func:`l1sym.plant.nonlinear.plant_record`), for the
        labels; default ``[j]`` and no units.
    """
    plt = pyplot()
    fig, axes = plt.subplots(len(signals), 1, figsize=(8, 2.6 * len(signals)), sharex=True, squeeze=False)
    for ax, sig in zip(axes[:, 0], signals):
        if sig == "y":
            first = runs[0][1]
            for j in range(first.r.shape[1]):
                ax.plot(first.t, first.r[:, j], "k--", lw=1, label="r" if j == 0 else None)
        for label, res in runs:
            data = getattr(res, sig)
            suffixes = _entry_names(sig, data.shape[1], names)
            for j in range(data.shape[1]):
                suffix = suffixes[j] if data.shape[1] > 1 else ""
                ax.plot(res.t, data[:, j], lw=1.3, label=f"{label}{suffix}")
        ax.set_ylabel(_axis_label(sig, names))
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="best")
        if xlim:
            ax.set_xlim(*xlim)
            shown = [ln.get_ydata()[(ln.get_xdata() >= xlim[0]) & (ln.get_xdata() <= xlim[1])]
                     for ln in ax.get_lines()]
            shown = np.concatenate([v for v in shown if v.size]) if shown else np.zeros(1)
            lo, hi = float(np.min(shown)), float(np.max(shown))
            pad = 0.08 * (hi - lo) if hi > lo else 0.1 * max(1.0, abs(hi))
            ax.set_ylim(lo - pad, hi + pad)
    axes[-1, 0].set_xlabel(f"t [{names['units']['t'] if names else 's'}]")
    if title:
        axes[0, 0].set_title(title)
    return save_figure(fig, path, outputs=outputs)


def plot_pole_zero(report: dict[str, Any], path: str | Path, *, laws: Sequence[str] | None = None,
                   title: str = "", outputs=None) -> Path:
    """Pole-zero maps of several laws' closed loops overlaid (from :func:`l1sym.checks.check_config`).

    Left: the z-plane around z = 1 (where a fast-sampled loop's dynamics
    crowd), with the unit circle; poles and zeros farther than 0.5 from z = 1
    (the deadbeat predictor error near z = 0, sampling zeros near z = -1) are
    counted in the legend.  Right: the same as ``s = ln(z) / Ts``.
    Crosses are closed-loop poles, circles the transmission zeros of the
    disturbance paths f1 -> y and f2 -> y; earlier laws are drawn larger so
    that coinciding markers stay visible.
    """
    plt = pyplot()
    Ts = report["Ts"]
    laws = [law for law in (laws or report["laws"]) if report["laws"].get(law, {}).get("realisable")]
    fig, (az, as_) = plt.subplots(1, 2, figsize=(11, 5))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    s_extent, z_extent = 1.0, 1e-3
    for k, law in enumerate(laws):
        e = report["laws"][law]
        col = colors[k % len(colors)]
        size = 12 - 4 * min(k, 1.5)
        poles = np.array([complex(*p) for p in e["poles"]])
        zeros = np.array([complex(*z) for path, v in e["closed_loop_zeros"].items() if path != "r->y"
                          for z in v["zeros"]], dtype=complex)
        stable = "stable" if e["internally_stable"] else "UNSTABLE"
        off_p = int(np.sum(np.abs(poles - 1.0) >= 0.5))
        off_z = int(np.sum(np.abs(zeros - 1.0) >= 0.5))
        for data, mk, label in ((poles, "x", f"{law} poles ({stable}; {off_p} off the panel)"),
                                (zeros, "o", f"{law} zeros f->y ({off_z} off the panel)")):
            kw = {"mew": 1.6, "ms": size} if mk == "x" else {"mfc": "none", "mew": 1.3, "ms": size}
            near = data[np.abs(data - 1.0) < 0.5]
            az.plot(near.real, near.imag, mk, color=col, label=label, **kw)
            if near.size:
                z_extent = max(z_extent, float(np.max(np.abs(near - 1.0))))
            s = np.log(data[np.abs(data) > 1e-6].astype(complex)) / Ts
            s = s[np.abs(s) < 0.5 * np.pi / Ts]
            if s.size:
                s_extent = max(s_extent, float(np.percentile(np.abs(s), 90)))
            as_.plot(s.real, s.imag, mk, color=col, **kw)
    theta = np.linspace(-np.pi, np.pi, 20001)
    az.plot(np.cos(theta), np.sin(theta), "k-", lw=0.8)
    w = 1.3 * z_extent
    az.set_xlim(1 - w, 1 + 0.4 * w); az.set_ylim(-0.7 * w, 0.7 * w)
    az.set_xlabel("Re z"); az.set_ylabel("Im z"); az.set_title("z-plane near z = 1 (unit circle drawn)")
    az.grid(True, alpha=0.3); az.legend(fontsize=7, loc="lower left")
    lim = 1.5 * s_extent
    as_.set_xlim(-lim, 0.4 * lim); as_.set_ylim(-0.7 * lim, 0.7 * lim)
    as_.axvline(0, color="k", lw=0.8)
    as_.set_xlabel("Re s = Re ln(z)/Ts  [1/s]"); as_.set_ylabel("Im s  [rad/s]")
    as_.set_title("the same, as s = ln(z)/Ts")
    as_.grid(True, alpha=0.3)
    return save_figure(fig, path, title=title, outputs=outputs)


def plot_loops(loops: dict[str, Any], margins: dict[str, Any], path: str | Path, *, title: str = "", outputs=None,
               at: str = "adaptive") -> Path:
    """Bode (gain and phase of L, crossovers marked) and Nyquist of several laws' loops overlaid.

    Parameters
    ----------
    loops : {law: LinearLoops}
    margins : the ``laws`` part of :func:`l1sym.margins.margins_config`
    at : the (discrete) break of the loops, a key of :data:`l1sym.analysis.margins.LOOP_BREAKS`
    """
    from ..analysis.allmargin import freqresp, frequency_grid
    from ..analysis.margins import channel_loop

    plt = pyplot()
    fig = plt.figure(figsize=(12, 6.5))
    ax_mag = fig.add_subplot(2, 2, 1)
    ax_ph = fig.add_subplot(2, 2, 3, sharex=ax_mag)
    ax_ny = fig.add_subplot(1, 2, 2)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for k, (law, lp) in enumerate(loops.items()):
        col = colors[k % len(colors)]
        loop = channel_loop(lp, 0, at)
        w = frequency_grid(loop)
        w = w[w > 0]
        L = freqresp(loop, w, fast=True)[:, 0, 0]
        ph = np.degrees(np.unwrap(np.angle(L)))
        m = margins.get(law, {})
        tag = "" if m.get("internally_stable") else " (closed loop UNSTABLE)"
        ax_mag.semilogx(w, 20 * np.log10(np.abs(L)), color=col, label=f"{law}{tag}")
        ax_ph.semilogx(w, ph, color=col)
        for c in m.get("gain_crossovers") or []:
            ax_mag.plot(c["rad_s"], 0.0, "o", color=col, mfc="none", ms=9)
            ax_ph.plot(c["rad_s"], np.interp(c["rad_s"], w, ph), "o", color=col, mfc="none", ms=9)
        for wc in m.get("phase_crossover_rad_s") or []:
            v = freqresp(loop, [wc])[0, 0, 0]
            ax_mag.plot(wc, 20 * np.log10(abs(v)), "s", color=col, mfc="none", ms=9)
        full = np.concatenate([L, np.conj(L[::-1])])
        ax_ny.plot(full.real, full.imag, color=col, lw=1.2, label=law)
        gm, pm = m.get("gain_margin"), m.get("phase_margin_deg")
        if m.get("internally_stable"):
            ax_ny.plot([], [], " ", label=f"  GM {gm:.3g}" if gm else "  GM inf")
            if pm is not None:
                ax_ny.plot([], [], " ", label=f"  PM {pm:.3g} deg, DM {m['delay_margin_s']:.3g} s")
    ax_mag.axhline(0, color="k", lw=0.8)
    ax_ph.axhline(-180, color="k", lw=0.8, ls="--")
    Ts = next(iter(loops.values())).Ts
    for ax in (ax_mag, ax_ph):
        ax.axvline(np.pi / Ts, color="k", lw=0.8, ls=":")
        ax.grid(True, which="both", alpha=0.3)
    ax_mag.set_ylabel("|L| [dB]"); ax_ph.set_ylabel("phase of L [deg]"); ax_ph.set_xlabel("omega [rad/s] (dotted: pi/Ts)")
    ax_mag.legend(fontsize=8, title="o gain crossover, [] phase crossover", title_fontsize=7)
    t = np.linspace(0, 2 * np.pi, 400)
    ax_ny.plot(np.cos(t), np.sin(t), "k:", lw=0.8)
    ax_ny.plot([-1], [0], "k+", ms=12, mew=2)
    ax_ny.set_xlim(-2.5, 1.5); ax_ny.set_ylim(-2.0, 2.0); ax_ny.set_aspect("equal")
    ax_ny.set_xlabel("Re L"); ax_ny.set_ylabel("Im L"); ax_ny.set_title("Nyquist (whole unit circle), near -1")
    ax_ny.grid(True, alpha=0.3); ax_ny.legend(fontsize=8, loc="lower right")
    return save_figure(fig, path, title=title, outputs=outputs)


def plot_sweep(result, path: str | Path, *, title: str = "", outputs=None) -> Path:
    """Histograms of the per-run metrics of a sweep, one colour per law (grid points pooled), and, for a
    two-parameter grid, a heat map of the worst peak error per law."""
    plt = pyplot()
    runs = result.runs
    laws = sorted({r["law"] for r in runs})
    design_keys = sorted({k for r in runs for k in r if k.startswith("design.")})
    metrics = [("peak_deviation", "peak |y - y_M|"), ("iae_deviation", "IAE of y - y_M"),
               ("final_error", "final |r - y|"), ("max_u_a", "max |u_a|")]
    heat = len(design_keys) == 2
    ncols = len(metrics) + (len(laws) if heat else 0)
    fig, axes = plt.subplots(1, ncols, figsize=(3.6 * ncols, 3.4), squeeze=False)
    for ax, (key, label) in zip(axes[0], metrics):
        for law in laws:
            v = np.array([r[key] for r in runs if r["law"] == law and not r["diverged"]], dtype=float)
            v = v[np.isfinite(v)]
            if v.size:
                ax.hist(v, bins=40, alpha=0.55, label=f"{law} ({v.size})")
        ax.set_xlabel(label)
        ax.ticklabel_format(axis="x", style="sci", scilimits=(-2, 3))
        ax.grid(True, alpha=0.3)
    axes[0, 0].set_ylabel("runs")
    axes[0, 0].legend(fontsize=7)
    if heat:
        k1, k2 = design_keys
        v1 = sorted({r[k1] for r in runs})
        v2 = sorted({r[k2] for r in runs})
        for ax, law in zip(axes[0, len(metrics):], laws):
            M = np.full((len(v1), len(v2)), np.nan)
            for r in runs:
                if r["law"] == law and not r["diverged"]:
                    i, j = v1.index(r[k1]), v2.index(r[k2])
                    M[i, j] = np.nanmax([M[i, j], r["peak_deviation"]])
            im = ax.imshow(M, origin="lower", aspect="auto")
            ax.set_xticks(range(len(v2)), [f"{v:g}" for v in v2], fontsize=7)
            ax.set_yticks(range(len(v1)), [f"{v:g}" for v in v1], fontsize=7)
            ax.set_xlabel(k2.split(".", 1)[1]); ax.set_ylabel(k1.split(".", 1)[1])
            ax.set_title(f"{law}: worst peak |y - y_M|", fontsize=9)
            fig.colorbar(im, ax=ax)
    return save_figure(fig, path, title=title, dpi=100, outputs=outputs)




def plot_schedule(check: dict[str, Any] | None, margins: dict[str, Any] | None, path: str | Path, *,
                  title: str = "", outputs=None) -> Path:
    """A scheduled design along its table nodes: from a check report the right-half-plane zeros of ``H1``
    and each law's closed-loop spectral radius; from a margins report each law's gain, phase, delay and
    disk margins.  Every panel has p on x (the schedule's variable) and a plain (offset-free) y axis."""
    plt = pyplot()
    report = check if check is not None else margins
    sch = report["schedule"]
    p = np.array([pt["p"] for pt in sch["points"]])
    panels = []
    if check is not None:
        panels.append(("right-half-plane zeros of H1 [rad/s]",
                       {"Re z": [max((z[0] for z in pt["nmp_zeros"]), default=np.nan) for pt in sch["points"]]}))
        laws = list(sch["points"][0]["laws"])
        panels.append(("closed-loop spectral radius", {law: [pt["laws"][law].get("spectral_radius") or np.nan
                                                             for pt in sch["points"]] for law in laws}))
    if margins is not None:
        laws = list(sch["points"][0]["laws"])

        def series(key, scale=1.0):
            return {law: [(pt["laws"][law].get(key) or np.nan) * scale if pt["laws"][law].get("realisable") else np.nan
                          for pt in sch["points"]] for law in laws}
        panels += [("gain margin [dB]", series("gain_margin_db")), ("phase margin [deg]", series("phase_margin_deg")),
                   ("delay margin [ms]", series("delay_margin_s", 1e3))]
    fig, axes = plt.subplots(len(panels), 1, figsize=(8, 2.4 * len(panels)), sharex=True, squeeze=False)
    markers = "osd^v<>"
    for ax, (label, data) in zip(axes[:, 0], panels):
        for k, (name, values) in enumerate(data.items()):
            ax.plot(p, np.asarray(values, dtype=float), marker=markers[k % len(markers)], ms=6 - k, lw=1.2, label=name)
        ax.set_ylabel(label)
        ax.ticklabel_format(axis="y", useOffset=False)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="best")
    axes[-1, 0].set_xlabel(f"{sch['variable']} (table nodes)")
    return save_figure(fig, path, title=title, outputs=outputs)
