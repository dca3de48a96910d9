"""Raw take: the next serialized message of an rcl subscription *and* its publisher's GID.

The recorder needs both the CDR bytes (written to the bag as they are, nothing is
deserialized on the hot path) and the publisher's GID (whose message it is,
:mod:`redres_recorder.identity`). rclpy gives no GID with a message, so
:class:`RawTaker` calls ``rcl_take_serialized_message`` of librcl through :mod:`ctypes`,
which fills an ``rmw_message_info_t`` with ``publisher_gid`` (why not rclpy's own
MessageInfo: docs/notes/ros-transport.md, "The recorder's raw take").

The structures mirror ``rmw/types.h`` and ``rcutils/types/uint8_array.h`` of the installed
Jazzy (``RMW_GID_STORAGE_SIZE`` 16). The libraries are the copies rclpy has already loaded
(:func:`_loaded_library`), so that rcl's state and allocator are the ones the subscriptions
were created with.
"""

from __future__ import annotations

import ctypes
import os
from pathlib import Path


class _Allocator(ctypes.Structure):
    _fields_ = [("allocate", ctypes.c_void_p), ("deallocate", ctypes.c_void_p),
                ("reallocate", ctypes.c_void_p), ("zero_allocate", ctypes.c_void_p),
                ("state", ctypes.c_void_p)]


class _Uint8Array(ctypes.Structure):
    _fields_ = [("buffer", ctypes.POINTER(ctypes.c_uint8)), ("buffer_length", ctypes.c_size_t),
                ("buffer_capacity", ctypes.c_size_t), ("allocator", _Allocator)]


class _Gid(ctypes.Structure):
    _fields_ = [("implementation_identifier", ctypes.c_char_p),
                ("data", ctypes.c_uint8 * 16)]


class _MessageInfo(ctypes.Structure):
    _fields_ = [("source_timestamp", ctypes.c_int64), ("received_timestamp", ctypes.c_int64),
                ("publication_sequence_number", ctypes.c_uint64),
                ("reception_sequence_number", ctypes.c_uint64),
                ("publisher_gid", _Gid), ("from_intra_process", ctypes.c_bool)]


class _ErrorString(ctypes.Structure):
    _fields_ = [("str", ctypes.c_char * 1024)]


_RCL_RET_OK = 0
_RCL_RET_SUBSCRIPTION_TAKE_FAILED = 401


def _loaded_library(name: str) -> ctypes.CDLL:
    """``name`` as already loaded into this process by rclpy (same copy, same state), else
    as the dynamic loader finds it."""
    import rclpy.impl.implementation_singleton  # noqa: F401  (loads librcl, librcutils)

    try:
        maps = Path("/proc/self/maps").read_text(encoding="utf-8", errors="replace")
    except OSError:
        maps = ""
    for line in maps.splitlines():
        path = line.split()[-1] if line.count(" ") >= 5 else ""
        if os.path.basename(path) == name:
            return ctypes.CDLL(path)
    return ctypes.CDLL(name)


class RawTaker:
    """Takes serialized messages and their publisher GIDs from rcl subscriptions.

    One reusable serialized-message buffer (grown by the rmw as needed) and one message-info
    struct; :meth:`take` copies the bytes out.
    """

    def __init__(self) -> None:
        rcl = _loaded_library("librcl.so")
        rcutils = _loaded_library("librcutils.so")
        self._take = rcl.rcl_take_serialized_message
        self._take.argtypes = [ctypes.c_void_p, ctypes.POINTER(_Uint8Array),
                               ctypes.POINTER(_MessageInfo), ctypes.c_void_p]
        self._take.restype = ctypes.c_int
        rcutils.rcutils_get_default_allocator.restype = _Allocator
        rcutils.rcutils_get_default_allocator.argtypes = []
        rcutils.rcutils_uint8_array_init.argtypes = [ctypes.POINTER(_Uint8Array),
                                                     ctypes.c_size_t,
                                                     ctypes.POINTER(_Allocator)]
        rcutils.rcutils_uint8_array_init.restype = ctypes.c_int
        rcutils.rcutils_uint8_array_fini.argtypes = [ctypes.POINTER(_Uint8Array)]
        rcutils.rcutils_uint8_array_fini.restype = ctypes.c_int
        rcutils.rcutils_get_error_string.argtypes = []
        rcutils.rcutils_get_error_string.restype = _ErrorString
        rcutils.rcutils_reset_error.argtypes = []
        rcutils.rcutils_reset_error.restype = None
        self._rcutils = rcutils
        self._allocator = rcutils.rcutils_get_default_allocator()
        self._buf = _Uint8Array()
        if rcutils.rcutils_uint8_array_init(ctypes.byref(self._buf), 4096,
                                            ctypes.byref(self._allocator)) != 0:
            raise RuntimeError(f"cannot allocate a serialized message: {self._error()}")
        self._ready = True
        self._info = _MessageInfo()
        self._buf_ref = ctypes.byref(self._buf)
        self._info_ref = ctypes.byref(self._info)
        self._gid_addr = (ctypes.addressof(self._info) + _MessageInfo.publisher_gid.offset
                          + _Gid.data.offset)

    def _error(self) -> str:
        text = self._rcutils.rcutils_get_error_string().str.decode(errors="replace")
        self._rcutils.rcutils_reset_error()
        return text

    def take(self, subscription_pointer: int) -> tuple[bytes, bytes] | None:
        """The next message of the rcl subscription at ``subscription_pointer`` as
        (CDR bytes, publisher GID [16 bytes]), or None if none is waiting.

        Raises:
            RuntimeError: rcl failed (the message names rcl's error).
        """
        ret = self._take(subscription_pointer, self._buf_ref, self._info_ref, None)
        if ret == _RCL_RET_OK:
            buf = self._buf
            return (ctypes.string_at(buf.buffer, buf.buffer_length),
                    ctypes.string_at(self._gid_addr, 16))
        if ret == _RCL_RET_SUBSCRIPTION_TAKE_FAILED:
            return None
        raise RuntimeError(f"rcl_take_serialized_message failed ({ret}): {self._error()}")

    def close(self) -> None:
        """Free the buffer (idempotent)."""
        if self._ready:
            self._ready = False
            self._rcutils.rcutils_uint8_array_fini(ctypes.byref(self._buf))
