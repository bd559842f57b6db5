"""rosbag2 bags (MCAP, bag version 9, readable by Jazzy's ``ros2 bag``) read and written with
rosbags, without ROS: :func:`read_bag` (every message, deserialized), :func:`read_bag_checked`
(also truncated or partly corrupt bags: the readable records, and a :class:`BagRecordError`
naming the file and record for each one that is not), :func:`raw_messages`, :func:`deserialize`,
:func:`open_writer`. The recorder and the player are in :mod:`pls_planner.ros.bags`.
"""

from __future__ import annotations

import logging
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable

from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from .errors import PlsError

__all__ = ["read_bag", "read_bag_checked", "raw_messages", "deserialize", "typestore", "open_writer", "BagFileError",
           "BagRecordError"]

log = logging.getLogger("pls_planner.ros.bags")


_TYPESTORE = None


def typestore():
    global _TYPESTORE
    if _TYPESTORE is None:
        _TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
    return _TYPESTORE


def open_writer(path: str | Path) -> Writer:
    """An open MCAP rosbag2 writer (version 9) at ``path`` (must not exist)."""
    w = Writer(Path(path), version=9, storage_plugin=StoragePlugin.MCAP)
    w.open()
    return w


class BagFileError(PlsError, ValueError):
    """A bag cannot be read, or holds records that cannot; names the file and the record."""


@dataclass(frozen=True)
class BagRecordError:
    """A record of a bag that could not be read: the file, which record, its topic, why."""

    path: str
    record: str
    topic: str
    reason: str

    def __str__(self) -> str:
        return f"{self.path}: {self.record}" + (f" on {self.topic}" if self.topic else "") + f": {self.reason}"


def _mcap_files(path: Path) -> list[Path]:
    return [path] if path.is_file() else sorted(path.glob("*.mcap"))


def _scan_mcap(path: Path, want: set[str] | None, errors: list[BagRecordError]) -> list[tuple[int, str, str, bytes]]:
    """The message records of an MCAP file read front to back without its summary (what a
    truncated file still holds): (log time [ns], topic, type, CDR bytes). The first unreadable
    record ends the scan (its offset and reason go into ``errors``)."""
    data = path.read_bytes()
    out: list[tuple[int, str, str, bytes]] = []
    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, int]] = {}

    def string(buf: bytes, i: int) -> tuple[str, int]:
        n = struct.unpack_from("<I", buf, i)[0]
        if i + 4 + n > len(buf):
            raise ValueError("string runs past the record")
        return buf[i + 4:i + 4 + n].decode("utf-8"), i + 4 + n

    def records(buf: bytes, start: int, where: str) -> None:
        i, k = start, 0
        while i < len(buf):
            if len(buf) - i < 9:
                if buf[i:] != b"\x89MCAP0\r\n"[:len(buf) - i]:
                    errors.append(BagRecordError(str(path), f"{where}record {k} at byte {i}", "", "truncated record header"))
                return
            op = buf[i]
            n = struct.unpack_from("<Q", buf, i + 1)[0]
            body = buf[i + 9:i + 9 + n]
            if len(body) < n:
                errors.append(BagRecordError(str(path), f"{where}record {k} at byte {i}", "",
                                             f"truncated: {len(body)} of {n} bytes"))
                if op == 0x06 and len(body) > 40:  # an uncompressed chunk cut short: its complete records
                    try:
                        comp, j = string(body, 28)
                        if not comp:
                            records(body[j + 8:], 0, f"truncated chunk at byte {i}: ")
                    except Exception:  # noqa: BLE001
                        pass
                return
            try:
                if op == 0x03:
                    sid = struct.unpack_from("<H", body, 0)[0]
                    schemas[sid] = string(body, 2)[0]
                elif op == 0x04:
                    cid, sid = struct.unpack_from("<HH", body, 0)
                    channels[cid] = (string(body, 4)[0], sid)
                elif op == 0x05:
                    cid, _seq, t_ns, _pub = struct.unpack_from("<HIQQ", body, 0)
                    topic, sid = channels[cid]
                    if want is None or topic in want:
                        out.append((t_ns, topic, schemas[sid], bytes(body[22:])))
                elif op == 0x06:
                    comp, j = string(body, 28)
                    m = struct.unpack_from("<Q", body, j)[0]
                    inner = body[j + 8:j + 8 + m]
                    if comp == "zstd":
                        import zstandard

                        inner = zstandard.ZstdDecompressor().decompress(inner, max_output_size=struct.unpack_from("<Q", body, 16)[0])
                    elif comp == "lz4":
                        import lz4.frame

                        inner = lz4.frame.decompress(inner)
                    elif comp:
                        raise ValueError(f"unknown chunk compression {comp!r}")
                    records(inner, 0, f"chunk at byte {i}: ")
            except Exception as exc:  # noqa: BLE001 - a corrupt record: name it, keep scanning
                errors.append(BagRecordError(str(path), f"{where}record {k} at byte {i} (opcode {op:#04x})", "",
                                             f"{type(exc).__name__}: {exc}"))
            i += 9 + n
            k += 1

    if not data.startswith(b"\x89MCAP0\r\n"):
        errors.append(BagRecordError(str(path), "file start", "", "not an MCAP file (bad magic)"))
        return out
    records(data, 8, "")
    return out


