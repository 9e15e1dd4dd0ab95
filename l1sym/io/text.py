"""Text: the summaries the commands print (numbers in them formatted as everywhere else: :mod:`l1sym.formats`).

Analyses return data (:mod:`l1sym.analysis`); this module turns their dicts into the tables a person
reads on stdout.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..formats import complex_text, number, shorten
from ..zeros import radius_text

__all__ = [
    "complex_list",
    "circle_list",
    "mark",
    "shorten",
    "number",
    "format_check",
    "format_margins",
    "format_simulation",
    "format_sweep",
    "ramp_text",
]


def complex_list(zs, digits: int = 6) -> str:
    """Comma-separated :func:`complex_text` of ``zs``, or ``none``."""
    zs = list(zs) if zs is not None else []
    return ", ".join(complex_text(z, digits) for z in zs) if zs else "none"


def circle_list(zs, digits: int = 6) -> str:
    """Discrete poles as :func:`complex_list` writes them, except one within a thousand ``UNIT_CIRCLE_TOL`` of the
    unit circle, whose radius decides its word: a real one as :func:`radius_text` (``1 + 2.6e-09``, where
    ``.6g`` printed a bare ``1`` beside "outside"), a complex one with ``|z|`` so written."""
    zs = [complex(z[0], z[1]) if isinstance(z, (list, tuple)) else complex(z) for z in (zs or [])]
    out = []
    for z in zs:
        r = abs(z)
        text = radius_text(r)
        if text == f"{r:.9g}":  # not near the circle: the usual digits
            out.append(complex_text(z, digits))
        elif abs(z.imag) <= 0.5 * 10.0 ** (-digits) * r:  # real to the digits shown (as complex_text has it)
            out.append(text if z.real > 0 else f"-({text})")
        else:
            out.append(f"{complex_text(z, digits)} (|z| = {text})")
    return ", ".join(out) if out else "none"


def mark(holds) -> str:
    """✓ / ✗ / ? for true / false / undecided."""
    return {True: "✓", False: "✗", None: "?"}[holds]


# -- check ------------------------------------------------------------------------------------------


def _check_body(report: dict[str, Any]) -> list[str]:
    lines = ["assumption  holds  evidence"]
    for key, v in report["assumptions"].items():
        lines.append(f"  {key:<9} {mark(v['holds']):<6} {v['evidence']}")
    z = report["zeros"]
    lines += [
        "",
        f"transmission zeros of H1: {complex_list(z['H1'])} (pencil and AB08ND agree to {z['methods_agree_to']:.1e})",
        f"non-minimum-phase zeros: {complex_list(report['nmp_zeros'])}",
        *_h2_lines(z),
        _properness_text(z["original_properness"]),
    ]
    s = report["sampling"]
    lines.append(
        f"sampling: the estimate leaves {100 * s['worst_output_leakage']:.3g} % of {s['worst_channel']}'s "
        f"steady-state effect on y uncancelled (output-referred leakage, independent of units); "
        f"{'adequate' if s['adequate'] else 'too coarse'} (limit {100 * s['limit']:g} %; "
        f"Ts for {100 * s['target']:g} %: {s['Ts_for_target']:.3g} s)"
    )
    # "not inside": on the unit circle (within UNIT_CIRCLE_TOL) or outside it, as the law's evidence line says
    lines += ["", "law        stable  spectral radius  controller poles not inside  L1 condition"]
    for law, e in report["laws"].items():
        if not e["realisable"]:
            lines.append(f"  {law:<9} ?       (not realisable: {e['evidence']})")
            continue
        l1 = e["l1_condition"]
        cond = f"{mark(l1['holds'])} K_max = {l1['K_max']:.4g}" if l1["K_max"] is not None else mark(l1["holds"])
        lines.append(
            f"  {law:<9} {mark(e['internally_stable']):<7} {radius_text(e['spectral_radius']):<16} "
            f"{circle_list(e['unstable_controller_poles']):<28} {cond}"
        )
    for law, e in report["laws"].items():
        if e["realisable"] and (not e["internally_stable"] or e["hidden_from_y"] or e["unstable_controller_poles"]):
            lines.append(f"  {law}: {e['evidence']}")
    return lines + _bounds_lines(report.get("bounds"))


def _bounds_lines(bounds: dict[str, Any] | None) -> list[str]:
    """The L1 theory's guaranteed bounds per law (``check`` JSON ``bounds``)."""
    if not bounds or not bounds.get("laws"):
        return []
    lines = [
        "",
        "guaranteed bounds (piecewise-constant law, vs the L1 reference system; Hovakimyan & Cao 2010, Ch. 3):",
    ]
    lines.append("law        gamma_x      gamma_u      gamma_0      reference vs desired  constants")
    for law, b in bounds["laws"].items():
        if not b["applies"]:
            lines.append(f"  {law:<9} none: {shorten('; '.join(b['reasons']), 200)}")
            continue
        c = b["constants"]
        gu = number(b["gamma_u"]) if b["gamma_u"] is not None else "none"
        lines.append(
            f"  {law:<9} {number(b['gamma_x']):<12} {gu:<12} {number(b['gamma_0']):<12} "
            f"{number(b['reference_vs_desired_x']):<21} B = {_vector(c['B'])}, K = {_vector(c['K'])}"
        )
    return lines


