"""Wing rock of a slender delta wing: L1 augmentation designed on the trim's Jacobian, flown against the nonlinear
truth (the nonlinear-plant issue; paper Eq. 4 vs Eq. 17 on a SISO plant).

The case is ``analysis/cases/wing_rock.toml``: the Elzebda-Nayfeh-Mook regressor model of an 80-degree delta
wing at 25 degrees angle of attack, in the model's NON-DIMENSIONAL time.  This script

* integrates the unforced wing (scipy) and measures its limit cycle;
* engages each law (baseline alone, matched, dcgain, original) on the limit cycle and from other bank angles,
  and commands a bank angle from trim;
* maps the initial conditions each law recovers from (a sweep over a grid of phi0, p0: ``[x0]``), for the case's
  slow baseline and for a faster one;
* draws the aerodynamic parameters and the aileron effectiveness (``[random.parameters]``);
* reports the margins at the trim (and at another state) and what that linear analysis does not predict.

Writes ``reports/wing_rock.md`` and its PNGs.  Run by ``l1sym report``, or alone: ``python analysis/wing_rock.py``.
"""

from __future__ import annotations

import math
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import scipy.integrate

from l1sym import load_config, run_metrics, simulate_config
from l1sym.analysis.check import check_config
from l1sym.analysis.linearize import linearize_config
from l1sym.analysis.margins import LOOP_BREAKS, margins_config
from l1sym.config import sweep_spec_from_dict
from l1sym.design.build import design_from_config
from l1sym.design.record import plant_record
from l1sym.io.files import write_text_atomic
from l1sym.io.plots import plot_runs, pyplot, save_figure
from l1sym.io.report import machine_line, markdown_table
from l1sym.plant.true_plant import true_plant_from_config
from l1sym.simulate.sweep import desired_response, run_sweep

HERE = Path(__file__).resolve().parent
CASE = HERE / "cases" / "wing_rock.toml"
LAWS = ("none", "matched", "dcgain", "original")
LABEL = {"none": "baseline alone", "matched": "matched", "dcgain": "dcgain (Eq. 4)", "original": "original (Eq. 17)"}
DEG = math.pi / 180.0
#: A run has suppressed the rock when |phi| stays below this for good.
SUPPRESSED = 1.0 * DEG
#: ... and has recovered (in the basin map) when |phi(T)| is below this at the end of the run.
RECOVERED = 1e-3
#: A drawn run holds the command when it ends within this of it (rad).
HELD = 0.05
#: The basin grid and the Monte-Carlo draws: ``full`` (``l1sym report --full``) and the default (within 60 s on
#: the 2-core machine): (phi0 step [rad], p0 step [rad/t̄], draws).
GRIDS = {True: (0.1, 0.05, 100), False: (0.2, 0.1, 40)}


def _grid_shape(full: bool) -> tuple[int, int]:
    phi0, p0, _ = grids(full)
    return phi0.size, p0.size


def _grid_size(full: bool) -> int:
    return int(np.prod(_grid_shape(full)))


def grids(full: bool) -> tuple[np.ndarray, np.ndarray, int]:
    """The basin's phi0 and p0 grids and the number of drawn wings."""
    dphi, dp, draws = GRIDS[full]
    return (np.round(np.arange(-1.4, 1.4001, dphi), 10), np.round(np.arange(-0.2, 0.2001, dp), 10), draws)


FAST_POLES = [[-0.14, 0.14282856857], [-0.14, -0.14282856857]]  # omega_n = 0.2, zeta = 0.7


def _config():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return load_config(CASE)


