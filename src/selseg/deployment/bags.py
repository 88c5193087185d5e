"""Robot logs in and out: camera frames read from ROS 1 bags and ROS 2 bags (sqlite3 or MCAP
storage), and selseg's outputs written as a bag of the same kind, every message stamped as the
frame it came from. Pure Python through ``rosbags`` (no ROS installation).

Read: ``sensor_msgs/Image`` in rgb8, bgr8, rgba8, bgra8 and mono8 (any row padding), and
``sensor_msgs/CompressedImage`` in jpeg and png; any other encoding (bayer, 16-bit, ...) is an
error naming it. Written, per input topic T (see :data:`OUTPUT_TOPICS`): ``T/selseg/labels``
(mono8 train ids), ``T/selseg/score`` (32FC1 rejection score), ``T/selseg/rejected`` (mono8,
255 = rejected) and ``T/selseg/overlay/compressed`` (jpeg), each with the input message's
header (stamp, frame_id) and the input's receive time in the bag.
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np
from PIL import Image

from selseg.errors import InputFileError
from selseg.limits import oversize

BAG_FORMATS = ("rosbag1", "rosbag2-sqlite3", "rosbag2-mcap")
IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
RAW_ENCODINGS = {"rgb8": (3, (0, 1, 2)), "bgr8": (3, (2, 1, 0)), "rgba8": (4, (0, 1, 2)), "bgra8": (4, (2, 1, 0)),
                 "mono8": (1, (0, 0, 0))}
OUTPUT_TOPICS = {"labels": "selseg/labels", "score": "selseg/score", "rejected": "selseg/rejected",
                 "overlay": "selseg/overlay/compressed"}


class BagError(InputFileError):
    """A bag (or a message in it) that selseg cannot read as camera frames; the message names
    the bag, the topic and what is wrong."""


def bag_format(path: str | Path) -> str:
    """``rosbag1`` (a ``.bag`` file), ``rosbag2-sqlite3`` or ``rosbag2-mcap`` (a ROS 2 bag folder
    with its ``metadata.yaml``, by its storage)."""
    path = Path(path)
    if not path.exists():
        raise BagError(f"{path}: bag not found")
    if path.is_file() and path.suffix == ".bag":
        return "rosbag1"
    if path.is_dir() and not (path / "metadata.yaml").is_file():
        # a ROS 2 bag whose recorder never closed it: no metadata.yaml yet (read by recovery)
        if any(path.glob("*.mcap")):
            return "rosbag2-mcap"
        if any(path.glob("*.db3")):
            return "rosbag2-sqlite3"
    if path.is_dir() and (path / "metadata.yaml").is_file():
        import yaml

        try:
            meta = yaml.safe_load((path / "metadata.yaml").read_text())
            storage = meta["rosbag2_bagfile_information"]["storage_identifier"]
        except (yaml.YAMLError, KeyError, TypeError) as err:
            raise BagError(f"{path / 'metadata.yaml'}: not a ROS 2 bag's metadata ({type(err).__name__}: {err})") from None
        if storage not in ("sqlite3", "mcap"):
            raise BagError(f"{path}: ROS 2 storage {storage!r} is not sqlite3 or mcap")
        return f"rosbag2-{storage}"
    raise BagError(f"{path}: not a bag: a ROS 1 bag is a .bag file, a ROS 2 bag a folder with metadata.yaml")


def typestore_for(fmt: str):
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS1_NOETIC if fmt == "rosbag1" else Stores.ROS2_HUMBLE)


@dataclass(frozen=True)
class BagFrame:
    """One camera frame of a bag: its topic, the bag's receive time (ns), the message header's
    stamp (sec, nanosec) and frame_id, the RGB pixels, and the message kind it came in."""

    topic: str
    timestamp: int
    stamp: tuple[int, int]
    frame_id: str
    rgb: np.ndarray  # [H, W, 3] uint8
    msgtype: str


def _open(path: Path):
    from rosbags.highlevel import AnyReader

    try:
        reader = AnyReader([path], default_typestore=typestore_for(bag_format(path)))
        reader.open()
    except BagError:
        raise
    except Exception as err:  # rosbags' own errors: a damaged or unindexed bag
        raise BagError(f"{path}: not a readable bag ({type(err).__name__}: {str(err).splitlines()[0][:200]})") from None
    return reader


def _recovery_note(path: Path, report: dict, count: int) -> str:
    where = (f" up to byte {report['read_to_byte']} of {report['file_bytes']}" if "read_to_byte" in report
             and "file_bytes" in report else "")
    return (f"{path}: cut off mid-write (no index, summary or metadata: the recorder did not close it); read "
            f"{count} whole messages{where}" + ("; the rest of the file is incomplete" if report.get("truncated")
                                               else ""))


def _messages(path: Path, topics: list[str] | None, warnings: list[str] | None = None):
    """(topic, msgtype, receive time, deserialized message) of the bag's messages on ``topics``
    (None: every image topic), in the file's order: through rosbags, or, for a bag cut off
    mid-write, :mod:`selseg.deployment.bag_recovery` (a note appended to ``warnings``)."""
    try:
        reader = _open(path)
    except BagError as err:
        if not _recoverable(path):
            raise
        yield from _recovered(path, topics, warnings, err)
        return
    try:
        connections = [c for c in reader.connections if (topics is None and c.msgtype in IMAGE_TYPES)
                       or (topics is not None and c.topic in topics)]
        for i, (connection, timestamp, raw) in enumerate(reader.messages(connections=connections)):
            where = f"{path}: {connection.topic} message {i} (t={timestamp})"
            try:
                msg = reader.deserialize(raw, connection.msgtype)
            except Exception as err:
                raise BagError(f"{where}: cannot be decoded ({type(err).__name__}: {err})") from None
            yield connection.topic, connection.msgtype, int(timestamp), msg, where
    finally:
        reader.close()


def _recoverable(path: Path) -> bool:
    return (path.is_file() and path.suffix == ".bag") or (path.is_dir() and (
        not (path / "metadata.yaml").is_file() or any(path.glob("*.mcap")) or any(path.glob("*.db3"))))


def _recovered(path: Path, topics, warnings, cause: BagError):
    from selseg.deployment.bag_recovery import recovered_messages

    fmt = bag_format(path)
    store = typestore_for(fmt)
    deserialize = store.deserialize_ros1 if fmt == "rosbag1" else store.deserialize_cdr
    report: dict = {}
    count = 0
    try:
        for i, (topic, msgtype, timestamp, raw) in enumerate(recovered_messages(path, report)):
            if (topics is None and msgtype not in IMAGE_TYPES) or (topics is not None and topic not in topics):
                continue
            where = f"{path}: {topic} message {i} (t={timestamp})"
            try:
                msg = deserialize(raw, msgtype)
            except Exception as err:
                raise BagError(f"{where}: cannot be decoded ({type(err).__name__}: {err})") from None
            count += 1
            yield topic, msgtype, timestamp, msg, where
    except ValueError as err:
        raise BagError(f"{cause} (and reading it record by record failed: {err})") from None
    if count == 0 and report.get("error"):
        raise BagError(f"{path}: cut off mid-write, and its {report['storage']} file is damaged before its first "
                       f"message ({report['error']}): nothing of it can be read")
    if warnings is not None:
        warnings.append(_recovery_note(path, report, count))


def image_topics(path: str | Path) -> dict[str, tuple[str, int]]:
    """The bag's image topics: topic -> (message type, message count); a bag cut off
    mid-write counts its whole messages."""
    path = Path(path)
    try:
        reader = _open(path)
    except BagError:
        if not _recoverable(path):
            raise
        from selseg.deployment.bag_recovery import recovered_messages

        out: dict[str, tuple[str, int]] = {}
        try:  # counted from the records, nothing deserialized (read_frames decodes them once)
            for topic, msgtype, _, _ in recovered_messages(path, {}):
                if msgtype in IMAGE_TYPES:
                    kind, count = out.get(topic, (msgtype, 0))
                    out[topic] = (kind, count + 1)
        except ValueError as err:
            raise BagError(f"{path}: not a readable bag (reading it record by record failed: {err})") from None
        if not out:  # a damaged file: say why, as reading it would
            list(_messages(path, None))
        return out
    try:
        out = {}
        for c in reader.connections:
            if c.msgtype in IMAGE_TYPES:
                kind, count = out.get(c.topic, (c.msgtype, 0))
                out[c.topic] = (kind, count + c.msgcount)
        return out
    finally:
        reader.close()


def _describe(topics: dict[str, tuple[str, int]]) -> str:
    return ", ".join(f"{t} ({k.rsplit('/', 1)[-1]}, {n} messages)" for t, (k, n) in sorted(topics.items())) or "none"


def check_topics(path: str | Path, topics: list[str]) -> dict[str, tuple[str, int]]:
    """The asked topics' (type, count); a missing or non-image topic is a BagError listing the
    bag's image topics with their message counts."""
    found = image_topics(path)
    missing = [t for t in topics if t not in found]
    if missing:
        raise BagError(f"{path}: no image topic {', '.join(missing)}; its image topics: {_describe(found)}")
    return {t: found[t] for t in topics}


