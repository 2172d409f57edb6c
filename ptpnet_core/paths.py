"""Where the project's files are: ``config/`` and ``models/`` in a source checkout or under
``share/ptpnet_ros`` in an installed prefix, and the folder of real scanned shoes."""

from __future__ import annotations

import os
import sys
from pathlib import Path

from ptpnet_core.errors import ConfigError

_PACKAGE_DIR = Path(__file__).resolve().parent


def _share_candidates(folder: str) -> list[Path]:
    # Source checkout (pip -e) first, then colcon/pip install prefixes.
    candidates = [_PACKAGE_DIR.parent / folder]
    # An install puts the package in <prefix>/lib/pythonX.Y/site-packages/ptpnet_core.
    prefixes = [Path(sys.prefix)]
    if len(_PACKAGE_DIR.parents) > 3:
        prefixes.insert(0, _PACKAGE_DIR.parents[3])
    candidates += [prefix / "share" / "ptpnet_ros" / folder for prefix in prefixes]
    return candidates


def _find(folder: str, env: str) -> Path:
    if os.environ.get(env):
        path = Path(os.environ[env])
        if not path.is_dir():
            raise ConfigError(f"{env}={path} is not a directory")
        return path
    for path in _share_candidates(folder):
        if path.is_dir():
            return path
    raise ConfigError(f"cannot find the ptpnet '{folder}' directory; set {env}")


def config_dir() -> Path:
    """The directory holding ``camera.yaml``, ``hook.yaml`` and the node parameter files."""
    return _find("config", "PTPNET_CONFIG_DIR")


def models_dir() -> Path:
    """The directory holding the shipped model folders."""
    return _find("models", "PTPNET_MODELS_DIR")


def scans_dir() -> Path | None:
    """The folder of real scanned shoes (``PTPNET_SCANS_DIR``, else ``../shared/shoes`` beside
    the checkout), or None when there is none."""
    if os.environ.get("PTPNET_SCANS_DIR"):
        path = Path(os.environ["PTPNET_SCANS_DIR"])
        if not path.is_dir():
            raise ConfigError(f"PTPNET_SCANS_DIR={path} is not a directory")
        return path
    path = _PACKAGE_DIR.parents[1] / "shared" / "shoes"
    return path if path.is_dir() else None
