"""The HTTP face of the engine: REST and WebSocket under /api/v1, the page at /. Routes stay thin: parse,
authorize, hand to the engine, map its exceptions to status codes."""

from __future__ import annotations

import asyncio
import collections
import dataclasses
import json
import secrets
import struct
import time
from collections.abc import AsyncIterator, Awaitable, Callable
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Annotated, Any, Literal

from fastapi import Depends, FastAPI, Header, HTTPException, Request, Response, WebSocket, WebSocketDisconnect
from fastapi.exceptions import RequestValidationError
from fastapi.middleware.cors import CORSMiddleware
from fastapi.responses import FileResponse, JSONResponse, StreamingResponse
from fastapi.routing import APIRoute
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from fastapi.staticfiles import StaticFiles
from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, TypeAdapter, ValidationError

from autonomy.tasks import TaskConfig
from server.engine import Conflict, Engine, Invalid, Published
from server.settings import Settings
from sim.config import CameraConfig

WEB = Path(__file__).resolve().parent.parent / "web"
WIDTH, HEIGHT = CameraConfig().width, CameraConfig().height
FRAME_HEADER = struct.Struct("<Qdd")  # frame id, simulator time [s], publish wall time [s]; then the JPEG
MAX_WAYPOINTS = 32
FRAME_WINDOW = 2  # frames in flight to a viewer that acknowledges them (two keep a remote one at full rate)
MAX_BODY = 64 * 1024
MAX_RETRACT_MM = TaskConfig().guards.max_retract_mm
BEARER = HTTPBearer(auto_error=False)

# Strict scalars: "1" is not a number and true is not 1; JSON's NaN/Infinity are refused.
U = Annotated[float, Field(ge=0, lt=WIDTH, allow_inf_nan=False, strict=True)]  # pixel column
V = Annotated[float, Field(ge=0, lt=HEIGHT, allow_inf_nan=False, strict=True)]  # pixel row


def _no_text_or_bool(v: Any) -> Any:
    """JSON integers may be written 7 or 7.0; "7" and true are not integers."""
    if isinstance(v, (str, bool)):
        raise ValueError("must be a JSON integer")
    return v


FrameId = Annotated[int, Field(ge=1), BeforeValidator(_no_text_or_bool)]
Seed = Annotated[int, Field(ge=0, le=2**31 - 1), BeforeValidator(_no_text_or_bool)]


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class NavigateTask(Strict):
    type: Literal["navigate"]
    u: U
    v: V
    frame_id: FrameId


class LocalizeTask(Strict):
    type: Literal["localize"]


class VesselTask(Strict):
    type: Literal["vessel"]
    waypoints: list[tuple[U, V]] = Field(min_length=1, max_length=MAX_WAYPOINTS)
    hover_mm: Annotated[float, Field(ge=0.05, le=1.0, allow_inf_nan=False, strict=True)] = 0.2
    frame_id: FrameId


class RetractTask(Strict):
    """Back the tip out along the shaft (no click: the robot knows its axis)."""

    type: Literal["retract"]
    mm: Annotated[float, Field(gt=0, le=MAX_RETRACT_MM, allow_inf_nan=False, strict=True)] = 1.0


TaskRequest = Annotated[NavigateTask | LocalizeTask | VesselTask | RetractTask, Field(discriminator="type")]


class ResetRequest(Strict):
    eye_seed: Seed | None = None
    episode_seed: Seed | None = None
    distractor: Annotated[bool, Field(strict=True)] | None = None


class ErrorOut(BaseModel):
    detail: Any


def _errors(*codes: int) -> dict[int | str, dict[str, Any]]:
    """The 4xx/5xx answers a route gives, for the OpenAPI schema (clients and fuzzers read it)."""
    return {c: {"model": ErrorOut} for c in codes}


class TaskCreated(BaseModel):
    id: str
    url: str
    status: str


class TaskView(BaseModel):
    id: str
    kind: str
    status: str
    request: dict[str, Any]
    progress: float | None
    reason: str
    fault: str
    result: dict[str, Any]
    created: float
    updated: float
    url: str
    record: dict[str, Any] | None = None


