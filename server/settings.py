"""Service settings: command-line flags of ``retinav serve`` over environment variables of the same names
with the ``RETINAV_`` prefix (``RETINAV_PORT=8001``), over these defaults. Only ``server/`` reads them."""

from __future__ import annotations

import secrets
from pathlib import Path
from typing import Literal

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from sim.config import SERVICE_START_HEIGHT_MM

EMPTY_TOKEN = "an empty token gives control to anyone: set one, or leave it unset for a random one"


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="RETINAV_", extra="forbid")

    host: str = "127.0.0.1"  # the API's and the 3-D view's interface; loopback unless exposed on purpose
    port: int = Field(8000, ge=1, le=65535)  # the API and the page
    viser_port: int = Field(8080, ge=0, le=65535)  # 0: no 3-D view
    eye_seed: int = 3000  # the simulated eye at start (3000–3049: the test split, never trained on)
    episode_seed: int = 0  # the episode's draw at start: eye position, lens, light, port, forceps
    distractor: bool = False  # forceps in view at start
    perception: Literal["net", "oracle"] = "net"  # GoalNet, or the simulator's ground truth
    checkpoint: Path | None = None  # GoalNet checkpoint; None: the shipped one
    db: Path = Path("out/retinav.db")  # task records (SQLite), kept across restarts
    token: str = Field(default_factory=lambda: secrets.token_urlsafe(16))  # bearer token for control
    allowed_origins: list[str] = Field(default_factory=list)  # extra page origins (CORS, WebSocket)
    # the live view's rate while a task runs, at most: a frame is drawn only in time the loop has to spare
    camera_fps: float = Field(30.0, gt=0, le=60)
    idle_fps: float = Field(5.0, gt=0, le=60)  # frames published while nothing moves
    jpeg_quality: int = Field(80, ge=30, le=100)  # of the published frames
    realtime: float = Field(1.0, ge=0)  # sim seconds per wall second at most (0: as fast as possible)
    heartbeat_timeout_s: float = Field(0.75, gt=0)  # the controlling socket's silence that stops motion
    control_lease_s: float = Field(5.0, gt=0)  # a controller's claim lapses after this long unheard
    max_click_age_s: float = Field(5.0, gt=0)  # a click names a frame at most this old (sim time)
    moving_eye: bool = False  # the eye drifts under the microscope, as a patient's does (EyeMotion)
    # the tip's rest height above the retina at start and each reset: near enough for the network to act
    start_height_mm: float = Field(SERVICE_START_HEIGHT_MM, gt=0, lt=10)
    approach_stages: int = Field(0, ge=0, le=5)  # navigate: close in on an uncertain first estimate (opt-in)
    health_stall_s: float = Field(
        10.0, gt=0
    )  # /health fails on a loop silent this long [s] (> any at-rest work)
    max_sockets: int = Field(32, ge=3, le=1024)  # open sockets; the last 2 only for the token's holders
    max_streams: int = Field(8, ge=1, le=256)  # MJPEG streams at once (each holds a connection and a poll)

    @field_validator("token")
    @classmethod
    def _token_is_a_secret(cls, v: str) -> str:
        """An empty token would match an empty ``?token=``: control for anyone. A token travels in headers
        and URLs, so it is printable ASCII without spaces."""
        if not v.strip():
            raise ValueError(EMPTY_TOKEN)
        if not all("!" <= c <= "~" for c in v):
            raise ValueError("a token is printable ASCII without spaces (it travels in headers and URLs)")
        return v


def page_origins(settings: Settings) -> list[str]:
    """The origins the page may be loaded from: this service on loopback, and those configured. CORS and
    the WebSocket's origin check both admit exactly these."""
    return [f"http://{h}:{settings.port}" for h in ("127.0.0.1", "localhost")] + settings.allowed_origins
