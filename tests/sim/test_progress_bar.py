"""``simulate``'s progress bar is for a terminal: none off a tty."""

from __future__ import annotations

from redteleop.sim import scenario as scn


def test_no_progress_bar_off_a_terminal(capfd):
    """5000 steps (where the bar would start) from a script whose stderr is not a tty."""
    import redteleop

    setup = scn.build(scn.load_scenario("free-motion"), duration=5.0)
    redteleop.simulate(setup.tele, setup.controller, setup.q0, duration=5.0, operator=setup.operator)
    assert capfd.readouterr().err == ""
