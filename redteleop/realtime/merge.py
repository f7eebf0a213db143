"""``redteleop merge master.npz slave.npz --out run.npz``: the two sites' logs as one
two-arm log, aligned on the measured clock offset.

Site i's step k started at ``start_ns + k dt`` of its own clock (``meta["timing"]``); the
master's estimate of the slave's clock (``meta["site"]["clock"]``, and the slave's of the
master's, averaged: NTP's offset, ``redteleop.network.clock``) puts the slave's steps on
the master's clock, and the slave's row nearest in time joins each master row (the two
loops start together, so the shift is 0 unless a loop started late). Each arm's rows come
from its own site (q, v, F, tau and every joint-space signal; the task-space signals'
master half from the master, the slave half from the slave; the rest from the slave, where
the task happens), as :class:`~redteleop.network.sites.TwoSites` merges its two copies.
The sites' own per-step values become two columns (master, slave): ``late``, ``compute``,
``control`` and the ``link_*`` keys; ``age`` and ``lost`` follow ``TwoSites`` (master ->
slave at the slave, slave -> master at the master); ``q_recv`` / ``v_recv`` are each arm
as the other site held it. ``summary``, ``plot`` and ``view`` read the result.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import LogError
from ..law.layouts import OUTPUT
from ..network.link import LINK_KEYS
from ..sim.recording import DERIVED_KEYS
from ..sim.simulation import Log

_KINDS = {f.name: f.shape[0] if len(f.shape) == 1 and f.shape[0] in ("N", "K") else "" for f in OUTPUT.fields}
_PER_SITE = ("late", "compute", "control") + tuple(k for k in LINK_KEYS if k != "E_site")
_MASTER_ONLY = ("hand", "command", "f_reflected", "w_contact", "round_trip")


def _site(log: Log, role: str, name: str) -> dict[str, Any]:
    site = log.meta.get("site")
    if not isinstance(site, dict) or site.get("role") != role:
        found = site.get("role") if isinstance(site, dict) else None
        raise LogError(f"{name}: not the log of a {role} site (redteleop site {role} --out ...)"
                       + (f"; it is the {found}'s" if found else ""))
    return site


def offset_ns(master: Log, slave: Log) -> float:
    """The slave's clock minus the master's (ns), from both sites' estimates."""
    a, b = master.meta["site"]["clock"], slave.meta["site"]["clock"]
    values = []
    if a.get("samples"):
        values.append(a["offset_s"] * 1e9)
    if b.get("samples"):
        values.append(-b["offset_s"] * 1e9)
    return float(np.mean(values)) if values else 0.0


def merge(master: Log, slave: Log, names: tuple[str, str] = ("master log", "slave log")) -> Log:
    """One two-arm log of a master site's and a slave site's logs (module docstring)."""
    _site(master, "master", names[0])
    _site(slave, "slave", names[1])
    dt = float(master.meta["dt"])
    if float(slave.meta.get("dt", -1.0)) != dt:
        raise LogError(f"{names[1]}: dt = {slave.meta.get('dt')} s, the master's is {dt} s: not the same run")
    ta, tb = master.meta.get("teleoperator", {}), slave.meta.get("teleoperator", {})
    if ta.get("task") != tb.get("task") or master.meta.get("robot_files", {}).keys() != \
            slave.meta.get("robot_files", {}).keys():
        raise LogError(f"{names[1]}: another teleoperator than the master's (robots or task differ)")
    if master.meta["site"].get("session") != slave.meta["site"].get("session"):
        # a restarted master: the slave's log spans several sessions; this one is the master's
        pass
    off = offset_ns(master, slave)
    start_m = int(master.meta["timing"]["start_ns"])
    start_s = int(slave.meta["timing"]["start_ns"])
    dt_ns = dt * 1e9
    shift = int(round((start_m - (start_s - off)) / dt_ns))   # slave row of master row 0
    i0, i1 = max(0, -shift), min(master.steps, slave.steps - shift)
    if i1 <= i0:
        raise LogError(f"{names[0]} and {names[1]} do not overlap in time (the slave's steps are {shift} steps "
                       "after the master's)")
    rm = slice(i0, i1)
    rs = slice(i0 + shift, i1 + shift)
    tele = master.teleoperator()
    s1, s2 = tele.slices
    m = tele.m
    rows: dict[str, np.ndarray] = {"t": np.asarray(master["t"])[rm]}
    skip = set(DERIVED_KEYS) | set(_PER_SITE) | set(_MASTER_ONLY) | {"t", "E_site"}
    for key in master.arrays:
        if key in skip or key not in slave.arrays:
            continue
        a, b = np.asarray(master[key])[rm], np.asarray(slave[key])[rs]
        kind = "N" if key in ("q", "v", "F", "tau") else _KINDS.get(key, "")
        if kind == "N" and a.ndim == 2 and a.shape[1] == tele.nv:
            rows[key] = np.concatenate([a[:, s1], b[:, s2]], axis=1)
        elif kind == "K" and a.ndim == 2 and a.shape[1] == 2 * m:
            rows[key] = np.concatenate([a[:, :m], b[:, m:]], axis=1)
        else:
            rows[key] = b.copy()
    for key in _PER_SITE:
        if key in master.arrays and key in slave.arrays:
            rows[key] = np.stack([np.asarray(master[key])[rm], np.asarray(slave[key])[rs]], axis=1)
    for key in _MASTER_ONLY:
        if key in master.arrays:
            rows[key] = np.asarray(master[key])[rm]
    for key in ("contact_force", "contact_depth"):   # a MuJoCo plant's contact: the slave's
        if key in slave.arrays:
            rows[key] = np.asarray(slave[key])[rs]
    Em, Es = np.asarray(master["E_site"])[rm], np.asarray(slave["E_site"])[rs]
    rows["E_in"] = np.stack([Em[:, 0], Es[:, 0]], axis=1)
    rows["E_out"] = np.stack([Em[:, 1], Es[:, 1]], axis=1)
    rows["age"] = np.stack([np.asarray(slave["link_age"])[rs], np.asarray(master["link_age"])[rm]], axis=1)
    rows["lost"] = np.stack([np.asarray(slave["link_lost"])[rs], np.asarray(master["link_lost"])[rm]], axis=1)
    qm, qs = np.asarray(master["q"])[rm], np.asarray(slave["q"])[rs]
    vm, vs = np.asarray(master["v"])[rm], np.asarray(slave["v"])[rs]
    rows["q_recv"] = np.concatenate([qs[:, s1], qm[:, s2]], axis=1)
    rows["v_recv"] = np.concatenate([vs[:, s1], vm[:, s2]], axis=1)
    meta = {k: v for k, v in master.meta.items() if k not in ("arrays", "site")}
    meta.update(steps=int(i1 - i0), duration=(i1 - i0) * dt, t0=float(rows["t"][0]), controller="TwoProcesses",
                site_controller=master.meta.get("controller"),
                sites={"master": {**master.meta["site"], "timing": master.meta.get("timing"),
                                  "stop": master.meta.get("stop")},
                       "slave": {**slave.meta["site"], "timing": slave.meta.get("timing"),
                                 "stop": slave.meta.get("stop")}},
                merge={"offset_s": off * 1e-9, "shift_steps": shift, "master_rows": [i0, i1],
                       "slave_rows": [i0 + shift, i1 + shift], "sessions_agree":
                       master.meta["site"].get("session") == slave.meta["site"].get("session")})
    return Log(rows, meta, tele)
