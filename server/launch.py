"""Start a real ``retinav serve`` on loopback in a child process (benchmarks and end-to-end tests)."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
import urllib.request
from typing import IO, Any


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def get_json(url: str, timeout: float = 10.0) -> Any:
    with urllib.request.urlopen(url, timeout=timeout) as r:
        return json.loads(r.read())


def post_json(url: str, body: dict[str, Any], token: str | None = None, timeout: float = 10.0) -> Any:
    headers = {"Content-Type": "application/json"}
    if token:
        headers["Authorization"] = f"Bearer {token}"
    req = urllib.request.Request(url, data=json.dumps(body).encode(), method="POST", headers=headers)
    with urllib.request.urlopen(req, timeout=timeout) as r:
        return json.loads(r.read())


def wait_healthy(base: str, timeout: float = 60.0) -> None:
    t0 = time.time()
    while time.time() - t0 < timeout:
        try:
            get_json(base + "/api/v1/health", 2.0)
            return
        except OSError:
            time.sleep(0.3)
    raise RuntimeError(f"no healthy server at {base} after {timeout} s")


def start_server(
    port: int,
    args: list[str],
    env: dict[str, str] | None = None,
    timeout: float = 60.0,
    log: IO[bytes] | None = None,
) -> tuple[subprocess.Popen[bytes], str]:
    """``retinav serve --port PORT ARGS`` with MUJOCO_GL=egl; returns the process and its base URL once
    /api/v1/health answers. Its stderr goes to ``log`` (a test reads it for errors), or nowhere."""
    e = dict(os.environ, MUJOCO_GL="egl", **(env or {}))
    cmd = [sys.executable, "-m", "server.cli", "serve", "--port", str(port), *args]
    proc = subprocess.Popen(cmd, env=e, stdout=subprocess.DEVNULL, stderr=log or subprocess.DEVNULL)
    base = f"http://127.0.0.1:{port}"
    try:
        wait_healthy(base, timeout)
    except RuntimeError:
        proc.kill()
        raise
    return proc, base