def _h2_lines(z: dict[str, Any]) -> list[str]:
    """The zeros of H2: per column of B_2 (basis-dependent, said so) and of H2 as a whole (basis-independent)."""
    if not z["H2"]:
        return []
    whole = z.get("H2_transmission")
    lines = ["zeros of H2 per column of B_2: " + "; ".join(complex_list(h) for h in z["H2"])]
    if len(z["H2"]) > 1:
        lines[0] += " (these depend on the basis chosen for B_2)"
        if whole is not None:
            lines.append(f"zeros of H2 as a whole (the same for every basis of B_2): {complex_list(whole)}")
    return lines


def _properness_text(p: dict[str, Any]) -> str:
    orders, needed = p["filter_order_per_channel"], p["order_needed_per_channel"]
    if len(orders) == 1:
        return (
            f"C2 H1^-1 H2 with filter order {orders[0]}: {'proper' if p['proper'] else 'improper'} "
            f"(order needed {needed[0]})"
        )
    low = f"; too low on channel(s) {p['failing_channels']}" if not p["proper"] else ""
    return (
        f"C2 H1^-1 H2 with filter orders {orders} (per channel): {'proper' if p['proper'] else 'improper'} "
        f"(orders needed {needed}{low})"
    )


def _analysis_line(report: dict[str, Any]) -> str:
    a = report.get("analysis") or {}
    kind = a.get("operating_point") or ("given" if a.get("state_given") else "equilibrium")
    if a.get("nominal"):
        if kind == "trim":
            return "analysed: the nonlinear plant without its uncertainty (--nominal), linearised at its trim"
        return "analysed: the design model (uncertainty excluded, --nominal)"
    where = {"given": "the given state", "trim": "its trim (x*, u*), u_a = 0"}.get(
        kind, "the closed loop's equilibrium for r = 0"
    )
    return (
        f"analysed: the true plant linearised at {where}, t = {a.get('operating_point_t', 0.0):g} {_time_unit(report)}"
    )


def _jump_lines(report: dict[str, Any]) -> list[str]:
    """The jumps of the linearised loop's expressions (each law's ``operating_point.jumps``), one line per distinct
    statement (the laws named when they differ); none for a smooth loop."""
    said: dict[str, list[str]] = {}
    for law, e in (report.get("laws") or {}).items():
        j = (e.get("operating_point") or {}).get("jumps")
        if j:
            said.setdefault(j["detail"], []).append(law)
    if len(said) == 1:
        return [f"jumps: {next(iter(said))}"]
    return [f"jumps ({', '.join(laws)}): {detail}" for detail, laws in said.items()]


