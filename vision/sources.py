"""Stereo pairs from recorded or live cameras: a folder of images, an MCAP file, a video device.

Every source yields :class:`StereoPair` values in time order, ready for
:meth:`merrow.vision.frontend.StereoFrontEnd.process`. The images must be rectified
(the front end's camera settings describe the rectified pair).

* **Folder** (:func:`read_folder`): either a ``stereo.csv`` with the header
  ``t,left,right`` (time in seconds, image paths relative to the folder), or the
  folders ``left/`` and ``right/`` holding images of the same file names whose stem is
  the capture time in integer nanoseconds (as EuRoC's ``cam0/data``). PNG or any
  format OpenCV reads; colour images are converted to grey.
* **MCAP** (:func:`read_mcap`): ``foxglove.RawImage`` (``mono8``, ``rgb8``, ``bgr8``)
  or ``foxglove.CompressedImage`` (PNG, JPEG) messages, protobuf- or JSON-encoded, on a
  left and a right topic; a left and a right image whose timestamps (the message's
  ``timestamp``, else its log time) agree within ``tolerance`` form a pair. The
  protobuf messages are decoded here from the wire format, without a protobuf runtime.
* **Video device** (:func:`read_video`): ``cv2.VideoCapture`` of a device index or a
  URL/file; stereo cameras that deliver both views side by side in one frame (most
  USB stereo cameras) are split down the middle, left half first. Timestamps come from
  the ``clock`` (``time.monotonic`` by default). Not exercised by the tests (no device).

:func:`write_folder` writes pairs in the folder layout (with ``stereo.csv``).
"""

from __future__ import annotations

import base64
import csv
import json
import time
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from merrow.types import StereoPair
from merrow.vision.frontend import grey

_NS = 1_000_000_000


def _read_image(path: Path) -> NDArray[np.uint8]:
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise ValueError(f"{path}: not an image OpenCV can read")
    return grey(np.asarray(image))


def read_folder(folder: str | Path) -> Iterator[StereoPair]:
    """Pairs of a folder (``stereo.csv``, else ``left/`` and ``right/`` named by nanoseconds), in time order."""
    root = Path(folder)
    index = root / "stereo.csv"
    entries: list[tuple[float, Path, Path]] = []
    if index.exists():
        with index.open(newline="") as handle:
            reader = csv.DictReader(handle)
            if reader.fieldnames is None or not {"t", "left", "right"} <= set(reader.fieldnames):
                raise ValueError(f"{index}: expected the header t,left,right, got {reader.fieldnames}")
            entries = [(float(row["t"]), root / row["left"], root / row["right"]) for row in reader]
    elif (root / "left").is_dir() and (root / "right").is_dir():
        for left in sorted((root / "left").iterdir()):
            if not left.stem.isdigit():
                continue
            right = root / "right" / left.name
            if right.exists():
                entries.append((int(left.stem) / _NS, left, right))
    else:
        raise FileNotFoundError(f"{root}: expected stereo.csv or the folders left/ and right/")
    for t, left_path, right_path in sorted(entries, key=lambda e: e[0]):
        yield StereoPair(t, _read_image(left_path), _read_image(right_path))


def write_folder(folder: str | Path, pairs: Iterable[StereoPair]) -> int:
    """Write pairs as ``left/<ns>.png``, ``right/<ns>.png`` and ``stereo.csv``; returns the count."""
    root = Path(folder)
    (root / "left").mkdir(parents=True, exist_ok=True)
    (root / "right").mkdir(parents=True, exist_ok=True)
    count = 0
    with (root / "stereo.csv").open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["t", "left", "right"])
        for pair in pairs:
            name = f"{round(pair.t * _NS)}.png"
            cv2.imwrite(str(root / "left" / name), pair.left)
            cv2.imwrite(str(root / "right" / name), pair.right)
            writer.writerow([repr(float(pair.t)), f"left/{name}", f"right/{name}"])
            count += 1
    return count


def _varint(data: bytes, pos: int) -> tuple[int, int]:
    value = shift = 0
    while True:
        byte = data[pos]
        pos += 1
        value |= (byte & 0x7F) << shift
        if not byte & 0x80:
            return value, pos
        shift += 7


def _protobuf_fields(data: bytes) -> dict[int, Any]:
    """Field number -> last value of a protobuf message (varint int, fixed as int, length-delimited bytes)."""
    fields: dict[int, Any] = {}
    pos = 0
    while pos < len(data):
        key, pos = _varint(data, pos)
        number, wire = key >> 3, key & 7
        if wire == 0:
            fields[number], pos = _varint(data, pos)
        elif wire == 1:
            fields[number] = int.from_bytes(data[pos : pos + 8], "little")
            pos += 8
        elif wire == 2:
            size, pos = _varint(data, pos)
            fields[number] = bytes(data[pos : pos + size])
            pos += size
        elif wire == 5:
            fields[number] = int.from_bytes(data[pos : pos + 4], "little")
            pos += 4
        else:
            raise ValueError(f"unsupported protobuf wire type {wire}")
    return fields


