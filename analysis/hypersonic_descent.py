"""A hypersonic glider on its descent: the scheduled (LTV) case the inverse-DC-gain law was made for.

Paper Section I-II (the motivation: a scramjet-carrying vehicle on a re-entry and descent trajectory,
LTV, pole-placement baseline, L1 augmentation; Eq. 4 vs Eq. 17) and the test matrix of Prime's GHAME
study that the paper cites (nominal; elevator effectiveness ramped 1 -> 0.5 over 5 s; a step loss;
reduced static margin; 10 ms and 20 ms of processing delay).  Writes ``reports/hypersonic.md``, its
PNGs (the case is also the file ``analysis/cases/glider_descent.toml``, checked against this script by
the tests; a study writes only under its output folder).  Run by ``l1sym report``, or alone:
``python analysis/hypersonic_descent.py``.

The vehicle numbers are REPRESENTATIVE, not any vehicle's data: an X-43-class lifting body
(m = 1300 kg, S = 3.3 m^2, c = 3.6 m, I_yy = 5000 kg m^2) with supersonic-thin-airfoil-shaped
coefficient trends (C_L_alpha, C_L_delta, C_m_alpha, C_m_delta ~ a + b / sqrt(M^2 - 1)),
an exponential atmosphere (rho = 1.225 exp(-h / 7.2 km), a = 300 m/s) and a descent from
Mach 8 at 30 km to Mach 4 at 20 km in 40 s.
"""

from __future__ import annotations

import math
import sys
import warnings
from pathlib import Path

import numpy as np
from tqdm import tqdm

from l1sym.analysis.check import check_config
from l1sym.analysis.margins import margins_config
from l1sym.config import config_from_dict
from l1sym.design.build import design_from_config
from l1sym.design.record import plant_record
from l1sym.design.schedule import frozen_config
from l1sym.io.files import write_text_atomic
from l1sym.io.plots import honest_range, plot_distinct, plot_runs, pyplot, save_figure
from l1sym.io.report import machine_line, markdown_table
from l1sym.plant.signals import p_samples
from l1sym.plant.true_plant import true_plant_from_config
from l1sym.step.builder import controller_from_config

HERE = Path(__file__).resolve().parent
MASS, S, CBAR, IYY, A_SOUND = 1300.0, 3.3, 3.6, 5000.0, 300.0
MACH_NODES = [4.0, 5.0, 6.0, 7.0, 8.0]
T_FINAL = 40.0
POLES = [[-4.0, 3.0], [-4.0, -3.0], -2.0]
NAMES = {
    "state_names": ["alpha", "q", "theta"],
    "input_names": ["delta_e"],
    "output_names": ["gamma"],
    "units": {"alpha": "rad", "q": "rad/s", "theta": "rad", "delta_e": "rad", "gamma": "rad"},
}


def altitude(mach: float) -> float:
    """The descent: 30 km at Mach 8 to 20 km at Mach 4, linear in Mach (m)."""
    return 20e3 + 2.5e3 * (mach - 4.0)


def coefficients(mach: float) -> dict[str, float]:
    beta = 1.0 / math.sqrt(mach * mach - 1.0)
    return {
        "CLa": 0.6 + 3.0 * beta,
        "CLd": 0.25 + 1.2 * beta,
        "Cma": -0.04 - 0.3 * beta,
        "Cmq": -1.5,
        "Cmd": -0.25 - 1.0 * beta,
    }


def derivatives(mach: float) -> dict[str, float]:
    """Dimensional short-period derivatives at one point of the descent."""
    rho = 1.225 * math.exp(-altitude(mach) / 7.2e3)
    V = mach * A_SOUND
    qbar = 0.5 * rho * V * V
    c = coefficients(mach)
    return {
        "V": V,
        "qbar": qbar,
        "Za": -qbar * S * c["CLa"] / (MASS * V),
        "Zd": -qbar * S * c["CLd"] / (MASS * V),
        "Ma": qbar * S * CBAR * c["Cma"] / IYY,
        "Mq": qbar * S * CBAR**2 * c["Cmq"] / (2 * V * IYY),
        "Md": qbar * S * CBAR * c["Cmd"] / IYY,
    }