def _time_unit(report: dict[str, Any]) -> str:
    """The case's time unit (``units.t``; seconds unless a config says otherwise)."""
    return (report.get("units") or {}).get("t", "s")


def _matrix(M) -> str:
    return "[" + "; ".join(" ".join(f"{v:.6g}" for v in row) for row in M) + "]"


def _values(names: list[str], values, units: list | None) -> str:
    units = units or [None] * len(names)
    return ", ".join(f"{k} = {v:.6g}" + (f" {u}" if u else "") for k, v, u in zip(names, values, units))


def _trim_lines(report: dict[str, Any]) -> list[str]:
    """A nonlinear plant's trim and design model (the Jacobians there), as ``check`` prints them."""
    tr, dm = report.get("trim"), report.get("design_model")
    if not tr or not dm:
        return []
    names, units = report["names"], report["units"]
    how = f"{', '.join(tr['free'])} solved by {tr['method']}" if tr["free"] else "given, checked"
    lines = [
        f"trim ({how}; largest |x'| there {tr['residual']:.3g}):",
        "  x* : " + _values(names["states"], tr["x"].values(), units["states"]),
        "  u* : " + _values(names["inputs"], tr["u"].values(), units["inputs"]),
        "  y* : " + _values(names["outputs"], tr["y"], units["outputs"]),
        f"design model (the Jacobian at the trim; states {', '.join(names['states'])}, inputs "
        f"{', '.join(names['inputs'])}):",
    ]
    for key in ("A_p", "B_1", "C", "k_x", "A_m", "K_r"):
        lines.append(f"  {key:<4} = {_matrix(dm[key])}")
    return lines + [""]


def format_check(report: dict[str, Any]) -> str:
    """The summary ``l1sym check`` prints: assumptions, zeros, sampling, per-law stability (per node when
    scheduled), from the check's JSON document (:meth:`~l1sym.analysis.check_results.ConfigCheck.to_dict`)."""
    if "schedule" in report:
        sch = report["schedule"]
        var = sch["variable"]
        lines = [
            f"{report['name']}: structural check of the design frozen at each table node "
            f"(Ts = {report['Ts']:g} {_time_unit(report)})",
            "",
            f"{var:>10}  A5  NMP zeros of H1" + " " * 14 + "law: stable (spectral radius)",
        ]
        for pt in sch["points"]:
            laws = "; ".join(
                f"{law}: {mark(e['internally_stable'])} ({number(e['spectral_radius'], '.6g')})"
                if e["realisable"]
                else f"{law}: not realisable"
                for law, e in pt["laws"].items()
            )
            lines.append(
                f"{pt['p']:>10.4g}  {mark(pt['assumptions']['A5']['holds'])}   "
                f"{complex_list(pt['nmp_zeros'], 5):<30} {laws}"
            )
        lines.append(f"(--at P gives the full check at one {var})")
    else:
        lines = [
            f"{report['name']}: structural check (Ts = {report['Ts']:g} {_time_unit(report)})",
            _analysis_line(report),
            *_jump_lines(report),
            "",
        ]
        lines += _trim_lines(report) + _check_body(report)
    if report.get("warnings"):
        lines += ["", "warnings:"] + [f"  - {w}" for w in report["warnings"]]
    return "\n".join(lines)


# -- margins ----------------------------------------------------------------------------------------


def _margin_header(width: int = 9) -> str:
    """The table's header, its first column ``width`` wide (the longest law[channel] name)."""
    return (
        f"{'law':<{width + 2}}stable  req  GM (linear, dB)    GM low   PM (deg) at rad/s   DM s (samples)      "
        "disk alpha  gain range        phase"
    )


def _row_names(e: dict[str, Any], law: str, inputs: list[str] | None) -> list[str]:
    """The first column of a law's rows: the law, or law[channel name] per channel for m > 1."""
    chans = e.get("channels") or [e]
    if len(chans) == 1:
        return [law]
    return [f"{law}[{c.get('name') or (inputs[i] if inputs and i < len(inputs) else i)}]" for i, c in enumerate(chans)]


