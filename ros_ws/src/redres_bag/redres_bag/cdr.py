"""CDR decoding without rclpy: the rosbags typestore, a decoder tolerating rclpy's trailing
bytes, and the vectorized decoder of fixed-layout step messages.

Pitfall: rclpy (rmw_fastrtps) serializes messages with empty sequences with up to 8 extra
bytes at the end (and uninitialised padding bytes). ``Typestore.deserialize_cdr`` and
``AnyReader.deserialize`` reject those ("CDR message size mismatch"); every
``ParameterEvent`` published by rclpy has empty sequences. :func:`decode_cdr` accepts them.
Compare decoded values, never serialized bytes, between rclpy and rosbags.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np
from rosbags.typesys import Stores, get_typestore


@lru_cache(maxsize=1)
def typestore() -> Any:
    """The rosbags ROS 2 Jazzy typestore used for message definitions and CDR.

    Build messages with ``typestore().types['sensor_msgs/msg/JointState'](...)`` or, better,
    with the helpers of this module, which fill every field with the right dtype.
    """
    return get_typestore(Stores.ROS2_JAZZY)


def decode_cdr(rawdata: bytes | memoryview, msgtype: str, store: Any | None = None) -> Any:
    """Decode CDR bytes into a rosbags message object, tolerating trailing bytes.

    Unlike ``Typestore.deserialize_cdr`` this accepts the extra bytes rclpy/rmw_fastrtps
    appends after messages with empty sequences (e.g. every ``ParameterEvent``).

    Raises:
        ValueError: not CDR, or too short for the type.
    """
    return decoder(store or typestore(), msgtype)(rawdata)


def decoder(store: Any, msgtype: str) -> Callable[[bytes | memoryview], Any]:
    msgdef = store.get_msgdef(msgtype)
    le, be, cls = msgdef.deserialize_cdr_le, msgdef.deserialize_cdr_be, msgdef.cls

    def decode(raw: bytes | memoryview) -> Any:
        if len(raw) < 4 or raw[0] != 0 or raw[1] not in (0, 1):
            raise ValueError("not CDR (bad encapsulation header)")
        try:
            msg, _ = (le if raw[1] else be)(memoryview(raw)[4:], 0, cls, store)
        except (struct.error, IndexError, UnicodeDecodeError) as err:
            raise ValueError(f"truncated or corrupt {msgtype}: {err}") from err
        return msg

    return decode


# ---- vectorized CDR decoding of fixed-layout messages ---------------------------------
#
# All messages of a redres step topic have the same byte layout (same names, same array
# lengths), so their fields sit at the same offsets.  One message is walked to find the
# offsets ("layout"); all messages of the same length are stacked into an (N, L) byte array;
# those whose length fields and names equal the template's are decoded with numpy views.
# Anything else (other layout, big-endian, malformed) goes through rosbags' decoder.

_U32 = struct.Struct("<I")
_MAX_TEMPLATES = 8  # layouts tried per message length before falling back to rosbags


@dataclass
class _Layout:
    checks: list[tuple[int, int]]  # byte ranges that must equal the template's
    arrays: list[tuple[int, int]]  # (offset, count) of each float64 sequence
    strings: list[list[str]]  # decoded string sequences of the template


def _align(pos: int, n: int) -> int:
    """Align a raw offset (CDR origin after the 4-byte encapsulation header)."""
    return 4 + ((pos - 4 + n - 1) & -n)


def _walk(raw: bytes, steps: Sequence[str]) -> _Layout | None:
    """Offsets of the fields of little-endian CDR ``raw`` laid out as ``steps``."""
    if raw[:2] != b"\x00\x01":
        return None
    lay = _Layout([], [], [])
    pos = 4
    try:
        for step in steps:
            if step in ("time", "duration"):
                pos = _align(pos, 4) + 8
            elif step == "string":
                pos = _align(pos, 4)
                (n,) = _U32.unpack_from(raw, pos)
                lay.checks.append((pos, pos + 4))
                pos += 4 + n
            elif step == "strings":
                pos = _align(pos, 4)
                (count,) = _U32.unpack_from(raw, pos)
                lay.checks.append((pos, pos + 4))
                pos += 4
                names = []
                for _ in range(count):
                    pos = _align(pos, 4)
                    (n,) = _U32.unpack_from(raw, pos)
                    if n < 1 or pos + 4 + n > len(raw):
                        return None
                    lay.checks.append((pos, pos + 4 + n))
                    names.append(raw[pos + 4:pos + 3 + n].decode())
                    pos += 4 + n
                lay.strings.append(names)
            elif step == "one":
                pos = _align(pos, 4)
                (count,) = _U32.unpack_from(raw, pos)
                if count != 1:
                    return None
                lay.checks.append((pos, pos + 4))
                pos += 4
            elif step == "f64s":
                pos = _align(pos, 4)
                (count,) = _U32.unpack_from(raw, pos)
                lay.checks.append((pos, pos + 4))
                pos += 4
                if count:
                    pos = _align(pos, 8)
                lay.arrays.append((pos, count))
                pos += 8 * count
            else:  # pragma: no cover - programming error
                raise AssertionError(step)
    except (struct.error, UnicodeDecodeError):
        return None
    return lay if pos <= len(raw) else None


def batches(datas: Sequence[bytes], steps: Sequence[str]
             ) -> list[tuple[np.ndarray, _Layout, np.ndarray]]:
    """Groups ``(indices, layout, rows)`` of messages sharing one layout; rows: (k, L) uint8."""
    by_len: dict[int, list[int]] = {}
    for i, d in enumerate(datas):
        by_len.setdefault(len(d), []).append(i)
    out = []
    for length, members in by_len.items():
        idx = np.asarray(members, dtype=np.int64)
        rows = np.frombuffer(b"".join(datas[i] for i in members), dtype=np.uint8)
        rows = rows.reshape(idx.size, length)
        for _ in range(_MAX_TEMPLATES):
            if not idx.size:
                break
            lay = _walk(datas[idx[0]], steps)
            if lay is None:
                idx, rows = idx[1:], rows[1:]
                continue
            ok = np.ones(idx.size, dtype=bool)
            for a, b in [(0, 4), *lay.checks]:
                ok &= (rows[:, a:b] == rows[0, a:b]).all(axis=1)
            out.append((idx[ok], lay, rows[ok]))
            idx, rows = idx[~ok], rows[~ok]
    return out


def stamps(rows: np.ndarray) -> np.ndarray:
    sec = np.ascontiguousarray(rows[:, 4:8]).view("<i4").reshape(-1).astype(np.int64)
    nsec = np.ascontiguousarray(rows[:, 8:12]).view("<u4").reshape(-1).astype(np.int64)
    return sec * 1_000_000_000 + nsec


def f64_block(rows: np.ndarray, offset: int, count: int) -> np.ndarray:
    return np.ascontiguousarray(rows[:, offset:offset + 8 * count]).view("<f8")


def put(out: np.ndarray, sel: np.ndarray | int, values: np.ndarray, bad: list[int]) -> None:
    """Write (k, n) ``values`` to rows ``sel`` of (N, n) ``out`` if n fits, else count bad."""
    n = out.shape[1]
    if values.shape[-1] == n:
        out[sel] = values
    else:
        bad[0] += 1 if np.ndim(sel) == 0 else int(np.size(sel))


JS_STEPS = ("time", "string", "strings", "f64s", "f64s", "f64s")
JT_STEPS = ("time", "string", "strings", "one", "f64s", "f64s", "f64s", "f64s", "duration")
