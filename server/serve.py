"""``retinav serve``: the simulator, its control loop, the API and the 3-D view in one process."""

from __future__ import annotations

import argparse
import os
import sys
from typing import Any


def main(argv: list[str] | None = None) -> int:
    os.environ.setdefault("MUJOCO_GL", "egl")
    ap = argparse.ArgumentParser(prog="retinav serve", description=__doc__)
    ap.add_argument("--host")
    ap.add_argument("--port", type=int)
    ap.add_argument("--viser-port", type=int)
    ap.add_argument("--eye-seed", type=int)
    ap.add_argument("--perception", choices=["net", "oracle"])
    ap.add_argument("--checkpoint")
    ap.add_argument("--db")
    ap.add_argument("--token")
    ap.add_argument("--realtime", type=float)
    a = ap.parse_args(argv)
    from pydantic import ValidationError

    from server.schemas import MAX_BODY
    from server.settings import Settings

    flags: dict[str, Any] = {k: v for k, v in vars(a).items() if v is not None}
    try:
        settings = Settings(**flags)  # flags over RETINAV_* environment variables over defaults
    except ValidationError as e:  # say which setting and why, and start nothing
        for err in e.errors():
            name = ".".join(str(x) for x in err["loc"])
            print(
                f"retinav serve: {name} (--{name.replace('_', '-')}, RETINAV_{name.upper()}): {err['msg']}",
                file=sys.stderr,
            )
        return 2
    import uvicorn

    from server.app import create_app

    app = create_app(settings)
    url = f"http://{settings.host}:{settings.port}/?token={settings.token}"
    print(f"RetiNav: open {url}\ncontrol token: {settings.token}", flush=True)
    uvicorn.run(
        app,
        host=settings.host,
        port=settings.port,
        log_level="warning",
        ws_ping_interval=None,
        # the socket carries JPEG frames, which deflate cannot shrink: compressing each one per viewer
        # only burns the CPU the renderer needs
        ws_per_message_deflate=False,
        ws_max_size=MAX_BODY,  # a longer message is refused (1009) as it arrives, not held
    )
    return 0
