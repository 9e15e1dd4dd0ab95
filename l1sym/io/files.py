"""Files out, all or nothing: every output goes to a temporary in its target's folder and is renamed into
place only when all of a command's outputs have succeeded.

:class:`Outputs` is the transaction: targets are checked when they are added (before any work: a target
that exists and is not a regular file -- a device such as ``/dev/full``, a directory, a FIFO -- is
refused; a missing or read-only folder too), each write goes to a temporary ``.<name>.<random>.l1sym``
beside its target, :meth:`Outputs.commit` renames them all -- all or none: a rename that fails puts back the targets
renamed before it, from hard-link backups -- and leaving the ``with`` block without a
commit (an error, ``KeyboardInterrupt``, SIGTERM turned into an exception by the command line) removes
every temporary.  A symlink is written through (the link stays a link, its target is replaced); an
existing file keeps its permissions; a new one gets ``0666 & ~umask``, as ``open`` would give it.

JSON is written with :func:`jsonable` (numpy values made plain, non-finite floats ``null``), large
simulation arrays streamed row block by row block (:func:`write_rows_json`).
"""

from __future__ import annotations

import errno
import io
import json
import os
import shutil
import stat
import tempfile
import zipfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any, TypeGuard

import numpy as np

# orjson at import, not lazily at the first write: a Ctrl-C whose KeyboardInterrupt is raised while orjson's
# extension initialises crashes the interpreter (SIGSEGV, orjson 3.8 to 3.13; found by tests/test_signals.py);
# at start-up the console script's signal handlers leave without raising (l1sym._startup)
import orjson

from .._startup import signals_held
from ..errors import OutputError

__all__ = [
    "Outputs",
    "check_target",
    "jsonable",
    "write_text_atomic",
    "write_json_atomic",
    "write_rows_json",
    "write_run_json",
    "write_npz",
    "TEMP_SUFFIX",
    "kind_of",
]

#: Temporaries end with this (so a test or a user can see none is left behind).
TEMP_SUFFIX = ".l1sym"
#: Bytes a temporary (or a commit's backup of a target, named alike) adds to a target's name: the leading and
#: middle dots, 8 random characters, the suffix.
_TEMP_EXTRA = 2 + 8 + len(TEMP_SUFFIX)
#: errno of a hard link the file system does not make.
_NO_LINKS = {errno.EPERM, errno.EOPNOTSUPP, errno.ENOTSUP, errno.EMLINK, errno.EXDEV}


def kind_of(mode: int) -> str:
    """What a file that is not a regular one is (``a directory``, ``a FIFO``, ...), from its ``st_mode``."""
    for test, name in (
        (stat.S_ISDIR, "a directory"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISFIFO, "a FIFO"),
        (stat.S_ISSOCK, "a socket"),
    ):
        if test(mode):
            return name
    return "not a regular file"


def check_target(path: str | Path, what: str) -> Path:
    """The regular file ``path`` resolves to (through symlinks), checked writable; see the module docstring.

    Raises
    ------
    OutputError
        The target exists and is not a regular file, or its folder does not exist or cannot be written.
    """
    if not _is_file_name(path):
        raise OutputError(f"{what} must be a file name; got {path!r}", parameter=what)
    p = Path(path)
    given = os.path.dirname(str(path)) or "."
    if not os.path.isdir(given):  # as the OS resolves it: 'sub/../x.json' needs 'sub' (realpath would not)
        raise OutputError(f"{what} {str(path)!r}: its folder {given!r} does not exist", parameter=what)
    real = Path(os.path.realpath(p))
    try:
        st = os.stat(real)
    except FileNotFoundError:
        st = None
    except OSError as exc:
        raise OutputError(f"{what} {str(path)!r} cannot be examined: {exc.strerror}", parameter=what) from None
    if st is None:  # the name as the OS opens it: /dev/stdout is a link to /proc/self/fd/1, a pipe's magic link
        try:
            st = os.stat(p)
        except OSError:
            pass
        else:
            if not stat.S_ISREG(st.st_mode):
                raise OutputError(
                    f"{what} {str(path)!r} is {kind_of(st.st_mode)} (through {str(real)!r}); give a regular file name",
                    parameter=what,
                )
            raise OutputError(
                f"{what} {str(path)!r} names a file through a link that is not a path ({str(real)!r}); give the "
                "file's own name",
                parameter=what,
            )
    if st is not None and not stat.S_ISREG(st.st_mode):
        raise OutputError(
            f"{what} {str(path)!r} exists and is {kind_of(st.st_mode)}; give a regular file name", parameter=what
        )
    folder = real.parent
    if not folder.is_dir():
        raise OutputError(f"{what} {str(path)!r}: its folder {str(folder)!r} does not exist", parameter=what)
    if not os.access(folder, os.W_OK | os.X_OK):
        raise OutputError(f"{what} {str(path)!r}: its folder {str(folder)!r} is not writable", parameter=what)
    name_max = os.pathconf(folder, "PC_NAME_MAX") if hasattr(os, "pathconf") else 255
    if len(os.fsencode(real.name)) + _TEMP_EXTRA > name_max:
        raise OutputError(
            f"{what}: the name {real.name[:40]!r}... is {len(os.fsencode(real.name))} bytes; at most "
            f"{name_max - _TEMP_EXTRA} here (the file is written through a temporary "
            f"'.<name>.<random>{TEMP_SUFFIX}' first)",
            parameter=what,
        )
    if st is not None and not os.access(real, os.W_OK):
        raise OutputError(f"{what} {str(path)!r} exists and is not writable", parameter=what)
    # a temporary made and removed now: the folder may say writable and refuse a new file (sysfs, procfs, a
    # read-only mount; access() answers yes to root), which was found only after the work
    try:
        fd, probe = tempfile.mkstemp(prefix=".l1sym-probe.", suffix=TEMP_SUFFIX, dir=folder)
    except OSError as exc:
        raise OutputError(
            f"{what} {str(path)!r}: no file can be made in its folder {str(folder)!r} ({exc.strerror}); the file is "
            "written through a temporary beside it",
            parameter=what,
        ) from None
    os.close(fd)
    os.unlink(probe)
    return real


