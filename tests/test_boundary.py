"""The hardened boundary: every bad input through the command line -- exit 2, one line naming the field, the
message pinned, nothing written, the temp dir untouched -- and through the Python API where it applies
(the functions and l1sym.Design; API_CASES at the end: bad arguments of Design's methods).

Each case is named after what it tries.  Cases come from three places: the foundation's and the reliability
issue's catalogues (tests/cases.py BAD and MORE), and the hardening issue's
(ranges, types, expressions, output targets, command-line arguments, sweep specs, scheduled configs, Dask,
generated code)."""

from __future__ import annotations

import copy
import os
import re
import signal
import stat
import tempfile
import time
import types
import warnings
from pathlib import Path

import numpy as np
import pytest
from cases import BAD, MORE, pendulum, to_toml
from conftest import MIMO, seed_dict

from l1sym import L1symError, loads_config
from l1sym.cli import main

GLIDER = open(os.path.join(os.path.dirname(__file__), "..", "analysis", "cases", "glider_descent.toml")).read()
SPEC = """laws = ["dcgain"]
draws = 2
seed = 1
t_final = 0.2
[random]
f1 = {uniform = [-0.1, 0.1]}
"""


def cfg(**tables) -> str:
    """The seed case as TOML with some tables changed (a value None removes the key)."""
    name = tables.pop("name", None)
    d = seed_dict(**tables)
    if name is not None:
        d["name"] = name
    d = {k: ({kk: vv for kk, vv in v.items() if vv is not None} if isinstance(v, dict) else v) for k, v in d.items()}
    return to_toml(d)


def raw(text: str) -> str:
    """The seed case's TOML with ``text`` replacing lines (key = value) in place, for values to_toml cannot write."""
    out = cfg(simulation={"t_final": 1.0})
    for line in text.strip().splitlines():
        key = line.split("=")[0].strip()
        out = re.sub(rf"^{re.escape(key)} = .*$", line, out, count=1, flags=re.M)
    return out


def mimo(**changes) -> str:
    d = copy.deepcopy(MIMO)
    for table, values in changes.items():
        d[table] = {**d.get(table, {}), **values}
    return to_toml(d)


def glider(old: str, new: str) -> str:
    assert old in GLIDER
    return GLIDER.replace(old, new, 1)


# (id, files {name: text}, argv (config.toml / spec.toml are the files), message regex, setup)
CASES: list[tuple] = []


def case(what, argv, message, files=None, setup=None, api=None):
    CASES.append((what, files or {}, argv, message, setup, api))


# -- the earlier catalogues, through the command line ---------------------------------------------------------
for _what, _changes, _message in BAD:
    case(
        f"foundation: {_what}",
        ["simulate", "config.toml", "--json", "out.json"],
        _message.replace("in config;", r"in \S+;"),
        {"config.toml": cfg(**_changes)},
        api="simulate",
    )
for _what, _changes, _message, _command in MORE:
    case(
        f"reliability: {_what}",
        [_command, "config.toml", "--json", "out.json"],
        _message,
        {"config.toml": cfg(**_changes)},
        api=_command,
    )

# -- ranges with their reasons ----------------------------------------------------------------------------------
for _field, _value, _message in [
    ("controller.Ts", 1e-320, r"controller.Ts must be in \[1e-07, 10\] s"),
    ("controller.Ts", 100.0, r"controller.Ts must be in \[1e-07, 10\] s"),
    ("simulation.t_final", 1e308, r"simulation.t_final must be in \(0, 1e\+09\] s"),
    ("controller.omega_matched", 1e308, r"controller.omega_matched must be in \[1e-06, 1e\+07\] rad/s"),
    ("controller.omega_unmatched", 1e-9, r"controller.omega_unmatched must be in \[1e-06, 1e\+07\] rad/s"),
    ("reference.amplitude", 1e7, r"reference.amplitude must have magnitude <= 1e\+06"),
    ("uncertainty.f1", 1e9, r"uncertainty.f1 must have magnitude <= 1e\+06"),
    ("uncertainty.f2", -1e9, r"uncertainty.f2 must have magnitude <= 1e\+06"),
    ("uncertainty.input_gain", 1e4, r"uncertainty.input_gain: entries must have magnitude <= 1000"),
    ("uncertainty.input_delay", 1e4, r"uncertainty.input_delay must be in \[0, 1000\] s"),
    ("simulation.x0", [1e7, 0.0], r"simulation.x0: entries must have magnitude <= 1e\+06"),
    ("simulation.substeps", 100000, r"simulation.substeps must be a whole number in \[1, 10000\]; got 100000"),
    ("controller.filter_order", 9, r"controller.filter_order must be a whole number in \[1, 8\]; got 9"),
    ("plant.B_1", [[1e10], [0.0]], r"plant.B_1: entries must have magnitude <= 1e\+09"),
    ("reference.t0", 1e10, r"reference.t0 must be in \[0, 1e\+09\] s"),
    ("controller.L_p", [[-1e10, 0.0], [0.0, -1.0]], r"controller.L_p: entries must have magnitude <= 1e\+09"),
]:
    _table, _key = _field.split(".")
    case(
        f"range: {_field} = {_value!r}",
        ["simulate", "config.toml"],
        _message,
        {"config.toml": cfg(**{_table: {_key: _value}})},
        api="simulate",
    )
case(
    "range: t_final shorter than one sample",
    ["simulate", "config.toml"],
    r"simulation.t_final \(0.0005 s\) must cover at least one sample period",
    {"config.toml": cfg(simulation={"t_final": 5e-4})},
)
case(
    "range: name of 300 characters",
    ["simulate", "config.toml"],
    r"name must be at most 200 printable characters",
    {"config.toml": cfg(name="x" * 300)},
    api="simulate",
)
case(
    "range: baseline pole of 1e8",
    ["check", "config.toml"],
    r"plant.baseline_poles\[0\]: entries must have magnitude",
    {"config.toml": cfg(plant={"A_m": None, "A_p": [[0.0, 1.0], [0.0, 0.0]], "baseline_poles": [-1e8, -2.0]})},
)
case(
    "range: a 200-state plant",
    ["check", "config.toml"],
    r"\[plant\] has 200 states; l1sym serves at most 150",
    {
        "config.toml": cfg(
            plant={
                "A_m": np.diag(-np.arange(1.0, 201.0)).tolist(),
                "B_1": [[1.0]] + [[0.0]] * 199,
                "C": [[1.0] + [0.0] * 199],
            }
        )
    },
)

# -- numbers are numbers ------------------------------------------------------------------------------------------
for _field, _value, _message in [
    ("controller.Ts", True, r"controller.Ts must be a number; got bool True"),
    ("controller.omega_matched", True, r"controller.omega_matched must be a number; got bool True"),
    ("plant.A_m", [[True, -50.0], [1.0, 0.0]], r"plant.A_m must be a matrix of real numbers; got bool True"),
    ("plant.A_m", [["-10", -50.0], [1.0, 0.0]], r"plant.A_m must be a matrix of real numbers; got the string '-10'"),
    ("uncertainty.f2", [True], r"uncertainty.f2\[0\] must be a number or an expression string; got True"),
    ("reference.amplitude", [True], r"reference.amplitude\[0\] must be a number or an expression string; got True"),
    ("simulation.x0", [True, 0.0], r"simulation.x0 must be a matrix of real numbers; got bool True"),
    ("controller.filter_order", 1.0, r"controller.filter_order must be a whole number >= 1; got 1.0"),
    ("simulation.substeps", 2.5, r"simulation.substeps must be a whole number >= 1; got float 2.5"),
    ("uncertainty.input_delay", True, r"uncertainty.input_delay must be a number; got bool True"),
    ("uncertainty.input_gain", True, r"uncertainty.input_gain must be a matrix of real numbers; got bool True"),
    ("reference.t0", "soon", r"reference.t0 must be a number; got the string 'soon'"),
    ("name", 3, r"name must be a non-empty string; got 3"),
    ("controller.law", 1, r"controller.law must be one of .*; got 1"),
    ("simulation.integrator", True, r"simulation.integrator must be one of auto, exact-zoh, rk4, cvodes; got True"),
]:
    if _field == "name":
        case("type: name a number", ["simulate", "config.toml"], _message, {"config.toml": cfg(name=_value)})
        continue
    _table, _key = _field.split(".")
    case(
        f"type: {_field} = {_value!r}",
        ["simulate", "config.toml"],
        _message,
        {"config.toml": cfg(**{_table: {_key: _value}})},
        api="simulate",
    )
case(
    "type: Ts = inf (TOML inf)",
    ["simulate", "config.toml"],
    r"controller.Ts must be finite; got inf",
    {"config.toml": raw("Ts = inf")},
)
case(
    "type: t_final = nan (TOML nan)",
    ["simulate", "config.toml"],
    r"simulation.t_final must be finite; got nan",
    {"config.toml": raw("t_final = nan")},
)
case(
    "type: a table where a number goes",
    ["simulate", "config.toml"],
    r"controller.Ts must be a number; got dict",
    {"config.toml": raw("Ts = {a = 1}")},
)
case(
    "type: [controller] a number",
    ["simulate", "config.toml"],
    r"\[controller\] must be a table; got 3",
    {"config.toml": "name = 'x'\ncontroller = 3\n[plant]\nA_m = [[-1.0]]\nB_1 = [[1.0]]\nC = [[1.0]]\n"},
)
case("type: not TOML", ["check", "config.toml"], r"config.toml is not valid TOML", {"config.toml": "[plant\nA_m ="})
case("type: binary config file", ["check", "config.toml"], r"cannot read config file", {"config.toml": "\udcff"})

# -- expressions ---------------------------------------------------------------------------------------------------
for _what, _expr, _message in [
    ("division by zero", "1/0", r"uncertainty.f1: division by zero in '1/0'"),
    ("overflowing constant", "10**400", r"uncertainty.f1: a constant in '10\*\*400' overflows"),
    ("wrong argument count", "sin(1, 2)", r"uncertainty.f1: sin\(\) takes 1 argument; got 2"),
    ("too few arguments", "atan2(t)", r"uncertainty.f1: atan2\(\) takes 2 arguments; got 1"),
    ("nesting too deep", "(" * 80 + "t" + ")" * 80, r"uncertainty.f1: an expression may nest at most 60 brackets deep"),
    ("too long", "+".join(["t"] * 1500), r"uncertainty.f1: an expression must be at most 2000 characters"),
    ("too many terms", "+".join(["t"] * 990), r"uncertainty.f1: an expression may have at most 2000 terms"),
    ("empty", "", r"uncertainty.f1 must be an expression; got an empty string"),
    ("a complex constant", "(-1)**0.5", r"uncertainty.f1: a constant in '\(-1\)\*\*0.5' is complex"),
    ("log of zero", "log(0)", r"uncertainty.f1: log\(\) of a constant is not finite"),
    ("a lambda", "lambda: 1", r"uncertainty.f1: Lambda is not allowed"),
    ("an attribute", "t.real", r"uncertainty.f1: Attribute is not allowed"),
    ("a keyword argument", "sin(x=t)", r"uncertainty.f1: keyword arguments are not allowed"),
    ("x unindexed", "x + 1", r"uncertainty.f1: use x\[i\] for a state"),
    ("x indexed by a float", "x[0.5]", r"uncertainty.f1: x must be indexed by a whole number"),
]:
    case(
        f"expression: {_what}",
        ["simulate", "config.toml"],
        _message,
        {"config.toml": cfg(uncertainty={"f1": _expr})},
        api="simulate",
    )
for _field, _expr, _message in [
    ("uncertainty.f1", "1/(t-0.5)", r"uncertainty.f1 is not finite at t = 0.5 s"),
    ("uncertainty.f2", "log(t-5)", r"uncertainty.f2 is not finite at t = 0 s"),
    ("uncertainty.f1", "sqrt(-1-t)", r"uncertainty.f1 is not finite at t = 0 s"),
    ("reference.signal", "1/(t-1)", r"reference.signal '1/\(t-1\)' is not finite at t = 1 s"),
    ("uncertainty.input_gain", "1/(t-0.25)", r"uncertainty.input_gain is not finite at t = 0.25 s"),
]:
    _table, _key = _field.split(".")
    case(
        f"expression: {_field} = {_expr} not finite at a sample",
        ["simulate", "config.toml", "--json", "o.json"],
        _message,
        {"config.toml": cfg(**{_table: {_key: _expr}}, simulation={"t_final": 2.0})},
        api="simulate",
    )

