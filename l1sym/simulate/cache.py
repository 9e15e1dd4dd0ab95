"""Compiled CasADi Functions and C kernels, cached by a hash of their source and build flags (no gcc paid twice).

A loaded library is code that runs, so nothing is loaded from the cache that has not been checked:

- **Key.**  An entry's key is the SHA-256 of its C source, the compiler's flags, the compiler's identity and
  the CasADi version; it names the entry, ``<name>-<key[:32]>.so``.
- **Manifest.**  Beside each library, ``<name>-<key[:32]>.json`` records the whole key and the SHA-256 and
  size of the library's bytes.  Both are written to temporaries in the cache folder and renamed into place,
  the library first, so a reader never sees half of either.
- **Verified load.**  Before anything is loaded, the cache folder is opened and must be a directory owned
  by the user and writable by nobody else (checked on the descriptor: a link to the folder is followed
  once); the manifest and the library are opened relative to it, once each, with ``O_NOFOLLOW |
  O_NONBLOCK`` (a FIFO cannot block), and must be regular files owned by the user and not group- or
  world-writable.  The library's bytes are read once from that
  descriptor, hashed and checked against the manifest, and the dynamic linker maps a private copy of
  exactly those bytes: a sealed in-memory file (``memfd_create``: no write, grow or shrink; loaded as
  ``/proc/self/fd/N`` through a link in a private ``0700`` folder), or, without it, a file in the process's
  ``0700`` folder -- never the cache's path, which could be replaced (or a file rewritten in place,
  truncated under its mapping: SIGBUS) between the check and the load.
- **Anything else is rebuilt, never loaded.**  A missing or unreadable manifest, a key or digest that does
  not match, a library of the wrong type (FIFO, directory, symlink, empty, truncated, garbage, another
  entry's library, a foreign library) is rebuilt in place, with a one-line :class:`CompileCacheWarning`
  saying what was found; a process that finds an entry missing or spoiled builds it under an exclusive
  ``flock`` of ``<name>-<key[:32]>.lock``, so concurrent processes (a sweep's workers) wait for one build
  and then load it.  If the entry cannot be replaced (a directory in its way), or the cache folder
  cannot be used (not writable, another user's, a full disk), the library is built in a private temporary
  folder instead, with a warning when that was not asked for.
- **Switches.**  The folder is ``$L1SYM_CACHE_DIR``, else ``$XDG_CACHE_HOME/l1sym``, else
  ``~/.cache/l1sym`` (made ``0700``).  ``L1SYM_NO_CACHE=1`` (the command line's ``--no-cache``) builds
  every library privately.  The folder is pruned to :data:`MAX_ENTRIES` libraries and :data:`MAX_BYTES`,
  least recently used first.

A library verified once stays verified for the process: a second request for the same key and cache folder
loads the same private copy without reading the cache again (the dynamic linker keeps loaded code anyway).
"""

from __future__ import annotations

import errno
import hashlib
import io
import json
import os
import shutil
import stat
import subprocess
import tempfile
import threading
import time
import warnings
import zipfile
from collections.abc import Iterator
from contextlib import contextmanager
from functools import lru_cache
from pathlib import Path

import casadi as ca
import numpy as np

from .._startup import signals_held
from ..errors import CompileCacheWarning, CompileError
from ..subproc import run as run_tool

__all__ = [
    "compiled",
    "library",
    "cache_dir",
    "cache_enabled",
    "compiler",
    "load_arrays",
    "store_arrays",
    "MAX_ENTRIES",
    "MAX_BYTES",
    "MAX_LIBRARY_BYTES",
    "FLAGS",
]

MAX_ENTRIES = 200
MAX_BYTES = 2 * 1024**3
#: A library larger than this is not one l1sym built (the largest compiled loop measured is a few MB).
MAX_LIBRARY_BYTES = 512 * 1024**2
#: Optimisation flags of the simulator's compiled loops.  -O1 compiles the unrolled SX loops of large
#: plants several times faster than -O2 at a few per cent of run time (reports/performance.md).
FLAGS = ("-O2",)
#: Version of the manifest's layout.
_MANIFEST_FORMAT = 1
#: errno values of a build that failed for want of room or rights, not because of its source.
_NO_ROOM = (errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM)