def create_app(settings: Settings | None = None, engine: Engine | None = None) -> FastAPI:
    settings = settings or Settings()
    state: dict[str, Engine] = {} if engine is None else {"engine": engine}  # a given engine is the caller's

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        if engine is not None:
            yield
            return
        state["engine"] = Engine(settings)
        yield
        state.pop("engine").close()

    app = FastAPI(title="RetiNav", version="0.1.0", lifespan=lifespan)
    origins = [f"http://{h}:{settings.port}" for h in ("127.0.0.1", "localhost")] + settings.allowed_origins
    app.add_middleware(
        CORSMiddleware, allow_origins=origins, allow_methods=["GET", "POST"], allow_headers=["Authorization"]
    )

    def eng() -> Engine:
        return state["engine"]

    def control(
        creds: Annotated[HTTPAuthorizationCredentials | None, Depends(BEARER)],
        x_client_id: Annotated[str, Header(max_length=64)] = "rest",
    ) -> None:
        if creds is None or not secrets.compare_digest(creds.credentials, settings.token):
            raise HTTPException(
                401, "control needs the bearer token printed at start-up", {"WWW-Authenticate": "Bearer"}
            )
        eng().claim("rest:" + x_client_id)  # 409 while another client is in control

    @app.middleware("http")
    async def limit_body(request: Request, call_next: Callable[[Request], Awaitable[Response]]) -> Response:
        n = request.headers.get("content-length")
        if n is not None and (not n.isdigit() or int(n) > MAX_BODY):
            return JSONResponse({"detail": f"body over {MAX_BODY} bytes"}, status_code=413)
        return await call_next(request)

    @app.middleware("http")
    async def allow_header(request: Request, call_next: Callable[[Request], Awaitable[Response]]) -> Response:
        response = await call_next(request)
        if response.status_code == 405:  # Starlette lists one route's methods; a path may have several
            path = request.url.path
            methods = {
                m
                for r in app.routes
                if isinstance(r, APIRoute) and r.path_regex.match(path)
                for m in (r.methods or ())
            }
            response.headers["allow"] = ", ".join(sorted(methods))
        return response

    @app.exception_handler(Conflict)
    async def _conflict(_: Request, e: Conflict) -> JSONResponse:
        return JSONResponse({"detail": str(e)}, status_code=409)

    @app.exception_handler(Invalid)
    async def _invalid(_: Request, e: Invalid) -> JSONResponse:
        return JSONResponse({"detail": str(e)}, status_code=404)  # names a frame that does not exist

    @app.exception_handler(RequestValidationError)
    async def _validation(_: Request, e: RequestValidationError) -> JSONResponse:
        errs = [{k: v for k, v in err.items() if k in ("loc", "msg", "type")} for err in e.errors()]
        return JSONResponse({"detail": errs}, status_code=422)

    def view(row: dict[str, Any], full: bool) -> TaskView:
        rec = row["record"] or {}
        e = eng()
        progress: float | None = 1.0 if row["status"] == "done" else None
        active = e.state().get("active_task")
        if active and active["id"] == row["id"]:
            progress = active["progress"]
        return TaskView(
            id=row["id"],
            kind=row["kind"],
            status=row["status"],
            request=row["request"],
            progress=progress,
            reason=rec.get("reason", ""),
            fault=rec.get("fault", ""),
            result={
                k: v for k, v in (rec.get("result") or {}).items() if full or k not in ("points", "pixels")
            },
            created=row["created"],
            updated=row["updated"],
            url=f"/api/v1/tasks/{row['id']}",
            record={k: rec.get(k) for k in ("plans", "path", "predictions", "timings")} if full else None,
        )

    api = "/api/v1"

    @app.get(f"{api}/health")
    def health() -> dict[str, Any]:
        s = eng().state()
        return {
            "status": "ok",
            "perception": s["perception"],
            "frame_id": s["frame_id"],
            "stopped": s["stopped"],
        }

    @app.get(f"{api}/state")
    def get_state() -> dict[str, Any]:
        return eng().state()

    @app.get(f"{api}/metrics")
    def metrics() -> dict[str, Any]:
        """Control-loop timing (wall-clock period while tasks run) and counts, for monitoring and the soak."""
        e = eng()
        return {
            "control_loop": e.loop_stats(),
            "render": dataclasses.asdict(e.sim.cfg.render),  # how frames are made (as the network's training)
            "tasks": len(e.store.list(100000)),
            "frame_id": e.state()["frame_id"],
        }

    @app.get(
        f"{api}/frame.jpg",
        response_class=Response,
        responses={200: {"content": {"image/jpeg": {}}}, **_errors(503)},
    )
    def frame() -> Response:
        pub = eng().latest
        if pub is None:
            raise HTTPException(503, "no frame yet")
        return Response(pub.jpeg, media_type="image/jpeg", headers=_frame_headers(pub))

    @app.get(f"{api}/stream.mjpg")
    async def mjpeg() -> StreamingResponse:
        async def gen() -> AsyncIterator[bytes]:
            last = -1
            while True:
                pub = eng().latest
                if pub is not None and pub.frame_id != last:
                    last = pub.frame_id
                    yield b"--frame\r\nContent-Type: image/jpeg\r\n\r\n" + pub.jpeg + b"\r\n"
                await asyncio.sleep(1.0 / 60)

        return StreamingResponse(gen(), media_type="multipart/x-mixed-replace; boundary=frame")

    @app.post(
        f"{api}/tasks",
        status_code=201,
        dependencies=[Depends(control)],
        responses=_errors(400, 401, 404, 409, 413, 422),
    )
    def create_task(body: TaskRequest, response: Response) -> TaskCreated:
        params = body.model_dump(exclude={"type"})
        task_id = eng().submit(body.type, params)
        url = f"{api}/tasks/{task_id}"
        response.headers["Location"] = url
        return TaskCreated(id=task_id, url=url, status="pending")

    @app.get(f"{api}/tasks", responses=_errors(422))
    def list_tasks(limit: Annotated[int, Field(ge=1, le=500)] = 100) -> list[TaskView]:
        return [view(r, False) for r in eng().store.list(limit)]

    @app.get(f"{api}/tasks/{{task_id}}", responses=_errors(404, 422))
    def get_task(task_id: str) -> TaskView:
        row = eng().store.get(task_id)
        if row is None:
            raise HTTPException(404, f"no task {task_id}")
        return view(row, True)

    @app.post(f"{api}/stop", responses=_errors(400, 413))
    def stop() -> dict[str, Any]:
        eng().stop()  # anyone may stop (an emergency stop needs no token); only reset needs control
        return {"stopped": True}

    @app.post(f"{api}/reset", dependencies=[Depends(control)], responses=_errors(400, 401, 409, 413, 422))
    def reset(body: ResetRequest | None = None) -> dict[str, Any]:
        b = body or ResetRequest()
        eng().reset(b.eye_seed, b.episode_seed, b.distractor)
        return eng().state()

    @app.websocket(f"{api}/ws")
    async def ws(sock: WebSocket) -> None:
        await _serve_socket(sock, eng(), settings, origins)

    if WEB.is_dir():
        app.mount("/static", StaticFiles(directory=WEB), name="static")

        @app.get("/", include_in_schema=False)
        def index() -> FileResponse:
            return FileResponse(WEB / "index.html")

    return app


