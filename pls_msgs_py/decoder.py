"""Joint states decoded at a bounded cost per message.

:func:`pls_msgs_py.convert.joint_state_sample` looks every name of a message up, each time: a
driver that publishes 5,000 other joints beside the arm's six pays for 5,000 names per message.
:class:`JointStateDecoder` works out once per list of names where the arm's joints are (or why
the message is refused) and keeps that for the next messages with the same names: per message
it compares the names with the cached list (no allocation) and picks the arm's values by index.
Same results and errors as ``joint_state_sample(..., strict=True)``.
"""

from __future__ import annotations

import math
import struct
import threading
from typing import Any, Sequence

import numpy as np

from .convert import JointSample, misnamed_arm_joints, prefixed, stamp_to_s
from .errors import MessageError, NonFiniteError, UnknownJointError

__all__ = ["JointStateDecoder"]

_SHOWN_NAMES = 20  # names quoted in an error about a message; the rest are counted


def _names_text(names: Sequence[str]) -> str:
    if len(names) <= _SHOWN_NAMES:
        return str(list(names))
    return f"{list(names[:_SHOWN_NAMES])} and {len(names) - _SHOWN_NAMES} more"


class _Layout:
    """Where the wanted joints are in one list of names, or the error that refuses it."""

    __slots__ = ("names", "index", "error", "misnamed", "cdr", "cdr_mask", "cdr_masked")

    def __init__(self, names: list[str], index: list[int] | None, error: tuple[type, str] | None,
                 misnamed: bool = False):
        self.names = names
        self.index = index
        self.error = error
        self.misnamed = misnamed  # refused before the array lengths are looked at
        self.cdr: bytes | None = None  # the names as serialized (CDR), for :meth:`JointStateDecoder.decode_cdr`
        self.cdr_mask: np.ndarray | None = None  # 0 on the padding bytes (a serializer may leave them unset)
        self.cdr_masked: np.ndarray | None = None