# -- command-line arguments -----------------------------------------------------------------------------------------
for _what, _argv, _message in [
    ("unknown subcommand", ["simulat"], r"l1sym: error: argument command: invalid choice: 'simulat'"),
    (
        "unknown option",
        ["simulate", "--jsn", "x.json"],
        r"l1sym: error: unrecognized arguments: --jsn \(see l1sym --help\)",
    ),
    ("unknown law", ["simulate", "--law", "dcgian"], r"argument --law: invalid choice: 'dcgian'"),
    ("empty law list", ["margins", "--laws", ","], r"argument --laws: expected a comma-separated list of laws"),
    ("unknown law in a list", ["check", "--laws", "dcgain,orignal"], r"argument --laws: unknown law 'orignal'"),
    ("decimate zero", ["simulate", "--decimate", "0"], r"argument --decimate: expected a whole number >= 1; got 0"),
    ("decimate not a number", ["simulate", "--decimate", "two"], r"argument --decimate: expected a whole number >= 1"),
    ("at-time infinite", ["check", "--at-time", "inf"], r"argument --at-time: expected a finite number; got 'inf'"),
    ("at-state not numbers", ["margins", "--at-state", "a,b"], r"argument --at-state: expected numbers"),
    (
        "at-state wrong length",
        ["check", "--at-state", "1,2,3"],
        r"--at-state must have 2 entries \(the plant's states\)",
    ),
    ("at on an LTI config", ["check", "--at", "5"], r"--at is for a scheduled config"),
    # issue 26: --plot x.jpg was written with PNG bytes (and x.svg too: now SVG)
    (
        "plot named .jpg",
        ["simulate", "--plot", "x.jpg"],
        r"--plot 'x.jpg' names a .jpg image; plots are written as PNG",
    ),
    ("plot named .EPS", ["margins", "--plot", "x.EPS"], r"--plot 'x.EPS' names a .eps image"),
    # issue 26: a state no run can reach was analysed (check exit 0) or crashed the margins (exit 3)
    (
        "at-state 1e300 (check)",
        ["check", "--at-state", "1e300,0"],
        r"--at-state: entries must have magnitude <= 1e\+06",
    ),
    ("at-state 1e300 (margins)", ["margins", "--at-state", "1e300,0"], r"--at-state: entries must have magnitude"),
    ("prefix with a newline", ["codegen", "--out", "gen", "--prefix", "l1\n"], r"--prefix must be a C identifier"),
    ("prefix too long", ["codegen", "--out", "gen", "--prefix", "a" * 17], r"--prefix must be a C identifier"),
    ("prefix a C keyword", ["codegen", "--out", "gen", "--prefix", "double"], r"--prefix must be a C identifier"),
    ("unknown real", ["codegen", "--out", "gen", "--real", "half"], r"argument --real: invalid choice: 'half'"),
    ("unknown target", ["codegen", "--out", "gen", "--target", "cortex-m3"], r"argument --target: invalid choice"),
    ("codegen without --out", ["codegen"], r"the following arguments are required: --out"),
    (
        "workers zero",
        ["sweep", "--spec", "spec.toml", "--workers", "0"],
        r"argument --workers: expected a whole number >= 1",
    ),
    ("draws zero", ["sweep", "--spec", "spec.toml", "--draws", "0"], r"argument --draws: expected a whole number >= 1"),
    (
        "connect timeout negative",
        [
            "sweep",
            "--spec",
            "spec.toml",
            "--executor",
            "dask",
            "--scheduler",
            "tcp://127.0.0.1:1",
            "--connect-timeout",
            "-1",
        ],
        r"--connect-timeout must be in \(0, 3600\]",
    ),
    ("missing config file", ["check", "nope.toml"], r"config file 'nope.toml' does not exist"),
    ("config is a directory", ["check", "."], r"config file '.' is not a regular file"),
    ("missing sweep spec", ["sweep", "--spec", "nope.toml"], r"sweep spec 'nope.toml' does not exist"),
    (
        "unknown study",
        [
            "report",
            "--analysis",
            os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "analysis"),
            "--only",
            "nope",
        ],
        r"unknown study 'nope'",
    ),
    ("report without analysis folder", ["report", "--analysis", "none"], r"no study directory 'none'"),
]:
    case(f"argument: {_what}", _argv, _message, {"spec.toml": SPEC})
case(
    "argument: --at outside the schedule",
    ["margins", "glider.toml", "--at", "12"],
    r"--at must be a value of p in the design's range \[4, 8\]; got 12",
    {"glider.toml": GLIDER},
)


# -- output targets ---------------------------------------------------------------------------------------------------
def _fifo(tmp):
    os.mkfifo(tmp / "pipe")


def _readonly(tmp):
    (tmp / "ro").mkdir()
    os.chmod(tmp / "ro", 0o555)


def _users_makefile(tmp):
    (tmp / "gen").mkdir()
    (tmp / "gen" / "Makefile").write_text("all:\n\techo mine\n")


def _users_makefile_naming_l1sym(tmp):  # a Makefile that mentions l1sym is still the user's, not one l1sym generated
    (tmp / "gen").mkdir()
    (tmp / "gen" / "Makefile").write_text(
        "# My own Makefile for the l1sym experiments, generated by l1sym? no\nall:\n\techo mine\n"
    )


def _users_example_with_a_copied_marker(tmp):
    (tmp / "gen").mkdir()
    (tmp / "gen" / "l1_example.c").write_text(
        "int main(void) { return 0; }\n/* l1sym-generated sha256=" + "ab" * 32 + " */\n"
    )


def _links_to_config(tmp):
    os.symlink("config.toml", tmp / "link.toml")
    os.link(tmp / "config.toml", tmp / "hard.toml")
    (tmp / "sub").mkdir()


def _config_in_gen(tmp):
    (tmp / "gen").mkdir()
    (tmp / "gen" / "Makefile").write_text(cfg())


def _studies(tmp):
    (tmp / "ana").mkdir()
    (tmp / "ana" / "ok.py").write_text("def run(out_dir):\n    return out_dir\n")
    (tmp / "ana" / "binary.py").write_bytes(b"\xff\xfe def run(out_dir): pass\n")
    (tmp / "notadir.txt").write_text("x")


# an output that is an input (however it is named) is refused, every command and option
for _what, _argv in [
    ("simulate --json the config", ["simulate", "config.toml", "--json", "config.toml"]),
    ("simulate --npz the config by a relative path", ["simulate", "config.toml", "--npz", "sub/../config.toml"]),
    ("check --plot a symlink to the config", ["check", "config.toml", "--plot", "link.toml"]),
    ("check --json the config through a symlink", ["check", "link.toml", "--json", "config.toml"]),
    ("margins --json a hard link of the config", ["margins", "config.toml", "--json", "hard.toml"]),
    ("sweep --json the config", ["sweep", "config.toml", "--spec", "spec.toml", "--json", "config.toml"]),
    ("sweep --csv the spec", ["sweep", "config.toml", "--spec", "spec.toml", "--csv", "./spec.toml"]),
    ("sweep --plot the spec by its absolute path", ["sweep", "config.toml", "--spec", "spec.toml", "--plot", "@ABS@"]),
]:
    case(
        f"output is an input: {_what}",
        _argv,
        r"is the (config file|sweep spec) this command reads; an output must "
        r"not overwrite an input",
        {"config.toml": cfg(), "spec.toml": SPEC},
        setup=_links_to_config,
    )
case(
    "output is an input: codegen --force over the config in --out",
    ["codegen", "gen/Makefile", "--out", "gen", "--force"],
    r"--out 'gen/Makefile' is the config file this command reads",
    setup=_config_in_gen,
)
for _what, _argv, _message in [  # report: a bad --out, --analysis or output path is refused before any study runs
    (
        "--out a file",
        ["report", "--analysis", "ana", "--out", "notadir.txt"],
        r"--out 'notadir.txt' exists and is a file",
    ),
    ("--out /dev/full", ["report", "--analysis", "ana", "--out", "/dev/full"], r"exists and is a character device"),
    (
        "--out the study folder",
        ["report", "--analysis", "ana", "--out", "ana"],
        r"is the study folder --analysis 'ana'",
    ),
    ("--out inside the study folder", ["report", "--analysis", "ana", "--out", "ana/rep"], r"or inside it"),
    (
        "a study that is not UTF-8",
        ["report", "--analysis", "ana", "--out", "rep"],
        r"study 'ana/binary.py' is not a readable Python file",
    ),
]:
    case(f"report: {_what}", _argv, _message, setup=_studies)


def _alpha(tmp):
    """A study (ana2/alpha.py) that writes alpha.md and alpha.png."""
    (tmp / "ana2").mkdir()
    (tmp / "ana2" / "alpha.py").write_text(
        "from pathlib import Path\n\n\ndef run(out_dir, full=False):\n"
        "    (Path(out_dir) / 'alpha.png').write_bytes(b'png')\n"
        "    (Path(out_dir) / 'alpha.md').write_text('# Alpha\\n')\n"
        "    return Path(out_dir) / 'alpha.md'\n"
    )
    (tmp / "rep").mkdir()


def _fifo_report(tmp):
    _alpha(tmp)
    os.mkfifo(tmp / "rep" / "alpha.md")


def _directory_index(tmp):
    _alpha(tmp)
    (tmp / "rep" / "README.md").mkdir()


def _projects_readme(tmp):
    _alpha(tmp)
    (tmp / "README.md").write_text("# My project\n\nNot an index of reports.\n")


def _directory_figure(tmp):  # a name no study declares: found when the studies are done, before any rename
    _alpha(tmp)
    (tmp / "rep" / "alpha.png").mkdir()


for _what, _argv, _message, _setup in [  # issue 26: odd entries under --out; every target checked, nothing moved
    ("--out holds a FIFO named like a report", ["report", "--analysis", "ana2", "--out", "rep"], None, _fifo_report),
    (
        "--out holds a directory named like the index",
        ["report", "--analysis", "ana2", "--out", "rep"],
        r"--out 'rep/README.md' exists and is a directory",
        _directory_index,
    ),
    (
        "--out . where the project's README.md is",
        ["report", "--analysis", "ana2", "--out", "."],
        r"--out '.' has a README.md that l1sym report did not write",
        _projects_readme,
    ),
    (
        "--out holds a directory named like a study's figure",
        ["report", "--analysis", "ana2", "--out", "rep"],
        r"--out 'rep/alpha.png' exists and is a directory",
        _directory_figure,
    ),
]:
    case(f"report: {_what}", _argv, _message or r"--out 'rep/alpha.md' exists and is a FIFO", setup=_setup)

for _what, _argv, _message, _setup in [
    (
        "--json /dev/full",
        ["simulate", "--json", "/dev/full"],
        r"--json '/dev/full' exists and is a character device",
        None,
    ),
    ("--json a directory", ["simulate", "--json", "."], r"--json '.' exists and is a directory", None),
    ("--plot a directory", ["simulate", "--plot", "."], r"--plot '.' exists and is a directory", None),
    ("--json a FIFO", ["simulate", "--json", "pipe"], r"--json 'pipe' exists and is a FIFO", _fifo),
    (
        "--json in a missing folder",
        ["simulate", "--json", "nowhere/run.json"],
        r"its folder '.*nowhere' does not exist",
        None,
    ),
    (
        "--json through a missing folder and ..",
        ["check", "--json", "sub/../c.json"],
        r"--json 'sub/../c.json': its folder 'sub/..' does not exist",
        None,
    ),
    (
        "--json and --plot the same file",
        ["simulate", "--json", "x", "--plot", "x"],
        r"--plot 'x' is also another output",
        None,
    ),
    (
        "--csv /dev/full",
        ["sweep", "--spec", "spec.toml", "--csv", "/dev/full"],
        r"--csv '/dev/full' exists and is a character device",
        None,
    ),
    ("--npz a directory", ["simulate", "--npz", "."], r"--npz '.' exists and is a directory", None),
    (
        "codegen --out a file",
        ["codegen", "--out", "spec.toml"],
        r"--out 'spec.toml' exists and is not a directory",
        None,
    ),
    (
        "codegen over a user's Makefile",
        ["codegen", "--out", "gen"],
        r"holds Makefile, which l1sym did not generate .*; pass --force",
        _users_makefile,
    ),
    (
        "codegen over a user's Makefile that mentions l1sym",
        ["codegen", "--out", "gen"],
        r"holds Makefile, which l1sym did not generate .*; pass --force",
        _users_makefile_naming_l1sym,
    ),
    (
        "codegen over a user's file with a copied marker",
        ["codegen", "--out", "gen"],
        r"holds l1_example.c, which l1sym did not generate .*; pass --force",
        _users_example_with_a_copied_marker,
    ),
    ("--json NUL in the name", ["simulate", "--json", "a\0b"], r"--json must be a file name", None),
]:
    case(f"output: {_what}", _argv, _message, {"spec.toml": SPEC}, setup=_setup)
if os.geteuid() != 0:  # root writes into a read-only folder anyway
    case(
        "output: --json in a read-only folder",
        ["check", "--json", "ro/c.json"],
        r"its folder '.*ro' is not writable",
        {},
        setup=_readonly,
    )

