"""The microscope frames over HTTP: the latest as a JPEG, and an MJPEG stream (the page uses the socket)."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator

from fastapi import APIRouter, HTTPException, Response
from fastapi.responses import StreamingResponse

from server.deps import EngineDep
from server.engine import Engine, Published
from server.schemas import errors

router = APIRouter(tags=["frames"])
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


@router.get("/stream.mjpg")
async def mjpeg(engine: EngineDep) -> StreamingResponse:
    return StreamingResponse(_mjpeg(engine), media_type="multipart/x-mixed-replace; boundary=frame")
