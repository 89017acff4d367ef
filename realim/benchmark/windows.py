"""Protocol windows: resampling a track onto the protocol's grid, the actor frame, and a flat window index."""

import hashlib
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Final

import numpy as np

from realim import __version__
from realim.benchmark.protocol import HeadingFallback, Protocol
from realim.errors import FormatError, ProtocolError
from realim.format.dataset import DatasetReader
from realim.format.sequence import HUMAN_FILE, HumanTrack, SequenceReader
from realim.format.skeleton import NUM_JOINTS, ROOT, Joint
from realim.geometry import rot_z, se3
from realim.io import read_npz, write_npz
from realim.typing import NDArrayBool, NDArrayF32, NDArrayF64, NDArrayFloat, NDArrayInt, NDArrayStr

__all__ = [
    "GAP_FACTOR",
    "ResampledTrack",
    "WindowIndex",
    "actor_frames",
    "actor_yaw",
    "build_index",
    "load_resampled",
    "resample_track",
    "split_index",
    "to_actor",
    "to_map",
    "window_starts",
]

_EPS_S: Final = 1e-6
GAP_FACTOR: Final = 1.5  # a source step longer than this many median steps is a gap


@dataclass(frozen=True)
class ResampledTrack:
    """A human track on a protocol's fixed time grid.

    Attributes:
        t: (F,) grid stamps, seconds since the epoch, multiples of 1/rate.
        joints_map: (F, 18, 3) float32 joints in `map`, metres; NaN where unknown.
        valid: (F,) True where the root is known (observed, or bridged across a gap no longer than allowed).
        interpolated: (F,) True where the frame bridges a gap or uses frames the converter filled in.
        support_s: (F, 2) float64 first and last stamp, seconds since the epoch, of the observed source frames
            each grid frame's value depends on: the one or two source frames it is interpolated from, widened
            across frames the converter filled in to the observed frames those were filled from.
    """

    t: NDArrayF64
    joints_map: NDArrayF32
    valid: NDArrayBool
    interpolated: NDArrayBool
    support_s: NDArrayF64


def resample_track(human: HumanTrack, rate_hz: float, max_interpolated_s: float) -> ResampledTrack:
    """Resample a track by linear interpolation onto the grid of multiples of 1/rate inside its span.

    Args:
        human: the source track (any rate).
        rate_hz: protocol rate.
        max_interpolated_s: longest source gap that may be bridged; grid frames inside longer gaps are invalid.
    """
    t_src = human.t
    k0 = int(np.ceil(t_src[0] * rate_hz - _EPS_S))
    k1 = int(np.floor(t_src[-1] * rate_hz + _EPS_S))
    t = np.arange(k0, k1 + 1, dtype=np.float64) / rate_hz
    i = np.clip(np.searchsorted(t_src, t, side="right") - 1, 0, t_src.size - 2)
    span = t_src[i + 1] - t_src[i]
    w = np.clip((t - t_src[i]) / span, 0.0, 1.0)
    exact_a, exact_b = w < 1e-6, w > 1.0 - 1e-6
    a, b = human.joints_map[i].astype(np.float64), human.joints_map[i + 1].astype(np.float64)
    wj = w[:, None, None]
    joints = np.where(exact_a[:, None, None], a, np.where(exact_b[:, None, None], b, (1.0 - wj) * a + wj * b))
    median_step = float(np.median(np.diff(t_src)))
    bridged = (span > GAP_FACTOR * median_step) & ~exact_a & ~exact_b
    valid = np.isfinite(joints[:, ROOT]).all(-1) & ((span <= max_interpolated_s + _EPS_S) | exact_a | exact_b)
    filled = np.where(
        exact_a,
        human.interpolated[i],
        np.where(exact_b, human.interpolated[i + 1], human.interpolated[i] | human.interpolated[i + 1]),
    )
    return ResampledTrack(
        t=t,
        joints_map=joints.astype(np.float32),
        valid=valid,
        interpolated=bridged | filled,
        support_s=_support(human, i, exact_a, exact_b),
    )


def _support(human: HumanTrack, i: NDArrayInt, exact_a: NDArrayBool, exact_b: NDArrayBool) -> NDArrayF64:
    """(F, 2) first and last observed source stamps each grid frame depends on (see ResampledTrack.support_s).

    A frame the converter filled in is a blend of the observed frames around it, so the support reaches
    through runs of filled frames to the nearest observed frame on each side (the track's end if none).
    """
    t_src, observed = human.t, ~human.interpolated
    n = t_src.size
    last_obs = np.maximum.accumulate(np.where(observed, np.arange(n), 0))
    next_obs = np.minimum.accumulate(np.where(observed, np.arange(n), n - 1)[::-1])[::-1]
    lo_src = np.where(exact_b, i + 1, i)
    hi_src = np.where(exact_a, i, i + 1)
    return np.stack([t_src[last_obs[lo_src]], t_src[next_obs[hi_src]]], axis=-1)


