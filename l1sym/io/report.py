"""The report runner (``l1sym report``): every study in ``analysis/`` writes its markdown and PNG, and the
helpers the studies share (tables, the machine line).
"""

from __future__ import annotations

import importlib.util
import inspect
import json
import multiprocessing as mp
import multiprocessing.connection
import os
import platform
import re
import shutil
import signal
import stat
import tempfile
import threading
import time
from collections.abc import Sequence
from contextlib import nullcontext
from pathlib import Path
from typing import Any

import casadi
import numpy as np

from .._startup import WORKER_ENV
from ..errors import ConfigError, OutputError
from ..simulate.cache import cache_dir, cache_enabled
from ..simulate.sweep import _worker_start
from ..threads import single_blas
from .files import TEMP_SUFFIX, Outputs, check_target, kind_of, write_text_atomic

__all__ = ["markdown_table", "machine_line", "discover_studies", "run_studies", "write_index", "headline"]


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[Any]], fmt: str = ".4g") -> str:
    """A GitHub markdown table; floats formatted with ``fmt``, bars in cells escaped."""

    def cell(v: Any) -> str:
        if isinstance(v, (float, np.floating)):
            return "n/a" if not np.isfinite(v) else format(float(v), fmt)
        return str(v).replace("|", "\\|")  # a bar inside a cell (|y|) would split the column

    header = [str(h).replace("|", "\\|") for h in header]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def machine_line() -> str:
    """Where a measurement ran, for reports."""
    version = casadi.__version__  # type: ignore[attr-defined]  # casadi's stubs leave out __version__
    return (
        f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
        f"CasADi {version}, NumPy {np.__version__}"
    )


def discover_studies(analysis_dir: str | Path) -> list[Path]:
    """The study scripts under ``analysis_dir`` (benchmarks in sub-folders included): ``*.py``
    files defining ``run(out_dir)``, top-level studies first."""
    analysis_dir = Path(analysis_dir)
    if not analysis_dir.is_dir():
        raise ConfigError(
            f"no study directory {str(analysis_dir)!r}: run 'l1sym report' from a checkout "
            "of l1sym or give analysis_dir",
            parameter="analysis_dir",
        )
    found = [
        p
        for p in sorted(analysis_dir.rglob("*.py"), key=lambda p: (len(p.parts), p))
        if not p.name.startswith("_") and p.is_file() and b"def run(" in p.read_bytes()
    ]
    if not found:
        raise ConfigError(f"no study (a .py file defining run(out_dir)) in {str(analysis_dir)!r}")
    return found


def _snapshot(out_dir: Path) -> dict[Path, int]:
    """Every file under ``out_dir`` with its modification time (ns)."""
    if not out_dir.is_dir():
        return {}
    return {f: f.stat().st_mtime_ns for f in out_dir.iterdir() if f.is_file() and not f.name.startswith(".")}


class _Watcher:
    """Reports the files a study writes as they appear (a poll of the output folder every ``period`` s, in a
    thread; studies write through renames, so a file seen is complete).  ``shown_as`` maps a file to the name
    the line shows (the report's private folder to ``--out``), ``verb`` starts the line."""

    def __init__(self, out_dir: Path, log, period: float = 0.5, shown_as=None, verb: str = "wrote"):
        self.out_dir, self.log, self.period = out_dir, log, period
        self.shown_as, self.verb = shown_as or (lambda f: f), verb
        self.seen = _snapshot(out_dir)
        self.stop_event = threading.Event()
        self.lock = threading.Lock()
        self.thread = threading.Thread(target=self._loop, daemon=True)

    def poll(self) -> None:
        with self.lock:  # the thread's poll and the parallel runner's (before a study's done line)
            now = _snapshot(self.out_dir)
            for f in sorted(now):
                if self.seen.get(f) != now[f]:
                    self.log(f"  {self.verb} {self.shown_as(f)}")
            self.seen = now

    def _loop(self) -> None:
        while not self.stop_event.wait(self.period):
            self.poll()

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.stop_event.set()
        self.thread.join()
        self.poll()
        return False


