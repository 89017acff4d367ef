"""Torch runs on one thread in these tests: on a loaded shared machine, idle OpenMP workers spinning for a
core make every step many times slower than one thread doing all the work."""

import torch

torch.set_num_threads(1)