def _quiet(fun, *args, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fun(*args, **kwargs)


# -- the unforced wing ------------------------------------------------------------------------------------------


def unforced(cfg, t_end: float = 3000.0) -> dict:
    """The wing with its trim input held (u = u* = 0): the limit cycle's amplitude and period (scipy, rtol 1e-10),
    and trajectories from inside and outside it."""
    design = design_from_config(cfg)
    model = design.nonlinear
    u = model.u_trim

    def f(t, z):
        return np.asarray(model.F(t, z, u, model.p0), dtype=float).ravel()

    def diverge(t, z):
        return abs(z[0]) - 3.0

    diverge.terminal = True
    sol = scipy.integrate.solve_ivp(
        f, (0.0, t_end), [0.05, 0.0], rtol=1e-10, atol=1e-12, dense_output=True, max_step=1.0
    )
    t = np.linspace(t_end - 1000.0, t_end, 400_001)
    z = sol.sol(t)
    up = t[1:][(z[0][:-1] < 0) & (z[0][1:] >= 0)]
    paths = {}
    for phi0 in (0.05, 0.9, 0.95):
        s = scipy.integrate.solve_ivp(
            f, (0.0, 600.0), [phi0, 0.0], rtol=1e-10, atol=1e-12, max_step=0.5, events=diverge
        )
        paths[phi0] = (s.t, s.y, s.status == 1)
    A = design.nominal.A_p
    return {
        "amplitude": float(np.max(np.abs(z[0]))),
        "rate": float(np.max(np.abs(z[1]))),
        "period": float(np.mean(np.diff(up))),
        "eig": np.linalg.eigvals(A),
        "u_trim": float(u[0]),
        "paths": paths,
        "spring_zero": math.sqrt(-cfg.plant.nonlinear.parameters["th1"] / cfg.plant.nonlinear.parameters["th5"]),
    }


# -- engaging each law, commanding a bank angle ---------------------------------------------------------------------


def suppression_time(res) -> float | None:
    """First time after which |phi| stays below :data:`SUPPRESSED` (None: never, or diverged)."""
    if res.diverged:
        return None
    out = np.nonzero(np.abs(res.y[:, 0] - res.r[:, 0]) > SUPPRESSED)[0]
    if out.size == 0:
        return 0.0
    return None if out[-1] + 1 >= res.t.size else float(res.t[out[-1] + 1])


def engage(cfg, starts) -> tuple[list, dict]:
    """Each law engaged at t = 0 from each start (no command)."""
    rows, runs = [], {}
    for name, x0 in starts.items():
        c = cfg.replace(simulation={"x0": np.asarray(x0, dtype=float), "t_final": 300.0}, reference={"amplitude": 0.0})
        plant = true_plant_from_config(c)
        for law in LAWS:
            res = _quiet(simulate_config, c, law)
            runs[name, law] = res
            if res.diverged:
                rows.append([name, LABEL[law], f"diverged at {res.diverged_at_s:.0f}", "–", "–", "–", "–"])
                continue
            y_M = desired_response(plant, res.r - plant.trim_output, res.Ts, np.asarray(x0, dtype=float))[:, 0]
            out = np.abs(res.y[:, 0]) > SUPPRESSED  # first back within 1 deg after the first excursion
            i0 = int(np.argmax(out)) if out.any() else 0
            first = float(res.t[i0 + int(np.argmax(~out[i0:]))]) if out.any() else 0.0
            ts = suppression_time(res)
            rows.append(
                [
                    name,
                    LABEL[law],
                    f"{first:.1f}",
                    "–" if ts is None else f"{ts:.1f}",
                    float(np.max(np.abs(res.y[:, 0] - y_M))),
                    float(np.max(np.abs(res.u))),
                    float(np.max(np.abs(res.u_a))),
                ]
            )
    return rows, runs


def bank(cfg, amplitudes) -> tuple[list, dict, dict]:
    """A bank-angle step from trim: each law's response and the design model's y_M."""
    rows, runs, y_M = [], {}, {}
    for amp in amplitudes:
        c = cfg.replace(reference={"amplitude": amp})
        plant = true_plant_from_config(c)
        for law in LAWS:
            res = _quiet(simulate_config, c, law)
            runs[amp, law] = res
            y_M[amp] = desired_response(plant, res.r - plant.trim_output, res.Ts, np.zeros(2))[:, 0]
            m = run_metrics(res, t0=c.reference.t0)
            ch = m["channels"][0]
            if res.diverged:
                rows.append(
                    [
                        f"{amp:g} rad ({amp / DEG:.0f}°)",
                        LABEL[law],
                        f"diverged at {res.diverged_at_s:.0f}",
                        "–",
                        "–",
                        "–",
                    ]
                )
                continue
            rows.append(
                [
                    f"{amp:g} rad ({amp / DEG:.0f}°)",
                    LABEL[law],
                    f"{ch['final_error']:.2e}",
                    ch["overshoot_pct"],
                    ch["settling_time_s"],
                    float(np.max(np.abs(res.y[:, 0] - y_M[amp]))),
                ]
            )
    return rows, runs, y_M


# -- the basin: a sweep over initial states ---------------------------------------------------------------------------


def basin(cfg, laws, progress: bool, PHI0: np.ndarray, P0: np.ndarray) -> dict:
    """Per law a (len(P0), len(PHI0)) map: 1 recovered, 0 bounded but not recovered, -1 diverged."""
    spec = sweep_spec_from_dict(
        {"laws": list(laws), "draws": 1, "t_final": 250.0, "x0": {"phi": PHI0.tolist(), "p": P0.tolist()}}
    )
    c = cfg.replace(reference={"amplitude": 0.0})
    start = time.perf_counter()
    res = _quiet(run_sweep, c, spec, executor="process", workers=2, progress=progress)
    wall = time.perf_counter() - start
    out = {law: np.zeros((P0.size, PHI0.size)) for law in laws}
    for r in res.runs:
        i = int(np.argmin(np.abs(P0 - r["x0"][1])))
        j = int(np.argmin(np.abs(PHI0 - r["x0"][0])))
        out[r["law"]][i, j] = -1 if r["diverged"] else (1 if r["final_error"] <= RECOVERED else 0)
    return {"maps": out, "wall": wall, "runs": len(res.runs), "phi0": PHI0, "p0": P0}


def monte_carlo(cfg, progress: bool, draws: int = 100) -> list:
    """The aerodynamic parameters and the aileron effectiveness drawn (``[random.parameters]``), a 0.2 rad command."""
    p = cfg.plant.nonlinear.parameters
    spec = sweep_spec_from_dict(
        {
            "laws": list(LAWS),
            "draws": draws,
            "seed": 17,
            "t_final": 200.0,
            "random": {
                "parameters": {
                    "L_delta": {"uniform": [0.5, 1.5]},
                    "th2": {"uniform": [0.5 * p["th2"], 2.0 * p["th2"]]},
                    "th5": {"uniform": [0.5 * p["th5"], 1.5 * p["th5"]]},
                }
            },
        }
    )
    res = _quiet(
        run_sweep, cfg.replace(reference={"amplitude": 0.2}), spec, executor="process", workers=2, progress=progress
    )
    rows = []
    for law in LAWS:
        runs = [r for r in res.runs if r["law"] == law]
        held = [r for r in runs if not r["diverged"] and abs(r["final_error"]) <= HELD]
        lost = [r for r in runs if not r["diverged"] and abs(r["final_error"]) > HELD]
        fe = np.array([abs(r["final_error"]) for r in held])
        pe = np.array([r["peak_deviation"] for r in held])
        rows.append(
            [
                LABEL[law],
                len(runs),
                sum(r["diverged"] for r in runs),
                len(lost),
                len(held),
                float(fe.max()) if fe.size else "–",
                float(np.median(fe)) if fe.size else "–",
                float(pe.max()) if pe.size else "–",
            ]
        )
    return rows


# -- the linear analysis ----------------------------------------------------------------------------------------------


def linear(cfg) -> dict:
    """Margins at the trim and at the limit cycle's extreme bank, and the baseline's frozen growth rate along phi."""
    laws = ("matched", "dcgain", "original")
    at_trim = _quiet(margins_config, cfg, laws).to_dict()
    at_bank = _quiet(margins_config, cfg, laws, x=[0.6, 0.0]).to_dict()
    chk = _quiet(check_config, cfg).to_dict()
    phis = np.round(np.arange(0.0, 1.0001, 0.05), 10)
    growth = []
    for phi in phis:
        loops = _quiet(linearize_config, cfg, "none", nominal=True, x=[phi, 0.0])
        growth.append(math.log(loops.spectral_radius()) / cfg.controller.Ts)
    return {"trim": at_trim, "bank": at_bank, "check": chk, "phis": phis, "growth": np.array(growth)}


def _margin_rows(rep):
    rows = []
    for law, e in rep["laws"].items():
        d = e["disk_margin"] or {}
        rows.append(
            [
                LABEL[law],
                "✓" if e["internally_stable"] else "✗",
                e["gain_margin_db"],
                e["phase_margin_deg"],
                e["crossover_rad_s"],
                e["delay_margin_s"],
                d.get("alpha", float("nan")),
            ]
        )
    return rows


# -- figures ----------------------------------------------------------------------------------------------------------


def _shown(res, limit: float = 1.6):
    """A run cut where |phi| first exceeds ``limit`` rad (a diverging run, drawn on the scale of the others)."""
    import dataclasses

    over = np.nonzero(~(np.abs(res.y[:, 0]) <= limit))[0]
    if over.size == 0:
        return res
    k = int(over[0]) + 1
    return dataclasses.replace(
        res, **{key: getattr(res, key)[:k] for key in ("t", "x", "y", "r", "u_a", "sigma_hat", "u")}
    )


def _phase_plot(op, path):
    plt = pyplot()
    fig, (ax, az) = plt.subplots(1, 2, figsize=(12, 4.6))
    for phi0, (t, z, div) in op["paths"].items():
        label = f"φ0 = {phi0:g} rad" + (" (diverges)" if div else "")
        ax.plot(z[0], z[1], lw=0.9, label=label)
        az.plot(t, z[0], lw=0.9, label=label)
    ax.set_xlabel("bank angle φ [rad]")
    ax.set_ylabel("roll rate p [rad/t̄]")
    ax.set_xlim(-1.6, 1.6)
    ax.set_ylim(-0.16, 0.16)
    ax.set_title(f"unforced: limit cycle |φ| = {op['amplitude']:.4f} rad")
    az.set_xlabel("t [t̄]")
    az.set_ylabel("φ [rad]")
    az.set_ylim(-1.6, 1.6)
    az.set_title(f"period {op['period']:.2f} t̄; stiffness vanishes at |φ| = {op['spring_zero']:.3f} rad")
    for a in (ax, az):
        a.grid(True, alpha=0.3)
        a.legend(fontsize=8, loc="upper right")
    save_figure(fig, path, dpi=100)


def _basin_plot(maps: dict, fast: dict, path, PHI0, P0):
    plt = pyplot()
    from matplotlib.colors import ListedColormap

    panels = [(f"{LABEL[law]}, baseline ω_n = 0.1", m) for law, m in maps.items()]
    panels += [(f"{LABEL[law]}, baseline ω_n = 0.2", m) for law, m in fast.items()]
    fig, axes = plt.subplots(2, 3, figsize=(14, 6.4), sharex=True, sharey=True)
    cmap = ListedColormap(["#d62728", "#ffbf00", "#2ca02c"])
    dphi, dp = PHI0[1] - PHI0[0], P0[1] - P0[0]
    extent = (PHI0[0] - dphi / 2, PHI0[-1] + dphi / 2, P0[0] - dp / 2, P0[-1] + dp / 2)
    for ax, (title, m) in zip(axes.flat, panels):
        ax.imshow(m, origin="lower", extent=extent, aspect="auto", cmap=cmap, vmin=-1, vmax=1, interpolation="nearest")
        rec = int(np.sum(m == 1))
        ax.set_title(f"{title}: {rec}/{m.size} recover", fontsize=9)
        ax.set_xlabel("φ0 [rad]")
    for ax in axes[:, 0]:
        ax.set_ylabel("p0 [rad/t̄]")
    for ax in axes.flat[len(panels) :]:
        ax.axis("off")
    from matplotlib.patches import Patch

    fig.legend(
        handles=[
            Patch(color="#2ca02c", label=f"recovered (|φ(250 t̄)| <= {RECOVERED:g} rad)"),
            Patch(color="#ffbf00", label="bounded, not recovered"),
            Patch(color="#d62728", label="diverged"),
        ],
        loc="upper center",
        ncol=3,
        fontsize=9,
        bbox_to_anchor=(0.5, 0.95),
    )
    fig.suptitle(f"Initial states each law recovers from (sweep over a {PHI0.size} x {P0.size} grid, no command)")
    save_figure(fig, path, dpi=100, rect=(0, 0, 1, 0.91))


# -- the report -------------------------------------------------------------------------------------------------------


def _r_max(cfg) -> tuple[float, float]:
    """The largest bank command the baseline alone can hold: r = phi - th5 phi^3 / omega_n^2 has its maximum
    2 phi_m / 3 at phi_m = omega_n / sqrt(3 th5) (p = 0, u_a = 0, with K_r = omega_n^2)."""
    p = cfg.plant.nonlinear.parameters
    wn2 = float(np.prod(np.abs(cfg.plant.baseline_poles)))
    phi_m = math.sqrt(wn2 / (3.0 * p["th5"]))
    return phi_m, 2.0 * phi_m / 3.0


def run(out_dir: Path, progress: bool = True, full: bool = False) -> Path:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    cfg = _config()
    op = unforced(cfg)
    _phase_plot(op, out_dir / "wing_rock_open_loop.png")
    starts = {
        "on the limit cycle (max bank)": [op["amplitude"], 0.0],
        "on the limit cycle (max rate)": [0.0, op["rate"]],
        "φ0 = 0.3 rad": [0.3, 0.0],
        "φ0 = 0.8 rad": [0.8, 0.0],
    }
    eng_rows, eng = engage(cfg, starts)
    names = plant_record(cfg, design_from_config(cfg))
    shown = LAWS[1:] + LAWS[:1]  # the reference is drawn from the first run: one that does not stop early
    same = "matched, dcgain and original coincide on this scale"
    plot_runs(
        [(LABEL[law], eng["on the limit cycle (max bank)", law]) for law in shown],
        out_dir / "wing_rock_engage.png",
        signals=("y", "u", "u_a"),
        names=names,
        xlim=(0.0, 150.0),
        title=f"engaged on the limit cycle at t = 0 (φ0 = 0.608 rad, p0 = 0);\n{same}",
    )
    plot_runs(
        [(LABEL[law], _shown(eng["φ0 = 0.8 rad", law])) for law in shown],
        out_dir / "wing_rock_engage_08.png",
        signals=("y", "u", "u_a"),
        names=names,
        xlim=(0.0, 150.0),
        title=f"engaged at φ0 = 0.8 rad (baseline alone drawn until |φ| > 1.6 rad);\n{same}",
    )
    bank_rows, banks, y_M = bank(cfg, (0.2, 0.35))
    plot_runs(
        [(LABEL[law], _shown(banks[0.35, law])) for law in shown],
        out_dir / "wing_rock_bank.png",
        signals=("y", "u", "u_a"),
        names=names,
        xlim=(0.0, 200.0),
        title=f"bank command 0.35 rad (20°) at t = 20 t̄ (baseline alone drawn until |φ| > 1.6 rad);\n{same}",
    )
    lin = linear(cfg)
    PHI0, P0, draws = grids(full)
    slow = basin(cfg, LAWS, progress, PHI0, P0)
    fast_cfg = cfg.replace(plant={"baseline_poles": np.array([complex(*p) for p in FAST_POLES])})
    fast = basin(fast_cfg, ("none", "dcgain"), progress, PHI0, P0)
    _basin_plot(slow["maps"], fast["maps"], out_dir / "wing_rock_basin.png", PHI0, P0)
    mc = monte_carlo(cfg, progress, draws)
    md = _markdown(cfg, op, eng_rows, bank_rows, lin, slow, fast, mc)
    return write_text_atomic(out_dir / "wing_rock.md", md)


def _count_range(values) -> str:
    """``99-100``, or ``75`` when every law recovers from as many starts."""
    lo, hi = min(values), max(values)
    return f"{lo}" if lo == hi else f"{lo}-{hi}"


def headline(amplitude: float, eng_lc: dict, counts: dict, n_grid: int, bank35: dict, trim_margins: str) -> str:
    """The report's headline (the index's line), each clause from its number: the rock suppressed or not when each
    law is engaged on it, the recovered starts, the 0.35 rad bank command, the margins at trim that show none of it.
    ``eng_lc`` / ``bank35``: the table rows by law label (a string in column 2 starting "diverged" when it did)."""

    def ok(row) -> bool:
        return not str(row[2]).startswith("diverged")

    l1 = [law for law in LAWS if law != "none"]
    held = [LABEL[law] for law in l1 if ok(eng_lc[LABEL[law]]) and eng_lc[LABEL[law]][3] != "–"]
    rock = (
        f"every L1 law suppresses the {amplitude:.3f} rad wing rock"
        if len(held) == len(l1)
        else f"{len(held)} of {len(l1)} L1 laws suppress the {amplitude:.3f} rad wing rock"
    )
    basin = (
        f"they recover from {_count_range([counts[law] for law in l1])} of {n_grid} starts, "
        f"the baseline alone from {counts['none']}"
    )
    b_none, b_dc = bank35[LABEL["none"]], bank35[LABEL["dcgain"]]
    cmd = f"on a 0.35 rad bank command the baseline alone {'diverges' if not ok(b_none) else 'holds'} and dcgain " + (
        f"reaches it to {b_dc[2]} rad" if ok(b_dc) else "diverges"
    )
    return (
        f"**Headline.** On the nonlinear wing {rock}; {basin}; {cmd}. The loops linearised at the trim (dcgain "
        f"{trim_margins}) show none of this."
    )


def _markdown(cfg, op, eng_rows, bank_rows, lin, slow, fast, mc) -> str:
    p = cfg.plant.nonlinear.parameters
    dm = lin["check"]["design_model"]
    phi_m, r_max = _r_max(cfg)
    wn = math.sqrt(float(np.prod(np.abs(cfg.plant.baseline_poles))))
    counts = {law: int(np.sum(m == 1)) for law, m in slow["maps"].items()}
    fast_counts = {law: int(np.sum(m == 1)) for law, m in fast["maps"].items()}
    PHI0, P0 = slow["phi0"], slow["p0"]
    n_grid = PHI0.size * P0.size
    row0 = slow["maps"]["none"][int(np.argmin(np.abs(P0)))]
    base_edge = max(abs(PHI0[j]) for j in range(PHI0.size) if row0[j] == 1)
    unstable = lin["phis"][lin["growth"] > 0]
    g06 = float(lin["growth"][int(np.argmin(np.abs(lin["phis"] - 0.6)))])
    growth_at = float(lin["phis"][np.argmax(lin["growth"] > 0)]) if unstable.size else None
    eng_lc = {r[1]: r for r in eng_rows if r[0] == "on the limit cycle (max bank)"}
    eng_08 = {r[1]: r for r in eng_rows if r[0] == "φ0 = 0.8 rad"}
    bank35 = {r[1]: r for r in bank_rows if r[0].startswith("0.35")}
    bank20 = {r[1]: r for r in bank_rows if r[0].startswith("0.2 ")}
    mt = {law: e for law, e in lin["trim"]["laws"].items()}
    mb = {law: e for law, e in lin["bank"]["laws"].items()}
    sig = lambda e: f"{e['gain_margin_db']:.3g} dB / {e['phase_margin_deg']:.3g}°"  # noqa: E731
    lines = [
        "# Wing rock of a slender delta wing: L1 augmentation on the nonlinear truth",
        "",
        "Generated by `analysis/wing_rock.py` (`l1sym report`) from `analysis/cases/wing_rock.toml`, the first case "
        "written in l1sym's nonlinear plant form (states, inputs, dynamics and outputs as expressions, a trim, the "
        "design model the Jacobian there). Every number below is measured by this script on " + machine_line() + ".",
        "",
        headline(op["amplitude"], eng_lc, counts, n_grid, bank35, sig(mt["dcgain"])),
        "",
        "## The model, its source, and its time scale",
        "",
        "φ' = p,  p' = θ1 φ + θ2 p + θ3 |φ| p + θ4 |p| p + θ5 φ³ + L_δ δ_a, the regressor model of an 80° delta wing "
        'at α = 25° after **J. M. Elzebda, A. H. Nayfeh and D. T. Mook, "Development of an analytical model of wing '
        'rock for slender delta wings", J. Aircraft 26(8), 737-743, 1989**. The coefficient values were taken from '
        "public re-implementations, not from the paper (which could not be read here): θ = 10⁻³ [−18.59521, "
        "15.162375, −62.45153, 9.54708, 21.45291] as in N. Cho et al., IEEE TAC 63(3), 811-818, 2018 (there ×1000) "
        "and in JinraeKim/FSimZoo.jl (`ElzebdaWingRock.jl`), where the control enters the roll acceleration with "
        "unit effectiveness (L_δ = 1, so δ_a is a non-dimensional roll acceleration command). (The ×1000 values are "
        "not a rescaling of time, which would map θ1, θ5 by k², θ2, θ3 by k and leave θ4; that model has no limit "
        "cycle.)",
        "",
        "**Time is non-dimensional** (t̄, the model's own unit); so are the roll rate, the sample time, the filter "
        'bandwidths and every time in this report; the case says so (`units.t = "t̄"`) and l1sym prints every time '
        "in that unit. A conversion t̄ = (4 U∞ / c) t ≈ 140 t[s] (U∞ = 15 m/s, c = 0.429 m, a wind-tunnel "
        "model) is inferred from a code comment in one public re-implementation and is **unverified**; if it holds, "
        f"the rock's period {op['period']:.1f} t̄ is {op['period'] / 140:.2f} s, the sample time "
        f"Ts = {cfg.controller.Ts:g} t̄ is {1e3 * cfg.controller.Ts / 140:.2f} ms and the filters' "
        f"{cfg.controller.omega_matched:g} rad/t̄ are {140 * cfg.controller.omega_matched:.0f} rad/s. Angles are "
        "unaffected by the time scale.",
        "",
        "## The unforced wing: the limit cycle",
        "",
        f"At the trim φ = p = 0 (δ_a* = {op['u_trim']:.3g}, solved by l1sym's trim as the free input) "
        f"the Jacobian is an unstable focus, eigenvalues {op['eig'][0].real:.5f} ± {abs(op['eig'][0].imag):.5f}j per t̄. "
        f"The nonlinear damping θ3 |φ| p bounds the growth: integrated by scipy (rtol 10⁻¹⁰) the wing settles on a "
        f"stable limit cycle of **|φ| = {op['amplitude']:.4f} rad ({op['amplitude'] / DEG:.1f}°), |p| = "
        f"{op['rate']:.4f} rad/t̄, period {op['period']:.2f} t̄** (the source notes give 0.6076 rad and 56.14 t̄ for the "
        f"same coefficients). The softening θ5 φ³ makes the restoring stiffness vanish at |φ| = √(−θ1/θ5) = "
        f"{op['spring_zero']:.3f} rad: an unforced start at φ0 = 0.95 rad diverges, 0.9 rad joins the cycle.",
        "",
        "![unforced wing](wing_rock_open_loop.png)",
        "",
        "## The design at the trim",
        "",
        f"`l1sym check` prints the trim and the design model: A_p = {dm['A_p']}, B_1 = {dm['B_1']}, C = {dm['C']}. "
        f"The baseline places the bank loop at ω_n = {wn:.2g} rad/t̄, ζ = 0.7 (k_x = "
        f"[{dm['k_x'][0][0]:.5f}, {dm['k_x'][0][1]:.5f}], K_r = {dm['K_r'][0][0]:.4g}); a deliberately slow loop, "
        f"below the rock's {math.sqrt(-p['th1']):.3f} rad/t̄: it damps the rock but adds no stiffness (k_x[0] < 0 "
        "removes some). A faster baseline (ω_n = 0.2) is the second case of the basin map. The L1 augmentation: "
        f"Ts = {cfg.controller.Ts:g} t̄, first-order filters at {cfg.controller.omega_matched:g} rad/t̄, L_p = 0. The "
        "wing rock is all matched (it enters p', along B_1), so the unmatched channel sees only what the sampled "
        "adaptation leaks into it (leakage matrix off the identity by "
        f"{lin['check']['sampling']['worst_deviation']:.3g}). H1 has no finite zeros, so the original law "
        "(C2 H1⁻¹ H2 proper with first-order filters) is internally stable here.",
        "",
        "## Engaging each law on the rock",
        "",
        "Each law engaged at t = 0 from a state on the limit cycle (as if switched on during the rock) and from two "
        "other bank angles, no command. Suppressed: |φ| below 1° for good.",
        "",
        markdown_table(
            [
                "start",
                "law",
                "first back within 1° [t̄]",
                "within 1° for good [t̄]",
                "max |φ − φ_M| [rad]",
                "max |δ_a|",
                "max |u_a|",
            ],
            eng_rows,
            ".3g",
        ),
        "",
        "![engaged on the limit cycle](wing_rock_engage.png)",
        "",
        f"On the limit cycle every law suppresses the rock. The L1 laws bring φ within 1° at "
        f"{eng_lc[LABEL['dcgain']][2]} t̄, half the baseline's {eng_lc[LABEL['none']][2]} t̄, following the design model "
        f"φ_M to {eng_lc[LABEL['dcgain']][4]:.2g} rad (the baseline alone: {eng_lc[LABEL['none']][4]:.2g} rad); the "
        "design model's own 4.6 % undershoot (ζ = 0.7) then takes them back outside 1° briefly, so they are within 1° "
        f"for good at {eng_lc[LABEL['dcgain']][3]} t̄ against the baseline's {eng_lc[LABEL['none']][3]} t̄. From "
        f"φ0 = 0.8 rad the baseline alone {eng_08[LABEL['none']][2]} t̄, while matched, dcgain and original recover "
        f"(within 1° for good at {eng_08[LABEL['matched']][3]}, {eng_08[LABEL['dcgain']][3]}, "
        f"{eng_08[LABEL['original']][3]} t̄).",
        "",
        "![engaged at 0.8 rad](wing_rock_engage_08.png)",
        "",
        "## A bank command",
        "",
        "A step of the bank command from trim at t = 20 t̄; y_M is the design model's response (paper Eq. 2) from the "
        "same start.",
        "",
        markdown_table(
            ["command", "law", "final error [rad]", "overshoot [%]", "2 % settling [t̄]", "max |φ − φ_M| [rad]"],
            bank_rows,
            ".3g",
        ),
        "",
        "![bank command](wing_rock_bank.png)",
        "",
        f"The baseline alone cannot hold a bank angle above r_max = 2 φ_m / 3 = {r_max:.3f} rad "
        f"({r_max / DEG:.1f}°), φ_m = ω_n / √(3 θ5) = {phi_m:.3f} rad: in steady state it needs ω_n² (φ − r) = θ5 φ³ "
        "and the cubic softening outgrows its stiffness. So it holds 0.2 rad with a steady error of "
        f"{bank20[LABEL['none']][2]} rad and diverges on 0.35 rad ({bank35[LABEL['none']][2]} t̄). The L1 laws "
        "compensate θ5 φ³ as a matched σ̂ and hold both commands; dcgain and original reach the command to "
        f"{bank35[LABEL['dcgain']][2]} / {bank35[LABEL['original']][2]} rad, matched to "
        f"{bank35[LABEL['matched']][2]} rad: its steady-state error is the leakage of the matched uncertainty into "
        "σ̂2 that only the full laws cancel at DC (the paper's point, here on a nonlinear plant).",
        "",
        "## The region each law recovers from",
        "",
        (
            f"(`l1sym report --full`: the fine grid and {mc[0][1]} draws.)"
            if n_grid == _grid_size(True)
            else f"(The default, light grid and {mc[0][1]} draws, within a minute; `l1sym report --full` or "
            f"`python analysis/wing_rock.py --full` runs the {' x '.join(map(str, _grid_shape(True)))} grid and "
            f"{GRIDS[True][2]} draws.)"
        ),
        "",
        f"A sweep (`[x0]` over φ0 = {PHI0[0]:g} … {PHI0[-1]:g} rad step {PHI0[1] - PHI0[0]:.2g}, p0 = {P0[0]:g} … {P0[-1]:g} rad/t̄ "
        f"step {P0[1] - P0[0]:.2g}: {n_grid} starts per law, {slow['runs']} runs in {slow['wall']:.0f} s; the faster baseline "
        f"{fast['runs']} runs in {fast['wall']:.0f} s), no command, 250 t̄.",
        "",
        markdown_table(
            ["law", "recovered (ω_n = 0.1)", "recovered (ω_n = 0.2)"],
            [
                [
                    LABEL[law],
                    f"{counts[law]}/{n_grid}",
                    f"{fast_counts[law]}/{n_grid}" if law in fast_counts else "not run",
                ]
                for law in LAWS
            ],
        ),
        "",
        "![basin](wing_rock_basin.png)",
        "",
        f"With the slow baseline the baseline alone recovers from {counts['none']} of {n_grid} starts (a diagonal band; "
        f"at p0 = 0 up to |φ0| = {base_edge:.1f} rad), every other start diverges; each L1 law recovers from "
        f"{'all' if min(counts[law] for law in LAWS[1:]) == n_grid else 'most'} of them "
        f"({', '.join(f'{LABEL[law]} {counts[law]}' for law in LAWS[1:])}). With ω_n = 0.2 the baseline alone recovers "
        f"from {fast_counts['none']}/{n_grid} and dcgain from {fast_counts['dcgain']}/{n_grid}. The grid reaches "
        "80° of bank, beyond the amplitudes the model was fitted to (the rock's 35°): the maps say what this model "
        "does, not what a wing would do there.",
        "",
        "## Parameters drawn",
        "",
        f"{mc[0][1]} draws (`[random.parameters]`) of L_δ ∈ U[0.5, 1.5] (the aileron's effectiveness, known only roughly), "
        "θ2 ∈ U[0.5, 2] × nominal (the negative damping that drives the rock) and θ5 ∈ U[0.5, 1.5] × nominal (the "
        "softening), with the design left at the nominal trim; a 0.2 rad command, 200 t̄.",
        "",
        markdown_table(
            [
                "law",
                "runs",
                "diverged",
                f"off the command by > {HELD:g} rad at the end",
                "holding",
                "worst final error of those holding [rad]",
                "median [rad]",
                "worst max |φ − φ_M| of those holding [rad]",
            ],
            mc,
            ".3g",
        ),
        "",
        f"The baseline alone diverges on {mc[0][2]} of {mc[0][1]} drawn wings and ends more than {HELD:g} rad off the "
        f"command on {mc[0][3]} more (a weaker aileron scales its whole loop, and its stiffness against the "
        f"softening); it holds {mc[0][4]} within {HELD:g} rad. Every L1 law holds every draw "
        f"({', '.join(f'{r[0]} {r[4]}' for r in mc[1:])} of {mc[0][1]}), the full laws to about 10⁻⁶ rad, matched to "
        "10⁻³ (its leaked σ̂2 again).",
        "",
        "## Margins at the trim, and what they do not predict",
        "",
        f"The loop broken at **adaptive**, {LOOP_BREAKS['adaptive']}, linearised by l1sym at the trim (the default for a "
        "nonlinear plant) and at the limit cycle's extreme bank φ = 0.6 rad, p = 0 (`--at-state 0.6,0`):",
        "",
        markdown_table(
            ["law (at trim)", "stable", "GM [dB]", "PM [°]", "crossover [rad/t̄]", "delay margin [t̄]", "disk α"],
            _margin_rows(lin["trim"]),
            ".4g",
        ),
        "",
        markdown_table(
            ["law (at φ = 0.6)", "stable", "GM [dB]", "PM [°]", "crossover [rad/t̄]", "delay margin [t̄]", "disk α"],
            _margin_rows(lin["bank"]),
            ".4g",
        ),
        "",
        f"At the trim the three laws' loops are stable with large margins (dcgain {sig(mt['dcgain'])}, matched "
        f"{sig(mt['matched'])}, original {sig(mt['original'])}); at φ = 0.6 rad they barely move (dcgain "
        f"{sig(mb['dcgain'])}), although there the baseline's own frozen loop has a growing mode (rate "
        f"{g06:.3g} per t̄): the loop at u_a (adaptive) is set by the filters, and the augmented loop stays stable "
        "where the baseline alone is not. What this linear analysis does not predict:",
        "",
        "- **the limit cycle** itself: the linearisation at trim is an unstable focus that grows without bound; the "
        f"bounded {op['amplitude']:.3f} rad rock comes from θ3 |φ| p, which the Jacobian at φ = 0 does not contain;",
        f"- **the baseline's finite basin**: its loop linearised at trim is stable with every margin, yet "
        f"{n_grid - counts['none']} of the {n_grid} starts diverge. Frozen Jacobians along φ (p = 0) hint at it: the "
        "baseline's sampled loop linearised at (φ, 0) has a growing mode from φ = "
        + (f"{growth_at:.2f} rad" if growth_at is not None else "(none found)")
        + f" (by hand: 3 θ5 φ² > ω_n², φ > {wn / math.sqrt(3 * p['th5']):.3f} rad), but a state that is not an "
        f"equilibrium is no operating point: the actual boundary at p0 = 0 is between {base_edge:.1f} and "
        f"{base_edge + 0.1:.1f} rad;",
        f"- **the baseline's bank limit** r_max = {r_max:.3f} rad and its steady error below it (a DC property of the "
        "nonlinear stiffness, invisible at the trim);",
        "- **that the L1 laws remove all three**: in the linear picture they only add a fast inner loop with margins "
        "like the baseline's; on the nonlinear wing they cancel the matched nonlinearity up to the filter bandwidth, "
        "which no linearisation at one point shows.",
        "",
        "Matched, dcgain and original are nearly indistinguishable in every transient here, as expected for an "
        "uncertainty that is matched by construction; they differ in the steady state of a command (above), where "
        "the full laws also cancel the leaked σ̂2.",
        "",
    ]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    print(run(HERE.parent / "reports", progress=True, full="--full" in sys.argv[1:]))
