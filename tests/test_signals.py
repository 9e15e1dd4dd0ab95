"""Interrupted half-way: SIGINT and SIGTERM during a large ``--json`` write and during a long sweep leave no
temporary, no orphan worker and no partial output (the hardening issue, "outputs are all or nothing")."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

psutil = pytest.importorskip("psutil")

LONG = """name = "long"
[plant]
A_m = [[-10.0, -50.0], [1.0, 0.0]]
B_1 = [[2000.0], [0.0]]
C = [[0.0, 1.0]]
[controller]
Ts = 1e-3
[uncertainty]
f1 = 0.05
[simulation]
t_final = 600.0
"""
SPEC = """laws = ["dcgain", "original"]
draws = 4000
seed = 1
t_final = 20.0
[random]
f1 = {uniform = [-0.1, 0.1]}
input_delay = {uniform = [0.0, 0.003]}
"""


def _start(tmp_path, *args):
    env = {**os.environ, "TMPDIR": str(tmp_path / "tmp")}
    (tmp_path / "tmp").mkdir(exist_ok=True)
    # SIGINT back to its default in the child: a shell runs background jobs with SIGINT ignored, and a
    # Python started with SIGINT ignored keeps it ignored (as it should: that is what nohup and & ask for)
    return subprocess.Popen(
        [sys.executable, "-m", "l1sym.cli", *args],
        cwd=tmp_path,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )


def _wait_for(predicate, timeout=120.0):
    end = time.time() + timeout
    while time.time() < end:
        if predicate():
            return True
        time.sleep(0.02)
    return False


def _leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.rglob("*") if p.name.endswith(".l1sym") or p.name.startswith("."))


@pytest.mark.slow
@pytest.mark.parametrize("flag, name", [("--json", "run.json"), ("--mat", "run.mat")])
@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_signal_during_a_large_write(tmp_path, sig, code, flag, name):
    """Interrupted while the JSON (or the MAT-file) is being written, with --npz beside it: neither is written."""
    (tmp_path / "long.toml").write_text(LONG)
    proc = _start(tmp_path, "simulate", "long.toml", flag, name, "--npz", "run.npz")
    writing = _wait_for(lambda: any(p.name.startswith(f".{name}.") for p in tmp_path.iterdir()))
    assert writing, f"the {flag} temporary never appeared"
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == code, err
    assert err.strip().splitlines()[-1].startswith("l1sym simulate: ") and "nothing written" in err
    assert not (tmp_path / name).exists() and not (tmp_path / "run.npz").exists()
    assert _leftovers(tmp_path) == []
    assert list((tmp_path / "tmp").iterdir()) == []


@pytest.mark.slow
@pytest.mark.parametrize(
    "sig, code, group",
    [(signal.SIGINT, 130, True), (signal.SIGTERM, 143, False)],
    ids=["ctrl-c to the group", "sigterm to the parent"],
)
def test_signal_during_a_sweep_leaves_no_worker_and_no_file(tmp_path, sig, code, group):
    (tmp_path / "spec.toml").write_text(SPEC)
    proc = _start(
        tmp_path, "sweep", "--spec", "spec.toml", "--workers", "2", "--json", "s.json", "--csv", "s.csv", "--quiet"
    )
    parent = psutil.Process(proc.pid)
    assert _wait_for(lambda: len(parent.children(recursive=True)) >= 2), "the pool never started"
    time.sleep(1.0)  # the workers are working
    workers = parent.children(recursive=True)
    if group:
        os.killpg(proc.pid, sig)
    else:
        proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == code, err
    assert "Traceback" not in err
    _assert_stopped_clean(tmp_path, workers, "s.json", "s.csv")


def _console_script(tmp_path, text: str) -> Path:
    """An instrumented copy of the console script: ``text`` (run first, in the command and in each pool worker,
    which re-runs the script as ``__mp_main__``), then the command line."""
    script = tmp_path / "l1sym"  # the name l1sym._startup recognises the console script by
    script.write_text(text + "from l1sym.cli import main\nif __name__ == '__main__':\n    sys.exit(main())\n")
    return script


def _assert_stopped_clean(tmp_path, workers, *outputs: str) -> None:
    """A stopped command left no worker, none of its ``outputs``, no temporary beside them and none in ``$TMPDIR``."""
    gone, alive = psutil.wait_procs(workers, timeout=10)
    assert not alive, f"orphan workers: {alive}"
    assert [name for name in outputs if (tmp_path / name).exists()] == []
    assert _leftovers(tmp_path) == []
    assert list((tmp_path / "tmp").iterdir()) == []


def _sweep_watched(tmp_path, script: Path):
    """The two-worker sweep of ``spec.toml`` with ``--json s.json``, run by ``script`` (:func:`_run_watched`)."""
    return _run_watched(
        tmp_path, script, "sweep", "--spec", "spec.toml", "--workers", "2", "--json", "s.json", "--quiet"
    )


def _run_watched(tmp_path, script: Path, *args, timeout: float = 60.0):
    """Run ``script`` in a session of its own, noting its descendants while it runs; (return code, stderr, the
    descendants seen).  A run that does not end within ``timeout`` is killed, with its group, and fails."""
    root = Path(__file__).resolve().parent.parent
    env = {**os.environ, "PYTHONPATH": str(root), "TMPDIR": str(tmp_path / "tmp")}
    (tmp_path / "tmp").mkdir(exist_ok=True)
    proc = subprocess.Popen(
        [sys.executable, str(script), *args],
        cwd=tmp_path,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    parent, seen = psutil.Process(proc.pid), {}
    end = time.time() + timeout
    try:
        while proc.poll() is None and time.time() < end:
            try:
                seen.update((p.pid, p) for p in parent.children(recursive=True))
            except psutil.Error:
                pass
            time.sleep(0.05)
        if proc.poll() is None:
            pytest.fail(f"still running {timeout:g} s after it was started: {script.name} {' '.join(args)}")
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
    return proc.returncode, err, list(seen.values())


@pytest.mark.slow
@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_while_the_pool_hands_out_a_task_stops_the_sweep(tmp_path, sig, code):
    """The intermittent hang of issue 26: a Ctrl-C to a sweep that never exited.  The pool's task handler had
    taken a task before the stop and wrote it after ``terminate()`` had drained the task pipe (CPython stops
    draining when the pipe is empty), into a pipe that no process read any more, and ``terminate()`` joined it
    for ever.  Deterministic: the task handler's first write (a sweep's task is ~0.5 MB) sends the signal, waits
    until the pool is told to stop and a moment more, then writes; the worker starts late (3 s), as on a loaded
    machine, so that no worker reads the pipe meanwhile."""
    (tmp_path / "spec.toml").write_text(SPEC)
    script = _console_script(
        tmp_path,
        "import os, signal, sys, threading, time\n"
        "from multiprocessing import connection\n"
        "if __name__ == '__mp_main__':\n"
        "    time.sleep(3)\n"
        "send = connection.Connection.send\n"
        "armed = [True]\n"
        "def send_late(self, obj):\n"
        "    if armed[0] and isinstance(obj, tuple) and len(obj) == 5 and threading.current_thread() is not "
        "threading.main_thread():\n"
        "        armed[0] = False\n"
        f"        os.kill(os.getpid(), {int(sig)})\n"
        "        me, end = threading.current_thread(), time.time() + 10\n"
        "        while getattr(me, '_state', 0) == 0 and time.time() < end:\n"
        "            time.sleep(0.01)\n"
        "        time.sleep(0.5)\n"
        "        print('handed out', file=sys.stderr)\n"
        "    return send(self, obj)\n"
        "connection.Connection.send = send_late\n",
    )
    rc, err, seen = _sweep_watched(tmp_path, script)
    assert "handed out" in err, f"the pool's first task was not the one held (rc {rc}): {err}"
    assert rc == code, err
    assert "Traceback" not in err
    _assert_stopped_clean(tmp_path, seen, "s.json")


@pytest.mark.slow
def test_a_ctrl_c_while_a_worker_starts_its_interpreter_is_one_line(tmp_path):
    """A Ctrl-C to the group before a starting worker has imported l1sym (its interpreter's site, the editable
    install's finder, multiprocessing's spawn): the worker must have SIGINT blocked from its exec, the parent's
    mask while it spawned.  The pool's first lock started multiprocessing's resource tracker inside ``Pool()``,
    and its start unblocks SIGINT in the calling thread: the workers were spawned with it unblocked and printed
    their traceback (25 of 47 stressed Ctrl-Cs in the first 0.2 s after the workers appeared).  Deterministic:
    the first worker sends the Ctrl-C to the group itself, from the script it re-runs before importing l1sym."""
    (tmp_path / "spec.toml").write_text(SPEC)
    script = _console_script(
        tmp_path,
        "import os, signal, sys\n"
        "if __name__ == '__mp_main__' and 'l1sym' not in sys.modules and not os.path.exists('sent'):\n"
        "    open('sent', 'w').close()\n"
        "    os.killpg(os.getpgid(0), signal.SIGINT)\n",
    )
    rc, err, seen = _sweep_watched(tmp_path, script)
    assert (tmp_path / "sent").exists(), f"no worker started (rc {rc}): {err}"
    assert rc == 130, err
    assert err.splitlines() == ["l1sym sweep: interrupted; nothing written"]
    _assert_stopped_clean(tmp_path, seen, "s.json")


@pytest.mark.slow
def test_a_worker_stopped_while_it_loads_its_kernel_leaves_no_temporary(tmp_path):
    """A worker loads its task's compiled kernel through a symbolic link in a temporary folder of ``$TMPDIR``
    (l1sym.simulate.cache._loadable); the pool's SIGTERM arriving then left the folder behind (1 of 110 stressed
    interrupts).  Deterministic: the worker, as it makes the link, sends the Ctrl-C to its parent and waits in the
    folder's block long enough for the parent to stop the pool."""
    (tmp_path / "spec.toml").write_text(SPEC)
    script = _console_script(
        tmp_path,
        "import os, signal, sys, time\n"
        "if __name__ == '__mp_main__':\n"
        "    symlink = os.symlink\n"
        "    def symlink_then_interrupt(src, dst, *args, **kwargs):\n"
        "        symlink(src, dst, *args, **kwargs)\n"
        "        if str(src).startswith('/proc/self/fd/') and not os.path.exists('sent'):\n"
        "            open('sent', 'w').close()\n"
        "            os.kill(os.getppid(), signal.SIGINT)\n"
        "            time.sleep(2)\n"
        "    os.symlink = symlink_then_interrupt\n",
    )
    rc, err, seen = _sweep_watched(tmp_path, script)
    assert (tmp_path / "sent").exists(), f"no worker loaded a kernel (rc {rc}): {err}"
    assert rc == 130, err
    assert err.splitlines() == ["l1sym sweep: interrupted; nothing written"]
    _assert_stopped_clean(tmp_path, seen, "s.json")


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signals_held_holds_a_signal_that_another_thread_receives(sig):
    """l1sym._startup.signals_held (the Outputs' temporaries, the pool's start): a signal sent to the process
    while the main thread blocks it goes to another thread (OpenBLAS's, tqdm's monitor), and Python runs the
    handler in the main thread anyway -- a mask alone raised the KeyboardInterrupt inside the block.  Held, it is
    raised on the way out, once.  In a process of its own (the signal is real)."""
    code = (
        "import os, signal, sys, threading, time\n"
        "from l1sym._startup import signals_held\n"
        "class Stop(BaseException): pass\n"
        "def stop(signum, frame): raise Stop()\n"
        "signal.signal(signal.SIGTERM, stop)\n"
        "done = threading.Event()\n"
        "other = threading.Thread(target=done.wait)\n"
        "other.start()  # a thread that does not block the signal\n"
        "steps = []\n"
        "try:\n"
        "    with signals_held():\n"
        f"        os.kill(os.getpid(), {int(sig)})\n"
        "        for _ in range(50):\n"
        "            time.sleep(0.002)\n"
        "        steps.append('block')\n"
        "    steps.append('after')\n"
        "except (KeyboardInterrupt, Stop) as exc:\n"
        "    steps.append(type(exc).__name__)\n"
        "for _ in range(50):\n"
        "    time.sleep(0.002)  # a second delivery would be raised here\n"
        "done.set()\n"
        "print(steps)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    raised = "KeyboardInterrupt" if sig == signal.SIGINT else "Stop"
    assert out.stdout.strip() == str(["block", raised])


@pytest.mark.slow
def test_workers_die_with_a_killed_parent(tmp_path):
    """SIGKILL gives the parent no chance to clean up: the workers go anyway (PR_SET_PDEATHSIG)."""
    if not sys.platform.startswith("linux"):
        pytest.skip("PR_SET_PDEATHSIG is Linux's")
    (tmp_path / "spec.toml").write_text(SPEC)
    proc = _start(tmp_path, "sweep", "--spec", "spec.toml", "--workers", "2", "--quiet")
    parent = psutil.Process(proc.pid)
    assert _wait_for(lambda: len(parent.children(recursive=True)) >= 2)
    time.sleep(1.0)
    workers = parent.children(recursive=True)
    proc.kill()
    proc.communicate(timeout=30)
    gone, alive = psutil.wait_procs(workers, timeout=10)
    assert not alive, f"orphan workers: {alive}"


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_after_the_outputs_are_in_place_keeps_them_and_exits_0(tmp_path, sig):
    """An interrupt between the commit and the process's exit keeps the complete files and exits 0 (neither
    "nothing written" nor 130/143).  The console script's own text, with the commit
    sending the signal to its own process the moment the files are in place (deterministic)."""
    script = tmp_path / "l1sym"  # the name l1sym._startup recognises the console script by
    script.write_text(
        "import os, signal, sys\n"
        "from l1sym.io import files\n"
        "commit = files.Outputs.commit\n"
        "def commit_then_signal(self):\n"
        "    written = commit(self)\n"
        f"    os.kill(os.getpid(), {int(sig)})\n"
        "    return written\n"
        "files.Outputs.commit = commit_then_signal\n"
        "from l1sym.cli import main\n"
        "sys.exit(main())\n"
    )
    root = Path(__file__).resolve().parent.parent
    env = {**os.environ, "PYTHONPATH": str(root)}
    run = subprocess.run(
        [sys.executable, str(script), "simulate", "--json", "run.json"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    assert run.returncode == 0, run.stderr
    assert "wrote" in run.stdout and "nothing written" not in run.stderr
    assert json.loads((tmp_path / "run.json").read_text())["t"]


@pytest.mark.parametrize("module", ["l1sym", "l1sym.cli"])
def test_ctrl_c_while_python_m_l1sym_imports_is_one_line(tmp_path, module):
    """Hostile pass 2 (issue 26): ``python -m l1sym`` interrupted while it imports the numerics printed a
    KeyboardInterrupt traceback (the console script was right): the same start-up handling for both.  A
    ``sitecustomize`` on the path installs an import hook that sends SIGINT when casadi is imported (with the
    command's module, after parsing; deterministic, where a timed signal is not)."""
    hook = tmp_path / "hook"
    hook.mkdir()
    (hook / "sitecustomize.py").write_text(
        "import os, signal, sys\n"
        "class Hook:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name == 'casadi':\n"
        "            os.kill(os.getpid(), signal.SIGINT)\n"
        "        return None\n"
        "sys.meta_path.insert(0, Hook())\n"
    )
    root = Path(__file__).resolve().parent.parent
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(hook), str(root)])}
    run = subprocess.run(
        [sys.executable, "-m", module, "check"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    assert run.returncode == 130, run.stderr
    assert run.stderr.splitlines() == ["l1sym: interrupted; nothing written"]


def test_a_pool_worker_ignores_sigint_from_its_first_import_of_l1sym():
    """l1sym._startup.WORKER_ENV: a process spawned by l1sym's pool (the variable naming its parent) ignores SIGINT
    once ``import l1sym`` starts, before numpy, SciPy and CasADi load -- a Ctrl-C to the group during a worker's
    imports printed its traceback; a process the variable does not name as its parent's child keeps Python's
    handler, and so does a program that imports l1sym."""
    from l1sym._startup import WORKER_ENV

    code = "import signal, l1sym; print(signal.getsignal(signal.SIGINT) == signal.SIG_IGN)"

    def ignored(marker):
        env = {k: v for k, v in os.environ.items() if k != WORKER_ENV}
        if marker is not None:
            env[WORKER_ENV] = marker
        out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
        return out.stdout.strip()

    assert ignored(str(os.getpid())) == "True"
    assert ignored(str(os.getpid() + 1)) == "False"  # a grandchild, or another process's variable
    assert ignored(None) == "False"