def window_starts(valid: NDArrayBool, length: int, stride: int) -> NDArrayInt:
    """Start indices of windows of `length` valid frames, at multiples of `stride` from the first frame."""
    if valid.size < length:
        return np.zeros(0, dtype=np.int64)
    run = np.convolve(valid.astype(np.int64), np.ones(length, dtype=np.int64), mode="valid")
    starts = np.flatnonzero(run == length)
    return starts[starts % stride == 0]


def actor_yaw(history_map: NDArrayFloat, protocol: Protocol) -> NDArrayF64:
    """Heading of the actor frame per window (yaw about +z in `map`, radians).

    The root displacement between the protocol's two history frames; where it is shorter than the minimum,
    the hips' facing (left hip minus right hip, turned -90 deg); where hips are missing too, the displacement
    over the whole history; failing all, 0.

    Args:
        history_map: (W, H, 18, 3) history joints in `map`, metres.
        protocol: gives the frames and the minimum displacement.
    """
    spec = protocol.heading
    root = history_map[:, :, ROOT, :2].astype(np.float64)
    d = root[:, spec.to_frame] - root[:, spec.from_frame]
    whole = root[:, -1] - root[:, 0]
    hips = (history_map[:, -1, Joint.LEFT_HIP, :2] - history_map[:, -1, Joint.RIGHT_HIP, :2]).astype(np.float64)
    facing = np.stack([hips[:, 1], -hips[:, 0]], axis=-1)
    use_hips = np.linalg.norm(d, axis=-1) < max(spec.min_displacement_m, 1e-9)
    if spec.fallback is HeadingFallback.HIPS:
        hips_ok = np.isfinite(facing).all(-1) & (np.linalg.norm(np.nan_to_num(facing), axis=-1) > 1e-6)
        d = np.where((use_hips & hips_ok)[:, None], facing, d)
        use_hips &= ~hips_ok
    d = np.where((use_hips & (np.linalg.norm(whole, axis=-1) > 1e-9))[:, None], whole, d)
    return np.arctan2(d[:, 1], d[:, 0])


def actor_frames(history_map: NDArrayFloat, protocol: Protocol) -> NDArrayF64:
    """`T_map_actor` per window: origin at the last history root (3D), x along the heading, z up.

    Args:
        history_map: (W, H, 18, 3) history joints in `map`, metres.

    Returns:
        (W, 4, 4) transforms from the actor frame into `map`.
    """
    return se3(rot_z(actor_yaw(history_map, protocol)), history_map[:, -1, ROOT].astype(np.float64))


def to_actor(joints_map: NDArrayFloat, T_map_actor: NDArrayFloat) -> NDArrayF32:
    """Joints of each window in its actor frame, (W, T, J, 3) map -> (W, T, J, 3) actor, metres."""
    R = T_map_actor[:, :3, :3]
    rel = joints_map.astype(np.float64) - T_map_actor[:, None, None, :3, 3]
    return np.einsum("wji,wtkj->wtki", R, rel).astype(np.float32)


def to_map(joints_actor: NDArrayFloat, T_map_actor: NDArrayFloat) -> NDArrayF32:
    """Inverse of `to_actor`, (W, T, J, 3) actor -> (W, T, J, 3) map, metres."""
    R = T_map_actor[:, :3, :3]
    out = np.einsum("wij,wtkj->wtki", R, joints_actor.astype(np.float64)) + T_map_actor[:, None, None, :3, 3]
    return out.astype(np.float32)


def _cache_dir() -> Path:
    if explicit := os.environ.get("REALIM_CACHE"):
        return Path(explicit).expanduser() / "tracks"
    return Path(os.environ.get("XDG_CACHE_HOME", "~/.cache")).expanduser() / "realim" / "tracks"


def _cache_key(reader: SequenceReader, protocol: Protocol) -> str:
    """Everything that changes a resampled track: the human file's bytes, rate, gap rule and realim version."""
    file_sha = reader.manifest.get("files", {}).get(HUMAN_FILE, {}).get("sha256", "")
    text = f"{file_sha}|{protocol.rate_hz!r}|{protocol.max_interpolated_s!r}|{__version__}|{reader.id}"
    return hashlib.sha256(text.encode()).hexdigest()[:32]


def load_resampled(reader: SequenceReader, protocol: Protocol, *, cache: bool = True) -> ResampledTrack:
    """A sequence's track on the protocol grid, from the cache when the same inputs were resampled before."""
    path = _cache_dir() / f"{_cache_key(reader, protocol)}.npz"
    if cache and path.is_file():
        try:
            a = read_npz(path)
            return ResampledTrack(
                t=a["t"],
                joints_map=a["joints"],
                valid=a["valid"],
                interpolated=a["interpolated"],
                support_s=a["support_s"],
            )
        except (FormatError, KeyError, ValueError):  # a damaged cache entry is rebuilt, never trusted
            path.unlink(missing_ok=True)
    track = resample_track(reader.human, protocol.rate_hz, protocol.max_interpolated_s)
    if cache:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        write_npz(
            tmp,
            {
                "t": track.t,
                "joints": track.joints_map,
                "valid": track.valid,
                "interpolated": track.interpolated,
                "support_s": track.support_s,
            },
            compress=False,
        )
        tmp.replace(path)
    return track


