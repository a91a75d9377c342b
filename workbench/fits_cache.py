"""Fitted states kept on disk, so that a comparison run again (`workbench validate`, the Compare screen) does not
refit what it fitted last time.

A fit is a pure function of the method (its class and hyperparameters), the objects it is fitted on (names,
geometry hashes, measured C_combined: `TrainingSet.fingerprint`), the gripper it is fitted for (every field but
its name-free descriptions and stored calibrations) and the code that fits it. The key holds all four; the code
is named by the size and modification time of every module of the core and of the method's own package, so an
edited or upgraded workbench never reads a state fitted by other code.

Only fits worth keeping are written: ones that took longer than `MIN_SECONDS` (a mean or a cloud list is cheaper
to redo than to read) and whose pickle is under `MAX_BYTES`. A state that does not pickle is simply not kept. A
damaged or unreadable file is a miss, never an error.

`caching(method)` is the hook: it returns the method with its `fit` answering from this cache (the instance's
attribute; the class is untouched), so every fit a caller makes through it — the in-sample fit, each
leave-one-out fold, each interval fold — is looked up first.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import pickle
import sys
import time
from pathlib import Path

MIN_SECONDS = 0.01  # fits faster than this are not stored (a mean, a list of cached clouds); a state of a few kB
# reads back in under a millisecond, and acs-plus's 15-90 ms refits were most of a comparison run again
MAX_BYTES = 8 * 1024 * 1024  # nor states larger than this (cpd's clouds: tens of MB, rebuilt from npz in 0.1 s)
VERSION = 1  # bump when what a stored file holds changes

_code_keys: dict[str, str] = {}


def _sources(module_name: str) -> list[Path]:
    """The files of a top-level module: every module of a package, or the one file of a plain module (a plugin
    that is one file in site-packages must not name all of site-packages)."""
    mod = sys.modules.get(module_name.split(".")[0])
    path = getattr(mod, "__file__", None)
    if not path:
        return []
    path = Path(path)
    return sorted(path.parent.rglob("*.py")) if path.name == "__init__.py" else [path]


def code_key(module_name: str) -> str:
    """Names the code a method's fit runs: the core's modules and the method's own, by size and mtime."""
    top = module_name.split(".")[0]
    if top not in _code_keys:
        h = hashlib.sha256()
        for p in sorted(set(_sources("workbench")) | set(_sources(top))):
            st = p.stat()
            h.update(f"{p}|{st.st_size}|{st.st_mtime_ns};".encode())
        _code_keys[top] = h.hexdigest()[:16]
    return _code_keys[top]


def gripper_key(gripper) -> dict:
    """What of a gripper a fit may depend on: everything but its description, file and stored results."""
    from dataclasses import fields

    skip = {"description", "path", "methods", "intervals"}
    return {f.name: getattr(gripper, f.name) for f in fields(gripper) if f.name not in skip}


def fit_key(method, training, gripper) -> str:
    cls = type(method)
    blob = json.dumps({"v": VERSION, "method": method.name, "class": f"{cls.__module__}.{cls.__qualname__}",
                       "params": method.get_params(), "training": training.fingerprint(),
                       "gripper": gripper_key(gripper), "code": code_key(cls.__module__)},
                      sort_keys=True, default=repr)
    return hashlib.sha256(blob.encode()).hexdigest()[:32]


def _path(key: str) -> Path:
    from . import workspace

    return workspace.subdir("cache/fits") / f"{key}.pkl"


def stored(method, training, gripper) -> bool:
    """Whether this fit is on disk (without reading it)."""
    return not os.environ.get("WORKBENCH_NO_FIT_CACHE") and _path(fit_key(method, training, gripper)).exists()


def load(key: str):
    """The stored state, or None."""
    path = _path(key)
    try:
        with open(path, "rb") as fh:
            return pickle.load(fh)
    except FileNotFoundError:
        return None
    except Exception:  # noqa: BLE001 - a damaged file (killed writer, other Python) is a miss, and goes
        path.unlink(missing_ok=True)
        return None


def store(key: str, state) -> bool:
    """Write the state if it pickles small enough; True if it was written."""
    from .atomic import atomic_path

    try:
        blob = pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL)
    except Exception:  # noqa: BLE001 - lambdas, open handles, ...: not kept
        return False
    if len(blob) > MAX_BYTES:
        return False
    try:
        with atomic_path(_path(key)) as tmp, open(tmp, "wb") as fh:
            fh.write(blob)
    except OSError:  # a full or read-only disk costs the next run a refit, not this one its answer
        return False
    return True


def cached_fit(method, training, gripper, progress=None, fit=None):
    """`method.fit(training, gripper, progress)`, from the disk cache when this very fit was made before."""
    fit = fit or method.fit
    if os.environ.get("WORKBENCH_NO_FIT_CACHE"):
        return fit(training, gripper, progress=progress)
    key = fit_key(method, training, gripper)
    state = load(key)
    if state is not None:
        return state
    t0 = time.perf_counter()
    state = fit(training, gripper, progress=progress)
    if time.perf_counter() - t0 >= MIN_SECONDS:
        store(key, state)
    return state


def caching(method):
    """The method, its `fit` now looked up in the cache first (see the module docstring)."""
    if getattr(method, "_fits_cached", False):
        return method
    plain = method.fit

    @functools.wraps(plain)
    def fit(training, gripper, progress=None):
        return cached_fit(method, training, gripper, progress, fit=plain)

    method.fit = fit
    method._fits_cached = True
    return method