# -- sweep specs --------------------------------------------------------------------------------------------------------
for _what, _spec, _message in [
    ("draws true", 'laws = ["dcgain"]\ndraws = true\n', r"draws must be a whole number >= 1; got True"),
    ("draws 1e9", 'laws = ["dcgain"]\ndraws = 1000000000\n', r"draws must be at most 1e\+07 per grid point"),
    ("seed negative", 'laws = ["dcgain"]\nseed = -1\n', r"seed must be a whole number in \[0, .*\]; got -1"),
    ("batch zero", 'laws = ["dcgain"]\nbatch = 0\n', r"batch must be a whole number in \[1, 1024\]; got 0"),
    ("t_final a string", 'laws = ["dcgain"]\nt_final = "long"\n', r"t_final must be a number; got the string 'long'"),
    ("t_final infinite", 'laws = ["dcgain"]\nt_final = inf\n', r"t_final must be finite; got inf"),
    ("f1 true", 'laws = ["dcgain"]\n[random]\nf1 = true\n', r"random.f1 must be a number or one of"),
    (
        "normal delay",
        'laws = ["dcgain"]\n[random]\ninput_delay = {normal = [0.001, 0.001]}\n',
        r"random.input_delay: a normal distribution can draw a value below 0",
    ),
    (
        "negative delay range",
        'laws = ["dcgain"]\n[random]\ninput_delay = {uniform = [-0.001, 0.002]}\n',
        r"random.input_delay draws values in \[-0.001, 0.002\]; they must lie in \[0, 1000\]",
    ),
    (
        "negative delay choice",
        'laws = ["dcgain"]\n[random]\ninput_delay = {choice = [0.0, -0.1]}\n',
        r"random.input_delay draws values in \[-0.1, 0\]",
    ),
    (
        "huge gain draws",
        'laws = ["dcgain"]\n[random]\ninput_gain = {uniform = [0.5, 1e6]}\n',
        r"random.input_gain draws values in \[0.5, 1e\+06\]",
    ),
    (
        "a boolean in a distribution",
        'laws = ["dcgain"]\n[random]\nf1 = {uniform = [true, 1.0]}\n',
        r"random.f1.uniform must be a matrix of real numbers; got bool True",
    ),
    (
        "grid too large",
        'laws = ["dcgain"]\n[grid]\nomega_matched = ['
        + ", ".join(str(10.0 + i) for i in range(101))
        + "]\nomega_unmatched = ["
        + ", ".join(str(10.0 + i) for i in range(101))
        + "]\n",
        r"the grid has 10201 points \(the product of its lists\); at most 10000 are run",
    ),
    ("grid Ts zero", 'laws = ["dcgain"]\n[grid]\nTs = [0.0]\n', r"grid.Ts values must be > 0"),
    ("grid Ts subnormal", 'laws = ["dcgain"]\n[grid]\nTs = [1e-320]\n', r"grid.Ts must be in \[1e-07, 10\] s"),
    (
        "grid omega a string",
        'laws = ["dcgain"]\n[grid]\nomega_matched = ["fast"]\n',
        r"grid.omega_matched must be a matrix of real numbers",
    ),
    (
        "grid filter order 1.5",
        'laws = ["dcgain"]\n[grid]\nfilter_order = [1.5]\n',
        r"grid.filter_order values must be whole numbers",
    ),
    ("unknown law", 'laws = ["dcgian"]\n', r"did you mean 'dcgain'"),
    ("unknown key", 'laws = ["dcgain"]\ndrawz = 3\n', r"unknown key 'drawz' in sweep spec; did you mean 'draws'\?"),
    (
        "random A_m a list",
        'laws = ["dcgain"]\n[random]\nA_m = [{uniform = [0.9, 1.1]}]\n',
        r"random.A_m must be one distribution",
    ),
    (
        "a sweep of a day",
        'laws = ["dcgain", "original"]\ndraws = 10000000\nt_final = 10.0\n',
        r"the sweep is 2e\+07 runs of 10001 samples \(2e\+11 sample-runs",
    ),
    ("not TOML", "laws = [", r"spec.toml is not valid TOML"),
]:
    case(f"sweep spec: {_what}", ["sweep", "--spec", "spec.toml", "--json", "s.json"], _message, {"spec.toml": _spec})
case(
    "sweep: more distributions than entries",
    ["sweep", "--spec", "spec.toml"],
    r"random.f2 lists 2 distributions; the plant has 1 entries",
    {"spec.toml": SPEC + "f2 = [{uniform = [0.0, 0.1]}, {uniform = [0.0, 0.1]}]\n"},
)
case(
    "sweep: dask without a scheduler",
    ["sweep", "--spec", "spec.toml", "--executor", "dask"],
    r"--executor 'dask' needs a scheduler address \(e.g. tcp://127.0.0.1:8786\)",
    {"spec.toml": SPEC},
)
case(
    "sweep: a malformed scheduler address",
    ["sweep", "--spec", "spec.toml", "--executor", "dask", "--scheduler", "127.0.0.1::::"],
    r"--scheduler must be an address such as tcp://",
    {"spec.toml": SPEC},
)
for _scheme in ("tls", "ucx", "inproc"):  # schemes Dask cannot reach here: refused by name, not its TypeError
    case(
        f"sweep: a {_scheme}:// scheduler",
        [
            "sweep",
            "--spec",
            "spec.toml",
            "--executor",
            "dask",
            "--scheduler",
            f"{_scheme}://127.0.0.1:1",
            "--connect-timeout",
            "2",
            "--quiet",
        ],
        r"the command line reaches a scheduler by tcp:// or ws:// only",
        {"spec.toml": SPEC},
    )
case(
    "sweep: an unreachable scheduler",
    [
        "sweep",
        "--spec",
        "spec.toml",
        "--executor",
        "dask",
        "--scheduler",
        "tcp://127.0.0.1:1",
        "--connect-timeout",
        "2",
        "--quiet",
    ],
    r"--scheduler tcp://127.0.0.1:1: no Dask scheduler answered within 2 s",
    {"spec.toml": SPEC},
)
# issue 26: an address Dask cannot parse or a port out of range was reported as a timeout or as "not a Dask
# scheduler"; --scheduler without --executor dask was ignored (the sweep ran on processes, exit 0)
_DASK = ["sweep", "--spec", "spec.toml", "--executor", "dask", "--connect-timeout", "1", "--quiet", "--scheduler"]
case(
    "sweep: a scheduler address of two ports",
    [*_DASK, "tcp://h:87:86"],
    r"--scheduler must be an address such as tcp://127.0.0.1:8786 \(scheme://host:port\); got 'tcp://h:87:86'",
    {"spec.toml": SPEC},
)
case(
    "sweep: a scheduler port beyond 65535",
    [*_DASK, "tcp://127.0.0.1:99999"],
    r"--scheduler 'tcp://127.0.0.1:99999': port 99999 is not a TCP port \(1 to 65535\)",
    {"spec.toml": SPEC},
)
case(
    "sweep: a scheduler address with a path",
    [*_DASK, "tcp://127.0.0.1:8786/status"],
    r"--scheduler must be an address such as tcp://",
    {"spec.toml": SPEC},
)
_WR = (Path(__file__).resolve().parents[1] / "analysis" / "cases" / "wing_rock.toml").read_text()
_WR_DOUBLE = re.sub(r"(?m)^dynamics = .*$", 'dynamics = ["p", "L_delta*delta_a"]', _WR)
for _trim, _words in (  # issue 26: CasADi's rootfinder assertion, exit 3
    ('{phi = "free", p = "free", delta_a = 0.0}', r"no derivative depends on phi; d\(p\)/dt depends on none of them"),
    ('{phi = "free", p = 0.0, delta_a = "free"}', r"no derivative depends on phi; d\(phi\)/dt depends on none"),
):
    case(
        f"nonlinear: a structurally singular trim {_trim}",
        ["check", "wr.toml"],
        r"plant.trim: the free values .* cannot all be solved for: the trim equations are structurally singular in "
        r"them \(structural rank 1 of 2; " + _words,
        {"wr.toml": re.sub(r"(?m)^trim = .*$", "trim = " + _trim, _WR_DOUBLE)},
    )
case(  # issue 26: a trim solved beyond the divergence bound ran and was reported DIVERGED (exit 0)
    "nonlinear: a trim solved to 1e8",
    ["simulate", "wr.toml"],
    r"plant.trim.phi is solved to 1e\+08: its magnitude must be <= 1e\+06, as a given trim value's",
    {
        "wr.toml": re.sub(
            r"(?m)^dynamics = .*$",
            'dynamics = ["p", "-(phi - 1e8) - p + L_delta*delta_a"]',
            re.sub(r"(?m)^trim = .*$", 'trim = {phi = "free", p = 0.0, delta_a = 0.0}', _WR),
        )
    },
)
case(  # issue 26: the wing rock was "LTI"
    "nonlinear: --at on a plant without a schedule",
    ["margins", "wr.toml", "--at", "1"],
    r"--at is for a scheduled config .*; 'wing-rock' has none \(a nonlinear plant, linearised at its trim\)",
    {"wr.toml": (Path(__file__).resolve().parents[1] / "analysis" / "cases" / "wing_rock.toml").read_text()},
)
_KINKED = """name = "kinked"
[plant]
states = ["phi", "p"]
inputs = ["u"]
outputs = ["phi"]
dynamics = ["p", "-phi - p + TERM + u"]
trim = {phi = 0.0, p = 0.0, u = "free"}
baseline_poles = [-2.0, -3.0]
[controller]
law = "dcgain"
Ts = 0.01
omega_matched = 20.0
omega_unmatched = 20.0
[simulation]
t_final = 0.5
"""
for _term, _cmd, _words in (  # issue 26: CasADi's simplification hid IEEE NaN (0*log(0) = NaN, 0/0 = NaN)
    (
        "0*log(phi)",
        "simulate",
        r"plant.dynamics\[1\] = '-phi - p \+ 0\*log\(phi\) \+ u' is not defined at the trim "
        r"\(phi = 0, p = 0, u = 0\): as written it is nan there \(CasADi's graph simplifies it",
    ),
    ("phi/phi", "check", r"plant.dynamics\[1\] = '-phi - p \+ phi/phi \+ u' is not defined at the trim"),
    # issue 26: "no equilibrium found ... residual = 0" for a trim that is one, with an infinite derivative
    (
        "sqrt(phi)",
        "margins",
        r"the Jacobian dF/dx of the plant is not finite at the trim \(entry \(2, 1\): "
        r"d\(p'\)/d\(phi\) = inf \(plant.dynamics\[1\] = '-phi - p \+ sqrt\(phi\) \+ u'\)\): the expressions are not "
        r"differentiable there",
    ),
    # issue 26: abs at its corner was linearised with slope 0 and no word
    (
        "abs(phi)",
        "check",
        r"the operating point is on a kink: abs\(x\[0\]\) is at its corner at x = \[0, 0\], t = 0 s, "
        r"where d x'\[1\]/d x\[0\] is -7 on one side and -5 on the other; the loop is not differentiable there",
    ),
    ("max(phi, 0)", "margins", r"the operating point is on a kink: max\(x\[0\],0\) is at its corner"),
):
    case(f"nonlinear: {_term} at the trim", [_cmd, "k.toml"], _words, {"k.toml": _KINKED.replace("TERM", _term)})
_SEED_TEXT = (Path(__file__).resolve().parents[1] / "l1sym" / "data" / "seed_siso.toml").read_text()
for _old, _new, _words in (  # issue 26: accepted, CasADi having made 0*log(t) 0 and x/x 1
    (
        "f1 = 0.05",
        'f1 = "0.05 + 0*log(t)"',
        r"uncertainty.f1 = '0.05 \+ 0\*log\(t\)' is not defined at t = 0 s: as "
        r"written it is nan there",
    ),
    (
        "f2 = 0.001",
        'f2 = "0.001*x[0]/x[0]"',
        r"uncertainty.f2 = '0.001\*x\[0\]/x\[0\]' is not defined at t = 0 s "
        r"\(at the initial state\)",
    ),
):
    assert _old in _SEED_TEXT
    case(
        f"signals: {_new} not defined as written",
        ["simulate", "s.toml"],
        _words,
        {"s.toml": _SEED_TEXT.replace(_old, _new)},
    )
case(  # issue 26: accepted (CasADi: 0*log(t) is 0)
    "schedule: p + 0*log(t)",
    ["simulate", "glider.toml"],
    r"schedule.p = '8.0 - 0.1\*t \+ 0\*log\(t\)' is not defined at t = 0 s",
    {"glider.toml": glider('p = "8.0 - 0.1*t"', 'p = "8.0 - 0.1*t + 0*log(t)"')},
)
_rng = np.random.default_rng(1)
_A40 = _rng.normal(size=(40, 40)) / np.sqrt(40)
_B40, _C40 = _rng.normal(size=(40, 1)), _rng.normal(size=(1, 40))
case(  # issue 26: reported as "A_m must be Hurwitz"
    "baseline: 40 poles placed with one input",
    ["check", "p40.toml"],
    r"plant.baseline_poles cannot be placed accurately with \(A_p, B_1\): scipy's place_poles returned a gain "
    r"\(norm .*\) whose closed loop A_p - B_1 k_x has an eigenvalue at .* instead of the 40 asked for \(placing "
    r"40 poles with 1 input\(s\) is ill-conditioned",
    {
        "p40.toml": to_toml(
            {
                "name": "p40",
                "plant": {
                    "A_p": _A40.tolist(),
                    "B_1": _B40.tolist(),
                    "C": _C40.tolist(),
                    "baseline_poles": [-1.0 - 0.5 * i for i in range(40)],
                },
                "controller": {"law": "dcgain", "Ts": 0.001, "omega_matched": 30.0, "omega_unmatched": 30.0},
            }
        )
    },
)
case(  # issue 26: simulate refused it, the sweep kept t = 0 alone of every run
    "sweep: --decimate 1e9",
    ["sweep", "--spec", "spec.toml", "--quiet", "--decimate", "1000000000"],
    r"--decimate 1000000000 keeps only t = 0 of the run's 201 samples: it must be below 201",
    {"spec.toml": SPEC},
)
case(
    "sweep: --scheduler without --executor dask",
    ["sweep", "--spec", "spec.toml", "--quiet", "--scheduler", "tcp://127.0.0.1:8786"],
    r"--scheduler is for executor 'dask'; with executor 'process' the sweep would not use it",
    {"spec.toml": SPEC},
)