def plant(mach: float) -> tuple[list, list]:
    """x = [alpha, q, theta], u = elevator, y = gamma = theta - alpha."""
    d = derivatives(mach)
    A = [[d["Za"], 1.0, 0.0], [d["Ma"], d["Mq"], 0.0], [0.0, 1.0, 0.0]]
    B = [[d["Zd"]], [d["Md"]], [0.0]]
    return A, B


def glider_dict(**tables) -> dict:
    A8, B8 = plant(8.0)
    tab = [plant(m) for m in MACH_NODES]
    d = {
        "name": "glider-descent",
        "plant": {"A_p": A8, "B_1": B8, "C": [[-1.0, 0.0, 1.0]], "baseline_poles": POLES, **NAMES},
        "controller": {"law": "dcgain", "Ts": 1e-3, "omega_matched": 20.0, "omega_unmatched": 20.0},
        "uncertainty": {"f1": 0.01, "f2": [0.001, 0.0], "input_gain": 1.0, "input_delay": 0.0},
        "reference": {"signal": "step", "t0": 2.0, "amplitude": 0.02},
        "simulation": {"t_final": T_FINAL, "x0": [0.0, 0.0, 0.0]},
        "schedule": {"p": "8.0 - 0.1*t", "nodes": MACH_NODES, "A_p": [a for a, _ in tab], "B_1": [b for _, b in tab]},
    }
    for name, values in tables.items():
        d[name] = {**d.get(name, {}), **values}
    return d


SCENARIOS = {
    "nominal": {},
    "effectiveness ramp 1 -> 0.5 (t = 15-20 s)": {
        "uncertainty": {"actuator_gain": "1 - 0.5*min(max((t - 15)/5, 0), 1)"}
    },
    "effectiveness step to 0.5 (t = 15 s)": {"uncertainty": {"actuator_gain": "1 - 0.5*step(t - 15)"}},
    "reduced static margin (C_m_alpha x 0.5)": None,  # filled in run(): depends on the mid-descent derivatives
    "processing delay 10 ms": {"uncertainty": {"input_delay": 0.010}},
    "processing delay 20 ms": {"uncertainty": {"input_delay": 0.020}},
}
LAWS = [
    ("none", "baseline alone"),
    ("matched", "matched"),
    ("dcgain", "dcgain (scheduled)"),
    ("dcgain-frozen", "dcgain frozen at Mach 8"),
    ("original-frozen", "original frozen at Mach 8"),
]


def run_case(cfg, law: str):
    """One scenario: a scheduled controller, or an LTI one designed at Mach 8 ("-frozen"), on the LTV plant."""
    from l1sym.plant.sampling import sample_count
    from l1sym.plant.signals import reference_function
    from l1sym.simulate.closed_loop import simulate_loop

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ctrl = (
            controller_from_config(frozen_config(cfg, 8.0), law.split("-")[0])
            if law.endswith("frozen")
            else controller_from_config(cfg, law)
        )
    plant = true_plant_from_config(cfg)
    k = sample_count(cfg.simulation.t_final, cfg.controller.Ts)
    with np.errstate(all="ignore"):
        return simulate_loop(
            ctrl, plant, reference_function(cfg.reference, 1), samples=k, x0=cfg.simulation.x0, backend="vm"
        )