def decode(msg, msgtype: str, where: str) -> np.ndarray:
    """[H, W, 3] uint8 RGB of an Image or CompressedImage message; ``where`` names it in errors."""
    if msgtype == "sensor_msgs/msg/CompressedImage":
        fmt = str(msg.format).lower()
        if not any(k in fmt for k in ("jpeg", "jpg", "png")):
            raise BagError(f"{where}: compressed format {msg.format!r} is not jpeg or png")
        from selseg.data.image_io import open_image_bytes

        return open_image_bytes(bytes(msg.data), where)
    encoding = str(msg.encoding).lower()
    if encoding not in RAW_ENCODINGS:
        raise BagError(f"{where}: encoding {msg.encoding!r} cannot be read (selseg reads {', '.join(RAW_ENCODINGS)})")
    channels, order = RAW_ENCODINGS[encoding]
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    data = np.asarray(msg.data, dtype=np.uint8)
    if h <= 0 or w <= 0 or step < w * channels or data.size < h * step:
        raise BagError(f"{where}: {h}x{w} {encoding} with step {step} does not fit its {data.size} bytes")
    problem = oversize(h, w)
    if problem is not None:
        raise BagError(f"{where}: too large to decode: {problem}")
    rows = data[: h * step].reshape(h, step)[:, : w * channels].reshape(h, w, channels)
    return np.ascontiguousarray(rows[:, :, list(order)])


