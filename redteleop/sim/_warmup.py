"""The sweep's worker plugin (a module of its own: it needs dask, the sweep module does not
until it runs)."""

from __future__ import annotations

from dask.distributed import WorkerPlugin

from . import scenario as scn


class WarmUp(WorkerPlugin):
    """Worker plugin: a short run of the sweep's scenario when a worker starts, so the
    process loads the compiled law (numba cache) and the robot models once, not per run."""

    name = "redteleop-warmup"
    idempotent = False

    def __init__(self, base: dict):
        self.base = base

    def setup(self, worker=None) -> None:
        try:
            dt = float(self.base.get("dt", scn.DEFAULT_DT))
            scn.run(scn.build(scn.apply_settings(self.base, {"duration": 3 * dt})), progress=False)
        except Exception:  # noqa: BLE001 - best effort: the runs themselves report failures
            pass
