"""Array aliases. Every array argument's docstring states shape, frame and unit."""

from typing import Any

import numpy as np
import numpy.typing as npt

NDArrayFloat = npt.NDArray[np.floating[Any]]
NDArrayF64 = npt.NDArray[np.float64]
NDArrayF32 = npt.NDArray[np.float32]
NDArrayInt = npt.NDArray[np.integer[Any]]
NDArrayBool = npt.NDArray[np.bool_]
NDArrayU8 = npt.NDArray[np.uint8]
NDArrayI8 = npt.NDArray[np.int8]
NDArrayI64 = npt.NDArray[np.int64]
NDArrayStr = npt.NDArray[np.str_]

__all__ = [
    "NDArrayBool",
    "NDArrayF32",
    "NDArrayF64",
    "NDArrayFloat",
    "NDArrayI8",
    "NDArrayInt",
    "NDArrayStr",
    "NDArrayU8",
]
