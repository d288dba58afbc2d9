"""The WebSocket protocol of ``/api/v1/ws``: binary frames out, JSON state out, JSON commands in.

Out: each frame as ``FRAME_HEADER`` + JPEG bytes; ``{"type": "state", ...}`` (the engine's snapshot) five
times a second; a reply to each command (``task``, ``stopped``, ``reset`` or ``error`` with an HTTP status).
In: ``heartbeat``, ``ack``, ``stop`` (anyone), and with the token (``?token=``) ``click``/``navigate``,
``vessel``, ``localize``, ``retract`` and ``reset``, under the same rules and codes as the REST routes. A
controlling socket that goes quiet for ``heartbeat_timeout_s``, or closes, mid-task stops the tool.
"""

from __future__ import annotations

import asyncio
import collections
import json
import secrets
import struct
import time
from typing import Any

from fastapi import WebSocket, WebSocketDisconnect
from pydantic import ValidationError

from server.engine import Conflict, Engine, Invalid, Published
from server.schemas import MAX_BODY, TASK_REQUEST, ResetRequest, task_url
from server.settings import Settings

FRAME_HEADER = struct.Struct("<Qdd")  # frame id, simulator time [s], publish wall time [s]; then the JPEG
FRAME_WINDOW = 2  # frames in flight to a viewer that acknowledges them (two keep a remote one at full rate)
STATE_PERIOD_S = 0.2  # between state messages
WATCHDOG_PERIOD_S = 0.05  # between heartbeat checks

# message type → task kind ("click" is the page's name for a navigation goal)
TASK_KINDS = {
    "click": "navigate",
    "navigate": "navigate",
    "vessel": "vessel",
    "localize": "localize",
    "retract": "retract",
}


class FrameSlot:
    """One slot per viewer: the engine thread overwrites it, the sender takes what is there (latest wins).

    A viewer that acknowledges the frames it has shown (``{"type": "ack", "frame_id"}``, as the page does)
    is sent at most ``FRAME_WINDOW`` it has not acknowledged. Latest-wins alone does not bound the lag: the
    socket's buffers take dozens of frames, and a browser whose page stalls for a few seconds (a busy
    machine) then works through them in order, so that a click lands on a frame seconds old and is refused
    as stale. Acknowledged, it resumes on the newest frame. Clients that never acknowledge get every frame."""

    def __init__(self, loop: asyncio.AbstractEventLoop) -> None:
        self.loop = loop
        self.frame: Published | None = None
        self.event = asyncio.Event()
        self.acks = False  # the viewer acknowledges frames
        self.unacked: collections.deque[int] = collections.deque()  # ids sent and not yet acknowledged

    def put(self, pub: Published) -> None:  # engine thread
        self.frame = pub
        self.loop.call_soon_threadsafe(self.event.set)

    def ack(self, frame_id: int) -> None:  # event loop
        self.acks = True
        while self.unacked and self.unacked[0] <= frame_id:
            self.unacked.popleft()
        self.event.set()

    def may_send(self) -> bool:
        return not self.acks or len(self.unacked) < FRAME_WINDOW


def error(status: int, detail: Any) -> dict[str, Any]:
    return {"type": "error", "status": status, "detail": detail}


def frame_ack(text: str) -> int | None:
    """The frame id that a well-formed ``{"type": "ack", "frame_id": N}`` acknowledges; None for others."""
    if '"ack"' not in text:  # most messages are not acks: skip parsing them twice
        return None
    try:
        msg = json.loads(text)
    except json.JSONDecodeError:
        return None
    fid = msg.get("frame_id") if isinstance(msg, dict) and msg.get("type") == "ack" else None
    return fid if isinstance(fid, int) and not isinstance(fid, bool) and fid >= 1 else None


