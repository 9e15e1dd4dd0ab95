"""Margins of sampled-data loops: closed forms, second methods, and the awkward cases (l1sym.analysis.margins)."""

import dataclasses
import json
import math
import warnings

import control as ct
import numpy as np
import pytest

from l1sym.analysis.allmargin import Loop, siso_margins
from l1sym.analysis.linearize import linearize_config
from l1sym.analysis.margins import channel_loop, loop_margins, margins_config
from l1sym.cli import main
from l1sym.config import config_from_dict

TS = 0.01


def first_order(g=0.3, a=0.9, delay=0):
    """L(z) = g z^-delay / (z - a), as a state-space loop (delay as a shift register at the input)."""
    n = 1 + delay
    A = np.zeros((n, n))
    A[0, 0] = a
    B = np.zeros((n, 1))
    C = np.zeros((1, n))
    C[0, 0] = g
    if delay:
        A[0, n - 1] = 1.0  # x0+ = a x0 + u_{k-d}
        B[1, 0] = 1.0
        for i in range(1, delay):
            A[i + 1, i] = 1.0
    else:
        B[0, 0] = 1.0
    return Loop(A, B, C, np.zeros((1, 1)), TS)


def test_first_order_loop_closed_form_with_its_phase_crossover_at_nyquist():
    g, a = 0.3, 0.9
    m = siso_margins(first_order(g, a))
    # closed-loop pole a - k g reaches -1 at k = (1 + a) / g; L(-1) = g / (-1 - a) is real: the phase
    # crossover sits exactly at omega = pi / Ts
    assert m.gain_margin == pytest.approx((1 + a) / g, rel=1e-12)
    assert m.phase_crossover_rad_s == (pytest.approx(math.pi / TS, rel=1e-14),)
    # gain crossover: |e^{j th} - a| = g  ->  cos th = (1 + a^2 - g^2) / (2 a)
    th = math.acos((1 + a * a - g * g) / (2 * a))
    pm = 180.0 - math.degrees(np.angle(np.exp(1j * th) - a))
    assert m.crossover_rad_s == pytest.approx(th / TS, rel=1e-10)
    assert m.phase_margin_deg == pytest.approx(pm, rel=1e-10)
    assert m.delay_margin_s == pytest.approx(math.radians(pm) / (th / TS), rel=1e-10)
    assert m.gain_margin_lower == 0.0


def test_second_order_loop_closed_form():
    # L = K / ((z - a)(z - b)): characteristic z^2 - (a + b) z + ab + k K; the pair reaches the circle at
    # ab + k K = 1, so GM = (1 - ab) / K (z = +-1 stay outside the boundary for K > 0)
    a, b, K = 0.9, 0.5, 0.06  # L(1) = 1.2: one gain crossover
    A = np.array([[a, 1.0], [0.0, b]])
    loop = Loop(A, np.array([[0.0], [1.0]]), np.array([[K, 0.0]]), np.zeros((1, 1)), TS)
    m = siso_margins(loop)
    assert m.gain_margin == pytest.approx((1 - a * b) / K, rel=1e-10)
    assert all(v["ok"] for v in verify_margins_siso(loop, m))


def verify_margins_siso(loop, m, rel=0.01):
    """The eigenvalue and rotation cross-checks of verify_margins, for a bare engine Loop."""
    out = []
    if m.gain_margin:
        out.append({"ok": loop.stable(m.gain_margin * (1 - rel)) and not loop.stable(m.gain_margin * (1 + rel))})
    pm = math.radians(m.phase_margin_deg)
    out.append({"ok": loop.stable(np.exp(-1j * pm * (1 - rel))) and not loop.stable(np.exp(-1j * pm * (1 + rel)))})
    return out


@pytest.mark.parametrize("d", [1, 3, 5])
def test_pure_delay_takes_whole_samples_off_the_delay_margin(d):
    base = siso_margins(first_order())
    delayed = siso_margins(first_order(delay=d))
    assert delayed.crossover_rad_s == pytest.approx(base.crossover_rad_s, rel=1e-10)
    assert delayed.delay_margin_s == pytest.approx(base.delay_margin_s - d * TS, rel=1e-9)
    # and the eigenvalues agree: one more whole sample of delay than the margin allows is unstable
    extra = math.floor(delayed.delay_margin_s / TS)
    assert first_order(delay=d + extra).stable() and not first_order(delay=d + extra + 1).stable()


