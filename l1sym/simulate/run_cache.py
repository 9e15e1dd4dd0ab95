"""A simulate run's build, kept in the compile cache and keyed by the config's content.

Building a run -- the design, the controller, the true plant, the loop Function and its affine form -- takes SciPy
(the design's matrix exponentials, pole placement), CasADi's graphs and, the first time a process does it, the
import of all of them: most of a whole ``l1sym simulate`` command of 10^6 samples.  What the build leaves for the
run is small: the loop's affine coefficients, the initial state, a few numbers, the plant's record (its names
and baseline, which the command's summary and JSON say: a cached run designs nothing) and the warnings it raised.  For
an affine loop (the C kernel's) :func:`store` keeps them under a key that hashes the config's content (every
field, in the typed config's canonical document: :func:`key`) and the law, l1sym's own source and the versions of the
numerical libraries; :func:`load` gives them back, so a repeated run of the same config builds nothing (the
kernel's library is cached by its shape: :func:`l1sym.simulate.cache.library`).  A changed config, another law,
an edited l1sym or a new NumPy / SciPy / CasADi is another key.

Beside a build, under the same key, :func:`store_files` keeps what the files of ``simulate --json/--npz/--mat``
need beyond the run (:data:`FILES_ENTRY`): the desired response's and the L1 reference system's kernel coefficients
and the bound's record, so a repeated run with files designs nothing either (:func:`load_files`).
"""

from __future__ import annotations

import hashlib
import json
from functools import lru_cache
from pathlib import Path

import casadi
import numpy as np
import scipy

from .cache import load_arrays, store_arrays

__all__ = ["key", "load", "store", "load_files", "store_files", "ENTRY", "FILES_ENTRY"]

#: The cache entries' name prefix (and the format's version: a new layout is a new name).
ENTRY = "l1sym_run_v3"
#: The prefix of the entries that give a run's files their rows and numbers beyond the run (:func:`store_files`).
FILES_ENTRY = "l1sym_files_v1"


