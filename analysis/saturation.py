"""Actuator saturation: when the limits are reached, whether the loop recovers, and the margins the actuator's
dynamics cost -- the original and the dcgain law side by side.

Beyond the paper (whose command reaches the plant at once and without limit): the Section III seed case and the
lateral-directional jet transport (``analysis/cases/lateral_beta_phi.toml``) flown through first-order actuators
with position and rate limits (``[actuator]``, docs/semantics.rst *Actuators*), the predictor driven by the applied
command.  A matched disturbance pulse ``f1 = a (step(t - 1) - step(t - 4))`` (r = 0) is raised until a limit is
reached; below that the loop is linear, so the threshold is read off one run without limits and checked by two
runs with them (at 0.98 and 1.02 of it).  Then sensor noise (``[sensor]``) through each adaptive law: the RMS of
``u_a`` and of the actuator rate it causes (``simulate``'s ``metrics.noise``) against the linearised loop's
stationary RMS, the time the noise alone holds an actuator on its rate limit, the threshold with the noise, and the
path ``sigma_hat -> u_a`` that makes the original law's noise the larger.  Writes ``reports/saturation.md``,
``saturation_seed.png``, ``saturation_lateral.png`` and ``saturation_noise.png``.  Run by ``l1sym report``, or alone: ``python analysis/saturation.py``.
"""

from __future__ import annotations

import time
import warnings
from pathlib import Path

import numpy as np
import scipy.linalg

from l1sym import load_config, simulate_config
from l1sym.api import Design
from l1sym.config import default_config
from l1sym.design.build import design_from_config
from l1sym.io.files import write_text_atomic
from l1sym.io.plots import pyplot, save_figure
from l1sym.io.report import machine_line, markdown_table
from l1sym.plant.true_plant import true_plant_from_config
from l1sym.simulate import run_cache
from l1sym.simulate.closed_loop import simulate_loop
from l1sym.step.builder import controller_from_config

HERE = Path(__file__).resolve().parent
LAWS = ("original", "dcgain")
#: The disturbance pulse: on at 1 s, off at 4 s.
PULSE = (1.0, 4.0)
#: Multiples of a law's threshold flown with the limits on.
BEYOND = (2.0, 5.0)
#: Recovered: after the pulse every output stays within this fraction of its peak over the run.
RECOVERED = 0.05
DEG = np.pi / 180.0


#: The runs and designs of this study by the config's content (:func:`l1sym.simulate.run_cache.key`): the threshold's
#: runs are asked for again by the noise section, the designs by every run's command (emptied by :func:`run`).
_MEMO: dict[tuple[str, str], object] = {}


def _memo(kind: str, cfg, make):
    key = run_cache.key(cfg, None)
    if key is None:
        return make(cfg)
    if (kind, key) not in _MEMO:
        _MEMO[kind, key] = make(cfg)
    return _MEMO[kind, key]


def _simulate(cfg):
    """``simulate_config(cfg)``, once per config's content in a run of the study (a run is deterministic: the
    sensor noise is seeded)."""
    return _memo("run", cfg, simulate_config)


def _design(cfg):
    return _memo("design", cfg, design_from_config)


def cases() -> dict[str, dict]:
    """The two airframes with their actuators, disturbance channel and units.

    The seed case has no physical units: its limits are set on its own command's scale (the unit step's command
    is K_r = 0.025), the position limit at 0.05 and the rate at 0.5 /s, with a 40 rad/s actuator (5.7 times the
    seed's 7.1 rad/s modes).  The jet transport gets surface limits of +-25 deg and +-60 deg/s with a 40 rad/s
    aileron and a 20 rad/s rudder actuator (inputs in rad).
    """
    seed = default_config().replace(reference={"amplitude": 0.0}, simulation={"t_final": 10.0})
    lateral = load_config(HERE / "cases" / "lateral_beta_phi.toml").replace(
        reference={"amplitude": [0.0, 0.0]}, simulation={"t_final": 15.0}
    )
    return {
        "seed": {
            "config": seed,
            "actuator": {"model": "first-order", "omega": 40.0, "limits": [[-0.05, 0.05]], "rate_limits": 0.5},
            "channel": 0,
            "scale": 1.0,
            "unit": "",
            "outputs": ["y"],
            "inputs": ["u"],
        },
        "lateral": {
            "config": lateral,
            "actuator": {
                "model": "first-order",
                "omega": [40.0, 20.0],
                "limits": [[-25 * DEG, 25 * DEG]],
                "rate_limits": 60 * DEG,
            },
            "channel": 0,  # a rolling disturbance on the aileron channel
            "scale": 1 / DEG,
            "unit": "deg",
            "outputs": ["beta", "phi"],
            "inputs": ["aileron", "rudder"],
        },
    }


def _config(case: dict, law: str, a: float, *, limits: bool = True, actuator: bool = True):
    m = case["config"].plant.m
    f1 = ["0"] * m
    f1[case["channel"]] = f"{a!r}*(step(t-{PULSE[0]:g})-step(t-{PULSE[1]:g}))"
    act = dict(case["actuator"])
    if not limits:
        act = {"model": act["model"], "omega": act["omega"]}
    return case["config"].replace(
        controller={"law": law},
        uncertainty={"f1": f1 if m > 1 else f1[0], "f2": [0.0] * (case["config"].plant.n - m)},
        actuator=act if actuator else None,
    )


def _command(cfg, run) -> np.ndarray:
    """The command into the actuators at the samples, ``u_c = -k_x x + K_r r + u_a`` (k_x = 0 for an A_m case)."""
    d = _design(cfg).nominal
    k_x = np.zeros((d.m, d.n)) if d.k_x is None else np.asarray(d.k_x)
    return run.u_a + run.r @ np.asarray(d.K_r).T - run.x @ k_x.T