def _name_width(laws: dict[str, Any], inputs: list[str] | None) -> int:
    return max([9] + [len(n) for law, e in laws.items() for n in _row_names(e, law, inputs)])


def _req_mark(c: dict[str, Any]) -> str:
    """✓ / ✗ / ? of a requirement verdict, or blank without one."""
    r = c.get("requirements")
    return mark(r["pass"]) if r else " "


def _requirement_lines(report: dict[str, Any]) -> list[str]:
    """The requirement row judged, and each failing or unjudged margin."""
    entries = _first_requirements(report)
    if not entries:
        return []
    r = entries[0]
    extra = "".join(f", {k} >= {r[k]:g}" for k in ("delay_margin_s_min", "disk_alpha_min") if r.get(k) is not None)
    pm = f"phase >= {r['phase_margin_deg_min']:g} deg" if r["phase_margin_deg_min"] is not None else "no phase"
    lines = [
        "",
        f"req: {r['standard']} {r['cell']}: gain >= {r['gain_margin_db_min']:g} dB both ways (the lower "
        f"where one exists), {pm}{extra}; stated at the actuator, judged at this break",
    ]
    for law, e in report["laws"].items():
        rr = e.get("requirements") or {}
        if rr.get("failing"):
            lines.append(f"  {law}: ✗ fails {', '.join(rr['failing'])}")
        if rr.get("not_evaluated"):
            lines.append(f"  {law}: ? not evaluated: {', '.join(rr['not_evaluated'])}")
    return lines


def _first_requirements(report: dict[str, Any]) -> list[dict[str, Any]]:
    return [e["requirements"] for e in report.get("laws", {}).values() if e.get("requirements")]


def is_estimate(c: dict[str, Any]) -> bool:
    """Whether a channel's delay margin (its JSON) is the frequency-domain estimate of a discrete loop."""
    return "an estimate" in (c.get("delay_margin_method") or "")


def check_mark(v: dict[str, Any]) -> str:
    """The mark of a second-method check: ``FAIL``, ``est`` (passed, but only the part of an estimate named in it
    was checked: not a verification of the margin), or ``ok``."""
    return "FAIL" if not v["ok"] else ("est" if v.get("estimate") else "ok ")


def _undefined(c: dict[str, Any], key: str) -> bool:
    return bool(c.get(f"{key}_reason"))


def radius_pair(inside: float, outside: float) -> str:
    """``inside / outside``: two spectral radii to 9 decimals, or as many more (up to 15) as it takes for the two
    to differ and for neither to read as exactly 1 when it is not (a check of a margin near a boundary of the
    gain range puts both within 1e-10 of 1)."""
    one = lambda text: float(text) == 1.0  # noqa: E731
    for d in range(9, 16):
        a, b = f"{inside:.{d}f}", f"{outside:.{d}f}"
        if a != b and (inside == 1.0 or not one(a)) and (outside == 1.0 or not one(b)):
            break
    return f"{a} / {b}"


