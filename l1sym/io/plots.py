"""Plots, one style: every figure l1sym draws (commands and studies) is made here.

Matplotlib runs on the Agg backend, imported on first use (``import l1sym`` does not load it).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..analysis.allmargin import freqresp, frequency_grid
from ..analysis.margins import as_engine_loop
from ..choices import METRICS
from ..errors import OutputError
from ..zeros import circle_side
from .files import Outputs
from .text import is_estimate

__all__ = [
    "pyplot",
    "save_figure",
    "plot_format",
    "PLOT_FORMATS",
    "plot_runs",
    "plot_pole_zero",
    "runs_figure",
    "place_legends",
    "legend_inside",
    "legend_covers",
    "pole_zero_figure",
    "plot_loops",
    "plot_sweep",
    "histogram_bins",
    "plot_schedule",
    "honest_range",
    "mark_divergence",
    "divergence_line",
    "plot_distinct",
    "heatmap",
    "shared_range",
    "nyquist_window",
    "disk_in_nyquist",
    "DIVERGED_LABEL",
    "IDENTICAL_RTOL",
    "plot_tradeoff",
]

#: Legend text of the divergence marker (tests find the marker by it).
DIVERGED_LABEL = "diverged at t = "
#: Two series whose difference is below this fraction of the panel's span are drawn as one (dashed, with markers,
#: labelled "identical to ..."): a thinner line under a thicker one would be hidden at any resolution.
IDENTICAL_RTOL = 2e-3
#: ... and a series within this fraction of one drawn before for half its samples or more (and within ten times
#: it everywhere) is dashed (labelled "dashed: on ... most of the time"), so the line under it stays visible.
OVERLAP_RTOL = 1e-2
#: Runs whose peaks differ by more than this factor share a panel on a symlog axis (the small one stays visible).
GROWTH_RATIO = 100.0
#: A diverging run whose panel peak is more than this times the bounded runs' puts the panel on symlog (else the
#: divergence time is marked on the linear axis).
DOMINATES = 10.0
#: Line style of a disk-margin disk's outline in a Nyquist panel (apart from the curves' solid and dashed lines).
DISK_STYLE = (0, (6, 2, 1, 2))
#: Smallest y range a near-constant series is drawn on: this fraction of its magnitude (so 1e-3 dB on a 34 dB gain
#: margin is drawn as the flat line it is, not as a trend on an offset axis).
MIN_REL_SPAN = 0.05


def pyplot():
    """``matplotlib.pyplot`` on the Agg backend (imported on first use)."""
    import matplotlib  # here: matplotlib (0.3-0.6 s) only when a plot is drawn

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # after the backend is chosen

    return plt


#: The formats a plot is written in, by its file name's suffix (any other name: PNG).
PLOT_FORMATS = ("png", "svg", "pdf")
#: Image suffixes of formats that are not written: refused rather than given PNG bytes under their name.
OTHER_IMAGES = ("jpg", "jpeg", "gif", "tif", "tiff", "bmp", "webp", "eps", "ps", "pgf", "raw", "rgba", "jp2")


def plot_format(path: str | Path, what: str = "the plot") -> str:
    """The format a plot named ``path`` is written in: its suffix's (``.png``, ``.svg``, ``.pdf``, any case), PNG
    for any other name.

    Raises
    ------
    OutputError
        A suffix of another image format (``x.jpg``, ``x.eps``): its bytes would not be what its name says.
    """
    suffix = Path(path).suffix.lower().lstrip(".")
    if suffix in PLOT_FORMATS:
        return suffix
    if suffix in OTHER_IMAGES:
        raise OutputError(
            f"{what} {str(path)!r} names a .{suffix} image; plots are written as PNG, SVG or PDF (.png, .svg, .pdf)",
            parameter=what,
        )
    return "png"


def save_figure(fig, path: str | Path, *, title: str = "", dpi: int = 110, outputs=None, rect=None) -> Path:
    """Title (as a suptitle), tight layout, save in the format the name says (:func:`plot_format`), close: every
    figure's ending.

    With ``outputs`` (an :class:`l1sym.io.files.Outputs`) the PNG goes to its temporary (renamed when the
    command commits); otherwise it is written at once, all or nothing, its folder made if missing.  ``rect``:
    the part of the figure the panels fill (room for a figure legend).
    """
    plt = pyplot()
    if title:
        fig.suptitle(title)
    fig.tight_layout(rect=rect)
    path = Path(path)
    try:
        fmt = plot_format(path)
        if outputs is not None:
            fig.savefig(outputs.path(path), dpi=dpi, format=fmt)
        else:
            path.parent.mkdir(parents=True, exist_ok=True)
            with Outputs() as out:
                fig.savefig(out.path(path), dpi=dpi, format=fmt)
                out.commit()
    finally:
        plt.close(fig)
    return path


# -- one style: the axis helpers every figure uses -------------------------------------------------------------------


def honest_range(ax, values=None, *, axis: str = "y", min_span: float | None = None, rel_span: float = MIN_REL_SPAN):
    """Plain tick labels (no offset, no ``1e-3`` multiplier hiding the magnitude) and a range of at least
    ``min_span`` (default ``rel_span`` of the values' magnitude, or 1 around 0), centred on the data.

    Parameters
    ----------
    ax : matplotlib Axes
    values : the data shown on ``axis`` (default: every line's data on ``ax``)
    axis : ``"y"`` or ``"x"``
    min_span : smallest range drawn; a wider data range is drawn as matplotlib chooses

    Returns
    -------
    (lo, hi) : the limits set (or kept)
    """
    ax.ticklabel_format(axis=axis, useOffset=False, style="plain")
    if values is None:
        values = [ln.get_ydata() if axis == "y" else ln.get_xdata() for ln in _data_lines(ax)]
        values = np.concatenate([np.asarray(v, dtype=float).ravel() for v in values]) if values else np.zeros(0)
    v = np.asarray(values, dtype=float).ravel()
    v = v[np.isfinite(v)]
    get, set_ = (ax.get_ylim, ax.set_ylim) if axis == "y" else (ax.get_xlim, ax.set_xlim)
    if v.size == 0:
        return get()
    lo, hi = float(v.min()), float(v.max())
    centre = 0.5 * (lo + hi)
    span = min_span if min_span is not None else (rel_span * abs(centre) if centre != 0 else 1.0)
    if hi - lo >= span:
        return get()
    set_(centre - 0.5 * span, centre + 0.5 * span)
    return get()


def mark_divergence(
    ax, t_div: float, *, linthresh: float | None = None, unit: str = "s", drawn_until: float | None = None
):
    """A diverging series: its axis made symmetric-log (linear within ``linthresh``, so the bounded runs keep
    their shape) and the divergence time marked by a vertical line whose legend entry says when.

    Parameters
    ----------
    ax : matplotlib Axes (its lines drawn already)
    t_div : the divergence time
    linthresh : the linear range of the symlog axis (default: the 99th percentile of |data| before ``t_div``)
    """
    if linthresh is None:
        data = [
            np.asarray(ln.get_ydata(), dtype=float)[np.asarray(ln.get_xdata(), dtype=float) < t_div]
            for ln in ax.get_lines()
        ]
        data = np.abs(np.concatenate([d for d in data if d.size] or [np.ones(1)]))
        data = data[np.isfinite(data) & (data > 0)]
        linthresh = float(np.percentile(data, 99)) if data.size else 1.0
    linthresh = float(10 ** np.ceil(np.log10(linthresh)))  # a power of ten: clean ticks 0, ±linthresh, ...
    top = max(
        (np.nanmax(np.abs(np.asarray(ln.get_ydata(), dtype=float)), initial=0.0) for ln in ax.get_lines()),
        default=linthresh,
    )
    decades = np.log10(max(top, linthresh) / linthresh) if np.isfinite(top) else 1.0
    ax.set_yscale("symlog", linthresh=linthresh, linscale=max(1.5, decades / 2))  # room for the bounded runs
    divergence_line(ax, t_div, unit=unit, drawn_until=drawn_until)
    ax.text(
        0.01,
        0.97,
        f"symlog axis: linear within ±{linthresh:.2g}",
        transform=ax.transAxes,
        fontsize=7,
        va="top",
        ha="left",
        color="0.3",
    )
    return linthresh


def divergence_line(ax, t_div: float, *, unit: str = "s", drawn_until: float | None = None):
    """The divergence time as a dotted red vertical line, its legend entry saying when (the axis left as it is:
    for a panel the diverging run does not dominate).  A run drawn only until ``drawn_until`` (cut before its
    divergence to keep the others' scale) gets the line where its curve ends, the entry saying both times."""
    if drawn_until is not None and drawn_until < t_div:
        return ax.axvline(
            drawn_until,
            color="r",
            ls=":",
            lw=1.4,
            label=f"{DIVERGED_LABEL}{t_div:.3g} {unit} (drawn until {drawn_until:.3g} {unit}, where its curve ends)",
        )
    return ax.axvline(t_div, color="r", ls=":", lw=1.4, label=f"{DIVERGED_LABEL}{t_div:.3g} {unit}")


_STYLES = [("-", None), ("--", "o"), (":", "s"), ("-.", "^"), ("--", "v"), (":", "d")]


def _match(drawn, key, v):
    """The series drawn before that ``v`` (sampled at ``key``) coincides with most closely: (its label, the note),
    or (None, "").  A series identical to one and "on" another most of the time is named identical to the first,
    whichever was drawn first."""
    ok = np.isfinite(v)
    best = None  # (how close: 0 identical, 1 within, 2 on it most of the time; the largest gap), label, note
    for prev_label, pkey, pv, _ in drawn:
        if pkey.shape != key.shape or not np.allclose(pkey, key) or not np.array_equal(np.isfinite(pv), ok):
            continue
        if not ok.any():
            return prev_label, f"identical to {prev_label}"
        a, b = v[ok], pv[ok]
        # the smaller of the two series' own sizes: a growing series is never "on" a bounded one
        span = max(min(max(np.ptp(c.real), np.ptp(c.imag), np.max(np.abs(c))) for c in (a, b)), 1e-300)
        gaps = np.abs(a - b)
        if gaps.max() <= IDENTICAL_RTOL * span:
            found = (
                ((0, gaps.max() / span), prev_label, f"identical to {prev_label}")
                if gaps.max() <= 1e-9 * span
                else ((1, gaps.max() / span), prev_label, f"within {100 * gaps.max() / span:.2g} % of {prev_label}")
            )
        elif np.median(gaps) <= OVERLAP_RTOL * span and gaps.max() <= 10 * OVERLAP_RTOL * span:  # on top of it
            # half of the time or more, never far from it
            found = ((2, float(np.median(gaps)) / span), prev_label, f"dashed: on {prev_label} most of the time")
        else:
            continue
        if best is None or found[0] < best[0]:
            best = found
    return (None, "") if best is None else best[1:]


def plot_distinct(ax, x, y, *, label: str, color=None, lw: float = 1.3, along=None, **kwargs):
    """Plot ``y(x)``; a series that coincides with one drawn before on ``ax`` (within :data:`IDENTICAL_RTOL`
    of the panel's span everywhere, or within :data:`OVERLAP_RTOL` for half its samples) gets the next dash
    style and sparse open markers (the first pair no line of its colour on ``ax`` has) and a label saying so ("identical to ...", "within 0.1 % of ...", "dashed:
    on ... most of the time"), so that no line hides another.

    ``along``: the curve's parameter (a Nyquist curve's frequencies), when the series are compared as points
    (x, y) at equal parameter rather than as y at equal x.  Returns the Line2D."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    key, v = (x, y) if along is None else (np.asarray(along, dtype=float), x + 1j * y)
    drawn = getattr(ax, "_l1sym_series", [])
    same, note = _match(drawn, key, v)
    if same is None:
        (line,) = ax.plot(x, y, color=color, lw=lw, label=label, **kwargs)
    else:
        n_same = sum(1 for lab, _, _, of in drawn if lab == same or of == same)
        # the first style from there that no line of this colour on the panel has: two series on different
        # curves are told apart too (a law's sigma1 and sigma2, each on another law's)
        from matplotlib.colors import to_hex  # here: matplotlib only when plotting

        taken = {(to_hex(ln.get_color()), str(ln.get_linestyle()), str(ln.get_marker())) for ln in ax.get_lines()}
        first = min(n_same, len(_STYLES) - 1)
        free = [
            st
            for st in _STYLES[first:] + _STYLES[1:first]
            if color is None or (to_hex(color), st[0], str(st[1])) not in taken
        ]
        ls, mk = (free or [_STYLES[first]])[0]
        kwargs = {k: w for k, w in kwargs.items() if k not in ("marker", "ls", "linestyle", "ms", "markersize", "mfc")}
        every = max(1, x.size // 12)
        (line,) = ax.plot(
            x,
            y,
            color=color,
            lw=lw + 0.4,
            ls=ls,
            marker=mk,
            ms=5,
            markevery=(n_same * every // 3, every),
            mfc="none",
            label=f"{label} ({note})",
            **kwargs,
        )
    drawn.append((label, key, v, same))
    ax._l1sym_series = drawn
    return line


def shared_range(*arrays) -> tuple[float, float]:
    """The (min, max) over the finite values of every array: one colour scale for the panels that compare
    (widened around a constant)."""
    v = np.concatenate([np.asarray(a, dtype=float).ravel() for a in arrays])
    v = v[np.isfinite(v)]
    if v.size == 0:
        return 0.0, 1.0
    lo, hi = float(v.min()), float(v.max())
    if lo == hi:
        lo, hi = lo - 0.5 * abs(lo or 1.0), hi + 0.5 * abs(hi or 1.0)
    return lo, hi


def heatmap(
    ax,
    M,
    xticks: Sequence,
    yticks: Sequence,
    *,
    xlabel: str,
    ylabel: str,
    cbar_label: str,
    vmin: float | None = None,
    vmax: float | None = None,
    centre: float | None = None,
    cmap: str = "viridis",
    fmt: str = ".3g",
    missing: str = "diverged",
    colorbar: bool = True,
):
    """A heat map of ``M`` (rows: ``yticks``, columns: ``xticks``) with each cell's value written in it, a colour
    scale covering the data (or ``vmin``..``vmax`` shared with other panels), units in the axis labels.

    ``centre`` makes a diverging scale around that value (e.g. 1 for a ratio; log-scaled when the range is
    positive and spans more than a factor 3).  NaN cells are drawn grey with the text ``missing``.
    Returns the AxesImage.
    """
    from matplotlib import colors  # here: matplotlib only when a plot is drawn

    M = np.asarray(M, dtype=float)
    lo, hi = shared_range(M)
    vmin = lo if vmin is None else vmin
    vmax = hi if vmax is None else vmax
    norm: colors.Normalize
    if centre is not None and vmin < centre < vmax:
        norm = (
            colors.LogNorm(vmin=vmin, vmax=vmax)
            if vmin > 0 and vmax / vmin > 3
            else colors.TwoSlopeNorm(vcenter=centre, vmin=vmin, vmax=vmax)
        )
        if isinstance(norm, colors.LogNorm):  # a log scale centred on ``centre``: symmetric in ratio
            r = max(vmax / centre, centre / vmin)
            norm = colors.LogNorm(vmin=centre / r, vmax=centre * r)
    else:
        norm = colors.Normalize(vmin=vmin, vmax=vmax)
    cm = pyplot().get_cmap(cmap).with_extremes(bad="0.85")
    im = ax.imshow(np.ma.masked_invalid(M), origin="lower", cmap=cm, norm=norm, aspect="auto", interpolation="nearest")
    ax.set_xticks(range(len(xticks)), [str(v) for v in xticks])
    ax.set_yticks(range(len(yticks)), [str(v) for v in yticks])
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    for i in range(M.shape[0]):
        for j in range(M.shape[1]):
            v = M[i, j]
            if np.isfinite(v):
                shade = np.mean(cm(norm(v))[:3])
                ax.text(
                    j,
                    i,
                    format(v, fmt),
                    ha="center",
                    va="center",
                    fontsize=8,
                    color="white" if shade < 0.45 else "black",
                )
            else:
                ax.text(j, i, missing, ha="center", va="center", fontsize=7, color="0.2")
    if colorbar:
        from matplotlib.ticker import FuncFormatter  # here: matplotlib only when a plot is drawn

        cb = ax.figure.colorbar(im, ax=ax, shrink=0.9)
        cb.set_label(cbar_label)
        if isinstance(norm, colors.LogNorm):  # plain numbers (2, 5, 0.5), not 2 x 10^0
            major = FuncFormatter(lambda v, _: f"{v:g}")
            minor = FuncFormatter(lambda v, _: f"{v:g}" if round(v / 10 ** np.floor(np.log10(v))) in (2, 5) else "")
            cb.ax.yaxis.set_major_formatter(major)
            cb.ax.yaxis.set_minor_formatter(minor)
    return im


def disk_in_nyquist(alpha: float | None) -> tuple[complex, float] | None:
    """Centre and radius, in the Nyquist plane, of the balanced disk margin ``alpha``'s critical disk: the
    points ``-1/f`` for the gains ``f`` of the disk (``|1/(1 + L) - 1/2| = 1/alpha``); its diameter on the real
    axis is ``[-(2 + alpha)/(2 - alpha), -(2 - alpha)/(2 + alpha)]``.  None for ``alpha >= 2`` (a half-plane)."""
    if alpha is None or not 0 < alpha < 2:
        return None
    a, b = -(2 + alpha) / (2 - alpha), -(2 - alpha) / (2 + alpha)
    return complex(0.5 * (a + b), 0.0), 0.5 * (b - a)


def nyquist_window(ax, disks: Sequence[tuple[str, float | None, Any]] = (), *, half_width: float = 2.0):
    """A Nyquist panel windowed around -1 (``half_width`` each way): the unit circle, the critical point, each
    law's disk-margin disk (``(law, alpha, colour)``) as an outline -- not shaded: a disk near alpha = 2
    reaches far left and would fill the panel -- dash-dotted, with its real-axis extent in the legend, equal axes.  Curves
    leaving the window are clipped."""
    t = np.linspace(0, 2 * np.pi, 400)
    ax.plot(np.cos(t), np.sin(t), color="0.4", ls=":", lw=0.9, label="unit circle")
    ax.plot([-1], [0], "k+", ms=12, mew=2)
    reach = half_width
    for law, alpha, col in disks:
        d = disk_in_nyquist(alpha)
        if d is None:
            continue
        c, r = d
        far, near = c.real - r, c.real + r
        ax.plot(
            c.real + r * np.cos(t),
            r * np.sin(t),
            color=col,
            lw=0.9,
            ls=DISK_STYLE,
            label=f"{law}: disk margin α = {alpha:.3g}\n(disk on [{far:.3g}, {near:.3g}])",
        )
    ax.set_xlim(-1 - reach, -1 + reach)
    ax.set_ylim(-reach, reach)
    ax.set_aspect("equal")
    ax.set_xlabel("Re L")
    ax.set_ylabel("Im L")
    ax.grid(True, alpha=0.3)


def _margin_label(e: dict[str, Any]) -> str:
    """A legend line with one channel's margins as its JSON has them (``∞`` only where the JSON has null)."""
    gm, pm, dm = e.get("gain_margin"), e.get("phase_margin_deg"), e.get("delay_margin_s")
    gm_txt = f"GM {gm:.3g} ({e['gain_margin_db']:.3g} dB)" if gm is not None else "GM ∞"
    pm_txt = f"PM {pm:.3g} deg" if pm is not None else "PM ∞"
    dm_txt = f"DM {'≈' if is_estimate(e) else ''}{dm:.3g} s" if dm is not None else "DM ∞"
    return f"{gm_txt},\n{pm_txt}, {dm_txt}"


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
    """The y label of a signal's panel, with its unit when every entry shares one (σ̂: its matched entries' unit,
    the input's; the unmatched entries are coordinates along B_2)."""
    base = {
        "y": "output y",
        "u_a": "adaptive signal u_a",
        "sigma_hat": "estimate σ̂",
        "x": "state x",
        "u": "plant input u",
    }[sig]
    kinds = {"y": "outputs", "u_a": "inputs", "u": "inputs", "x": "states", "sigma_hat": "inputs"}
    if names is None:
        return base
    units = set(names["units"][kinds[sig]])
    entries = names["names"][kinds[sig]]
    head = f"{base.rsplit(' ', 1)[0]} {entries[0]}" if len(entries) == 1 and sig in ("y", "x") else base
    if sig == "sigma_hat":
        return (
            f"estimate σ̂ (matched entries [{units.pop()}])" if len(units) == 1 and None not in units else "estimate σ̂"
        )
    return f"{head} [{units.pop()}]" if len(units) == 1 and None not in units else head


def _data_lines(ax) -> list:
    """The lines of ``ax`` drawn in data coordinates (not axvline/axhline markers)."""
    return [ln for ln in ax.get_lines() if ln.get_transform() == ax.transData]


def _shown_values(ax, xlim) -> np.ndarray:
    parts = [
        np.asarray(ln.get_ydata(), dtype=float)[
            (np.asarray(ln.get_xdata()) >= xlim[0]) & (np.asarray(ln.get_xdata()) <= xlim[1])
        ]
        for ln in _data_lines(ax)
    ]
    shown = np.concatenate([v for v in parts if v.size] or [np.zeros(1)])
    return shown[np.isfinite(shown)] if np.isfinite(shown).any() else np.zeros(1)


def _runs_panel(ax, sig, runs, names, colors, diverged, xlim):
    """One signal's panel of :func:`plot_runs`: every run's entries, coinciding lines made distinct, a
    diverging run on a symlog axis with its divergence time marked, a near-constant panel on an honest range."""
    if sig == "y":
        first = runs[0][1]
        for j in range(first.r.shape[1]):
            ax.plot(first.t, first.r[:, j], "k--", lw=1, label="r" if j == 0 else None)
    for k, (label, res) in enumerate(runs):
        data = getattr(res, sig)
        suffixes = _entry_names(sig, data.shape[1], names)
        for j in range(data.shape[1]):
            suffix = suffixes[j] if data.shape[1] > 1 else ""
            col = (
                colors[(k * max(1, data.shape[1]) + j) % len(colors)] if data.shape[1] > 1 else colors[k % len(colors)]
            )
            plot_distinct(ax, res.t, data[:, j], label=f"{label}{suffix}", color=col)
    ax.set_ylabel(_axis_label(sig, names))
    ax.grid(True, alpha=0.3)
    lo_t, hi_t = xlim if xlim else (runs[0][1].t[0], runs[0][1].t[-1])
    t_div = [t for t in diverged.values() if t is not None and lo_t <= t <= hi_t]
    bounded = [
        getattr(res, sig)[(res.t >= lo_t) & (res.t <= hi_t)] for label, res in runs if diverged.get(label) is None
    ]
    peaks = [np.nanmax(np.abs(getattr(res, sig)[(res.t >= lo_t) & (res.t <= hi_t)]), initial=0.0) for _, res in runs]
    spread = max(peaks) / min(peaks) if len(peaks) > 1 and min(peaks) > 0 else 1.0
    unit = names["units"]["t"] if names else "s"
    ref = np.abs(np.concatenate([b.ravel() for b in bounded])) if bounded else np.zeros(0)
    ref = ref[np.isfinite(ref)]
    bound = float(np.max(ref)) if ref.size else 0.0
    if t_div:  # the first divergence, and where that run's drawn curve ends (a run cut for the scale)
        first = min((t, label) for label, t in diverged.items() if t is not None and lo_t <= t <= hi_t)
        until = {label: float(res.t[-1]) for label, res in runs}.get(first[1])
    if t_div and max(peaks) > DOMINATES * bound:  # the diverging run would flatten the others: symlog
        mark_divergence(ax, first[0], linthresh=1.2 * bound if bound > 0 else None, unit=unit, drawn_until=until)
    elif t_div:
        divergence_line(ax, first[0], unit=unit, drawn_until=until)
    elif spread > GROWTH_RATIO:  # one run growing (not yet diverged) would flatten the others on a linear axis
        lin = float(10 ** np.ceil(np.log10(1.2 * min(peaks))))  # a power of ten: clean ticks
        ax.set_yscale("symlog", linthresh=lin, linscale=max(1.5, np.log10(spread) / 2))
        ax.text(
            0.01,
            0.97,
            f"symlog axis (runs differ {spread:.3g}x): linear within ±{lin:.2g}",
            transform=ax.transAxes,
            fontsize=7,
            va="top",
            ha="left",
            color="0.3",
        )
    if ax.get_yscale() == "symlog":  # the range of what is shown, not of the whole run
        shown = _shown_values(ax, (lo_t, hi_t))
        ax.set_ylim(
            min(float(shown.min()) * 1.5, -0.5 * ax.yaxis.get_transform().linthresh),
            max(float(shown.max()) * 1.5, 0.5 * ax.yaxis.get_transform().linthresh),
        )
    else:
        if xlim:
            shown = _shown_values(ax, xlim)
            lo, hi = float(np.min(shown)), float(np.max(shown))
            pad = 0.08 * (hi - lo) if hi > lo else 0.1 * max(1.0, abs(hi))
            ax.set_ylim(lo - pad, hi + pad)
        honest_range(ax, _shown_values(ax, xlim or (lo_t, hi_t)), min_span=None)


#: Where :func:`legend_inside` tries a legend inside the axes, in order (:func:`place_legends` then goes outside).
LEGEND_PLACES = (
    "upper right",
    "upper left",
    "lower right",
    "lower left",
    "center right",
    "center left",
    "upper center",
    "lower center",
)


def legend_covers(ax, legend=None) -> bool:
    """Does ``legend`` (default: the axes' own) lie over a drawn line or marker of ``ax`` (data, or a vertical
    mark such as a divergence time), or over one of its texts (a symlog note)?  Measured in display pixels at the figure's present layout."""
    from matplotlib.path import Path as MplPath  # here: matplotlib only when a plot is drawn (module docstring)

    legend = legend or ax.get_legend()
    if legend is None:
        return False
    renderer = ax.figure.canvas.get_renderer()
    box = legend.get_window_extent(renderer)
    if not box.overlaps(ax.get_window_extent(renderer)):
        return False  # outside the axes
    for ln in ax.get_lines():  # data lines and markers such as a divergence time's axvline, each in its transform
        if not ln.get_visible():
            continue
        xy = np.asarray(ln.get_xydata(), dtype=float).reshape(-1, 2)
        xy = xy[np.all(np.isfinite(xy), axis=1)]
        if xy.shape[0] == 0:
            continue
        pts = ln.get_transform().transform(xy)
        px = ax.figure.dpi / 72.0  # points to pixels: a line's width and a marker's size reach beyond its path
        if ln.get_linestyle() not in ("None", "none", "", " ") and pts.shape[0] > 1:
            if MplPath(pts).intersects_bbox(box.padded(0.5 * ln.get_linewidth() * px + 1.0), filled=False):
                return True
        if ln.get_marker() not in (None, "None", "none", "", " "):
            if np.any(_inside(box.padded(0.5 * ln.get_markersize() * px + 1.0), pts)):
                return True
    return any(t.get_visible() and t.get_text() and t.get_window_extent(renderer).overlaps(box) for t in ax.texts)


def _inside(box, pts) -> np.ndarray:
    return (pts[:, 0] >= box.x0) & (pts[:, 0] <= box.x1) & (pts[:, 1] >= box.y0) & (pts[:, 1] <= box.y1)


def legend_inside(ax, **kwargs):
    """A legend at the first of :data:`LEGEND_PLACES` where it covers no data (``best`` minimises overlap but
    accepts some), judged at the figure's present layout; None (no legend left) where every place covers some."""
    ax.figure.canvas.draw()  # the limits and text sizes the boxes are measured with
    for loc in LEGEND_PLACES:
        leg = ax.legend(loc=loc, **kwargs)
        if not legend_covers(ax, leg):
            return leg
    ax.get_legend().remove()
    return None


def _legend_outside(ax, where: str, **kwargs):
    if where == "below":
        return ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.16), borderaxespad=0.0, **kwargs)
    return ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, **kwargs)