class JointStateDecoder:
    """Decode ``sensor_msgs/JointState`` messages (rclpy or rosbags objects, duck-typed) into
    :class:`JointSample` of ``joint_names`` (with ``tf_prefix``). Keeps the layouts of the last
    ``cache_size`` lists of names. Thread-safe."""

    def __init__(self, joint_names: Sequence[str], tf_prefix: str = "", what: str = "joint_states",
                 cache_size: int = 4):
        self.joint_names = tuple(joint_names)
        self.tf_prefix = tf_prefix
        self.names = prefixed(self.joint_names, tf_prefix)
        self.what = what
        self.cache_size = max(1, int(cache_size))
        self._cache: list[_Layout] = []
        self._lock = threading.Lock()
        self.layouts_built = 0  # how many lists of names were looked up in full

    def _layout(self, msg_names: Any) -> _Layout:
        names = msg_names if type(msg_names) is list else list(msg_names)
        with self._lock:
            for k, lay in enumerate(self._cache):
                if len(lay.names) == len(names) and lay.names == names:
                    if k:
                        self._cache.insert(0, self._cache.pop(k))
                    return lay
        lay = self._build(list(names))
        with self._lock:
            self._cache.insert(0, lay)
            del self._cache[self.cache_size:]
            self.layouts_built += 1
        return lay

    def _build(self, names: list[str]) -> _Layout:
        what = self.what
        bad = misnamed_arm_joints(names, self.names, self.tf_prefix)
        if bad:
            return _Layout(names, None, (UnknownJointError, f"{what}: unknown joint(s) {bad} of this arm; "
                                                             f"expected {list(self.names)}"), misnamed=True)
        lookup: dict[str, int] = {}
        for i, n in enumerate(names):
            if n in lookup:
                return _Layout(names, None, (MessageError, f"{what}: joint {n!r} appears twice"))
            lookup[n] = i
        missing = [n for n in self.names if n not in lookup]
        if missing:
            return _Layout(names, None, (UnknownJointError, f"{what}: missing joint(s) {missing}; the message has "
                                                            f"{_names_text(names)}"))
        return _Layout(names, [lookup[n] for n in self.names], None)

    def decode(self, msg: Any) -> JointSample:
        """The arm's positions, velocities (None when the message carries none or a velocity
        array of the wrong length) and header stamp; raises the typed errors of
        :func:`pls_msgs_py.joint_state_sample` (strict)."""
        lay = self._layout(msg.name)
        n = len(lay.names)
        if lay.misnamed:
            raise lay.error[0](lay.error[1])
        pos = msg.position
        if len(pos) != n:
            raise MessageError(f"{self.what}: {n} names but {len(pos)} position values")
        if lay.error is not None:
            raise lay.error[0](lay.error[1])
        q = np.array([pos[i] for i in lay.index], dtype=float)
        if not np.all(np.isfinite(q)):
            bad = [nm for nm, v in zip(self.names, q) if not math.isfinite(v)]
            raise NonFiniteError(f"{self.what}: position of {bad} is not finite: {q.tolist()}")
        vel = msg.velocity
        v = None
        if len(vel) == n and n:
            v = np.array([vel[i] for i in lay.index], dtype=float)
            if not np.all(np.isfinite(v)):
                bad = [nm for nm, x in zip(self.names, v) if not math.isfinite(x)]
                raise NonFiniteError(f"{self.what}: velocity of {bad} is not finite: {v.tolist()}")
        return JointSample(stamp_to_s(msg.header.stamp), q, v)

    # -- serialized messages ------------------------------------------------------------------------
    def decode_cdr(self, raw: bytes) -> JointSample | None:
        """As :meth:`decode`, for a serialized (CDR) message as a raw subscription receives it:
        the names are compared byte for byte with the cached ones (in place; where the serializer
        left other bytes in the padding between names, one masked comparison), the arm's values
        read at their offsets; no Python object per name. None when the encoding is not plain
        little- or big-endian CDR (then deserialize and :meth:`decode`)."""
        raw = bytes(raw) if not isinstance(raw, bytes) else raw
        if len(raw) < 4 or raw[0] != 0 or raw[1] not in (0, 1):
            return None
        e = "<" if raw[1] == 1 else ">"
        u32 = struct.Struct(e + "I")
        try:
            sec, nsec = struct.unpack_from(e + "iI", raw, 4)
            o = 12 + 4 + u32.unpack_from(raw, 12)[0]  # frame_id
            o = (o + 3) & ~3
            start = o
            lay = None
            with self._lock:
                cache = list(self._cache)
            for k, cand in enumerate(cache):
                # the same bytes; or, where the serializer left other garbage in the padding
                # between the names, the same bytes outside it (one vectorized comparison)
                if cand.cdr is not None and (raw.startswith(cand.cdr, start) or (
                        len(raw) - start >= len(cand.cdr) and np.array_equal(
                            np.frombuffer(raw, np.uint8, len(cand.cdr), start) & cand.cdr_mask, cand.cdr_masked))):
                    lay = cand
                    if k:
                        with self._lock:
                            if cand in self._cache:
                                self._cache.remove(cand)
                                self._cache.insert(0, cand)
                    break
            if lay is None:
                count = u32.unpack_from(raw, o)[0]
                o += 4
                names = []
                pads = []
                for _ in range(count):
                    a = (o + 3) & ~3
                    if a > o:
                        pads.append((o, a))
                    o = a
                    n = u32.unpack_from(raw, o)[0]
                    if n == 0 or o + 4 + n > len(raw):
                        return None
                    names.append(raw[o + 4:o + 3 + n].decode("utf-8"))
                    o += 4 + n
                lay = self._build(names)
                lay.cdr = raw[start:o]
                mask = np.full(o - start, 0xFF, dtype=np.uint8)
                for a, b in pads:
                    mask[a - start:b - start] = 0
                lay.cdr_mask = mask
                lay.cdr_masked = np.frombuffer(lay.cdr, np.uint8) & mask
                with self._lock:
                    self._cache.insert(0, lay)
                    del self._cache[self.cache_size:]
                    self.layouts_built += 1
            o = start + len(lay.cdr)
            n_names = len(lay.names)
            if lay.misnamed:
                raise lay.error[0](lay.error[1])
            o = (o + 3) & ~3
            n_pos = u32.unpack_from(raw, o)[0]
            if n_pos != n_names:
                raise MessageError(f"{self.what}: {n_names} names but {n_pos} position values")
            if lay.error is not None:
                raise lay.error[0](lay.error[1])
            o += 4
            if n_pos:
                o = 4 + ((o - 4 + 7) & ~7)  # CDR aligns to the start of the data, after its 4-byte header
            if o + 8 * n_pos + 4 > len(raw):
                return None
            d = struct.Struct(e + "d")
            q = np.array([d.unpack_from(raw, o + 8 * i)[0] for i in lay.index], dtype=float)
            o += 8 * n_pos
            n_vel = u32.unpack_from(raw, o)[0]
            o += 4
            v = None
            if n_vel == n_names and n_vel:
                o = 4 + ((o - 4 + 7) & ~7)
                if o + 8 * n_vel > len(raw):
                    return None
                v = np.array([d.unpack_from(raw, o + 8 * i)[0] for i in lay.index], dtype=float)
        except (struct.error, UnicodeDecodeError):
            return None
        if not np.all(np.isfinite(q)):
            bad = [nm for nm, x in zip(self.names, q) if not math.isfinite(x)]
            raise NonFiniteError(f"{self.what}: position of {bad} is not finite: {q.tolist()}")
        if v is not None and not np.all(np.isfinite(v)):
            bad = [nm for nm, x in zip(self.names, v) if not math.isfinite(x)]
            raise NonFiniteError(f"{self.what}: velocity of {bad} is not finite: {v.tolist()}")
        return JointSample(float(sec) + 1e-9 * float(nsec), q, v)