# -- scheduled configs ---------------------------------------------------------------------------------------------------
case(
    "schedule: p leaves the table during the run",
    ["simulate", "glider.toml"],
    r"schedule.p = 3.9999 at t = 39.961 s is outside the table \[4, 8\]",
    {"glider.toml": glider('p = "8.0 - 0.1*t"', 'p = "8.0 - 0.1001*t"')},
)
case(
    "schedule: a range beyond the table",
    ["check", "glider.toml"],
    r"schedule.range \[2.0, 8.0\] leaves the table",
    {"glider.toml": glider("[schedule]\n", "[schedule]\nrange = [2.0, 8.0]\n")},
)
case(
    "schedule: a bad variable name",
    ["check", "glider.toml"],
    r"schedule.variable must be a name",
    {"glider.toml": glider("[schedule]\n", '[schedule]\nvariable = "Mach number"\n')},
)
case(
    "schedule: p not finite",
    ["simulate", "glider.toml"],
    r"schedule.p is not finite at t = 2.5 s",
    {"glider.toml": glider('p = "8.0 - 0.1*t"', 'p = "7.9 - 0.05*t + 1e-9*log(2.5 - t)"')},
)
case(
    "schedule: nodes not increasing",
    ["check", "glider.toml"],
    r"schedule.nodes must be at least two increasing",
    {"glider.toml": glider("nodes = [4.0, 5.0, 6.0, 7.0, 8.0]", "nodes = [4.0, 5.0, 5.0, 7.0, 8.0]")},
)

# -- generated code --------------------------------------------------------------------------------------------------------
_NMP = open(os.path.join(os.path.dirname(__file__), "..", "analysis", "cases", "nmp_gamma.toml")).read()
case(
    "codegen: an internally unstable law",
    ["codegen", "nmp.toml", "--out", "gen", "--law", "original"],
    r"law 'original' is internally unstable here .*needs --allow-unstable",
    {"nmp.toml": _NMP},
)
case(
    "codegen: fused form of a scheduled step",
    ["codegen", "glider.toml", "--out", "gen", "--form", "fused"],
    r"--form 'fused' is for LTI designs \(fixed matrices\); a scheduled step needs the graph form",
    {"glider.toml": GLIDER},
)
case(
    "codegen: two inputs, a filter order list too short",
    ["codegen", "mimo.toml", "--out", "gen"],
    r"controller.filter_order must list one order per input channel \(2",
    {"mimo.toml": mimo(controller={"filter_order": [1]})},
)


# -- nonlinear plants and names (issue 17; issue 18 item 1) ---------------------------------------------------------
def nonlinear(**plant) -> str:
    """The pendulum case (tests/cases.py, a nonlinear [plant]) with plant keys changed."""
    return to_toml(pendulum(**plant))


for _what, _plant, _message in [
    (
        "dynamics list of the wrong length",
        {"dynamics": ["q"]},
        r"plant.dynamics must give one expression per state \(2: theta, q\); got 1",
    ),
    (
        "unknown name in an expression",
        {"dynamics": ["q", "-a*sin(thta) + b*u"]},
        r"plant.dynamics\[1\]: unknown symbol 'thta' in .*did you mean 'theta'\?",
    ),
    ("trim missing a state", {"trim": {"theta": 0.3, "u": "free"}}, r"plant.trim misses the state 'q'"),
    (
        "trim not an equilibrium",
        {"trim": {"theta": 0.3, "q": 0.0, "u": 0.0}},
        r"plant.trim is not an equilibrium: d\(q\)/dt = -0.59104 there \(plant.dynamics\[1\]\)",
    ),
    (
        "outputs not as many as inputs",
        {"outputs": ["theta", "q"]},
        r"plant.outputs must give as many outputs as plant.inputs \(1: u\), so that H1\(0\) is square; got 2",
    ),
    (
        "trim with no solution",
        {"trim": {"theta": 3.0, "q": 0.0, "u": "free"}, "dynamics": ["q", "-a*theta + 0*u"]},
        r"plant.trim: no equilibrium found for the free value u \(nlpsol; residual d\(q\)/dt = -6",
    ),
    (
        "trim not unique",
        {"trim": {"theta": "free", "q": "free", "u": "free"}},
        r"plant.trim leaves 3 values free \(theta, q, u\) for 2 equations",
    ),
    ("a matrix key in the nonlinear form", {"B_1": [[0.0], [1.0]]}, r"plant.B_1 belongs to the matrix form"),
    ("a reserved state name", {"states": ["theta", "pi"]}, r"plant.states: 'pi' is reserved"),
    (
        "a trim value neither number nor free",
        {"trim": {"theta": 0.3, "q": 0.0, "u": "solve"}},
        r"plant.trim.u must be a number or \"free\"; got 'solve'",
    ),
    (
        "an output that uses an input",
        {"outputs": ["theta + 0.1*u"]},
        r"plant.outputs\[0\] = 'theta \+ 0.1\*u' uses the input 'u'",
    ),
    (
        "a unit for an unknown name",
        {"units": {"thet": "rad"}},
        r"unknown key 'thet' in plant.units; did you mean 'theta'\?",
    ),
    (
        "no baseline poles",
        {"baseline_poles": None},
        r"missing key plant.baseline_poles \(the baseline placed on the Jacobian; or baseline_lqr, or k_x\)",
    ),
    (
        "a parameter that is not a number",
        {"parameters": {"a": "two", "b": 1.5, "c": 0.4, "d": 0.3}},
        r"plant.parameters.a must be a number; got the string 'two'",
    ),
    (
        "not differentiable at the trim",
        {"dynamics": ["q", "-a*sqrt(theta - 0.3) + b*u"]},
        r"the Jacobian dF/dx of the plant is not finite at the trim \(entry \(2, 1\): d\(q'\)/d\(theta\) = -inf "
        r"\(plant.dynamics\[1\] = '-a\*sqrt\(theta - 0.3\) \+ b\*u'\)\)",
    ),
]:
    _p = {k: v for k, v in _plant.items() if v is not None}
    _text = nonlinear(**_p)
    if _plant.get("baseline_poles", 0) is None:
        _text = re.sub(r"^baseline_poles = .*\n", "", _text, flags=re.M)
    case(
        f"nonlinear: {_what}",
        ["check", "config.toml", "--json", "c.json"],
        _message,
        {"config.toml": _text},
        api="check",
    )
case(
    "nonlinear: a schedule on a nonlinear plant",
    ["simulate", "config.toml"],
    r"a \[schedule\] needs \[plant\] given as matrices",
    {
        "config.toml": nonlinear() + '[schedule]\np = "t"\nnodes = [0.0, 1.0]\nA_p = [[0.0, 1.0], [0.0, 0.0]]\n'
        "B_1 = [[0.0], [1.0]]\n"
    },
)
case(
    "nonlinear: a sweep drawing an unknown parameter",
    ["sweep", "config.toml", "--spec", "spec.toml"],
    r"random.parameters.bb: not a parameter of the plant \(a, b, c, d\); did you mean 'b'\?",
    {
        "config.toml": nonlinear(),
        "spec.toml": 'laws = ["dcgain"]\nt_final = 0.1\n[random.parameters]\nbb = {uniform = [1.0, 2.0]}\n',
    },
)
case(
    "nonlinear: a sweep drawing A_m of a nonlinear plant",
    ["sweep", "config.toml", "--spec", "spec.toml", "--quiet"],
    r"random.A_m draws factors on the entries of A_m",
    {
        "config.toml": nonlinear(),
        "spec.toml": 'laws = ["dcgain"]\nt_final = 0.1\n[random]\nA_m = {uniform = [0.9, 1.1]}\n',
    },
)
case(
    "nonlinear: a parameter drawn in [random] itself",
    ["sweep", "config.toml", "--spec", "spec.toml"],
    r"unknown key 'b' in \[random\]; .*drawn in \[random.parameters\]",
    {"config.toml": nonlinear(), "spec.toml": 'laws = ["dcgain"]\n[random]\nb = {uniform = [1.0, 2.0]}\n'},
)
case(
    "nonlinear: a sweep starting from an unknown state",
    ["sweep", "config.toml", "--spec", "spec.toml"],
    r"x0.thta: not a state of the plant \(theta, q\); did you mean 'theta'\?",
    {"config.toml": nonlinear(), "spec.toml": 'laws = ["dcgain"]\nt_final = 0.1\n[x0]\nthta = [0.1, 0.2]\n'},
)
case(
    "sweep spec: initial states an empty list",
    ["sweep", "--spec", "spec.toml"],
    r"x0.x1 must not be empty",
    {"spec.toml": 'laws = ["dcgain"]\n[x0]\nx1 = []\n'},
)
case(
    "sweep spec: initial states not numbers",
    ["sweep", "--spec", "spec.toml"],
    r"x0.x1 must be a matrix of numbers; got the string 'a'",
    {"spec.toml": 'laws = ["dcgain"]\n[x0]\nx1 = "a"\n'},
)
case(
    "nonlinear: --at-state of the wrong length",
    ["margins", "config.toml", "--at-state", "0.1"],
    r"--at-state must have 2 entries \(the plant's states\); got 1",
    {"config.toml": nonlinear()},
)
for _what, _plant, _message in [
    ("state names of the wrong length", {"state_names": ["a"]}, r"plant.state_names must list 2 names; got 1"),
    (
        "a repeated input name",
        {"A_m": MIMO["plant"]["A_m"], "B_1": MIMO["plant"]["B_1"], "C": MIMO["plant"]["C"], "input_names": ["e", "e"]},
        r"plant.input_names names 'e' more than once",
    ),
    (
        "a unit for an unknown name",
        {"units": {"x3": "m"}},
        r"unknown key 'x3' in plant.units; known keys: x1, x2, u1, y1, t",
    ),
    ("a unit that is not a string", {"units": {"x1": 1.0}}, r"plant.units.x1 must be 1 to 32 printable characters"),
]:
    case(
        f"names: {_what}",
        ["simulate", "config.toml", "--json", "s.json"],
        _message,
        {"config.toml": to_toml(seed_dict(plant=_plant, simulation={"t_final": 1.0}))},
        api="simulate",
    )
# -- the flight computer: digital baseline, loop breaks, requirements (issue 19) --------------------------------------
_AP = {"A_m": None, "A_p": [[0.0, 0.0], [1.0, 0.0]], "baseline_poles": [[-5.0, 5.0], [-5.0, -5.0]]}
_SP = open(os.path.join(os.path.dirname(__file__), "..", "analysis", "cases", "short_period.toml")).read()
for _what, _tables, _message in [
    (
        "baseline not a choice",
        {"controller": {"baseline": "analog"}},
        r"controller.baseline must be one of continuous, digital; got 'analog'",
    ),
    (
        "baseline a number",
        {"controller": {"baseline": 1}},
        r"controller.baseline must be one of continuous, digital; got 1",
    ),
    (
        "digital baseline of an A_m plant",
        {"controller": {"baseline": "digital"}},
        r"controller.baseline 'digital' needs \[plant\] as A_p with baseline_poles",
    ),
    (
        "requirements standard unknown",
        {"requirements": {"standard": "MIL-STD-1797"}},
        r"requirements.standard must be one of MIL-F-9490D, custom; got 'MIL-STD-1797'",
    ),
    (
        "requirements flight condition unknown",
        {"requirements": {"flight_condition": "cruise"}},
        r"requirements.flight_condition must be one of operational, below_V0min, V_L, 1.15V_L; got 'cruise'",
    ),
    (
        "requirements an unsourced column",
        {"requirements": {"flight_condition": "V_L"}},
        r"requirements.flight_condition select MIL-F-9490D Table III cell .* which l1sym does not serve",
    ),
    (
        "requirements an unsourced row",
        {"requirements": {"mode_frequency_hz": 0.01}},
        r"requirements.mode_frequency_hz select MIL-F-9490D Table III cell \(f_M < 0.06 Hz",
    ),
    (
        "requirements above the first aeroelastic mode",
        {"requirements": {"mode_frequency_hz": 12.0, "first_aeroelastic_hz": 8.0}},
        r"requirements.mode_frequency_hz select MIL-F-9490D Table III cell \(f_M >= first aeroelastic mode",
    ),
    (
        "requirements mode frequency zero",
        {"requirements": {"mode_frequency_hz": 0.0}},
        r"requirements.mode_frequency_hz must be > 0; got 0",
    ),
    (
        "requirements custom without its gain",
        {"requirements": {"standard": "custom", "phase_margin_deg_min": 45.0}},
        r"requirements.standard 'custom' needs requirements.gain_margin_db_min",
    ),
    (
        "requirements a value with the standard",
        {"requirements": {"gain_margin_db_min": 8.0}},
        r"requirements.gain_margin_db_min is for standard = 'custom'",
    ),
    (
        "requirements disk alpha beyond 2",
        {"requirements": {"disk_alpha_min": 3.0}},
        r"requirements.disk_alpha_min must be in \[0, 2\]",
    ),
    (
        "requirements gain in dB too large",
        {"requirements": {"standard": "custom", "gain_margin_db_min": 100.0, "phase_margin_deg_min": 45.0}},
        r"requirements.gain_margin_db_min must be in \[0, 60\] dB",
    ),
    (
        "requirements negative delay",
        {"requirements": {"delay_margin_s_min": -0.01}},
        r"requirements.delay_margin_s_min must be >= 0; got -0.01",
    ),
    (
        "requirements phase a boolean",
        {"requirements": {"standard": "custom", "gain_margin_db_min": 6.0, "phase_margin_deg_min": True}},
        r"requirements.phase_margin_deg_min must be a number; got bool True",
    ),
    (
        "requirements unknown key",
        {"requirements": {"gain_margin": 6.0}},
        r"unknown key 'gain_margin' in \[requirements\]; did you mean 'gain_margin_db_min'\?",
    ),
]:
    case(
        f"flight: {_what}",
        ["margins", "config.toml", "--json", "m.json"],
        _message,
        {"config.toml": cfg(**_tables)},
        api="margins",
    )