def _decode_protobuf(schema: str, data: bytes) -> tuple[float | None, NDArray[np.uint8]]:
    fields = _protobuf_fields(data)
    stamp = None
    if 1 in fields:
        ts = _protobuf_fields(fields[1])
        stamp = ts.get(1, 0) + ts.get(2, 0) / _NS
    if schema == "foxglove.RawImage":
        return stamp, _raw_image(
            fields.get(2, 0), fields.get(3, 0), fields.get(4, b"").decode(), fields.get(5, 0), fields.get(6, b"")
        )
    return stamp, _compressed_image(fields.get(2, b""))


def _decode_json(schema: str, data: bytes) -> tuple[float | None, NDArray[np.uint8]]:
    message = json.loads(data)
    stamp = None
    if "timestamp" in message:
        ts = message["timestamp"]
        stamp = ts.get("sec", 0) + ts.get("nsec", 0) / _NS
    payload = base64.b64decode(message.get("data", ""))
    if schema == "foxglove.RawImage":
        return stamp, _raw_image(
            message["width"], message["height"], message["encoding"], message.get("step", 0), payload
        )
    return stamp, _compressed_image(payload)


def _raw_image(width: int, height: int, encoding: str, step: int, data: bytes) -> NDArray[np.uint8]:
    channels = {"mono8": 1, "8UC1": 1, "rgb8": 3, "bgr8": 3}.get(encoding)
    if channels is None:
        raise ValueError(f"RawImage encoding {encoding!r} not supported (mono8, rgb8, bgr8)")
    step = step or width * channels
    rows = np.frombuffer(data, dtype=np.uint8)[: height * step].reshape(height, step)
    image = rows[:, : width * channels].reshape(height, width, channels)
    if encoding == "rgb8":
        image = image[:, :, ::-1]
    return grey(np.ascontiguousarray(image))


def _compressed_image(data: bytes) -> NDArray[np.uint8]:
    image = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise ValueError("CompressedImage: data OpenCV cannot decode")
    return grey(np.asarray(image))


_SCHEMAS = ("foxglove.RawImage", "foxglove.CompressedImage")


def read_mcap(
    path: str | Path, left_topic: str = "/stereo/left", right_topic: str = "/stereo/right", tolerance: float = 1e-3
) -> Iterator[StereoPair]:
    """Pairs of the image messages of an MCAP file, in log order.

    Args:
        path: The MCAP file.
        left_topic: Topic of the left images.
        right_topic: Topic of the right images.
        tolerance: Largest timestamp difference (s) of a left and a right image of one pair.
    """
    from mcap.reader import make_reader

    pending: dict[str, tuple[float, NDArray[np.uint8]]] = {}
    with open(path, "rb") as handle:
        reader = make_reader(handle)
        for schema, channel, message in reader.iter_messages(topics=[left_topic, right_topic]):
            name = schema.name if schema is not None else ""
            if name not in _SCHEMAS:
                raise ValueError(f"{channel.topic}: expected one of {list(_SCHEMAS)}, got schema {name!r}")
            if channel.message_encoding == "protobuf":
                stamp, image = _decode_protobuf(name, message.data)
            elif channel.message_encoding == "json":
                stamp, image = _decode_json(name, message.data)
            else:
                raise ValueError(f"{channel.topic}: message encoding {channel.message_encoding!r} not supported")
            t = stamp if stamp is not None else message.log_time / _NS
            side = "left" if channel.topic == left_topic else "right"
            other = "right" if side == "left" else "left"
            pending[side] = (t, image)
            if other in pending:
                t_other, image_other = pending[other]
                if abs(t - t_other) <= tolerance:
                    left, right = (image, image_other) if side == "left" else (image_other, image)
                    yield StereoPair(min(t, t_other), left, right)
                    pending.clear()
                elif t_other < t:
                    del pending[other]  # its partner never came


def read_video(
    source: int | str, frames: int | None = None, clock: Callable[[], float] = time.monotonic
) -> Iterator[StereoPair]:
    """Pairs from a side-by-side stereo video device (or URL, or file) through ``cv2.VideoCapture``.

    Args:
        source: Device index or a path/URL OpenCV opens.
        frames: Stop after this many pairs; None reads until the stream ends.
        clock: Time (s) of a frame, read when it arrives.
    """
    capture = cv2.VideoCapture(source)
    if not capture.isOpened():
        raise OSError(f"cannot open the video source {source!r}")
    count = 0
    try:
        while frames is None or count < frames:
            ok, frame = capture.read()
            if not ok:
                return
            t = clock()
            image = grey(np.asarray(frame))
            half = image.shape[1] // 2
            yield StereoPair(t, np.ascontiguousarray(image[:, :half]), np.ascontiguousarray(image[:, half : 2 * half]))
            count += 1
    finally:
        capture.release()