def place_legends(fig, axes, *, outside: str = "right", rounds: int = 3, **kwargs):
    """Every panel's legend where it covers no data at the figure's final layout.

    The layout is made first (``tight_layout``, as :func:`save_figure` makes it; a title belongs on the figure
    before this call), then each legend placed inside where it fits; a legend that fits nowhere inside goes
    outside, on the ``right`` (the figure widened by the widest of those, so the panels keep their width: main
    shrank them, and legends placed before the layout then hung over the axis labels) or ``below`` its panel.
    The inside places are checked again at the new layout, ``rounds`` times at most."""
    width, height = fig.get_size_inches()
    out: set[int] = set()
    for _ in range(rounds):
        fig.tight_layout()
        for i, ax in enumerate(axes):
            if i not in out and legend_inside(ax, **kwargs) is None:
                out.add(i)
        if not out:
            return
        legends = {i: _legend_outside(axes[i], outside, **kwargs) for i in sorted(out)}
        if outside == "right":
            renderer = fig.canvas.get_renderer()
            extra = max(leg.get_window_extent(renderer).width for leg in legends.values()) / fig.dpi
            fig.set_size_inches(width + extra + 0.15, height)
        fig.tight_layout()
        fig.canvas.draw()
        if all(i in out or not legend_covers(ax) for i, ax in enumerate(axes)):
            return