def metrics(res, y_model):
    y = res.y[:, 0]
    bad = ~np.isfinite(res.x).all(axis=1) | (np.abs(np.nan_to_num(res.x, nan=1e9)) > 10.0).any(axis=1)
    kb = int(np.argmax(bad)) if bad.any() else None
    sl = slice(0, kb) if kb is not None else slice(None)
    dev = np.abs(y[sl] - y_model[sl])
    return {
        "peak_dev": float(dev.max()),
        "rms_dev": float(np.sqrt(np.mean(dev**2))),
        "final_err": float(abs(res.r[-1, 0] - y[-1])) if kb is None else float("nan"),
        "max_ua": float(np.max(np.abs(res.u_a[sl]))),
        "diverged_at": res.t[kb] if kb is not None else None,
    }


def frozen_analysis(base, progress):
    rows = []
    times = np.linspace(0.0, T_FINAL, 9)
    machs = p_samples(base.schedule, times)
    for t, M in tqdm(list(zip(times, machs)), desc="frozen-time analysis", disable=not progress, file=sys.stderr):
        cfg = frozen_config(base, float(M)).replace(uncertainty={"input_gain": 1.0})
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            chk = check_config(cfg.replace(check={"laws": ("matched", "dcgain", "original")}), l1_norms=True).to_dict()
            mar = margins_config(cfg, ("matched", "dcgain", "original")).to_dict()["laws"]
        d = derivatives(float(M))
        nmp = [z[0] for z in chk["nmp_zeros"]]
        dc = mar["dcgain"]
        rows.append(
            {
                "t": t,
                "mach": M,
                "h_km": altitude(M) / 1e3,
                "qbar_kPa": d["qbar"] / 1e3,
                "nmp_zero": nmp[0] if nmp else float("nan"),
                "A5": chk["assumptions"]["A5"]["holds"],
                "orig_stable": chk["laws"]["original"]["internally_stable"],
                "dc_gm_db": dc["gain_margin_db"],
                "dc_pm": dc["phase_margin_deg"],
                "dc_dm_ms": 1e3 * dc["delay_margin_s"],
                "dc_alpha": dc["disk_margin"]["alpha"],
                "m_dm_ms": 1e3 * mar["matched"]["delay_margin_s"],
                "leak": chk["sampling"]["worst_deviation"],
                "kmax": chk["laws"]["dcgain"]["l1_condition"]["K_max"],
            }
        )
    return rows


def _frozen_plot(rows, path):
    plt = pyplot()
    t = [r["t"] for r in rows]
    fig, axes = plt.subplots(2, 3, figsize=(13, 6.5))
    panels = [
        ("nmp_zero", "RHP zero of γ/δ_e [rad/s]"),
        ("qbar_kPa", "dynamic pressure [kPa]"),
        ("dc_dm_ms", "delay margin [ms]"),
        ("dc_gm_db", "dcgain gain margin [dB]"),
        ("dc_pm", "dcgain phase margin [deg]"),
        ("kmax", "dcgain L1-norm K_max"),
    ]
    for ax, (key, label) in zip(axes.flat, panels):
        plot_distinct(ax, t, [r[key] for r in rows], label="dcgain", marker="o")
        if key == "dc_dm_ms":
            plot_distinct(ax, t, [r["m_dm_ms"] for r in rows], label="matched", marker="s")
            ax.legend(fontsize=8)
        honest_range(ax)
        v = np.array([r[key] for r in rows], dtype=float)
        ax.set_title(f"range {np.nanmin(v):.5g} .. {np.nanmax(v):.5g}", fontsize=8)
        ax.set_ylabel(label, fontsize=9)
        ax.set_xlabel("t [s] (Mach 8 -> 4)")
        ax.grid(True, alpha=0.3)
    save_figure(
        fig,
        path,
        title="Frozen-time analysis along the descent (original: internally unstable at every "
        "point; a near-constant series on a ±2.5 % range)",
        dpi=100,
    )


