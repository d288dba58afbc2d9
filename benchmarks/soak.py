"""``retinav bench-soak``: a soak on loopback. For ``--seconds``, at once: ``--viewers`` sockets watching
throughout, a controller flying random tasks (clicks, vessels, localize) with STOPs and resets (half the
resets with the forceps in view), clients that connect and vanish (sockets and MJPEG streams dropped without
a goodbye), and REST pollers. Reports server memory (RSS) and the control loop's p95 over time (its first
third against its last), tasks and their outcomes, whether every task the controller was given an id for
has a complete record, and whether every acknowledged STOP latched. JSON. The defaults run in seconds;
``--seconds 1800`` is the 30-minute soak."""

from __future__ import annotations

import argparse
import asyncio
import json
import random
import statistics
import time
from dataclasses import dataclass, field
from typing import Any

from server.launch import free_port, get_json, start_server

ENDED = ("done", "refused", "failed", "stopped")  # a task's status once it is over


@dataclass
class Tally:
    """What the clients saw, filled in as they run."""

    ids: list[str] = field(default_factory=list)  # tasks the controller was given an id for
    stops_acked: int = 0  # STOPs the server acknowledged
    stops_unlatched: list[float] = field(default_factory=list)  # when an acknowledged STOP did not latch
    frames: int = 0  # frames the viewers received
    churned: int = 0  # clients that connected and vanished
    refused: int = 0  # connections turned away at a cap (1013 / 503)
    polls: int = 0
    rss: list[tuple[float, float]] = field(default_factory=list)  # (s since start, MB)
    p95: list[tuple[float, float]] = field(default_factory=list)  # (s, control-loop p95 ms)


def _rss_mb(pid: int) -> float:
    for line in open(f"/proc/{pid}/status"):
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def _get(base: str, path: str) -> Any:
    return get_json(base + path)


def thirds(samples: list[tuple[float, float]], seconds: float) -> dict[str, float | None]:
    """The median of the samples in the first and in the last third of the run: drift shows as a gap."""

    def median(lo: float, hi: float) -> float | None:
        xs = [v for t, v in samples if lo <= t < hi]
        return round(statistics.median(xs), 2) if xs else None

    return {"first_third": median(0, seconds / 3), "last_third": median(2 * seconds / 3, float("inf"))}


async def _controller(
    ws_url: str, base: str, token: str, until: float, tally: Tally, rng: random.Random
) -> None:
    import websockets

    async with websockets.connect(f"{ws_url}?token={token}", max_size=None) as ws:
        frame = 0
        stopped = asyncio.Event()

        async def reader() -> None:
            nonlocal frame
            async for msg in ws:
                if isinstance(msg, bytes):
                    frame = int.from_bytes(msg[:8], "little")
                    continue
                d = json.loads(msg)
                if d["type"] == "task":
                    tally.ids.append(d["id"])
                elif d["type"] == "stopped":
                    stopped.set()

        async def stop() -> None:
            """STOP, and check that it latched before anything resets it."""
            stopped.clear()
            await ws.send(json.dumps({"type": "stop"}))
            await asyncio.wait_for(stopped.wait(), 10.0)
            tally.stops_acked += 1
            if not (await asyncio.to_thread(_get, base, "/api/v1/state"))["stopped"]:
                tally.stops_unlatched.append(time.time())

        rt = asyncio.create_task(reader())
        next_cmd = time.time() + 1.0
        while time.time() < until:
            await ws.send(json.dumps({"type": "heartbeat"}))
            if time.time() >= next_cmd and frame:
                r = rng.random()
                if r < 0.5:
                    u, v = rng.uniform(80, 560), rng.uniform(60, 420)
                    await ws.send(json.dumps({"type": "click", "u": u, "v": v, "frame_id": frame}))
                elif r < 0.7:
                    wp = [[rng.uniform(150, 490), rng.uniform(120, 360)] for _ in range(3)]
                    await ws.send(
                        json.dumps({"type": "vessel", "waypoints": wp, "hover_mm": 0.2, "frame_id": frame})
                    )
                elif r < 0.85:
                    await ws.send(json.dumps({"type": "localize"}))
                else:
                    await stop()
                if (await asyncio.to_thread(_get, base, "/api/v1/state"))["stopped"]:
                    await asyncio.sleep(0.3)
                    eye, forceps = rng.randrange(3000, 3050), rng.random() < 0.5  # half with the forceps
                    await ws.send(json.dumps({"type": "reset", "eye_seed": eye, "distractor": forceps}))
                next_cmd = time.time() + rng.uniform(0.5, 3.0)
            await asyncio.sleep(0.2)
        rt.cancel()


async def _viewer(ws_url: str, until: float, tally: Tally) -> None:
    """A page watching throughout, acknowledging each frame as the page does."""
    import websockets

    async with websockets.connect(ws_url, max_size=None) as ws:
        while time.time() < until:
            try:
                msg = await asyncio.wait_for(ws.recv(), timeout=1.0)
            except TimeoutError:
                continue
            if isinstance(msg, bytes):
                tally.frames += 1
                await ws.send(json.dumps({"type": "ack", "frame_id": int.from_bytes(msg[:8], "little")}))