def headline(md_text: str) -> str:
    """A report's headline: its ``**Headline.**`` line if it has one, else its first bullet (markdown links and
    emphasis kept; cut at 300 characters)."""
    lines = md_text.splitlines()
    pick = next((ln for ln in lines if ln.startswith("**Headline")), None)
    if pick is None:
        pick = next((ln for ln in lines if ln.startswith("- ")), "")
    pick = pick.split("**", 2)[-1].strip() if pick.startswith("**Headline") else pick[2:].strip()
    return pick if len(pick) <= 300 else pick[:297].rsplit(" ", 1)[0] + " ..."


#: The first lines of the index ``l1sym report`` writes: a ``README.md`` that does not start so is someone else's.
INDEX_HEAD = "# Reports\n\nGenerated by `l1sym report`"


def write_index(out_dir: str | Path, timings: dict[str, float] | None = None) -> Path:
    """``README.md`` of ``out_dir``: one line per report found there (its title, headline, link), studies
    first, then the benchmarks' reports (``bench_*``, ``performance``, ``codegen``, ``targets``), each with the
    time of its last run by ``l1sym report`` when known (``timings``, else the previous index's)."""
    return write_text_atomic(Path(out_dir) / "README.md", index_text(out_dir, timings))


def index_text(out_dir: str | Path, timings: dict[str, float] | None = None, staged: Path | None = None) -> str:
    """The text of :func:`write_index`'s index, of the reports in ``out_dir`` and those in ``staged`` (a report
    run's private folder, whose files replace ``out_dir``'s of the same name when committed)."""
    out_dir = Path(out_dir)
    index = out_dir / "README.md"
    before = {}  # the times of the reports not rerun, from the index written last
    if index.is_file():
        for m in re.finditer(r"^- \[.*?\]\(([^)]+\.md)\) \((\d+) s\)", index.read_text(encoding="utf-8"), re.M):
            before[m.group(1)] = float(m.group(2))
    timings = {**before, **(timings or {})}
    found = {f.name: f for folder in (out_dir, staged) if folder is not None for f in folder.glob("*.md")}
    found.pop("README.md", None)
    reports = [found[name] for name in sorted(found)]
    bench = {"performance", "codegen", "targets"}
    lines = [
        "# Reports",
        "",
        "Generated by `l1sym report` (studies: `analysis/*.py`; benchmarks: `analysis/bench/*.py`, run by "
        "`l1sym report --bench`). One line per report: what it shows, its headline finding. Never edited "
        "by hand: rerun the study.",
        "",
    ]
    for group, members in (
        ("Studies", [f for f in reports if not (f.stem.startswith("bench_") or f.stem in bench)]),
        ("Benchmarks (`--bench`)", [f for f in reports if f.stem.startswith("bench_") or f.stem in bench]),
    ):
        if not members:
            continue
        lines += [f"## {group}", ""]
        for f in members:
            text = f.read_text(encoding="utf-8")
            title = next((ln[2:].strip() for ln in text.splitlines() if ln.startswith("# ")), f.stem)
            took = f" ({timings[f.name]:.0f} s)" if f.name in timings else ""
            lines.append(f"- [{title}]({f.name}){took}: {headline(text) or 'see the report'}")
        lines.append("")
    return "\n".join(lines)


def _first_doc_line(module) -> str:
    doc = (module.__doc__ or "").strip().splitlines()
    return doc[0].rstrip(".") if doc else ""


