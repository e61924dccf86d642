"""The booth's live viser scene: :class:`StationScene`."""

from app.scene.scene import HexapodShape, PlateShape, StationScene

__all__ = ["HexapodShape", "PlateShape", "StationScene"]
