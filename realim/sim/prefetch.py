"""Camera frames made ahead of their use, in worker processes: rendering holds the GIL, so threads would not overlap.

Frames are asked for in the order of first use; a frame is kept until its last use (a frame serves its colour,
depth and keypoint or node events) and then dropped. Workers get a copy of the `FrameMaker`; since every frame's
randomness is its own, a worker makes the same bytes as the main process would.

Workers run OpenBLAS on one thread: the workers already fill the cores, and OpenBLAS's own threads only contend
with them (a (77k, 3) x (3, 3) matmul of a keyframe's local grid took 23 CPU ms with its threads on the shared
2-core machine against 6 ms on one). The variable is read when a worker loads numpy, so it is set while the
pool starts its processes and restored when the pool closes.
"""

import multiprocessing
import os
from collections import Counter
from concurrent.futures import Future, ProcessPoolExecutor
from types import TracebackType
from typing import Final, Self

from realim.sim.frames import FrameMaker, FrameProduct
from realim.sim.schedule import CameraId

__all__ = ["Prefetcher"]

FrameKey = tuple[CameraId, int]

_WORKER: dict[str, FrameMaker] = {}  # the frame maker of a worker process
_WORKER_ENV: Final = {"OPENBLAS_NUM_THREADS": "1"}


def _init_worker(maker: FrameMaker) -> None:
    _WORKER["maker"] = maker


def _make_in_worker(cam: CameraId, k: int) -> FrameProduct:
    return _WORKER["maker"].make(cam, k)


class Prefetcher:
    """Hands out frames in use order, made `3 * workers` ahead by `workers` processes (1: made on demand here).

    Args:
        maker: makes each frame.
        uses: (camera, frame) of every use, in order (with repeats).
        workers: processes making frames.
    """

    def __init__(self, maker: FrameMaker, uses: list[FrameKey], workers: int) -> None:
        self.maker = maker
        self.order = list(dict.fromkeys(uses))
        self.left = Counter(uses)
        self.saved_env: dict[str, str | None] = {}
        if workers > 1:  # read by each worker as it starts (the pool spawns them on its first submits)
            self.saved_env = {name: os.environ.get(name) for name in _WORKER_ENV}
            os.environ.update(_WORKER_ENV)
        self.pool = (
            ProcessPoolExecutor(
                workers, mp_context=multiprocessing.get_context("spawn"), initializer=_init_worker, initargs=(maker,)
            )
            if workers > 1
            else None
        )
        self.ahead = 3 * workers if self.pool else 0
        self.pending: dict[FrameKey, Future[FrameProduct] | FrameProduct] = {}
        self.position = {k: i for i, k in enumerate(self.order)}
        self.next = 0

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def get(self, key: FrameKey) -> FrameProduct:
        """The frame `key` = (camera, index), made now or collected from a worker."""
        # Keep `ahead` frames submitted beyond the one asked for (frames are first asked for in `order`).
        until = min(self.position[key] + 1 + self.ahead, len(self.order))
        while self.next < until:
            k = self.order[self.next]
            self.next += 1
            self.pending[k] = self.pool.submit(_make_in_worker, *k) if self.pool else self.maker.make(*k)
        item = self.pending[key]
        product = item.result() if isinstance(item, Future) else item
        self.left[key] -= 1
        if self.left[key] == 0:
            del self.pending[key]
        return product

    def close(self) -> None:
        """Stop the workers (pending frames are abandoned)."""
        if self.pool:
            self.pool.shutdown(cancel_futures=True)
        for name, value in self.saved_env.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value
        self.saved_env = {}
