"""The station's FastAPI backend: ``create_app(settings, runtime, pin=...)``."""

from app.api.app import create_app

__all__ = ["create_app"]
