"""``retinav bench-stream``: 1, 4 and 16 WebSocket viewers on loopback while tasks run; frames per
second per viewer and frame latency (publish → receipt, p50/p95). Starts its own ``retinav serve``.
The bar (issue #6): one viewer ≥ 15 fps and p95 ≤ 150 ms while a task runs. Latency is the receipt time
minus the publish wall time the frame header carries (one clock on loopback). Prints JSON."""

from __future__ import annotations

import argparse
import asyncio
import json
import struct
import time
import urllib.error
from typing import Any

import numpy as np

from server.launch import free_port, get_json, post_json, start_server

TARGETS = [(150.0, 130.0), (490.0, 350.0)]  # far apart: each flight lasts a second or two
HEADER = struct.Struct("<Qdd")  # frame id, sim time, publish wall time (same clock on loopback)


async def _viewer(url: str, seconds: float) -> dict[str, Any]:
    import websockets

    lat, n = [], 0
    async with websockets.connect(url, max_size=None) as ws:
        t0 = time.time()
        while time.time() - t0 < seconds:
            try:
                msg = await asyncio.wait_for(ws.recv(), timeout=max(0.01, seconds - (time.time() - t0)))
            except TimeoutError:
                break
            if isinstance(msg, bytes):
                _, _, wall = HEADER.unpack(msg[:24])
                n += 1
                lat.append(time.time() - wall)
    return {"frames": n, "fps": n / seconds, "latency_ms": [1e3 * x for x in lat]}


async def _keep_busy(base: str, token: str, until: float, log: list[dict[str, Any]]) -> None:
    """Keep a task running for the whole window: navigate back and forth between two far pixels."""
    k = 0
    while time.time() < until:
        if get_json(base + "/api/v1/state")["active_task"] is None:
            fid = get_json(base + "/api/v1/state")["frame_id"]
            u, v = TARGETS[k % len(TARGETS)]
            k += 1
            try:
                task = await asyncio.to_thread(
                    post_json,
                    base + "/api/v1/tasks",
                    {"type": "navigate", "u": u, "v": v, "frame_id": fid},
                    token,
                )
            except urllib.error.HTTPError as e:
                if e.code != 409:  # 409: the last task was still finishing; try again next tick
                    raise
            else:
                log.append(task)
        await asyncio.sleep(0.05)


async def _round(base: str, ws_url: str, token: str, viewers: int, seconds: float) -> dict[str, Any]:
    log: list[dict[str, Any]] = []
    until = time.time() + seconds + 0.5
    busy = asyncio.create_task(_keep_busy(base, token, until, log))
    await asyncio.sleep(0.3)
    res = await asyncio.gather(*[_viewer(ws_url, seconds) for _ in range(viewers)])
    await busy
    statuses = [get_json(base + f"/api/v1/tasks/{t['id']}")["status"] for t in log]
    post_json(base + "/api/v1/stop", {})
    while get_json(base + "/api/v1/state")["active_task"] is not None:
        await asyncio.sleep(0.1)
    post_json(base + "/api/v1/reset", {}, token)
    m = get_json(base + "/api/v1/metrics")
    render = m["control_loop"].get("render_p50_ms")
    fps = [r["fps"] for r in res]
    lat = np.concatenate([r["latency_ms"] for r in res]) if res else np.zeros(0)
    return {
        "viewers": viewers,
        "fps_per_viewer": {"median": float(np.median(fps)), "min": float(np.min(fps))},
        "latency_ms": {"p50": float(np.percentile(lat, 50)), "p95": float(np.percentile(lat, 95))},
        "tasks_during": statuses,
        # the same run's render time: the frame rate cannot exceed 1000 / render_ms on one sim thread
        "render_p50_ms": render,
        "render_bound_fps": None if not render else 1e3 / render,
        "render": m["render"],
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="retinav bench-stream", description=__doc__.split("\n")[0])
    ap.add_argument("--viewers", default="1,4,16")
    ap.add_argument("--seconds", type=float, default=6.0)
    ap.add_argument("--perception", default="oracle", choices=["oracle", "net"])
    a = ap.parse_args(argv)
    port = free_port()
    token = "bench"
    env = {"RETINAV_DB": f"/tmp/retinav-bench-{port}.db", "RETINAV_VISER_PORT": "0"}
    proc, base = start_server(port, ["--token", token, "--perception", a.perception], env)
    try:
        ws_url = f"ws://127.0.0.1:{port}/api/v1/ws"
        for n in [int(x) for x in a.viewers.split(",")]:
            out = asyncio.run(_round(base, ws_url, token, n, a.seconds))
            print(json.dumps(out), flush=True)
    finally:
        proc.terminate()
        proc.wait(20)
    return 0
