"""``retinav bench-soak``: a bounded soak on loopback. For ``--seconds``, at once: a controller issuing
random tasks (clicks, vessels, localize) with STOP/reset now and then (half the resets with the forceps
in view), viewers connecting and leaving, REST pollers. Reports tasks run and their outcomes, faults,
server memory (RSS) at the start and the end, control-loop jitter, and whether every task the controller
was given an id for has its record. JSON."""

from __future__ import annotations

import argparse
import asyncio
import json
import random
import time
from typing import Any

from server.launch import free_port, get_json, start_server


def _rss_mb(pid: int) -> float:
    for line in open(f"/proc/{pid}/status"):
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def _get(base: str, path: str) -> Any:
    return get_json(base + path)


async def _controller(
    ws_url: str, base: str, token: str, until: float, ids: list[str], rng: random.Random
) -> None:
    import websockets

    async with websockets.connect(f"{ws_url}?token={token}", max_size=None) as ws:
        frame = 0

        async def reader() -> None:
            nonlocal frame
            async for msg in ws:
                if isinstance(msg, bytes):
                    frame = int.from_bytes(msg[:8], "little")
                else:
                    d = json.loads(msg)
                    if d["type"] == "task":
                        ids.append(d["id"])

        rt = asyncio.create_task(reader())
        next_cmd = time.time() + 1.0
        while time.time() < until:
            await ws.send(json.dumps({"type": "heartbeat"}))
            if time.time() >= next_cmd and frame:
                r = rng.random()
                if r < 0.5:
                    msg = {
                        "type": "click",
                        "u": rng.uniform(80, 560),
                        "v": rng.uniform(60, 420),
                        "frame_id": frame,
                    }
                elif r < 0.7:
                    wp = [[rng.uniform(150, 490), rng.uniform(120, 360)] for _ in range(3)]
                    msg = {"type": "vessel", "waypoints": wp, "hover_mm": 0.2, "frame_id": frame}
                elif r < 0.85:
                    msg = {"type": "localize"}
                else:
                    msg = {"type": "stop"}
                await ws.send(json.dumps(msg))
                if msg["type"] == "stop" or _get(base, "/api/v1/state")["stopped"]:
                    await asyncio.sleep(0.3)
                    eye, forceps = rng.randrange(3000, 3050), rng.random() < 0.5  # half with the forceps
                    await ws.send(json.dumps({"type": "reset", "eye_seed": eye, "distractor": forceps}))
                next_cmd = time.time() + rng.uniform(0.5, 3.0)
            await asyncio.sleep(0.2)
        rt.cancel()


async def _viewers(ws_url: str, until: float, rng: random.Random, counts: dict[str, int]) -> None:
    import websockets

    async def one() -> None:
        async with websockets.connect(ws_url, max_size=None) as ws:
            end = time.time() + rng.uniform(0.5, 5.0)
            while time.time() < end:
                try:
                    await asyncio.wait_for(ws.recv(), timeout=1.0)
                    counts["frames"] += 1
                except TimeoutError:
                    pass
        counts["sessions"] += 1

    while time.time() < until:
        await asyncio.gather(*[one() for _ in range(rng.randint(1, 4))])


async def _pollers(base: str, until: float, counts: dict[str, int]) -> None:
    while time.time() < until:
        for path in ("/api/v1/state", "/api/v1/tasks?limit=5", "/api/v1/health"):
            await asyncio.to_thread(_get, base, path)
            counts["polls"] += 1
        await asyncio.sleep(0.1)


async def _memory(pid: int, until: float, samples: list[float]) -> None:
    while time.time() < until:
        samples.append(round(_rss_mb(pid), 1))
        await asyncio.sleep(15.0)


async def _soak(base: str, ws_url: str, token: str, seconds: float, seed: int, pid: int) -> dict[str, Any]:
    rng = random.Random(seed)
    until = time.time() + seconds
    ids: list[str] = []
    counts = {"frames": 0, "sessions": 0, "polls": 0}
    rss: list[float] = []
    await asyncio.gather(
        _controller(ws_url, base, token, until, ids, rng),
        _viewers(ws_url, until, rng, counts),
        _pollers(base, until, counts),
        _memory(pid, until, rss),
    )
    return {"ids": ids, "rss_every_15s": rss, **counts}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="retinav bench-soak", description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=180.0)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    port, token = free_port(), "soak"
    env = {"RETINAV_DB": f"/tmp/retinav-soak-{port}.db", "RETINAV_VISER_PORT": "0"}
    proc, base = start_server(port, ["--token", token, "--perception", "oracle"], env)
    ws_url = f"ws://127.0.0.1:{port}/api/v1/ws"
    try:
        rss0 = _rss_mb(proc.pid)
        res = asyncio.run(_soak(base, ws_url, token, a.seconds, a.seed, proc.pid))
        while _get(base, "/api/v1/state")["active_task"] is not None:
            time.sleep(0.2)
        rss1 = _rss_mb(proc.pid)
        records = {t["id"]: t for t in _get(base, "/api/v1/tasks?limit=500")}
        missing = [i for i in res["ids"] if i not in records]
        statuses: dict[str, int] = {}
        for i in res["ids"]:
            if i in records:
                statuses[records[i]["status"]] = statuses.get(records[i]["status"], 0) + 1
        faults = [
            records[i]["fault"] for i in res["ids"] if i in records and records[i]["status"] == "failed"
        ]
        out = {
            "seconds": a.seconds,
            "tasks_run": len(res["ids"]),
            "statuses": statuses,
            "faults": faults,
            "records_missing": len(missing),
            "rss_mb": {"start": rss0, "end": rss1, "every_15s": res["rss_every_15s"]},
            "control_loop": _get(base, "/api/v1/metrics")["control_loop"],
            "viewer_sessions": res["sessions"],
            "viewer_frames": res["frames"],
            "rest_polls": res["polls"],
            "server_alive": proc.poll() is None,
        }
        print(json.dumps(out, indent=1))
    finally:
        proc.terminate()
        proc.wait(20)
    return 0
