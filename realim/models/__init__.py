"""Forecasting models: numpy baselines here, torch models (PathNet, PoseNet, TR) in their own modules.

Importing this package never imports torch; only the torch model modules do.
"""

__all__ = [
    "baselines", "checkpoint", "config", "evaluation", "frames", "heatmaps", "losses", "network", "pathnet",
    "posenet", "predictor", "training", "transformer",
]  # fmt: skip
