"""Gain advisor: sgn gains of the observers (37), (64) that meet Theorems 1 and 2 on a
scenario, from bounds measured on runs of it (an offline diagnostic, like
:mod:`redteleop.analysis.conditions`: it reads the true forces the plant logged).

The rule: beta1 = margin x the largest measured sup|F_dot_j| + sup|F_ddot_j| over the
joints of both arms; beta3 per block of rows of s_T (e_1 / e_2, position / orientation)
= margin x the block's largest measured bound of F_T_bar (with the implicit observer, the
larger of each bound and the raw rate per step its sliding set needs beaten). beta2 and
beta4 are kept: the theorems ask nothing of them, and the chatter of the explicit sgn
terms grows with the whole sgn gain (beta1 + beta2, beta3 + beta4) times dt. Values are rounded up to two significant
digits, so the printed ``--set`` flags are exactly the gains verified. The bounds depend
on the gains (the forces depend on the arm's motion), so the advisor reruns the scenario
with its gains and re-advises from the larger of the bounds until the report holds on the
run with the advised gains (at most ``rounds`` runs). The other gains (K_s, K_T, K_N,
B_T, C_T) are kept; ``check_gains`` checks the result at the scenario's dt, so the
explicit-Euler limits hold.
"""

from __future__ import annotations

import math
from typing import Any, Callable, NamedTuple

import numpy as np

from ..law.params import Gains, check_gains
from ..errors import RedteleopError
from ..sim import scenario as scn
from ..analysis.conditions import DEFAULT_SMOOTHING, DEFAULT_TAIL, Bounds, Condition, row_blocks, conditions, measure_bounds

#: Default safety factor of the advisor over the measured bounds.
DEFAULT_MARGIN = 1.5
#: The gains the advisor sets (the theorems' conditions are on these).
_TUNED = ("beta1", "beta3")


class Advice(NamedTuple):
    """What :func:`tune` proposes: ``gains``, the ``settings`` (``--set`` flags, e.g.
    ``task=pose``, ``gains.beta3=[...]``) that give them on the scenario (with the
    overrides it was tuned with), the ``bounds`` they were sized
    on, the ``report`` of the run with them and the number of ``runs`` it took."""

    gains: Gains
    settings: list[str]
    bounds: Bounds
    report: list[Condition]
    margin: float
    runs: int


def _round_up(x: float) -> float:
    """x rounded up to two significant digits (a positive floor for x = 0)."""
    if x <= 0.0 or not np.isfinite(x):
        return 0.1
    scale = 10.0 ** (math.floor(math.log10(x)) - 1)
    return float(round(math.ceil(round(x / scale, 9)) * scale, 12))


def advise(gains: Gains, bounds: Bounds, m: int, margin: float = DEFAULT_MARGIN) -> Gains:
    """``gains`` with beta1 and beta3 sized on ``bounds`` (the rule of the module docstring);
    for the implicit observer on the larger of each bound and the raw rate per step (its
    sliding set's condition, ``redteleop.analysis.conditions``)."""
    F, F_T_bar = bounds.F, bounds.F_T_bar
    if gains.observer == "implicit" and bounds.F_step is not None and bounds.F_T_bar_step is not None:
        F, F_T_bar = np.maximum(F, bounds.F_step), np.maximum(F_T_bar, bounds.F_T_bar_step)
    beta1 = _round_up(margin * float(np.max(F)))
    beta3 = np.empty(2 * m)
    for _, idx in row_blocks(m):
        beta3[idx] = _round_up(margin * float(np.max(F_T_bar[idx])))
    return gains.replace(beta1=beta1, beta3=tuple(beta3.tolist()))


def _flags(g: Gains) -> list[str]:
    def fmt(v):
        return "[" + ",".join(f"{x:g}" for x in v) + "]" if isinstance(v, (list, tuple)) else f"{v:g}"
    return [f"gains.{k}={fmt(getattr(g, k))}" for k in _TUNED]