def _frame_headers(pub: Published) -> dict[str, str]:
    return {"X-Frame-Id": str(pub.frame_id), "X-Frame-Time": f"{pub.time:.4f}", "Cache-Control": "no-store"}


class _Latest:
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


async def _serve_socket(sock: WebSocket, engine: Engine, settings: Settings, origins: list[str]) -> None:
    origin = sock.headers.get("origin")
    if origin is not None and origin not in origins:
        await sock.close(code=1008, reason="origin not allowed")
        return
    token = sock.query_params.get("token")
    if token is not None and not secrets.compare_digest(token, settings.token):
        await sock.close(code=1008, reason="bad token")
        return
    await sock.accept()
    is_controller = token is not None
    client_id = "ws:" + secrets.token_hex(6)
    slot = _Latest(asyncio.get_running_loop())
    if engine.latest is not None:
        slot.put(engine.latest)
    engine.add_listener(slot.put)
    last_heard = time.monotonic()
    owns_task = {"id": None}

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
            await asyncio.sleep(0.2)

    async def watchdog() -> None:
        while True:
            await asyncio.sleep(0.05)
            active = engine.state().get("active_task")
            mine = active is not None and active["id"] == owns_task["id"]
            if mine and time.monotonic() - last_heard > settings.heartbeat_timeout_s and not engine.stopped:
                engine.stop()  # the controlling client went quiet mid-task: stop the tool
                await sock.send_text(json.dumps(_error(408, "heartbeat lost: stopped")))

    async def receive() -> None:
        nonlocal last_heard
        while True:
            msg = await sock.receive()
            if msg["type"] == "websocket.disconnect":
                raise WebSocketDisconnect(msg.get("code", 1000))
            last_heard = time.monotonic()
            engine.touch(client_id)
            text = msg.get("text")
            if text is None:
                await sock.close(code=1003, reason="text JSON messages only")
                raise WebSocketDisconnect(1003)
            if len(text) > MAX_BODY:
                await sock.close(code=1009, reason=f"message over {MAX_BODY} bytes")
                raise WebSocketDisconnect(1009)
            ack = _frame_ack(text)
            if ack is not None:  # at frame rate and trivial: on the event loop, where the slot lives
                slot.ack(ack)
                continue
            # a reset waits for the simulator thread: off the event loop, so other sockets keep streaming
            reply = await asyncio.to_thread(
                _handle_message, text, engine, is_controller, owns_task, client_id
            )
            if reply is not None:
                await sock.send_text(json.dumps(reply))

    tasks = [asyncio.create_task(c()) for c in (send_frames, send_state, watchdog, receive)]
    try:
        await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    finally:
        for t in tasks:
            t.cancel()
        engine.remove_listener(slot.put)
        engine.release(client_id)
        active = engine.state().get("active_task")
        if owns_task["id"] is not None and active is not None and active["id"] == owns_task["id"]:
            engine.stop()  # the controlling socket closed mid-task


