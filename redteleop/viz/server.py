"""The meshcat server: imported on demand (meshcat is in the ``viz`` extra), started as a
local subprocess (zmq + http, it needs no network), and stopped."""

from __future__ import annotations

from ..errors import RedteleopError


def import_meshcat():
    """meshcat, its geometry and its transformations; one clear error when the ``viz`` extra
    is not installed."""
    try:
        import meshcat
        import meshcat.geometry as mg
        import meshcat.transformations as mtf
    except ImportError as err:  # pragma: no cover - meshcat is in the [viz] extra
        raise RedteleopError("the viewer needs meshcat: pip install 'redteleop[viz]'") from err
    return meshcat, mg, mtf


def start_server():
    """A ``meshcat.Visualizer`` with its own local server subprocess (works offline)."""
    meshcat, _, _ = import_meshcat()
    return meshcat.Visualizer()


def stop_server(viewer) -> None:
    """Stop the server subprocess that ``viewer`` started (no-op for a borrowed server)."""
    window = viewer.window
    sock = getattr(window, "zmq_socket", None)
    if sock is not None and not sock.closed:
        sock.close(linger=0)
    proc = getattr(window, "server_proc", None)
    if proc is not None:
        if proc.poll() is None:
            proc.kill()
        proc.wait(timeout=10)
        for stream in (proc.stdout, proc.stderr):
            if stream is not None:
                stream.close()
