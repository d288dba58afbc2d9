"""``retinav bench-stream``: 1, 4 and 16 WebSocket viewers on loopback while tasks run; frames per
second per viewer and frame latency (publish → receipt, p50/p95). Starts its own ``retinav serve``.
``fps_while_running`` counts the frames over the spans the state messages showed a task running. With
``--perception net`` the goals are clicked near the tip, where the network is sure enough to fly. Latency
is the receipt time minus the publish wall time the frame header carries (one clock on loopback).
Each round also reports where the server's simulator thread spent the round's task time (``budget``:
render, publish, perception, planning, the 3-D view, waiting for the real-time pace, the control loop
itself; ``server.budget``), and the run starts with the render-only bound: frames rendered and
JPEG-encoded back to back in this process before the server starts. Prints JSON."""

from __future__ import annotations

import argparse
import asyncio
import json
import struct
import time
import urllib.error
from typing import Any

import numpy as np

from benchmarks.table1.targets import near_target
from planning.lie import Array
from server.budget import breakdown
from server.launch import free_port, get_json, post_json, start_server
from sim.config import CameraConfig

TARGETS = [(150.0, 130.0), (490.0, 350.0)]  # far apart: each flight lasts a second or two
FRAME_SIZE = (CameraConfig().width, CameraConfig().height)
HEADER = struct.Struct("<Qdd")  # frame id, sim time, publish wall time (same clock on loopback)


async def _viewer(url: str, seconds: float) -> dict[str, Any]:
    """Frames and their latencies over the window, and the intervals the state messages (5 a second)
    showed a task running: the bar's condition is a task running, so the rate over those is reported too."""
    import websockets

    lat, arrivals, states = [], [], []
    async with websockets.connect(url, max_size=None) as ws:
        t0 = time.time()
        while time.time() - t0 < seconds:
            try:
                msg = await asyncio.wait_for(ws.recv(), timeout=max(0.01, seconds - (time.time() - t0)))
            except TimeoutError:
                break
            now = time.time()
            if isinstance(msg, bytes):
                _, _, wall = HEADER.unpack(msg[:24])
                arrivals.append(now)
                lat.append(now - wall)
            else:
                m = json.loads(msg)
                if m.get("type") == "state":
                    states.append((now, m["active_task"] is not None))
        t1 = time.time()
    return {
        "frames": len(arrivals),
        "fps": len(arrivals) / seconds,
        "latency_ms": [1e3 * x for x in lat],
        **running_rate(np.array(arrivals), states, t1),
    }


def running_rate(arrivals: Array, states: list[tuple[float, bool]], end: float) -> dict[str, float]:
    """Frames per second over the time a task ran: each state message (time, running) holds until the
    next one (or ``end``); the frames that arrived in the running spans over their total length."""
    span, n = 0.0, 0
    for (t, running), t_next in zip(states, [s[0] for s in states[1:]] + [end], strict=True):
        if running:
            span += t_next - t
            n += int(np.count_nonzero((arrivals >= t) & (arrivals < t_next)))
    return {"running_s": span, "running_frames": n}


def next_target(
    k: int, tool: dict[str, Any] | None, near: bool, size: tuple[int, int]
) -> tuple[float, float]:
    """The k-th goal pixel: far (``TARGETS`` in turn, each flight a second or two) or, for a network, near
    the tip (``benchmarks.table1.targets.near_target``, as the benchmark's near task clicks). The network
    is too unsure of far goals to fly to them (issue #5), and the bar is about a task running."""
    if not near or tool is None or tool.get("tip_uv") is None:
        return TARGETS[k % len(TARGETS)]
    return near_target(k, tool["tip_uv"], tool["port_uv"], size)


async def _keep_busy(base: str, token: str, until: float, near: bool, log: list[dict[str, Any]]) -> None:
    """Keep a task running for the whole window: navigate to the next target whenever none runs. For a
    network each flight starts afresh (a reset: the tip back at its start height), since from a landing
    it is too unsure of the next goal to fly."""
    k = 0
    while time.time() < until:
        state = get_json(base + "/api/v1/state")
        if state["active_task"] is None:
            if near and k > 0:
                state = await asyncio.to_thread(post_json, base + "/api/v1/reset", {}, token)
            u, v = next_target(k, state["tool"], near, FRAME_SIZE)
            k += 1
            try:
                task = await asyncio.to_thread(
                    post_json,
                    base + "/api/v1/tasks",
                    {"type": "navigate", "u": u, "v": v, "frame_id": state["frame_id"]},
                    token,
                )
            except urllib.error.HTTPError as e:
                if e.code != 409:  # 409: the last task was still finishing; try again next tick
                    raise
            else:
                log.append(task)
        await asyncio.sleep(0.05)


