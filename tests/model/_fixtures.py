"""The robot file the error tests edit: the shipped ``robots/panda.toml`` as text, changed one
key at a time and written to a temporary folder."""

from __future__ import annotations

from pathlib import Path

from tests.paths import ROBOTS

PANDA_TOML = (ROBOTS / "panda.toml").read_text()


def write_toml(tmp_path: Path, text: str, name: str = "robot.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path
