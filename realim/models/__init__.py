"""Forecasting models: numpy baselines here, torch models (PathNet, PoseNet, TR) in their own modules.

Importing this package never imports torch; only the torch model modules do.
"""