def _limit_use(cfg, run, case) -> dict[str, np.ndarray]:
    """Per sample and input: on a position limit (the applied command there) and on the rate limit (the
    actuator's rate ``omega (sat(u_c) - delta)`` at the samples)."""
    act = cfg.actuator
    m = cfg.plant.m
    lim = act.per_input("limits", m)
    lo, hi = lim[:, 0], lim[:, 1]
    R = act.per_input("rate_limits", m)
    w = act.per_input("omega", m)
    u_c = _command(cfg, run)
    span = hi - lo
    on_pos = (u_c <= lo + 1e-9 * span) | (u_c >= hi - 1e-9 * span)
    rate = w * (np.clip(u_c, lo, hi) - run.u)
    on_rate = np.abs(rate) >= R * (1 - 1e-9)
    return {
        "u_c": u_c,
        "rate": np.clip(rate, -R, R),
        "position": on_pos,
        "rate_on": on_rate,
        "lo": lo,
        "hi": hi,
        "R": R,
    }


def _threshold(case: dict, law: str) -> dict:
    """The pulse size at which a limit is first reached: from the run without limits (linear in a), checked by
    runs with them at 0.98 and 1.02 of it."""
    cfg1 = _config(case, law, 1.0, limits=False)
    run = _simulate(cfg1)
    act = cfg1.actuator
    m = cfg1.plant.m
    full = _config(case, law, 1.0)
    lim = full.actuator.per_input("limits", m)
    R = full.actuator.per_input("rate_limits", m)
    u_c = _command(cfg1, run)
    rate = act.per_input("omega", m) * (u_c - run.u)
    pos = np.min(np.minimum(lim[:, 1], -lim[:, 0]) / np.maximum(np.max(np.abs(u_c), axis=0), 1e-300))
    rat = np.min(R / np.maximum(np.max(np.abs(rate), axis=0), 1e-300))
    a = float(min(pos, rat))
    check = {}
    for k in (0.98, 1.02):
        cfg = _config(case, law, k * a)
        use = _limit_use(cfg, _simulate(cfg), case)
        check[k] = bool(np.any(use["position"]) or np.any(use["rate_on"]))
    return {"a": a, "first": "rate" if rat < pos else "position", "pos": float(pos), "rate": float(rat), "check": check}


def _recovery(run, t_off: float) -> tuple[bool, float | None]:
    """Whether every output is back within :data:`RECOVERED` of its peak after the pulse, and when it was last out."""
    if run.diverged:
        return False, None
    y = np.abs(run.y)
    peak = np.max(y, axis=0)
    out = np.any(y > RECOVERED * np.maximum(peak, 1e-300), axis=1)
    last = run.t[np.flatnonzero(out)[-1]] if np.any(out) else 0.0
    ok = bool(last < run.t[-1] - 1.0)
    return ok, (float(last - t_off) if last > t_off else 0.0) if ok else None


def _blind(cfg):
    """The same loop with a controller told nothing of the limits (its predictor driven by the unlimited u_a)."""
    dynamics = {"model": cfg.actuator.model, "omega": cfg.actuator.omega.tolist()}
    controller = controller_from_config(cfg.replace(actuator=None).replace(actuator=dynamics))  # replace merges keys
    assert controller.limits is None
    k = int(round(cfg.simulation.t_final / cfg.controller.Ts)) + 1
    return simulate_loop(controller, true_plant_from_config(cfg), np.zeros((k, cfg.plant.m)))


def _margins(case: dict, law: str) -> dict:
    out = {}
    for name, actuator in (("none", False), ("actuator", True)):
        cfg = _config(case, law, 0.0, actuator=actuator)
        e = Design.from_config(cfg).margins().to_dict()["laws"][law]
        out[name] = (e.get("gain_margin_db"), e.get("phase_margin_deg"), e.get("delay_margin_s"))
    return out


def _segments(t, mask):
    """The [start, end) times of the runs of True in ``mask``."""
    edges = np.flatnonzero(np.diff(np.r_[0, mask.astype(int), 0]))
    dt = t[1] - t[0]
    return [(t[s], t[min(e, t.size) - 1] + dt) for s, e in zip(edges[::2], edges[1::2])]


def _plot(name: str, case: dict, flown: dict, path: Path) -> None:
    plt = pyplot()
    m = case["config"].plant.m
    s, unit = case["scale"], case["unit"]
    suffix = f" [{unit}]" if unit else ""
    fig, axes = plt.subplots(
        1 + 2 * m, len(LAWS), figsize=(6.2 * len(LAWS), 2.3 * (1 + 2 * m)), sharex=True, squeeze=False
    )
    for j, law in enumerate(LAWS):
        cfg, run, use, k = flown[law]
        ax = axes[0, j]
        for i, label in enumerate(case["outputs"]):
            ax.plot(run.t, run.y[:, i] * (s if unit else 1.0), lw=1.2, label=label)
        ax.set_title(f"{law}: pulse {k:g} x its threshold")
        ax.set_ylabel(f"output{suffix}")
        ax.legend(fontsize=7, loc="upper right")
        for i, label in enumerate(case["inputs"]):
            ax = axes[1 + i, j]
            ax.plot(run.t, use["u_c"][:, i] * s, color="C0", lw=1.1, label="command u_c")
            ax.plot(run.t, run.u[:, i] * s, color="C1", lw=1.1, ls="--", label="actuator output")
            for v in (use["lo"][i], use["hi"][i]):
                ax.axhline(v * s, color="k", ls=":", lw=0.9)
            for a, b in _segments(run.t, use["position"][:, i]):
                ax.axvspan(a, b, color="C3", alpha=0.18, lw=0)
            ax.set_ylabel(f"{label}{suffix}")
            if i == 0:
                ax.legend(fontsize=7, loc="upper right", title="shaded: on the position limit", title_fontsize=7)
            ax = axes[1 + m + i, j]
            ax.plot(run.t, use["rate"][:, i] * s, color="C2", lw=1.1)
            for v in (-use["R"][i], use["R"][i]):
                ax.axhline(v * s, color="k", ls=":", lw=0.9)
            for a, b in _segments(run.t, use["rate_on"][:, i]):
                ax.axvspan(a, b, color="C4", alpha=0.3, lw=0)
            ax.set_ylabel(f"{label} rate [{unit}/s]" if unit else f"{label} rate [1/s]")
            if i == 0:
                ax.text(
                    0.99, 0.95, "shaded: on the rate limit", transform=ax.transAxes, ha="right", va="top", fontsize=7
                )
        axes[-1, j].set_xlabel("t [s]")
        for ax in axes[:, j]:
            ax.grid(True, alpha=0.3)
    save_figure(fig, path, title=f"{name}: command against the limits (dotted), pulse on {PULSE[0]:g}-{PULSE[1]:g} s")