def _check_out(out_dir: str | Path, analysis_dir: str | Path) -> Path:
    """``out_dir``: a directory (or a name to create), not the study folder nor inside it; checked before any
    work."""
    if not isinstance(out_dir, (str, Path)) or not str(out_dir) or "\0" in str(out_dir):
        raise OutputError(f"out_dir must be a folder name; got {out_dir!r}", parameter="out_dir")
    out = Path(os.path.realpath(out_dir))
    if out.exists() and not out.is_dir():
        kind = "a file" if out.is_file() else kind_of(out.stat().st_mode)
        raise OutputError(f"out_dir {str(out_dir)!r} exists and is {kind}; give a folder", parameter="out_dir")
    studies = Path(os.path.realpath(analysis_dir))
    if out == studies or studies in out.parents:
        raise OutputError(
            f"out_dir {str(out_dir)!r} is the study folder analysis_dir {str(analysis_dir)!r} or inside it; "
            "reports go elsewhere (default: reports)",
            parameter="out_dir",
        )
    base = next(p for p in (out, *out.parents) if p.exists())
    if not base.is_dir() or not os.access(base, os.W_OK | os.X_OK):
        raise OutputError(f"out_dir {str(out_dir)!r}: the folder {str(base)!r} is not writable", parameter="out_dir")
    return out


def _select(studies: list[Path], analysis_dir: str | Path, only: Sequence[str], bench: bool) -> list[Path]:
    if not bench and not only:
        return [p for p in studies if p.parent == Path(analysis_dir)]
    names = {p.stem for p in studies}
    for name in only:
        if name not in names:
            raise ConfigError(f"unknown study {name!r}; studies: {', '.join(sorted(names))}")
    return [p for p in studies if p.stem in only] if only else studies


def _load_study(script: Path):
    spec = importlib.util.spec_from_file_location(f"l1sym_study_{script.stem}", script)
    assert spec is not None and spec.loader is not None  # a path ending in .py always has a source loader
    module = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(module)
    except (SyntaxError, UnicodeDecodeError) as exc:
        raise ConfigError(f"study {str(script)!r} is not a readable Python file: {type(exc).__name__}") from None
    return module


def _check_targets(out: Path, out_dir: str | Path, studies: list[Path]) -> None:
    """Before any study runs: the index and each study's report (``<stem>.md``, the studies' convention) as
    targets under ``out`` (not a FIFO, a directory, a device...), and an index there that ``l1sym report`` wrote
    (``--out .`` in a checkout must not replace the project's README.md)."""
    if not out.is_dir():
        return
    for name in ["README.md", *(f"{p.stem}.md" for p in studies)]:
        _out_dir_target(check_target, Path(out_dir) / name, "out_dir")
    index = out / "README.md"
    if index.is_file():
        with open(index, "rb") as fh:
            head = fh.read(len(INDEX_HEAD.encode()))
        if head != INDEX_HEAD.encode():
            raise OutputError(
                f"out_dir {str(out_dir)!r} has a README.md that l1sym report did not write (its index starts "
                f"{INDEX_HEAD.splitlines()[0]!r}); give another folder",
                parameter="out_dir",
            )


def _out_dir_target(check, path: Path, what: str):
    """``check(path, what)``, its refusal about the parameter ``out_dir`` (``--out`` on the command line)."""
    try:
        return check(path, what)
    except OutputError as exc:
        raise OutputError(str(exc), parameter="out_dir") from None


def _stage_outputs(stage: Path, out_dir: str | Path, outputs: Outputs) -> None:
    """Every file the studies wrote in ``stage`` declared as an output under ``out_dir`` (each target checked
    before any is committed) and moved onto its temporary there (with the mode of the file it replaces)."""
    outputs.folder(out_dir, "out_dir")
    files = sorted(p for p in stage.rglob("*") if p.is_file())
    targets = []
    for src in files:
        rel = src.relative_to(stage)
        outputs.folder(Path(out_dir) / rel.parent, "out_dir")
        targets.append(Path(out_dir) / rel)
        _out_dir_target(outputs.add, targets[-1], "out_dir")
    for src, target in zip(files, targets):
        tmp = outputs.path(target)
        mode = stat.S_IMODE(tmp.stat().st_mode)
        shutil.move(src, tmp)
        os.chmod(tmp, mode)