class Session:
    """One socket's side of the protocol: who it is, whether it may control, which task it started."""

    def __init__(self, engine: Engine, is_controller: bool) -> None:
        self.engine = engine
        self.is_controller = is_controller
        self.client_id = "ws:" + secrets.token_hex(6)
        self.owns_task: str | None = None  # the task this socket started, stopped if it goes quiet
        self.last_heard = time.monotonic()

    def owns_active_task(self) -> bool:
        active = self.engine.state().get("active_task")
        return self.owns_task is not None and active is not None and active["id"] == self.owns_task

    def handle(self, text: str) -> dict[str, Any] | None:
        """One client message → the reply to send (None for none). Blocking (a reset waits for the
        simulator thread): called off the event loop."""
        engine = self.engine
        try:
            msg = json.loads(text)
        except json.JSONDecodeError:
            return error(400, "malformed JSON")
        if not isinstance(msg, dict) or not isinstance(msg.get("type"), str):
            return error(400, "a message is a JSON object with a 'type'")
        kind = msg["type"]
        if kind == "heartbeat":
            return None
        if kind == "ack":  # a well-formed one never reaches here (frame_ack)
            return error(422, "an ack names the frame_id it acknowledges (a positive integer)")
        if kind == "stop":
            engine.stop()
            return {"type": "stopped"}
        if kind != "reset" and kind not in TASK_KINDS:
            return error(400, f"unknown message type {kind!r}")
        if not self.is_controller:
            return error(401, "control needs the token (connect with ?token=...)")
        try:
            if kind == "reset":
                rr = ResetRequest.model_validate({k: v for k, v in msg.items() if k != "type"})
                engine.claim(self.client_id)
                engine.reset(rr.eye_seed, rr.episode_seed, rr.distractor)
                return {"type": "reset", "episode": engine.state()["episode"]}
            req = TASK_REQUEST.validate_python(dict(msg, type=TASK_KINDS[kind]))
            engine.claim(self.client_id)
            task_id = engine.submit(req.type, req.model_dump(exclude={"type"}))
        except ValidationError as e:
            return error(422, [{"loc": x["loc"], "msg": x["msg"]} for x in e.errors()])
        except Conflict as e:
            return error(409, str(e))
        except Invalid as e:
            return error(404, str(e))
        self.owns_task = task_id
        return {"type": "task", "id": task_id, "url": task_url(task_id)}


async def serve_socket(sock: WebSocket, engine: Engine, settings: Settings, origins: list[str]) -> None:
    """Admit the socket (a page origin of ours, the right token if any), then stream frames and state to it
    and answer its messages until it closes; a controller that leaves mid-task stops the tool."""
    origin = sock.headers.get("origin")
    if origin is not None and origin not in origins:
        await sock.close(code=1008, reason="origin not allowed")
        return
    token = sock.query_params.get("token")
    if token is not None and not secrets.compare_digest(token, settings.token):
        await sock.close(code=1008, reason="bad token")
        return
    await sock.accept()
    session = Session(engine, is_controller=token is not None)
    slot = FrameSlot(asyncio.get_running_loop())
    if engine.latest is not None:
        slot.put(engine.latest)
    engine.add_listener(slot.put)

    async def send_frames() -> None:
        last = 0
        while True:
            await slot.event.wait()
            slot.event.clear()
            pub = slot.frame
            if pub is None or pub.frame_id <= last or not slot.may_send():
                continue  # nothing new, or the viewer has not caught up: its ack wakes this again
            last = pub.frame_id
            if slot.acks:
                slot.unacked.append(pub.frame_id)
            await sock.send_bytes(FRAME_HEADER.pack(pub.frame_id, pub.time, pub.wall) + pub.jpeg)

    async def send_state() -> None:
        while True:
            await sock.send_text(json.dumps({"type": "state", **engine.state()}))
            await asyncio.sleep(STATE_PERIOD_S)

    async def watchdog() -> None:
        while True:
            await asyncio.sleep(WATCHDOG_PERIOD_S)
            quiet = time.monotonic() - session.last_heard > settings.heartbeat_timeout_s
            if session.owns_active_task() and quiet and not engine.stopped:
                engine.stop()  # the controlling client went quiet mid-task: stop the tool
                await sock.send_text(json.dumps(error(408, "heartbeat lost: stopped")))

    async def receive() -> None:
        while True:
            msg = await sock.receive()
            if msg["type"] == "websocket.disconnect":
                raise WebSocketDisconnect(msg.get("code", 1000))
            session.last_heard = time.monotonic()
            engine.touch(session.client_id)
            text = msg.get("text")
            if text is None:
                await sock.close(code=1003, reason="text JSON messages only")
                raise WebSocketDisconnect(1003)
            if len(text) > MAX_BODY:
                await sock.close(code=1009, reason=f"message over {MAX_BODY} bytes")
                raise WebSocketDisconnect(1009)
            ack = frame_ack(text)
            if ack is not None:  # at frame rate and trivial: on the event loop, where the slot lives
                slot.ack(ack)
                continue
            # a reset waits for the simulator thread: off the event loop, so other sockets keep streaming
            reply = await asyncio.to_thread(session.handle, text)
            if reply is not None:
                await sock.send_text(json.dumps(reply))

    tasks = [asyncio.create_task(c()) for c in (send_frames, send_state, watchdog, receive)]
    try:
        await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    finally:
        for t in tasks:
            t.cancel()
        engine.remove_listener(slot.put)
        engine.release(session.client_id)
        if session.owns_active_task():
            engine.stop()  # the controlling socket closed mid-task
