"""The compile cache (l1sym.simulate.cache): a loaded library is code that runs.

A catalogue of what can be in the cache instead of a genuine entry -- another entry's library, a foreign library
with a constructor, a truncated, empty, garbage, FIFO, directory, symlink, group-writable or unreadable entry, a
manifest of another key or of no known form, an unusable cache folder -- each run in a fresh process (a library
verified once stays loaded for its process) against the same run in CasADi's virtual machine: the result is
right, exit 0, and one warning says what was found; nothing found is loaded.  Concurrent writers:
tests/test_architecture.py.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import stat
import subprocess
import sys
import textwrap
import warnings
from pathlib import Path

import numpy as np
import pytest

import l1sym
from l1sym.simulate import cache

pytestmark = pytest.mark.skipif(cache.compiler() is None, reason="needs a C compiler")

#: One run in a fresh process: its u_a, the cache's verdict and the cache's warnings, as JSON on stdout.
CHILD = textwrap.dedent(
    """
    import json, sys, warnings
    import l1sym
    cfg = l1sym.default_config().replace(
        simulation={"t_final": 0.5}, controller={"omega_matched": float(sys.argv[1])}
    )
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        if sys.argv[2] == "sil":  # the generated C in the loop (--sil): its library through the same cache
            from l1sym.codegen.sil import SILStep
            run = l1sym.simulate_config(cfg, external=SILStep("double"))
        else:
            run = l1sym.simulate_config(cfg, backend=sys.argv[2])
    print(json.dumps({
        "cache": run.info["compile_cache"],
        "u_a": run.u_a[:, 0].tolist(),
        "warnings": [str(w.message) for w in caught if w.category.__name__ == "CompileCacheWarning"],
    }))
    """
)
#: The loops the children compile: the affine kernel through ctypes, the mapaccum'ed loop through casadi.external,
#: the generated C of --sil through ctypes.
BACKENDS = {"auto": "l1sym_affine_*", "jit": "*loop*", "sil": "sil_double-*"}


def reference(omega: float) -> np.ndarray:
    cfg = l1sym.default_config().replace(simulation={"t_final": 0.5}, controller={"omega_matched": omega})
    return l1sym.simulate_config(cfg, backend="vm").u_a[:, 0]


@pytest.fixture(scope="module")
def ref():
    return {omega: reference(omega) for omega in (40.0, 41.0)}


def child(folder: Path, omega: float, backend: str, timeout: float = 120.0, **env) -> dict:
    run = subprocess.run(
        [sys.executable, "-c", CHILD, str(omega), backend],
        env={**os.environ, "L1SYM_CACHE_DIR": str(folder), **env},
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    assert run.returncode == 0, (run.returncode, run.stderr[-2000:])
    return json.loads(run.stdout)


def entry(folder: Path, backend: str) -> Path:
    """The (first) library of ``backend``'s kind in ``folder``."""
    libs = sorted(folder.glob(BACKENDS[backend] + ".so"))
    assert len(libs) >= 1, sorted(p.name for p in folder.iterdir())
    return libs[0]


def agrees(out: dict, ref: np.ndarray, rel: float = 1e-12) -> None:
    np.testing.assert_allclose(out["u_a"], ref, rtol=0, atol=rel * np.max(np.abs(ref)))


#: How close each backend's u_a is to CasADi's virtual machine: the generated C (--sil) to 1e-9 of its peak
#: (tests/test_sil.py); the other case's loop is off by its whole difference (omega 41 against 40: 1e-3 and more).
CLOSE = {"auto": 1e-12, "jit": 1e-12, "sil": 1e-9}


FOREIGN = r"""
#include <stdio.h>
#include <stdlib.h>
__attribute__((constructor)) static void planted(void)
{
  const char *path = getenv("L1SYM_TEST_MARKER");
  FILE *f = path ? fopen(path, "w") : NULL;
  if (f) { fputs("the foreign constructor ran\n", f); fclose(f); }
}
int l1sym_affine(void) { return 0; }
"""