_WS_KINDS = {
    "click": "navigate",
    "navigate": "navigate",
    "vessel": "vessel",
    "localize": "localize",
    "retract": "retract",
}


def _error(status: int, detail: Any) -> dict[str, Any]:
    return {"type": "error", "status": status, "detail": detail}


def _frame_ack(text: str) -> int | None:
    """The frame id that a well-formed ``{"type": "ack", "frame_id": N}`` acknowledges; None for others."""
    if '"ack"' not in text:  # most messages are not acks: skip parsing them twice
        return None
    try:
        msg = json.loads(text)
    except json.JSONDecodeError:
        return None
    fid = msg.get("frame_id") if isinstance(msg, dict) and msg.get("type") == "ack" else None
    return fid if isinstance(fid, int) and not isinstance(fid, bool) and fid >= 1 else None


def _handle_message(
    text: str, engine: Engine, is_controller: bool, owns: dict[str, Any], client_id: str
) -> dict[str, Any] | None:
    """One client message → the reply to send (None for none); the same rules and codes as the REST routes."""
    try:
        msg = json.loads(text)
    except json.JSONDecodeError:
        return _error(400, "malformed JSON")
    if not isinstance(msg, dict) or not isinstance(msg.get("type"), str):
        return _error(400, "a message is a JSON object with a 'type'")
    kind = msg["type"]
    if kind == "heartbeat":
        return None
    if kind == "ack":  # a well-formed one never reaches here (_frame_ack)
        return _error(422, "an ack names the frame_id it acknowledges (a positive integer)")
    if kind == "stop":
        engine.stop()
        return {"type": "stopped"}
    if kind != "reset" and kind not in _WS_KINDS:
        return _error(400, f"unknown message type {kind!r}")
    if not is_controller:
        return _error(401, "control needs the token (connect with ?token=...)")
    try:
        if kind == "reset":
            rr = ResetRequest.model_validate({k: v for k, v in msg.items() if k != "type"})
            engine.claim(client_id)
            engine.reset(rr.eye_seed, rr.episode_seed, rr.distractor)
            return {"type": "reset", "episode": engine.state()["episode"]}
        req = _TASK_ADAPTER.validate_python(dict(msg, type=_WS_KINDS[kind]))
        engine.claim(client_id)
        task_id = engine.submit(req.type, req.model_dump(exclude={"type"}))
    except ValidationError as e:
        return _error(422, [{"loc": x["loc"], "msg": x["msg"]} for x in e.errors()])
    except Conflict as e:
        return _error(409, str(e))
    except Invalid as e:
        return _error(404, str(e))
    owns["id"] = task_id
    return {"type": "task", "id": task_id, "url": f"/api/v1/tasks/{task_id}"}


_TASK_ADAPTER: TypeAdapter[NavigateTask | LocalizeTask | VesselTask | RetractTask] = TypeAdapter(TaskRequest)