def run_studies(
    analysis_dir: str | Path,
    out_dir: str | Path,
    only: Sequence[str] = (),
    *,
    bench: bool = False,
    full: bool = False,
    log=None,
    outputs: Outputs | None = None,
    workers: int | None = None,
) -> list[Path]:
    """Run every study of ``analysis_dir`` (or those named in ``only``) into ``out_dir`` (benchmarks in
    sub-folders only with ``bench`` or by name), then write the index ``out_dir/README.md``.

    All or nothing: before any study runs, ``out_dir``, its index and each study's ``<stem>.md`` are checked as
    targets (a FIFO or a directory of that name is refused, and so is a ``README.md`` that is not this index:
    ``--out .`` in a checkout); the studies write into a private folder, whose files are checked as targets
    when every study has succeeded and committed with the index as one :class:`~l1sym.io.files.Outputs`
    transaction (all renamed, or every target as it was); a failed or interrupted report leaves ``out_dir`` as
    it was (created only at the end).  While the studies run, ``log`` gets a ``made`` line per file as it
    appears (named as it will be under ``out_dir``); the ``wrote`` lines come with the commit.

    Parameters
    ----------
    full : the studies' long versions (``run(out_dir, full=True)``: finer grids, longer runs)
    log : called with each progress line (the study starting, each file it makes, the study done with its time,
        each file written); default: silent
    outputs : the caller's transaction (the command line's): the files are added to it, and committed by the
        caller (no ``wrote`` lines then); default: committed here
    workers : studies run at once, each in a process of its own (spawned; one BLAS thread each), the longest in
        the last run first (their times kept in l1sym's cache folder, ``report-times.json``; a study not timed
        yet before those that were); a study is started only when a process is free, so its ``[k/N]`` line says
        it started.  Default: the number of cores, at most the number of studies; 1: every study in this
        process, one after the other, in the order found

    Returns
    -------
    The reports under ``out_dir`` (one per study), then the index.

    Raises
    ------
    ConfigError
        ``out_dir`` exists and is not a folder, is the study folder or inside it, or cannot be written; a target
        in it that is not a regular file, or a ``README.md`` that is not the index; an unknown study in
        ``only``; a study that is not readable Python.
    """
    log = log or (lambda line: None)
    analysis_dir = Path(analysis_dir)
    out = _check_out(out_dir, analysis_dir)
    studies = _select(discover_studies(analysis_dir), analysis_dir, only, bench)
    _check_targets(out, out_dir, studies)
    base = next(p for p in (out, *out.parents) if p.exists())
    own = outputs is None
    with Outputs() if outputs is None else nullcontext(outputs) as txn:
        stage = Path(tempfile.mkdtemp(dir=base, prefix=f".{out.name or 'reports'}.", suffix=TEMP_SUFFIX))
        try:
            if workers is None:
                workers = min(os.cpu_count() or 1, len(studies))
            if workers > 1 and len(studies) > 1:
                written, timings = _run_parallel(studies, analysis_dir, stage, out, full, log, workers)
            else:
                written, timings = _run_staged(studies, analysis_dir, stage, out, full, log)
            index = index_text(out, timings, staged=stage)
            _stage_outputs(stage, out_dir, txn)
        finally:
            shutil.rmtree(stage, ignore_errors=True)
        txn.write_text(Path(out_dir) / "README.md", index)
        if own:
            for name in txn.commit():
                log(f"  wrote {name}")
    return [*(out / p.relative_to(stage) if p.is_relative_to(stage) else p for p in written), out / "README.md"]