def _margin_rows(e: dict[str, Any], law: str, inputs: list[str] | None = None, width: int = 9) -> list[str]:
    lines = []
    if not e.get("realisable"):
        return [f"  {law:<{width}} ?       not realisable: {e['evidence']}"]
    chans = e.get("channels") or [e]
    names = _row_names(e, law, inputs)
    for name, c in zip(names, chans):
        req = _req_mark(c)
        if not c["internally_stable"]:
            lines.append(
                f"  {name:<{width}} ✗       {req:<4} (spectral radius {c['closed_loop_spectral_radius']:.6g}): "
                "no margins"
            )
            continue
        gm = c["gain_margin"]
        gm_txt = f"{gm:.4g} ({c['gain_margin_db']:.3g} dB)" if gm else "inf"
        if _undefined(c, "phase_margin"):
            pm_txt = "n/d"
        else:
            pm_txt = (
                f"{c['phase_margin_deg']:.4g} at {c['crossover_rad_s']:.4g}"
                if c["phase_margin_deg"] is not None
                else "inf"
            )
        dm = c["delay_margin_s"]
        approx = "≈" if is_estimate(c) else ""
        dm_txt = f"{approx}{dm:.4g} ({c['delay_margin_samples']:.4g})" if dm is not None else "inf"
        if _undefined(c, "disk_margin"):
            disk_txt = f"{'n/d':<11} n/d"
        else:
            d = c["disk_margin"] or {}
            gr = d.get("gain_range") or [None, None]
            disk_txt = (
                f"{number(d.get('alpha')):<11} {'[' + number(gr[0], '.3g') + ', ' + number(gr[1], '.3g') + ']':<17} "
                f"{number(d.get('phase_deg'), '.3g')}"
            )
        lines.append(
            f"  {name:<{width}} ✓       {req:<4} {gm_txt:<18} {number(c['gain_margin_lower']):<8} {pm_txt:<19} "
            f"{dm_txt:<19} {disk_txt}"
        )
    if e.get("channels") and len(e["channels"]) > 1:
        if e.get("requirements"):
            lines.append(f"  {law:<{width}} all channels: requirements {mark(e['requirements']['pass'])}")
        worst = e.get("worst_channel") or {}
        if worst and e.get("internally_stable"):
            parts = []
            short = [n[len(law) + 1 : -1] for n in names]  # the channel's name inside law[...]
            for key, what, fmt in (
                ("gain_margin", "GM", lambda v: f"{v:.4g} ({e['gain_margin_db']:.3g} dB)"),
                ("phase_margin_deg", "PM", lambda v: f"{v:.4g} deg"),
                ("delay_margin_s", "DM", lambda v: f"{v:.4g} s"),
            ):
                if key in worst:
                    value = e.get(key)
                    parts.append(f"{what} {fmt(value) if value is not None else 'inf'} at {short[worst[key]]}")
            lines.append(f"  {law:<{width}} worst channel: {', '.join(parts)}")
    if e.get("channels") and e.get("disk_margin"):
        d = e["disk_margin"]
        lines.append(
            f"  {law:<{width}} multi-loop disk margin alpha {number(d['alpha'])}, gain range "
            f"[{number(d['gain_range'][0], '.3g')}, {number(d['gain_range'][1], '.3g')}], phase "
            f"{number(d['phase_deg'], '.3g')} deg"
        )
    for v in e.get("verification", []) or []:
        inside, outside = v.get("spectral_radius_inside"), v.get("spectral_radius_outside")
        nums = f": spectral radius {radius_pair(inside, outside)}" if inside is not None and outside is not None else ""
        where = f"{names[v['channel']]}: " if v.get("channel") is not None and v["channel"] < len(names) else ""
        lines.append(f"      {check_mark(v)} {where}{v['what']}{nums}")
    if e.get("evidence"):
        lines.append(f"      {e['evidence']}")
    for i, c in enumerate(chans if len(chans) > 1 else []):
        if c.get("evidence"):
            lines.append(f"      {names[i]}: {c['evidence']}")
    return lines


def _where(report: dict[str, Any]) -> str:
    where = report.get("loop_break_where", "the adaptive signal u_a (baseline loop closed)")
    return f"margins at {where}, {report.get('baseline', 'continuous')} baseline"


