"""The benchmark (docs/protocol.md): protocols as data, splits, windows, local maps, model inputs, prediction
files, metrics, scoring and paired comparisons. Reads canonical datasets (realim.format); knows nothing of raw
recordings or models.
"""

__all__ = ["compare", "hidden", "inputs", "localmap", "metrics", "prediction", "protocol", "score", "splits", "windows"]
