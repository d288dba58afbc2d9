"""The WebSocket protocol of ``/api/v1/ws``: binary frames out, JSON state out, JSON commands in.

Out: each frame as ``FRAME_HEADER`` + JPEG bytes; ``{"type": "state", ...}`` (the engine's snapshot) five
times a second; a reply to each command (``task``, ``stopped``, ``reset``, ``pong`` or ``error`` with an
HTTP status). In: ``heartbeat``, ``ack``, ``ping`` (answered by a ``pong`` with its ``id``), ``stop``
(anyone), and with the token (``?token=``) ``click``/``navigate``, ``vessel``, ``localize``, ``retract``
and ``reset``, under the same rules and codes as the REST routes. A controlling socket that goes quiet for
``heartbeat_timeout_s``, or closes, mid-task stops the tool. Any message the protocol cannot read (binary,
malformed, nested deeper than ``MAX_DEPTH``, a number too long to convert) gets an error and the socket
stays open; one over ``MAX_BODY`` closes it (1009). Past ``max_sockets`` a socket is accepted and closed at
once with 1013 (try again later).
"""

from __future__ import annotations

import asyncio
import collections
import json
import logging
import re
import secrets
import struct
import time
from typing import Any

from fastapi import WebSocket, WebSocketDisconnect
from pydantic import ValidationError

from server.deps import has_token
from server.engine import Conflict, Engine, Invalid
from server.limits import Clients
from server.live import Published
from server.schemas import MAX_BODY, TASK_REQUEST, ResetRequest, task_url
from server.settings import Settings

_log = logging.getLogger(__name__)

FRAME_HEADER = struct.Struct("<Qdd")  # frame id, simulator time [s], publish wall time [s]; then the JPEG
FRAME_WINDOW = 2  # frames in flight to a viewer that acknowledges them (two keep a remote one at full rate)
STATE_PERIOD_S = 0.2  # between state messages
WATCHDOG_PERIOD_S = 0.05  # between heartbeat checks
MAX_DEPTH = 8  # nesting of a message's arrays and objects (a vessel's waypoints are 3 deep)
MAX_QUICK = 1024  # characters of a message read on the event loop (an ack, a heartbeat, a stop)
QUICK_TYPES = ("ack", "heartbeat", "stop")
QUICK_QUOTED = tuple(f'"{q}"' for q in QUICK_TYPES)  # as they appear in a message's text
COMMAND_QUEUE = 4  # commands read and not yet handled; past it the socket is read no faster than it is served
STALL_S = 4 * WATCHDOG_PERIOD_S  # a watchdog check this late means the event loop itself was held
CONTROL_RESERVE = 2  # the last sockets under the cap, kept for clients with the token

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


class Unreadable(ValueError):
    """A message the protocol does not read; its text says why."""


_JSON_SYNTAX = re.compile(r'[\[\]{}"\\]')  # what nesting depends on: brackets, quotes, escapes


def nesting(text: str, limit: int) -> int:
    """How deep ``text``'s arrays and objects nest (brackets inside strings do not count), read up to
    ``limit`` + 1. Linear, and cheap for ordinary messages (few brackets)."""
    if text.count("[") + text.count("{") <= limit:
        return 0
    depth = deepest = 0
    in_str, escaped = False, -1  # inside a string; the index a backslash escapes
    for m in _JSON_SYNTAX.finditer(text):
        i, c = m.start(), m.group()
        if i == escaped:
            continue
        if in_str:
            if c == "\\":
                escaped = i + 1
            elif c == '"':
                in_str = False
        elif c == '"':
            in_str = True
        elif c in "[{":
            depth += 1
            deepest = max(deepest, depth)
            if deepest > limit:
                break
        elif c in "]}":
            depth -= 1
    return deepest


def parse(text: str) -> Any:
    """A message's JSON, bounded before ``json.loads`` can recurse without end (deep nesting raises
    RecursionError) or convert a number of thousands of digits (Python's int limit raises ValueError):
    either would otherwise end the socket's receiver, and the socket with it."""
    if nesting(text, MAX_DEPTH) > MAX_DEPTH:
        raise Unreadable(f"nested deeper than {MAX_DEPTH}")
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise Unreadable("malformed JSON") from e
    except (ValueError, RecursionError) as e:
        raise Unreadable("a number too long to read") from e


def quick_message(text: str) -> dict[str, Any] | None:
    """A well-formed short ``ack`` (``{"type": "ack", "frame_id": N}``), ``heartbeat`` or ``stop``: read on
    the event loop, never queued behind a command. None for any other message (a malformed ack included:
    the queue's handler answers it)."""
    if len(text) > MAX_QUICK or not any(q in text for q in QUICK_QUOTED):  # most: parsed once
        return None
    try:
        msg = parse(text)
    except Unreadable:
        return None
    if not isinstance(msg, dict) or msg.get("type") not in QUICK_TYPES:
        return None
    fid = msg.get("frame_id")
    if msg["type"] == "ack" and not (isinstance(fid, int) and not isinstance(fid, bool) and fid >= 1):
        return None
    return msg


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

    def handle(self, text: str, stops_seen: int | None = None) -> dict[str, Any] | None:
        """One client message → the reply to send (None for none). Blocking (a reset waits for the
        simulator thread): called off the event loop. ``stops_seen``: the engine's STOPs acknowledged when
        the message was received (a reset clears those, not a STOP that overtook it in the queue)."""
        engine = self.engine
        try:
            msg = parse(text)
        except Unreadable as e:
            return error(400, str(e))
        if not isinstance(msg, dict) or not isinstance(msg.get("type"), str):
            return error(400, "a message is a JSON object with a 'type'")
        kind = msg["type"]
        if kind == "heartbeat":
            return None
        if kind == "ping":  # a reply with no effect: is the socket alive and read, up to which message?
            pid = msg.get("id")
            ok = isinstance(pid, str) and len(pid) <= 64 or type(pid) is int and abs(pid) < 2**53
            return {"type": "pong", **({"id": pid} if ok else {})}
        if kind == "ack":  # a well-formed one never reaches here (quick_message)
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
                engine.control.claim(self.client_id)
                engine.reset(rr.eye_seed, rr.episode_seed, rr.distractor, received=stops_seen)
                return {"type": "reset", "episode": engine.state()["episode"]}
            req = TASK_REQUEST.validate_python(dict(msg, type=TASK_KINDS[kind]))
            engine.control.claim(self.client_id)
            task_id = engine.submit(req.type, req.model_dump(exclude={"type"}), owner=self.client_id)
        except ValidationError as e:
            return error(422, [{"loc": x["loc"], "msg": x["msg"]} for x in e.errors()])
        except Conflict as e:
            return error(409, str(e))
        except Invalid as e:
            return error(404, str(e))
        self.owns_task = task_id
        return {"type": "task", "id": task_id, "url": task_url(task_id)}


