"""HTTP middleware and exception handlers: size limits, honest ``Allow`` headers, and the engine's
exceptions as status codes, so that routes stay thin."""

from __future__ import annotations

from collections.abc import Awaitable, Callable

from fastapi import FastAPI, Request, Response
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from fastapi.routing import APIRoute
from starlette.applications import Starlette
from starlette.routing import Match, Mount, Route

from server.errors import Conflict, Invalid
from server.schemas import MAX_BODY

CallNext = Callable[[Request], Awaitable[Response]]
HTTP_METHODS = ("DELETE", "GET", "HEAD", "OPTIONS", "PATCH", "POST", "PUT")  # in the order the header lists


async def limit_body(request: Request, call_next: CallNext) -> Response:
    """Refuse a body declared over ``MAX_BODY`` before it is read (413), and close the connection: the
    body is never read. A body that declares no length (chunked) is capped as it streams in, by
    ``server.deps.GuardedRoute``."""
    n = request.headers.get("content-length")
    if n is not None and (not n.isdigit() or int(n) > MAX_BODY):
        return JSONResponse({"detail": f"body over {MAX_BODY} bytes"}, 413, {"Connection": "close"})
    return await call_next(request)


def allowed_methods(app: Starlette, path: str) -> list[str]:
    """The methods the app's routes take at ``path``. The static mount and the docs' plain routes are left
    out: only the API's routes (included routers and the page) are asked."""
    routes = [r for r in app.router.routes if isinstance(r, APIRoute) or not isinstance(r, (Route, Mount))]

    def takes(method: str) -> bool:
        scope = {"type": "http", "path": path, "root_path": "", "method": method}
        return any(r.matches(scope)[0] == Match.FULL for r in routes)

    return [m for m in HTTP_METHODS if takes(m)]


async def allow_header(request: Request, call_next: CallNext) -> Response:
    """On a 405, list every method the path has: Starlette lists one route's, and a path may have several."""
    response = await call_next(request)
    if response.status_code == 405:
        response.headers["allow"] = ", ".join(allowed_methods(request.app, request.url.path))
    return response


async def _conflict(_: Request, e: Conflict) -> JSONResponse:
    return JSONResponse({"detail": str(e)}, status_code=409)


async def _invalid(_: Request, e: Invalid) -> JSONResponse:
    return JSONResponse({"detail": str(e)}, status_code=404)  # names a frame that does not exist


async def _validation(_: Request, e: RequestValidationError) -> JSONResponse:
    """422 with each error's location, message and type: not the input echoed back, nor a ``ctx`` that can
    hold an exception JSON cannot carry."""
    errs = [{k: v for k, v in err.items() if k in ("loc", "msg", "type")} for err in e.errors()]
    return JSONResponse({"detail": errs}, status_code=422)


def install(app: FastAPI) -> None:
    """Add the middleware (the body limit inside the ``Allow`` fix) and the exception handlers."""
    app.middleware("http")(limit_body)
    app.middleware("http")(allow_header)
    app.exception_handler(Conflict)(_conflict)
    app.exception_handler(Invalid)(_invalid)
    app.exception_handler(RequestValidationError)(_validation)