def _run_staged(studies: list[Path], analysis_dir: Path, stage: Path, out: Path, full: bool, log):
    """Run each study into ``stage`` with its progress lines; returns (the reports, their times in s)."""
    written, timings, start_all = [], {}, time.perf_counter()
    kept: dict[str, float] = {}
    for k, script in enumerate(studies, 1):
        module = _load_study(script)
        is_bench = script.parent != analysis_dir
        log(f"[{k}/{len(studies)}] {script.stem}{' (benchmark)' if is_bench else ''}: {_first_doc_line(module)} ...")
        start, cpu = time.perf_counter(), _cpu_s()
        with _Watcher(stage, log, shown_as=lambda f: out / f.relative_to(stage), verb="made"):
            md = Path(module.run(stage) if is_bench else module.run(stage, full=full))
        timings[md.name], cpu = time.perf_counter() - start, _cpu_s() - cpu
        kept[_study_key(script)] = timings[md.name]
        written.append(md)
        log(
            f"[{k}/{len(studies)}] {script.stem}: done in {timings[md.name]:.1f} s "
            f"(CPU {cpu:.1f} s; elapsed {time.perf_counter() - start_all:.1f} s)"
        )
    _keep_times(kept)
    return written, timings


#: The studies' times of the last run (s, by study file), in l1sym's cache folder (not read nor written with
#: ``--no-cache``): the parallel report starts the longest first.
TIMES_FILE = "report-times.json"


def _times_path() -> Path | None:
    try:
        return cache_dir() / TIMES_FILE if cache_enabled() else None  # --no-cache: the order found
    except Exception:  # noqa: BLE001  # no cache folder (not writable, ...): no order from the last run
        return None


def _last_times() -> dict[str, float]:
    path = _times_path()
    try:
        data = json.loads(path.read_text(encoding="utf-8")) if path is not None else {}
    except (OSError, ValueError):
        return {}
    return {str(k): float(v) for k, v in data.items() if isinstance(v, (int, float))} if isinstance(data, dict) else {}


def _keep_times(times: dict[str, float]) -> None:
    """The studies' times merged into :data:`TIMES_FILE` (best effort: a cache that cannot be written only loses
    the order)."""
    path = _times_path()
    if path is None:
        return
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        write_text_atomic(path, json.dumps({**_last_times(), **times}, indent=1, sort_keys=True))
    except (OSError, OutputError):
        pass


def _study_key(script: Path) -> str:
    return str(Path(os.path.realpath(script)))


def _cpu_s() -> float:
    """CPU seconds of this process and of its children waited for (a study's own process pool), user and system:
    what a study costs on a machine that others share."""
    try:
        import resource
    except ImportError:  # not a Unix: this process only
        return time.process_time()
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _study_worker(stage: str, full: bool, parent: int, conn) -> None:
    """A process of :func:`_run_parallel`: runs the studies it is sent (``(script, is_bench)``, one at a time;
    ``None``: stop) into ``stage``; SIGINT left to the parent (it stops every study), killed with its parent
    (Linux), one BLAS thread.  Sends ``("ok", report, seconds)`` or ``("error", exception)`` per study."""
    _worker_start(parent)  # the sweep workers' start-up: the same signals rule
    while True:
        try:
            job = conn.recv()
        except EOFError:  # the parent is gone
            return
        if job is None:
            return
        script, is_bench = job
        try:
            module = _load_study(Path(script))
            kwargs: dict[str, Any] = {} if is_bench else {"full": full}
            if not is_bench and "progress" in inspect.signature(module.run).parameters:
                kwargs["progress"] = False  # two studies' bars on one terminal would overwrite each other
            with single_blas():
                start, cpu = time.perf_counter(), _cpu_s()
                md = module.run(Path(stage), **kwargs)
                took, cpu = time.perf_counter() - start, _cpu_s() - cpu
            conn.send(("ok", str(md), took, cpu))
        except BaseException as exc:  # noqa: BLE001  # every failure goes to the parent, which stops the report
            try:
                conn.send(("error", exc))
            except Exception:  # noqa: BLE001  # an exception that does not pickle: its type and text
                conn.send(("error", RuntimeError(f"{type(exc).__name__}: {exc}")))
            return


