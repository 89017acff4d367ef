"""The benchmark (docs/protocol.md): protocols as data, splits, windows, local maps, model inputs, prediction
files, metrics and scoring. Reads canonical datasets (realim.format); knows nothing of raw recordings or models.
"""

__all__ = ["hidden", "inputs", "localmap", "metrics", "prediction", "protocol", "score", "splits", "windows"]