def format_margins(report: dict[str, Any]) -> str:
    """The table ``l1sym margins`` prints (one block per table node when scheduled); ``req`` is the verdict of
    the config's requirements (✓ pass, ✗ fail, ? a required margin not defined at this break)."""
    if "schedule" in report:
        sch = report["schedule"]
        lines = [
            f"{report['name']}: {_where(report)}, of the design frozen at each table node "
            f"(Ts = {report['Ts']:g} {_time_unit(report)})"
        ]
        inputs = (report.get("names") or {}).get("inputs")
        width = max([_name_width(pt["laws"], inputs) for pt in sch["points"]] or [9])
        for pt in sch["points"]:
            lines += ["", f"{sch['variable']} = {pt['p']:.6g}", _margin_header(width)]
            for law, e in pt["laws"].items():
                lines += _margin_rows(e, law, inputs, width)
        if sch["points"]:
            lines += _requirement_lines({"laws": {}, **sch["points"][0]})[:2]
        return "\n".join(lines)
    inputs = (report.get("names") or {}).get("inputs")
    width = _name_width(report["laws"], inputs)
    lines = [
        f"{report['name']}: {_where(report)} (Ts = {report['Ts']:g} {_time_unit(report)})",
        _analysis_line(report),
        *_jump_lines(report),
        "",
        _margin_header(width),
    ]
    for law, e in report["laws"].items():
        lines += _margin_rows(e, law, inputs, width)
    lines += _requirement_lines(report)
    if any(_undefined(c, "phase_margin") for e in report["laws"].values() for c in (e.get("channels") or [e])):
        lines.append(
            "n/d: not defined at a continuous point of a sampled-data loop (no frequency response there; "
            "see the JSON's phase_margin_reason)"
        )
    return "\n".join(lines)


# -- simulate and sweep -----------------------------------------------------------------------------


def format_simulation(
    name: str,
    law: str,
    result,
    metrics: dict[str, Any],
    t0: float,
    wall: float,
    names: dict[str, Any] | None = None,
    bounds: dict[str, Any] | None = None,
) -> str:
    """The summary ``l1sym simulate`` prints (``names``: the ``names`` and ``units`` record of the plant,
    :func:`l1sym.design.record.plant_record`)."""
    info = result.info
    tu = names["units"]["t"] if names else "s"
    lines = [
        f"{name}: law {law}, Ts = {result.Ts:g} {tu}, {info['samples']} samples "
        f"({info['integrator']}, {info['backend']}"
        + (f", compile cache {info['compile_cache']}" if info.get("compile_cache") else "")
        + (f", the generated C in the loop ({info['controller_real']})" if info.get("controller") == "c" else "")
        + f", {wall:.3g} s)"
    ]
    if info.get("controller_faults"):
        lines.append(
            f"  the C step reported a fault at {info['controller_faults']} samples (first at t = "
            f"{info['first_fault_s']:.6g} {tu}): its state held and u_a = 0 there (docs/c_api.rst, Faults)"
        )
    if result.diverged:
        lines.append(
            f"  DIVERGED at t = {result.diverged_at_s:.6g} {tu}: a state left |x| <= 1e6 (or stopped being "
            "finite); the metrics below cover the run before it"
        )
    outputs = names["names"]["outputs"] if names else [f"y[{j}]" for j in range(len(metrics["channels"]))]
    units = names["units"]["outputs"] if names else [None] * len(outputs)
    for j, c in enumerate(metrics["channels"]):
        unit = f" {units[j]}" if units[j] else ""
        line = f"  {outputs[j]}: final tracking error {number(c['final_error'], unit=unit, none='n/a')}"
        if "overshoot_pct" in c:
            line += (
                f", overshoot {number(c['overshoot_pct'], unit=' %', none='n/a')}, settling (2 %) "
                f"{number(c['settling_time_s'], unit=f' {tu}', none='n/a')} after t0 = {t0:g} {tu}"
            )
        if "lag_s" in c:
            line += f", {ramp_text(c['lag_s'], tu)}"
        lines.append(line)
    ua, sh = metrics.get("u_a_final"), metrics.get("sigma_hat_final")
    if ua is not None:
        lines.append(f"  u_a final {_vector(ua)}, sigma_hat final {_vector(sh)}")
    if metrics.get("peak_deviation") is not None:
        lines.append(f"  peak |y - y_M| {number(metrics['peak_deviation'])} (y_M the desired response, Eq. 2)")
    lines += _bound_lines(metrics, bounds)
    noise = metrics.get("noise")
    if noise is not None:
        if noise["u_a_rms"] is None:
            lines.append(f"  sensor noise: RMS of u_a and of the command rate {noise['note']}")
        else:
            lines.append(
                f"  sensor noise (this run minus the run without it): RMS u_a {_vector(noise['u_a_rms'])}, "
                f"RMS command rate {_vector(noise['u_rate_rms'])} /{tu}"
            )
    return "\n".join(lines)