def tune_runs(simulate_with: Callable[[Gains], object], gains: Gains, tele, dt: float, *,
              margin: float = DEFAULT_MARGIN, rounds: int = 4, smoothing: float = DEFAULT_SMOOTHING,
              tail: float = DEFAULT_TAIL) -> Advice:
    """The advisor on any simulation: ``simulate_with(gains)`` returns the log of a run with
    those gains (same forces and initial state every time); ``gains`` are the first run's,
    on ``tele`` at step ``dt``. Returns the advice verified on a run (``settings`` = the
    gains' ``--set`` flags)."""
    if not (isinstance(margin, (int, float)) and margin > 1.0 and np.isfinite(margin)):
        raise RedteleopError(f"margin must be a number > 1 (a safety factor over the bounds), got {margin!r}")
    if not (isinstance(rounds, int) and rounds >= 1):
        raise RedteleopError(f"rounds must be a positive integer, got {rounds!r}")
    bounds = measure_bounds(simulate_with(gains), smoothing, tail)
    for k in range(rounds):
        gains = advise(gains, bounds, tele.m, margin)
        check_gains(gains, dt, tele.m)
        measured = measure_bounds(simulate_with(gains), smoothing, tail)
        report = conditions(gains, measured, tuple(tele.n), tele.m, dt, tele.delta)
        if all(c.held for c in report):
            return Advice(gains, _flags(gains), measured, report, float(margin), k + 2)
        # the bounds grew with the gains: size the next round on the larger ones
        steps = (None, None)
        if bounds.F_step is not None and measured.F_step is not None \
                and bounds.F_T_bar_step is not None and measured.F_T_bar_step is not None:
            steps = (np.maximum(bounds.F_step, measured.F_step), np.maximum(bounds.F_T_bar_step, measured.F_T_bar_step))
        bounds = Bounds(np.maximum(bounds.F, measured.F), np.maximum(bounds.F_T_bar, measured.F_T_bar),
                        min(bounds.sigma_min, measured.sigma_min), *steps)
    raise RedteleopError(f"no gains met the conditions within {rounds} rounds (the measured bounds keep growing "
                         "with the gains, or sigma_min(J_f) fell below delta); try a smaller dt or a larger "
                         "smoothing window")


def tune(scenario: str | dict, *, margin: float = DEFAULT_MARGIN, rounds: int = 4,
         smoothing: float = DEFAULT_SMOOTHING, tail: float = DEFAULT_TAIL, settings: Any = (),
         **overrides: Any) -> Advice:
    """Run ``scenario`` (a name, a TOML path or a loaded dict; ``settings``: ``--set``
    pairs; ``overrides``: :func:`redteleop.sim.scenario.build`'s, e.g. ``task="pose"``),
    measure the bounds, and propose sgn gains that meet the conditions with ``margin``
    (> 1) over them, verified on a run with those gains (:func:`tune_runs`)."""
    base = scn.load_scenario(scenario) if not isinstance(scenario, dict) else scenario
    base = scn.apply_settings(base, settings)
    setup = scn.build(base, **overrides)

    def simulate_with(gains: Gains):
        if gains is setup.controller.gains:
            return scn.run(setup, progress=False)
        tuned = {**(overrides.get("gains") or {}), **_gain_dict(gains)}
        return scn.run(scn.build(base, **{**overrides, "gains": tuned}), progress=False)

    advice = tune_runs(simulate_with, setup.controller.gains, setup.tele, setup.dt, margin=margin,
                       rounds=rounds, smoothing=smoothing, tail=tail)
    # the scenario keys first: --set validates the gains' lengths with the task
    keys = [f"{key}={value:g}" if isinstance(value, float) else f"{key}={value}"
            for key, value in overrides.items() if key in ("master", "slave", "task", "dt", "duration")
            and value is not None]
    return advice._replace(settings=keys + advice.settings)


def _gain_dict(g: Gains) -> dict:
    """The tuned gains as scenario values (lists, not tuples)."""
    return {k: v for k, v in g.to_dict().items() if k in _TUNED}


def format_advice(advice: Advice, command: str = "") -> str:
    """The advice as text: the gains, the bounds of the verifying run, the flags to use them."""
    g = advice.gains

    def kept(key):
        return "the task default" if getattr(g, key) is None else f"{getattr(g, key)}"
    lines = [f"advised sgn gains (margin {advice.margin:g} x the measured bounds; run {advice.runs} verified them):",
             f"  beta1 = {g.beta1:g}   (largest joint bound {np.max(advice.bounds.F):.3g}; beta2 = {kept('beta2')} kept)",
             f"  beta3 = {g.beta3}   (per row of s_T; beta4 = {kept('beta4')} kept)",
             "use them with:",
             "  " + (command + " " if command else "") + " ".join(f"--set '{s}'" for s in advice.settings)]
    return "\n".join(lines)