def _is_file_name(path: Any) -> TypeGuard[str | Path]:
    """A non-empty str or Path without NUL: something the OS could name."""
    return isinstance(path, (str, Path)) and bool(str(path)) and "\0" not in str(path)


def _same_file(a: Path, b: Path) -> bool:
    if a == b:
        return True
    try:
        return os.path.samefile(a, b)
    except OSError:  # one of them does not exist: not the same file
        return False


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


class Outputs:
    """A set of output files written all or nothing (see the module docstring).

    Use as a context manager::

        with Outputs() as out:
            out.add(args.json, "--json")        # checked now, before any work
            ...                                 # the work
            with out.open(args.json) as fh:     # written to a temporary
                fh.write(text)
            out.commit()                        # renamed into place, all of them
    """

    def __init__(self):
        self._targets: dict[str, Path] = {}
        self._inputs: list[tuple[Path, str]] = []
        self._temps: dict[Path, Path] = {}
        self._made: list[Path] = []
        self._committed = False
        self.written: list[str] = []

    def __enter__(self) -> Outputs:
        return self

    def __exit__(self, *exc) -> None:
        self.rollback()

    def add(self, path: str | Path | None, what: str) -> Path | None:
        """Declare an output (None: not asked for); checked at once."""
        if path is None:
            return None
        real = check_target(path, what)
        if real in self._targets.values():
            raise OutputError(f"{what} {str(path)!r} is also another output of this command", parameter=what)
        for source, name in self._inputs:
            if _same_file(real, source):
                raise OutputError(
                    f"{what} {str(path)!r} is the {name} this command reads; an output must not overwrite an input",
                    parameter=what,
                )
        self._targets[str(path)] = real
        return real

    def folder(self, path: str | Path, what: str) -> Path:
        """``path`` as the folder of outputs, made (with its missing parents) if it does not exist; the folders
        made here are removed again (when still empty) unless the outputs are committed.

        Raises
        ------
        OutputError
            ``path`` exists and is not a directory, or cannot be made.
        """
        folder = Path(path)
        missing = []
        q = folder
        while not os.path.lexists(q):
            missing.append(q)
            q = q.parent
        if not missing and not folder.is_dir():
            raise OutputError(f"{what} {str(path)!r} exists and is not a directory", parameter=what)
        for d in reversed(missing):
            try:
                d.mkdir()
            except OSError as exc:
                raise OutputError(f"{what} {str(path)!r} cannot be created: {exc.strerror}", parameter=what) from None
            self._made.append(d)
        return folder

    def protect(self, path: str | Path | None, what: str) -> None:
        """Declare an input (None: none): no output of this command may be that file, however it is named
        (a relative path, a symlink, a hard link); checked for outputs added before and after."""
        if not _is_file_name(path):
            return
        source = Path(os.path.realpath(path))
        for key, real in self._targets.items():
            if _same_file(real, source):
                raise OutputError(
                    f"output {key!r} is the {what} this command reads; an output must not overwrite an input"
                )
        self._inputs.append((source, what))

    def _temp(self, path: str | Path) -> Path:
        key = str(path)
        if key not in self._targets:
            self.add(path, "output")
        real = self._targets[key]
        with signals_held():  # made and registered at once: an interrupt between the two left the file behind
            fd, name = tempfile.mkstemp(dir=real.parent, prefix=f".{real.name}.", suffix=TEMP_SUFFIX)
            tmp = Path(name)
            self._temps[real] = tmp
        os.close(fd)
        try:
            mode = stat.S_IMODE(os.stat(real).st_mode)
        except FileNotFoundError:
            mode = 0o666 & ~_umask()
        os.chmod(tmp, mode)
        return tmp

    @contextmanager
    def open(self, path: str | Path, mode: str = "w") -> Iterator[IO]:
        """A file handle on the temporary of ``path`` (``"w"`` text, ``"wb"`` bytes)."""
        tmp = self._temp(path)
        with open(tmp, mode, encoding=None if "b" in mode else "utf-8") as fh:
            yield fh

    def path(self, path: str | Path) -> Path:
        """The temporary of ``path``, for writers that want a file name (matplotlib, numpy)."""
        return self._temp(path)

    def write_text(self, path: str | Path, text: str) -> None:
        with self.open(path) as fh:
            fh.write(text)

    def write_json(self, path: str | Path, data: Any) -> None:
        with self.open(path) as fh:
            json.dump(jsonable(data), fh, allow_nan=False, separators=(",", ":"))
            fh.write("\n")

    def commit(self) -> list[str]:
        """Rename every temporary into place, all or none; returns the names written (as given).

        Each target that exists is first linked to a backup beside it (a hard link: its content, not a copy);
        if any rename then fails (a target made a directory meanwhile, a busy mount point) the targets renamed
        so far get their backups back (or are removed, where there was none), every temporary and backup is
        removed, and :class:`OutputError` says which target failed.

        Raises
        ------
        OutputError
            A rename failed; no target has changed.
        """
        pending = [(key, real, self._temps[real]) for key, real in self._targets.items() if real in self._temps]
        backups: dict[Path, Path | None] = {}
        done: list[tuple[str, Path]] = []
        try:
            for _key, real, _tmp in pending:
                backups[real] = _backup(real)
            for key, real, tmp in pending:
                os.replace(tmp, real)
                self._temps.pop(real)
                done.append((key, real))
        except OSError as exc:
            failed = next((key for key, real, _ in pending if (key, real) not in done), "?")
            lost = _restore(done, backups)
            self.rollback()
            raise OutputError(
                f"output {failed!r} could not be written ({exc.strerror or exc}); nothing was written"
                + (f" (and {lost} could not be restored)" if lost else "")
            ) from None
        except BaseException:
            _restore(done, backups)
            self.rollback()
            raise
        for backup in backups.values():
            if backup is not None:
                backup.unlink(missing_ok=True)
        self.written.extend(key for key, _ in done)
        self._committed = True
        self.rollback()
        return self.written

    def rollback(self) -> None:
        """Remove every temporary not yet renamed (and, before a commit, the folders :meth:`folder` made)."""
        for tmp in list(self._temps.values()):
            try:
                tmp.unlink()
            except FileNotFoundError:
                pass
        self._temps.clear()
        if not self._committed:
            for d in reversed(self._made):
                try:
                    d.rmdir()
                except OSError:  # not empty: something else was put there meanwhile
                    pass
            self._made.clear()