def raw_messages(path: str | Path, topics: Iterable[str] | None = None,
                 errors: list[BagRecordError] | None = None) -> list[tuple[int, str, str, bytes]]:
    """(receipt time [ns], topic, type, CDR bytes) of every message of the bag, in time order.
    A bag rosbags cannot open (no metadata.yaml, a truncated or corrupt file) is scanned record
    by record; what cannot be read goes into ``errors`` (None: :class:`BagFileError`)."""
    p = Path(path)
    want = set(topics) if topics is not None else None
    errs: list[BagRecordError] = []
    out: list[tuple[int, str, str, bytes]] = []
    try:
        with Reader(p) as reader:
            conns = [c for c in reader.connections if want is None or c.topic in want]
            for conn, t_ns, raw in reader.messages(connections=conns):
                out.append((t_ns, conn.topic, conn.msgtype, bytes(raw)))
    except Exception as exc:  # noqa: BLE001 - rosbags raises several types; recover what is there
        files = _mcap_files(p) if p.exists() else []
        if not files:
            errs.append(BagRecordError(str(p), "bag", "", f"cannot open ({type(exc).__name__}: {exc}); no .mcap file"))
        else:
            log.warning("bag %s: %s: %s; scanning its MCAP records", p, type(exc).__name__, exc)
            out = []
            for f in files:
                out += _scan_mcap(f, want, errs)
    out.sort(key=lambda m: m[0])
    if errors is None and errs:
        raise BagFileError(f"{errs[0]}" + (f" (and {len(errs) - 1} more)" if len(errs) > 1 else ""))
    if errors is not None:
        errors.extend(errs)
    return out


def read_bag_checked(path: str | Path, topics: Iterable[str] | None = None
                     ) -> tuple[dict[str, list[tuple[int, Any]]], list[BagRecordError]]:
    """As :func:`read_bag`, for damaged bags: the readable messages and one
    :class:`BagRecordError` (file, record, topic, reason) per record that is not."""
    errors: list[BagRecordError] = []
    out: dict[str, list[tuple[int, Any]]] = {}
    counts: dict[str, int] = {}
    for t_ns, topic, msgtype, raw in raw_messages(path, topics, errors):
        k = counts[topic] = counts.get(topic, -1) + 1
        try:
            msg = deserialize(raw, msgtype)
        except Exception as exc:  # noqa: BLE001 - a corrupt message: name it, read the others
            errors.append(BagRecordError(str(path), f"message {k} (time {t_ns} ns)", topic, f"{type(exc).__name__}: {exc}"))
            continue
        out.setdefault(topic, []).append((t_ns, msg))
    return out, errors


def read_bag(path: str | Path, topics: Iterable[str] | None = None) -> dict[str, list[tuple[int, Any]]]:
    """topic -> [(receipt time [ns], message)], deserialized with the Jazzy typestore. Raises
    :class:`BagFileError` naming the file and the first bad record (see :func:`read_bag_checked`)."""
    out, errors = read_bag_checked(path, topics)
    if errors:
        raise BagFileError(f"{errors[0]}" + (f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""))
    return out


def deserialize(raw: bytes | memoryview, msgtype: str) -> Any:
    """CDR bytes -> rosbags message, ignoring trailing bytes after the message. rclpy's serializer
    (Fast CDR) leaves some bytes past the end of some messages (a JointState of 60 payload bytes
    comes out as 64 + 4, a JointTrajectory with 12 more), which ROS ignores but rosbags' strict
    size check (at most 3 bytes of padding) rejects."""
    from rosbags.serde import SerdeError

    ts = typestore()
    try:
        return ts.deserialize_cdr(raw, msgtype)
    except SerdeError as exc:
        if "size mismatch" not in str(exc):
            raise
    msgdef = ts.get_msgdef(msgtype)
    func = msgdef.deserialize_cdr_le if bool(bytes(raw[1:2]) == b"\x01") else msgdef.deserialize_cdr_be
    message, _pos = func(memoryview(bytes(raw))[4:], 0, msgdef.cls, ts)
    return message