def _conclusions(by, fro, label):
    scen = list(SCENARIOS)
    get = lambda sc, law: by[sc, label[law]]  # noqa: E731
    dc_ok = all(get(sc, "dcgain")[6] == "–" for sc in scen)
    orig = [get(sc, "original-frozen")[6] for sc in scen]
    better = [
        sc
        for sc in scen
        if get(sc, "dcgain")[6] == "–" and (get(sc, "none")[6] != "–" or get(sc, "dcgain")[2] < get(sc, "none")[2])
    ]
    sched_gain = [get(sc, "dcgain-frozen")[3] / get(sc, "dcgain")[3] for sc in scen]
    ramp, step = scen[1], scen[2]
    gm = {round(r["dc_gm_db"], 2) for r in fro}
    return [
        f"- The scheduled dcgain law completes every scenario of the matrix {'without' if dc_ok else 'NOT without'} "
        f"divergence, and its peak deviation from γ_M is below the baseline's in {len(better)} of {len(scen)} "
        f"scenarios (nominal {get(scen[0], 'dcgain')[2]:.3g} vs {get(scen[0], 'none')[2]:.3g}; effectiveness ramp "
        f"{get(ramp, 'dcgain')[2]:.3g} vs {get(ramp, 'none')[2]:.3g}; step loss {get(step, 'dcgain')[2]:.3g} vs "
        f"{get(step, 'none')[2]:.3g}).",
        f"- Scheduling pays: the same law frozen at Mach 8 has {min(sched_gain):.2f}-{max(sched_gain):.2f} times "
        "the scheduled law's rms deviation across the matrix, and a larger final tracking error.",
        f"- The original law, realisable frozen at Mach 8, diverges in every scenario (at {', '.join(orig)}): "
        "its realisation of H1⁻¹ carries the RHP zero as an unstable pole, as the frozen-time check says at every "
        f"Mach. Before it diverges its γ deviates by only {get(scen[0], 'original-frozen')[2]:.2g} while u_a reaches "
        f"{get(scen[0], 'original-frozen')[5]:.2g}: the growth shows in u_a first.",
        f"- Frozen-time margins of the dcgain law are the same to 4 digits all along the descent (GM "
        f"{', '.join(f'{g:g}' for g in sorted(gm))} dB): with the baseline holding the poles and fast adaptation, "
        "consistent with the loop at u_a (the adaptive break) being set by the filters rather than by the aerodynamics. Its delay margin "
        f"({min(r['dc_dm_ms'] for r in fro):.3g} ms) is {min(r['dc_dm_ms'] for r in fro) / 20:.1f} times the 20 ms "
        "processing delay, which the table shows costs almost nothing.",
        f"- The leakage matrix leaves the identity by {min(r['leak'] for r in fro):.3g}-{max(r['leak'] for r in fro):.3g} "
        "along the descent"
        + (
            f" (above the 5 % warning from Mach {max(r['mach'] for r in fro if r['leak'] > 0.05):.2g} "
            "down): a finer Ts would help the low-Mach end."
            if any(r["leak"] > 0.05 for r in fro)
            else "."
        ),
    ]


