"""The live view of a real-time session, drawn by a process of its own.

A frame costs milliseconds of Python (forward kinematics of every mesh, ~30 transforms
encoded and sent to meshcat), and a Python thread holding the GIL that long would delay
the control loop by as much. So :class:`LiveProcess` draws in a separate process: the
loop copies the few numbers a frame needs into a shared-memory block every ``every``
steps (a few microseconds), under a sequence counter (even: complete; the reader retries
a copy that changed under it), and the viewer process reads the latest complete copy about
``fps`` times a second. Neither waits for the other.

The frame: both arms, the target xi_1 (red sphere), the hand target (green sphere) and
three arrows: the hand's force on the master (green, at the master's tool), the contact
force on the slave (red, at the slave's tool: the plant's truth, for the eyes only) and
the reflected force, k_f w(kappa) f_e_hat (purple, at the master's tool: the controller's
estimate it feeds back); the last two start a few cm in front of their tool
(:data:`ARROW_OFFSET`) so that the arm does not hide them. The meshcat server lives in the parent (``url()``,
``jupyter_cell()``, ``static_html()`` work during and after the run).
"""

from __future__ import annotations

import contextlib
import io
import multiprocessing as mp
import time
from multiprocessing import shared_memory
from typing import Any

import numpy as np
import pinocchio as pin

from ..errors import RedteleopError
from ..law.feedback import reflection_weight
from ..model import Teleoperator
from ..viz import Viewer, import_meshcat, normalize_scene, stop_server

#: Arrow length per newton, m.
FORCE_SCALE = 0.02
#: The contact and reflected arrows start this far in front of their tool (m, +x, toward
#: the camera), beside the hand's arrow instead of inside the gripper.
ARROW_OFFSET = (0.08, 0.0, 0.0)
ARROW_COLORS = {"hand_force": 0x2CA02C, "contact": 0xD62728, "reflected": 0x9467BD}


def layout(nv: int) -> dict:
    """Where each value lies in the shared block (float64 entries): name -> slice."""
    sizes = (("seq", 1), ("k", 1), ("t", 1), ("q", nv), ("xi", 3), ("hand", 3), ("hand_force", 3), ("contact", 3),
             ("F", nv), ("f_e", 3), ("k_f", 1), ("engaged", 1))
    out: dict[str, Any] = {}
    at = 0
    for name, n in sizes:
        out[name] = slice(at, at + n)
        at += n
    out["size"] = at
    return out


def read_block(block: np.ndarray, where: dict, tries: int = 100) -> np.ndarray | None:
    """A consistent copy of the block (its sequence counter even and unchanged across the
    copy), or None if the writer kept it busy."""
    for _ in range(tries):
        s1 = block[0]
        if int(s1) % 2 == 0:
            copy = block.copy()
            if block[0] == s1:
                return copy
        time.sleep(1e-4)
    return None


