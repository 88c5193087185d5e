"""Reading a bag that was cut off mid-write (the robot lost power): its messages up to the last
whole one, without the index or summary a recorder writes when it closes.

* ROS 1 ``.bag``: the records read in order (bag header, chunks, connections, messages; chunks
  uncompressed, bz2 or lz4), stopping at the first record the file ends inside.
* ROS 2 sqlite3 (a ``.db3`` in the bag folder): its ``topics`` and ``messages`` tables read in
  timestamp order until the database stops answering.
* ROS 2 MCAP (a ``.mcap`` in the bag folder): the records read in order (schemas, channels,
  messages, chunks uncompressed, lz4 or zstd), stopping at the first the file ends inside.

:func:`recovered_messages` yields ``(topic, msgtype, timestamp, raw)`` in the file's order and
says in ``report`` how far it got.
"""

from __future__ import annotations

import bz2
import sqlite3
import struct
from pathlib import Path
from typing import Iterator

MCAP_MAGIC = b"\x89MCAP0\r\n"
ROS1_MAGIC = b"#ROSBAG V2.0\n"


class _Truncated(Exception):
    """The file ends inside a record."""


def _take(data: bytes, pos: int, n: int) -> tuple[bytes, int]:
    if pos + n > len(data):
        raise _Truncated
    return data[pos:pos + n], pos + n


def _ros2_type(name: str) -> str:
    """``sensor_msgs/Image`` (ROS 1) -> ``sensor_msgs/msg/Image``."""
    pkg, _, msg = name.partition("/")
    return name if "/msg/" in name else f"{pkg}/msg/{msg}"


# ---------------------------------------------------------------- ROS 1


def _ros1_header(data: bytes) -> dict[str, bytes]:
    fields, pos = {}, 0
    while pos < len(data):
        raw, pos = _take(data, pos, 4)
        field, pos = _take(data, pos, struct.unpack("<I", raw)[0])
        name, sep, value = field.partition(b"=")
        if not sep:
            raise _Truncated  # not a header field: the record is damaged
        fields[name.decode(errors="replace")] = value
    return fields


def _ros1_records(data: bytes, pos: int) -> Iterator[tuple[dict[str, bytes], bytes, int]]:
    """(header fields, data, position after it) of each whole record from ``pos``."""
    while pos < len(data):
        raw, pos = _take(data, pos, 4)
        header, pos = _take(data, pos, struct.unpack("<I", raw)[0])
        raw, pos = _take(data, pos, 4)
        body, pos = _take(data, pos, struct.unpack("<I", raw)[0])
        yield _ros1_header(header), body, pos


def _ros1_messages(path: Path, report: dict) -> Iterator[tuple[str, str, int, bytes]]:
    data = path.read_bytes()
    if not data.startswith(ROS1_MAGIC):
        raise ValueError(f"{path}: not a ROS 1 bag (no '#ROSBAG V2.0' line)")
    connections: dict[int, tuple[str, str]] = {}

    def handle(fields, body) -> Iterator[tuple[str, str, int, bytes]]:
        op = fields.get("op", b"\x00")[0]
        if op == 0x07:  # connection: topic in the header, type in the body's fields
            conn = struct.unpack("<I", fields["conn"])[0]
            info = _ros1_header(body)
            connections[conn] = (fields["topic"].decode(), _ros2_type(info["type"].decode()))
        elif op == 0x02:  # message data
            conn = struct.unpack("<I", fields["conn"])[0]
            sec, nsec = struct.unpack("<II", fields["time"])
            if conn in connections:
                topic, msgtype = connections[conn]
                yield topic, msgtype, sec * 1_000_000_000 + nsec, body

    pos = len(ROS1_MAGIC)
    first = True
    try:
        for fields, body, pos in _ros1_records(data, pos):
            op = fields.get("op", b"\x00")[0]
            if first and op != 0x03:
                raise ValueError(f"{path}: its first record is not a bag header")
            first = False
            if op == 0x05:  # chunk: its records inside, after decompression
                compression = fields.get("compression", b"none").decode()
                if compression == "bz2":
                    body = bz2.decompress(body)
                elif compression == "lz4":
                    import lz4.frame

                    body = lz4.frame.decompress(body)
                elif compression != "none":
                    raise ValueError(f"{path}: chunk compression {compression!r} is not none, bz2 or lz4")
                for inner, inner_body, _ in _ros1_records(body, 0):
                    yield from handle(inner, inner_body)
                report["read_to_byte"] = pos
            else:
                yield from handle(fields, body)
                report["read_to_byte"] = pos
    except _Truncated:
        if first:
            raise ValueError(f"{path}: ends inside its bag header record") from None
        report["truncated"] = True
    report["file_bytes"] = len(data)


# ---------------------------------------------------------------- ROS 2 sqlite3


