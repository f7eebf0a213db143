"""A benchmark script's ``--help`` prints its usage and starts nothing."""

from __future__ import annotations

from tests.paths import BENCHMARKS


def test_benchmark_help_runs_nothing():
    """``live_view.py --help`` prints its usage and exits, without starting a viewer."""
    import subprocess
    import sys

    script = BENCHMARKS / "live_view.py"
    proc = subprocess.run([sys.executable, str(script), "--help"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0 and proc.stdout.startswith("usage:") and "--browser" in proc.stdout
    assert "display of both arms" not in proc.stdout and "http" not in proc.stdout
