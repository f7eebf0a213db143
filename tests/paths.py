"""The checkout's folders the tests read, named once (the test files live one folder
below ``tests/``, so no test counts ``parent`` steps of its own)."""

from __future__ import annotations

from pathlib import Path

TESTS = Path(__file__).resolve().parent
ROOT = TESTS.parent
#: the shipped robot files
ROBOTS = ROOT / "robots"
#: robot files of the tests (other arms, bad homes)
TEST_ROBOTS = TESTS / "robots"
GOLDEN = TESTS / "golden"
NOTEBOOKS = ROOT / "notebooks"
BENCHMARKS = ROOT / "benchmarks"
