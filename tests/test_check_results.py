"""The typed check result (l1sym.analysis.check_results): attributes, ``.to_dict()`` as the command's JSON,
immutability, ``inf`` for unbounded against ``None`` for not computed, and the errors of a bad use."""

import dataclasses
import json
import math
import warnings
from pathlib import Path

import numpy as np
import pytest

import l1sym
from l1sym.analysis.check import check_config
from l1sym.analysis.check_results import (
    CheckSchedule,
    ConfigCheck,
    L1Condition,
    LawCheck,
    SamplingAdequacy,
    frozen_array,
)
from l1sym.cli import main
from l1sym.io.files import jsonable
from l1sym.results import CheckReport


@pytest.fixture(scope="module")
def seed_check():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return check_config(l1sym.default_config())


def test_the_check_is_attributes(seed_check):
    rep = seed_check
    assert isinstance(rep, ConfigCheck) and not isinstance(rep, dict)
    assert sorted(rep.laws) == ["dcgain", "matched", "none", "original"]
    dc = rep.laws["dcgain"]
    assert isinstance(dc, LawCheck) and dc.realisable is True and dc.internally_stable is True
    assert dc.poles.dtype == complex and dc.poles.ndim == 1
    # second method: the spectral radius is the largest |z| of the poles listed
    assert dc.spectral_radius == pytest.approx(float(np.max(np.abs(dc.poles))), rel=1e-15)
    assert dc.notes[0].startswith(f"all {dc.poles.size} closed-loop poles inside the unit circle")
    assert dc.evidence == "; ".join(dc.notes)
    # the seed: H1(s) = 2000 / (s^2 + 10 s + 50) (A_m, B_1, C of the seed case), so H1(0) = 40 and K_r = 1/40
    np.testing.assert_allclose(rep.H1_dc, [[40.0]], rtol=1e-12)
    np.testing.assert_allclose(rep.K_r, [[0.025]], rtol=1e-12)
    assert rep.nmp_zeros.size == 0 and rep.zeros.H1.size == 0  # a constant numerator: no finite zero
    assert rep.assumptions["A5"].holds is True
    assert rep.sampling.adequate is True and rep.sampling.Ts == 1e-3 and rep.sampling.notes == ()
    assert rep.bounds["dcgain"].law == "dcgain" and rep.theorem == rep.to_dict()["bounds"]["theorem"]
    assert rep.names == rep.to_dict()["names"] and rep.units == rep.to_dict()["units"]
    assert rep.warnings == () and rep.schedule is None and rep.p is None
    assert rep.laws["dcgain"].operating_point.how == "equilibrium"
    assert repr(rep) == "ConfigCheck('seed-siso', laws=[none, matched, original, dcgain])"


def test_to_dict_is_the_command_s_json_byte_for_byte(seed_check, tmp_path, capsys):
    cfg = Path(l1sym.__file__).parent / "data" / "seed_siso.toml"  # default_config's file
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert main(["check", str(cfg), "--json", str(tmp_path / "c.json")]) == 0
    capsys.readouterr()
    # the writer of every --json (l1sym.io.files.Outputs.write_json): compact separators, non-finite as null
    mine = json.dumps(jsonable(seed_check.to_dict()), allow_nan=False, separators=(",", ":")) + "\n"
    assert (tmp_path / "c.json").read_text() == mine
    report = CheckReport.of(seed_check)
    report.to_json(tmp_path / "r.json")
    assert (tmp_path / "r.json").read_bytes() == (tmp_path / "c.json").read_bytes()
    assert report.summary().splitlines()[0].startswith("seed-siso: structural check")


def test_read_by_key_it_is_the_json_document(seed_check):
    doc = seed_check.to_dict()
    assert list(doc)[:6] == ["name", "assumptions", "nmp_zeros", "K_r", "H1_dc", "B_2"]
    assert seed_check["laws"] == doc["laws"] and seed_check["laws"]["dcgain"]["poles"] == doc["laws"]["dcgain"]["poles"]
    assert list(seed_check) == seed_check.keys() == list(doc)
    assert dict(seed_check) == doc and "sampling" in seed_check and "schedule" not in seed_check
    assert seed_check.get("schedule") is None and seed_check.get("Ts") == 1e-3
    # the JSON's complex numbers are the attributes' [re, im]
    assert doc["laws"]["dcgain"]["poles"] == [[z.real, z.imag] for z in seed_check.laws["dcgain"].poles]
    assert doc["laws"]["dcgain"]["evidence"] == seed_check.laws["dcgain"].evidence


