"""``l1sym report`` runs the studies; the simulate path stays light."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_simulate_path_does_not_import_control_or_matplotlib():
    # scipy.signal (0.65 s) and scipy.optimize are imported lazily too: `import l1sym.simulate.closed_loop` took 1.06 s
    # before, 0.35 s after (reports/performance.md)
    code = (
        "import sys, l1sym.simulate.closed_loop, l1sym.cli, l1sym.commands.simulate; print(sorted(m for m in ('control', 'matplotlib', 'slycot', "
        "'scipy.signal', 'scipy.optimize', 'distributed') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


@pytest.mark.slow
def test_unknown_study_and_missing_directory(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "l1sym.cli", "report", "--only", "nope"], cwd=ROOT, capture_output=True, text=True
    )
    assert proc.returncode == 2 and "unknown study 'nope'" in proc.stderr
    proc = subprocess.run([sys.executable, "-m", "l1sym.cli", "report"], cwd=tmp_path, capture_output=True, text=True)
    assert proc.returncode == 2 and "no study directory 'analysis'" in proc.stderr


@pytest.mark.slow
def test_report_writes_section3(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "l1sym.cli", "report", "--only", "seed_section3", "--out", str(tmp_path)],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr
    md = (tmp_path / "seed_section3.md").read_text()
    assert "Identical steady state of both laws: holds" in md
    for fig in ("fig3", "fig4", "fig5", "fig6_7", "fig8_9", "fig10"):
        assert (tmp_path / f"seed_{fig}.png").stat().st_size > 10_000


@pytest.mark.slow
def test_report_prints_progress_and_wrote_lines_as_it_goes_and_writes_the_index(tmp_path):
    """Two tiny studies (written here): one progress line as each starts and one as it ends (with its time), a
    'made' line per file as it appears (the report is all or nothing: files reach --out at the end, each with its
    'wrote' line), and reports/README.md with one line per study and its headline."""
    studies = tmp_path / "analysis"
    (studies / "bench").mkdir(parents=True)
    for name, head in (("alpha", "A holds at 3 points."), ("beta", "B fails.")):
        (studies / f"{name}.py").write_text(
            f'"""Study {name}: a test."""\nfrom pathlib import Path\n\n\n'
            "def run(out_dir, progress=True, full=False):\n"
            f"    (Path(out_dir) / '{name}.png').write_bytes(b'png')\n"
            f"    p = Path(out_dir) / '{name}.md'\n"
            f"    p.write_text('# Study {name}' + (' (full)' if full else '') + '\\n\\n**Headline.** {head}\\n')\n"
            "    return p\n"
        )
    (studies / "bench" / "bench_slow.py").write_text(
        '"""A benchmark."""\n\ndef run(out_dir):\n    raise SystemExit("benchmarks must not run by default")\n'
    )
    out = tmp_path / "reports"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}  # this checkout's l1sym, run from elsewhere
    proc = subprocess.run(
        [sys.executable, "-m", "l1sym.cli", "report", "--analysis", str(studies), "--out", str(out), "--workers", "1"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        env=env,
    )
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[0].startswith("[1/2] alpha: Study alpha: a test")
    assert any(ln.startswith("[1/2] alpha: done in ") for ln in lines)
    assert any(ln.startswith("[2/2] beta: done in ") for ln in lines)
    assert lines.index(f"  made {out / 'alpha.png'}") < lines.index(next(ln for ln in lines if "[2/2] beta:" in ln))
    assert lines.index(f"  wrote {out / 'alpha.png'}") > lines.index(
        next(ln for ln in lines if "[2/2] beta: done" in ln)
    )
    assert lines[-1] == f"  wrote {out / 'README.md'}"
    index = (out / "README.md").read_text()
    assert "- [Study alpha](alpha.md) (" in index and "A holds at 3 points." in index and "B fails." in index
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "l1sym.cli",
            "report",
            "--analysis",
            str(studies),
            "--out",
            str(out),
            "--only",
            "beta",
            "--full",
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        env=env,
    )
    assert proc.returncode == 0 and "# Study beta (full)" in (out / "beta.md").read_text()
    assert "Study alpha" in (out / "README.md").read_text()  # the index keeps the reports already there


def test_report_runs_the_studies_on_processes_the_longest_of_the_last_run_first(tmp_path):
    """Issue 28: with more than one worker each study runs in a process of its own; a study's ``[k/N]`` line comes
    when it starts (a process is free), its ``made`` lines before its ``done`` line, the ``wrote`` lines at the
    commit; the next run starts the study that took longest first (its time kept in the cache folder), and a study's
    ``progress`` is off (two bars on one terminal)."""
    studies = tmp_path / "analysis"
    studies.mkdir()
    for name, wait in (("alpha", 0.0), ("beta", 1.5), ("gamma", 0.0)):
        (studies / f"{name}.py").write_text(
            f'"""Study {name}."""\nimport os, time\nfrom pathlib import Path\n\n\n'
            "def run(out_dir, progress=True, full=False):\n"
            f"    time.sleep({wait})\n"
            f"    (Path(out_dir) / '{name}.png').write_bytes(b'png')\n"
            f"    p = Path(out_dir) / '{name}.md'\n"
            f"    p.write_text('# Study {name}\\n\\n**Headline.** pid ' + str(os.getpid()) + ' progress ' + str(progress))\n"
            "    return p\n"
        )
    out = tmp_path / "reports"
    env = {**os.environ, "PYTHONPATH": str(ROOT), "XDG_CACHE_HOME": str(tmp_path / "cache")}
    env.pop("L1SYM_CACHE_DIR", None)
    argv = [sys.executable, "-m", "l1sym.cli", "report", "--analysis", str(studies), "--out", str(out)]
    runs = []
    for _ in range(2):
        proc = subprocess.run([*argv, "--workers", "2"], cwd=tmp_path, capture_output=True, text=True, env=env)
        assert proc.returncode == 0, proc.stderr
        runs.append(proc.stdout.splitlines())
    first, second = runs
    assert first[0] == "3 studies on 2 processes, the longest of the last run first"
    assert [ln.split(":")[0] for ln in first if ln.startswith("[") and not ln.endswith(" s)")] == [
        "[1/3] alpha",
        "[2/3] beta",
        "[3/3] gamma",
    ]  # nothing timed yet: the order found
    assert [ln.split(":")[0] for ln in second if ln.startswith("[") and not ln.endswith(" s)")][0] == "[1/3] beta"
    for lines in runs:
        for name in ("alpha", "beta", "gamma"):
            done = next(i for i, ln in enumerate(lines) if ln.startswith("[") and f"] {name}: done in " in ln)
            assert lines.index(f"  made {out / (name + '.png')}") < done
            assert lines.index(f"  wrote {out / (name + '.png')}") > done
        assert lines[-1] == f"  wrote {out / 'README.md'}"
    pids = {(out / f"{n}.md").read_text().split("pid ")[1].split()[0] for n in ("alpha", "beta", "gamma")}
    assert str(os.getpid()) not in pids and 1 <= len(pids) <= 2  # two processes, each reused
    assert all((out / f"{n}.md").read_text().endswith("progress False") for n in ("alpha", "beta", "gamma"))


@pytest.mark.parametrize(
    "signum, status, word", [(signal.SIGTERM, 143, "terminated"), (signal.SIGINT, 130, "interrupted")]
)
def test_a_parallel_report_stopped_while_its_studies_run_leaves_nothing(tmp_path, signum, status, word):
    """Issue 28 with issue 26's contract: a SIGTERM or Ctrl-C while two studies run in their processes stops both
    (no process of the report is left) and leaves neither --out nor the private folder."""
    studies = tmp_path / "analysis"
    studies.mkdir()
    for name in ("alpha", "beta"):
        (studies / f"{name}.py").write_text(
            f'"""Study {name}."""\nimport os, time\nfrom pathlib import Path\n\n\n'
            "def run(out_dir, full=False):\n"
            f"    (Path(out_dir) / '{name}.png').write_bytes(b'png')\n"
            f"    (Path({str(tmp_path / 'pids')!r}) / '{name}').write_text(str(os.getpid()))\n"
            "    time.sleep(120)\n"
        )
    (tmp_path / "pids").mkdir()
    env = {**os.environ, "PYTHONPATH": str(ROOT), "XDG_CACHE_HOME": str(tmp_path / "cache")}
    proc = subprocess.Popen(
        [sys.executable, "-m", "l1sym.cli", "report", "--analysis", str(studies), "--out", "rep", "--workers", "2"],
        cwd=tmp_path,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # the signal to the report's group, as a terminal's Ctrl-C
    )
    try:
        made = 0
        for line in proc.stdout:
            made += line.startswith("  made ")
            if made == 2:
                break
        while len(list((tmp_path / "pids").iterdir())) < 2:
            time.sleep(0.05)
        os.killpg(proc.pid, signum)
        _, err = proc.communicate(timeout=120)
    finally:
        proc.kill()
    assert proc.returncode == status and err.strip().endswith(f"l1sym report: {word}; nothing written"), err
    left = sorted(p.name for p in tmp_path.iterdir() if p.name != "cache")
    assert left == ["analysis", "pids"], left  # no --out, no private folder
    for f in (tmp_path / "pids").iterdir():  # each study's process stopped with the report
        with pytest.raises(ProcessLookupError):
            os.kill(int(f.read_text()), 0)


def _study(folder: Path, name: str, body: str) -> None:
    folder.mkdir(exist_ok=True)
    (folder / f"{name}.py").write_text(
        "from pathlib import Path\n\n\ndef run(out_dir, full=False):\n"
        f"    out_dir = Path(out_dir)\n    out_dir.mkdir(parents=True, exist_ok=True)\n"
        f"{body}\n"
    )


def test_report_is_all_or_nothing(tmp_path):
    """A failing second study leaves none of the first study's files in --out.
    Studies write into a private folder whose files reach --out only when every study succeeded."""
    from l1sym.io.report import run_studies

    ana = tmp_path / "ana"
    _study(
        ana,
        "a_ok",
        "    (out_dir / 'a.md').write_text('a')\n    (out_dir / 'fig' ).mkdir()\n"
        "    (out_dir / 'fig' / 'a.png').write_bytes(b'png')\n    return out_dir / 'a.md'",
    )
    _study(ana, "b_fails", "    (out_dir / 'b.md').write_text('b')\n    raise RuntimeError('b fails')")
    out = tmp_path / "rep"
    with pytest.raises(RuntimeError, match="b fails"):
        run_studies(ana, out)
    assert not out.exists()
    out.mkdir()
    (out / "a.md").write_text("old")
    (out / "a.md").chmod(0o640)
    with pytest.raises(RuntimeError, match="b fails"):
        run_studies(ana, out)
    assert sorted(p.name for p in out.iterdir()) == ["a.md"] and (out / "a.md").read_text() == "old"
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no staging folder left
    assert run_studies(ana, out, ["a_ok"]) == [out / "a.md", out / "README.md"]
    assert (out / "a.md").read_text() == "a" and (out / "fig" / "a.png").read_bytes() == b"png"
    assert (out / "a.md").stat().st_mode & 0o777 == 0o640  # an existing file keeps its mode
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []
