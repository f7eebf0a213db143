"""The meshcat viewer on a real (local, offline) meshcat server, and the HTML replay.

The scene is read back from the server: ``static_html()`` holds every command the server
keeps (base64 msgpack blobs), so the tests decode those and look at paths and transforms.
"""

from __future__ import annotations

import base64
import re

import numpy as np
import pinocchio as pin
import pytest

pytest.importorskip("meshcat")
umsgpack = pytest.importorskip("umsgpack")

from redteleop.sim import scenario as scn  # noqa: E402
from redteleop import viz  # noqa: E402

_BLOB = re.compile(r'fetch\("data:application/octet-binary;base64,([A-Za-z0-9+/=]+)"\)')


def scene_commands(html: str) -> list[dict]:
    """The meshcat commands embedded in a static HTML export."""
    return [umsgpack.unpackb(base64.b64decode(b)) for b in _BLOB.findall(html)]


def transforms(commands: list[dict]) -> dict[str, np.ndarray]:
    """Path -> last 4x4 set_transform (meshcat sends column-major)."""
    out = {}
    for c in commands:
        if c["type"] == "set_transform":
            out[c["path"]] = np.array(c["matrix"], dtype=float).reshape(4, 4).T
    return out


@pytest.fixture(scope="module")
def run():
    """A short real run of the wall scenario (the scene has a wall and a hand)."""
    setup = scn.build(scn.load_scenario("wall-contact"), duration=0.3)
    return setup, scn.run(setup)


@pytest.fixture(scope="module")
def viewer(run):
    setup, _ = run
    view = viz.Viewer(setup.tele, scene=setup.scene)   # starts its own server
    yield view
    view.close()


def _expected_placements(tele, q) -> dict[str, np.ndarray]:
    """Geometry placements from fresh Data: what the viewer must have sent for q."""
    out = {}
    for role, arm, s in zip(viz.ROLES, tele.arms, tele.slices):
        geom = viz.visual_model(arm)
        data, gdata = arm.model.createData(), geom.createData()
        pin.forwardKinematics(arm.model, data, q[s])
        pin.updateGeometryPlacements(arm.model, data, geom, gdata)
        for gid, go in enumerate(geom.geometryObjects):
            out[f"/meshcat/{role}/visuals/{go.name}"] = gdata.oMg[gid].homogeneous
    return out


def test_scene_holds_both_arms(viewer, run):
    setup, _ = run
    tele = setup.tele
    viewer.display(tele.q_home)
    cmds = scene_commands(viewer.static_html())
    objects = {c["path"] for c in cmds if c["type"] == "set_object"}
    for role, arm in zip(viz.ROLES, tele.arms):
        names = [go.name for go in viz.visual_model(arm).geometryObjects]
        assert names, f"{arm.name} has no visual geometry"
        for name in names:
            assert f"/meshcat/{role}/visuals/{name}" in objects, f"{role} mesh {name} missing from the scene"
    # the extras of the wall scenario
    assert {"/meshcat/scene/wall", "/meshcat/scene/target", "/meshcat/scene/hand"} <= objects
    # both arms stand at their own bases: the base link sits at the base placement
    placed = transforms(cmds)
    expect = _expected_placements(tele, tele.q_home)
    for path, T in expect.items():
        np.testing.assert_allclose(placed[path], T, atol=1e-9, err_msg=path)
    roots = [tele.arms[i].base.translation for i in range(2)]
    first = [placed[f"/meshcat/{role}/visuals/{viz.visual_model(a).geometryObjects[0].name}"][:3, 3]
             for role, a in zip(viz.ROLES, tele.arms)]
    np.testing.assert_allclose(first, roots, atol=1e-9)


def test_live_view_paced_to_real_time(viewer, run):
    """speed=1: the 0.3 s run takes at least 0.3 s of wall time, so the 30 fps drawing
    thread gets several frames (flat out, the run is over in a few of its periods)."""
    import time

    setup, _ = run
    live = viz.LiveView(setup.tele, viewer=viewer, fps=30, speed=1.0)
    t0 = time.perf_counter()
    scn.run(setup, monitor=live)
    wall = time.perf_counter() - t0
    live.close()
    assert wall >= 0.3 - 2e-3
    assert live.frames >= 4  # 0.3 s x 30 fps = 9 at best; a loaded machine draws fewer


def test_display_uses_its_own_data(viewer, run, rng):
    setup, _ = run
    tele = setup.tele
    q = tele.random_configuration(rng, margin=0.1)
    viewer.display(q)
    assert viewer.arms[0].data is not viewer.arms[1].data
    for mv in viewer.arms:
        assert all(mv.data is not d for d in tele._data)
    placed = transforms(scene_commands(viewer.static_html()))
    for path, T in _expected_placements(tele, q).items():
        np.testing.assert_allclose(placed[path], T, atol=1e-9, err_msg=path)
    with pytest.raises(Exception, match="shape"):
        viewer.display(q[:-1])