@dataclass(frozen=True)
class WindowIndex:
    """Every window of a set of sequences, as one flat index (cumulative counts, bisected).

    Window `i` of sequence `s` covers grid frames starts[s][i] .. starts[s][i] + window - 1; its id is
    "<sequence id>.<start frame>".
    """

    protocol: Protocol
    sequence_ids: tuple[str, ...]
    tracks: tuple[ResampledTrack, ...]
    starts: tuple[NDArrayInt, ...]
    offsets: NDArrayInt  # (S + 1,) cumulative window counts

    def __len__(self) -> int:
        return int(self.offsets[-1])

    def locate(self, indices: NDArrayInt) -> tuple[NDArrayInt, NDArrayInt]:
        """(sequence index, start frame) of flat window indices."""
        indices = np.asarray(indices, dtype=np.int64)
        if indices.size and (indices.min() < 0 or indices.max() >= len(self)):
            msg = f"window index out of range 0..{len(self) - 1}"
            raise IndexError(msg)
        seq = np.searchsorted(self.offsets, indices, side="right") - 1
        local = indices - self.offsets[seq]
        start = np.array([self.starts[s][i] for s, i in zip(seq, local, strict=True)], dtype=np.int64)
        return seq, start

    def window_ids(self) -> NDArrayStr:
        """(W,) unicode window ids in index order."""
        return np.array([f"{sid}.{s}" for sid, st in zip(self.sequence_ids, self.starts, strict=True) for s in st])

    def joints(self, indices: NDArrayInt | None = None) -> tuple[NDArrayF32, NDArrayBool]:
        """Whole windows (history + future) in `map` and their interpolated flags.

        Returns:
            (W, window, 18, 3) float32 joints in `map`, metres, and (W,) True where any frame is interpolated.
        """
        idx = np.arange(len(self)) if indices is None else np.asarray(indices)
        seq, start = self.locate(idx)
        span = np.arange(self.protocol.window)
        out = np.empty((idx.size, self.protocol.window, NUM_JOINTS, 3), dtype=np.float32)
        for s in np.unique(seq):
            sel = np.flatnonzero(seq == s)
            out[sel] = self.tracks[s].joints_map[start[sel, None] + span]
        return out, np.any(self.interpolated_frames(idx), axis=-1)

    def interpolated_frames(self, indices: NDArrayInt | None = None) -> NDArrayBool:
        """(W, window) True where a frame of the window (history, then future) is interpolated."""
        idx = np.arange(len(self)) if indices is None else np.asarray(indices)
        seq, start = self.locate(idx)
        flags = np.zeros((idx.size, self.protocol.window), dtype=bool)
        for s in np.unique(seq):
            sel = np.flatnonzero(seq == s)
            flags[sel] = self.tracks[s].interpolated[start[sel, None] + np.arange(self.protocol.window)]
        return flags

    def subset(self, keep: NDArrayBool) -> "WindowIndex":
        """The windows where `keep` ((W,) bool, in index order) is True; sequences left without one are dropped.

        Raises:
            ValueError: `keep` does not have one entry per window.
        """
        keep = np.asarray(keep, dtype=bool)
        if keep.shape != (len(self),):
            msg = f"subset mask has shape {keep.shape}, the index has {len(self)} windows"
            raise ValueError(msg)
        parts = [keep[self.offsets[s] : self.offsets[s + 1]] for s in range(len(self.sequence_ids))]
        kept = [s for s, part in enumerate(parts) if part.any()]
        starts = tuple(self.starts[s][parts[s]] for s in kept)
        return WindowIndex(
            protocol=self.protocol,
            sequence_ids=tuple(self.sequence_ids[s] for s in kept),
            tracks=tuple(self.tracks[s] for s in kept),
            starts=starts,
            offsets=_offsets(starts),
        )


def _offsets(starts: tuple[NDArrayInt, ...]) -> NDArrayInt:
    """(S + 1,) cumulative window counts of per-sequence window starts."""
    return np.concatenate([[0], np.cumsum([s.size for s in starts])]).astype(np.int64)


def build_index(readers: list[SequenceReader], protocol: Protocol, *, cache: bool = True) -> WindowIndex:
    """The window index of a list of sequences under a protocol."""
    tracks = tuple(load_resampled(r, protocol, cache=cache) for r in readers)
    starts = tuple(window_starts(tr.valid, protocol.window, protocol.stride) for tr in tracks)
    return WindowIndex(
        protocol=protocol,
        sequence_ids=tuple(r.id for r in readers),
        tracks=tracks,
        starts=starts,
        offsets=_offsets(starts),
    )


def split_index(dataset: DatasetReader, split: str, set_name: str, protocol: Protocol) -> WindowIndex:
    """The window index of one set ("train", "val", "test") of a dataset split.

    Raises:
        ProtocolError: the split has no such set.
    """
    sets = dataset.split(split).sets
    if set_name not in sets:
        msg = f"split '{split}' has no set '{set_name}' (has {', '.join(sets)})"
        raise ProtocolError(msg)
    return build_index([dataset.sequence(s) for s in sets[set_name]], protocol)