case(
    "flight: [requirements] a number",
    ["margins", "config.toml"],
    r"\[requirements\] must be a table; got 3",
    {"config.toml": cfg(simulation={"t_final": 1.0}).replace("name = ", "requirements = 3\nname = ", 1)},
)
for _what, _argv, _files, _message in [
    ("unknown loop break", ["margins", "--break", "input"], {}, r"argument --break: invalid choice: 'input'"),
    ("loop break abbreviated", ["margins", "--brea", "actuator"], {}, r"unrecognized arguments: --brea"),
    (
        "actuator break of an A_m plant",
        ["margins", "config.toml", "--break", "actuator"],
        {"config.toml": cfg(simulation={"t_final": 1.0})},
        r"--break 'actuator' needs the baseline's command",
    ),
    (
        "plot of a continuous actuator",
        ["margins", "ap.toml", "--break", "actuator", "--plot", "m.png"],
        {"ap.toml": cfg(plant=_AP)},
        r"--plot with --break actuator of a continuous baseline",
    ),
    (
        "actuator with a dead actuator",
        ["margins", "ap.toml", "--break", "actuator", "--at-state", "0,0"],
        {"ap.toml": cfg(plant=_AP, uncertainty={"actuator_gain": 0.0})},
        r"du/dv .* is singular",
    ),
    (
        "digital baseline, codegen of A_m",
        ["codegen", "config.toml", "--out", "gen"],
        {"config.toml": cfg(controller={"baseline": "digital"})},
        r"controller.baseline 'digital' needs \[plant\] as A_p",
    ),
    (
        "short period: an unsourced cell",
        ["margins", "sp.toml", "--break", "actuator"],
        {"sp.toml": _SP + '\n[requirements]\nflight_condition = "1.15V_L"\n'},
        r"requirements.flight_condition select MIL-F-9490D Table III cell \(0.06 Hz <= f_M < first aeroelastic "
        r"mode, at 1.15 V_L\)",
    ),
]:
    case(f"flight: {_what}", _argv, _message, _files)

# -- expressions, tables and values at the edges of their ranges ---------------------------------------------------
for _what, _tables, _message in [  # an expression meets the range a plain number of its field meets
    (
        "f2 an expression of 1e300",
        {"uncertainty": {"f2": "1e300 + 0*t"}},
        r"uncertainty.f2 is 1e\+300 at t = 0 s \(at the initial state\): beyond its range \[0, 1e\+06\]",
    ),
    (
        "f1 beyond its range at t = 3",
        {"uncertainty": {"f1": "1e7 * step(t - 3)"}},
        r"uncertainty.f1 is 1e\+07 at t = 3 s",
    ),
    (
        "input_gain an expression of 1e300",
        {"uncertainty": {"input_gain": "1e300 + 0*t"}},
        r"uncertainty.input_gain is 1e\+300 at t = 0 s: beyond its range \[0, 1000\]",
    ),
    (
        "actuator_gain an expression of -1e4",
        {"plant": _AP, "uncertainty": {"actuator_gain": "-1e4 + 0*t"}},
        r"uncertainty.actuator_gain is -10000 at t = 0 s: beyond its range \[0, 1000\]",
    ),
    (
        "reference an expression of 1e300",
        {"reference": {"signal": "1e300 + 0*t"}},
        r"reference.signal \(times reference.amplitude\) is 1e\+300 at t = 0 s: beyond its range \[0, 1e\+06\]",
    ),
    # a delay line longer than the loop can hold, refused up front with the estimate
    (
        "input delay of 50 s",
        {"uncertainty": {"input_delay": 50.0}, "simulation": {"t_final": 60.0}},
        r"uncertainty.input_delay \(50 s\) needs a delay line of 50000 samples at Ts = 0.001 s, more than the limit "
        r"of 512 .*: shorten the delay to <= 0.512 s or raise Ts",
    ),
]:
    case(
        f"edges: {_what}",
        ["simulate", "config.toml", "--json", "s.json"],
        _message,
        {"config.toml": cfg(**_tables)},
        api="simulate",
    )
_TINY_C = {"C": [[0.0, 1e-200]]}  # K_r = H1(0)^-1 = 2.5e198; every subcommand refuses it alike
_CHAIN = {
    "A_m": (np.diag([-2.0] * 100) + np.diag([0.5] * 99, 1)).tolist(),
    "B_1": [[0.0]] * 99 + [[1.0]],
    "C": [[1.0] + [0.0] * 99],
}  # H1(0) = 1.2e-60: codegen refuses it by its gain before any compile
for _command in ("simulate", "check", "margins", "codegen"):
    case(
        f"edges: {_command} of a DC gain of 4e-199",
        [_command, "config.toml"] + (["--out", "gen"] if _command == "codegen" else []),
        r"H1\(0\) = -C A_m\^-1 B_1 has a gain of 4e-199 in its weakest "
        r"direction, so K_r = H1\(0\)\^-1 reaches 2.5e\+198, beyond the plant's bound 1e\+09",
        {"config.toml": cfg(plant=_TINY_C)},
        api=None if _command == "codegen" else _command,
    )
case(
    "edges: codegen of a 100-state chain with H1(0) = 1.2e-60",
    ["codegen", "config.toml", "--out", "gen"],
    r"H1\(0\) = -C A_m\^-1 B_1 has a gain of 1.24e-60",
    {"config.toml": cfg(plant=_CHAIN, simulation={"x0": None})},
)
case(
    "edges: check.unmodelled.D of the wrong shape",
    ["check", "config.toml"],
    r"check.unmodelled.D must be \(1, 2\); got \(1, 3\)",
    {
        "config.toml": cfg()
        + "\n[check.unmodelled]\nA = [[-1.0]]\nB = [[1.0, 0.0]]\nC = [[1.0]]\nD = [[1.0, 1.0, 1.0]]\n"
    },
    api="check",
)
case(
    "edges: --json a 255-byte name (its temporary would be too long)",
    ["check", "--json", "a" * 250 + ".json"],
    r"--json: the name 'a+'\.\.\. is 255 bytes; at most 239 here \(the file is written through a temporary",
)
for _bad, _code in [("a\nb", "000A"), ("ab\u202ecd", "202E"), ("x\u009b", "009B"), ("x\u007f", "007F")]:  # C1, C2
    case(
        f"edges: a name with U+{_code}",
        ["simulate", "config.toml"],
        rf"name must be printable .*; character \d is U\+{_code}, which is not",
        {"config.toml": cfg(name=_bad)},
        api="simulate",
    )
case(
    "edges: --at-time negative",
    ["margins", "--at-time", "-1"],
    r"argument --at-time: expected a time >= 0 s \(a run starts at t = 0\); got '-1'",
)
case(
    "edges: --at-state with an empty entry",
    ["check", "--at-state", "1,,2"],
    r"argument --at-state: expected numbers separated by commas, none empty; got '1,,2'",
)
for _what, _tables, _message in [  # C3: an over-long value is cut in the message, not quoted in full
    (
        "filter_order a 5000-character string",
        {"controller": {"filter_order": "a" * 5000}},
        r"controller.filter_order must be a whole number >= 1; got 'a{74}\.\.\.\)$",
    ),
    (
        "baseline_poles a 5000-character string",
        {"plant": {**_AP, "baseline_poles": "p" * 5000}},
        r"must be a list of poles \(numbers or \[re, im\] pairs\); got 'p{74}\.\.\.\)$",
    ),
]:
    case(f"edges: {_what}", ["simulate", "config.toml"], _message, {"config.toml": cfg(**_tables)}, api="simulate")
case("edges: --spec an empty name", ["sweep", "--spec", ""], r"the sweep spec must be a file path; got ''$")
for _what, _spec, _message in [  # C6: nothing flattened or run twice silently
    (
        "a grid of nested lists",
        'laws = ["dcgain"]\n[grid]\nomega_matched = [[20.0]]\n',
        r"grid.omega_matched must be a flat list of numbers; got \[\[20.0\]\]",
    ),
    (
        "a distribution of nested lists",
        'laws = ["dcgain"]\n[random]\nf1 = {uniform = [[0.0, 1.0]]}\n',
        r"random.f1.uniform must be a flat list of numbers; got \[\[0.0, 1.0\]\]",
    ),
    ("a law twice", 'laws = ["dcgain", "dcgain"]\n', r"laws names 'dcgain' more than once"),
]:
    case(f"edges: sweep spec, {_what}", ["sweep", "--spec", "spec.toml"], _message, {"spec.toml": _spec})
for _command in ("check", "margins", "codegen"):  # C6: a wrong length refused by every command, not only simulate
    case(
        f"edges: {_command} with an x0 of 3 entries",
        [_command, "config.toml"] + (["--out", "gen"] if _command == "codegen" else []),
        r"simulation.x0 must have 2 entries; got shape \(3,\)",
        {"config.toml": cfg(simulation={"x0": [0.0, 0.0, 0.0]})},
    )
case(
    "edges: check with an amplitude of 2 entries for 1 input",
    ["check", "config.toml"],
    r"reference.amplitude must",
    {"config.toml": cfg(reference={"amplitude": [1.0, 2.0]})},
    api="check",
)
case(
    "edges: check with a state_box of 3 entries",
    ["check", "config.toml"],
    r"check.state_box must",
    {"config.toml": cfg(check={"state_box": [1.0, 1.0, 1.0]})},
    api="check",
)
for _what, _unc, _message in [  # C6: codegen refuses the uncertainty every other command refuses
    ("f1 reading x[5] of 2 states", {"f1": "x[5]"}, r"uncertainty.f1: x\[5\] is out of range"),
    ("f1 of 3 entries for 1 input", {"f1": [0.1, 0.2, 0.3]}, r"uncertainty.f1"),
    ("input_gain of the wrong shape", {"input_gain": [[1.0, 0.0], [0.0, 1.0]]}, r"uncertainty.input_gain must be"),
]:
    case(
        f"edges: codegen with {_what}",
        ["codegen", "config.toml", "--out", "gen"],
        _message,
        {"config.toml": cfg(uncertainty=_unc)},
    )
case(
    "edges: check of a 3 s input delay",
    ["check", "config.toml"],
    r"needs a delay line of 3000 samples",
    {"config.toml": cfg(uncertainty={"input_delay": 3.0})},
    api="check",
)
case(
    "edges: margins of a 3 s input delay",
    ["margins", "config.toml"],
    r"needs a delay line of 3000 samples",
    {"config.toml": cfg(uncertainty={"input_delay": 3.0})},
    api="margins",
)
for _what, _files, _message in [
    (
        "a random delay of 1000 s",
        {
            "spec.toml": 'laws = ["dcgain"]\ndraws = 2\nt_final = 1100.0\n[random]\n'
            "input_delay = {uniform = [999.0, 1000.0]}\n"
        },
        r"random.input_delay \(99\d.\d+ s\) needs a delay line of \d+ samples at Ts = 0.001 s, more than the limit",
    ),
    (
        "t_final shorter than one sample",
        {"spec.toml": 'laws = ["dcgain"]\ndraws = 2\nt_final = 0.0005\n'},
        r"the sweep's t_final \(0.0005 s\) must cover at least one sample period \(Ts = 0.001 s\)",
    ),
    (
        "a grid Ts longer than the run",
        {"spec.toml": 'laws = ["dcgain"]\ndraws = 2\nt_final = 1.0\n[grid]\nTs = [5.0]\n'},
        r"the sweep's t_final \(1 s\) must cover at least one sample period \(Ts = 5 s\)",
    ),
    (
        "x0 of the wrong length",
        {"config.toml": cfg(simulation={"x0": [0.0, 0.0, 0.0]}), "spec.toml": SPEC},
        r"simulation.x0 must have 2 entries; got shape \(3,\)",
    ),
    (
        "f2 an expression of 1e300",
        {"config.toml": cfg(uncertainty={"f2": "1e300 + 0*t"}), "spec.toml": SPEC},
        r"uncertainty.f2 is 1e\+300 at t = 0 s",
    ),
]:
    case(
        f"edges: sweep, {_what}",
        ["sweep"]
        + (["config.toml"] if "config.toml" in _files else [])
        + ["--spec", "spec.toml", "--executor", "serial", "--quiet", "--json", "w.json"],
        _message,
        _files,
    )


def test_the_catalogue_is_big_enough_and_named_once():
    names = [c[0] for c in CASES]
    assert len(names) >= 120, len(names)
    assert len(set(names)) == len(names), [n for n in names if names.count(n) > 1]


def _listing(folder):
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