async def _vanishing(ws_url: str, base: str, until: float, rng: random.Random, tally: Tally) -> None:
    """Clients that connect, take a little, and drop their connection without closing it."""
    import websockets

    host, port = base.removeprefix("http://").split(":")
    while time.time() < until:
        try:
            if rng.random() < 0.7:
                ws = await websockets.connect(ws_url, max_size=None)
                try:
                    await asyncio.wait_for(ws.recv(), 5.0)
                except websockets.ConnectionClosed:
                    tally.refused += 1
                ws.transport.abort()  # gone, with no close frame
            else:
                reader, writer = await asyncio.open_connection(host, int(port))
                writer.write(f"GET /api/v1/stream.mjpg HTTP/1.1\r\nHost: {host}\r\n\r\n".encode())
                head = await asyncio.wait_for(reader.read(4096), 5.0)
                tally.refused += head.startswith(b"HTTP/1.1 503")
                writer.transport.abort()
            tally.churned += 1
        except (OSError, TimeoutError):
            pass
        await asyncio.sleep(rng.uniform(0.05, 0.5))


async def _pollers(base: str, until: float, tally: Tally) -> None:
    while time.time() < until:
        for path in ("/api/v1/state", "/api/v1/tasks?limit=5", "/api/v1/health"):
            await asyncio.to_thread(_get, base, path)
            tally.polls += 1
        await asyncio.sleep(0.1)


async def _monitor(base: str, pid: int, t0: float, until: float, every: float, tally: Tally) -> None:
    while time.time() < until:
        t = round(time.time() - t0, 1)
        tally.rss.append((t, round(_rss_mb(pid), 1)))
        loop = (await asyncio.to_thread(_get, base, "/api/v1/metrics"))["control_loop"]
        if loop.get("p95_ms") is not None:
            tally.p95.append((t, round(loop["p95_ms"], 2)))
        await asyncio.sleep(every)


async def _soak(
    base: str, ws_url: str, token: str, seconds: float, viewers: int, seed: int, pid: int
) -> Tally:
    rng = random.Random(seed)
    t0 = time.time()
    until = t0 + seconds
    tally = Tally()
    every = max(1.0, seconds / 60)  # about 60 samples a run
    await asyncio.gather(
        _monitor(base, pid, t0, until, every, tally),
        _controller(ws_url, base, token, until, tally, random.Random(rng.random())),
        *(_viewer(ws_url, until, tally) for _ in range(viewers)),
        _vanishing(ws_url, base, until, random.Random(rng.random()), tally),
        _pollers(base, until, tally),
    )
    return tally


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="retinav bench-soak", description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="how long (1800: the 30-minute soak)")
    ap.add_argument("--viewers", type=int, default=16, help="sockets watching throughout")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    port, token = free_port(), "soak"
    env = {"RETINAV_DB": f"/tmp/retinav-soak-{port}.db", "RETINAV_VISER_PORT": "0"}
    proc, base = start_server(port, ["--token", token, "--perception", "oracle"], env)
    ws_url = f"ws://127.0.0.1:{port}/api/v1/ws"
    try:
        rss0 = _rss_mb(proc.pid)
        tally = asyncio.run(_soak(base, ws_url, token, a.seconds, a.viewers, a.seed, proc.pid))
        t_end = time.time()
        while _get(base, "/api/v1/state")["active_task"] is not None and time.time() - t_end < 60:
            time.sleep(0.2)
        rss1 = _rss_mb(proc.pid)
        records: dict[str, Any] = {}
        for i in tally.ids:
            try:
                records[i] = _get(base, f"/api/v1/tasks/{i}")
            except OSError:  # 404: no record
                pass
        statuses: dict[str, int] = {}
        for r in records.values():
            statuses[r["status"]] = statuses.get(r["status"], 0) + 1
        incomplete = [i for i, r in records.items() if r["status"] not in ENDED or r["record"] is None]
        out = {
            "seconds": a.seconds,
            "viewers": a.viewers,
            "tasks_run": len(tally.ids),
            "statuses": statuses,
            "faults": [r["fault"] for r in records.values() if r["status"] == "failed"],
            # slow perception or planning calls in flight, each braking the tool (the task went on)
            "brakes": sum(len((r["record"] or {}).get("holds") or []) for r in records.values()),
            "records_missing": len(tally.ids) - len(records),  # must be 0
            "records_incomplete": len(incomplete),  # must be 0: every task ended and has its record
            "stops_acked": tally.stops_acked,
            "stops_unlatched": len(tally.stops_unlatched),  # must be 0: every acknowledged STOP latched
            "rss_mb": {"start": rss0, "end": rss1, "over_time": tally.rss},
            "control_loop_p95_ms": {**thirds(tally.p95, a.seconds), "over_time": tally.p95},
            "control_loop": _get(base, "/api/v1/metrics")["control_loop"],
            "viewer_frames": tally.frames,
            "vanished_clients": tally.churned,
            "refused_at_a_cap": tally.refused,
            "rest_polls": tally.polls,
            "server_alive": proc.poll() is None,
        }
        print(json.dumps(out, indent=1))
    finally:
        proc.terminate()
        proc.wait(20)
    return 0
