"""RetiNav service: the CLI entry point (and later the FastAPI app and viser scene)."""