#: Refusals that take seconds: the Dask ones (distributed imported, a connection left to time out), and a sweep spec
#: refused only once the nonlinear plant's sweep is built.
SLOW_CASES = {
    "argument: connect timeout negative",
    "sweep: an unreachable scheduler",
    "nonlinear: a sweep drawing A_m of a nonlinear plant",
}


@pytest.mark.parametrize(
    "what, files, argv, message, setup, api",
    [pytest.param(*c, id=c[0], marks=[pytest.mark.slow] if c[0] in SLOW_CASES else []) for c in CASES],
)
def test_bad_input_is_one_line_exit_2_and_writes_nothing(
    tmp_path, monkeypatch, capsys, what, files, argv, message, setup, api
):
    work = tmp_path / "work"
    work.mkdir()
    private_tmp = tmp_path / "tmp"
    private_tmp.mkdir()
    monkeypatch.setenv("TMPDIR", str(private_tmp))
    monkeypatch.setattr(tempfile, "tempdir", None)
    monkeypatch.chdir(work)
    for name, text in files.items():
        (work / name).write_bytes(text.encode("utf-8", "surrogateescape"))
    if setup:
        setup(work)
    argv = [str(work / "spec.toml") if a == "@ABS@" else a for a in argv]
    before = _listing(work)
    start = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        status = main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    try:
        assert status == 2, (status, err)
        assert len(err) == 1, err
        # argparse refuses an unknown command word or option as the program, everything else as the command
        top = message.startswith("l1sym: error: ") or "unrecognized arguments" in message
        prefix = "l1sym: error: " if top else f"l1sym {argv[0]}: error: "
        assert err[0].startswith(prefix), err[0]
        assert re.search(message, err[0]), err[0]
        assert _listing(work) == before, "a file was written"
        assert _listing(private_tmp) == [], "the temp dir was used and not cleaned"
        assert time.perf_counter() - start < 60, "took too long to refuse"
    finally:
        if (work / "ro").exists():
            os.chmod(work / "ro", stat.S_IRWXU)
    if api:
        _api_agrees(work, files, message, api)


def _api_agrees(work, files, message, api):
    """The same refusal through the Python API: an L1symError with the same message."""
    from l1sym import check_config, margins_config, simulate_config

    text = files["config.toml"]
    fn = {"simulate": simulate_config, "check": check_config, "margins": margins_config}[api]
    with warnings.catch_warnings(), pytest.raises(L1symError, match=message):
        warnings.simplefilter("ignore")
        fn(loads_config(text, source=str(work / "config.toml")))
    from l1sym import Design  # and through the front door: the same refusal, at construction or in the method

    with warnings.catch_warnings(), pytest.raises(L1symError, match=message):
        warnings.simplefilter("ignore")
        getattr(Design.from_config(work / "config.toml"), api)()


# -- the Python front door (l1sym.Design): wrong types and values, each an L1symError naming the argument ------------
def _api_cases():
    import control as ct

    import l1sym
    from l1sym import CheckReport, Design, default_config
    from l1sym.simulate.sweep import run_sweep

    A, B, C = [[0.0, 1.0], [0.0, -0.5]], [[0.0], [2.0]], [[1.0, 0.0]]
    G = ct.ss(A, B, C, 0)

    def seed():
        return Design.from_config(default_config())

    def _bare_check():  # a document with nothing to compute: a schedule of no node
        from l1sym.analysis.check_results import CheckSchedule

        return CheckReport(name="bare", Ts=1e-3, schedule=CheckSchedule(variable="p", range=(0.0, 1.0), points=()))

    def statespace(sys=G, **kw):
        return lambda tmp: Design.from_statespace(sys, **kw)

    def method(name, *args, **kw):
        return lambda tmp: getattr(seed(), name)(*args, **kw)

    poles = {"baseline_poles": [-2.0, -3.0]}
    return [
        (
            "a TransferFunction plant",
            statespace(ct.tf([1.0], [1.0, 1.0])),
            r"must be a control.StateSpace, not a "
            r"TransferFunction",
        ),
        ("a discrete plant", statespace(ct.ss(A, B, C, 0, 0.1), **poles), r"must be continuous-time \(dt = 0\)"),
        ("a plant with feed-through", statespace(ct.ss(A, B, C, 1.0), **poles), r"the plant's D must be zero"),
        ("a complex D", statespace((A, B, C, np.array([[0j]])), **poles), r"plant D must be a matrix of real numbers"),
        (
            "Ts as an argument and in controller=",
            statespace(G, Ts=1e-3, controller={"Ts": 2e-3}, **poles),
            r"controller key\(s\) Ts given twice",
        ),
        ("a plant tuple of two", statespace((A, B)), r"must be \(A, B, C\) or \(A, B, C, D\); got 2 entries"),
        ("a plant of text", statespace("G"), r"must be a control.StateSpace or an \(A, B, C\[, D\]\) tuple; got str"),
        ("a matrix of text", statespace(("A", B, C)), r"plant A must be a matrix of real numbers"),
        ("a misspelt argument", statespace(baseline_pole=[-2.0, -3.0]), r"did you mean 'baseline_poles'"),
        ("poles as text", statespace(baseline_poles="abc"), r"baseline_poles must be a list of poles"),
        ("too few poles", statespace(baseline_poles=[-2.0]), r"plant.baseline_poles must list 2 poles"),
        ("an unstable pole", statespace(baseline_poles=[2.0, -3.0]), r"baseline_poles must all have negative real"),
        (
            "B_1 of the wrong height",
            statespace((A, [[0.0], [2.0], [1.0]], C), **poles),
            r"plant.B_1 must be \(2, m\) to match A_p",
        ),
        ("an open-loop plant without poles", statespace(), r"A_m must be Hurwitz.*without baseline_poles"),
        ("Ts as text", statespace(Ts="1e-3", **poles), r"controller.Ts must be a number; got the string"),
        ("a negative Ts", statespace(Ts=-1.0, **poles), r"controller.Ts must be > 0"),
        ("controller not a dict", statespace(controller=5, **poles), r"controller must be a dict of \[controller\]"),
        ("uncertainty not a dict", statespace(uncertainty="x", **poles), r"\[uncertainty\] must be a table"),
        ("an unknown uncertainty key", statespace(uncertainty={"f3": 1.0}, **poles), r"unknown key 'f3'"),
        ("an unknown law", statespace(law="L1", **poles), r"controller.law must be one of"),
        ("too few state names", statespace(state_names=["a"], **poles), r"plant.state_names must list 2 names"),
        ("from_config of a number", lambda tmp: Design.from_config(3), r"needs a Config, a path to a TOML file"),
        ("from_config of a missing file", lambda tmp: Design.from_config(tmp / "missing.toml"), r"does not exist"),
        ("from_config of a bad table", lambda tmp: Design.from_config({"plant": 3}), r"\[plant\] must be a table"),
        ("Design of text", lambda tmp: Design("x"), r"Design needs a l1sym Config"),
        ("simulate an unknown law", method("simulate", law="foo"), r"law must be one of"),
        ("simulate a negative t_final", method("simulate", t_final=-1.0), r"t_final must be > 0"),
        ("simulate decimate 0", method("simulate", decimate=0), r"decimate must be a whole number >= 1"),
        (
            "simulate under one sample",
            method("simulate", t_final=1e-5),
            r"simulation.t_final \(1e-05 s\) must cover at least one sample period",
        ),
        ("simulate a long x0", method("simulate", x0=[1.0, 2.0, 3.0]), r"simulation.x0 must have 2 entries"),
        ("simulate an unknown integrator", method("simulate", integrator="euler"), r"integrator must be one of"),
        ("check an unknown law", method("check", laws="foo"), r"laws must be one of"),
        ("check nominal as text", method("check", nominal="yes"), r"nominal must be True or False"),
        ("check a short state", method("check", x=[1.0]), r"x must have 2 entries"),
        ("margins at an unknown break", method("margins", break_="input"), r"break_ must be one of adaptive"),
        ("margins at the actuator of A_m", method("margins", break_="actuator"), r"needs the baseline's command"),
        ("margins of no law", method("margins", laws=[]), r"laws must be a law or a non-empty list"),
        ("margins verify as text", method("margins", verify="yes"), r"verify must be True or False"),
        ("codegen into None", method("codegen", None), r"out_dir must be a directory path"),
        ("codegen an unknown target", lambda tmp: seed().codegen(tmp / "c", target="avr"), r"^target must be one"),
        ("codegen force as text", lambda tmp: seed().codegen(tmp / "c", force="yes"), r"force must be True or False"),
        ("a report into a directory", lambda tmp: _bare_check().to_json(tmp), r"exists and is a directory"),
        ("a run into a number", lambda tmp: seed().simulate(t_final=0.1).to_json(3), r"path must be a file path"),
        ("a sweep of a number", method("sweep", 3), r"spec must be a SweepSpec, a dict of its keys or a path"),
        (
            "sweep workers -1",
            method("sweep", {"laws": ["dcgain"], "draws": 2, "t_final": 0.1}, executor="process", workers=-1),
            r"workers must be a whole number in \[1, 4096\]; got -1",
        ),
        (
            "sweep workers 0",
            method("sweep", {"laws": ["dcgain"], "draws": 2, "t_final": 0.1}, workers=0),
            r"workers must be a whole number in \[1, 4096\]; got 0",
        ),
        (
            "sweep workers 1.5",
            method("sweep", {"laws": ["dcgain"], "draws": 2, "t_final": 0.1}, workers=1.5),
            r"workers must be a whole number >= 1; got float 1.5",
        ),
        (
            "sweep workers True",
            method("sweep", {"laws": ["dcgain"], "draws": 2, "t_final": 0.1}, workers=True),
            r"workers must be a whole number >= 1; got bool True",
        ),
        ("a loop of an unknown law", method("loop", "foo"), r"law must be one of"),
        # the functions below Design
        (
            "check_config at t of text",
            lambda tmp: l1sym.check_config(default_config(), t="a"),
            r"^t must be a number; got the string 'a'",
        ),
        (
            "check_config at a state of text",
            lambda tmp: l1sym.check_config(default_config(), x="ab"),
            r"^x must be finite numbers; got 'ab'",
        ),
        (
            "check_config nominal as text",
            lambda tmp: l1sym.check_config(default_config(), nominal="x"),
            r"nominal must be True or False",
        ),
        (
            "margins_config of a number of laws",
            lambda tmp: l1sym.margins_config(default_config(), 3),
            r"laws must be a law or a non-empty list of laws",
        ),
        (
            "simulate_config an unknown override",
            lambda tmp: l1sym.simulate_config(default_config(), foo=1),
            r"simulate_config got unknown overrides 'foo'",
        ),
        (
            "controller_from_config of text",
            lambda tmp: l1sym.controller_from_config("x"),
            r"controller_from_config needs a l1sym Config",
        ),
        ("generate of text", lambda tmp: l1sym.generate("x", tmp / "g"), r"generate needs a Controller"),
        (
            "generate_config into a number",
            lambda tmp: l1sym.generate_config(default_config(), 3),
            r"out_dir must be a directory path",
        ),
        (
            "simulate_loop of text",
            lambda tmp: l1sym.simulate_loop("a", "b", "c"),
            r"simulate_loop needs a Controller and a TruePlant",
        ),
        ("loads_config of a number", lambda tmp: l1sym.loads_config(3), r"loads_config needs the TOML text as a str"),
        ("load_config of a number", lambda tmp: l1sym.load_config(3), r"load_config needs a file path"),
        ("run_sweep of text", lambda tmp: run_sweep(default_config(), "x"), r"run_sweep needs a SweepSpec"),
        (
            "transmission_zeros of text",
            lambda tmp: l1sym.transmission_zeros("a", [[1.0]], [[1.0]]),
            r"A must be a matrix of real numbers",
        ),
        (
            "transmission_zeros of mismatched B",
            lambda tmp: l1sym.transmission_zeros(np.eye(2), np.ones((3, 1)), np.ones((1, 2))),
            r"B must be \(2, m\) to match A",
        ),
        ("lowpass without m", lambda tmp: l1sym.lowpass(1.0, 1), r"lowpass needs m"),
        (
            "Config.replace an unknown key",
            lambda tmp: default_config().replace(controller={"foo": 1}),
            r"unknown key 'foo' in \[controller\]; known keys: law, Ts",
        ),
        ("allmargin of text", lambda tmp: l1sym.allmargin("x"), r"the loop L must be a control.StateSpace"),
        # issue 26: lower-level public functions raised raw exceptions (LAPACK's ValueError, AttributeError)
        (
            "transmission_zeros of NaN",
            lambda tmp: l1sym.transmission_zeros(np.full((2, 2), np.nan), np.ones((2, 1)), np.ones((1, 2))),
            r"A must contain only finite numbers; got 4 that are not",
        ),
        (
            "transmission_zeros of a complex B",
            lambda tmp: l1sym.transmission_zeros(np.eye(2), np.ones((2, 1)) * 1j, np.ones((1, 2))),
            r"B must be a matrix of real numbers; got complex entries",
        ),
        ("run_metrics of None", lambda tmp: l1sym.run_metrics(None, t0=0.0), r"result must be a SimulationResult"),
        (
            "run_metrics at t0 = nan",
            lambda tmp: l1sym.run_metrics(seed().simulate(t_final=0.1), t0=float("nan")),
            r"t0 must be finite",
        ),
        # issue 26: the API took what the command line refuses (a negative --at-time, a state beyond 1e6)
        ("check at t = -5", method("check", t=-5), r"t must be a time >= 0 s"),
        ("margins at t = -1e-9", method("margins", t=-1e-9), r"t must be a time >= 0 s"),
        ("check at x = [1e300, 0]", method("check", x=[1e300, 0.0]), r"x: entries must have magnitude <= 1e\+06"),
        ("margins at x = [-2e6, 0]", method("margins", x=[-2e6, 0.0]), r"x: entries must have magnitude <= 1e\+06"),
    ]