def test_play_ends_on_the_last_state(viewer, run):
    setup, log = run
    frames = viewer.play(log, speed=5.0)
    assert frames >= 1
    placed = transforms(scene_commands(viewer.static_html()))
    for path, T in _expected_placements(setup.tele, log["q"][-1]).items():
        np.testing.assert_allclose(placed[path], T, atol=1e-9)
    target = placed["/meshcat/scene/target"][:3, 3]
    np.testing.assert_allclose(target, setup.tele.home_placements[0].translation + log["xi_d"][-1][:3])


def test_live_view_shows_the_final_state(viewer, run):
    setup, _ = run
    live = viz.LiveView(setup.tele, viewer=viewer, fps=30, controller=setup.controller)
    last = {}

    def monitor(k, t, q):
        last["q"] = q.copy()
        live(k, t, q)

    scn.run(setup, monitor=monitor)
    live.close()
    assert live.frames >= 1
    assert np.isfinite(live.frame_cost)
    placed = transforms(scene_commands(viewer.static_html()))
    for path, T in _expected_placements(setup.tele, last["q"]).items():
        np.testing.assert_allclose(placed[path], T, atol=1e-9)
    traces = {c["path"] for c in scene_commands(viewer.static_html()) if c["type"] == "set_object"}
    assert {"/meshcat/scene/traces/master", "/meshcat/scene/traces/slave"} <= traces


def test_html_replay_is_self_contained_with_an_animation(run, tmp_path, capfd):
    setup, log = run
    path = viz.write_html_replay(log, tmp_path / "replay.html", fps=30)
    # it writes a file: no "open the visualizer at http://..." line from its helper server
    assert "http" not in capfd.readouterr().out
    html = path.read_text(encoding="utf-8")
    assert html.lstrip().lower().startswith("<!doctype html>")
    # self-contained: no script, stylesheet or image fetched from anywhere
    assert not re.search(r"<script[^>]*\bsrc\s*=", html, re.I)
    assert not re.search(r"<link[^>]*\bhref\s*=", html, re.I)
    cmds = scene_commands(html)
    objects = {c["path"] for c in cmds if c["type"] == "set_object"}
    for role in viz.ROLES:
        assert any(p.startswith(f"/meshcat/{role}/visuals/") for p in objects), role
    anims = [c for c in cmds if c["type"] == "set_animation"]
    assert len(anims) == 1
    clips = {a["path"]: a["clip"] for a in anims[0]["animations"]}
    t = log["t"]
    n_frames = int(np.floor((t[-1] - t[0]) * 30)) + 1
    expect_end = _expected_placements(setup.tele, log["q"][min(int(np.searchsorted(t, t[0] + (n_frames - 1) / 30 - 1e-12)),
                                                              len(t) - 1)])
    for path, T in expect_end.items():
        clip = clips[path]
        assert clip["fps"] == 30
        pos = next(tr for tr in clip["tracks"] if tr["name"] == ".position")
        assert len(pos["keys"]) == n_frames
        np.testing.assert_allclose(pos["keys"][-1]["value"], T[:3, 3], atol=1e-6)
    assert "/meshcat/scene/target" in clips


def test_replay_plays_a_saved_log(run, viewer, tmp_path):
    """The path `redteleop view run.npz` takes: rebuild from the saved log, then play."""
    _, log = run
    from redteleop.sim.simulation import Log

    saved = Log.load(log.save(tmp_path / "run.npz"))
    tele, scene = viz.setup_from_log(saved)
    assert tele.nv == log["q"].shape[1] and "wall" in scene
    view = viz.replay(saved, speed=10.0, viewer=viewer.viewer, open=False, wait=False, close=False)
    placed = transforms(scene_commands(view.static_html()))
    for path, T in _expected_placements(tele, saved["q"][-1]).items():
        np.testing.assert_allclose(placed[path], T, atol=1e-9)


def test_fast_set_transform_encoding_matches_meshcat(rng):
    """The live view packs set_transform itself: the bytes must be meshcat's own."""
    from meshcat.commands import SetTransform
    from meshcat.path import Path as MPath

    for path in ("/meshcat/master/visuals/panda_link0_0", "/meshcat/" + "n" * 40, "/meshcat/" + "m" * 300):
        T = rng.normal(size=(4, 4))
        ours = viz.pack_set_transform(path, T)
        theirs = umsgpack.packb(SetTransform(T, MPath(tuple(path.split("/")[1:]))).lower())
        assert ours == theirs
