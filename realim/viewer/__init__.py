"""The browser scene viewer (`realim view`), built on viser: sequences, timelines and forecast overlays.

Importing this package does not import viser; `realim.viewer.app` (the live viewer) and
`realim.viewer.export` (static scenes) do.
"""

__all__ = [
    "app",
    "browser",
    "export",
    "followahead",
    "forecasts",
    "nodes",
    "panel",
    "probe",
    "scene",
    "server",
    "source",
    "timeline",
]