@lru_cache(maxsize=1)
def _code() -> str:
    """A hash of l1sym's own source (every ``.py`` and ``.c`` file of the package) and of the versions of the
    libraries a build uses: an edited l1sym or a new library is another key."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for path in sorted(list(root.rglob("*.py")) + list(root.rglob("*.c"))):
        h.update(str(path.relative_to(root)).encode())
        h.update(path.read_bytes())
    casadi_version = casadi.__version__  # type: ignore[attr-defined]  # casadi's stubs leave out __version__
    h.update(f"numpy {np.__version__} scipy {scipy.__version__} casadi {casadi_version}".encode())
    return h.hexdigest()


def key(config, law: str | None) -> str | None:
    """The build's key: the config's canonical document (:meth:`l1sym.config.Config.as_document`, JSON with sorted
    keys: equal configs, however they were written, give one key; floats in their shortest round-trip text, so two
    configs that differ in a bit differ here), the law run, l1sym's source and the libraries' versions.  None when
    the document cannot be written as JSON (then nothing is cached)."""
    law = config.controller.law if law is None else law
    try:
        text = json.dumps({"config": config.as_document(), "law": law}, sort_keys=True, allow_nan=True)
    except (TypeError, ValueError):
        return None
    return hashlib.sha256(f"{ENTRY}\0{_code()}\0{text}".encode()).hexdigest()


def store(key_: str, coefficients: tuple[np.ndarray, ...], sizes: dict[str, int], z0: np.ndarray, info: dict) -> bool:
    """Keep a build: the affine ``coefficients`` (M, N, b, C, D, e), the loop's ``sizes`` (n, m, n_z, n_r, n_row),
    the initial state ``z0`` and ``info`` (JSON: the plan, Ts, the law, the trim output, the warnings, the plant
    record)."""
    arrays = dict(zip(("M", "N", "b", "C", "D", "e"), coefficients))
    arrays.update(z0=np.asarray(z0, dtype=float), sizes=np.array([sizes[k] for k in _SIZES], dtype=np.int64))
    arrays["info"] = np.array(json.dumps(info))
    return store_arrays(ENTRY, key_, arrays)


_SIZES = ("n", "m", "n_z", "n_r", "n_row")


def load(key_: str) -> tuple[tuple[np.ndarray, ...], dict[str, int], np.ndarray, dict] | None:
    """A stored build ``(coefficients, sizes, z0, info)``, or None (a miss: absent, damaged or another layout)."""
    arrays = load_arrays(ENTRY, key_)
    if arrays is None:
        return None
    try:
        coefficients = tuple(np.asarray(arrays[k], dtype=float) for k in ("M", "N", "b", "C", "D", "e"))
        sizes = dict(zip(_SIZES, (int(v) for v in arrays["sizes"])))
        info = json.loads(str(arrays["info"]))
        z0 = np.asarray(arrays["z0"], dtype=float)
    except (KeyError, ValueError, TypeError):
        return None
    nz, m, n_row = sizes["n_z"], sizes["n_r"], sizes["n_row"]
    shapes = [(nz, nz), (nz, m), (nz, 1), (n_row, nz), (n_row, m), (n_row, 1)]
    if [c.shape for c in coefficients] != shapes or z0.shape != (nz,):
        return None
    return coefficients, sizes, z0, info


_COEFFICIENTS = ("M", "N", "b", "C", "D", "e")


def store_files(key_: str, desired: dict, bounds: dict) -> bool:
    """Keep what a run's ``--json`` / ``--npz`` / ``--mat`` need beyond the run, under the build's ``key_``: the
    desired response's kernel (``desired``: :func:`l1sym.simulate.closed_loop.desired_deviation`'s ``keep``) and
    the bound's record with the L1 reference system's kernel (``bounds``: :func:`l1sym.analysis.bounds.run_bounds`'
    ``keep``) -- numbers and text only.  A repeated run of the config flies both from them: no design, controller
    or L1 norm is computed again (the same doubles)."""
    arrays: dict[str, np.ndarray] = {}
    info: dict = {"bounds": bounds["bounds"]}
    for name, part in (("desired", desired), ("reference", bounds["reference"])):
        if part is None:
            info[name] = None
            continue
        for k, a in zip(_COEFFICIENTS, part["coefficients"]):
            arrays[f"{name}_{k}"] = np.asarray(a, dtype=float)
        vectors = ("z0", "y_off") if name == "desired" else ("z0", "c0")
        for k in vectors:
            arrays[f"{name}_{k}"] = np.asarray(part[k], dtype=float)
        info[name] = {k: v for k, v in part.items() if k not in _COEFFICIENTS + vectors + ("coefficients",)}
        info[name]["sizes"] = [int(v) for v in part["sizes"]]
    try:
        arrays["info"] = np.array(json.dumps(info, allow_nan=True))
    except (TypeError, ValueError):
        return False
    return store_arrays(FILES_ENTRY, key_, arrays)


def load_files(key_: str) -> dict | None:
    """What :func:`store_files` kept under ``key_``: ``{"desired": ..., "bounds": {"bounds": record, "reference":
    ...}}`` in the shapes the two ``keep`` dicts had, or None (a miss: absent, damaged or another layout)."""
    arrays = load_arrays(FILES_ENTRY, key_)
    if arrays is None:
        return None
    try:
        info = json.loads(str(arrays["info"]))
        parts: dict = {}
        for name, vectors in (("desired", ("z0", "y_off")), ("reference", ("z0", "c0"))):
            meta = info[name]
            if meta is None:
                parts[name] = None
                continue
            coefficients = tuple(np.asarray(arrays[f"{name}_{k}"], dtype=float) for k in _COEFFICIENTS)
            n_z, n_row = int(meta["sizes"][0]), int(meta["sizes"][2])
            if coefficients[0].shape != (n_z, n_z) or coefficients[3].shape[:1] != (n_row,):
                return None
            parts[name] = {**meta, "coefficients": coefficients}
            parts[name].update({k: np.asarray(arrays[f"{name}_{k}"], dtype=float) for k in vectors})
            if parts[name]["z0"].shape != (n_z,):
                return None
        if parts["desired"] is None:
            return None
        return {"desired": parts["desired"], "bounds": {"bounds": info["bounds"], "reference": parts["reference"]}}
    except (KeyError, ValueError, TypeError):
        return None
