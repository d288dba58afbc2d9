"""The app factory: the HTTP face of the engine, REST and WebSocket under /api/v1 and the page at /.

The engine is built in the lifespan (or handed in by a caller that owns it, as tests do) and kept on
``app.state`` with the settings, where ``server.deps`` gives them to the routes."""

from __future__ import annotations

from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path

from fastapi import FastAPI
from fastapi.middleware.cors import CORSMiddleware
from fastapi.responses import FileResponse
from fastapi.staticfiles import StaticFiles

from server import middleware
from server.engine import Engine
from server.limits import Clients
from server.routes import api_router
from server.settings import Settings, page_origins

WEB = Path(__file__).resolve().parent.parent / "web"


def create_app(settings: Settings | None = None, engine: Engine | None = None) -> FastAPI:
    """The service's app. With ``engine``, it uses that one and leaves closing it to the caller."""
    settings = settings or Settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        if engine is not None:
            yield
            return
        app.state.engine = Engine(settings)
        yield
        app.state.engine.close()

    app = FastAPI(title="RetiNav", version="0.1.0", lifespan=lifespan)
    app.state.settings = settings
    app.state.clients = Clients.of(settings)
    if engine is not None:  # ready without a lifespan (a schema fuzzer drives the app without one)
        app.state.engine = engine
    app.add_middleware(
        CORSMiddleware,
        allow_origins=page_origins(settings),
        allow_methods=["GET", "POST"],
        allow_headers=["Authorization"],
    )
    middleware.install(app)
    app.include_router(api_router)
    if WEB.is_dir():
        app.mount("/static", StaticFiles(directory=WEB), name="static")

        @app.get("/", include_in_schema=False)
        def index() -> FileResponse:
            return FileResponse(WEB / "index.html")

    return app