def _backup(real: Path) -> Path | None:
    """A hard link to ``real``'s present content beside it (None when ``real`` does not exist)."""
    if not os.path.lexists(real):
        return None
    for _ in range(100):
        backup = real.parent / f".{real.name}.{os.urandom(4).hex()}{TEMP_SUFFIX}"
        try:
            os.link(real, backup, follow_symlinks=False)
            return backup
        except FileExistsError:
            continue
        except OSError as exc:  # a file system without hard links (FAT, some FUSE): a copy of a regular file
            if exc.errno not in _NO_LINKS or not stat.S_ISREG(os.lstat(real).st_mode):
                raise
            shutil.copy2(real, backup)
            return backup
    raise FileExistsError(errno.EEXIST, "no free backup name", str(real))


def _restore(done: list[tuple[str, Path]], backups: dict[Path, Path | None]) -> str:
    """Undo the renames in ``done`` from their backups, then remove the backups; the names not restored."""
    lost = []
    for key, real in reversed(done):
        backup = backups.get(real)
        try:
            if backup is None:
                real.unlink()
            else:
                os.replace(backup, real)
                backups[real] = None
        except OSError:
            lost.append(repr(key))
    for backup in backups.values():
        if backup is not None:
            try:
                backup.unlink()
            except OSError:
                pass
    return ", ".join(lost)