def _bound_lines(metrics: dict[str, Any], bounds: dict[str, Any] | None) -> list[str]:
    """The run against its L1 reference system and the theorem's bound (when ``simulate`` computed them)."""
    if bounds is None:
        return []
    dx = metrics.get("x_ref_deviation")
    if not bounds.get("applies"):
        head = f"  max |x_ref - x| {number(dx)}; " if dx is not None else "  "
        return [
            head + "no guaranteed bound: " + shorten("; ".join(bounds.get("reasons") or ["outside the class"]), 300)
        ]
    line = f"  max |x_ref - x| {number(dx)} <= gamma_x {number(bounds['gamma_x'])}"
    if metrics.get("bound_ratio") is not None:
        line += f" (ratio {number(metrics['bound_ratio'], '.3g')})"
    gu = bounds.get("gamma_u")
    line += f"; max |u_ref - u| {number(metrics.get('u_ref_deviation'))}" + (
        f" <= gamma_u {number(gu)}" if gu is not None else " (no finite input bound at this filter order)"
    )
    return [line]


def ramp_text(lag_s, tu: str = "s") -> str:
    """A ramp's steady error as time (``lag_s``: mean r - y over the run's last 10 % / the ramp's slope), named for
    what it is: a lag when y trails r, y running ahead when negative (a steady offset, such as an uncancelled
    uncertainty's, not a lag)."""
    if lag_s is None or not math.isfinite(lag_s):
        return "ramp offset / slope n/a"
    if lag_s >= 0:
        return f"ramp tracking lag {lag_s:.4g} {tu} (steady r - y / slope)"
    return f"y runs {-lag_s:.4g} {tu} ahead of the ramp (steady offset r - y / slope, not a lag)"


def _vector(v) -> str:
    return "[" + " ".join(number(x, ".5g", none="n/a") for x in v) + "]"


def format_sweep(name: str, result) -> str:
    """The summary ``l1sym sweep`` prints: per grid point and law, percentiles and worst cases."""
    info = result.info
    if info.get("samples_per_run"):
        samples = f"{info['samples_per_run']} samples"
    else:  # the grid changes Ts: the counts per grid point, as they ran
        counts = [p["samples_per_run"] for p in info.get("points", [])]
        samples = f"{', '.join(str(c) for c in counts)} samples (the grid points in order)" if counts else "samples"
    lines = [
        f"{name}: {info['runs']} runs of {samples}"
        + f", {info['executor']}"
        + (f" x {info['workers']}" if info["workers"] else "")
        + (f", the generated C in the loop ({info['controller_real']})" if info.get("controller") == "c" else "")
        + f", {info['wall_s']:.3g} s ({number(info['runs_per_s'])} runs/s)"
    ]
    if info.get("drawn"):  # a key of several entries: one draw shared by all, or one per entry
        lines.append("  drawn: " + "; ".join(f"{key} {how}" for key, how in info["drawn"].items()))
    if info.get("executor_note"):
        lines.append(f"  {info['executor_note']}")
    for row in result.summary:
        design = ", ".join(f"{k.split('.', 1)[1]} = {v:g}" for k, v in row.items() if k.startswith("design."))
        pe, fe, ua = row["peak_deviation"], row["final_error"], row["max_u_a"]
        stats = (
            (
                f"peak |y-y_M| p50 {pe['p50']:.4g} p99 {pe['p99']:.4g} worst {pe['worst']:.4g}; final |r-y| worst "
                f"{fe['worst']:.4g}; max |u_a| worst {ua['worst']:.4g}"
            )
            if pe
            else "every run diverged"
        )
        unstable = row.get("unstable")
        verdict = (
            f"{unstable} unstable (spectral radius {radius_text(row['spectral_radius_max'])} at most)"
            if unstable is not None
            else "stability not judged (loop not LTI)"
        )
        lines.append(
            f"  {row['law']:<9} {design + ': ' if design else ''}{row['runs']} runs, {verdict}, {row['diverged']} "
            f"diverged; {stats}"
        )
    return "\n".join(lines)


