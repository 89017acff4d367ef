"""The canonical format v1 (docs/format.md): what a sequence and a dataset are on disk, and reading, writing,
validating and summarising them. Depends only on realim's base modules.
"""

__all__ = ["camera", "dataset", "info", "keyframes", "maps", "sequence", "skeleton", "validate"]
