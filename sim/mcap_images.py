"""Stereo pairs in the MCAP log: JPEG ``foxglove.CompressedImage`` messages Foxglove shows as they are.

Each pair goes to ``/camera/left/compressed`` and ``/camera/right/compressed`` (frame
``camera_left`` / ``camera_right``: the optical frames, x right, y down, z forward), at
most ``rate`` pairs per second of simulated time (a 320x240 grey JPEG at quality 90 is
about 15 kB, so a 20-minute mission at 1 Hz adds about 40 MB).
"""

from __future__ import annotations

import cv2
import foxglove
from foxglove.channels import CompressedImageChannel
from foxglove.messages import CompressedImage, Timestamp

from merrow.types import StereoPair

LEFT_TOPIC = "/camera/left/compressed"
RIGHT_TOPIC = "/camera/right/compressed"


class StereoImageWriter:
    """Writes rendered stereo pairs to an MCAP log at a limited rate.

    Attributes:
        rate: Largest rate of pairs written (Hz of simulated time), > 0.
        quality: JPEG quality (1..100).
    """

    def __init__(self, context: foxglove.Context, rate: float, quality: int = 90) -> None:
        """Open the two image channels in ``context``."""
        self.rate = float(rate)
        self.quality = int(quality)
        self._left = CompressedImageChannel(LEFT_TOPIC, context=context)
        self._right = CompressedImageChannel(RIGHT_TOPIC, context=context)
        self._next = 0.0

    def write(self, pair: StereoPair, log_time_ns: int) -> int:
        """Write ``pair`` if its time has come; returns the messages written (0 or 2)."""
        if pair.t + 1e-9 < self._next:
            return 0
        self._next = pair.t + 1.0 / self.rate
        stamp = Timestamp(sec=log_time_ns // 1_000_000_000, nsec=log_time_ns % 1_000_000_000)
        for channel, image, frame in (
            (self._left, pair.left, "camera_left"),
            (self._right, pair.right, "camera_right"),
        ):
            ok, encoded = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, self.quality])
            if not ok:
                raise ValueError(f"could not encode the {frame} image of t={pair.t:.3f} s as JPEG")
            message = CompressedImage(timestamp=stamp, frame_id=frame, data=encoded.tobytes(), format="jpeg")
            channel.log(message, log_time=log_time_ns)
        return 2
