"""Helpers of the error and property tests: a scenario file written, loaded and built; the
check that an error's message is one line naming given parts; the hypothesis settings
(deterministic draws, no deadline)."""

from __future__ import annotations

from pathlib import Path

from hypothesis import HealthCheck, settings

from redteleop.sim import scenario as scn


def load_and_build(tmp_path: Path, text: str):
    """A scenario file with ``text`` (every key not in it at its default), loaded and built."""
    path = tmp_path / "case.toml"
    path.write_text('name = "case"\n' + text + "\n")
    return scn.build(scn.load_scenario(path))


def assert_names(err, *parts: str) -> None:
    msg = str(err)
    assert "\n" not in msg.strip()
    for part in parts:
        assert part in msg, f"{part!r} not in the message {msg!r}"


SETTINGS = settings(deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True)