@pytest.mark.slow
@pytest.mark.parametrize("L_p", [0.0, -50.0])
@pytest.mark.parametrize("law", ["original", "dcgain"])
def test_seed_margins_pass_their_second_methods(seed, law, L_p):
    cfg = seed.replace(controller={"L_p": L_p * np.eye(2)})
    rep = margins_config(cfg, (law,), verify=True).laws[law]
    assert rep.internally_stable is True
    assert len(rep.verification) >= 4
    failed = [v.what for v in rep.verification if not v.ok]
    assert not failed


@pytest.mark.slow
def test_seed_gain_margin_by_a_brute_force_gain_scan(seed):
    """Second method, independent of the candidate search: the first k > 1 with spectral radius >= 1."""
    cfg = seed.replace(controller={"L_p": -50.0 * np.eye(2)})
    loops = linearize_config(cfg, "original")
    gm = loop_margins(loops).gain_margin
    loop = channel_loop(loops, 0)
    ks = np.geomspace(1.0, 200.0, 2000)
    first = next(k for k in ks if not loop.stable(k))
    assert first == pytest.approx(gm, rel=0.005)
    # python-control 0.10.2's stability_margins reports ~2.5 here; the loop is stable far beyond that
    assert loop.stable(10.0)


@pytest.mark.slow
def test_disk_margin_agrees_with_python_control_on_a_dense_grid(seed):
    loops = linearize_config(seed, "dcgain")
    m = loop_margins(loops)
    omega = np.concatenate([np.linspace(1e-3, math.pi / 1e-3, 200_001), [math.pi / 1e-3]])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        alpha, _, _ = ct.disk_margins(loops.loop_at_input(), omega, skew=0.0)
    assert m.disk_margin.alpha == pytest.approx(float(alpha), rel=1e-6)
    # balanced disk: gain range [(2 - a)/(2 + a), (2 + a)/(2 - a)], phase 2 atan(a / 2)
    a = m.disk_margin.alpha
    np.testing.assert_allclose(m.disk_margin.gain_range, [(2 - a) / (2 + a), (2 + a) / (2 - a)], rtol=1e-12)
    assert m.disk_margin.phase_deg == pytest.approx(math.degrees(2 * math.atan(a / 2)), rel=1e-12)


def test_unstable_nominal_loop_gives_null_margins():
    nmp = {
        "name": "nmp",
        "plant": {"A_m": [[0.0, 1.0], [-2.0, -3.0]], "B_1": [[0.0], [1.0]], "C": [[4.0, -2.0]]},
        "controller": {"omega_matched": 20.0, "omega_unmatched": 20.0},
    }
    rep = json.loads(json.dumps(margins_config(config_from_dict(nmp), ("original", "dcgain")).to_dict()))
    orig, dc = rep["laws"]["original"], rep["laws"]["dcgain"]
    assert orig["internally_stable"] is False
    for key in (
        "gain_margin",
        "gain_margin_db",
        "phase_margin_deg",
        "crossover_rad_s",
        "delay_margin_s",
        "disk_margin",
    ):
        assert orig[key] is None
    assert dc["internally_stable"] is True and dc["gain_margin"] > 1 and dc["phase_margin_deg"] > 0


def diagonal_twin(seed):
    """Two decoupled copies of the seed plant: a 4-state, 2-input case."""
    A = np.kron(np.eye(2), np.array([[-10.0, -50.0], [1.0, 0.0]]))
    B1 = np.kron(np.eye(2), np.array([[2000.0], [0.0]]))
    B2 = np.kron(np.eye(2), np.array([[0.0], [1.0]]))
    C = np.kron(np.eye(2), np.array([[0.0, 1.0]]))
    return config_from_dict(
        {"name": "twin", "plant": {"A_m": A.tolist(), "B_1": B1.tolist(), "B_2": B2.tolist(), "C": C.tolist()}}
    )


