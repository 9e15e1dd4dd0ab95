"""The exception tree: every class l1sym raises lives in l1sym/errors.py, and the command line exits 3 for
l1sym's own failures (a compiler failing on generated code) and 2 for bad input (docs/cli.rst)."""

from __future__ import annotations

import ast
import json
import os
import stat
from pathlib import Path

import pytest

import l1sym.errors as errors
from l1sym.cli import main

ROOT = Path(__file__).resolve().parents[1]


def _exception_classes(path: Path) -> list[str]:
    """Classes in ``path`` that derive (by name) from an exception or a warning."""
    tree = ast.parse(path.read_text())
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ClassDef):
            bases = [b.id if isinstance(b, ast.Name) else getattr(b, "attr", "") for b in node.bases]
            if any(b.endswith(("Error", "Exception", "Warning", "Failed", "Missing")) for b in bases):
                out.append(node.name)
    return out


def test_every_error_class_is_in_errors_py():
    """Every exception or warning class a caller can meet; a private one (``_Unusable`` of the compile cache)
    is caught inside its own module and never leaves it."""
    elsewhere = {
        str(p.relative_to(ROOT)): names
        for p in sorted((ROOT / "l1sym").rglob("*.py"))
        if p.name != "errors.py" and (names := [c for c in _exception_classes(p) if not c.startswith("_")])
    }
    assert elsewhere == {}, elsewhere
    assert set(_exception_classes(ROOT / "l1sym" / "errors.py")) == set(errors.__all__)


def test_internal_failures_are_internal_errors_and_bad_input_is_not():
    for cls in (errors.CompileError, errors.InconsistentModelError, errors.VerificationFailed, errors.TargetError):
        assert issubclass(cls, errors.InternalError) and issubclass(cls, errors.L1symError)
    for cls in (errors.ConfigError, errors.DimensionError, errors.StabilityError, errors.OutputError):
        assert not issubclass(cls, errors.InternalError)


@pytest.mark.skipif(os.name != "posix", reason="a fake compiler as a shell script")
def test_a_compiler_that_fails_on_generated_code_exits_3(tmp_path, monkeypatch, capsys):
    """The simulator's compiled loop: a gcc that refuses every file is l1sym's failure (exit 3, one line)."""
    fake = tmp_path / "bin"
    fake.mkdir()
    for name in ("gcc", "cc"):
        script = fake / name
        script.write_text(
            '#!/bin/sh\nif [ "$1" = --version ]; then echo "fake 1.0"; exit 0; fi\necho "no" >&2; exit 1\n'
        )
        script.chmod(script.stat().st_mode | stat.S_IEXEC)
    monkeypatch.setenv("PATH", f"{fake}{os.pathsep}{os.environ['PATH']}")
    monkeypatch.setenv("L1SYM_CACHE_DIR", str(tmp_path / "cache"))
    case = tmp_path / "case.toml"
    seed = (ROOT / "analysis" / "cases" / "seed_siso.toml").read_text()
    assert "t_final = 10.0" in seed
    case.write_text(seed.replace("t_final = 10.0", 't_final = 0.5\nbackend = "jit"\nintegrator = "rk4"'))
    assert main(["simulate", str(case), "--json", str(tmp_path / "run.json")]) == 3
    err = capsys.readouterr().err
    assert err.startswith("l1sym simulate: internal error: ") and "failed on the generated loop" in err, err
    assert "Traceback" not in err and not (tmp_path / "run.json").exists()


# -- the library speaks parameters, the command line flags ---------------------------------------------------------

#: Modules whose strings are text for a command's own output or for generated files (summaries, the reports'
#: index, the C header and Makefile): they may quote a command's options.
PRESENTATION = {
    "cli.py",
    *(
        f"commands/{name}.py"
        for name in ("common", "sil", "simulate", "check", "margins", "codegen", "sweep", "tune", "report")
    ),
    "io/text.py",
    "io/tuned.py",
    "io/report.py",
    "results.py",
    "codegen/texts.py",
    "codegen/targets.py",
    "codegen/target_files.py",
}


