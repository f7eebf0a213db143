"""Where robot TOML files are found by name (light to import: ``redteleop list`` and the
scenario checks need no robot model)."""

from __future__ import annotations

import difflib
import os
import sys
from pathlib import Path

from .errors import RobotConfigError


def robot_dirs() -> list[Path]:
    """Where robot names are looked up: $REDTELEOP_ROBOTS (os.pathsep separated), the
    source checkout's ``robots/``, then the installed ``share/redteleop/robots``."""
    dirs = [Path(p) for p in os.environ.get("REDTELEOP_ROBOTS", "").split(os.pathsep) if p]
    dirs.append(Path(__file__).resolve().parent.parent / "robots")
    dirs.append(Path(sys.prefix) / "share" / "redteleop" / "robots")
    return dirs


def available_robots() -> list[str]:
    names: set[str] = set()
    for d in robot_dirs():
        if d.is_dir():
            names.update(p.stem for p in d.glob("*.toml"))
    return sorted(names)


def find_robot_file(name_or_path: str | os.PathLike) -> Path:
    text = str(name_or_path)
    path = Path(text)
    if text.endswith(".toml") or os.sep in text:
        if not path.is_file():
            raise RobotConfigError(f"robot file not found: {path}")
        return path
    for d in robot_dirs():
        candidate = d / f"{text}.toml"
        if candidate.is_file():
            return candidate
    names = available_robots()
    close = difflib.get_close_matches(text, names, n=1)
    raise RobotConfigError(f"unknown robot {text!r}: {'did you mean ' + repr(close[0]) + '? ' if close else ''}"
                           f"expected one of {names} or a path to a robot TOML")
