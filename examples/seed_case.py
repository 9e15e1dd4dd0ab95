"""The paper's seed case (Banerjee, Section III): the original and the inverse-DC-gain law side by side.

Simulates both laws on the built-in seed config (a step at t0 = 2 s with constant matched and unmatched
uncertainty), then prints what ``l1sym check`` and ``l1sym margins`` say about each.  Run it with
``python examples/seed_case.py``.
"""

import warnings

import numpy as np

import l1sym

design = l1sym.Design.from_config(l1sym.default_config())
print(design)

runs = {law: design.simulate(law) for law in ("original", "dcgain")}
for law, run in runs.items():
    assert not run.diverged
    c = run.metrics["channels"][0]
    print(
        f"{law:9s} y(t_final) = {run.y[-1, 0]:.6f}, overshoot {c['overshoot_pct']:.4g} %, "
        f"settling {c['settling_time_s']:.4g} s, u_a(t_final) = {run.u_a[-1, 0]:.6f}"
    )

# The paper's claim for constant f1, f2: both laws reach the same steady state; the transients differ.
transient = np.max(np.abs(runs["original"].y - runs["dcgain"].y))
final = np.max(np.abs(runs["original"].y[-1] - runs["dcgain"].y[-1]))
print(f"output gap between the laws: largest {transient:.3e}, at t_final {final:.3e}")
assert final < 1e-6

with warnings.catch_warnings():
    warnings.simplefilter("ignore", l1sym.SamplingWarning)  # the seed's Ts leakage note; it is in report.warnings
    report = design.check(["original", "dcgain"])
print("A5 (minimum phase):", report.assumptions["A5"].holds)
for law, entry in report.laws.items():
    print(f"  {law:9s} internally stable: {entry.internally_stable}, spectral radius {entry.spectral_radius:.6f}")

margins = design.margins(["original", "dcgain"])
print(margins.summary())
