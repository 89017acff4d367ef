"""The canonical format v1.1 (docs/format.md): what a sequence and a dataset are on disk, and reading, writing,
validating and summarising them. Depends only on realim's base modules.
"""

__all__ = [
    "camera",
    "cloud",
    "dataset",
    "environment",
    "info",
    "keyframes",
    "maps",
    "sequence",
    "share",
    "skeleton",
    "validate",
]
