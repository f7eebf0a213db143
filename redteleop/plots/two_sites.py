"""The figures of a run split at two sites across a network (:mod:`redteleop.network`): the
channel in words, the energy the channel generated and the passivity controllers', and what
each site sent against what the other holds."""

from __future__ import annotations

from pathlib import Path
from typing import Mapping

import numpy as np

from ..model import Teleoperator
from .layout import legend, saved
from .series import Thinned
from .style import ROLE_COLORS, damper_spans, not_in_log


def channel_text(meta: Mapping) -> str:
    """The channel of a run split at two sites, in words: delays, jitter, loss (with the
    packets lost), the passivity controller; "" for a run in one process."""
    ch = meta.get("channel")
    if not ch:
        return ""
    counts = ch.get("counts", {})
    lost = sum(c["lost"] for c in counts.values())
    sent = sum(c["sent"] for c in counts.values())
    d = ch["delay"]
    delay = (f"delay {1e3 * d[0]:g} ms each way" if d[0] == d[1]
             else f"delay {1e3 * d[0]:g} / {1e3 * d[1]:g} ms (m->s / s->m)")
    return (f"two sites: {delay}, jitter {1e3 * ch['jitter']:g} ms, loss {100 * ch['loss']:g} %"
            + (f" ({lost} of {sent} packets lost)" if sent else "")
            + f", passivity controller {'on' if meta.get('passivity') else 'off'}")



#: Panel key -> title of :func:`plot_network`.
NETWORK_PANELS: dict[str, str] = {
    "channel_energy": "Energy the channel two-port generated, and the passivity controller's (J): "
                      "each site's E_in, E_out, E_pc at its own arm's port",
    "received": "Sent vs received: the most-moving joint of each arm as the other site holds it, "
                "and the age of that data",
}


def panel_channel_energy(ax, log: Mapping, tele: Teleoperator) -> None:
    if "E_channel" not in log:
        not_in_log(ax, "E_channel (a run split at two sites logs it)")
        return
    t = np.asarray(log["t"])
    ax.plot(t, log["E_channel"], color="k", label="E_channel (> 0: the network generated)")
    for i, role in enumerate(("master", "slave")):
        c = ROLE_COLORS[role]
        ax.plot(t, np.asarray(log["E_in"])[:, i], color=c, ls="--", lw=1, label=f"E_in {role} site")
        ax.plot(t, np.asarray(log["E_out"])[:, i], color=c, ls=":", lw=1.2, label=f"E_out {role} site")
        if np.any(np.asarray(log["E_pc"])[:, i] > 0):
            ax.plot(t, np.asarray(log["E_pc"])[:, i], color=c, lw=2.5, alpha=0.5,
                    label=f"E_pc {role} site (dissipated)")
    for site in (0, 1):
        for span in damper_spans(ax, log, site):
            span.set_label(f"{('master', 'slave')[site]} site's damper on")
    ax.axhline(0.0, color="0.5", lw=0.5)
    ax.set_xlabel("time t (s)")
    ax.set_ylabel("energy (J)")
    legend(ax, where="below", ncol=4)
    ax.grid(True, alpha=0.3)


def panel_received(ax, log: Mapping, tele: Teleoperator) -> None:
    if "q_recv" not in log:
        not_in_log(ax, "q_recv (a run split at two sites logs it)")
        return
    t = np.asarray(log["t"])
    q, q_recv = np.asarray(log["q"]), np.asarray(log["q_recv"])
    lines = []
    for role, s in zip(("master", "slave"), tele.slices):
        j = s.start + int(np.argmax(np.ptp(q[:, s], axis=0)))
        c = ROLE_COLORS[role]
        other = "slave" if role == "master" else "master"
        lines += ax.plot(t, q[:, j], color=c, label=f"{role} joint {j - s.start + 1}, sent")
        lines += ax.plot(t, q_recv[:, j], color=c, ls="--", label=f"{role} joint {j - s.start + 1}, as the {other} "
                         "site holds it")
    ax.set_xlabel("time t (s)")
    ax.set_ylabel("joint position (rad)")
    ax.grid(True, alpha=0.3)
    age = ax.twinx()
    a = 1e3 * np.asarray(log["age"])
    lines += age.plot(t, a[:, 0], color=ROLE_COLORS["master"], lw=0.6, alpha=0.4,
                      label="age at the master site (right axis)")
    lines += age.plot(t, a[:, 1], color=ROLE_COLORS["slave"], lw=0.6, alpha=0.4,
                      label="age at the slave site (right axis)")
    age.set_ylabel("age of the data held (ms)")
    age.set_ylim(0.0, max(1.0, 1.2 * float(a.max())))
    legend(age, lines, [ln.get_label() for ln in lines], where="below", ncol=3)


def plot_network(log: Mapping, tele: Teleoperator, path: str | Path | None = None):
    """The channel's figure of a run split at two sites: :data:`NETWORK_PANELS`, titled
    with the channel (delay, jitter, loss, the passivity controller)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    full, log = log, Thinned(log)
    fig = Figure(figsize=(12, 10), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, 1)
    draw = {"channel_energy": panel_channel_energy, "received": panel_received}
    for ax, (key, label) in zip(axes, NETWORK_PANELS.items()):
        draw[key](ax, log, tele)
        ax.set_title(label, fontsize=10, loc="left")
        ax.set_gid(key)
    meta = getattr(full, "meta", {}) or {}
    sc = (meta.get("scenario") or {}).get("name", "run")
    fig.suptitle(f"{sc}: {tele.master.name} / {tele.slave.name}, " + (channel_text(meta) or "one site (no channel)"),
                 fontsize=11)
    return saved(fig, path)