@pytest.mark.slow
def test_mimo_loop_at_a_time_of_a_diagonal_plant_equals_siso(seed):
    siso = margins_config(seed, ("dcgain",)).laws["dcgain"]
    mimo = margins_config(diagonal_twin(seed), ("dcgain",)).laws["dcgain"]
    assert len(mimo.channels) == 2
    for ch in mimo.channels:
        for key in ("gain_margin", "phase_margin_deg", "crossover_rad_s", "delay_margin_s"):
            assert getattr(ch, key) == pytest.approx(getattr(siso, key), rel=1e-8)
        assert ch.disk_margin.alpha == pytest.approx(siso.disk_margin.alpha, rel=1e-8)
    # for a diagonal S, sigma_max(S - I/2) = max_i |S_i - 1/2|: the multi-loop disk margin is the SISO one
    assert mimo.disk_margin.alpha == pytest.approx(siso.disk_margin.alpha, rel=1e-6)


@pytest.mark.slow
def test_cli_margins_json_follows_the_spec(tmp_path, capsys):
    out, png = tmp_path / "m.json", tmp_path / "m.png"
    assert main(["margins", "--laws", "original,dcgain", "--json", str(out), "--plot", str(png), "--verify"]) == 0
    rep = json.loads(out.read_text())
    dc = rep["laws"]["dcgain"]
    for key in (
        "gain_margin",
        "gain_margin_db",
        "phase_margin_deg",
        "crossover_rad_s",
        "delay_margin_s",
        "closed_loop_spectral_radius",
        "internally_stable",
    ):
        assert key in dc
    assert set(dc["disk_margin"]) >= {"alpha", "gain_range", "phase_deg"}
    assert dc["gain_margin_db"] == pytest.approx(20 * math.log10(dc["gain_margin"]), rel=1e-12)
    assert png.stat().st_size > 10_000
    text = capsys.readouterr().out
    assert "FAIL" not in text and text.count("ok ") >= 8


def test_an_estimated_delay_margin_is_not_printed_as_verified(seed):
    """At the output break the delay margin is PM / omega of a discrete loop, an estimate (the fraction of a sample
    acts on the sampled plant the loop does not describe): its table entry is marked ≈ and its check line says
    est, not ok.  At the adaptive break the margin is exact (the loop rebuilt for each trial delay) and checked on
    the closed loop with that delay: ok, no mark."""
    from l1sym.io.text import format_margins

    out = margins_config(seed, ("dcgain",), verify=True, loop_break="output").to_dict()
    e = out["laws"]["dcgain"]
    dm_check = next(v for v in e["verification"] if v["what"].startswith("delay margin"))
    assert dm_check["estimate"] is True and dm_check["ok"] is True
    text = format_margins(out)
    (row,) = [ln for ln in text.splitlines() if ln.startswith("  dcgain ")]
    assert f"≈{e['delay_margin_s']:.4g} (" in row, text
    (line,) = [ln for ln in text.splitlines() if "delay margin" in ln and "samples" in ln and "spectral" in ln]
    assert line.lstrip().startswith("est ") and not line.lstrip().startswith("ok"), line
    exact = format_margins(margins_config(seed, ("dcgain",), verify=True).to_dict())
    assert "≈" not in exact and not any(ln.lstrip().startswith("est ") for ln in exact.splitlines())
    assert sum(ln.lstrip().startswith("ok ") and "delay margin" in ln for ln in exact.splitlines()) >= 1


def test_an_estimated_delay_margin_of_a_config_points_at_what_l1sym_can_do(seed):
    """The engine's note for a discrete L given alone tells the Python caller to give delay_loop; a config's
    loop at the output break (or with exact_delay=False) is l1sym's own, which no caller can give a delay_loop
    to: its note says where the exact margin is (the plant-input break) instead, and the delay there is exact."""
    out = margins_config(seed, ("dcgain",), loop_break="output").laws["dcgain"]
    assert "delay_loop" not in out.evidence and "the adaptive break's delay margin is exact" in out.evidence
    quick = margins_config(seed, ("dcgain",), exact_delay=False).laws["dcgain"]
    assert "delay_loop" not in quick.evidence and "exact_delay=False" in quick.evidence
    exact = margins_config(seed, ("dcgain",)).laws["dcgain"]
    assert "estimate" not in exact.evidence and exact.delay_margin_method.startswith("exact")