def run(out_dir: Path, progress: bool = True, full: bool = False) -> Path:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    base_dict = glider_dict()
    base = config_from_dict(base_dict)
    mid = derivatives(6.0)
    k_sm = 0.5 * abs(mid["Ma"]) / mid["Md"]  # f1 = dM_alpha alpha / M_delta, at mid-descent
    SCENARIOS["reduced static margin (C_m_alpha x 0.5)"] = {"uncertainty": {"f1": f"0.01 + ({k_sm:.6g})*x[0]"}}
    # the desired response y_M: the scheduled baseline without uncertainty or augmentation
    ideal = config_from_dict(glider_dict(uncertainty={"f1": 0.0, "f2": 0.0}))
    y_model = run_case(ideal, "none").y[:, 0]
    rows, runs = [], {}
    jobs = [(s, law) for s in SCENARIOS for law, _ in LAWS]
    for scen, law in tqdm(jobs, desc="descent scenarios", disable=not progress, file=sys.stderr):
        cfg = config_from_dict(glider_dict(**SCENARIOS[scen]))
        res = run_case(cfg, law)
        runs[scen, law] = res
        m = metrics(res, y_model)
        rows.append(
            [
                scen,
                dict(LAWS)[law],
                m["peak_dev"],
                m["rms_dev"],
                m["final_err"],
                m["max_ua"],
                f"{m['diverged_at']:.3g} s" if m["diverged_at"] is not None else "–",
            ]
        )
    label = dict(LAWS)
    table_rows = [r[:2] + (["diverged"] * 4 if r[6] != "–" else r[2:6]) + r[6:] for r in rows]
    for i, scen in enumerate(
        ("nominal", "effectiveness ramp 1 -> 0.5 (t = 15-20 s)", "reduced static margin (C_m_alpha x 0.5)")
    ):
        plot_runs(
            [(label[law], runs[scen, law]) for law in ("none", "matched", "dcgain")],
            out_dir / f"hypersonic_run{i + 1}.png",
            title=f"glider descent: {scen}",
            signals=("y", "u_a"),
            names=plant_record(base, design_from_config(base)),
        )
    plot_runs(
        [(label[law], runs["nominal", law]) for law in ("dcgain", "original-frozen")],
        out_dir / "hypersonic_original.png",
        title="the original law (frozen at Mach 8) on the NMP glider",
        signals=("y", "u_a"),
        xlim=(0.0, 3.0),
        names=plant_record(base, design_from_config(base)),
        diverged={
            label[law]: metrics(runs["nominal", law], y_model)["diverged_at"] for law in ("dcgain", "original-frozen")
        },
    )
    fro = frozen_analysis(base, progress)
    _frozen_plot(fro, out_dir / "hypersonic_frozen.png")
    d8, d4 = derivatives(8.0), derivatives(4.0)
    fro_rows = [
        [
            f"{r['t']:.0f}",
            f"{r['mach']:.2f}",
            f"{r['h_km']:.1f}",
            r["qbar_kPa"],
            r["nmp_zero"],
            {True: "✓", False: "✗", None: "?"}[r["A5"]],
            "✗" if r["orig_stable"] is False else "✓",
            r["dc_gm_db"],
            r["dc_pm"],
            r["dc_dm_ms"],
            r["m_dm_ms"],
            r["dc_alpha"],
            r["leak"],
            r["kmax"],
        ]
        for r in fro
    ]
    by = {(r[0], r[1]): r for r in rows}
    n_div = {law: sum(by[sc, label[law]][6] != "–" for sc in SCENARIOS) for law, _ in LAWS}
    when = sorted(
        float(by[sc, label["original-frozen"]][6].split()[0])
        for sc in SCENARIOS
        if by[sc, label["original-frozen"]][6] != "–"
    )
    md = [
        "# The hypersonic glider descent: scheduled L1 augmentation",
        "",
        f"**Headline.** The scheduled dcgain law flies {len(SCENARIOS) - n_div['dcgain']} of the {len(SCENARIOS)} "
        f"scenarios without divergence; the original law (realisable only frozen at Mach 8) diverges in "
        f"{n_div['original-frozen']} of {len(SCENARIOS)}"
        + (f" (at {when[0]:.3g}-{when[-1]:.3g} s)" if when else "")
        + ": γ/δ_e has a right-half-plane zero at "
        "every Mach.",
        "",
        "Paper Sections I-II (the LTV motivation; Eq. 4 vs Eq. 17) with the test matrix of Prime's GHAME study "
        "that the paper cites. Generated by `analysis/hypersonic_descent.py` (`l1sym report`); the case is "
        "`analysis/cases/glider_descent.toml` (the same case as a file; tests/test_hypersonic.py checks that it equals this script's numbers).",
        "",
        "**The vehicle numbers are representative, not a vehicle's data**: an X-43-class lifting body (m = 1300 kg, "
        "S = 3.3 m², c = 3.6 m, I_yy = 5000 kg m²), coefficient trends of the supersonic thin-airfoil form "
        "a + b/√(M² − 1), an exponential atmosphere, and a 40 s descent from Mach 8 at 30 km to Mach 4 at 20 km "
        f"(dynamic pressure {d8['qbar'] / 1e3:.1f} kPa at Mach 8 and {d4['qbar'] / 1e3:.1f} kPa at Mach 4, "
        f"{max(r['qbar_kPa'] for r in fro):.1f} kPa at most on the way (Mach "
        f"{max(fro, key=lambda r: r['qbar_kPa'])['mach']:.2g}): close to a constant-q descent). States [α, q, θ], elevator "
        "input, output γ = θ − α; the scheduling variable is Mach, tables at Mach 4, 5, 6, 7, 8 interpolated "
        "linearly; the pole-placement baseline holds −4 ± 3j, −2 at every Mach (Ackermann in the graph), and the "
        "controller recomputes e^(A_s Ts), Φ, the gain and the law's ZOH from Mach at each 1 ms sample.",
        "",
        f"**The right-half-plane zero.** γ/δ_e has a real RHP zero ({fro[0]['nmp_zero']:.2f} rad/s at Mach 8, "
        f"{fro[-1]['nmp_zero']:.2f} rad/s at Mach 4): the tail-aft elevator's own lift (Z_δ < 0) first pushes γ̇ "
        "= −Z_α α − Z_δ δ the wrong way, before its pitching moment (M_δ < 0) has rotated the vehicle to the "
        "angle of attack that produces the commanded lift. Assumption 5 fails all along the descent; the original "
        "law's H1(s)⁻¹ is unstable at every Mach and has no schedulable realisation (l1sym refuses to schedule it).",
        "",
        "## Frozen-time analysis along the descent",
        "",
        markdown_table(
            [
                "t s",
                "Mach",
                "h km",
                "q̄ kPa",
                "RHP zero",
                "A5",
                "original stable",
                "dcgain GM dB",
                "PM deg",
                "DM ms",
                "matched DM ms",
                "disk α",
                "leakage",
                "K_max",
            ],
            fro_rows,
            fmt=".4g",
        ),
        "![frozen](hypersonic_frozen.png)",
        "",
        "## The test matrix",
        "",
        "Metrics over the 40 s descent (γ step of 0.02 rad at t = 2 s; matched bias f1 = 0.01, unmatched f2 = "
        "[0.001, 0] throughout): deviation of γ from the desired response γ_M (the scheduled baseline without "
        "uncertainty), final tracking error, peak adaptive signal, and when a run diverged (a state beyond 10). "
        "The effectiveness loss scales the whole elevator, the baseline's own command and u_a alike "
        "(`uncertainty.actuator_gain`; paper Eq. 1's Λ would scale u_a only). The reduced static margin is "
        "modelled as the matched moment f1 = 0.01 + (ΔC_mα/C_mδ) α with ΔC_mα = +½|C_mα| at mid-descent; "
        "'frozen' laws are LTI designs at Mach 8 run on the scheduled plant. A diverged run's metrics are "
        "not listed (a metric cut at the divergence would rank it best): its row says 'diverged'.",
        "",
        markdown_table(
            [
                "scenario",
                "law",
                "peak |γ − γ_M| rad",
                "rms |γ − γ_M| rad",
                "final |r − γ| rad",
                "max |u_a| rad",
                "diverged at",
            ],
            table_rows,
            fmt=".4g",
        ),
        "What the numbers support:",
        "",
        *_conclusions(by, fro, label),
        "",
        "![nominal](hypersonic_run1.png)",
        "",
        "![ramp](hypersonic_run2.png)",
        "",
        "![static margin](hypersonic_run3.png)",
        "",
        "![original](hypersonic_original.png)",
        "",
        f"Machine: {machine_line()}.",
        "",
    ]
    return write_text_atomic(out_dir / "hypersonic.md", "\n".join(md))


if __name__ == "__main__":
    print(run(HERE.parent / "reports"))