def read_frames(path: str | Path, topics: list[str], warnings: list[str] | None = None) -> Iterator[BagFrame]:
    """The frames of ``topics`` in the bag's order of receive time; a bag cut off mid-write is
    read to its last whole message and says so in ``warnings``."""
    path = Path(path)
    check_topics(path, topics)
    for topic, msgtype, timestamp, msg, where in _messages(path, list(topics), warnings):
        yield BagFrame(topic, timestamp, (int(msg.header.stamp.sec), int(msg.header.stamp.nanosec)),
                       str(msg.header.frame_id), decode(msg, msgtype, where), msgtype)


class BagWriter:
    """Writes image messages into a new bag of format ``fmt`` (``BAG_FORMATS``)."""

    def __init__(self, path: str | Path, fmt: str) -> None:
        if fmt not in BAG_FORMATS:
            raise ValueError(f"bag format {fmt!r} must be one of {list(BAG_FORMATS)}")
        self.path, self.fmt = Path(path), fmt
        self.typestore = typestore_for(fmt)
        if fmt == "rosbag1":
            from rosbags.rosbag1 import Writer

            self._writer = Writer(self.path)
        else:
            from rosbags.rosbag2 import StoragePlugin, Writer

            plugin = StoragePlugin.MCAP if fmt == "rosbag2-mcap" else StoragePlugin.SQLITE3
            self._writer = Writer(self.path, version=9, storage_plugin=plugin)
        self._connections: dict[str, object] = {}

    def __enter__(self) -> "BagWriter":
        self._writer.open()
        return self

    def __exit__(self, *exc) -> None:
        self._writer.close()

    def _connection(self, topic: str, msgtype: str):
        if topic not in self._connections:
            self._connections[topic] = self._writer.add_connection(topic, msgtype, typestore=self.typestore)
        return self._connections[topic]

    def _header(self, stamp: tuple[int, int], frame_id: str):
        types = self.typestore.types
        time = types["builtin_interfaces/msg/Time"](sec=stamp[0], nanosec=stamp[1])
        if self.fmt == "rosbag1":
            return types["std_msgs/msg/Header"](seq=0, stamp=time, frame_id=frame_id)
        return types["std_msgs/msg/Header"](stamp=time, frame_id=frame_id)

    def _write(self, topic: str, msgtype: str, msg, timestamp: int) -> None:
        serialize = self.typestore.serialize_ros1 if self.fmt == "rosbag1" else self.typestore.serialize_cdr
        self._writer.write(self._connection(topic, msgtype), timestamp, serialize(msg, msgtype))

    def write_image(self, topic: str, timestamp: int, stamp: tuple[int, int], frame_id: str, pixels: np.ndarray,
                    encoding: str) -> None:
        """A raw Image: ``mono8`` / ``rgb8`` uint8, or ``32FC1`` float32."""
        pixels = np.ascontiguousarray(pixels)
        h, w = pixels.shape[:2]
        channels = 1 if pixels.ndim == 2 else pixels.shape[2]
        msg = self.typestore.types["sensor_msgs/msg/Image"](
            header=self._header(stamp, frame_id), height=h, width=w, encoding=encoding, is_bigendian=0,
            step=w * channels * pixels.dtype.itemsize, data=pixels.reshape(-1).view(np.uint8))
        self._write(topic, "sensor_msgs/msg/Image", msg, timestamp)

    def write_compressed(self, topic: str, timestamp: int, stamp: tuple[int, int], frame_id: str, rgb: np.ndarray,
                         fmt: str = "jpeg") -> None:
        buffer = io.BytesIO()
        Image.fromarray(rgb).save(buffer, format="JPEG" if fmt == "jpeg" else "PNG", quality=90)
        msg = self.typestore.types["sensor_msgs/msg/CompressedImage"](
            header=self._header(stamp, frame_id), format=fmt, data=np.frombuffer(buffer.getvalue(), dtype=np.uint8))
        self._write(topic, "sensor_msgs/msg/CompressedImage", msg, timestamp)

    def copy_frame(self, frame: BagFrame) -> None:
        """An input frame again, on its own topic (``--copy-input``): raw frames as rgb8 Images,
        compressed ones as jpeg."""
        if frame.msgtype == "sensor_msgs/msg/CompressedImage":
            self.write_compressed(frame.topic, frame.timestamp, frame.stamp, frame.frame_id, frame.rgb)
        else:
            self.write_image(frame.topic, frame.timestamp, frame.stamp, frame.frame_id, frame.rgb, "rgb8")


def output_topic(topic: str, what: str) -> str:
    return f"{topic.rstrip('/')}/{OUTPUT_TOPICS[what]}"