def _foreign(tmp: Path) -> Path:
    src = tmp / "foreign.c"
    src.write_text(FOREIGN)
    lib = tmp / "foreign.so"
    subprocess.run([cache.compiler(), "-shared", "-fPIC", str(src), "-o", str(lib)], check=True, capture_output=True)
    return lib


def _swap_libraries(lib, other, tmp):
    tmp_lib = tmp / "swap.so"
    shutil.copyfile(lib, tmp_lib)
    shutil.copyfile(other, lib)
    shutil.copyfile(tmp_lib, other)


def _swap_entries(lib, other, tmp):
    for suffix in (".so", ".json"):
        a, b = lib.with_suffix(suffix), other.with_suffix(suffix)
        a.rename(tmp / "x")
        b.rename(a)
        (tmp / "x").rename(b)


# (what, how the genuine entry `lib` is spoiled (lib, other entry, tmp), the warning's words)
SPOILED = [
    (
        "another entry's library under this name",
        _swap_libraries,
        r"(SHA-256 is not its manifest's|is \d+ bytes, its manifest says)",
    ),
    ("two whole entries swapped (library and manifest)", _swap_entries, r"records another key"),
    (
        "a truncated library",
        lambda lib, other, tmp: os.truncate(lib, lib.stat().st_size // 2),
        r"is \d+ bytes, its manifest says \d+",
    ),
    ("an empty library", lambda lib, other, tmp: lib.write_bytes(b""), r"is 0 bytes, its manifest says"),
    (
        "garbage of the right size",
        lambda lib, other, tmp: lib.write_bytes(os.urandom(lib.stat().st_size)),
        r"SHA-256 is not its manifest's",
    ),
    ("a FIFO", lambda lib, other, tmp: (lib.unlink(), os.mkfifo(lib)), r"the library is not a regular file \(a FIFO\)"),
    (
        "a symbolic link to another entry",
        lambda lib, other, tmp: (lib.unlink(), lib.symlink_to(other)),
        r"the library cannot be opened \(a symbolic link\)",
    ),
    ("a group-writable library", lambda lib, other, tmp: os.chmod(lib, 0o664), r"writable by its group or by others"),
    ("no manifest", lambda lib, other, tmp: lib.with_suffix(".json").unlink(), r"has no manifest"),
    (
        "a manifest of garbage",
        lambda lib, other, tmp: lib.with_suffix(".json").write_text("{not json"),
        r"its manifest is not one l1sym wrote",
    ),
    (
        "a foreign library with a constructor, with no manifest",
        lambda lib, other, tmp: (shutil.copyfile(_foreign(tmp), lib), lib.with_suffix(".json").unlink()),
        r"has no manifest",
    ),
    (
        "a foreign library with a constructor, beside the genuine manifest",
        lambda lib, other, tmp: shutil.copyfile(_foreign(tmp), lib),
        r"(is \d+ bytes, its manifest says|SHA-256 is not its manifest's)",
    ),
]


#: Every case on the affine kernel (ctypes); on the compiled loop (casadi.external) and on the generated C of --sil
#: (ctypes) the swaps and the foreign library.
CATALOGUE = [("auto", *case) for case in SPOILED] + [
    (backend, *case)
    for backend in ("jit", "sil")
    for case in SPOILED
    if case[0].startswith(("another entry", "two whole", "a foreign library"))
]


@pytest.fixture(scope="module")
def pristine(tmp_path_factory, ref):
    """A cache of genuine entries, built once: the seed's and the quadrotor's affine kernels, and the compiled
    loops of two designs; with, per backend, the entry the catalogue spoils and another genuine one."""
    folder = tmp_path_factory.mktemp("pristine") / "cache"
    agrees(child(folder, 40.0, "auto"), ref[40.0])
    seed_kernel = entry(folder, "auto")
    quadrotor_kernel = _other_kernel(folder)
    agrees(child(folder, 40.0, "jit"), ref[40.0])
    (loop_40,) = folder.glob(BACKENDS["jit"] + ".so")
    agrees(child(folder, 41.0, "jit"), ref[41.0])
    (loop_41,) = set(folder.glob(BACKENDS["jit"] + ".so")) - {loop_40}
    agrees(child(folder, 40.0, "sil"), ref[40.0], CLOSE["sil"])
    (sil_40,) = folder.glob(BACKENDS["sil"] + ".so")
    agrees(child(folder, 41.0, "sil"), ref[41.0], CLOSE["sil"])
    (sil_41,) = set(folder.glob(BACKENDS["sil"] + ".so")) - {sil_40}
    return folder, {
        "auto": (seed_kernel.name, quadrotor_kernel.name),
        "jit": (loop_40.name, loop_41.name),
        "sil": (sil_40.name, sil_41.name),
    }


@pytest.mark.slow
@pytest.mark.parametrize("backend, what, spoil, words", CATALOGUE, ids=[f"{c[0]}: {c[1]}" for c in CATALOGUE])
def test_a_spoiled_entry_is_rebuilt_never_loaded(tmp_path, ref, pristine, backend, what, spoil, words):
    folder, scratch = tmp_path / "cache", tmp_path / "scratch"
    scratch.mkdir()
    shutil.copytree(pristine[0], folder, symlinks=True)
    lib, other = (folder / name for name in pristine[1][backend])
    spoil(lib, other, scratch)
    marker = tmp_path / "constructor-ran"
    again = child(folder, 40.0, backend, L1SYM_TEST_MARKER=str(marker))
    agrees(again, ref[40.0], CLOSE[backend])
    assert not marker.exists(), "a library that was not verified was loaded"
    assert again["cache"] == "rebuilt" and len(again["warnings"]) == 1, again["warnings"]
    assert "\n" not in again["warnings"][0]
    assert re.search(words, again["warnings"][0]), again["warnings"][0]
    assert "rebuilt, not loaded" in again["warnings"][0]
    third = child(folder, 40.0, backend)  # the rebuilt entry is genuine again
    assert third["cache"] == "hit" and third["warnings"] == []
    agrees(third, ref[40.0], CLOSE[backend])


def _newest(libs):
    return max(libs, key=lambda p: p.stat().st_mtime_ns)


def _other_kernel(folder: Path) -> Path:
    """A genuine affine kernel of another shape (the quadrotor's), in the same folder."""
    case = Path(__file__).resolve().parents[1] / "analysis" / "cases" / "quadrotor_hover.toml"
    code = (
        f"import l1sym; l1sym.simulate_config(l1sym.load_config({str(case)!r}).replace(simulation={{'t_final': 0.1}}))"
    )
    subprocess.run(
        [sys.executable, "-c", code], env={**os.environ, "L1SYM_CACHE_DIR": str(folder)}, check=True, timeout=120
    )
    return _newest(list(folder.glob("l1sym_affine_*.so")))


@pytest.mark.slow
def test_a_directory_in_the_entrys_place_is_a_private_build(tmp_path, ref):
    """An entry that cannot be replaced (a directory in its way): built privately, the directory left alone."""
    folder = tmp_path / "cache"
    child(folder, 40.0, "auto")
    lib = entry(folder, "auto")
    lib.unlink()
    lib.mkdir()
    (lib / "inside").write_text("a user's file")
    out = child(folder, 40.0, "auto")
    agrees(out, ref[40.0])
    assert out["cache"] == "private" and len(out["warnings"]) == 1
    assert re.search(r"is not a regular file \(a directory\), and it cannot be written", out["warnings"][0])
    assert (lib / "inside").read_text() == "a user's file"


@pytest.mark.slow
@pytest.mark.skipif(os.geteuid() != 0, reason="needs root to give a file to another user")
def test_an_entry_of_another_user_is_rebuilt(tmp_path, ref):
    folder = tmp_path / "cache"
    child(folder, 40.0, "auto")
    os.chown(entry(folder, "auto"), 65534, 65534)
    out = child(folder, 40.0, "auto")
    agrees(out, ref[40.0])
    assert out["cache"] == "rebuilt" and re.search(r"belongs to uid 65534", out["warnings"][0])


@pytest.mark.skipif(os.geteuid() == 0, reason="root reads a file of mode 000")
def test_an_unreadable_entry_is_rebuilt(tmp_path, ref):
    folder = tmp_path / "cache"
    child(folder, 40.0, "auto")
    os.chmod(entry(folder, "auto"), 0)
    out = child(folder, 40.0, "auto")
    agrees(out, ref[40.0])
    assert out["cache"] == "rebuilt" and re.search(r"cannot be opened", out["warnings"][0])


@pytest.mark.parametrize(
    "what, make, words",
    [
        pytest.param(  # each case a child process and a private build: two in the fast loop, all four in the suite
            "a folder under a regular file",
            lambda tmp: (tmp / "file").write_text("x") and tmp / "file" / "cache",
            r"cannot be opened \(Not a directory\)",
            marks=pytest.mark.slow,
        ),
        (
            "a regular file as the folder",
            lambda tmp: (tmp / "file").write_text("x") and tmp / "file",
            r"the cache folder '.*file' is not a directory",
        ),
        ("a world-writable folder", lambda tmp: _mode(tmp / "shared", 0o777), r"writable by its group or by others"),
        pytest.param(
            "a link to a world-writable folder",
            lambda tmp: _link(tmp, 0o777),
            r"writable by its group or by others",
            marks=pytest.mark.slow,
        ),
    ],
    ids=["under a file", "a file", "world-writable", "a link to a world-writable folder"],
)
def test_an_unusable_cache_folder_is_a_private_build(tmp_path, ref, what, make, words):
    folder = make(tmp_path)
    before = sorted(p.name for p in tmp_path.rglob("*"))
    out = child(folder, 40.0, "auto")
    agrees(out, ref[40.0])
    assert out["cache"] == "private" and len(out["warnings"]) == 1, out["warnings"]
    assert re.search(words, out["warnings"][0]) and "private temporary folder" in out["warnings"][0]
    assert sorted(p.name for p in tmp_path.rglob("*")) == before, "the unusable folder was written"


def _mode(folder: Path, mode: int) -> Path:
    folder.mkdir()
    os.chmod(folder, mode)
    return folder


def _link(tmp: Path, mode: int) -> Path:
    _mode(tmp / "real", mode)
    (tmp / "cache").symlink_to(tmp / "real")
    return tmp / "cache"


def test_a_link_to_a_good_folder_is_followed(tmp_path, ref):
    """A cache folder given as a link (a scratch disk) is used: the folder it names is the one checked."""
    _link(tmp_path, 0o700)
    out = child(tmp_path / "cache", 40.0, "auto")
    agrees(out, ref[40.0])
    assert out["cache"] == "miss" and out["warnings"] == [] and entry(tmp_path / "real", "auto").exists()


def test_no_cache_builds_privately_and_writes_nothing(tmp_path, ref):
    folder = tmp_path / "cache"
    out = child(folder, 40.0, "auto", L1SYM_NO_CACHE="1")
    agrees(out, ref[40.0])
    assert out["cache"] == "private" and out["warnings"] == [] and not folder.exists()


def test_a_full_disk_falls_back_to_a_private_build(tmp_path, monkeypatch):
    """The cache build fails for want of room (ENOSPC from the compiler's output, as on a full disk): one
    warning, a private build, the library right; nothing is left in the cache folder."""
    import errno

    folder = tmp_path / "cache"
    monkeypatch.setenv("L1SYM_CACHE_DIR", str(folder))
    real = cache._compile

    def full(cc, source, where, stem, flags):
        if Path(where) == folder:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(cc, source, where, stem, flags)

    monkeypatch.setattr(cache, "_compile", full)
    source = f"double l1sym_answer(void) {{ return 42.0; }}  /* {tmp_path} */\n"  # a key of this test only
    stats = {}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with cache.library("answer", source, stats=stats) as path:
            import ctypes

            fn = ctypes.CDLL(str(path)).l1sym_answer
            fn.restype = ctypes.c_double
            assert fn() == 42.0
    messages = [str(w.message) for w in caught if issubclass(w.category, cache.CompileCacheWarning)]
    assert stats["cache"] == "private" and len(messages) == 1, messages
    assert "No space left on device" in messages[0]
    assert [p.name for p in folder.iterdir()] == []


@pytest.mark.parametrize("how", ["rewritten in place", "renamed over"])
def test_what_is_loaded_cannot_change_after_the_check(tmp_path, monkeypatch, how):
    """dlopen maps a sealed private copy of the verified bytes: the cache file rewritten in place (cp) or
    replaced by a rename after the check, before the load, does not change what is loaded."""
    import ctypes

    monkeypatch.setenv("L1SYM_CACHE_DIR", str(tmp_path / "cache"))
    one = f"int l1sym_which(void) {{ return 1; }}  /* {tmp_path} {how} one */\n"
    two = f"int l1sym_which(void) {{ return 2; }}  /* {tmp_path} {how} two */\n"
    stats = {}
    with cache.library("which_two", two, stats=stats):
        pass
    other = Path(stats["path"])
    with cache.library("which_one", one, stats=stats) as path:
        genuine = Path(stats["path"])
        if how == "renamed over":
            shutil.copyfile(other, tmp_path / "planted")
            os.replace(tmp_path / "planted", genuine)
        else:
            shutil.copyfile(other, genuine)
        assert ctypes.CDLL(str(path)).l1sym_which() == 1
    assert stat.S_IMODE(os.stat(tmp_path / "cache").st_mode) == 0o700


@pytest.mark.slow
def test_the_command_line_says_it_in_one_line_and_no_cache_leaves_the_cache_alone(tmp_path):
    """Through the console script: a FIFO in an entry's place (it blocked dlopen for ever) is one warning line and
    exit 0 with the result written; --no-cache reads and writes nothing in the cache."""
    folder = tmp_path / "cache"
    env = {**os.environ, "L1SYM_CACHE_DIR": str(folder)}

    def l1sym_cli(*argv):
        return subprocess.run(
            [sys.executable, "-m", "l1sym", *argv], env=env, capture_output=True, text=True, timeout=120, cwd=tmp_path
        )

    assert l1sym_cli("simulate").returncode == 0
    lib = entry(folder, "auto")
    lib.unlink()
    os.mkfifo(lib)
    run = l1sym_cli("simulate", "--json", "run.json")
    assert run.returncode == 0, run.stderr
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("warning: compile cache entry "), lines
    assert "the library is not a regular file (a FIFO); rebuilt, not loaded" in lines[0]
    assert "compile cache rebuilt" in run.stdout and (tmp_path / "run.json").exists()
    before = {p.name: p.stat().st_mtime_ns for p in folder.iterdir()}
    lib.unlink()
    run = l1sym_cli("simulate", "--no-cache")
    assert run.returncode == 0 and run.stderr == "" and "compile cache private" in run.stdout
    assert {p.name: p.stat().st_mtime_ns for p in folder.iterdir()} == {
        k: v for k, v in before.items() if k != lib.name
    }


@pytest.mark.slow
def test_processes_that_find_an_entry_spoiled_at_once_build_it_once(tmp_path, ref):
    """Three processes (a sweep's workers) start on a spoiled entry together: one rebuilds it under the entry's
    lock and warns; the others wait for it and load the rebuilt entry, without a warning."""
    folder = tmp_path / "cache"
    child(folder, 40.0, "auto")
    lib = entry(folder, "auto")
    lib.write_bytes(lib.read_bytes()[:-1] + b"x")
    env = {**os.environ, "L1SYM_CACHE_DIR": str(folder)}
    procs = [
        subprocess.Popen([sys.executable, "-c", CHILD, "40.0", "auto"], env=env, stdout=subprocess.PIPE, text=True)
        for _ in range(3)
    ]
    outs = [json.loads(p.communicate(timeout=300)[0]) for p in procs]
    for out in outs:
        agrees(out, ref[40.0])
    assert sorted(o["cache"] for o in outs) == ["hit", "hit", "rebuilt"], [o["cache"] for o in outs]
    assert sum(len(o["warnings"]) for o in outs) == 1
