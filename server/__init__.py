"""RetiNav service: the engine (one simulator thread, one task at a time, frames out) and its task store;
the FastAPI app over it (the factory in ``app``, a router per resource in ``routes``, ``schemas``, the
WebSocket protocol in ``ws``); the viser 3-D scene; settings; the ``retinav`` CLI and a launcher for tests."""
