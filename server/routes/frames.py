"""The microscope frames over HTTP: the latest as a JPEG, and an MJPEG stream (the page uses the socket)."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator

from fastapi import APIRouter, HTTPException, Response
from fastapi.responses import JSONResponse, StreamingResponse
from starlette.types import Receive, Scope, Send

from server.deps import ClientsDep, EngineDep, GuardedRoute
from server.engine import Engine
from server.limits import Slots
from server.live import Published
from server.schemas import errors

router = APIRouter(tags=["frames"], route_class=GuardedRoute)
MJPEG_POLL_S = 1.0 / 60  # how often the stream looks for a new frame


def frame_headers(pub: Published) -> dict[str, str]:
    return {"X-Frame-Id": str(pub.frame_id), "X-Frame-Time": f"{pub.time:.4f}", "Cache-Control": "no-store"}


@router.get(
    "/frame.jpg",
    response_class=Response,
    responses={200: {"content": {"image/jpeg": {}}}, **errors(503)},
)
def frame(engine: EngineDep) -> Response:
    pub = engine.latest
    if pub is None:
        raise HTTPException(503, "no frame yet")
    return Response(pub.jpeg, media_type="image/jpeg", headers=frame_headers(pub))


async def _mjpeg(engine: Engine) -> AsyncIterator[bytes]:
    last = -1
    while True:
        pub = engine.latest
        if pub is not None and pub.frame_id != last:
            last = pub.frame_id
            yield b"--frame\r\nContent-Type: image/jpeg\r\n\r\n" + pub.jpeg + b"\r\n"
        await asyncio.sleep(MJPEG_POLL_S)


class HeldStream(StreamingResponse):
    """A stream that holds one of ``slots`` for as long as it is sent, and a 503 when none is free. Taken
    and given back around the whole response, so a client that leaves at any point gives its slot back."""

    def __init__(self, content: AsyncIterator[bytes], slots: Slots, media_type: str) -> None:
        super().__init__(content, media_type=media_type)
        self.slots = slots

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if not self.slots.take():
            busy = f"{self.slots.cap} streams are open, the most this service serves: try again later"
            await JSONResponse({"detail": busy}, 503, {"Retry-After": "5"})(scope, receive, send)
            return
        try:
            await super().__call__(scope, receive, send)
        finally:
            self.slots.give()


@router.get("/stream.mjpg", responses=errors(503))
async def mjpeg(engine: EngineDep, clients: ClientsDep) -> StreamingResponse:
    kind = "multipart/x-mixed-replace; boundary=frame"
    return HeldStream(_mjpeg(engine), clients.streams, kind)