def compiler() -> str | None:
    """The C compiler on the PATH (``gcc``, else ``cc``), or None."""
    return shutil.which("gcc") or shutil.which("cc")


def cache_dir() -> Path:
    """Where compiled libraries are kept (see the module docstring)."""
    if os.environ.get("L1SYM_CACHE_DIR"):
        return Path(os.environ["L1SYM_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "l1sym"


def cache_enabled() -> bool:
    """False when ``L1SYM_NO_CACHE`` is set to anything but ``''`` or ``0`` (``--no-cache``)."""
    return os.environ.get("L1SYM_NO_CACHE", "") in ("", "0")


@lru_cache(maxsize=8)
def _compiler_id(cc: str) -> str:
    try:
        return run_tool([cc, "--version"], capture_output=True, text=True, timeout=30).stdout.split("\n")[0]
    except (OSError, subprocess.SubprocessError):
        return cc


def _warn(text: str) -> None:
    # _warn <- _from_cache <- library (a generator) <- contextlib's __enter__ <- the caller of ``with library()``
    warnings.warn(text, CompileCacheWarning, stacklevel=5)


# -- the checks -----------------------------------------------------------------------------------------------


class _Unusable(Exception):
    """Why a cache folder or entry cannot be used (the text of the warning)."""


def _check_owner(st: os.stat_result, what: str) -> None:
    if st.st_uid != os.geteuid():
        raise _Unusable(f"{what} belongs to uid {st.st_uid}, not to this user")
    if st.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        raise _Unusable(f"{what} is writable by its group or by others (mode {stat.S_IMODE(st.st_mode):o})")


def _open_folder(folder: Path) -> int:
    """A descriptor of the cache folder, made (``0700``) if missing, checked (see the module docstring)."""
    try:
        folder.mkdir(mode=0o700, parents=True, exist_ok=True)
        # a link to the folder is followed once: what is checked and used from here on is the descriptor
        fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
    except FileExistsError:
        raise _Unusable(f"the cache folder {str(folder)!r} is not a directory") from None
    except OSError as exc:
        raise _Unusable(f"the cache folder {str(folder)!r} cannot be opened ({exc.strerror})") from None
    try:
        st = os.fstat(fd)
        _check_owner(st, f"the cache folder {str(folder)!r}")
        if not os.access(folder, os.W_OK | os.X_OK) or not st.st_mode & stat.S_IWUSR:
            raise _Unusable(f"the cache folder {str(folder)!r} is not writable")
    except BaseException:
        os.close(fd)
        raise
    return fd


def _open_entry(dir_fd: int, name: str, what: str) -> tuple[int, os.stat_result]:
    """``name`` in the folder, opened once without following a link or blocking, checked a regular file of ours
    (``what`` names it in the reason)."""
    try:
        fd = os.open(name, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC, dir_fd=dir_fd)
    except FileNotFoundError:
        raise
    except OSError as exc:
        reason = "a symbolic link" if exc.errno == errno.ELOOP else exc.strerror
        raise _Unusable(f"{what} cannot be opened ({reason})") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise _Unusable(f"{what} is not a regular file ({_kind(st.st_mode)})")
        _check_owner(st, what)
    except BaseException:
        os.close(fd)
        raise
    return fd, st


def _kind(mode: int) -> str:
    for test, what in ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return what
    return "a device" if stat.S_ISCHR(mode) or stat.S_ISBLK(mode) else "not a regular file"


def _read(fd: int, limit: int) -> bytes:
    chunks: list[bytes] = []
    total = 0
    while True:
        chunk = os.read(fd, 1 << 20)
        if not chunk:
            return b"".join(chunks)
        total += len(chunk)
        if total > limit:
            raise _Unusable(f"larger than {limit} bytes")
        chunks.append(chunk)


def _verified(dir_fd: int, stem: str, key: str) -> bytes:
    """The bytes of entry ``stem``'s library, read once and checked against its manifest; raise why not.

    Raises ``FileNotFoundError`` when there is no entry at all (a plain miss, no warning).
    """
    try:
        mfd, _ = _open_entry(dir_fd, f"{stem}.json", "its manifest")
    except FileNotFoundError:
        try:  # a library without its manifest is not an entry: it is rebuilt, with a warning
            os.stat(f"{stem}.so", dir_fd=dir_fd, follow_symlinks=False)
        except FileNotFoundError:
            raise FileNotFoundError(stem) from None
        raise _Unusable("the library has no manifest") from None
    try:
        try:
            manifest = json.loads(_read(mfd, 1 << 16))
            want_key, want_sha, want_size = manifest["key"], manifest["sha256"], int(manifest["size"])
        except (ValueError, KeyError, TypeError, UnicodeDecodeError, _Unusable):
            raise _Unusable("its manifest is not one l1sym wrote") from None
    finally:
        os.close(mfd)
    if want_key != key:
        raise _Unusable("its manifest records another key (an entry moved or swapped)")
    fd, st = _open_entry(dir_fd, f"{stem}.so", "the library")
    try:
        if st.st_size != want_size:
            raise _Unusable(f"the library is {st.st_size} bytes, its manifest says {want_size} (truncated or replaced)")
        data = _read(fd, MAX_LIBRARY_BYTES)
    finally:
        os.close(fd)
    if hashlib.sha256(data).hexdigest() != want_sha:
        raise _Unusable("the library's SHA-256 is not its manifest's (corrupted or replaced)")
    return data


# -- loading ----------------------------------------------------------------------------------------------------

#: (cache folder, key) -> the private copy of the verified bytes that the dynamic linker maps: a sealed memfd's
#: descriptor (Linux) or a file's path, kept while the process runs (a second load of it is the same library).
_LOADED: dict[tuple[str, str], int | Path] = {}
_LOADED_LOCK = threading.Lock()
_MEMFD = hasattr(os, "memfd_create") and os.path.isdir("/proc/self/fd")


def _private_copy(stem: str, data: bytes) -> int | Path:
    """The verified ``data`` where nobody can change them: a sealed in-memory file (``memfd_create``; no write,
    grow, shrink or further seal), else a file in the process's ``0700`` folder."""
    if _MEMFD:
        import fcntl

        fd = os.memfd_create(stem, os.MFD_CLOEXEC | os.MFD_ALLOW_SEALING)
        view = memoryview(data)
        while view:
            view = view[os.write(fd, view) :]
        seals = fcntl.F_SEAL_WRITE | fcntl.F_SEAL_GROW | fcntl.F_SEAL_SHRINK | fcntl.F_SEAL_SEAL
        fcntl.fcntl(fd, fcntl.F_ADD_SEALS, seals)
        return fd
    copy = _private_copies() / f"{stem}.so"
    with open(copy, "wb") as fh:
        fh.write(data)
    return copy


@contextmanager
def _loadable(stem: str, copy: int | Path) -> Iterator[Path]:
    """A path for ``dlopen`` to the private copy, valid inside the block: for a memfd a symbolic link
    ``<stem>.so`` (CasADi wants the suffix) to ``/proc/self/fd/<fd>`` in a private ``0700`` temporary folder.

    The folder is made, used and removed with SIGINT and SIGTERM held (:func:`l1sym._startup.signals_held`; the
    block is one ``dlopen``): a sweep's worker stopped by its pool's SIGTERM while it loaded its task's kernel
    left the folder in ``$TMPDIR`` (1 of 110 stressed interrupts)."""
    if isinstance(copy, Path):
        yield copy
        return
    with signals_held(), tempfile.TemporaryDirectory(prefix="l1sym-load-") as tmp:
        link = Path(tmp) / f"{stem}.so"
        os.symlink(f"/proc/self/fd/{copy}", link)
        yield link


@lru_cache(maxsize=1)
def _private_copies() -> Path:
    """The process's ``0700`` folder of verified copies (systems without ``memfd_create``), removed at exit."""
    import atexit

    folder = Path(tempfile.mkdtemp(prefix="l1sym-libs-"))
    atexit.register(shutil.rmtree, folder, ignore_errors=True)
    return folder


# -- building ---------------------------------------------------------------------------------------------------


def _compile(cc: str, source: str, folder: Path, stem: str, flags: tuple[str, ...]) -> Path:
    """``source`` compiled to a fresh temporary library in ``folder`` (``0644``); the caller owns the result."""
    fd, c_path = tempfile.mkstemp(dir=folder, prefix=f".{stem}.", suffix=".c")
    so_tmp = Path(c_path).with_suffix(".so.tmp")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(source)
        run = run_tool(
            [cc, *flags, "-fPIC", "-shared", c_path, "-o", str(so_tmp), "-lm"], capture_output=True, text=True
        )
        if run.returncode:
            text = run.stderr.strip()
            if any(os.strerror(e) in text for e in _NO_ROOM):
                raise OSError(errno.ENOSPC, f"{cc} could not write its output: {text[:300]}")
            raise CompileError(f"{cc} failed on the generated loop ({stem}): {text[:500]}")
        os.chmod(so_tmp, 0o644)  # the linker's mode follows the umask; an entry must not be group-writable
        return so_tmp
    except BaseException:  # a failed or interrupted build leaves no half library behind
        so_tmp.unlink(missing_ok=True)
        raise
    finally:
        Path(c_path).unlink(missing_ok=True)


def _install(cc: str, source: str, folder: Path, dir_fd: int, stem: str, key: str, flags) -> bytes:
    """Build the entry into the cache (library, then manifest, each renamed into place); its verified bytes."""
    so_tmp = _compile(cc, source, folder, stem, flags)
    man_tmp = None
    try:
        data = so_tmp.read_bytes()
        manifest = {
            "format": _MANIFEST_FORMAT,
            "key": key,
            "sha256": hashlib.sha256(data).hexdigest(),
            "size": len(data),
            "generated_by": "l1sym",
        }
        fd, man_tmp = tempfile.mkstemp(dir=folder, prefix=f".{stem}.", suffix=".json.tmp")
        with os.fdopen(fd, "w") as fh:
            json.dump(manifest, fh)
        os.chmod(man_tmp, 0o644)
        os.replace(so_tmp, folder / f"{stem}.so")
        os.replace(man_tmp, folder / f"{stem}.json")
    finally:
        so_tmp.unlink(missing_ok=True)
        if man_tmp is not None:
            Path(man_tmp).unlink(missing_ok=True)
    return _verified(dir_fd, stem, key)


def _private(cc: str, source: str, stem: str, flags) -> bytes:
    """Build in a private temporary folder (removed at once); the library's bytes."""
    with tempfile.TemporaryDirectory(prefix="l1sym-build-") as tmp:
        return _compile(cc, source, Path(tmp), stem, flags).read_bytes()


def _prune(folder: Path) -> None:
    """Keep the newest libraries (each with its manifest) and data entries (:func:`store_arrays`) within the
    limits; remove temporaries older than an hour (a build killed by SIGKILL leaves its own behind)."""
    for lock in folder.glob("*.lock"):  # of an entry pruned, or of a build that failed
        try:
            if not lock.with_suffix(".so").exists() and time.time() - lock.lstat().st_mtime > 3600:
                lock.unlink()
        except OSError:
            pass
    for pattern in (".*.c", ".*.so.tmp", ".*.json.tmp", ".*.npz.tmp"):
        for stale in folder.glob(pattern):
            try:
                if time.time() - stale.lstat().st_mtime > 3600:
                    stale.unlink()
            except FileNotFoundError:
                pass

    def mtime(p: Path) -> float:
        try:
            return p.lstat().st_mtime
        except FileNotFoundError:
            return 0.0

    libs = sorted(list(folder.glob("*.so")) + list(folder.glob("*.npz")), key=mtime, reverse=True)
    total = 0
    for i, lib in enumerate(libs):
        try:
            size = lib.lstat().st_size
        except FileNotFoundError:
            continue
        total += size
        if i >= MAX_ENTRIES or total > MAX_BYTES:
            for p in (lib, lib.with_suffix(".json"), lib.with_suffix(".lock")):
                try:
                    p.unlink()
                except (FileNotFoundError, IsADirectoryError, PermissionError):
                    pass


# -- the interface ------------------------------------------------------------------------------------------------


def compiled(fun: ca.Function, *, flags: tuple[str, ...] = FLAGS, stats: dict | None = None) -> ca.Function:
    """``fun`` as a compiled, cached external Function (same inputs and outputs).

    Parameters
    ----------
    fun : casadi.Function
    flags : compiler flags
    stats : dict, optional
        Filled with ``cache`` (``"hit"`` / ``"miss"`` / ``"rebuilt"`` / ``"private"``), ``path`` and ``compile_s``.

    Raises
    ------
    CompileError
        No C compiler, or the compiler failed.
    """
    name = fun.name()
    cg = ca.CodeGenerator(f"{name}.c", {"with_header": False})
    cg.add(fun)
    with library(name, cg.dump(), flags=flags, stats=stats) as path:
        return ca.external(name, str(path))


@contextmanager
def library(name: str, source: str, *, flags: tuple[str, ...] = FLAGS, stats: dict | None = None) -> Iterator[Path]:
    """A shared library of C ``source``, compiled once per key and cached: ``with library(...) as path``, then
    load ``path`` (``ctypes.CDLL``, ``casadi.external``) inside the block.

    ``path`` names the verified bytes themselves (see the module docstring), inside the block only.
    ``stats`` (optional) gets ``cache`` (``"hit"``, ``"miss"``, ``"rebuilt"`` or ``"private"``), ``path`` (the
    cache entry, or None) and ``compile_s``.

    Raises
    ------
    CompileError
        No C compiler, or the compiler failed on ``source``.
    """
    start = time.perf_counter()
    cc = compiler()
    if cc is None:
        raise CompileError("no C compiler (gcc or cc) on the PATH")
    version = ca.__version__  # type: ignore[attr-defined]  # casadi's stubs leave out __version__
    key = hashlib.sha256("\0".join([source, " ".join(flags), _compiler_id(cc), version]).encode()).hexdigest()
    stem = f"{name}-{key[:32]}"
    where = (str(cache_dir()) if cache_enabled() else "", key)
    with _LOADED_LOCK:
        copy = _LOADED.get(where)
    info: dict = {"cache": "hit", "path": None}
    if copy is None:
        info["cache"] = "private"
        data = _from_cache(cc, source, stem, key, flags, info) if cache_enabled() else None
        if data is None:
            data = _private(cc, source, stem, flags)
        with _LOADED_LOCK:
            copy = _LOADED.get(where)
            if copy is None:  # (another thread may have verified the same entry meanwhile: one copy)
                copy = _LOADED[where] = _private_copy(stem, data)
    _finish(info, start, stats)
    with _loadable(stem, copy) as path:
        yield path


def _from_cache(cc: str, source: str, stem: str, key: str, flags, info: dict) -> bytes | None:
    """The verified bytes of the entry (built or rebuilt as needed), or None when the cache cannot be used (said
    in one warning)."""
    folder = cache_dir()
    try:
        dir_fd = _open_folder(folder)
    except _Unusable as exc:
        _warn(f"compile cache not used: {exc}; the library is built in a private temporary folder")
        return None
    entry = str(folder / f"{stem}.so")
    lock = None
    try:
        for attempt in ("first", "under the lock"):
            problem = None
            try:
                data = _verified(dir_fd, stem, key)
            except FileNotFoundError:
                info["cache"] = "miss"
            except _Unusable as exc:
                problem = str(exc)
            else:
                info.update(cache="hit", path=str(folder / f"{stem}.so"))
                try:
                    os.utime(f"{stem}.so", dir_fd=dir_fd, follow_symlinks=False)
                except OSError:
                    pass
                return data
            if attempt == "first":  # one process builds, the others wait and find its entry (no second warning)
                lock = _lock(dir_fd, stem)
                if lock is None:
                    break
        try:
            data = _install(cc, source, folder, dir_fd, stem, key, flags)
        except _Unusable as exc:  # replaced between our rename and our check: another process's build
            why = f"it changed while it was written ({exc})"
        except OSError as exc:
            why = f"it cannot be written: {exc.strerror or exc}"
        else:
            if problem:
                info["cache"] = "rebuilt"
                _warn(f"compile cache entry {entry}: {problem}; rebuilt, not loaded")
            info["path"] = str(folder / f"{stem}.so")
            _prune(folder)
            return data
        info["cache"] = "private"
        if lock is not None:  # no entry for it to guard
            try:
                os.unlink(f"{stem}.lock", dir_fd=dir_fd)
            except OSError:
                pass
        _warn(
            f"compile cache entry {entry}: "
            + (f"{problem}, and {why}" if problem else why)
            + "; the library is built in a private temporary folder"
            + (", the entry not loaded" if problem else "")
        )
        return None
    finally:
        if lock is not None:
            os.close(lock)  # (releases the flock)
        os.close(dir_fd)


def _lock(dir_fd: int, stem: str) -> int | None:
    """An exclusive ``flock`` on ``<stem>.lock`` in the cache folder, held until its descriptor is closed; None
    where none can be had (the lock file is not a regular file, a file system without locks)."""
    import fcntl

    try:
        fd = os.open(
            f"{stem}.lock", os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC, 0o600, dir_fd=dir_fd
        )
    except OSError:
        return None
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise OSError(errno.EINVAL, "not a regular file")
        fcntl.flock(fd, fcntl.LOCK_EX)
    except OSError:
        os.close(fd)
        return None
    return fd


def _finish(info: dict, start: float, stats: dict | None) -> None:
    info["compile_s"] = time.perf_counter() - start
    if stats is not None:
        stats.update(info)


def load_arrays(name: str, key: str) -> dict | None:
    """The arrays :func:`store_arrays` kept under ``name`` and ``key`` (a content hash), or None -- a miss, never an
    error: no entry, the cache off (``L1SYM_NO_CACHE``), the folder or the entry not checked as the libraries'
    are (a directory and a regular file of this user, writable by nobody else, not a link), or an entry that is
    damaged (a zip member whose CRC fails) or records another key.  The bytes are read once, from the checked
    descriptor; no pickles are loaded."""
    if not cache_enabled():
        return None
    stem = f"{name}-{key[:32]}"
    try:
        dir_fd = _open_folder(cache_dir())
    except _Unusable:
        return None
    try:
        fd, _ = _open_entry(dir_fd, f"{stem}.npz", "the data entry")
        try:
            data = _read(fd, MAX_LIBRARY_BYTES)
        finally:
            os.close(fd)
        with np.load(io.BytesIO(data), allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in npz.files}
        if str(arrays.pop("__key__", "")) != key:
            return None
        try:
            os.utime(f"{stem}.npz", dir_fd=dir_fd, follow_symlinks=False)
        except OSError:
            pass
    except (FileNotFoundError, _Unusable, OSError, ValueError, EOFError, zipfile.BadZipFile):
        return None
    finally:
        os.close(dir_fd)
    return arrays


def store_arrays(name: str, key: str, arrays: dict) -> bool:
    """Keep ``arrays`` (numbers and text only) under ``name`` and ``key`` (recorded in the entry): written to a
    temporary in the checked cache folder and renamed into place, so a reader sees a whole entry or none.  False
    when the cache is off or its folder cannot be used."""
    if not cache_enabled():
        return False
    folder = cache_dir()
    try:
        os.close(_open_folder(folder))
    except _Unusable:
        return False
    target = folder / f"{name}-{key[:32]}.npz"
    try:
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{target.stem}.", suffix=".npz.tmp")
    except OSError:
        return False
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, __key__=np.array(key), **arrays)
        os.replace(tmp, target)
    except OSError:
        return False
    finally:
        Path(tmp).unlink(missing_ok=True)
    _prune(folder)
    return True