class LiveProcess:
    """A live view fed by the real-time loop (``RealtimeRunner(view=...)``): a meshcat
    server in this process, the drawing in a spawned one.

    ``tele``, ``scene`` (the scenario's: wall, objects, obstacles), ``fps``, ``viewer``:
    an existing ``meshcat.Visualizer`` (a notebook's) or None (a local server is started),
    ``force_scale``: arrow length per N (m). ``every``: publish every this many steps
    (default: four copies per frame).
    """

    def __init__(self, tele, scene=None, fps: float = 30.0, viewer=None, force_scale: float = FORCE_SCALE,
                 every: int | None = None, open: bool = False):
        meshcat, _, _ = import_meshcat()
        if not fps > 0:
            raise RedteleopError(f"LiveProcess: fps must be > 0, got {fps!r}")
        self.tele, self.fps, self.force_scale = tele, float(fps), float(force_scale)
        self.scene = {k: v for k, v in (scene or {}).items() if k != "hand"}
        self._owns_server = viewer is None
        with contextlib.redirect_stdout(io.StringIO()):   # meshcat prints its URL: url() gives it
            self.viewer = meshcat.Visualizer() if viewer is None else viewer
        self.zmq_url = self.viewer.window.zmq_url
        self.every_request = every
        self.every = 0
        self.frames = 0
        self._proc: Any = None
        self._shm: Any = None
        if open:
            self.viewer.open()

    def url(self) -> str:
        return self.viewer.url()

    def jupyter_cell(self, height: int = 420):
        return self.viewer.jupyter_cell(height=height)

    def static_html(self) -> str:
        return self.viewer.static_html()

    # -- the runner's side ---------------------------------------------------------------
    def start(self, runner) -> None:
        """Allocate the shared block and start the drawing process (waits until it has
        drawn the scene once)."""
        tele = self.tele
        self._where = where = layout(tele.nv)
        self.every = self.every_request or max(int(round(1.0 / (4.0 * self.fps * runner.dt))), 1)
        self._shm = shared_memory.SharedMemory(create=True, size=8 * where["size"])
        self._block = np.ndarray((where["size"],), dtype=np.float64, buffer=self._shm.buf)
        self._block[:] = 0.0
        self._block[where["contact"]] = np.nan
        out, m = runner.outputs, tele.m
        f_hat = out["f_hat"]
        self._src = (out["xi_d"].start, f_hat.start + m, out["k_f"], out["kappa"])
        self._contact = runner.PLANT.get("contact_force")
        ctx = mp.get_context("spawn")
        self._stop = ctx.Event()
        ready_r, ready_w = ctx.Pipe(duplex=False)
        spec = {"master": str(tele.master.spec.file), "slave": str(tele.slave.spec.file), "task": tele.task,
                "bases": [b.homogeneous.tolist() for b in (tele.master.base, tele.slave.base)]}
        self._proc = ctx.Process(target=_draw_main, name="redteleop-liveview", daemon=True,
                                 args=(self._shm.name, tele.nv, spec, self.scene, self.zmq_url, self.fps,
                                       self.force_scale, self._stop, ready_w))
        self._proc.start()
        ready_w.close()
        if not ready_r.poll(120.0):
            self.stop()
            raise RedteleopError("the live view process did not start within 120 s")
        msg = ready_r.recv()
        ready_r.close()
        if msg != "ready":
            self.stop()
            raise RedteleopError(f"the live view process failed: {msg}")

    def publish(self, runner, k: int) -> None:
        """Copy step k's values into the block (the loop calls this every ``every`` steps)."""
        b, w = self._block, self._where
        xi, fe, i_kf, i_kappa = self._src
        row = runner.OUT[k]
        b[0] += 1.0          # odd: being written
        b[1] = k
        b[2] = runner.T[k]
        b[w["q"]] = runner.Q[k + 1]
        b[w["xi"]] = row[xi:xi + 3]
        b[w["hand"]] = runner.HAND[k, :3]
        if runner.coupling is not None:
            b[w["hand_force"]] = runner.coupling.wrench[:3]
        if self._contact is not None:
            b[w["contact"]] = self._contact[k]
        b[w["F"]] = runner.FF[k]
        b[w["f_e"]] = row[fe:fe + 3]
        b[w["k_f"]] = row[i_kf] * reflection_weight(row[i_kappa])
        b[w["engaged"]] = runner.COMMAND[k, 0]
        b[0] += 1.0          # even: complete

    def stop(self) -> None:
        """Stop the drawing process (the server and its scene stay: ``close()`` ends them)."""
        if self._proc is not None:
            self._stop.set()
            self._proc.join(timeout=10.0)
            if self._proc.is_alive():
                self._proc.kill()
                self._proc.join(timeout=5.0)
            self._proc = None
        if self._shm is not None:
            self._shm.close()
            self._shm.unlink()
            self._shm = None

    def close(self) -> None:
        self.stop()
        if self._owns_server:
            stop_server(self.viewer)
            self._owns_server = False


class _Hand:
    """The scene's hand marker: the latest hand position."""

    def __init__(self):
        self.p = np.zeros(3)

    def hand(self, t):
        return self.p


