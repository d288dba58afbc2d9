"""The engine's refusals, which the routes map to HTTP statuses."""


class Conflict(Exception):
    """The request is well formed but the system's state forbids it now (HTTP 409)."""


class Invalid(Exception):
    """The request names something that does not exist (HTTP 404)."""
