"""Bounded look-ups on the ROS graph: who publishes a topic, and with which message md5.

ROS drops a subscription whose md5 differs from the publisher's without telling the subscriber,
which then waits forever. :func:`probe_publishers` asks the master for the topic's publishers
and performs the TCPROS handshake with each one using the wildcard md5 ``*``, which every
publisher answers with its own type and md5; the socket is closed right after. All calls have
timeouts. (``rostopic`` does the same through the master only and cannot see the md5.)
"""

from __future__ import annotations

import os
import socket
import struct
import xmlrpc.client
from dataclasses import dataclass
from urllib.parse import urlparse

__all__ = ["PublisherInfo", "master_uri", "probe_publishers", "topic_subscribers"]


@dataclass(frozen=True)
class PublisherInfo:
    """One publisher of a topic as seen in its TCPROS handshake."""

    node: str
    type: str
    md5sum: str


class _TimeoutTransport(xmlrpc.client.Transport):
    def __init__(self, timeout_s: float) -> None:
        super().__init__()
        self._timeout_s = timeout_s

    def make_connection(self, host):  # noqa: ANN001, ANN201 - xmlrpc's signature
        conn = super().make_connection(host)
        conn.timeout = self._timeout_s
        return conn


def master_uri() -> str:
    """The ROS master URI from ``ROS_MASTER_URI`` (default ``http://localhost:11311``)."""
    return os.environ.get("ROS_MASTER_URI", "http://localhost:11311")


def _proxy(uri: str, timeout_s: float) -> xmlrpc.client.ServerProxy:
    return xmlrpc.client.ServerProxy(uri, transport=_TimeoutTransport(timeout_s), allow_none=True)


def _system_state(caller: str, timeout_s: float) -> list:
    code, msg, state = _proxy(master_uri(), timeout_s).getSystemState(caller)
    if code != 1:
        raise ConnectionError(f"ROS master at {master_uri()} refused getSystemState: {msg}")
    return state


def topic_subscribers(
    topic: str, *, caller: str = "/tissuerl_probe", timeout_s: float = 2.0
) -> list[str]:
    """Node names subscribed to ``topic`` according to the master."""
    _, subs, _ = _system_state(caller, timeout_s)
    return next((nodes for name, nodes in subs if name == topic), [])


def _handshake(host: str, port: int, fields: dict[str, str], timeout_s: float) -> dict[str, str]:
    body = b"".join(
        struct.pack("<I", len(kv)) + kv for kv in (f"{k}={v}".encode() for k, v in fields.items())
    )
    with socket.create_connection((host, port), timeout=timeout_s) as sock:
        sock.sendall(struct.pack("<I", len(body)) + body)
        size = struct.unpack("<I", _recv_exactly(sock, 4))[0]
        data = _recv_exactly(sock, size)
    header, i = {}, 0
    while i < len(data):
        n = struct.unpack("<I", data[i : i + 4])[0]
        key, _, value = data[i + 4 : i + 4 + n].decode(errors="replace").partition("=")
        header[key] = value
        i += 4 + n
    return header


def _recv_exactly(sock: socket.socket, n: int) -> bytes:
    buf = b""
    while len(buf) < n:
        chunk = sock.recv(n - len(buf))
        if not chunk:
            raise ConnectionError("publisher closed the connection during the handshake")
        buf += chunk
    return buf


def probe_publishers(
    topic: str, *, caller: str = "/tissuerl_probe", timeout_s: float = 2.0
) -> list[PublisherInfo]:
    """Type and md5 of every publisher of ``topic``, each within ``timeout_s`` seconds.

    Args:
        topic: resolved topic name, e.g. ``"/ravenstate"``.
        caller: caller id shown to the master and the publishers.
        timeout_s: timeout of each network call, seconds.

    Returns:
        One entry per publisher that answered (possibly empty).

    Raises:
        ConnectionError: when the master cannot be reached.
    """
    pubs, _, _ = _system_state(caller, timeout_s)
    nodes = next((nodes for name, nodes in pubs if name == topic), [])
    master = _proxy(master_uri(), timeout_s)
    found = []
    for node in nodes:
        try:
            code, _, node_uri = master.lookupNode(caller, node)
            if code != 1:
                continue
            code, _, proto = _proxy(node_uri, timeout_s).requestTopic(caller, topic, [["TCPROS"]])
            if code != 1 or not proto or proto[0] != "TCPROS":
                continue
            host = proto[1] or urlparse(node_uri).hostname or "localhost"
            header = _handshake(
                host,
                int(proto[2]),
                {"callerid": caller, "topic": topic, "md5sum": "*", "type": "*"},
                timeout_s,
            )
        except (OSError, xmlrpc.client.Error, struct.error):
            continue  # a publisher that does not answer is reported as missing, not as a hang
        found.append(PublisherInfo(node, header.get("type", "?"), header.get("md5sum", "?")))
    return found