def _cli_flags() -> set[str]:
    from l1sym.cli import build_parser

    flags = set()
    for action in build_parser()._actions:
        if action.__class__.__name__ == "_SubParsersAction":
            for sub in action.choices.values():
                flags |= {o for a in sub._actions for o in a.option_strings if o.startswith("--")}
    return flags - {"--help"}


def test_library_messages_name_parameters_not_flags():
    import re

    flags = _cli_flags()
    assert {"--decimate", "--break", "--at", "--executor", "--real"} <= flags
    pattern = re.compile(
        r"(?<![\w-])(" + "|".join(map(re.escape, sorted(flags, key=len, reverse=True))) + r")(?![\w-])"
    )
    found = []
    for path in sorted((ROOT / "l1sym").rglob("*.py")):
        rel = str(path.relative_to(ROOT / "l1sym"))
        if rel in PRESENTATION:
            continue
        tree = ast.parse(path.read_text())
        docstrings = {
            id(node.body[0].value)
            for node in ast.walk(tree)
            if isinstance(node, (ast.Module, ast.FunctionDef, ast.ClassDef)) and ast.get_docstring(node) is not None
        }
        for node in ast.walk(tree):
            if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docstrings:
                found += [f"{rel}:{node.lineno}: {m}" for m in pattern.findall(node.value)]
    assert found == [], found


@pytest.mark.parametrize(
    "command, message, parameter, said",
    [
        ("simulate", "decimate 9 keeps only t = 0 of the run's 3 samples", "decimate", "--decimate 9 keeps only t = 0"),
        ("margins", "loop_break 'actuator' needs the baseline's command", "loop_break", "--break 'actuator' needs"),
        ("check", "at is for a scheduled config; at t = 0 s", "at", "--at is for a scheduled config; at t = 0 s"),
        ("check", "x must have 2 entries (the plant's states); got 3", "x", "--at-state must have 2 entries"),
        (
            "codegen",
            "law 'original' is unstable; it needs allow_unstable=True",
            "allow_unstable",
            "law 'original' is unstable; it needs --allow-unstable",
        ),
        (
            "codegen",
            "out_dir 'g' holds Makefile; pass force=True to overwrite",
            "out_dir",
            "--out 'g' holds Makefile; pass --force to",
        ),
        (
            "report",
            "out_dir 'a' is the study folder analysis_dir 'a'",
            "out_dir",
            "--out 'a' is the study folder --analysis 'a'",
        ),
        (
            "check",
            "--json: the name is 300 bytes; at most 239 here",
            "--json",
            "--json: the name is 300 bytes; at most 239 here",
        ),
        ("simulate", "controller.Ts must be > 0; got -1", None, "controller.Ts must be > 0; got -1"),
    ],
)
def test_the_command_line_says_the_flag_for_the_parameter(command, message, parameter, said):
    from l1sym.cli import flag_text

    text = flag_text(command, errors.ConfigError(message, parameter=parameter))
    assert text.startswith(said), text


def test_a_parameter_error_reaches_the_command_line_as_its_flag(tmp_path, capsys):
    assert main(["simulate", "--decimate", "20000"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("l1sym simulate: error: --decimate 20000 keeps only t = 0 of the run's 10001 samples"), err
    assert main(["check", "--at", "5"]) == 2
    assert "error: --at is for a scheduled config" in capsys.readouterr().err


def test_a_closed_stdout_still_writes_the_files(tmp_path):
    """``l1sym simulate --json run.json | head -1``: the summary cannot be printed (the pipe is closed), but the
    run is done, so its file is written (it was rolled back, with status 0); the status is 141, 128 + SIGPIPE (it was
    0: a closed pipe is not success either; tests/test_boundary.py has the catalogue of commands)."""
    import subprocess
    import sys

    proc = subprocess.Popen(
        [sys.executable, "-m", "l1sym", "simulate", "--json", "run.json"],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    proc.stdout.close()  # the reader is gone before the summary is printed
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 141, err
    assert json.loads((tmp_path / "run.json").read_text())["law"] == "dcgain"
    assert not [p for p in tmp_path.iterdir() if p.name != "run.json"]  # no temporary left
