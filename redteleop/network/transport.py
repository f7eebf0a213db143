"""How the two sites' packets travel: a :class:`Transport` (one datagram in, one out,
never blocking), and :class:`UdpTransport` on the standard library's sockets.

A transport knows nothing of the packets' contents: the sites authenticate them
(``redteleop.network.packets``). Another transport (a shared-memory ring between two
processes of one machine, a raw Ethernet socket) needs only the three methods.
"""

from __future__ import annotations

import select
import socket
from typing import Any, Protocol

from ..errors import RedteleopError

Address = Any   # what a transport names a sender with (for UDP: (host, port))
#: The receive buffer a UDP transport asks for (bytes; the kernel caps it at net.core.rmem_max).
RECEIVE_BUFFER = 4 << 20


class Transport(Protocol):
    """What a site needs of a transport."""

    def send(self, data: memoryview | bytes, address: Address) -> None:
        """Send one datagram to ``address`` (a full send buffer drops it: UDP semantics)."""

    def receive_into(self, buf: bytearray) -> tuple[int, Address] | None:
        """The next datagram waiting, written into ``buf``: (its size, its sender), or None."""

    def wait(self, timeout: float) -> bool:
        """Block until a datagram is waiting or ``timeout`` s have passed (the handshake)."""

    def close(self) -> None: ...


def parse_address(text: str, what: str) -> tuple[str, int]:
    """``HOST:PORT`` (``[::1]:PORT`` for IPv6) as (host, port)."""
    host, sep, port = str(text).rpartition(":")
    if not sep or not host:
        raise RedteleopError(f"{what} {text!r}: expected HOST:PORT, e.g. 127.0.0.1:47000")
    try:
        number = int(port)
    except ValueError:
        raise RedteleopError(f"{what} {text!r}: the port {port!r} is not a number") from None
    if not 0 <= number <= 65535:
        raise RedteleopError(f"{what} {text!r}: the port must be in 0-65535")
    return host.strip("[]"), number


class UdpTransport:
    """A non-blocking UDP socket bound to ``bind`` (host, port; port 0: any free one)."""

    def __init__(self, bind: tuple[str, int] = ("127.0.0.1", 0)) -> None:
        try:
            infos = socket.getaddrinfo(bind[0], bind[1], type=socket.SOCK_DGRAM)
        except (socket.gaierror, UnicodeError) as err:
            raise RedteleopError(f"cannot resolve {bind[0]!r}: {err}") from None
        family, _, _, _, address = infos[0]
        self.sock = socket.socket(family, socket.SOCK_DGRAM)
        try:
            self.sock.bind(address)
        except OSError as err:
            self.sock.close()
            raise RedteleopError(f"cannot listen on {bind[0]}:{bind[1]}: {err.strerror or err}") from None
        self.sock.setblocking(False)
        # a loop that stalls (a loaded machine) must find the packets of the stall waiting:
        # the default buffer holds a few hundred datagrams (their kernel overhead counts)
        try:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER)
        except OSError:
            pass
        self.family = family
        self.address = self.sock.getsockname()

    def resolve(self, host: str, port: int) -> Address:
        """The socket address of (host, port) in this socket's family."""
        try:
            infos = socket.getaddrinfo(host, port, self.family, socket.SOCK_DGRAM)
        except (socket.gaierror, UnicodeError) as err:
            raise RedteleopError(f"cannot resolve {host!r}: {err}") from None
        return infos[0][4]

    def send(self, data: memoryview | bytes, address: Address) -> None:
        try:
            self.sock.sendto(data, address)
        except (BlockingIOError, InterruptedError):
            pass            # the send buffer is full: the packet is lost, as on the wire
        except OSError:
            pass            # e.g. ECONNREFUSED from an earlier ICMP: the peer is not there (yet)

    def receive_into(self, buf: bytearray) -> tuple[int, Address] | None:
        while True:
            try:
                return self.sock.recvfrom_into(buf)
            except (BlockingIOError, InterruptedError):
                return None
            except OSError:   # an ICMP error of an earlier send: skip it
                continue

    def wait(self, timeout: float) -> bool:
        ready, _, _ = select.select([self.sock], [], [], max(timeout, 0.0))
        return bool(ready)

    def close(self) -> None:
        self.sock.close()