API_CASES = _api_cases()


def test_the_api_catalogue_is_named_once():
    names = [c[0] for c in API_CASES]
    assert len(names) >= 60 and len(set(names)) == len(names)


@pytest.mark.parametrize("what, call, message", API_CASES, ids=[c[0] for c in API_CASES])
def test_bad_input_through_the_design_api(tmp_path, what, call, message):
    before = _listing(tmp_path)
    with warnings.catch_warnings(), pytest.raises(L1symError, match=message):
        warnings.simplefilter("ignore")
        call(tmp_path)
    assert _listing(tmp_path) == before, "a file was written"


def test_margins_config_flags_must_be_booleans(seed):
    """verify and exact_delay are True or False (a string "no" is truthy: it would verify)."""
    from l1sym import margins_config

    with pytest.raises(L1symError, match=r"verify must be True or False; got 'no'"):
        margins_config(seed, verify="no")


@pytest.mark.parametrize("num, stable_gm", [([2.0], None), ([0.0], None)])
def test_allmargin_of_a_static_loop_gain(num, stable_gm):
    """A loop with no states (a static gain L = 2 or 0) has margins (1 + k L never vanishes for k > 0:
    no upper gain margin, |L| != 1: no phase margin), not an IndexError."""
    import control as ct

    from l1sym import allmargin

    r = allmargin(ct.tf(num, [1.0])).to_dict()
    assert r["internally_stable"] and r["gain_margin"] is stable_gm and r["phase_margin_deg"] is None