def _sqlite_messages(db: Path, report: dict) -> Iterator[tuple[str, str, int, bytes]]:
    try:
        connection = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    except sqlite3.Error as err:
        raise ValueError(f"{db}: not a readable sqlite3 database ({err})") from None
    try:
        topics = {i: (name, kind) for i, name, kind in connection.execute("SELECT id, name, type FROM topics")}
        # in rowid order, the table's own (the order of recording): a scan streams rows up to the first
        # missing page, where a sort would need them all
        rows = connection.execute("SELECT topic_id, timestamp, data FROM messages ORDER BY id")
        while True:
            try:
                row = rows.fetchone()
            except sqlite3.DatabaseError as err:  # the pages after the cut
                report["truncated"] = True
                report["error"] = str(err)
                return
            if row is None:
                return
            topic_id, timestamp, raw = row
            if topic_id in topics:
                name, kind = topics[topic_id]
                yield name, kind, int(timestamp), bytes(raw)
    except sqlite3.DatabaseError as err:
        report["truncated"] = True
        report["error"] = str(err)
    finally:
        connection.close()


# ---------------------------------------------------------------- ROS 2 MCAP


def _string(data: bytes, pos: int) -> tuple[str, int]:
    raw, pos = _take(data, pos, 4)
    text, pos = _take(data, pos, struct.unpack("<I", raw)[0])
    return text.decode(), pos


def _mcap_records(data: bytes, pos: int) -> Iterator[tuple[int, bytes, int]]:
    while pos < len(data):
        head, pos = _take(data, pos, 9)
        op, length = head[0], struct.unpack("<Q", head[1:])[0]
        body, pos = _take(data, pos, length)
        yield op, body, pos


def _mcap_messages(path: Path, report: dict) -> Iterator[tuple[str, str, int, bytes]]:
    data = path.read_bytes()
    if not data.startswith(MCAP_MAGIC):
        raise ValueError(f"{path}: not an MCAP file")
    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, int]] = {}

    def handle(op: int, body: bytes) -> Iterator[tuple[str, str, int, bytes]]:
        if op == 0x03:  # schema: id, name, encoding, data
            sid = struct.unpack("<H", body[:2])[0]
            schemas[sid] = _string(body, 2)[0]
        elif op == 0x04:  # channel: id, schema id, topic, ...
            cid, sid = struct.unpack("<HH", body[:4])
            channels[cid] = (_string(body, 4)[0], sid)
        elif op == 0x05:  # message: channel, sequence, log time, publish time, data
            cid, _, log_time, _ = struct.unpack("<HIQQ", body[:22])
            if cid in channels and channels[cid][1] in schemas:
                topic, sid = channels[cid]
                yield topic, _ros2_type(schemas[sid]), log_time, body[22:]

    pos = len(MCAP_MAGIC)
    try:
        for op, body, pos in _mcap_records(data, pos):
            if op == 0x06:  # chunk: start, end, uncompressed size, crc, compression, records
                compression, at = _string(body, 28)
                size = struct.unpack("<Q", body[at:at + 8])[0]
                records = body[at + 8:at + 8 + size]
                if compression == "zstd":
                    try:
                        from compression import zstd
                    except ImportError:
                        from backports import zstd
                    records = zstd.decompress(records)
                elif compression == "lz4":
                    import lz4.frame

                    records = lz4.frame.decompress(records)
                elif compression:
                    raise ValueError(f"{path}: chunk compression {compression!r} is not lz4 or zstd")
                for inner_op, inner, _ in _mcap_records(records, 0):
                    yield from handle(inner_op, inner)
            elif op == 0x0F:  # data end: what follows is the summary
                break
            else:
                yield from handle(op, body)
            report["read_to_byte"] = pos
    except _Truncated:
        report["truncated"] = True
    report["file_bytes"] = len(data)


def recovered_messages(path: str | Path, report: dict) -> Iterator[tuple[str, str, int, bytes]]:
    """The whole messages of a bag whose index, summary or metadata is missing; ``report`` gets
    ``storage``, ``file`` and, when the file ends inside a record, ``truncated``."""
    path = Path(path)
    if path.is_file() and path.suffix == ".bag":
        report.update(storage="rosbag1", file=str(path))
        yield from _ros1_messages(path, report)
        return
    if path.is_file() and path.suffix == ".mcap":
        files, storage = [path], "mcap"
    elif path.is_dir():
        files = sorted(path.glob("*.mcap")) or sorted(path.glob("*.db3"))
        storage = "mcap" if files and files[0].suffix == ".mcap" else "sqlite3"
    else:
        files, storage = [], ""
    if not files:
        raise ValueError(f"{path}: no .bag, .mcap or .db3 file to read")
    report.update(storage=f"rosbag2-{storage}", file=", ".join(str(f) for f in files))
    for f in files:
        yield from (_mcap_messages(f, report) if storage == "mcap" else _sqlite_messages(f, report))