def test_verification_catches_a_wrong_margin(seed):
    """The second methods are not rubber stamps: a gain margin 30 % too high, a phase margin and a
    delay margin 20 % too high all fail their checks."""
    from l1sym.analysis.margins import verify_margins

    loops = linearize_config(seed, "dcgain")
    good = loop_margins(loops)
    bad = dataclasses.replace(
        good,
        gain_margin=good.gain_margin * 1.3,
        phase_margin_deg=good.phase_margin_deg * 1.2,
        delay_margin_s=good.delay_margin_s * 1.2,
        disk_margin=None,
        gain_margin_lower=None,
    )
    checks = verify_margins(loops, bad)
    assert len(checks) == 4 and not any(v.ok for v in checks)


# -- multi-input margins: summaries, text, plots ----------------------------------------------------------------------
@pytest.fixture(scope="module")
def two_input():
    """A 2-input design with long channel names (the README's), its margins verified, and its loops."""
    from l1sym import Design

    G = ct.ss(
        [[0.0, 1.0, 0.0, 0.0], [0.0, -0.5, 0.2, 0.0], [0.0, 0.0, 0.0, 1.0], [0.0, 0.1, 0.0, -1.0]],
        [[0.0, 0.0], [2.0, 0.0], [0.0, 0.0], [0.3, 1.0]],
        [[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]],
        0.0,
        inputs=["elevator_with_a_long_name", "throttle"],
        outputs=["pitch", "speed"],
    )
    d = Design.from_statespace(G, baseline_poles=[-2.0, -3.0, -2.5, -3.5], Ts=2e-3, law="dcgain")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rep = d.margins(["dcgain", "matched"], verify=True)
        loops = {law: linearize_config(d.config, law) for law in ("dcgain", "matched")}
    return d, rep, loops


@pytest.mark.xdist_group("margins-two_input")
def test_a_multi_input_law_keeps_its_worst_channel_margins(two_input):
    """docs/json.rst: laws.<law> has gain_margin, phase_margin_deg, delay_margin_s and disk_margin for m > 1 too --
    the worst channel's (smallest GM, smallest |PM|, smallest DM; the disk margin is the multi-loop one, which no
    channel's loop-at-a-time disk margin can be below) with worst_channel naming it."""
    _, rep, _ = two_input
    e = rep.laws["dcgain"]
    gms = [c.gain_margin for c in e.channels]
    pms = [abs(c.phase_margin_deg) for c in e.channels]
    dms = [c.delay_margin_s for c in e.channels]
    assert e.gain_margin == min(gms) and e.worst_channel["gain_margin"] == int(np.argmin(gms))
    assert abs(e.phase_margin_deg) == min(pms) and e.worst_channel["phase_margin_deg"] == int(np.argmin(pms))
    assert e.delay_margin_s == min(dms) and e.worst_channel["delay_margin_s"] == int(np.argmin(dms))
    assert e.gain_margin_db == pytest.approx(20 * math.log10(e.gain_margin), rel=1e-12)
    assert e.disk_margin.alpha <= min(c.disk_margin.alpha for c in e.channels) * (1 + 1e-9)
    assert [c.name for c in e.channels] == ["elevator_with_a_long_name", "throttle"]
    doc = rep.to_dict()["laws"]["dcgain"]
    for key in ("gain_margin", "phase_margin_deg", "delay_margin_s", "disk_margin", "worst_channel", "channels"):
        assert doc[key] is not None, key
    assert doc["channels"][1]["name"] == "throttle"


@pytest.mark.xdist_group("margins-two_input")
def test_the_multi_input_table_is_aligned_and_names_the_channel_of_each_check(two_input):
    from l1sym.io.text import format_margins

    _, rep, _ = two_input
    text = format_margins(rep.to_dict())
    lines = text.splitlines()
    header = next(ln for ln in lines if ln.startswith("law "))
    rows = [ln for ln in lines if " ✓ " in ln or " ✗ " in ln]
    assert len(rows) == 4  # two laws, two channels
    col = header.index("stable") + 1
    assert all(row.index("✓") == col for row in rows), text  # the mark under "stable" for every name length
    gm_col = header.index("GM (linear") + 1
    assert all(row[gm_col - 1] == " " and row[gm_col].isdigit() for row in rows), text
    checks = [ln for ln in lines if ln.lstrip().startswith(("ok ", "est ", "FAIL"))]
    per_channel = [ln for ln in checks if "multi-loop" not in ln]
    assert per_channel and all("[elevator_with_a_long_name]:" in ln or "[throttle]:" in ln for ln in per_channel)
    assert "worst channel:" in text


