"""The env servers' wire: length-prefixed pickled messages, and sockets passed over a Unix socket (SCM_RIGHTS).

Torch-free and dependency-free: the env servers, their forked copies and the main process all speak it.
"""

from __future__ import annotations

import pickle
import socket
import struct

__all__ = ["recv_fd", "recv_msg", "send_fd", "send_msg"]

_HEADER = struct.Struct("!I")


def send_msg(sock: socket.socket, obj) -> None:
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    sock.sendall(_HEADER.pack(len(data)) + data)


def _recv_exact(sock: socket.socket, n: int) -> bytes:
    buf = bytearray()
    while len(buf) < n:
        chunk = sock.recv(n - len(buf))
        if not chunk:
            raise EOFError("env server connection closed")
        buf += chunk
    return bytes(buf)


def recv_msg(sock: socket.socket):
    (n,) = _HEADER.unpack(_recv_exact(sock, _HEADER.size))
    return pickle.loads(_recv_exact(sock, n))


def send_fd(sock: socket.socket, fd: int) -> None:
    socket.send_fds(sock, [b"F"], [fd])


def recv_fd(sock: socket.socket) -> int:
    msg, fds, _flags, _addr = socket.recv_fds(sock, 1, 1)
    if msg != b"F" or len(fds) != 1:
        raise EOFError("env server did not pass a socket")
    return fds[0]