def plot_runs(
    runs: Sequence[tuple[str, Any]],
    path: str | Path,
    *,
    title: str = "",
    signals: Sequence[str] = ("y", "u_a", "sigma_hat"),
    xlim=None,
    outputs=None,
    names: dict[str, Any] | None = None,
    diverged: dict[str, float | None] | None = None,
    y_M=None,
) -> Path:
    """Plot several :class:`~l1sym.simulate.closed_loop.SimulationResult` runs, one panel per signal.

    Parameters
    ----------
    runs : sequence of (label, result)
    path : output PNG
    signals : which of ``y``, ``u_a``, ``sigma_hat``, ``x``, ``u`` to draw; the
        reference is drawn with ``y``.
    names : the plant's ``names`` and ``units`` record (:func:`l1sym.design.record.plant_record`), for the
        labels; default ``[j]`` and no units.
    diverged : {label: time} of the runs that diverged (default: each result's ``diverged_at_s``); a panel
        holding one is drawn on a symlog axis with the time marked.
    y_M : (rows, m) array, optional
        The desired response at the first run's rows (:func:`l1sym.simulate.sweep.desired_for_run`), drawn in
        the ``y`` panel under the runs.

    Notes
    -----
    A line identical to one drawn before it (within :data:`IDENTICAL_RTOL` of the panel) is dashed with markers
    and labelled "identical to ..."; a near-constant panel keeps a range of :data:`MIN_REL_SPAN` of its value
    with plain tick labels (no offset).
    """
    fig = runs_figure(runs, title=title, signals=signals, xlim=xlim, names=names, diverged=diverged, y_M=y_M)
    return save_figure(fig, path, outputs=outputs)