@pytest.mark.xdist_group("margins-two_input")
def test_the_multi_input_plot_draws_every_channel_with_its_own_margins(two_input, tmp_path, monkeypatch):
    """Every channel drawn and labelled; each legend line is that channel's margins (never "GM ∞" where the table
    has a finite value); the singular values of the whole loop; the Nyquist panel without shading and without a
    legend on it; channels=[1] draws that channel only."""
    from l1sym.io import plots

    _, rep, loops = two_input
    doc = rep.to_dict()["laws"]
    figs = []
    monkeypatch.setattr(plots, "save_figure", lambda fig, path, **kw: figs.append(fig) or path)
    plots.plot_loops(loops, doc, tmp_path / "m.png")
    fig = figs[-1]
    ax_mag, _, ax_ny, ax_sv, ax_leg = fig.axes[:5]
    names = [str(ln.get_label()) for ln in ax_ny.get_lines()]
    for law in loops:
        for c in doc[law]["channels"]:
            assert any(n.startswith(f"{law} [{c['name']}]") for n in names), (law, c["name"], names)
    texts = [t.get_text() for leg in ax_leg.findobj(lambda a: hasattr(a, "get_texts")) for t in leg.get_texts()]
    for law in loops:
        for c in doc[law]["channels"]:
            assert any(f"GM {c['gain_margin']:.3g} ({c['gain_margin_db']:.3g} dB)" in t for t in texts)
    assert not any("GM ∞" in t for t in texts)
    curves = [ln for ln in ax_ny.get_lines() if str(ln.get_label()).startswith(tuple(f"{law} [" for law in loops))]
    assert len(curves) == 4 and len({ln.get_color() for ln in curves}) == 4  # told apart when one is on another
    assert len(ax_sv.get_lines()) >= 2 * len(loops) and "singular values" in ax_sv.get_ylabel()
    assert not ax_ny.patches and ax_ny.get_legend() is None
    (inset,) = ax_ny.child_axes  # near the origin: the disks' near edges, where the curves meet them
    for law in loops:
        c, r = plots.disk_in_nyquist(doc[law]["disk_margin"]["alpha"])
        edge = c.real + r
        assert inset.get_xlim()[0] < edge < 0
        assert any(np.isclose(np.max(ln.get_xdata()), edge, rtol=1e-6) for ln in inset.get_lines()), law
    plots.plot_loops(loops, doc, tmp_path / "m1.png", channels=[1])
    ny = figs[-1].axes[2]
    labels = [str(ln.get_label()) for ln in ny.get_lines()]
    assert any("[throttle]" in n for n in labels) and not any("[elevator_with_a_long_name]" in n for n in labels)


@pytest.mark.xdist_group("margins-two_input")
def test_the_multi_input_plot_tells_every_singular_value_apart_and_keeps_the_inset_labels_clear(
    two_input, tmp_path, monkeypatch
):
    """Each singular-value curve has its own (colour, dash, marker) in the plot and so in its legend entry: a law
    whose curves lie on another law's are all dashed, and were drawn alike (dcgain's sigma1 and sigma2 could be
    told apart only by which is higher).  The Nyquist inset's tick labels sit inside the Nyquist panel (they ran
    into the panel's own y tick labels: "-0.50.025")."""
    from l1sym.io import plots

    _, rep, loops = two_input
    doc = rep.to_dict()["laws"]
    figs = []
    monkeypatch.setattr(plots, "save_figure", lambda fig, path, **kw: figs.append(fig) or path)
    # the same loop under a second name: every curve of "again" lies on one of "dcgain"
    plots.plot_loops(
        {"dcgain": loops["dcgain"], "again": loops["dcgain"]}, {**doc, "again": doc["dcgain"]}, tmp_path / "m.png"
    )
    fig = figs[-1]
    _, _, ax_ny, ax_sv, ax_leg = fig.axes[:5]
    sv = [ln for ln in ax_sv.get_lines() if "σ" in str(ln.get_label())]
    assert len(sv) == 4 and all("identical to dcgain: σ" in str(ln.get_label()) for ln in sv[2:]), [
        ln.get_label() for ln in sv
    ]
    styles = [(ln.get_color(), str(ln.get_linestyle()), str(ln.get_marker())) for ln in sv]
    assert len(set(styles)) == len(styles), styles
    entries = [h for leg in ax_leg.findobj(lambda a: hasattr(a, "legend_handles")) for h in leg.legend_handles]
    drawn = {str(ln.get_label()): s for ln, s in zip(sv, styles)}
    shown = {
        str(h.get_label()): (h.get_color(), str(h.get_linestyle()), str(h.get_marker()))
        for h in entries
        if "σ" in str(h.get_label())
    }
    assert shown == drawn
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    panel = ax_ny.get_window_extent(renderer)
    (inset,) = ax_ny.child_axes
    for t in inset.get_yticklabels() + inset.get_xticklabels():
        if t.get_visible() and t.get_text():
            box = t.get_window_extent(renderer)
            assert panel.x0 <= box.x0 and box.x1 <= panel.x1 and panel.y0 <= box.y0, (t.get_text(), box, panel)
    box = inset.title.get_window_extent(renderer)
    assert box.y1 <= panel.y1, (box, panel)


