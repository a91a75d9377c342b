"""The OpenCASCADE process: STEP/IGES to GLB through the `cascadio` binding, in a process of its own that stays for
the next file.

OpenCASCADE prints on file descriptors 1 and 2 (the TUI draws on them, a JSON pipe reads one) and may crash on a
malformed file, which must be that file's one-line error, not the end of the workbench; so it runs in a spawned
child. The child imports nothing of the workbench but this module (standard library only) and the binding's
compiled core: `import cascadio` would also import its trimesh glTF extension (numpy and trimesh, 0.65 of the
0.75 CPU s the import took), which the child never uses; the OpenCASCADE core itself loads in 0.07 s.
"""

from __future__ import annotations

import os
import threading

TIMEOUT_S = 600
_pool = None
_lock = threading.Lock()
_core = None


def _load_core():
    """cascadio's compiled core, without running the package's __init__ (see the module's docstring); the
    ordinary import when the core is not where this version of the binding keeps it."""
    global _core
    if _core is not None:
        return _core
    import importlib.machinery
    import importlib.util
    import sys

    spec = importlib.util.find_spec("cascadio")  # finds the package without importing it
    core = None
    for folder in (spec.submodule_search_locations or []) if spec else []:
        for suffix in importlib.machinery.EXTENSION_SUFFIXES:
            path = os.path.join(folder, "_core" + suffix)
            if os.path.exists(path):
                loader = importlib.machinery.ExtensionFileLoader("cascadio._core", path)
                core_spec = importlib.util.spec_from_file_location("cascadio._core", path, loader=loader)
                core = importlib.util.module_from_spec(core_spec)
                loader.exec_module(core)
                sys.modules.setdefault("cascadio._core", core)
                break
        if core is not None:
            break
    if core is None or not hasattr(core, "to_glb_bytes"):
        import cascadio

        core = cascadio._core
    _core = core
    return core


def _quiet() -> None:
    """In the kernel's process: its statistics and complaints on fds 1 and 2 go nowhere; load the core once."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    os.dup2(devnull, 2)
    _load_core()


def _glb(path: str, kind: str, tol_mm: float, angle_rad: float, parallel: bool) -> bytes:
    core = _load_core()
    with open(path, "rb") as fh:
        data = fh.read()
    file_type = core.FileType.IGES if kind == "iges" else core.FileType.STEP
    return core.to_glb_bytes(data=data, file_type=file_type, tol_linear=tol_mm, tol_angular=angle_rad,
                             tol_relative=False, merge_primitives=True, use_parallel=parallel, include_brep=False,
                             brep_types=set(), include_materials=False)


def pool():
    """The kernel's process pool (one spawned worker), started on first use."""
    global _pool
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    with _lock:
        if _pool is None:
            import atexit

            _pool = ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"), initializer=_quiet)
            atexit.register(_close, _pool)  # before interpreter teardown, not in a GC callback
        return _pool


def _close(p) -> None:
    p.shutdown(wait=True, cancel_futures=True)


def drop(kill: bool) -> None:
    """Forget the kernel's process (a crash or a timeout); `kill` ends a worker still running."""
    global _pool
    with _lock:
        p, _pool = _pool, None
    if p is not None:
        if kill:
            for proc in list(getattr(p, "_processes", {}).values()):
                proc.terminate()
        p.shutdown(wait=False, cancel_futures=True)


def processes() -> list[int]:
    """Pids of the kernel's live process (the benchmark reads their CPU time)."""
    return list(getattr(_pool, "_processes", None) or {})


def tessellate(path: str, kind: str, tol_mm: float, angle_rad: float, parallel: bool) -> bytes:
    """The GLB of a STEP/IGES file; raises TimeoutError, BrokenProcessPool or the kernel's own exception."""
    return pool().submit(_glb, path, kind, tol_mm, angle_rad, parallel).result(TIMEOUT_S)
