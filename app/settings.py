"""User settings persisted with platformdirs as versioned JSON.

Location: ``platformdirs.user_config_dir("weldscope")/settings.json`` unless the environment
variable ``WELDSCOPE_CONFIG_DIR`` names another folder (tests use a temporary one).
Unknown keys are kept; a file of a newer schema is read but not overwritten.
"""
from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import platformdirs

from core.io.atomic import write_json_atomic

SETTINGS_SCHEMA_VERSION = 1

DEFAULTS: dict[str, Any] = {
    "source": "sim",              # "sim", "replay:DIR" or "camera:N|URL"
    "sim_scene": "cell",
    "serial_port": "",
    "serial_baud": 115200,
    "serial_protocol": "binary",
    "calibrations": {},           # kind -> {"path": str, "saved_at": float}
    "window_geometry": None,
    "last_folder": "",
}


def config_dir() -> Path:
    d = os.environ.get("WELDSCOPE_CONFIG_DIR")
    return Path(d) if d else Path(platformdirs.user_config_dir("weldscope"))


def data_dir() -> Path:
    d = os.environ.get("WELDSCOPE_DATA_DIR")
    p = Path(d) if d else Path(platformdirs.user_data_dir("weldscope"))
    p.mkdir(parents=True, exist_ok=True)
    return p


class Settings:
    def __init__(self, path: Path | None = None) -> None:
        self.path = path or config_dir() / "settings.json"
        self.values: dict[str, Any] = json.loads(json.dumps(DEFAULTS))
        self.read_only = False
        if self.path.exists():
            try:
                stored = json.loads(self.path.read_text(encoding="utf-8"))
                if int(stored.get("schema_version", 0)) > SETTINGS_SCHEMA_VERSION:
                    self.read_only = True
                self.values.update(stored.get("values", {}))
            except (OSError, ValueError):
                # A damaged settings file is replaced by defaults on the next save; keep a copy.
                try:
                    self.path.replace(self.path.with_suffix(".damaged.json"))
                except OSError:
                    pass

    def get(self, key: str, default: Any = None) -> Any:
        return self.values.get(key, DEFAULTS.get(key, default))

    def set(self, key: str, value: Any) -> None:
        self.values[key] = value

    def save(self) -> None:
        if self.read_only:
            return
        write_json_atomic(self.path, {"schema_version": SETTINGS_SCHEMA_VERSION, "values": self.values})
