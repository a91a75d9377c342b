"""Grip Workbench: force prediction for vacuum-based granular grippers (Wacker et al., Machines 2024).

A plugin needs only this package's top level, as an `llm` plugin needs `llm.hookimpl`:

    import workbench

    class MyMethod(workbench.Method): ...

    @workbench.hookimpl
    def workbench_register_methods(register):
        register(MyMethod)
"""

__version__ = "0.1.0"

# name -> module it lives in; imported on first use so `import workbench` (every CLI start) stays cheap
_EXPORTS = {
    "hookimpl": "workbench.hookspecs",
    "Method": "workbench.methods",
    "Prediction": "workbench.methods",
    "TrainingSet": "workbench.methods",
    "GridParams": "workbench.grid",
    "HeightGrid": "workbench.grid",
}

__all__ = ["__version__", *_EXPORTS]


def __getattr__(name: str):
    if name in _EXPORTS:
        import importlib

        value = getattr(importlib.import_module(_EXPORTS[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'workbench' has no attribute {name!r}")