def jsonable(data: Any) -> Any:
    """``data`` with numpy values made plain and non-finite floats made ``None`` (JSON null)."""
    if isinstance(data, dict):
        return {k: jsonable(v) for k, v in data.items()}
    if isinstance(data, (list, tuple)):
        return [jsonable(v) for v in data]
    if isinstance(data, np.ndarray):
        return jsonable(data.tolist())
    if isinstance(data, (float, np.floating)):
        return float(data) if np.isfinite(data) else None
    if isinstance(data, np.bool_):
        return bool(data)
    if isinstance(data, np.integer):
        return int(data)
    if isinstance(data, complex):
        return [data.real, data.imag]
    return data


#: Rows per block when streaming an array as JSON.
_BLOCK = 20_000


def write_rows_json(fh: IO, arr: np.ndarray) -> None:
    """``arr`` (1-D, or rows of a 2-D array) as a JSON array, streamed in blocks; non-finite values ``null``.

    The numbers are written by orjson (the shortest text that reads back to the same double, as Python's
    ``repr``; NaN and infinities as ``null``), about ten times faster than the standard library's encoder,
    whose float formatting was the whole cost of a long run's ``--json`` (reports/performance.md).
    """
    arr = np.asarray(arr, dtype=float)
    fh.write("[")
    for s in range(0, arr.shape[0], _BLOCK):
        block = np.ascontiguousarray(arr[s : s + _BLOCK])  # orjson takes C-contiguous arrays only
        text = orjson.dumps(block, option=orjson.OPT_SERIALIZE_NUMPY).decode("ascii")
        if s:
            fh.write(",")
        fh.write(text[1:-1])
    fh.write("]")


def write_run_json(fh: IO, head: dict[str, Any], rows: dict[str, np.ndarray], tail: dict[str, Any]) -> None:
    """One JSON object: the keys of ``head``, then each array of ``rows`` streamed (:func:`write_rows_json`),
    then the keys of ``tail`` -- the layout of ``l1sym simulate --json``
    (:func:`l1sym.io.results.run_record`)."""

    def dumps(v):
        return json.dumps(jsonable(v), allow_nan=False, separators=(",", ":"))

    fh.write("{" + ", ".join(f"{dumps(k)}: {dumps(v)}" for k, v in head.items()))
    for key, arr in rows.items():
        fh.write(f", {dumps(key)}: ")
        write_rows_json(fh, arr)
    fh.write("".join(f", {dumps(k)}: {dumps(v)}" for k, v in tail.items()) + "}\n")


def write_text_atomic(path: str | Path, text: str) -> Path:
    """Write one text file all or nothing (a study's markdown); its folder is made if missing."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with Outputs() as out:
        out.write_text(path, text)
        out.commit()
    return path


def write_json_atomic(path: str | Path, data: Any) -> Path:
    """Write ``data`` as JSON (NaN and infinities as null), all or nothing."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with Outputs() as out:
        out.write_json(path, data)
        out.commit()
    return path


def write_npz(fh: IO, arrays: dict[str, np.ndarray]) -> None:
    """``numpy.savez(fh, **arrays)``: the same file but for the members' times (a stored zip64 zip of one ``.npy``
    member per array, in order, each with numpy's header), each C-ordered array's bytes handed to the zip from
    the array itself -- ``savez`` copies every 16 MiB of a run's ~100 MB into a bytes object first.  An array whose
    header numpy writes in another format version, a Fortran-ordered or an object array goes through numpy's own
    writer (:func:`numpy.lib.format.write_array`)."""
    with zipfile.ZipFile(fh, mode="w", compression=zipfile.ZIP_STORED, allowZip64=True) as zf:
        for key, value in arrays.items():
            a = np.asanyarray(value)
            with zf.open(key + ".npy", "w", force_zip64=True) as fid:
                header = _npy_header(a)
                if header is None:
                    np.lib.format.write_array(fid, a, allow_pickle=True)
                    continue
                fid.write(header)
                if a.size:
                    fid.write(np.ascontiguousarray(a).data.cast("B"))


def _npy_header(a: np.ndarray) -> bytes | None:
    """The version 1.0 ``.npy`` header numpy writes for ``a`` (its choice for a plain C-ordered array whose header
    fits), or None where numpy's own writer is to be used."""
    fortran = a.flags.f_contiguous and not a.flags.c_contiguous
    if fortran or a.dtype.hasobject or not type(a.dtype)._legacy or a.dtype.names is not None:
        return None
    out = io.BytesIO()
    try:
        np.lib.format.write_array_header_1_0(out, np.lib.format.header_data_from_array_1_0(a))
    except ValueError:  # too long for version 1.0: numpy writes 2.0
        return None
    return out.getvalue()