# -- tune -------------------------------------------------------------------------------------------------------


def _point_text(point: dict[str, Any]) -> str:
    return ", ".join(f"{k} = {v:.6g}" for k, v in point.items())


def format_tune(result) -> str:
    """The summary ``l1sym tune`` prints: per law whether the requirements are met, the optimum, the metrics against
    the requirements, how the local stage ran and why, the active and binding constraints."""
    spec = result.spec
    word = "minimise" if spec.sense == "min" else "maximise"
    reqs = "subject to " + "; ".join(r.text() for r in spec.requirements) if spec.requirements else "(no requirement)"
    lines = [
        f"{result.name}: tune {', '.join(v.label for v in spec.variables)} to {word} {spec.objective} "
        f"{reqs} (margins at the {spec.loop_break} break)",
        f"  {result.info['evaluations']} evaluations in {result.info['wall_s']:.3g} s "
        f"(global stage: {spec.points} points per law)",
    ]
    for law, r in result.laws.items():
        e = r.best
        lines.append("")
        verdict = "requirements met" if r.met else f"REQUIREMENTS NOT MET (binding: {r.binding})"
        lines.append(f"  {law}: {verdict}")
        lines.append(f"    {'optimum' if r.met else 'best point found'}: {_point_text(e.point)}")
        ends = r.range_ends(spec)
        if ends:
            where = ", ".join(f"{k} at the {'lower' if end == 'lo' else 'upper'} end" for k, end in ends.items())
            lines.append(f"    {where} of its [vary] range: the range, not a requirement, stopped the search there")
        if e.error:
            lines.append(f"    no loop there: {e.error}")
        for k in spec.metrics:
            v = e.values.get(k)
            req = next((q for q in spec.requirements if q.metric == k), None)
            mark_ = ""
            if req is not None:
                mark_ = (
                    "  ✓ " + req.text()
                    if req.violation(v if v is not None else float("nan")) == 0
                    else "  ✗ " + req.text()
                )
            if req is not None and req.holds is not None:
                shown = "holds" if v == 1.0 else ("fails" if v == 0.0 else "undefined")
            elif v is not None and np.isnan(v):
                shown = "undefined (no loop)" if e.error else "undefined (the loop is not internally stable)"
            elif v is None:
                shown = "not evaluated"
            elif np.isinf(v):
                shown = "diverged (no peak)" if k == "peak_error" else "unbounded"
            else:
                shown = number(v, ".6g")
            lines.append(f"    {k:<18} {shown}{mark_}{'  (objective)' if k == spec.objective else ''}")
        given = result.given.get(law)
        if given is not None and given.error is None:
            gv = given.values.get(spec.objective)
            gtext = (
                number(gv, ".6g")
                if gv is not None and np.isfinite(gv)
                else ("diverged" if gv == np.inf else "undefined")
            )
            lines.append(f"    the config as given: {spec.objective} = {gtext} at {_point_text(given.point)}")
        lines.append(f"    local stage: {r.method} ({shorten(r.method_why, 600)}); {r.status}")
        if r.met:
            lines.append(f"    active constraints: {', '.join(r.active) or 'none'}; binding: {r.binding or 'none'}")
    if result.chosen:
        lines += [
            "",
            f"tuned config: law {result.chosen} at its {'optimum' if result.laws[result.chosen].met else 'best point'}",
        ]
    return "\n".join(lines)