def runs_figure(runs, *, title="", signals=("y", "u_a", "sigma_hat"), xlim=None, names=None, diverged=None, y_M=None):
    """The figure of :func:`plot_runs`, not yet saved."""
    plt = pyplot()
    div = {label: res.diverged_at_s for label, res in runs}
    div.update(diverged or {})
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    fig, axes = plt.subplots(len(signals), 1, figsize=(8, 2.6 * len(signals)), sharex=True, squeeze=False)
    for ax, sig in zip(axes[:, 0], signals):
        if xlim:
            ax.set_xlim(*xlim)
        if sig == "y" and y_M is not None:
            y_M = np.asarray(y_M, dtype=float).reshape(runs[0][1].t.size, -1)
            for j in range(y_M.shape[1]):
                ax.plot(
                    runs[0][1].t,
                    y_M[:, j],
                    color="0.45",
                    lw=2.4,
                    alpha=0.55,
                    label="y_M (design model, Eq. 2)" if j == 0 else None,
                    zorder=1,
                )
        _runs_panel(ax, sig, runs, names, colors, div, xlim)
        if xlim:
            ax.set_xlim(*xlim)
    axes[-1, 0].set_xlabel(f"t [{names['units']['t'] if names else 's'}]")
    if title:
        axes[0, 0].set_title(title)
    place_legends(fig, list(axes[:, 0]), fontsize=8)
    return fig


