"""Stereo pairs into an MCAP file as Foxglove images, and rendered test sequences.

:class:`StereoImageWriter` logs each pair as two ``foxglove.RawImage`` (``mono8``) or
``foxglove.CompressedImage`` (PNG) messages through foxglove-sdk, so Foxglove shows
them and :func:`merrow.vision.sources.read_mcap` reads them back. Log times and the
messages' timestamps are the capture time in nanoseconds. The recorder of a run
(:mod:`merrow.sim.recording`) can add these channels to its own context.

:func:`render_sequence` renders the pairs seen along a list of vehicle poses.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Literal

import cv2
import foxglove
import numpy as np
from foxglove.channels import CompressedImageChannel, RawImageChannel
from foxglove.messages import CompressedImage, RawImage, Timestamp
from numpy.typing import NDArray

from merrow.frames import Pose
from merrow.sim.stereo_render import StereoRenderer
from merrow.vision.sources import StereoPair


def _stamp(t: float) -> Timestamp:
    ns = round(t * 1e9)
    return Timestamp(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000)


class StereoImageWriter:
    """Writes stereo pairs to an MCAP file (its own foxglove context).

    Args:
        path: The MCAP file (overwritten).
        left_topic: Topic of the left images.
        right_topic: Topic of the right images.
        kind: ``"raw"`` (``RawImage``, ``mono8``) or ``"png"`` (``CompressedImage``).
        frame_id: Frame of the images.
    """

    def __init__(
        self,
        path: str | Path,
        left_topic: str = "/stereo/left",
        right_topic: str = "/stereo/right",
        kind: Literal["raw", "png"] = "raw",
        frame_id: str = "camera_optical",
    ) -> None:
        if kind not in ("raw", "png"):
            raise ValueError(f"kind: expected one of ['raw', 'png'], got {kind!r}")
        self._context = foxglove.Context()
        self._writer = foxglove.open_mcap(str(path), allow_overwrite=True, context=self._context)
        channel = RawImageChannel if kind == "raw" else CompressedImageChannel
        self._left = channel(left_topic, context=self._context)
        self._right = channel(right_topic, context=self._context)
        self._kind = kind
        self._frame_id = frame_id

    def _message(self, t: float, image: NDArray[np.uint8]) -> RawImage | CompressedImage:
        if self._kind == "raw":
            h, w = image.shape
            return RawImage(
                timestamp=_stamp(t),
                frame_id=self._frame_id,
                width=w,
                height=h,
                encoding="mono8",
                step=w,
                data=np.ascontiguousarray(image).tobytes(),
            )
        ok, png = cv2.imencode(".png", image)
        if not ok:
            raise ValueError("could not encode the image as PNG")
        return CompressedImage(timestamp=_stamp(t), frame_id=self._frame_id, data=png.tobytes(), format="png")

    def write(self, pair: StereoPair) -> None:
        """Log one pair at its capture time."""
        log_time = round(pair.t * 1e9)
        self._left.log(self._message(pair.t, pair.left), log_time=log_time)  # type: ignore[arg-type]
        self._right.log(self._message(pair.t, pair.right), log_time=log_time)  # type: ignore[arg-type]

    def close(self) -> None:
        """Finish the file."""
        self._writer.close()

    def __enter__(self) -> StereoImageWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def render_sequence(renderer: StereoRenderer, times: Sequence[float], body_poses: Sequence[Pose]) -> list[StereoPair]:
    """The pairs a renderer sees from the vehicle poses (body FRD in NED) at the given times."""
    pairs = []
    for t, pose in zip(times, body_poses, strict=True):
        left, right = renderer.render_body(pose)
        pairs.append(StereoPair(float(t), left, right))
    return pairs
