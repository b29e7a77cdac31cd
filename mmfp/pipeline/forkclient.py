"""The client side of the stage fork server's protocol (:mod:`mmfp.cli.forkserver`), for the pipeline's runner.

A request is the child's stdin, stdout and stderr file descriptors (SCM_RIGHTS) with one length-prefixed JSON
message ``{argv, cwd, env, entry}``; the server answers the child's pid once it has forked, then its exit status.
"""

from __future__ import annotations

import json
import os
import socket
import struct
import sys

HEADER = struct.Struct("!I")


def send_message(conn: socket.socket, blob: dict) -> None:
    data = json.dumps(blob).encode()
    conn.sendall(HEADER.pack(len(data)) + data)


def recv_message(conn: socket.socket) -> dict | None:
    head = _read(conn, HEADER.size)
    if head is None:
        return None
    body = _read(conn, HEADER.unpack(head)[0])
    return None if body is None else json.loads(body)


def _read(conn: socket.socket, n: int) -> bytes | None:
    buf = b""
    while len(buf) < n:
        chunk = conn.recv(n - len(buf))
        if not chunk:
            return None
        buf += chunk
    return buf


def request(path: str, argv: list[str], cwd: str, env: dict[str, str], fds: list[int], entry: str = "mmfp",
             on_start=None) -> int | None:
    """Send one request to the server at ``path`` (the child's stdin, stdout and stderr are ``fds``) and wait for
    its exit status; None when no server answers. ``on_start(pid)`` is called once the child runs."""
    conn = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        conn.connect(path)
    except OSError:
        conn.close()
        return None
    with conn:
        msg = json.dumps({"argv": argv, "cwd": cwd, "env": env, "entry": entry}).encode()
        try:
            socket.send_fds(conn, [HEADER.pack(len(msg)) + msg], fds)
        except OSError:
            return None
        hello = recv_message(conn)
        if hello is None:
            return None  # the server went away before forking: run it here
        child = int(hello["pid"])
        if on_start is not None:
            on_start(child)
        done = recv_message(conn)
        if done is None:
            print(f"mmfp: the forked command (pid {child}) died without an exit status", file=sys.stderr)
            return 1
        return int(done["exit"])


def run_dvc_repro(path: str, argv: list[str], cwd: str, env: dict[str, str], log_fd: int) -> int | None:
    """``dvc repro argv`` (:mod:`mmfp.pipeline.dvc_repro`) in a child of the server at ``path``, in folder ``cwd``
    with environment ``env`` (the stage command it starts finds the server through ``$MMFP_FORKSERVER`` there),
    stdout and stderr to ``log_fd``; its exit status, or None when no server answers. Callable from any thread
    (no signal handlers)."""
    with open(os.devnull, "rb") as devnull:
        return request(path, argv, cwd, env, [devnull.fileno(), log_fd, log_fd], entry="dvc-repro")
