"""The C3D data section decoded from the file's bytes, for trials longer than the header's 16-bit frame count.

The header stores the last frame in 16 bits, so a 30-minute trial at 100 Hz (180,000 frames) cannot be described
there; Vicon writes 65535 and puts the true range in ``TRIAL:ACTUAL_START_FIELD`` / ``ACTUAL_END_FIELD`` (two
unsigned 16-bit words each, least significant first), some writers in ``POINT:LONG_FRAMES`` or a floating-point
``POINT:FRAMES``.  ezc3d reads 65535 frames of such files.  :func:`frame_count` finds the count the parameters
declare and the count the file's size holds; :func:`decode_frames` reads every frame (Intel, DEC and MIPS
processors, integer and floating-point data), giving what ezc3d gives: points with their residual word, analog
channels after ``OFFSET``, ``SCALE`` and ``GEN_SCALE``.
"""

from __future__ import annotations

import struct
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

__all__ = ["DataLayout", "data_layout", "frame_count", "decode_frames"]

_INTEL, _DEC, _MIPS = 84, 85, 86


@dataclass(frozen=True)
class DataLayout:
    """Where the frames are and how they are stored."""

    processor: int
    floating: bool
    point_scale: float
    n_points: int
    n_analog_words: int          # analog samples per frame, all channels
    data_start: int              # byte offset
    header_frames: int

    @property
    def word(self) -> int:
        return 4 if self.floating else 2

    @property
    def frame_bytes(self) -> int:
        return (4 * self.n_points + self.n_analog_words) * self.word


def _float32(raw: bytes, processor: int) -> np.ndarray:
    if processor == _MIPS:
        return np.frombuffer(raw, ">f4").astype(float)
    if processor == _DEC:
        # a DEC (VAX) F float is an IEEE single with its 16-bit halves swapped and 4 times the value
        words = np.frombuffer(raw, "<u2").reshape(-1, 2)[:, ::-1].copy()
        return np.frombuffer(words.tobytes(), "<f4").astype(float) / 4.0
    return np.frombuffer(raw, "<f4").astype(float)


def data_layout(data: bytes) -> DataLayout | None:
    """The data section's layout from the header and the processor byte; None if the header cannot say."""
    head = data[:512]
    parameter_start = (head[0] - 1) * 512
    processor = data[parameter_start + 3] if parameter_start + 3 < len(data) else _INTEL
    order = ">" if processor == _MIPS else "<"
    n_points, n_analog, first, last = struct.unpack(order + "4H", head[2:10])
    scale = float(_float32(head[12:16], processor)[0])
    data_block = struct.unpack(order + "H", head[16:18])[0]
    if data_block < 2:
        return None
    return DataLayout(processor, scale < 0, abs(scale), n_points, n_analog, (data_block - 1) * 512,
                      max(last - first + 1, 0))


def _unsigned_words(value) -> list[int]:
    return [int(v) & 0xFFFF for v in np.ravel(value)]


def declared_frames(parameters: Mapping) -> int | None:
    """The frame count the parameters declare beyond the header's 16 bits, or None."""
    def value(group: str, name: str):
        entry = parameters.get(group, {}).get(name)
        return None if entry is None else entry.get("value")

    start, end = value("TRIAL", "ACTUAL_START_FIELD"), value("TRIAL", "ACTUAL_END_FIELD")
    if start is not None and end is not None and np.size(start) >= 2 and np.size(end) >= 2:
        lo_s, hi_s = _unsigned_words(start)[:2]
        lo_e, hi_e = _unsigned_words(end)[:2]
        frames = ((hi_e << 16) | lo_e) - ((hi_s << 16) | lo_s) + 1
        if frames > 0:
            return frames
    long_frames = value("POINT", "LONG_FRAMES")
    if long_frames is not None and np.size(long_frames) and float(np.ravel(long_frames)[0]) > 0:
        return int(float(np.ravel(long_frames)[0]))
    frames = value("POINT", "FRAMES")
    if frames is not None and np.size(frames) and float(np.ravel(frames)[0]) > 65535:
        return int(float(np.ravel(frames)[0]))
    return None


def frame_count(data: bytes, layout: DataLayout, parameters: Mapping) -> tuple[int | None, int]:
    """(frames the parameters declare or None, whole frames the file's size holds)."""
    held = (len(data) - layout.data_start) // layout.frame_bytes if layout.frame_bytes else 0
    return declared_frames(parameters), max(held, 0)


def decode_frames(data: bytes, layout: DataLayout, n_frames: int, parameters: Mapping):
    """Points ``(4, N, T)`` (x, y, z in the file's units, then the residual: negative where missing), and analog
    channels ``(1, C, Ta)`` after offset and scales: the arrays ezc3d gives, for all ``n_frames``."""
    n_words = n_frames * (4 * layout.n_points + layout.n_analog_words)
    raw = data[layout.data_start:layout.data_start + n_words * layout.word]
    if layout.floating:
        values = _float32(raw, layout.processor)
    else:
        values = np.frombuffer(raw, (">" if layout.processor == _MIPS else "<") + "i2").astype(float)
    frames = values.reshape(n_frames, 4 * layout.n_points + layout.n_analog_words)
    point_words = frames[:, :4 * layout.n_points].reshape(n_frames, layout.n_points, 4)
    residual_word = point_words[..., 3]
    xyz = point_words[..., :3] * (1.0 if layout.floating else layout.point_scale)
    residual = np.where(residual_word < 0, -1.0,
                        np.mod(np.round(residual_word), 256) * layout.point_scale)
    points = np.concatenate([xyz, residual[..., None]], axis=2).transpose(2, 1, 0)    # (4, N, T)
    analogs = _scaled_analogs(frames[:, 4 * layout.n_points:], layout, parameters)
    return points, residual.T[None], analogs


def _scaled_analogs(words: np.ndarray, layout: DataLayout, parameters: Mapping) -> np.ndarray:
    analog = parameters.get("ANALOG", {})

    def values(name: str, default: float, n: int) -> np.ndarray:
        entry = analog.get(name, {}).get("value")
        out = np.full(n, default, float)
        if entry is not None and np.size(entry):
            given = np.ravel(np.asarray(entry, float))[:n]
            out[:given.size] = given
        return out

    used = int(np.ravel(analog.get("USED", {}).get("value", [0]))[0]) if analog else 0
    if used == 0 or layout.n_analog_words == 0:
        return np.zeros((1, 0, 0))
    per_frame = layout.n_analog_words // used
    samples = words.reshape(words.shape[0] * per_frame, used)        # (Ta, C), frame-major
    unsigned = any("UNSIGNED" in str(f).upper() for f in np.ravel(analog.get("FORMAT", {}).get("value", [])))
    offset = values("OFFSET", 0.0, used)
    if unsigned:
        # the samples and the offsets, stored in signed 16-bit words, are unsigned numbers
        offset = np.where(offset < 0, offset + 65536.0, offset)
        if not layout.floating:
            samples = np.where(samples < 0, samples + 65536.0, samples)
    scale = values("SCALE", 1.0, used)
    general = float(np.ravel(analog.get("GEN_SCALE", {}).get("value", [1.0]))[0])
    return ((samples - offset) * scale * general).T[None]