@pytest.mark.slow
def test_cli_margins_channel_selects_the_plotted_channel(tmp_path, capsys):
    from l1sym.cli import main

    cfg = tmp_path / "c.toml"
    cfg.write_text(
        """name = "twin"
[plant]
A_m = [[-10.0, -50.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, -10.0, -50.0], [0.0, 0.0, 1.0, 0.0]]
B_1 = [[2000.0, 0.0], [0.0, 0.0], [0.0, 2000.0], [0.0, 0.0]]
B_2 = [[0.0, 0.0], [1.0, 0.0], [0.0, 0.0], [0.0, 1.0]]
C = [[0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
"""
    )
    assert main(["margins", str(cfg), "--laws", "dcgain", "--plot", str(tmp_path / "a.png"), "--channel", "1"]) == 0
    assert (tmp_path / "a.png").stat().st_size > 10_000
    assert main(["margins", str(cfg), "--laws", "dcgain", "--plot", str(tmp_path / "b.png"), "--channel", "x"]) == 2
    assert "--channel 'x' is not a channel" in capsys.readouterr().err and not (tmp_path / "b.png").exists()
    assert main(["margins", str(cfg), "--channel", "0"]) == 2


def test_a_check_prints_its_two_spectral_radii_apart():
    """A check at a lower gain margin of 1.8e-5 had spectral radii 1 - 1.1e-10 and 1 + 1.1e-10, printed as
    "1.000000000 / 1.000000000", though one is stable and the other not: the digits grow until the two differ
    and neither reads as exactly 1."""
    from l1sym.io.text import radius_pair

    assert radius_pair(0.99999999989, 1.00000000011) == "0.9999999999 / 1.0000000001"
    assert radius_pair(0.995012479, 1.019458830) == "0.995012479 / 1.019458830"
    assert radius_pair(0.999999999999, 1.0) == "0.999999999999 / 1.000000000000"
    inside, outside = radius_pair(1 - 1e-16, 1 + 2e-16).split(" / ")  # apart from 1 by less than 15 decimals show
    assert len(inside.split(".")[1]) == 15 and len(outside.split(".")[1]) == 15


def test_margins_of_a_single_input_case_import_no_scipy_optimize():
    """The seed's margins, exact delay margins included, are computed without importing scipy.optimize (0.15-0.3 s
    of a command's start-up): the engine's Brent searches are SciPy's, transcribed
    (:mod:`l1sym.analysis.allmargin.scalar`, compared bit for bit in tests/test_allmargin.py).  A fresh process."""
    import subprocess
    import sys

    code = (
        "import sys, l1sym\n"
        "from l1sym.analysis.margins import margins_config\n"
        "e = margins_config(l1sym.default_config(), ['original', 'dcgain']).laws['dcgain']\n"
        "print(e.delay_margin_method.startswith('exact input delay'), e.delay_margin_s > 0,\n"
        "      sorted(m for m in sys.modules if m.startswith('scipy.optimize')))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["True", "True", "[]"], out.stdout