def arrow_transforms(origin, vector, scale: float, head: float = 0.04):
    """(shaft, head) 4x4 transforms of an arrow from ``origin`` along ``vector`` (length
    scale |vector|, m) for meshcat cylinders of unit height along their y axis; a vector
    too short to see gives zero-size transforms."""
    v = np.asarray(vector, dtype=float)
    n = float(np.linalg.norm(v))
    length = scale * n
    shaft, tip = np.eye(4), np.eye(4)
    if not np.isfinite(length) or length < 1e-4:
        shaft[:3, :3] = tip[:3, :3] = 1e-9 * np.eye(3)
        shaft[:3, 3] = tip[:3, 3] = origin
        return shaft, tip
    d = v / n
    y = np.array([0.0, 1.0, 0.0])
    axis = np.cross(y, d)
    s, c = float(np.linalg.norm(axis)), float(y @ d)
    R = np.diag([1.0, -1.0, -1.0]) if s < 1e-9 and c < 0 else (
        np.eye(3) if s < 1e-9 else pin.exp3(axis / s * np.arctan2(s, c)))
    h = min(head, 0.5 * length)
    body = length - h
    shaft[:3, :3] = R @ np.diag([1.0, body, 1.0])
    shaft[:3, 3] = origin + d * (0.5 * body)
    tip[:3, :3] = R @ np.diag([1.0, h, 1.0])
    tip[:3, 3] = origin + d * (body + 0.5 * h)
    return shaft, tip


def _draw_main(shm_name, nv, spec, scene, zmq_url, fps, force_scale, stop, ready) -> None:
    """The viewer process: draw the latest published frame about ``fps`` times a second."""
    try:
        meshcat, mg, _ = import_meshcat()
        shm = shared_memory.SharedMemory(name=shm_name)
        where = layout(nv)
        block = np.ndarray((where["size"],), dtype=np.float64, buffer=shm.buf)
        tele = Teleoperator(spec["master"], spec["slave"], task=spec["task"], bases=spec["bases"], delta=0.0)
        hand = _Hand()
        sc = normalize_scene(scene)
        sc["hand"] = hand
        with contextlib.redirect_stdout(io.StringIO()):
            vis = meshcat.Visualizer(zmq_url=zmq_url)
        view = Viewer(tele, viewer=vis, scene=sc)
        tools = np.array([h.translation for h in tele.home_placements])
        # both tools from the front, a little above and to the master's side: the arrows
        # (vertical in contact) and the table edge stay in view
        view.set_camera(center=tools.mean(axis=0) + [0.0, 0.0, -0.08],
                        offset=[0.5 + 0.25 * float(np.ptp(tools[:, 1])), -0.25, 0.3])
        arrows = vis["scene"]["arrows"]
        for name, color in ARROW_COLORS.items():
            mat = mg.MeshLambertMaterial(color=color)
            arrows[name]["shaft"].set_object(mg.Cylinder(1.0, 0.008), mat)
            arrows[name]["head"].set_object(mg.Cylinder(1.0, radiusTop=0.0, radiusBottom=0.022), mat)
        paths = {name: (arrows[name]["shaft"].path.lower(), arrows[name]["head"].path.lower()) for name in ARROW_COLORS}
        slave = tele.slave
        sdata = slave.create_data()
        home_m = tele.home_placements[0].translation
    except Exception as err:  # noqa: BLE001 - reported to the parent in one line
        ready.send(f"{type(err).__name__}: {err}".splitlines()[0])
        ready.close()
        return
    ready.send("ready")
    ready.close()
    period = 1.0 / fps
    shown = -1.0
    try:
        while not stop.is_set():
            t_frame = time.perf_counter()
            b = read_block(block, where)
            if b is not None and b[where["k"]][0] != shown:
                shown = b[where["k"]][0]
                q = b[where["q"]]
                hand.p = home_m + b[where["hand"]]
                view.display(q, float(b[where["t"]][0]), np.concatenate([b[where["xi"]], np.zeros(3)]))
                p_m, p_s = view.ee_world()
                contact = b[where["contact"]]
                if not np.all(np.isfinite(contact)):   # no contact sensor in the plant: F_E at the tool
                    s = tele.slices[1]
                    J = pin.computeFrameJacobian(slave.model, sdata, q[s], slave.frame_id, pin.LOCAL_WORLD_ALIGNED)[:3]
                    contact = np.linalg.lstsq(J.T, b[where["F"]][s], rcond=None)[0]
                items = []
                ahead = np.asarray(ARROW_OFFSET)
                for name, origin, vec in (("hand_force", p_m, b[where["hand_force"]]),
                                          ("contact", p_s + ahead, contact),
                                          ("reflected", p_m + ahead, b[where["k_f"]][0] * b[where["f_e"]])):
                    shaft, tip = arrow_transforms(origin, vec, force_scale)
                    items += [(paths[name][0], shaft), (paths[name][1], tip)]
                view._send(items)
            stop.wait(max(0.0, period - (time.perf_counter() - t_frame)))
    finally:
        view.close()
        shm.close()
