"""The project's own error types: the CLI turns these into one-line messages and exit status 2."""


class WorkbenchError(Exception):
    """A problem the user can act on; shown without a traceback."""


class GeometryError(WorkbenchError):
    """A geometry file that cannot be read or makes no sense."""

    def __init__(self, path, problem: str):
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


class ConfigError(WorkbenchError):
    """A gripper configuration or other settings file that is invalid."""


class MethodError(WorkbenchError):
    """A prediction method that failed or cannot run as asked."""