def plot_pole_zero(
    report: dict[str, Any], path: str | Path, *, laws: Sequence[str] | None = None, title: str = "", outputs=None
) -> Path:
    """Pole-zero maps of several laws' closed loops overlaid (the JSON document of
    :func:`l1sym.analysis.check.check_config`, its ``to_dict()``).

    Left: the z-plane around z = 1 (where a fast-sampled loop's dynamics
    crowd), with the unit circle; poles and zeros farther than 0.5 from z = 1
    (the deadbeat predictor error near z = 0, sampling zeros near z = -1) are
    counted in the legend.  Right: the same as ``s = ln(z) / Ts``.
    Crosses are closed-loop poles, circles the transmission zeros of the
    disturbance paths f1 -> y and f2 -> y; earlier laws are drawn larger so
    that coinciding markers stay visible.  A pole on or outside the unit circle
    (:func:`l1sym.zeros.circle_side`) is drawn last, filled red over
    every other marker, with both panels' limits widened to show it: a zero
    that cancels it in a disturbance path must not hide it.
    """
    fig = pole_zero_figure(report, laws=laws)
    return save_figure(fig, path, title=title, outputs=outputs)


def pole_zero_figure(report: dict[str, Any], *, laws: Sequence[str] | None = None):
    """The figure of :func:`plot_pole_zero`, not yet saved."""
    plt = pyplot()
    Ts = report["Ts"]
    laws = [law for law in (laws or report["laws"]) if report["laws"].get(law, {}).get("realisable")]
    fig, (az, as_) = plt.subplots(1, 2, figsize=(11, 5))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    s_extent, z_extent = 1.0, 1e-3
    bad = []
    for k, law in enumerate(laws):
        e = report["laws"][law]
        col = colors[k % len(colors)]
        size = 12 - 4 * min(k, 1.5)
        poles = np.array([complex(*p) for p in e["poles"]])
        zeros = np.array(
            [complex(*z) for path, v in e["closed_loop_zeros"].items() if path != "r->y" for z in v["zeros"]],
            dtype=complex,
        )
        stable = "stable" if e["internally_stable"] else "UNSTABLE"
        off_p = int(np.sum(np.abs(poles - 1.0) >= 0.5))
        off_z = int(np.sum(np.abs(zeros - 1.0) >= 0.5))
        if poles.size:
            bad += [(law, p) for p in poles[circle_side(poles) != "inside"]]
        for data, mk, label in (
            (poles, "x", f"{law} poles ({stable}; {off_p} off the panel)"),
            (zeros, "o", f"{law} zeros f->y ({off_z} off the panel)"),
        ):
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
    z_right, lim = 1 + 0.4 * w, 1.5 * s_extent
    s_right = 0.4 * lim
    if bad:
        zb = np.array([p for _, p in bad], dtype=complex)
        sb = np.log(zb.astype(complex)) / Ts
        words = ", ".join(dict.fromkeys(f"{law} {_c(v)}" for (law, _), v in zip(bad, sb)))
        kw = {"marker": "X", "ls": "none", "ms": 13, "mfc": "red", "mec": "k", "mew": 0.8, "zorder": 10}
        near = np.abs(zb - 1.0) < 0.5
        az.plot(zb[near].real, zb[near].imag, label=f"pole(s) on or outside |z| = 1: s = {words}", **kw)
        as_.plot(sb.real, sb.imag, **kw)
        if np.any(near):
            z_right = max(z_right, 1 + 1.25 * float(np.max(zb[near].real - 1.0)))
        s_right = max(s_right, 1.25 * float(np.max(sb.real)), 0.1 * lim)
    az.set_xlim(1 - w, z_right)
    az.set_ylim(-0.7 * w, 0.7 * w)
    az.set_xlabel("Re z")
    az.set_ylabel("Im z")
    az.set_title("z-plane near z = 1 (unit circle drawn)")
    az.grid(True, alpha=0.3)
    az.legend(fontsize=7, loc="lower left")
    as_.set_xlim(-lim, s_right)
    as_.set_ylim(-0.7 * lim, 0.7 * lim)
    as_.axvline(0, color="k", lw=0.8)
    as_.set_xlabel("Re s = Re ln(z)/Ts  [1/s]")
    as_.set_ylabel("Im s  [rad/s]")
    as_.set_title("the same, as s = ln(z)/Ts")
    as_.grid(True, alpha=0.3)
    return fig


def _c(s: complex) -> str:
    return f"{s.real:.3g}" if abs(s.imag) < 1e-9 * max(1.0, abs(s)) else f"{s.real:.3g}{s.imag:+.3g}j"