def _run_parallel(studies: list[Path], analysis_dir: Path, stage: Path, out: Path, full: bool, log, workers: int):
    """:func:`_run_staged` on ``workers`` processes: the longest study of the last run first, a study sent to a
    process when it is free (its ``[k/N]`` line then); the first failure (or an interrupt) stops every study and is
    raised."""
    last = _last_times()
    known = [s for s in studies if _study_key(s) in last]
    order = [s for s in studies if _study_key(s) not in last] + sorted(known, key=lambda s: -last[_study_key(s)])
    modules = {s: _load_study(s) for s in order}  # a study that is not Python is refused before any runs
    n = len(order)
    workers = min(workers, n)
    log(f"{n} studies on {workers} processes, the longest of the last run first")
    ctx = mp.get_context("spawn")
    queue = list(order)
    procs: list[tuple[Any, Any]] = []  # (process, connection)
    busy: dict[Any, tuple[Path, int]] = {}  # connection -> (study, k)
    results: dict[Path, tuple[Path, float]] = {}
    start_all = time.perf_counter()
    started = 0
    try:
        with _Watcher(stage, log, shown_as=lambda f: out / f.relative_to(stage), verb="made") as watcher:
            procs = [_spawn(ctx, stage, full) for _ in range(workers)]
            idle = [conn for _, conn in procs]
            while queue or busy:
                while queue and idle:
                    script, conn = queue.pop(0), idle.pop(0)
                    started += 1
                    is_bench = script.parent != analysis_dir
                    log(
                        f"[{started}/{n}] {script.stem}{' (benchmark)' if is_bench else ''}: "
                        f"{_first_doc_line(modules[script])} ..."
                    )
                    conn.send((str(script), is_bench))
                    busy[conn] = (script, started)
                ready: list[Any] = mp.connection.wait(list(busy))  # our pipes (typed as any waitable)
                for conn in ready:
                    script, k = busy.pop(conn)
                    try:
                        msg = conn.recv()
                    except EOFError:
                        raise RuntimeError(
                            f"study {script.stem}: its process ended without a result (killed, e.g. by the "
                            "out-of-memory killer?)"
                        ) from None
                    if msg[0] == "error":
                        raise msg[1]
                    md, took, cpu = Path(msg[1]), msg[2], msg[3]
                    results[script] = (md, took)
                    idle.append(conn)
                    watcher.poll()  # the study's files made before its done line
                    log(
                        f"[{k}/{n}] {script.stem}: done in {took:.1f} s (CPU {cpu:.1f} s; elapsed "
                        f"{time.perf_counter() - start_all:.1f} s)"
                    )
            for _, conn in procs:
                conn.send(None)
            for proc, _ in procs:
                proc.join()
    except BaseException:  # the other studies stopped now (and gone before the private folder is removed)
        for proc, _ in procs:
            proc.terminate()
        for proc, _ in procs:
            proc.join()
        raise
    finally:
        for _, conn in procs:
            conn.close()
    _keep_times({_study_key(s): results[s][1] for s in order})
    written = [results[s][0] for s in studies]  # the reports in the order found
    timings = {results[s][0].name: results[s][1] for s in studies}
    return written, timings


def _spawn(ctx, stage: Path, full: bool):
    """A study process started (SIGINT blocked while it spawns, as the sweep's workers are: a Ctrl-C then reaches
    this process, held until the mask is restored, and the child ignores it from its first import of l1sym)."""
    here, there = ctx.Pipe()
    held = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT}) if hasattr(signal, "pthread_sigmask") else None
    marked = os.environ.get(WORKER_ENV)
    try:
        os.environ[WORKER_ENV] = str(os.getpid())
        proc = ctx.Process(target=_study_worker, args=(str(stage), full, os.getpid(), there), name="l1sym-report")
        proc.start()
    finally:
        if marked is None:
            os.environ.pop(WORKER_ENV, None)
        else:
            os.environ[WORKER_ENV] = marked
        if held is not None:
            signal.pthread_sigmask(signal.SIG_SETMASK, held)
    there.close()
    return proc, here