@pytest.mark.parametrize("signame, status, word", [("SIGINT", 130, "interrupted"), ("SIGTERM", 143, "terminated")])
def test_a_signal_while_the_console_script_imports_is_one_line(tmp_path, signame, status, word):
    """Ctrl-C (or SIGTERM) while ``l1sym`` still imports CasADi -- the command's module, which main imports after
    parsing, before its handlers are Python's -- is one line and 130 / 143, not a 16-49-line traceback with exit 1.
    The console script's own text, plus an import hook that sends the signal when casadi is imported
    (deterministic, where a timed signal is not; SciPy's linear algebra is imported later, where it computes)."""
    import subprocess
    import sys

    script = tmp_path / "l1sym"  # the name the guard recognises the console script by
    script.write_text(
        "import os, signal, sys\n"
        "class Hook:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        f"        if name == 'casadi':\n            os.kill(os.getpid(), signal.{signame})\n"
        "        return None\n"
        "sys.meta_path.insert(0, Hook())\n"
        "from l1sym.cli import main\n"
        "sys.exit(main())\n"
    )
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env = {**os.environ, "PYTHONPATH": root}
    # SIGINT at its default in the child (a CI job run in the background inherits it ignored, and Python keeps it so)
    run = subprocess.run(
        [sys.executable, str(script), "check"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    assert run.returncode == status, run.stderr
    assert run.stderr.splitlines() == [f"l1sym: {word}; nothing written"]


# -- a reader that goes away (issue 26, "silent loss"): the work is done, its files are written, the exit is 141 ----
_STUDY = (
    '"""A study: a test."""\nfrom pathlib import Path\n\n\ndef run(out_dir, full=False):\n'
    "    p = Path(out_dir) / 'alpha.md'\n    p.write_text('# Alpha\\n\\n**Headline.** A holds.\\n')\n    return p\n"
)
#: (what, argv, files made before, PYTHONUNBUFFERED (each print a write: the summary's own print finds the pipe
#: closed, inside the command), whether stderr goes into the same pipe (``2>&1``), the outputs that must exist)
PIPES = [
    ("simulate --json --npz | true", ["simulate", "--json", "run.json", "--npz", "r.npz"], {}, False, False),
    ("simulate --json | true, unbuffered", ["simulate", "--json", "run.json"], {}, True, False),
    ("check --json --plot | true, unbuffered", ["check", "--json", "c.json", "--plot", "c.png"], {}, True, False),
    ("margins --json | true, unbuffered", ["margins", "--json", "m.json"], {}, True, False),
    (
        "sweep --json --csv 2>&1 | true (the progress bar into the pipe)",
        ["sweep", "--spec", "spec.toml", "--json", "s.json", "--csv", "s.csv", "--workers", "1"],
        {"spec.toml": SPEC},
        False,
        True,
    ),
    (
        "report | true (a progress line per study, flushed)",
        ["report", "--analysis", "ana", "--out", "rep"],
        {"ana/alpha.py": _STUDY},
        False,
        False,
    ),
    # the surfaces main gained after the first pass: --mat, --sil (the C built through the compile cache), the FMU
    (
        "simulate --sil --json --mat | true, unbuffered",
        ["simulate", "--sil", "--json", "run.json", "--mat", "run.mat"],
        {},
        True,
        False,
    ),
    (
        "sweep --sil --mat 2>&1 | true",
        ["sweep", "--spec", "spec.toml", "--sil", "--mat", "s.mat", "--workers", "1"],
        {"spec.toml": SPEC},
        False,
        True,
    ),
    ("codegen --target fmu | true, unbuffered", ["codegen", "--out", "gen", "--target", "fmu"], {}, True, False),
]
_PIPE_OUTPUTS = {
    "simulate --json --npz | true": ["run.json", "r.npz"],
    "simulate --json | true, unbuffered": ["run.json"],
    "check --json --plot | true, unbuffered": ["c.json", "c.png"],
    "margins --json | true, unbuffered": ["m.json"],
    "sweep --json --csv 2>&1 | true (the progress bar into the pipe)": ["s.json", "s.csv"],
    "report | true (a progress line per study, flushed)": ["rep/alpha.md", "rep/README.md"],
    "simulate --sil --json --mat | true, unbuffered": ["run.json", "run.mat"],
    "sweep --sil --mat 2>&1 | true": ["s.mat"],
    "codegen --target fmu | true, unbuffered": ["gen/l1.fmu", "gen/l1.c", "gen/l1.h", "gen/Makefile"],
}


#: the commands whose closed-pipe run costs over a second of CPU (check's plot, margins' delay margins, the FMU's
#: build): in the full suite; the fast loop keeps simulate, sweep, report and the --sil runs (tests/test_tune.py's
#: closed-pipe test runs margins there too)
_SLOW_PIPES = {
    "check --json --plot | true, unbuffered",
    "margins --json | true, unbuffered",
    "codegen --target fmu | true, unbuffered",
}


@pytest.mark.parametrize(
    "what, argv, files, unbuffered, both",
    [pytest.param(*c, id=c[0], marks=[pytest.mark.slow] if c[0] in _SLOW_PIPES else []) for c in PIPES],
)
def test_a_closed_pipe_keeps_the_files_and_exits_141(tmp_path, what, argv, files, unbuffered, both):
    """``l1sym simulate --json run.json | head -1`` exited 0 with the file committed only when the summary was
    the last thing printed; a progress line (``report``, the sweep's bar on stderr) found the pipe closed in the
    middle of the work, which was dropped with exit 0.  Now the work goes on, every output is written and the exit
    is 141 (128 + SIGPIPE), neither success nor loss; nothing more is printed, no traceback.  The reader is gone
    before the command prints anything (deterministic; ``| head -1`` is the same once its line is read, and a
    command whose whole output reached the pipe before the reader left has lost nothing: exit 0)."""
    import subprocess
    import sys

    for name, text in files.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(text)
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env = {**os.environ, "PYTHONPATH": root}
    if unbuffered:
        env["PYTHONUNBUFFERED"] = "1"
    proc = subprocess.Popen(
        [sys.executable, "-m", "l1sym", *argv],
        cwd=tmp_path,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT if both else subprocess.PIPE,
    )
    proc.stdout.close()
    try:
        err = proc.stderr.read().decode() if proc.stderr else ""
        proc.wait(timeout=300)
    finally:
        proc.kill()
    assert proc.returncode == 141, (proc.returncode, err)
    assert "Traceback" not in err and "Exception ignored" not in err, err
    for name in _PIPE_OUTPUTS[what]:
        assert (tmp_path / name).is_file() and (tmp_path / name).stat().st_size > 0, f"{name} was not written"
    from l1sym.io.files import TEMP_SUFFIX

    left = [str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*") if p.name.endswith(TEMP_SUFFIX)]
    assert left == [], left


@pytest.mark.parametrize("at", [1, 2, 3])
def test_report_interrupted_during_its_commit_leaves_out_as_it_was(tmp_path, monkeypatch, capsys, at):
    """Hostile pass 2 (issue 26): ``report`` interrupted while it moved the studies' files into --out said
    "nothing written" with 1-14 of them already moved.  The commit is now one Outputs transaction (the index
    with the studies' files): a KeyboardInterrupt at its ``at``-th rename into --out puts back what was renamed
    before it.  (The console script also holds SIGINT from the commit to its exit, so there the commit completes.)"""
    from l1sym.io.files import TEMP_SUFFIX

    monkeypatch.chdir(tmp_path)
    _alpha(tmp_path)
    (tmp_path / "rep" / "alpha.md").write_text("old alpha")
    (tmp_path / "rep" / "README.md").write_text("# Reports\n\nGenerated by `l1sym report` once.\n")
    before = {p.name: p.read_bytes() for p in (tmp_path / "rep").iterdir()}
    renames = []

    def interrupting(real):
        def rename(src, dst, *args, **kwargs):
            if Path(dst).parent.name == "rep" and not str(dst).endswith(TEMP_SUFFIX):
                renames.append(dst)
                if len(renames) == at:
                    raise KeyboardInterrupt
            return real(src, dst, *args, **kwargs)

        return rename

    monkeypatch.setattr(os, "replace", interrupting(os.replace))
    monkeypatch.setattr(os, "rename", interrupting(os.rename))
    status = main(["report", "--analysis", "ana2", "--out", "rep"])
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 130 and err == ["l1sym report: interrupted; nothing written"], (status, err)
    assert {p.name: p.read_bytes() for p in (tmp_path / "rep").iterdir()} == before
    assert [p.name for p in tmp_path.rglob("*") if p.name.endswith(TEMP_SUFFIX)] == []


@pytest.mark.slow
def test_a_dask_scheduler_without_a_worker_is_refused_within_the_timeout(tmp_path):
    """Hostile pass 2 (issue 26): a live scheduler with no worker took the sweep's tasks and waited for ever.  Now
    the sweep waits --connect-timeout for a worker and refuses in one line (exit 2, nothing written)."""
    import subprocess
    import sys

    distributed = pytest.importorskip("distributed")
    (tmp_path / "spec.toml").write_text(SPEC)
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    with distributed.LocalCluster(
        n_workers=0, processes=False, protocol="tcp://", host="127.0.0.1", dashboard_address=None
    ) as cluster:
        address = cluster.scheduler_address
        start = time.perf_counter()
        run = subprocess.run(
            [sys.executable, "-m", "l1sym", "sweep", "--spec", "spec.toml", "--executor", "dask"]
            + ["--scheduler", address, "--connect-timeout", "2", "--quiet", "--json", "s.json"],
            cwd=tmp_path,
            env={**os.environ, "PYTHONPATH": root},
            capture_output=True,
            text=True,
            timeout=120,
        )
        took = time.perf_counter() - start
    assert run.returncode == 2, run.stderr
    assert run.stderr.splitlines() == [
        f"l1sym sweep: error: --scheduler {address}: no Dask worker joined it within 2 s (start one: dask worker "
        f"{address})"
    ]
    assert took < 60 and sorted(p.name for p in tmp_path.iterdir()) == ["spec.toml"]


@pytest.mark.slow
@pytest.mark.parametrize(
    "lost, said",
    [
        ("worker", "the Dask scheduler has had no worker for 2 s (its workers were lost) with "),
        ("scheduler", "the Dask scheduler went away with "),
    ],
)
def test_a_dask_sweep_whose_only_worker_is_lost_fails_in_one_line(tmp_path, lost, said):
    """Hostile pass 2 (issue 26): the sweep's only worker killed mid-sweep left the tasks waiting for ever, and a
    scheduler killed mid-sweep printed 36 lines with a ``distributed`` traceback.  Now a scheduler without a worker
    for --connect-timeout s with tasks left, or gone, ends the sweep: one line, exit 3, nothing written."""
    import subprocess
    import sys

    distributed = pytest.importorskip("distributed")
    (tmp_path / "spec.toml").write_text(
        SPEC.replace("draws = 2", "draws = 2000").replace("t_final = 0.2", "t_final = 2.0")
    )
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    with distributed.LocalCluster(
        n_workers=1, threads_per_worker=1, processes=False, protocol="tcp://", host="127.0.0.1", dashboard_address=None
    ) as cluster:
        address = cluster.scheduler_address
        proc = subprocess.Popen(
            [sys.executable, "-m", "l1sym", "sweep", "--spec", "spec.toml", "--executor", "dask", "--workers", "200"]
            + ["--scheduler", address, "--connect-timeout", "2", "--quiet", "--json", "s.json"],
            cwd=tmp_path,
            env={**os.environ, "PYTHONPATH": root},
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            end = time.time() + 120
            while not cluster.scheduler.tasks and time.time() < end and proc.poll() is None:
                time.sleep(0.05)
            assert cluster.scheduler.tasks, "the sweep's tasks never reached the scheduler"
            if lost == "worker":
                cluster.scale(0)  # its only worker gone
            else:
                cluster.close()
            start = time.perf_counter()
            _, err = proc.communicate(timeout=120)
            took = time.perf_counter() - start
        finally:
            proc.kill()
    assert proc.returncode == 3, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"l1sym sweep: internal error: {said}"), err
    assert took < 60 and sorted(p.name for p in tmp_path.iterdir()) == ["spec.toml"]


def test_a_scheduler_lost_while_a_result_is_fetched_is_the_one_line_failure(monkeypatch):
    """Under load the scheduler's death could land between the wait (the task finished) and the fetch of its
    result, which then raised distributed's FutureCancelledError ("scheduler-connection-lost") past the sweep's
    message as an unexplained internal error.  Now that is the scheduler gone too; a task's own error still
    propagates as it is."""
    distributed = pytest.importorskip("distributed")
    from distributed.client import FutureCancelledError

    import l1sym.simulate.sweep as sweep
    from l1sym.errors import InternalError

    class Future:
        def __init__(self, status, error=None, value=None):
            self.status, self.error, self.value = status, error, value

        def result(self, timeout=None):  # distributed's signature
            if self.error is not None:
                raise self.error
            return self.value

    futures = [
        Future("finished", value={"index": 0}),
        Future("finished", error=FutureCancelledError("k", reason="scheduler-connection-lost")),
    ]

    def wait(pending, **kwargs):  # one finishes at a time, as with return_when="FIRST_COMPLETED"
        first = min(pending, key=futures.index)
        return {first}, pending - {first}

    monkeypatch.setattr(distributed, "wait", wait)
    got = sweep._dask_completed(None, futures, 2.0)
    assert next(got) == {"index": 0}
    with pytest.raises(
        InternalError, match=r"^the Dask scheduler went away with 0 of 2 tasks unfinished \(FutureCancelledError\)$"
    ):
        next(got)
    futures = [Future("finished", error=ZeroDivisionError("the task's own"))]
    with pytest.raises(ZeroDivisionError, match="the task's own"):
        next(sweep._dask_completed(None, futures, 2.0))


def test_a_closed_pipe_does_not_skip_a_failed_verification(tmp_path, monkeypatch):
    """``margins --verify --json m.json | head -1``: the table's print found the pipe closed, the exception skipped
    the --verify check that follows it, and the margins were written with exit 0 although a second method
    disagreed.  Now the closed pipe only stops the printing: the failed check is exit 3, nothing written."""
    import io
    import sys

    import l1sym.commands.margins as margins

    class Closed(io.StringIO):
        def write(self, text):
            raise BrokenPipeError(32, "Broken pipe")

    class Stderr(io.StringIO):
        def close(self):  # the old code closed stderr on a broken pipe: keep what it said
            pass

    entry = {"verification": [{"what": "dcgain: phase margin by two methods", "ok": False}]}

    class Report:  # margins_config's typed report, of which the command reads the JSON
        def to_dict(self):
            return {"laws": {"dcgain": entry}}

    monkeypatch.setattr(margins, "margins_config", lambda *a, **k: Report())
    monkeypatch.setattr(margins, "format_margins", lambda report: "law  GM  PM\n  dcgain  ...\n")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "stdout", Closed())
    monkeypatch.setattr(sys, "stderr", Stderr())
    status = main(["margins", "--laws", "dcgain", "--verify", "--json", "m.json"])
    err = sys.stderr.getvalue().strip().splitlines()
    assert status == 3 and len(err) == 1 and "1 margin(s) failed their second-method check" in err[0], (status, err)
    assert list(tmp_path.iterdir()) == []


# -- what a sweep holds (issue 26, "hangs and resources"): estimated before any run, never a copy per run ----------
class _Stop(Exception):
    """Raised in place of the sweep's runs: what was built before them is the test's."""


def _stopped_before_the_runs(monkeypatch):
    import l1sym.simulate.sweep as sweep

    def execute(tasks, *args, **kwargs):
        raise _Stop(tasks)

    monkeypatch.setattr(sweep, "_execute", execute)


@pytest.mark.slow
def test_an_x0_grid_holds_one_desired_response_per_start_not_per_run(monkeypatch):
    """A ``[x0]`` sweep of 1000 draws x 100 starts passed the size check and then allocated 11.2 GiB: each start's
    desired response (10^4 samples) was copied for every draw.  Now the tasks share one per start: 20 draws x 100
    starts of the seed's 10001 samples build under 80 MB (40 MB measured: the starts' responses and their
    evaluation; a copy per run added 2000 x 10001 x 8 B = 160 MB)."""
    import tracemalloc

    from l1sym import default_config
    from l1sym.config.sweep import sweep_spec_from_dict
    from l1sym.simulate.sweep import run_sweep

    values = [0.01 * i for i in range(10)]
    spec = sweep_spec_from_dict(
        {"laws": ["dcgain"], "draws": 20, "seed": 1, "random": {"f1": {"uniform": [-0.1, 0.1]}}}
        | {"x0": {"x1": values, "x2": values}}
    )
    _stopped_before_the_runs(monkeypatch)
    tracemalloc.start()
    try:
        with pytest.raises(_Stop) as stop:
            run_sweep(default_config(), spec, executor="serial", jit=False)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    tasks = stop.value.args[0]
    assert sum(len(t["theta"]) for t in tasks) == 2000
    assert peak < 80e6, f"{peak / 1e6:.0f} MB to build the sweep's tasks"
    # every run still gets its own start's response: the one of the state it starts from
    for t in tasks:
        assert t["y_M"].shape[1:] == (10001, 1) and len(t["y_M_of"]) == len(t["theta"])


MEMORY = [
    (
        "5e6 runs' records",
        {"draws": 5_000_000, "t_final": 0.01},
        r"would hold about 5\.\d+ GB in memory \(about 1\.024 kB per run\); the limit is 4 GB",
    ),
    (
        "a trajectory per run (decimate 1)",
        {"draws": 1_000_000, "t_final": 0.1, "decimate": 1},
        r"would hold about \d+\.?\d* GB in memory .*trajectories every 1 samples.*or a larger decimate",
    ),
    (
        "an [x0] grid of 1e6 starts",
        {"draws": 5, "t_final": 0.1, "x0": {"x1": [0.001 * i for i in range(1000)], "x2": [0.0] * 1000}},
        r"would hold about \d+\.?\d* GB in memory",
    ),
]


@pytest.mark.parametrize("what, spec, words", MEMORY, ids=[c[0] for c in MEMORY])
def test_a_sweep_that_would_not_fit_in_memory_is_refused_before_any_run(
    tmp_path, monkeypatch, capsys, what, spec, words
):
    """The size check counted sample-runs only: 5e6 draws of a short run passed it and then held every run's
    record (about 1 kB each), a trajectory per run more.  Now what the sweep holds is estimated with the size
    check and refused beyond 4 GB, in one line, exit 2, before any draw is run."""
    monkeypatch.chdir(tmp_path)
    x0 = spec.pop("x0", {})
    text = 'laws = ["dcgain"]\nseed = 1\n' + "".join(f"{k} = {v!r}\n" for k, v in spec.items())
    text += "[random]\nf1 = {uniform = [-0.1, 0.1]}\n"
    if x0:
        text += "[x0]\n" + "".join(f"{k} = {v!r}\n" for k, v in x0.items())
    (tmp_path / "spec.toml").write_text(text)
    _stopped_before_the_runs(monkeypatch)
    status = main(["sweep", "--spec", "spec.toml", "--json", "s.json"])
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2 and len(err) == 1 and re.search(words, err[0]), (status, err)
    assert not (tmp_path / "s.json").exists()


WORKERS = [
    # (asked, draws, cores, used, the note)
    (64, 3, 64, 3, r"^3 of the 64 workers asked for: the sweep had 3 tasks"),
    (2, 6, 64, 2, None),
    (8, 12, 4, 8, r"^8 workers on 4 cores, as asked: they share the cores$"),
]


@pytest.mark.parametrize("asked, draws, cores, used, note", WORKERS)
def test_never_more_worker_processes_than_tasks(monkeypatch, asked, draws, cores, used, note):
    """``--workers 64`` on a sweep of 3 runs spawned 63 processes for 2 tasks.  Now a process is started only
    for a task (this process runs the first), and the note says how many of those asked for ran."""
    import l1sym.simulate.sweep as sweep
    from l1sym import default_config
    from l1sym.config.sweep import sweep_spec_from_dict

    started = []

    def feed(pool, pending, here, results, bar, fn=None):  # the pool, without spawning: this process runs the tasks
        for task in pending:
            here(task)

    def start(children):  # records how many workers it was asked for
        started.append(children)
        return types.SimpleNamespace(_processes=children)

    monkeypatch.setattr(sweep, "_start_pool", start)
    monkeypatch.setattr(sweep, "_feed_pool", feed)
    monkeypatch.setattr(sweep, "_stop_pool", lambda pool: None)
    monkeypatch.setattr(sweep, "WORKERS_PAY_S", 0.0)  # workers always pay: the pool is reached
    monkeypatch.setattr(sweep.os, "cpu_count", lambda: cores)
    spec = sweep_spec_from_dict(
        {
            "laws": ["dcgain"],
            "draws": draws,
            "seed": 1,
            "t_final": 0.05,
            "batch": 1,
            "random": {"f1": {"uniform": [-0.1, 0.1]}},
        }
    )
    res = sweep.run_sweep(default_config(), spec, executor="process", workers=asked, jit=False)
    assert len(res.runs) == draws and started == [used - 1] and res.info["workers"] == used
    if note is None:
        assert res.info["executor_note"] is None
    else:
        assert re.search(note, res.info["executor_note"]), res.info["executor_note"]


@pytest.mark.parametrize(
    "name, head", [("x.svg", b"<?xml"), ("x.PDF", b"%PDF-"), ("x.png", b"\x89PNG"), ("x.plot", b"\x89PNG")]
)
def test_a_plot_is_written_in_the_format_its_name_says(tmp_path, monkeypatch, capsys, name, head):
    """``--plot x.svg`` wrote PNG bytes under an SVG name.  Now the name's suffix is the format (SVG, PDF, PNG;
    PNG for a name of no image format)."""
    monkeypatch.chdir(tmp_path)
    assert main(["check", "--laws", "dcgain", "--plot", name]) == 0
    data = (tmp_path / name).read_bytes()
    assert data.startswith(head), data[:16]
    if head == b"<?xml":
        assert b"<svg" in data[:2000]


def test_a_scheduler_address_with_a_trailing_slash_is_the_same_address(monkeypatch):
    """``tcp://host:8786/`` passed the address check and then failed as "not a Dask scheduler".  Now one trailing
    ``/`` is the same address: the probe and the client get it without."""
    import l1sym.simulate.sweep as sweep
    from l1sym.errors import ConfigError

    pytest.importorskip("distributed")
    seen = []

    def probe(address, timeout):
        seen.append(address)
        raise ConfigError("probed")

    monkeypatch.setattr(sweep, "_probe_scheduler", probe)
    with pytest.raises(ConfigError, match="probed"):
        sweep._dask_client("tcp://127.0.0.1:8786/", 1.0)
    assert seen == ["tcp://127.0.0.1:8786"]


def test_json_to_dev_stdout_into_a_pipe_is_refused_before_the_work(tmp_path):
    """``l1sym simulate --json /dev/stdout | ...`` ran the simulation and then failed on the temporary beside
    ``/proc/<pid>/fd/pipe:[...]`` (exit 3).  Now the name is examined as the OS opens it: a pipe, refused, exit 2,
    before any work.  (Into a file, ``> run.json``, it is that file's name and is written.)"""
    import subprocess
    import sys

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env = {**os.environ, "PYTHONPATH": root}
    run = subprocess.run(
        [sys.executable, "-m", "l1sym", "simulate", "--json", "/dev/stdout"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        timeout=120,
    )
    err = run.stderr.decode().strip().splitlines()
    assert run.returncode == 2 and len(err) == 1, (run.returncode, err)
    assert re.search(r"--json '/dev/stdout' is a FIFO \(through '/proc/\d+/fd/pipe:\[\d+\]'\)", err[0]), err
    assert run.stdout == b""


@pytest.mark.skipif(not os.path.isfile("/sys/kernel/mm/transparent_hugepage/enabled"), reason="no such sysfs file")
def test_an_output_in_a_folder_that_makes_no_file_is_refused_before_the_work(tmp_path, monkeypatch, capsys):
    """``--json`` on a sysfs file: its folder passed ``access(W_OK)`` (root) and the temporary failed after the
    work (exit 3).  Now a temporary is made and removed when the output is declared: exit 2 before any work."""
    monkeypatch.chdir(tmp_path)
    target = "/sys/kernel/mm/transparent_hugepage/enabled"
    before = open(target).read()
    status = main(["simulate", "--json", target])
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2 and len(err) == 1, (status, err)
    assert re.search(r"no file can be made in its folder .*|exists and is not writable", err[0]), err
    assert open(target).read() == before