def plot_loops(
    loops: dict[str, Any],
    margins: dict[str, Any],
    path: str | Path,
    *,
    title: str = "",
    outputs=None,
    at: str = "adaptive",
    channels: Sequence[int] | None = None,
) -> Path:
    """Bode (gain and phase of L, crossovers marked) and Nyquist of several laws' loops overlaid, every channel of a
    multi-input loop (or those in ``channels``) drawn and labelled, loop-at-a-time; for m > 1 also the singular
    values of the whole loop ``L(e^(j omega Ts))`` (python-control's ``singular_values_response``).  The legends
    sit in a column of their own (they never cover a curve); each curve's entry has its own margins, as the
    table prints them; an inset shows the Nyquist curves near the origin, where they cross the negative real
    axis at -1/GM.

    Parameters
    ----------
    loops : {law: LinearLoops}
    margins : the ``laws`` part of the margins JSON (``margins_config(...).to_dict()["laws"]``)
    at : the (discrete) break of the loops, a key of :data:`l1sym.analysis.margins.LOOP_BREAKS`
    channels : channel indices to draw (default: all)
    """
    plt = pyplot()
    m = next(iter(loops.values())).m
    chans = list(range(m)) if channels is None else [int(c) for c in channels]
    fig = plt.figure(figsize=(14, 7.0 if m == 1 else 9.5))
    grid = fig.add_gridspec(2, 3, width_ratios=(1.0, 1.0, 0.6))
    ax_mag = fig.add_subplot(grid[0, 0])
    ax_ph = fig.add_subplot(grid[1, 0], sharex=ax_mag)
    ax_ny = fig.add_subplot(grid[:, 1] if m == 1 else grid[0, 1])
    ax_sv = fig.add_subplot(grid[1, 1], sharex=ax_mag) if m > 1 else None
    ax_leg = fig.add_subplot(grid[:, 2])
    ax_leg.axis("off")
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    whole = {law: as_engine_loop(lp, at) for law, lp in loops.items()}
    curves = [(law, c, whole[law].channel(c)) for law in loops for c in chans]
    # one colour per curve: a channel drawn on top of another (dashed by plot_distinct) stays told apart by it
    curve_color = {(law, c): colors[k % len(colors)] for k, (law, c, _) in enumerate(curves)}
    law_color = {law: curve_color[(law, chans[0])] for law in loops}
    w = np.unique(np.concatenate([frequency_grid(loop) for _, _, loop in curves]))  # one grid: coinciding
    w = w[w > 0]  # curves are found
    reach, near0 = 1.5, 0.0  # the Nyquist window (around -1) and the inset's (around 0)
    handles = []
    nyquist_points = []
    for k, (law, c, loop) in enumerate(curves):
        col = curve_color[(law, c)]
        ls = ("-", "--", ":", "-.")[list(loops).index(law) % 4]
        e = margins.get(law, {})
        ce = (e.get("channels") or [{}] * m)[c] if m > 1 else e
        label = law if m == 1 else f"{law} [{ce.get('name') or c}]"
        L = freqresp(loop, w, fast=True)[:, 0, 0]
        ph = np.degrees(np.unwrap(np.angle(L)))
        plot_distinct(ax_mag, w, 20 * np.log10(np.abs(L)), color=col, ls=ls, label=label)
        plot_distinct(ax_ph, w, ph, color=col, ls=ls, label=label)
        for g in ce.get("gain_crossovers") or []:
            if g["rad_s"] and np.isfinite(g["rad_s"]):
                ax_mag.plot(g["rad_s"], 0.0, "o", color=col, mfc="none", ms=9)
                ax_ph.plot(g["rad_s"], np.interp(g["rad_s"], w, ph), "o", color=col, mfc="none", ms=9)
        for wc in ce.get("phase_crossover_rad_s") or []:
            if wc is not None and np.isfinite(wc):
                v = freqresp(loop, [wc])[0, 0, 0]
                ax_mag.plot(wc, 20 * np.log10(abs(v)), "s", color=col, mfc="none", ms=9)
        full = np.concatenate([L, np.conj(L[::-1])])
        line = plot_distinct(
            ax_ny,
            full.real,
            full.imag,
            label=label,
            color=col,
            lw=1.2 + 0.8 * (k == 0),  # curves meet
            ls=ls,
            along=np.concatenate([w, -w[::-1]]),
        )
        j = int(np.argmin(np.abs(1.0 + L)))
        ax_ny.plot(L[j].real, L[j].imag, "x", color=col, ms=8, mew=1.6)
        reach = max(reach, 1.25 * abs(1.0 + L[j]), 1.1 * abs(L[j].imag))
        gm = ce.get("gain_margin")
        if gm:
            near0 = max(near0, 2.0 / gm)
        nyquist_points.append((full, col, line))
        stable = e.get("internally_stable")
        text = "closed loop UNSTABLE: no margins" if not stable else _margin_label(ce)
        handles += [line, ax_leg.plot([], [], " ", label=text)[0]]
    ax_mag.set_xscale("log")
    ax_mag.axhline(0, color="k", lw=0.8)
    ax_ph.axhline(-180, color="k", lw=0.8, ls="--")
    Ts = next(iter(loops.values())).Ts
    for ax in (ax_mag, ax_ph) + ((ax_sv,) if ax_sv is not None else ()):
        ax.axvline(np.pi / Ts, color="k", lw=0.8, ls=":")
        ax.grid(True, which="both", alpha=0.3)
    ax_mag.set_ylabel("|L| [dB]")
    ax_ph.set_ylabel("phase of L [deg]")
    ax_ph.set_xlabel("omega [rad/s] (dotted: pi/Ts)")
    ax_mag.set_title("Bode of L (o gain crossover, [] phase crossover)", fontsize=9)
    disks = []
    for law in loops:
        e = margins.get(law, {})
        if e.get("internally_stable"):
            alpha = (e.get("disk_margin") or {}).get("alpha")
            disks.append((law if m == 1 else f"{law} multi-loop", alpha, law_color[law]))
            d = disk_in_nyquist(alpha)
            if d is not None and -(d[0].real + d[1]) < 0.5:  # the disk's near edge, where the curve meets it
                near0 = max(near0, -1.5 * (d[0].real + d[1]))
    nyquist_window(ax_ny, disks, half_width=min(reach, 6.0))
    ax_ny.set_title("Nyquist around -1 (x: closest approach to -1; curves clipped)", fontsize=9)
    if near0 > 0:
        _origin_inset(ax_ny, nyquist_points, min(near0, 0.5), disks)
    extra = [ln for ln in ax_ny.get_lines() if ln.get_label() == "unit circle" or "disk margin" in str(ln.get_label())]
    head = "each channel with\nthe others closed:" if m > 1 else None
    first = ax_leg.legend(
        handles=handles + extra, loc="upper left", fontsize=8, frameon=False, borderaxespad=0.0, title=head
    )
    if ax_sv is not None:
        ax_leg.add_artist(first)
        sv = _singular_values_panel(ax_sv, whole, w, law_color)
        ax_leg.legend(handles=sv, loc="lower left", fontsize=8, frameon=False, borderaxespad=0.0)
    return save_figure(fig, path, title=title, outputs=outputs)


def _origin_inset(ax, points, radius: float, disks: Sequence[tuple[str, float | None, Any]] = ()) -> None:
    """An inset of the Nyquist panel around the origin (``radius`` each way), where the curves cross the negative
    real axis at -1/GM and meet the near edges of the disk-margin disks (drawn dashed, as in the panel: a disk
    near alpha = 2 is far larger than the window around -1 and shows only here), in the corner of the panel the
    curves leave emptiest."""
    x0, x1 = ax.get_xlim()
    y0, y1 = ax.get_ylim()
    # room inside the panel for the inset's tick labels (left, below) and title (above), clear of the panel's own
    corners = {(0.12, 0.1): (x0, y0), (0.58, 0.1): (x1, y0), (0.12, 0.54): (x0, y1), (0.58, 0.54): (x1, y1)}

    def crowd(corner):
        cx, cy = corners[corner]
        sx, sy = 0.4 * (x1 - x0), 0.4 * (y1 - y0)
        return sum(int(np.sum((np.abs(full.real - cx) < sx) & (np.abs(full.imag - cy) < sy))) for full, _, _ in points)

    where = min(corners, key=crowd)
    ins = ax.inset_axes([where[0], where[1], 0.36, 0.36])
    for full, col, line in points:
        ins.plot(full.real, full.imag, color=col, ls=line.get_linestyle(), lw=1.0)
    t = np.linspace(0, 2 * np.pi, 4001)
    shown = False
    for _, alpha, col in disks:
        d = disk_in_nyquist(alpha)
        if d is not None:
            c, r = d
            ins.plot(c.real + r * np.cos(t), r * np.sin(t), color=col, lw=0.9, ls=DISK_STYLE)
            shown = shown or -radius < c.real + r
    ins.axhline(0, color="0.5", lw=0.6)
    ins.axvline(0, color="0.5", lw=0.6)
    ins.set_xlim(-radius, radius)
    ins.set_ylim(-radius, radius)
    ins.set_aspect("equal")
    ins.tick_params(labelsize=6)
    ins.locator_params(nbins=3)
    ins.set_title("near 0: -1/GM" + (", disk edges" if shown else ""), fontsize=7)


def _singular_values_panel(ax, whole: dict[str, Any], w: np.ndarray, law_color: dict[str, Any]) -> list:
    """The singular values of each law's whole loop (every channel at once), in dB, by python-control; returns
    the lines (for a legend outside the panel)."""
    import control as ct  # here: python-control (0.5-1 s) only when a multi-input loop is drawn

    lines = []
    for law, loop in whole.items():
        sys = ct.ss(loop.A, loop.B, loop.C, loop.D, loop.dt)
        sv = ct.singular_values_response(sys, w[w < np.pi / loop.dt] if loop.dt else w)
        mag = np.atleast_2d(np.squeeze(sv.magnitude))
        for i, row in enumerate(mag):
            lines.append(
                plot_distinct(
                    ax,
                    sv.omega,
                    20 * np.log10(row),
                    color=law_color[law],
                    ls=("-", "--", ":", "-.")[i % 4],
                    label=f"{law}: σ{i + 1}(L)",
                )
            )
    ax.axhline(0, color="k", lw=0.8)
    ax.set_xscale("log")
    ax.set_ylabel("singular values of L [dB]")
    ax.set_xlabel("omega [rad/s] (dotted: pi/Ts)")
    ax.set_title("singular values of the whole loop (python-control singular_values_response)", fontsize=9)
    return lines