async def serve_socket(
    sock: WebSocket, engine: Engine, settings: Settings, origins: list[str], clients: Clients
) -> None:
    """Admit the socket (a page origin of ours, the right token if any, a free slot), then stream frames
    and state to it and answer its messages until it closes; a controller that leaves mid-task stops the
    tool. Viewers leave the last ``CONTROL_RESERVE`` slots free, so that they cannot lock the surgeon out."""
    origin = sock.headers.get("origin")
    if origin is not None and origin not in origins:
        await sock.close(code=1008, reason="origin not allowed")
        return
    token = sock.query_params.get("token")
    if token is not None and not has_token(token, settings):
        await sock.close(code=1008, reason="bad token")
        return
    controller = token is not None
    if not clients.sockets.take(reserve=0 if controller else CONTROL_RESERVE):
        await sock.accept()  # a close before accepting is an HTTP 403, and says nothing of why
        await sock.close(code=1013, reason=f"{clients.sockets.cap} sockets open: try again later")
        return
    try:
        await sock.accept()
        await _serve(sock, engine, settings, Session(engine, is_controller=controller))
    finally:
        clients.sockets.give()


async def _serve(sock: WebSocket, engine: Engine, settings: Settings, session: Session) -> None:
    """Every reply is awaited where it is made, so a client that does not read holds back its own
    messages (the socket's buffers are bounded) rather than queueing replies; frames are latest-wins."""
    slot = FrameSlot(asyncio.get_running_loop())
    if engine.latest is not None:
        slot.put(engine.latest)
    engine.stream.add_listener(slot.put)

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
        """Silence is counted while the loop listens: a check that wakes late (the event loop itself was
        held, on a busy machine) lets the receiver read what arrived meanwhile before the next one judges,
        at most one check in two."""
        last, skipped = time.monotonic(), False
        while True:
            await asyncio.sleep(WATCHDOG_PERIOD_S)
            now = time.monotonic()
            late, last = now - last > STALL_S, now
            if late and not skipped:
                skipped = True
                continue
            skipped = False
            quiet = now - session.last_heard > settings.heartbeat_timeout_s
            if session.owns_active_task() and quiet and not engine.stopped:
                engine.stop(
                    f"by the watchdog: the controlling socket was quiet for {settings.heartbeat_timeout_s} s"
                )
                await sock.send_text(json.dumps(error(408, "heartbeat lost: stopped")))

    async def receive() -> None:
        """Reads on while a command is handled, so that the heartbeat is heard however long that takes."""
        while True:
            msg = await sock.receive()
            if msg["type"] == "websocket.disconnect":
                raise WebSocketDisconnect(msg.get("code", 1000))
            session.last_heard = time.monotonic()
            engine.control.touch(session.client_id)
            text = msg.get("text")
            if len(text.encode() if text is not None else msg.get("bytes") or b"") > MAX_BODY:
                await sock.close(code=1009, reason=f"message over {MAX_BODY} bytes")
                raise WebSocketDisconnect(1009)
            if text is None:
                await sock.send_text(json.dumps(error(400, "text JSON messages only")))
                continue
            quick = quick_message(text)
            if quick is None:
                await commands.put((text, engine.stops_acknowledged))  # bounded: floods are read no faster
            elif quick["type"] == "ack":  # at frame rate and trivial: on the event loop, where the slot lives
                slot.ack(quick["frame_id"])
            elif quick["type"] == "stop":  # never behind a command in the queue
                engine.stop()
                await sock.send_text(json.dumps({"type": "stopped"}))

    async def run_commands() -> None:
        while True:
            text, stops_seen = await commands.get()
            try:  # a reset waits for the simulator thread: off the event loop, so other sockets stream on
                reply = await asyncio.to_thread(session.handle, text, stops_seen)
            except Exception:  # a fault of ours: said and logged, and the socket stays open
                _log.exception("a socket message failed")
                reply = error(500, "the message could not be handled")
            if reply is not None:
                await sock.send_text(json.dumps(reply))

    commands: asyncio.Queue[tuple[str, int]] = asyncio.Queue(COMMAND_QUEUE)  # (text, STOPs when received)
    tasks = [asyncio.create_task(c()) for c in (send_frames, send_state, watchdog, receive, run_commands)]
    try:
        await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    finally:
        for t in tasks:
            t.cancel()
        engine.stream.remove_listener(slot.put)
        engine.control.release(session.client_id)
        if session.owns_active_task():
            engine.stop("as the controlling socket closed")