# --- Sensor noise through the adaptive law -------------------------------------------------------------------------

#: The seed of every noisy run (the same noise for both laws, sample for sample).
NOISE_SEED = 1
#: Sensor noise per case: (grade, noise_std per state in the state's units, why).  The seed's are the README's
#: example on its own scale; the jet's are rate-gyro, attitude and sideslip figures at the 1 kHz sample, the white
#: noise's standard deviation ``density * sqrt(1 / (2 Ts))`` (one-sided density over the 500 Hz Nyquist band).
NOISE = {
    "seed": [
        (
            "seed scale",
            [1e-2, 1e-4],
            "x1 (the rate of y) 0.01 /s, y 1e-4 (1e-4 of the unit step): the README's example",
        )
    ],
    "lateral": [
        (
            "navigation grade",
            [0.02 * DEG, 0.0011 * DEG, 0.0011 * DEG, 0.005 * DEG],
            "ring-laser IRU as transports carry: p, r 5e-5 °/s/√Hz (ARW 0.003 °/√h) → 0.0011 °/s; φ 0.005 °; "
            "β 0.02 ° (a vane through the air-data computer)",
        ),
        (
            "tactical MEMS",
            [0.1 * DEG, 0.13 * DEG, 0.13 * DEG, 0.05 * DEG],
            "MEMS IMU/AHRS: p, r 0.006 °/s/√Hz → 0.13 °/s; φ 0.05 °; β 0.1 °",
        ),
    ],
}


def _noisy(cfg, std):
    return cfg.replace(sensor={"noise_std": list(std), "seed": NOISE_SEED})