#: Units of the sweepable design parameters (``design.<key>``), for axis labels.
DESIGN_UNITS = {"Ts": "s", "omega_matched": "rad/s", "omega_unmatched": "rad/s", "omega": "rad/s"}


def _design_label(key: str) -> str:
    short = key.split(".", 1)[1] if "." in key else key
    leaf = short.rsplit(".", 1)[-1]
    return f"{short} [{DESIGN_UNITS[leaf]}]" if leaf in DESIGN_UNITS else short


#: A metric whose drawn values span more than this ratio (largest / smallest positive) gets log-spaced bins on a
#: log axis: on linear bins a spread of decades puts every healthy run in the first bin beside one outlier.
LOG_BINS_RATIO = 100.0
#: Most grid points given a row of histograms each; a larger grid draws these many, the ones with the largest
#: worst peak deviation, and the title says so (every point is in the summary and the JSON).
MAX_HIST_POINTS = 12
#: The per-run metrics drawn as histograms: key, axis label (``{y}``/``{u}``: the output and input units).
HIST_METRICS = (
    ("peak_deviation", "peak |y - y_M|{y}"),
    ("iae_deviation", "IAE of y - y_M [{ys}·s]"),
    ("final_error", "final |r - y|{y}"),
    ("max_u_a", "max |u_a|{u}"),
)


def _grid_points(runs) -> list[tuple]:
    """The grid points of a sweep's runs in order: (point key, ``{design key: value}``)."""
    points: dict[Any, dict[str, Any]] = {}
    for r in runs:
        design = {k: v for k, v in r.items() if k.startswith("design.")}
        points.setdefault(_run_point(r), design)
    return list(points.items())


def _point_title(design: dict[str, Any]) -> str:
    if not design:
        return "the one grid point"
    return ", ".join(
        f"{k.split('.', 1)[1]} = {v:g}"
        + (f" {DESIGN_UNITS[k.rsplit('.', 1)[-1]]}" if k.rsplit(".", 1)[-1] in DESIGN_UNITS else "")
        for k, v in design.items()
    )


def histogram_bins(values: np.ndarray, bins: int = 30) -> tuple[np.ndarray, bool]:
    """Bin edges for the finite ``values`` of one panel and whether they are log-spaced: log when the positive
    values span more than :data:`LOG_BINS_RATIO` (values <= 0 then cannot be drawn; the caller counts them)."""
    v = values[np.isfinite(values)]
    pos = v[v > 0]
    if pos.size and pos.max() > LOG_BINS_RATIO * pos.min():
        return np.geomspace(pos.min(), pos.max(), bins + 1), True
    lo, hi = (float(v.min()), float(v.max())) if v.size else (0.0, 1.0)
    if hi <= lo:  # one value: a bin of +-5 % of it (or +-0.5 around 0) centred on it
        half = 0.05 * abs(lo) or 0.5
        lo, hi = lo - half, hi + half
    return np.linspace(lo, hi, bins + 1), False


def _histogram_panel(ax, runs, key: str, laws: Sequence[str], colors) -> None:
    """One metric of one grid point: per law the runs that did not diverge, the stable ones filled and the ones
    whose loop is not asymptotically stable hatched on top; the legend counts each kind (and the diverged runs,
    not drawn: their metrics are past the divergence bound); a panel with no run to draw says why."""
    drawn = {}
    for law in laws:
        sel = [r for r in runs if r["law"] == law]
        kept = [r for r in sel if not r["diverged"] and r.get(key) is not None and np.isfinite(r[key])]
        drawn[law] = (sel, kept)
    values = np.array([r[key] for _, kept in drawn.values() for r in kept], dtype=float)
    if not values.size:
        counts = "; ".join(f"{law}: {len(sel)} runs, all diverged" for law, (sel, _) in drawn.items())
        ax.text(0.5, 0.5, f"no run to draw\n{counts}", ha="center", va="center", transform=ax.transAxes, fontsize=8)
        ax.set_yticks([])
        ax.set_xticks([])
        return
    edges, log = histogram_bins(values)
    top = 0.0
    for k, law in enumerate(laws):
        sel, kept = drawn[law]
        color = colors[k % len(colors)]
        v = np.array([r[key] for r in kept], dtype=float)
        unstable = np.array([r.get("stable") is False for r in kept], dtype=bool)
        undrawn = int(np.sum(v <= 0)) if log else 0
        ndiv = len(sel) - len(kept)
        judged = any(r.get("stable") is not None for r in kept)
        n_bad = int(unstable.sum())
        parts = [f"{law}: {len(kept) - n_bad} stable" if judged else f"{law}: {len(kept)} runs (stability not judged)"]
        if ndiv:
            parts.append(f"{ndiv} diverged (not drawn)")
        if undrawn:
            parts.append(f"{undrawn} at <= 0 (not on the log axis)")
        n_ok, _, _ = ax.hist(v[~unstable], bins=edges, alpha=0.55, color=color, label=", ".join(parts))
        if n_bad:
            hist_bad, _, _ = ax.hist(
                v[unstable],
                bins=edges,
                fill=False,
                hatch="///",
                edgecolor=color,
                lw=1.0,
                label=f"{law}: {n_bad} unstable (loop not asymptotically stable)",
            )
            top = max(top, float(np.max(hist_bad)))
        top = max(top, float(np.max(n_ok)) if np.size(n_ok) else 0.0)
    if log:
        ax.set_xscale("log")
    else:
        ax.ticklabel_format(axis="x", style="sci", scilimits=(-2, 3), useOffset=False)
    ax.yaxis.get_major_locator().set_params(integer=True)  # counts of runs
    entries = len(ax.get_legend_handles_labels()[1])
    ax.set_ylim(0, max(1.0, top) * (1.2 + 0.15 * entries))  # room for the legend above the bars
    ax.legend(fontsize=6, loc="upper right")


def _run_point(r):
    return r.get("point", tuple(sorted((k, v) for k, v in r.items() if k.startswith("design."))))


