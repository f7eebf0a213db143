"""meshcat's ``set_transform`` commands, encoded by hand and sent to the server in batches:
one wait for the server's replies per frame, not one per mesh."""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from ..errors import RedteleopError


def _msgpack_str(text: str) -> bytes:
    raw = text.encode("utf-8")
    n = len(raw)
    if n < 32:
        return bytes([0xA0 | n]) + raw
    if n < 256:
        return bytes([0xD9, n]) + raw
    return bytes([0xDA]) + n.to_bytes(2, "big") + raw


_FLOAT64 = np.dtype([("tag", "u1"), ("value", ">f8")])


def pack_set_transform(path: str, T: np.ndarray) -> bytes:
    """meshcat's ``set_transform`` command, msgpack-encoded: the same bytes as
    ``umsgpack.packb(SetTransform(T, path).lower())`` at a fraction of the cost (the
    live view sends ~25 of them a frame)."""
    rec = np.empty(16, dtype=_FLOAT64)
    rec["tag"] = 0xCB
    rec["value"] = np.asarray(T, dtype=float).T.ravel()   # column-major, as meshcat sends it
    return (b"\x83" + _msgpack_str("type") + _msgpack_str("set_transform") + _msgpack_str("path")
            + _msgpack_str(path) + _msgpack_str("matrix") + b"\xdc\x00\x10" + rec.tobytes())


class TransformPipe:
    """Sends a batch of set_transform commands to the meshcat server without waiting for
    each reply (a DEALER socket to the server's REP socket): one wait per frame instead of
    one per mesh, which matters most when a simulation holds the GIL."""

    def __init__(self, zmq_url: str):
        import zmq

        self._zmq = zmq
        self.socket: Any = zmq.Context.instance().socket(zmq.DEALER)
        self.socket.setsockopt(zmq.LINGER, 0)
        self.socket.connect(zmq_url)

    def send(self, items: Sequence[tuple[str, np.ndarray]]) -> None:
        for path, T in items:
            self.socket.send_multipart([b"", b"set_transform", path.encode("utf-8"), pack_set_transform(path, T)])
        for _ in items:
            if not self.socket.poll(10000):
                raise RedteleopError("the meshcat server did not answer within 10 s")
            self.socket.recv_multipart()

    def close(self) -> None:
        self.socket.close(linger=0)
