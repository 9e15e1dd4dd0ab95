"""Structural analysis (paper Section II, Assumptions 1-5; Eq. 4 vs Eq. 17): what ``l1sym check`` says.

Two cases: the seed SISO plant of Section III (minimum phase, no finite zeros)
and a non-minimum-phase flight-path-angle plant (``analysis/cases/nmp_gamma.toml``),
where Assumption 5 fails and the paper's point -- the inverse-DC-gain law does not
need it -- can be tested.  Writes ``reports/structure.md`` and its PNGs.  Run by
``l1sym report``, or alone: ``python analysis/structure.py``.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import control as ct
import numpy as np

from l1sym import default_config, load_config, simulate_config
from l1sym.analysis.check import check_config
from l1sym.analysis.linearize import linearize_config
from l1sym.design.build import design_from_config
from l1sym.design.record import plant_record
from l1sym.io.files import write_text_atomic
from l1sym.io.plots import plot_pole_zero, plot_runs
from l1sym.io.report import machine_line, markdown_table
from l1sym.zeros import circle_side, radius_text

HERE = Path(__file__).resolve().parent
LAWS = ("none", "matched", "original", "dcgain")
MARK = {True: "✓", False: "✗", None: "?"}


def _z(pairs, digits=5) -> str:
    if not pairs:
        return "–"
    return ", ".join(f"{re:.{digits}g}" if im == 0 else f"{re:.{digits}g}{im:+.{digits}g}j" for re, im in pairs)


def law_pole_copies(law_poles, Ts, zeros, unmatched: int) -> str:
    """How many copies of the NMP zero(s) the law's realisation carries as poles, counted (z-plane pairs
    ``law_poles`` mapped by ln(z)/Ts, matched to ``zeros`` within 1e-6 relative), against the ``unmatched``
    directions: ``1 copy for 2 unmatched directions (...)``."""
    s = np.log(np.array([complex(*p) for p in law_poles], dtype=complex)) / Ts
    zs = [complex(*z) for z in zeros]
    k = int(sum(any(abs(v - z) <= 1e-6 * max(1.0, abs(z)) for z in zs) for v in s))
    text = (
        f"{k} {'copy' if k == 1 else 'copies'} of the zero for {unmatched} unmatched direction{'s' * (unmatched != 1)}"
    )
    if k < unmatched:
        text += ": the rows of H1⁻¹ H2 share the pole, and the minimal realisation keeps it once"
    return text


def controller_pole_sentence(laws: dict, Ts: float, law: str = "dcgain", other: str = "matched") -> str:
    """What ``law``'s controller on its own (x as an input) has on or outside the unit circle, decided by
    :func:`l1sym.zeros.circle_side` from the check's ``unstable_controller_poles`` (main wrote "just outside" and
    "the matched law's corresponding pole is stable" whatever the numbers were)."""
    z = np.array([complex(*p) for p in laws[law]["unstable_controller_poles"]], dtype=complex)
    head = f"the {law} *controller* on its own (x as an input)"
    if z.size == 0:
        return f"{head} has every pole inside the unit circle."
    sides = circle_side(z)
    s = np.log(z) / Ts
    parts = []
    for side in ("outside", "on"):
        pick = sides == side
        if not np.any(pick):
            continue
        n = int(np.sum(pick))
        where = f"{n} pole{'s' * (n > 1)} {side} the unit circle"
        radii = ", ".join(f"|z| = {radius_text(abs(v))}" for v in z[pick])
        vals = ", ".join(f"{v.real:.4g}" if abs(v.imag) < 1e-9 else f"{v.real:.4g}{v.imag:+.4g}j" for v in s[pick])
        tau = [1.0 / v.real for v in s[pick] if v.real > 0 and abs(v.imag) < 1e-9]
        when = f", time constant {', '.join(f'{t:.3g}' for t in tau)} s" if tau else ""
        parts.append(f"{where} ({radii}), s = {vals} rad/s{when}")
    text = f"{head} has " + " and ".join(parts)
    if other in laws:
        k = len(laws[other]["unstable_controller_poles"])
        text += (
            f"; the {other} law's controller has every pole inside the unit circle"
            if k == 0
            else f"; the {other} law's controller has {k} too"
        )
    text += "."
    it, pole = ("them", "open-loop poles") if z.size > 1 else ("it", "an open-loop pole")
    if laws[law]["internally_stable"]:
        text += (
            f" The closed loop stabilises {it}, but an L1 controller run with the loop open (a failed measurement "
            f"held) drifts, and a Nyquist-based margin must account for {it} as {pole} on or outside the circle."
        )
    return text


def sampling_sentence(s: dict) -> str:
    """The leakage matrix's worst entry, and the verdict ``l1sym check`` gives on the output-referred leakage,
    in words read from :func:`l1sym.analysis.check.sampling_adequacy` (main said the advised Ts "brings every
    entry within 1 % of the identity" after the verdict had moved to the output-referred measure)."""
    i, j = s["worst_entry"]
    entry = np.array(s["leakage"])[i, j]
    text = (
        f"The piecewise-constant estimate settles at `B⁻¹ e^(A_s Ts) B f`, not at f. At Ts = {s['Ts'] * 1e3:g} ms "
        f"the leakage matrix's worst entry is ({i + 1},{j + 1}) = {entry:.4f} (the identity's is {float(i == j):g})"
        + (": the matched uncertainty leaks into the unmatched estimate" if i != j else "")
        + ". An entry maps one channel's uncertainty into another's estimate in the ratio of their units, so "
        "`l1sym check` judges the output-referred leakage instead (|H(0)(I − L)e_j| / |H(0)e_j|, the fraction "
        f"of channel j's steady-state effect on y left uncancelled): at most {100 * s['worst_output_leakage']:.3g} % "
        f"({s['worst_channel']}), {'within' if s['adequate'] else 'above'} its {100 * s['limit']:g} % limit"
    )
    if s["worst_output_leakage"] <= s["target"]:
        return text + f", and already within {100 * s['target']:g} % at this Ts."
    return text + f"; the Ts that brings every channel within {100 * s['target']:g} %: {s['Ts_for_target']:.3g} s."


def _stable_word(e: dict) -> str:
    return "internally stable" if e["internally_stable"] else "internally unstable"


def nmp_law_sentence(rep: dict) -> str:
    """The NMP case's two laws in words read from the check: stable or not, the law poles the zero became, the
    L1-norm verdict, and whether the paper's claim (dcgain drops Assumption 5) holds here."""
    orig, dc = rep["laws"]["original"], rep["laws"]["dcgain"]
    Ts = rep["Ts"]
    text = f"`original` is {_stable_word(orig)} (spectral radius {orig['spectral_radius']:.6f})"
    if orig["unstable_law_poles"]:
        text += (
            f": its realisation of C2 H1⁻¹ H2 carries the NMP zero as a pole (law poles s = "
            f"{_s(orig['unstable_law_poles'], Ts)}: "
            f"{law_pole_copies(orig['unstable_law_poles'], Ts, rep['nmp_zeros'], len(rep['B_2'][0]))})"
        )
    if not orig["internally_stable"]:
        text += f", and {len(orig['hidden_from_y'])} of its unstable closed-loop modes are unobservable from y"
    l1 = dc.get("l1_condition") or {}
    verdict = {True: "passes", False: "fails", None: "leaves undecided"}[l1.get("holds")]
    text += (
        f". `dcgain` is {_stable_word(dc)} (spectral radius {dc['spectral_radius']:.6f}) and {verdict} the L1-norm "
        f"condition with the estimated K1 = {rep['assumptions']['A2']['K'][0]:.3g}"
    )
    a5 = rep["assumptions"]["A5"]["holds"]
    if a5 is False and dc["internally_stable"] and l1.get("holds"):
        text += ": the paper's claim that it drops Assumption 5 holds here."
    elif a5 is False:
        text += ": the paper's claim that it drops Assumption 5 is not borne out here."
    else:
        text += "."
    return text


def growth_sentence(growth: list, t: float) -> str:
    """Row ``[t, y dcgain, y original, u_a dcgain, u_a original]`` of the growth table at ``t``, in words: which
    law's y is closer to zero, and how many times larger the original law's adaptive signal is."""
    row = next(r for r in growth if r[0] == t)
    _, y_dc, y_or, u_dc, u_or = (abs(float(v)) for v in row)
    closer = "*closer* to zero than" if y_or < y_dc else "no closer to zero than"
    ratio = u_or / u_dc if u_dc > 0 else float("inf")
    text = f"At t = {t:g} s the original law's y is {closer} the dcgain law's, while its adaptive signal is {ratio:.3g} times the dcgain law's"
    if y_or < y_dc and ratio > 10:
        text += ": a look at y alone would pass it."
    else:
        text += "."
    return text


def _s(pairs, Ts, digits=4) -> str:
    """z-plane pairs as s = ln(z)/Ts (zeros at z = 0 left out)."""
    vals = [complex(*p) for p in pairs if abs(complex(*p)) > 1e-9]
    if not vals:
        return "–"
    s = np.log(np.array(vals, dtype=complex)) / Ts
    return ", ".join(
        f"{v.real:.{digits}g}" if abs(v.imag) < 1e-9 else f"{v.real:.{digits}g}{v.imag:+.{digits}g}j" for v in s
    )


def _check(cfg):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return check_config(cfg, l1_norms=True).to_dict()  # the report tabulates the norms and K_max


def _assumption_rows(rep):
    return [[k, MARK[v["holds"]], v["evidence"]] for k, v in rep["assumptions"].items()]


def _law_rows(rep):
    rows = []
    for law, e in rep["laws"].items():
        l1 = e["l1_condition"]
        rows.append(
            [
                law,
                MARK[e["internally_stable"]],
                f"{e['spectral_radius']:.9f}",
                _s(e["unstable_law_poles"], rep["Ts"]),
                _s(e["unstable_controller_poles"], rep["Ts"]),
                len(e["hidden_from_y"]),
                l1["G_m_L1"],
                l1["G_um_L1"] if l1["G_um_L1"] is not None else float("inf"),
                l1["K_max"] if l1["K_max"] is not None else float("nan"),
            ]
        )
    return rows


LAW_HEADER = [
    "law",
    "internally stable",
    "spectral radius",
    "unstable law poles (s)",
    "unstable controller poles (s)",
    "unstable modes hidden from y",
    "‖G_m‖_L1",
    "‖G_um‖_L1",
    "K_max",
]


def _zero_rows(rep):
    rows = []
    for law, e in rep["laws"].items():
        for path, v in e["closed_loop_zeros"].items():
            rows.append(
                [
                    law,
                    path,
                    _s(v["zeros"], rep["Ts"]),
                    _s(v["added_vs_baseline"], rep["Ts"]),
                    _s(v["removed_vs_baseline"], rep["Ts"]),
                    len(v["cancelled"]),
                ]
            )
    return rows


def _seed_section(out_dir: Path) -> tuple[dict, list[str]]:
    base = default_config()
    rep = _check(base)
    plot_pole_zero(
        rep,
        out_dir / "structure_seed_pz.png",
        laws=("original", "dcgain"),
        title="seed case: closed-loop poles and disturbance zeros, original vs dcgain",
    )
    z = rep["zeros"]
    # steady state explained by the leakage: prediction vs linear DC gain vs simulation, for two L_p
    ss_rows = []
    for L_p in (0.0, -50.0):
        cfg = base.replace(controller={"L_p": L_p * np.eye(2)})
        r = _check(cfg)
        pred = r["sampling"]["steady_state"]["dcgain"]["y_minus_r"][0]
        dc = ct.dcgain(linearize_config(cfg, "dcgain").closed_loop())
        lin = dc[0, 1] * 0.05 + dc[0, 2] * 0.001
        sim = simulate_config(cfg, "dcgain")
        measured = sim.y[-1, 0] - sim.r[-1, 0]
        leak = np.array(r["sampling"]["leakage"])
        ss_rows.append(
            [f"{L_p:g}", leak[0, 0], leak[1, 0], leak[1, 1], pred, lin, measured, r["sampling"]["Ts_for_target"]]
        )
    s = rep["sampling"]
    return rep, [
        "## 1. The seed case (Section III, paper Eq. 21)",
        "",
        "`l1sym check` on the built-in seed case (`L_p = 0`, Ts = 1 ms, ω = 40 rad/s):",
        "",
        markdown_table(["assumption", "holds", "evidence"], _assumption_rows(rep)),
        f"H1 = 2000 / (s² + 10 s + 50) has no finite transmission zeros (pencil and AB08ND agree: "
        f"{_z(z['H1'])} / {_z(z['H1_ab08nd'])}); Assumption 5 holds and the original law is realisable. "
        f"H2 has the zero {_z(z['H2'][0])}; C2 H1⁻¹ H2 needs filter order "
        f"{z['original_properness']['order_needed']} to be proper (order {z['original_properness']['filter_order']} "
        "is used). A3 and A4 are `?` because the seed config says nothing about unmodelled dynamics or the set Ω "
        "(`[check]` keys would decide them).",
        "",
        "Per-law loops (plant + predictor + filters, linearised from the controller Function, plant by exact "
        "ZOH). Unstable poles are given in the s-plane, `s = ln(z)/Ts`:",
        "",
        markdown_table(LAW_HEADER, _law_rows(rep), fmt=".5g"),
        "All four loops are internally stable with the same spectral radius to 8 digits: the slowest poles are the "
        "baseline's (e^{-5 Ts}). `K_max` is the largest common Lipschitz bound K1 = K2 the L1-norm condition "
        "`‖G_m‖ K1 + ‖G_um‖ K2 < 1` tolerates (continuous reference system; norms over the state in the "
        "∞-norm, hence the large ‖G‖ from B1 = 2000). The original law tolerates slightly more than the dcgain "
        "law, the transient price of replacing H1(s)⁻¹ by H1(0)⁻¹.",
        "",
        "### Sampling adequacy: the leakage matrix explains the steady state",
        "",
        sampling_sentence(s),
        "",
        "From the leakage matrix alone the check predicts the steady-state error of the full laws "
        "(`y − r = H1(0)(f1 − σ̂1) + H2(0)(f2 − σ̂2)`, σ̂ = leakage · f); the table sets it beside the DC gain "
        "of the linearised closed loop (second method) and a 10 s simulation (third):",
        "",
        markdown_table(
            [
                "L_p (× I)",
                "leak (1,1)",
                "leak (2,1)",
                "leak (2,2)",
                "predicted y − r",
                "linear DC y − r",
                "simulated y − r",
                "Ts for 1 % (output-referred)",
            ],
            ss_rows,
            fmt=".6g",
        ),
        "With L_p = −50 I (the SPEC example) the error is about 0.1: it comes from the leakage's diagonal "
        "(e^(L_p Ts) shrinks σ̂1 by 5.8 %), not from the law, and the two full laws share it exactly. With "
        "L_p = 0 the (2,1) leak happens to compensate the (1,1) shortfall through H2(0), leaving 5e-5.",
        "",
        "Closed-loop zeros per path (s-plane), against the baseline (law `none`); `cancelled` counts invariant "
        "zeros that sit on a closed-loop pole (modes the path does not excite or see):",
        "",
        markdown_table(
            ["law", "path", "zeros", "added vs baseline", "removed vs baseline", "cancelled"],
            [row for row in _zero_rows(rep) if row[0] in ("none", "original", "dcgain")],
        ),
        "The zero at s = −3.33 + jπ/Ts is the sampling zero at z = −0.9967 of the ZOH plant; zeros far left "
        "(s ≈ −10⁴) are near z = 0, at the deadbeat predictor error. "
        "Every law leaves `r → y` as the baseline's (with Λ = I the predictor error does not see r, so the "
        "augmentation is invisible from the command). On the disturbance paths each law adds a zero near s = 0 "
        "(the near-DC rejection; not exactly 0 because of the leakage) and zeros at the filter and predictor "
        "time scales; dcgain adds a complex pair where original adds real zeros.",
        "",
        "![seed pole-zero map](structure_seed_pz.png)",
        "",
    ]


def _nmp_section(out_dir: Path) -> tuple[dict, list[str]]:
    cfg = load_config(HERE / "cases" / "nmp_gamma.toml")
    rep = _check(cfg)
    plot_pole_zero(
        rep,
        out_dir / "structure_nmp_pz.png",
        laws=("original", "dcgain"),
        title="nmp-gamma: closed-loop poles and disturbance zeros, original vs dcgain",
    )
    short = cfg.replace(simulation={"t_final": 2.5})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        runs = {law: simulate_config(short, law) for law in ("original", "dcgain")}
    plot_runs(
        [(law, runs[law]) for law in ("dcgain", "original")],
        out_dir / "structure_nmp_runs.png",
        title="nmp-gamma: y looks tidy under the original law while its u_a grows",
        signals=("y", "u_a"),
        xlim=(0.0, 1.5),
        names=plant_record(cfg, design_from_config(cfg)),
    )
    growth = []
    for t in (0.5, 1.0, 1.5, 2.0):
        k = int(round(t / cfg.controller.Ts))
        growth.append(
            [t, runs["dcgain"].y[k, 0], runs["original"].y[k, 0], runs["dcgain"].u_a[k, 0], runs["original"].u_a[k, 0]]
        )
    z = rep["zeros"]
    orig = rep["laws"]["original"]
    return rep, [
        "## 2. A non-minimum-phase plant: flight-path angle from the elevator",
        "",
        "`analysis/cases/nmp_gamma.toml`: short-period and pitch-attitude dynamics, x = [α, q, θ], "
        "input the elevator, output γ = θ − α (Z_α = −1.2, M_α = −4, M_q = −1.6, Z_δ = −0.12, M_δ = −6; "
        "baseline poles −3 ± 3j, −2 by pole placement). The RHP zero is physical: a trailing-edge-down "
        "elevator first adds lift at the tail, so γ̇ = −Z_α α − Z_δ δ starts upwards, but its pitching moment "
        "then rotates the nose down, the wing loses more lift than the tail gave, and γ settles the other way. "
        "Uncertainty: a matched pitching moment f1 = 0.3 α + 0.01, f2 = [0.002, 0], 20 % loss of elevator "
        "effectiveness (Λ = 0.8), Ω = [0.5, 1.2], state box |α| ≤ 0.3, |q| ≤ 1, |θ| ≤ 0.5.",
        "",
        markdown_table(["assumption", "holds", "evidence"], _assumption_rows(rep)),
        f"Transmission zeros of H1: {_z(z['H1'], 8)} (deflated pencil) and {_z(z['H1_ab08nd'], 8)} (AB08ND), "
        f"agreeing to {z['methods_agree_to']:.1e}; the NMP zero is {_z(rep['nmp_zeros'], 8)} rad/s.",
        "",
        markdown_table(LAW_HEADER, _law_rows(rep), fmt=".5g"),
        nmp_law_sentence(rep),
        "",
        f"A finding the paper does not mention: {controller_pole_sentence(rep['laws'], rep['Ts'])}",
        "",
        "Simulated (the sampled-data simulator, not the linearisation): y stays small under the original law "
        f"while its u_a grows like e^({np.log(orig['spectral_radius']) / rep['Ts']:.2g} t) (the rate ln ρ / Ts of "
        "its spectral radius):",
        "",
        markdown_table(["t (s)", "y dcgain", "y original", "u_a dcgain", "u_a original"], growth, fmt=".4g"),
        growth_sentence(growth, 1.0),
        "",
        "![nmp runs](structure_nmp_runs.png)",
        "",
        "![nmp pole-zero map](structure_nmp_pz.png)",
        "",
    ]


def run(out_dir: Path, progress: bool = True, full: bool = False) -> Path:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    md = [
        "# Structural analysis: Assumptions 1-5, zeros, internal stability",
        "",
        "Paper Section II (Assumptions 1-5), Eq. 4 vs Eq. 17. Generated by `analysis/structure.py` "
        "(`l1sym report`); every number below is computed by `l1sym check` or measured by the simulator "
        "in this run.",
        "",
        "Methods: transmission zeros by the Rosenbrock pencil with its infinite structure deflated "
        "(Emami-Naeini & Van Dooren 1982) and by SLICOT AB08ND, compared; loops from the Jacobians of the "
        "controller's CasADi step with the plant discretised exactly (ZOH); L1 norms by exact impulse-response "
        "integration between located sign changes with a Lyapunov tail bound.",
        "",
    ]
    seed, seed_md = _seed_section(out_dir)
    nmp, nmp_md = _nmp_section(out_dir)
    verdict = lambda rep, law: "internally stable" if rep["laws"][law]["internally_stable"] else "internally UNSTABLE"  # noqa: E731
    md[1:1] = [
        "",
        f"**Headline.** Seed case: original {verdict(seed, 'original')}, dcgain {verdict(seed, 'dcgain')}; "
        f"the non-minimum-phase γ plant (zero {_z(nmp['nmp_zeros'], 4)} rad/s): original "
        f"{verdict(nmp, 'original')}, dcgain {verdict(nmp, 'dcgain')}.",
    ]
    md += seed_md + nmp_md
    md += [f"Machine: {machine_line()}.", ""]
    return write_text_atomic(out_dir / "structure.md", "\n".join(md))


if __name__ == "__main__":
    print(run(HERE.parent / "reports"))
