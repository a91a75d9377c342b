"""Where the workbench keeps its state: `WORKBENCH_HOME` or the platform's user data dir."""

from __future__ import annotations

import os
from pathlib import Path


def home() -> Path:
    env = os.environ.get("WORKBENCH_HOME")
    if env:
        path = Path(env).expanduser()
    else:
        import platformdirs

        path = Path(platformdirs.user_data_dir("grip-workbench", appauthor=False))
    path.mkdir(parents=True, exist_ok=True)
    return path


def subdir(name: str) -> Path:
    path = home() / name
    path.mkdir(parents=True, exist_ok=True)
    return path


SETTINGS_FILE = "settings.json"


def settings() -> dict:
    """The workspace's small remembered choices (e.g. the TUI's active gripper); {} if none or unreadable."""
    import json

    try:
        data = json.loads((home() / SETTINGS_FILE).read_text())
    except (OSError, ValueError):
        return {}  # a damaged settings file only loses the remembered choices, never stops the workbench
    return data if isinstance(data, dict) else {}


def save_setting(key: str, value) -> None:
    """Remember one choice, written atomically (a killed process leaves the old file or the new one)."""
    import json

    data = settings()
    data[key] = value
    from .atomic import write_text

    write_text(home() / SETTINGS_FILE, json.dumps(data, indent=2, sort_keys=True) + "\n")