def plot_sweep(result, path: str | Path, *, title: str = "", outputs=None, names: dict[str, Any] | None = None) -> Path:
    """Histograms of the per-run metrics of a sweep: a row of panels per grid point (not pooled: each point is
    its own population), one colour per law, the runs whose loop is not asymptotically stable hatched, the counts
    of stable, unstable and diverged runs in the legend, log bins where a metric spans decades
    (:func:`histogram_bins`); and, for a two-parameter grid, a heat map per law of the worst peak deviation, on one
    colour scale shared by the laws, the value written in each cell ("diverged" where every run diverged).

    ``names`` (the plant's names/units record) puts the output and input units on the metric axes.
    """
    plt = pyplot()
    runs = result.runs
    laws = sorted({r["law"] for r in runs})
    design_keys = sorted({k for r in runs for k in r if k.startswith("design.")})
    uy = uu = ""
    if names is not None:
        yu, iu = set(names["units"]["outputs"]), set(names["units"]["inputs"])
        uy = f" [{yu.pop()}]" if len(yu) == 1 and None not in yu else ""
        uu = f" [{iu.pop()}]" if len(iu) == 1 and None not in iu else ""
    metrics = [(key, label.format(y=uy, u=uu, ys=uy[2:-1])) for key, label in HIST_METRICS]
    points = _grid_points(runs)
    note = ""
    if len(points) > MAX_HIST_POINTS:

        def worst(pt):
            v = [r["peak_deviation"] for r in runs if _run_point(r) == pt[0] and not r["diverged"]]
            return max(v, default=np.inf)  # a point where every run diverged is among the worst

        shown = sorted(points, key=worst, reverse=True)[:MAX_HIST_POINTS]
        points = [pt for pt in points if pt in shown]
        note = f" (histograms: the {MAX_HIST_POINTS} grid points of {len(_grid_points(runs))} with the largest worst peak deviation)"
    heat = len(design_keys) == 2
    heat_rows = int(np.ceil(len(laws) / 2)) if heat else 0
    rows = len(points) + heat_rows
    fig = plt.figure(figsize=(16, 2.9 * len(points) + 3.3 * heat_rows + 0.4))
    grid = fig.add_gridspec(rows, 4)
    colors = [f"C{k}" for k in range(10)]
    for i, (pt, design) in enumerate(points):
        sel = [r for r in runs if _run_point(r) == pt]
        for j, (key, label) in enumerate(metrics):
            ax = fig.add_subplot(grid[i, j])
            _histogram_panel(ax, sel, key, laws, colors)
            ax.set_xlabel(label, fontsize=8)
            ax.grid(True, alpha=0.3)
            if j == 0:
                ax.set_ylabel(f"{_point_title(design)}\nruns ({len(sel)} in all)", fontsize=8)
    title = title + note
    if heat:
        k1, k2 = design_keys
        v1 = sorted({r[k1] for r in runs})
        v2 = sorted({r[k2] for r in runs})
        maps = {}
        for law in laws:
            M = np.full((len(v1), len(v2)), np.nan)
            for r in runs:
                if r["law"] == law and not r["diverged"]:
                    i, j = v1.index(r[k1]), v2.index(r[k2])
                    M[i, j] = np.nanmax([M[i, j], r["peak_deviation"]])
            maps[law] = M
        lo, hi = shared_range(*maps.values())
        for n, law in enumerate(laws):
            ax = fig.add_subplot(grid[len(points) + n // 2, 2 * (n % 2) : 2 * (n % 2) + 2])
            heatmap(
                ax,
                maps[law],
                [f"{v:g}" for v in v2],
                [f"{v:g}" for v in v1],
                xlabel=_design_label(k2),
                ylabel=_design_label(k1),
                cbar_label=f"worst peak |y - y_M|{uy}",
                vmin=lo,
                vmax=hi,
            )
            ax.set_title(f"{law}: worst peak |y - y_M| (scale shared by the laws)", fontsize=9)
    top = 1 - 0.25 / fig.get_figheight()  # the title's row, whatever the figure's height
    return save_figure(fig, path, title=title, dpi=100, outputs=outputs, rect=(0, 0, 1, top))


def plot_schedule(
    check: dict[str, Any] | None, margins: dict[str, Any] | None, path: str | Path, *, title: str = "", outputs=None
) -> Path:
    """A scheduled design along its table nodes: from a check report (its JSON) the right-half-plane zeros of ``H1``
    and each law's closed-loop spectral radius; from a margins report each law's gain, phase, delay and
    disk margins.  Every panel has p on x (the schedule's variable) and a plain (offset-free) y axis on at least
    :data:`MIN_REL_SPAN` of its values (a margin constant to 1e-3 dB is drawn flat)."""
    plt = pyplot()
    report = check if check is not None else margins
    assert report is not None, "plot_schedule draws a check or a margins report"
    sch = report["schedule"]
    p = np.array([pt["p"] for pt in sch["points"]])
    panels = []
    if check is not None:
        panels.append(
            (
                "right-half-plane zeros of H1 [rad/s]",
                {"Re z": [max((z[0] for z in pt["nmp_zeros"]), default=np.nan) for pt in sch["points"]]},
            )
        )
        laws = list(sch["points"][0]["laws"])
        panels.append(
            (
                "closed-loop spectral radius",
                {law: [pt["laws"][law].get("spectral_radius") or np.nan for pt in sch["points"]] for law in laws},
            )
        )
    if margins is not None:
        laws = list(sch["points"][0]["laws"])

        def series(key, scale=1.0):
            return {
                law: [
                    (pt["laws"][law].get(key) or np.nan) * scale if pt["laws"][law].get("realisable") else np.nan
                    for pt in sch["points"]
                ]
                for law in laws
            }

        panels += [
            ("gain margin [dB]", series("gain_margin_db")),
            ("phase margin [deg]", series("phase_margin_deg")),
            ("delay margin [ms]", series("delay_margin_s", 1e3)),
        ]
    fig, axes = plt.subplots(len(panels), 1, figsize=(8, 2.4 * len(panels)), sharex=True, squeeze=False)
    markers = "osd^v<>"
    for ax, (label, data) in zip(axes[:, 0], panels):
        for k, (name, values) in enumerate(data.items()):
            v = np.asarray(values, dtype=float)
            plot_distinct(
                ax,
                p,
                v,
                marker=markers[k % len(markers)],
                ms=6 - k,
                lw=1.2,
                label=name if np.isfinite(v).any() else f"{name} (none: not realisable or no margin)",
            )
        ax.set_ylabel(label)
        honest_range(ax)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="best")
    axes[-1, 0].set_xlabel(f"{sch['variable']} (table nodes)")
    return save_figure(fig, path, title=title, outputs=outputs)


_LAW_COLORS = {"original": "tab:blue", "dcgain": "tab:red", "matched": "tab:green", "none": "tab:gray"}


def plot_tradeoff(result, path: str | Path, *, title: str = "", outputs=None) -> Path:
    """``l1sym tune --plot``: the trade-off front of each law on one axes -- the objective against the binding margin
    (every evaluated point that meets the other requirements, faint; the non-dominated ones joined; the optimum
    starred; the requirement's limit dashed)."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 5.0))
    spec = result.spec
    metric = next((r.front_metric for r in result.laws.values() if r.front_metric), None)
    for law, r in result.laws.items():
        color = _LAW_COLORS.get(law)
        if metric is None:
            continue
        pts = [
            (e.values.get(metric), e.values.get(spec.objective))
            for e in result.path
            if e.law == law and e.error is None and e.stable
        ]
        pts = [(x, y) for x, y in pts if x is not None and y is not None and np.isfinite(x) and np.isfinite(y)]
        if pts:
            xs, ys = zip(*pts)
            ax.scatter(xs, ys, s=12, color=color, alpha=0.25, label=f"{law}: evaluated points")
        if r.front:
            fx, fy = zip(*r.front)
            ax.plot(fx, fy, "-", color=color, lw=1.8, label=f"{law}: front (meets the other requirements)")
        bx, by = r.best.values.get(metric), r.best.values.get(spec.objective)
        if bx is not None and by is not None and np.isfinite(bx) and np.isfinite(by):
            ax.plot(
                [bx], [by], "*", ms=14, color=color, mec="k", label=f"{law}: {'optimum' if r.met else 'best (not met)'}"
            )
    req = next((q for q in spec.requirements if q.metric == metric), None)
    if req is not None:
        for lim in (req.min, req.max):
            if lim is not None:
                ax.axvline(lim, color="k", ls="--", lw=1, label=f"requirement {req.text()}")
    unit = lambda k: f" ({METRICS[k].unit})" if METRICS[k].unit else ""  # noqa: E731
    ax.set_xlabel(f"{metric}{unit(metric)}" if metric else "(no margin requirement)")
    ax.set_ylabel(f"{spec.objective}{unit(spec.objective)}")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return save_figure(fig, path, title=title, outputs=outputs)


def runs_png(
    runs: Sequence[tuple[str, Any]],
    *,
    signals: Sequence[str] = ("y", "u_a"),
    names: dict[str, Any] | None = None,
    size: tuple[float, float] = (6.4, 1.9),
    dpi: int = 80,
) -> bytes:
    """The panels of :func:`plot_runs` as PNG bytes, small (``size`` inches per panel, ``dpi``): a notebook's
    picture of a run.

    The figure is a :class:`matplotlib.figure.Figure` drawn by its own Agg canvas, never through pyplot, so a
    notebook's backend and its open figures are left as they were.
    """
    import io

    import matplotlib  # here: matplotlib only when a figure is drawn
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(size[0], size[1] * len(signals)))
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(signals), 1, sharex=True, squeeze=False)
    colors = matplotlib.rcParams["axes.prop_cycle"].by_key()["color"]
    div = {label: res.diverged_at_s for label, res in runs}
    for ax, sig in zip(axes[:, 0], signals):
        _runs_panel(ax, sig, runs, names, colors, div, None)
    axes[-1, 0].set_xlabel(f"t [{names['units']['t'] if names else 's'}]")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()