def law_block_from_loops(loops) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The law's discrete ``sigma_hat -> u_a`` ``(A, B, C, D)`` read off the linearised controller: its state is
    ``q = [x_hat (n); law states]`` and ``sigma_hat = C_s q + D_sx x`` depends on ``x_hat`` and ``x`` only, so
    ``A_law = A[n:, n:]``, ``B_law = A[n:, :n] C_s[:, :n]^-1``, ``C_law = C_u[:, n:]``, ``D_law = D_ux D_sx^-1``."""
    K, n = loops.controller, loops.n
    if K.A.shape[0] < n or np.any(K.C_s[:, n:]):
        raise ValueError("sigma_hat reads the law's states: the law is not a block after it")
    B = np.linalg.solve(K.C_s[:, :n].T, K.A[n:, :n].T).T
    return K.A[n:, n:], B, K.C_u[:, n:], np.linalg.solve(K.D_sx.T, K.D_ux.T).T


def _response(A, B, C, D, z) -> np.ndarray:
    """``C (zI - A)^-1 B + D`` at one ``z``."""
    if not A.shape[0]:
        return D.astype(complex)
    return C @ np.linalg.solve(z * np.eye(A.shape[0]) - A, B) + D


def noise_loop(loops) -> dict[str, tuple[np.ndarray, ...]]:
    """The linearised closed loop from the measurement noise ``w`` (added to the ``x`` the controller reads) to
    ``u_a``, to ``sigma_hat`` and to the actuator's mean rate over the sample ``(delta_{k+1} - delta_k) / Ts``
    (``delta``, the actuator states, follow the plant's own ``n`` in the sampled plant's state)."""
    K, P = loops.controller, loops.plant
    C_v, D_vx, _ = K.input_rows
    n, m = loops.n, loops.m
    A = loops.A_cl
    B = np.vstack([P.B_u @ D_vx, K.B_x])
    E = np.zeros((m, A.shape[0]))
    E[:, n : n + m] = np.eye(m)
    return {
        "u_a": (A, B, np.hstack([K.D_ux @ P.C_x, K.C_u]), K.D_ux),
        "sigma_hat": (A, B, np.hstack([K.D_sx @ P.C_x, K.C_s]), K.D_sx),
        "rate": (A, B, E @ (A - np.eye(A.shape[0])) / loops.Ts, E @ B / loops.Ts),
    }


def _stationary_rms(A, B, C, D, std) -> np.ndarray:
    """RMS of each output of ``x+ = A x + B w``, ``y = C x + D w`` under white ``w`` of ``std`` (discrete
    Lyapunov equation)."""
    W = np.diag(np.asarray(std, dtype=float) ** 2)
    X = scipy.linalg.solve_discrete_lyapunov(A, B @ W @ B.T)
    return np.sqrt(np.diag(C @ X @ C.T + D @ W @ D.T))


def _differenced_rms(law_abcd, S: np.ndarray) -> np.ndarray:
    """RMS of u_a when the law is driven by ``sigma_hat_k = (v_k - v_{k-1}) / sqrt(2)``, ``v`` white of
    covariance ``S`` (so ``sigma_hat`` has covariance ``S`` and lag-1 correlation -1/2): the law's
    ``sigma_hat -> u_a`` transfer weighted by ``|1 - e^{-j w Ts}|^2 / 2``, which is 2 at the Nyquist frequency."""
    Al, Bl, Cl, Dl = law_abcd
    nl, n = Al.shape[0], Bl.shape[1]
    h = 1 / np.sqrt(2)
    A = np.block([[Al, -h * Bl], [np.zeros((n, nl)), np.zeros((n, n))]])
    B = np.vstack([h * Bl, np.eye(n)])
    C = np.hstack([Cl, -h * Dl])
    X = scipy.linalg.solve_discrete_lyapunov(A, B @ S @ B.T)
    return np.sqrt(np.diag(C @ X @ C.T + h**2 * Dl @ S @ Dl.T))


def noise_prediction(cfg, law: str, std) -> dict:
    """What the linearised loop (limits inactive) predicts of the noise: the stationary RMS of ``u_a``, of the
    actuator rate and of ``sigma_hat`` (and its lag-1 correlation); the law's gain from each ``sigma_hat``
    channel to ``u_a`` at the Nyquist frequency; and the *differenced-sigma_hat* estimate
    (:func:`_differenced_rms` with the loop's covariance of ``sigma_hat``): ``sigma_hat ~ (x_hat - x)`` times the
    adaptation's gain ``~ 1/Ts`` is the noise's first difference, its power at the Nyquist frequency."""
    loops = Design.from_config(cfg).loops(law)
    paths = noise_loop(loops)
    law_abcd = law_block_from_loops(loops)
    A, B, C, D = paths["sigma_hat"]
    W = np.diag(np.asarray(std, dtype=float) ** 2)
    X = scipy.linalg.solve_discrete_lyapunov(A, B @ W @ B.T)
    S = C @ X @ C.T + D @ W @ D.T
    lag1 = C @ A @ X @ C.T + C @ B @ W @ D.T
    alone = np.array(
        [_differenced_rms(law_abcd, np.diag(np.eye(S.shape[0])[j] * S[j, j]))[0] for j in range(S.shape[0])]
    )
    return {
        "u_a_rms": _stationary_rms(*paths["u_a"], std),
        "rate_rms": _stationary_rms(*paths["rate"], std),
        "sigma_rms": np.sqrt(np.diag(S)),
        "sigma_lag1": np.diag(lag1) / np.diag(S),
        "law_nyquist": np.abs(_response(*law_abcd, -1.0)),
        "differenced_u_a": _differenced_rms(law_abcd, S),
        "dominant": int(np.argmax(alone)),
        "paths": paths,
        "law": law_abcd,
    }


def _positive_root(u1: np.ndarray, un: np.ndarray, limit: np.ndarray) -> float:
    """The smallest ``a > 0`` with ``|a u1_k + un_k| >= limit`` at some sample (``|un| < limit``: the roots
    ``(+-limit - un) / u1``, one of them positive); inf when ``u1`` is zero everywhere."""
    with np.errstate(divide="ignore", invalid="ignore"):
        roots = np.where(u1 != 0, (np.sign(u1) * limit - un) / u1, np.inf)
    return float(np.min(roots))


def noise_threshold(case: dict, law: str, std) -> dict:
    """The pulse size at which a limit is first reached with the noise on: the loop without limits is linear, so
    the command with noise is ``a u_c(a = 1, no noise) + u_c(a = 0, noise)`` (likewise the rate); the smallest
    root, checked by runs with the limits at 0.98 and 1.02 of it.  0 when the noise alone reaches a limit."""
    cfg1 = _config(case, law, 1.0, limits=False)
    clean = _simulate(cfg1)
    noise_only = _simulate(_noisy(_config(case, law, 0.0, limits=False), std))
    m = cfg1.plant.m
    full = _config(case, law, 1.0)
    lim = full.actuator.per_input("limits", m)
    R = full.actuator.per_input("rate_limits", m)
    w = cfg1.actuator.per_input("omega", m)
    u1, un = _command(cfg1, clean), _command(cfg1, noise_only)
    r1, rn = w * (u1 - clean.u), w * (un - noise_only.u)
    half = np.minimum(lim[:, 1], -lim[:, 0])
    if np.any(np.abs(un) >= half) or np.any(np.abs(rn) >= R):
        return {"a": 0.0, "check": {0.98: True, 1.02: True}, "alone": True}
    a = min(_positive_root(u1, un, half), _positive_root(r1, rn, R))
    check = {}
    for k in (0.98, 1.02):
        cfg = _noisy(_config(case, law, k * a), std)
        use = _limit_use(cfg, _simulate(cfg), case)
        check[k] = bool(np.any(use["position"]) or np.any(use["rate_on"]))
    return {"a": a, "check": check, "alone": False}


def _pct(x: float) -> str:
    return f"{100 * x:.3g} %"


def noise_rows(case_name: str, case: dict, grade: str, std, *, threshold: bool) -> list[dict]:
    """One row per law: the noisy run without disturbance (limits on) -- ``metrics.noise``, the time on the rate
    and position limits -- beside the linear prediction, and (``threshold``) the threshold with the noise."""
    rows = []
    for law in LAWS:
        cfg = _noisy(_config(case, law, 0.0), std)
        run = _simulate(cfg)
        use = _limit_use(cfg, run, case)
        pred = noise_prediction(_config(case, law, 0.0), law, std)
        row = {
            "case": case_name,
            "grade": grade,
            "law": law,
            "u_a_rms": np.asarray(run.noise_effect["u_a_rms"]),
            "rate_rms": np.asarray(run.noise_effect["u_rate_rms"]),
            "lin_u_a_rms": pred["u_a_rms"],
            "lin_rate_rms": pred["rate_rms"],
            "diff_u_a_rms": pred["differenced_u_a"],
            "sigma_lag1": pred["sigma_lag1"],
            "sigma_rms": pred["sigma_rms"],
            "law_nyquist": pred["law_nyquist"],
            "dominant": pred["dominant"],
            "noise_room": float(np.min(use["R"] / (3 * pred["rate_rms"]))),
            "rate_time": float(np.mean(np.any(use["rate_on"], axis=1))),
            "position_time": float(np.mean(np.any(use["position"], axis=1))),
            "R": use["R"],
            "run": run,
            "use": use,
            "pred": pred,
            "Ts": cfg.controller.Ts,
            "std": np.asarray(std, dtype=float),
        }
        if threshold:
            th = noise_threshold(case, law, std)
            clean = _threshold(case, law)["a"]
            row["threshold"] = clean
            row["threshold_noise"] = None if th["alone"] else th["a"]
            row["threshold_check"] = th["check"]
        rows.append(row)
    o, d = rows
    for key in ("u_a_rms", "lin_u_a_rms", "diff_u_a_rms"):
        o[f"ratio_{key}"] = float(o[key][0] / d[key][0])
    return rows


def _free(r: dict) -> bool:
    """The noise alone reaches no limit in this run."""
    return r["rate_time"] == 0 and r["position_time"] == 0


def linear_agreement(rows: list[dict]) -> str:
    """The sentence on the simulated RMS against the linear loop's stationary prediction."""
    free = [r for r in rows if _free(r)]
    held = [r for r in rows if not _free(r)]
    parts = []
    if free:
        du = max(float(np.max(np.abs(r["u_a_rms"] / r["lin_u_a_rms"] - 1))) for r in free)
        dr = max(float(np.max(np.abs(r["rate_rms"] / r["lin_rate_rms"] - 1))) for r in free)
        parts.append(
            f"where the noise alone reaches no limit ({len(free)} of {len(rows)} runs) the simulated RMS is the "
            f"linear loop's stationary RMS within {_pct(du)} (u_a) and {_pct(dr)} (actuator rate)"
        )
    if held:
        over = max(float(np.max(r["lin_rate_rms"] / r["R"])) for r in held)
        names = ", ".join(f"{r['case']} {r['grade']} {r['law']}" for r in held)
        parts.append(
            f"where it does ({names}) the linear loop asks for an RMS actuator rate of up to {over:.3g} times the "
            "rate limit, and the run's RMS is the limited loop's, not the linear one's"
        )
    text = "; ".join(parts)
    return text[:1].upper() + text[1:] + "."


def path_sentence(rows: list[dict], names: dict[str, list[str]]) -> str:
    """Where the original/dcgain ratio comes from: sigma_hat is the noise's first difference (its lag-1
    correlation), the ratios simulated / linear / differenced-sigma_hat, and the dominant sigma_hat channel of the
    original's u_a[0] with the two laws' gains from it at the Nyquist frequency."""
    lag = [float(r["sigma_lag1"][r["dominant"]]) for r in rows]
    parts = []
    for r in rows:
        if r["law"] != "original":
            continue
        d = next(x for x in rows if x["law"] == "dcgain" and x["case"] == r["case"] and x["grade"] == r["grade"])
        j = r["dominant"]
        held = "" if _free(r) and _free(d) else " (the simulated one on the limits)"
        parts.append(
            f"{r['case']}, {r['grade']}: {r['ratio_u_a_rms']:.3g} simulated{held}, {r['ratio_lin_u_a_rms']:.3g} "
            f"linear, {r['ratio_diff_u_a_rms']:.3g} differenced σ̂, the original's u_a[0] mostly through σ̂[{j}] "
            f"({names[r['case']][j]}), gain to u_a[0] at the Nyquist frequency {r['law_nyquist'][0, j]:.3g} "
            f"(original) against {d['law_nyquist'][0, j]:.3g} (dcgain)"
        )
    return (
        f"The σ̂ the noise makes is the noise's first difference times the adaptation's gain: its lag-1 "
        f"correlation is {min(lag):.2f} to {max(lag):.2f} in every run (−0.5 for the first difference of white "
        "noise), its power at the Nyquist frequency, so what reaches u_a is the law's σ̂ → u_a gain there. "
        "The ratio original / dcgain of RMS u_a[0]: " + "; ".join(parts) + "."
    )


def roll_gain_sentence(gain: float, omega: float, b: float) -> str:
    """The jet's original-law gain from the unmatched φ̇ estimate to the aileron at high frequency against
    ``omega_unmatched / L'_da``: phi is the integral of p, which the aileron drives through ``L'_da``, so
    ``H1^-1 H2`` grows as ``s / L'_da`` and ``C2 = omega / (s + omega)`` leaves ``omega / L'_da``."""
    close = abs(gain / (omega / b) - 1) <= 0.01
    return (
        f"On the jet the original's gain from the φ̇ estimate to the aileron, {gain:.3g}, "
        + ("is" if close else "is not")
        + f" ω_unmatched / L'_δa = {omega:.3g} / {b:.3g} = {omega / b:.3g} (within 1 %): φ is the integral of p, "
        "which the aileron drives through L'_δa, so the law cancels an estimated φ̇ disturbance by its derivative."
    )


def noise_headline(study: list[dict], rows: list[dict]) -> str:
    """The headline's sentence: per case (its first noise grade) the ratio where both laws stay off the limits,
    the time on the rate limit where not; the thresholds with noise; the other grades' dcgain time on the limit."""
    parts = []
    for o in (r for r in study if r["law"] == "original"):
        d = next(x for x in study if x["law"] == "dcgain" and x["case"] == o["case"])
        if _free(o) and _free(d):
            parts.append(f"{o['ratio_u_a_rms']:.3g} times the dcgain law's RMS u_a on the {o['case']}")
        else:
            dc = "stays off the limits" if _free(d) else f"is on its rate limit {_pct(d['rate_time'])} of the time"
            parts.append(
                f"on the {o['case']} ({o['grade']}) its actuators on the rate limit {_pct(o['rate_time'])} of the "
                f"time where the dcgain law's {dc} (linear ratio {o['ratio_lin_u_a_rms']:.3g})"
            )
    text = "With sensor noise alone the original law puts " + ", and ".join(parts)
    low = [
        f"{_pct(1 - r['threshold_noise'] / r['threshold'])} ({r['case']} {r['law']})"
        for r in study
        if r["threshold_noise"] is not None
    ]
    gone = [f"{r['case']} {r['law']}" for r in study if r["threshold_noise"] is None]
    if low:
        text += "; the noise lowers the disturbance threshold of the limits by " + ", ".join(low)
    if gone:
        text += f" and leaves none ({', '.join(gone)})"
    other = [r for r in rows if r["law"] == "dcgain" and r not in study and not _free(r)]
    if other:
        text += "; " + ", ".join(
            f"{r['grade']} noise puts even the dcgain's {r['case']} actuator on its rate limit "
            f"{_pct(r['rate_time'])} of the time"
            for r in other
        )
    return text + "."


#: The window of the noise plot's time traces, s (after the start's transient).
NOISE_WINDOW = (5.0, 5.3)


def _noise_plot(rows: list[dict], cases_: dict, path: Path) -> None:
    """Per case (its first grade): the actuator rate the noise alone causes over :data:`NOISE_WINDOW`, both laws,
    the rate limit dotted; and the PSD of u_a[0] (Welch) against the linear loop's."""
    import scipy.signal

    plt = pyplot()
    names = list(dict.fromkeys(r["case"] for r in rows))
    fig, axes = plt.subplots(len(names), 2, figsize=(12.4, 3.3 * len(names)), squeeze=False)
    for i, name in enumerate(names):
        case = cases_[name]
        s, unit = case["scale"], case["unit"] or "1"
        pair = [r for r in rows if r["case"] == name]
        ax = axes[i, 0]
        for k, r in enumerate(pair):
            t = r["run"].t
            w = (t >= NOISE_WINDOW[0]) & (t <= NOISE_WINDOW[1])
            ax.plot(t[w], r["use"]["rate"][w, 0] * s, lw=0.8, color=f"C{k}", label=r["law"])
        for v in (-pair[0]["R"][0], pair[0]["R"][0]):
            ax.axhline(v * s, color="k", ls=":", lw=1.0)
        ax.set_ylabel(f"{case['inputs'][0]} rate [{unit}/s]")
        ax.set_title(f"{name} ({pair[0]['grade']} noise): actuator rate from noise alone, limit dotted", fontsize=9)
        ax.legend(fontsize=7, loc="upper right")
        ax.set_xlabel("t [s]")
        ax = axes[i, 1]
        for k, r in enumerate(pair):
            fs = 1.0 / r["Ts"]
            f, S = scipy.signal.welch(r["run"].u_a[:, 0] * s, fs=fs, nperseg=2048)
            ax.loglog(f[1:], S[1:], lw=0.9, color=f"C{k}", label=f"{r['law']}: simulated")
            A, B, C, D = r["pred"]["paths"]["u_a"]
            z = np.exp(2j * np.pi * f[1:] * r["Ts"])
            T = np.array([_response(A, B, C[:1], D[:1], zk)[0] for zk in z])
            lin = 2 * r["Ts"] * np.sum(np.abs(T) ** 2 * r["std"] ** 2, axis=1) * s**2
            ax.loglog(f[1:], lin, lw=1.2, ls="--", color=f"C{k}", label=f"{r['law']}: linear loop")
        ax.set_xlabel("f [Hz]")
        ax.set_ylabel(f"PSD of u_a[0] [{unit}²/Hz]")
        ax.set_title(f"{name}: u_a[0] from noise alone", fontsize=9)
        ax.legend(fontsize=7, loc="best")
        for ax in axes[i]:
            ax.grid(True, alpha=0.3, which="both")
    save_figure(fig, path, title="Sensor noise through the adaptive law (no disturbance, limits on)")


#: The sigma_hat channels of each case, for the words (matched per input, then the unmatched basis's).
SIGMA_NAMES = {
    "seed": ["matched", "unmatched"],
    "lateral": ["matched, aileron", "matched, rudder", "unmatched, β̇", "unmatched, φ̇"],
}


#: The units of each case's noise_std as the report prints it.
UNITS = {"seed": "x1, y in the seed's units", "lateral": "β, p, r, φ in deg, deg/s, deg/s, deg"}


def _small(x: float, top: float) -> str:
    """``x`` to 3 digits, 0 below 1e-12 of ``top`` (a Jacobian's rounding, not a gain)."""
    return "0" if abs(x) <= 1e-12 * top else format(x, ".3g")


def _per_input(v, s: float) -> str:
    return " / ".join(format(float(x) * s, ".3g") for x in v)


def _roll_gain(noise: list[dict]) -> str:
    r = next(x for x in noise if x["case"] == "lateral" and x["law"] == "original")
    cfg = cases()["lateral"]["config"]
    return roll_gain_sentence(float(r["law_nyquist"][0, 3]), cfg.controller.omega_unmatched, float(cfg.plant.B_1[1, 0]))


def noise_section(noise: list[dict], study: list[dict]) -> list[str]:
    """The report's section *Sensor noise through the adaptive law*."""
    scale = {name: c["scale"] for name, c in cases().items()}
    grades = [
        f"{name}, {grade}: `noise_std = [{', '.join(format(x * scale[name], '.3g') for x in std)}]` "
        f"({UNITS[name]}; {why})"
        for name, entries in NOISE.items()
        for grade, std, why in entries
    ]
    rows = []
    for r in noise:
        s = scale[r["case"]]
        o = r["law"] == "original"
        rows.append(
            [
                r["case"],
                r["grade"],
                r["law"],
                _per_input(r["u_a_rms"], s),
                _per_input(r["lin_u_a_rms"], s),
                _per_input(r["rate_rms"], s),
                _per_input(r["lin_rate_rms"], s),
                format(100 * r["rate_time"], ".3g"),
                format(100 * r["position_time"], ".3g"),
                format(r["ratio_u_a_rms"], ".3g") if o else "",
                format(r["ratio_lin_u_a_rms"], ".3g") if o else "",
                format(r["ratio_diff_u_a_rms"], ".3g") if o else "",
                format(r["noise_room"], ".3g"),
            ]
        )
    th = []
    for r in study:
        s = scale[r["case"]]
        a = r["threshold_noise"]
        th.append(
            [
                r["case"],
                r["law"],
                format(r["threshold"] * s, ".4g"),
                "none left" if a is None else format(a * s, ".4g"),
                "n/a" if a is None else format(100 * (1 - a / r["threshold"]), ".3g"),
                "n/a" if a is None else ("✓" if not r["threshold_check"][0.98] else "✗"),
                "n/a" if a is None else ("✓" if r["threshold_check"][1.02] else "✗"),
            ]
        )
    law_gain = [
        [
            r["case"],
            r["law"],
            " / ".join(_small(float(x), float(np.max(r["law_nyquist"][0]))) for x in r["law_nyquist"][0]),
            " / ".join(format(float(x), ".3g") for x in r["sigma_rms"]),
        ]
        for r in noise
        if r["grade"] == NOISE[r["case"]][0][0]
    ]
    return [
        "## Sensor noise through the adaptive law",
        "",
        "White measurement noise on every state the controller reads (`[sensor]`, docs/semantics.rst *Sensors*: "
        f"sampled and held, flat to the Nyquist frequency, seed {NOISE_SEED}, the same noise for both laws), no "
        "disturbance, the actuators and their limits as above. The sizes, in the states' units:",
        "",
        *[f"- {g}" for g in grades],
        "",
        "The RMS due to the noise is `simulate`'s `metrics.noise` (the run minus the same run without noise; here "
        "the run without noise is zero): of `u_a` and of the actuator's rate `(δ_{k+1} − δ_k)/Ts` "
        "(`u` is the actuator's output δ), per input. *Linear* is the stationary RMS of the linearised loop "
        "(`Design.loops`, limits inactive) from the noise added to the measured `x` (discrete Lyapunov equation). "
        "Time on a limit is the fraction of samples with any input on it, as above. The ratio is original / dcgain "
        "of the first input's RMS u_a: simulated, linear, and *differenced σ̂* — each law's σ̂ → u_a block read "
        "off the linearised controller (its states after the predictor's: `A[n:, n:]`, `A[n:, :n] C_s[:, :n]⁻¹`, "
        "`C_u[:, n:]`, `D_ux D_sx⁻¹`), driven by a σ̂ with the loop's covariance that is the first difference of a "
        "white sequence (`σ̂_k = (v_k − v_{k−1})/√2`). *Noise room*: the factor on the noise at which the linear "
        "loop's RMS actuator rate is a third of the rate limit (3σ at the limit), on the worst input.",
        "",
        markdown_table(
            [
                "case",
                "noise",
                "law",
                "RMS u_a",
                "linear",
                "RMS rate [/s]",
                "linear",
                "on rate limit [%]",
                "on position limit [%]",
                "ratio u_a",
                "linear",
                "differenced σ̂",
                "noise room",
            ],
            rows,
        ),
        "The jet's u_a and rates in deg and deg/s (inputs aileron / rudder), the seed's in its input's unit.",
        "",
        linear_agreement(noise),
        "",
        "**The noise's path.** Per law (each case's first noise grade): the gain of the σ̂ → u_a[0] block at the "
        "Nyquist frequency from each σ̂ channel (matched per input, then unmatched), and the RMS of each σ̂ channel "
        "due to the noise (linear loop).",
        "",
        markdown_table(["case", "law", "|T_law,0j| at Nyquist", "RMS σ̂_j"], law_gain),
        "",
        path_sentence(noise, SIGMA_NAMES) + " The original law's unmatched path `C2 H1⁻¹ H2` keeps a gain at high "
        "frequency (H1⁻¹ H2 is improper, the filter makes it proper but not small), the dcgain law's "
        "`C2 H1(0)⁻¹ H2(s)` rolls off; the matched path `C1` is the same in both. " + _roll_gain(noise),
        "",
        "**The threshold with noise.** As above, from the linear loop without limits: the command with noise is "
        "`a u_c(a = 1) + u_c(noise)` (likewise the rate), the smallest `a` that reaches a limit, checked by runs "
        "with the limits and the noise at 0.98 and 1.02 of it (for this seed's noise).",
        "",
        markdown_table(
            ["case", "law", "threshold a", "with noise", "lowered [%]", "0.98: none reached", "1.02: reached"], th
        ),
        "",
        "![noise](saturation_noise.png)",
    ]


def run(out_dir: Path, progress: bool = True, full: bool = False) -> Path:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    _MEMO.clear()
    rows_t, rows_r, rows_m = [], [], []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for name, case in cases().items():
            s = case["scale"]
            flown = {}
            for law in LAWS:
                th = _threshold(case, law)
                a = th["a"]
                rows_t.append(
                    [
                        name,
                        law,
                        a * s,
                        th["first"],
                        th["pos"] * s,
                        th["rate"] * s,
                        "✓" if not th["check"][0.98] else "✗",
                        "✓" if th["check"][1.02] else "✗",
                    ]
                )
                for k in BEYOND:
                    cfg = _config(case, law, k * a)
                    r = _simulate(cfg)
                    use = _limit_use(cfg, r, case)
                    ok, when = _recovery(r, PULSE[1])
                    on = float(np.mean(np.any(use["position"], axis=1))) * cfg.simulation.t_final
                    on_r = float(np.mean(np.any(use["rate_on"], axis=1))) * cfg.simulation.t_final
                    row = [
                        name,
                        law,
                        k,
                        k * a * s,
                        on,
                        on_r,
                        "✓" if ok else "✗",
                        when,
                        float(np.max(np.abs(r.sigma_hat))),
                    ]
                    if k == BEYOND[-1]:
                        b = _blind(cfg)
                        bok, bwhen = _recovery(b, PULSE[1])
                        row += ["✓" if bok else "✗", bwhen, float(np.max(np.abs(b.sigma_hat)))]
                        flown[law] = (cfg, r, use, k)
                    else:
                        row += ["", None, None]
                    rows_r.append(row)
                mg = _margins(case, law)
                rows_m.append([name, law, *mg["none"], *mg["actuator"]])
            _plot(name, case, flown, out_dir / f"saturation_{name}.png")
        noise = []
        for name, case in cases().items():
            for g, (grade, std, _) in enumerate(NOISE[name]):
                noise += noise_rows(name, case, grade, std, threshold=g == 0)
        study = [r for r in noise if r["grade"] == NOISE[r["case"]][0][0]]
        _noise_plot(study, cases(), out_dir / "saturation_noise.png")
    wall = time.perf_counter() - start

    def fmt(v, f=".3g"):
        return "n/a" if v is None else (format(v, f) if isinstance(v, float) else v)

    firsts = sorted({row[3] for row in rows_t})
    recovered = sum(row[6] == "✓" for row in rows_r)
    blind = [row for row in rows_r if row[9]]
    blind_ok = sum(row[9] == "✓" for row in blind)
    pm_lost = [row[3] - row[6] for row in rows_m]
    dm_lost = [1 - row[7] / row[4] for row in rows_m]
    at = {}
    for row in rows_t:
        at.setdefault(row[0], []).append(f"{row[2]:.3g} ({row[1]})")
    head = (
        f"**Headline.** The {' and '.join(firsts)} limit is reached first in every case, at a pulse of "
        + "; ".join(f"{name} {', '.join(v)}" for name, v in at.items())
        + f"; with the predictor driven by the applied command {recovered} of {len(rows_r)} pulses beyond the "
        f"threshold recover (told nothing of the limits: {blind_ok} of {len(blind)}); the actuators cost "
        f"{min(pm_lost):.0f}-{max(pm_lost):.0f} deg of phase margin and {100 * min(dm_lost):.0f}-"
        f"{100 * max(dm_lost):.0f} % of delay margin at the adaptive break, alike for both laws. "
        + noise_headline(study, noise)
    )
    md = [
        "# Actuator saturation: limits reached, recovery, and the margins actuators cost",
        "",
        head,
        "",
        "Beyond the paper. The seed case (Section III) and the lateral-directional jet transport "
        "(`analysis/cases/lateral_beta_phi.toml`) flown through first-order actuators with position and rate "
        "limits (`[actuator]`): the seed's at 40 rad/s with limits on its own command's scale (±0.05, ±0.5 /s; "
        "the unit step's command is K_r = 0.025), the jet's at ±25° and ±60°/s, 40 rad/s (aileron) and 20 rad/s "
        "(rudder). The disturbance is a matched pulse `f1 = a (step(t − 1) − step(t − 4))` on the first input "
        "(the aileron of the jet), r = 0. The controller drives its predictor by the command it applied "
        "(docs/semantics.rst, *Actuators*). Script: `analysis/saturation.py`.",
        "",
        "## When the limits are reached",
        "",
        "Below the limits the loop is linear in `a`, so the threshold is the smallest of limit / peak over the "
        "run without limits at a = 1, for the command into each actuator (position) and its rate "
        "`ω (u_c − δ)` at the samples; two runs with the limits on check it (no limit reached at 0.98 of it, "
        "one reached at 1.02).",
        "",
        markdown_table(
            [
                "case",
                "law",
                "threshold a",
                "first limit",
                "position limit at",
                "rate limit at",
                "0.98: none reached",
                "1.02: reached",
            ],
            [[fmt(c) if isinstance(c, float) else c for c in row] for row in rows_t],
        ),
        "The jet's `a` is in degrees of aileron (the input's unit, rad, times 180/π); the seed's in its input's unit.",
        "",
        "## Beyond the threshold: on the limits, and back",
        "",
        f"Pulses of {', '.join(f'{k:g}' for k in BEYOND)} times each law's threshold. Time on a limit is the "
        "time any input's command sits on its position limit (or its actuator at its rate limit), at the samples. "
        f"Recovered: every output back within {RECOVERED:.0%} of its peak and staying there for the last second; "
        "the time is from the pulse's end to the last sample outside (n/a: not recovered by the end). The largest pulse is flown again with a "
        "controller told nothing of the limits (its predictor driven by the unlimited `u_a`, as before "
        "`[actuator]`).",
        "",
        markdown_table(
            [
                "case",
                "law",
                "× threshold",
                "a",
                "on position limit [s]",
                "on rate limit [s]",
                "recovered",
                "recovery [s]",
                "max |σ̂|",
                "blind: recovered",
                "blind: recovery [s]",
                "blind: max |σ̂|",
            ],
            [[fmt(c) for c in row] for row in rows_r],
        ),
        "",
        "## The margins the actuators cost",
        "",
        "At the adaptive break (`u_a`, baseline closed), the operating point off every limit (the JSON says "
        "`limits: inactive at the operating point`); without the actuator, and with its dynamics in the loop.",
        "",
        markdown_table(
            [
                "case",
                "law",
                "GM [dB]",
                "PM [deg]",
                "DM [s]",
                "GM with actuator [dB]",
                "PM with actuator [deg]",
                "DM with actuator [s]",
            ],
            [[fmt(c, ".4g") for c in row] for row in rows_m],
        ),
        "",
        "![seed](saturation_seed.png)",
        "",
        "![lateral](saturation_lateral.png)",
        "",
        *noise_section(noise, study),
        "",
        f"Run time {wall:.0f} s. Machine: {machine_line()}.",
        "",
    ]
    return write_text_atomic(out_dir / "saturation.md", "\n".join(md))


if __name__ == "__main__":
    print(run(HERE.parent / "reports"))