def test_the_check_cannot_be_changed(seed_check):
    with pytest.raises(dataclasses.FrozenInstanceError):
        seed_check.name = "other"  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        seed_check.laws["dcgain"].internally_stable = False  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        seed_check.assumptions["A5"].holds = False  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        seed_check.laws["dcgain"].l1_condition.K_max = 1.0  # type: ignore[misc,union-attr]
    for arr in (seed_check.laws["dcgain"].poles, seed_check.K_r, seed_check.B_2, seed_check.sampling.leakage):
        with pytest.raises(ValueError, match="read-only"):
            arr[0] = 0.0
    with pytest.raises(TypeError, match="does not support item assignment"):
        seed_check["name"] = "other"  # type: ignore[index]
    # a change to the JSON document does not reach the result
    doc = seed_check.to_dict()
    doc["laws"]["dcgain"]["internally_stable"] = False
    assert seed_check.laws["dcgain"].internally_stable is True
    # and the arrays are copies, not views of the caller's
    src = np.array([1.0, 2.0])
    a = frozen_array(src)
    src[0] = 5.0
    assert a[0] == 1.0


def test_a_bad_use_says_what_was_expected(seed_check):
    with pytest.raises(KeyError, match=r"'law' is not a key of the check's JSON document here; the keys are name, "):
        seed_check["law"]
    with pytest.raises(TypeError, match=r"indexed by a key of its JSON document \(a str\); got int 0"):
        seed_check[0]  # type: ignore[index]
    with pytest.raises(TypeError, match=r"got neither: assumptions, nmp_zeros, K_r, .* missing"):
        ConfigCheck(name="x", Ts=1e-3)
    with pytest.raises(TypeError, match=r"takes 1 positional argument but 3 were given"):  # keyword-only
        ConfigCheck("x", 1e-3)  # type: ignore[misc]
    sched = CheckSchedule(variable="p", range=(0.0, 1.0), points=())
    with pytest.raises(TypeError, match=r"laws per node \(schedule.points\)"):
        ConfigCheck(name="x", Ts=1e-3, schedule=sched, laws={})


def test_unbounded_is_inf_and_not_computed_is_none():
    """At the attributes an infinite norm and a K_max that any bound meets are ``inf``, a quantity not computed
    ``None``; the JSON writes both as null (docs/json.rst), the finite ones as they are."""
    f = "||G_m||_L1 K1 + ||G_um||_L1 K2 < 1"
    infinite = L1Condition(
        holds=False, formula=f, G_m_L1=2.0, G_m_error_bound=1e-9, G_um_L1=math.inf, G_um_error_bound=1e-9, K_max=0.0
    )
    assert infinite.norms_computed and infinite.to_dict()["G_um_L1"] is None and infinite.to_dict()["K_max"] == 0.0
    unbounded = L1Condition(
        holds=None, formula=f, G_m_L1=0.0, G_m_error_bound=0.0, G_um_L1=0.0, G_um_error_bound=0.0, K_max=math.inf
    )
    assert unbounded.K_max == math.inf and unbounded.to_dict()["K_max"] is None
    not_computed = L1Condition(holds=None, formula=f, notes=("not computed: too many states",))
    assert not not_computed.norms_computed and not_computed.K_max is None
    assert not_computed.to_dict() == {
        "G_m_L1": None,
        "G_um_L1": None,
        "K_max": None,
        "holds": None,
        "formula": f,
        "evidence": "not computed: too many states",
    }
    with_k = L1Condition(holds=True, formula=f, K=(0.0, 0.0), value=0.0, notes=("a", "b"))
    assert list(with_k.to_dict()) == ["G_m_L1", "G_um_L1", "K_max", "K", "value", "formula", "holds", "evidence"]
    assert with_k.to_dict()["evidence"] == "a; b" and with_k.to_dict()["K"] == [0.0, 0.0]


def test_a_law_that_cannot_be_realised_has_nothing_computed():
    e = LawCheck(realisable=False, notes=("H1(0) = -C A_m^-1 B_1 = 0: the law inverts it",))
    assert e.internally_stable is None and e.spectral_radius is None and e.l1_condition is None
    assert e.poles.size == 0 and e.hidden_from_y is None
    assert e.to_dict() == {
        "realisable": False,
        "internally_stable": None,
        "spectral_radius": None,
        "poles": [],
        "unstable_controller_poles": [],
        "unstable_law_poles": [],
        "evidence": "H1(0) = -C A_m^-1 B_1 = 0: the law inverts it",
    }


def test_the_sampling_verdict_keeps_its_warning_apart():
    s = SamplingAdequacy(
        leakage=frozen_array(np.eye(2)),
        worst_entry=(1, 0),
        worst_deviation=0.5,
        output_leakage=frozen_array([0.2, math.nan]),
        worst_channel="f1[0]",
        worst_output_leakage=0.2,
        limit=0.05,
        target=0.01,
        Ts=1e-3,
        Ts_for_target=5e-5,
        adequate=False,
        notes=("sampling: too coarse",),
    )
    d = s.to_dict()
    # a channel with no steady-state effect on y: nan at the attribute (a ratio that does not exist), null in the JSON
    assert math.isnan(s.output_leakage[1]) and d["output_leakage"] == [0.2, None]
    assert d["warning"] == "sampling: too coarse" and "steady_state" not in d
    assert list(d)[-2:] == ["adequate", "warning"] and d["measure"] == s.measure
    assert "warning" not in dataclasses.replace(s, notes=()).to_dict()