async def _round(
    base: str, ws_url: str, token: str, viewers: int, seconds: float, near: bool
) -> dict[str, Any]:
    log: list[dict[str, Any]] = []
    until = time.time() + seconds + 0.5
    before = get_json(base + "/api/v1/metrics")["budget"]
    busy = asyncio.create_task(_keep_busy(base, token, until, near, log))
    await asyncio.sleep(0.3)
    res = await asyncio.gather(*[_viewer(ws_url, seconds) for _ in range(viewers)])
    await busy
    views = [get_json(base + f"/api/v1/tasks/{t['id']}") for t in log]
    statuses = [v["status"] for v in views]
    post_json(base + "/api/v1/stop", {})
    while get_json(base + "/api/v1/state")["active_task"] is not None:
        await asyncio.sleep(0.1)
    post_json(base + "/api/v1/reset", {}, token)
    m = get_json(base + "/api/v1/metrics")
    render = m["control_loop"].get("render_p50_ms")
    budget = breakdown(before, m["budget"])
    fps = [r["fps"] for r in res]
    running = [r["running_frames"] / r["running_s"] for r in res if r["running_s"] > 0]
    lat = np.concatenate([r["latency_ms"] for r in res]) if res else np.zeros(0)
    return {
        "viewers": viewers,
        "fps_per_viewer": {"median": float(np.median(fps)), "min": float(np.min(fps))},
        "latency_ms": {"p50": float(np.percentile(lat, 50)), "p95": float(np.percentile(lat, 95))},
        # the bar's condition: the frame rate while a task was running, and for how long one ran
        "fps_while_running": {"median": float(np.median(running)), "min": float(np.min(running))}
        if running
        else None,  # no task ran
        "running_s": float(np.median([r["running_s"] for r in res])),
        "tasks_during": statuses,
        "failures": sorted({v["reason"] for v in views if v["status"] == "failed"}),
        # the same run's render time: the frame rate cannot exceed 1000 / render_ms on one sim thread
        "render_p50_ms": render,
        "render_bound_fps": None if not render else 1e3 / render,
        "render": m["render"],
        "budget": budget,
    }


def render_only(net: bool, seconds: float = 5.0) -> dict[str, Any]:
    """Frames a second when nothing else runs (before the server starts): the server's render (the
    shipped checkpoint's with ``net``) and its JPEG encoding back to back, the tool moving between
    frames."""
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")
    import cv2

    from sim.config import RenderConfig, SimConfig
    from sim.simulator import EyeSim

    render = RenderConfig()
    if net:
        from models.checkpoint import checkpoint_render, load_goalnet

        render = checkpoint_render(load_goalnet()[1])
    sim = EyeSim(SimConfig(render=render), eye_seed=3000)
    try:
        p0, R = sim.state.p.copy(), sim.state.R.copy()
        sim.render()  # the first frame pays one-off costs
        times: list[float] = []
        t_end = time.perf_counter() + seconds
        while time.perf_counter() < t_end:
            sim.set_tool_pose(p0 + [0.05 * (len(times) % 10), 0.0, 0.0], R)
            t0 = time.perf_counter()
            img = sim.render()
            cv2.imencode(".jpg", cv2.cvtColor(img, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 80])
            times.append(time.perf_counter() - t0)
    finally:
        sim.close()
    ms = 1e3 * float(np.median(times))
    return {"render_only": {"frame_ms": ms, "fps": 1e3 / ms, "frames": len(times)}}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="retinav bench-stream", description=__doc__.split("\n")[0])
    ap.add_argument("--viewers", default="1,4,16")
    ap.add_argument("--seconds", type=float, default=6.0)
    ap.add_argument("--perception", default="oracle", choices=["oracle", "net"])
    a = ap.parse_args(argv)
    port = free_port()
    token = "bench"
    env = {"RETINAV_DB": f"/tmp/retinav-bench-{port}.db", "RETINAV_VISER_PORT": "0"}
    print(json.dumps(render_only(a.perception == "net")), flush=True)
    proc, base = start_server(port, ["--token", token, "--perception", a.perception], env)
    try:
        ws_url = f"ws://127.0.0.1:{port}/api/v1/ws"
        for n in [int(x) for x in a.viewers.split(",")]:
            out = asyncio.run(_round(base, ws_url, token, n, a.seconds, a.perception == "net"))
            print(json.dumps(out), flush=True)
    finally:
        proc.terminate()
        proc.wait(20)
    return 0
