"""Recorded stereo data into the front end: a folder of pairs, an MCAP with Foxglove images."""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from merrow.sim.stereo_recording import StereoImageWriter
from merrow.vision.camera import StereoCameraSettings
from merrow.vision.frontend import StereoFrontEnd, StereoFrontEndSettings
from merrow.vision.sources import StereoPair, read_folder, read_mcap, write_folder


def _same(a: list[StereoPair], b: list[StereoPair]) -> None:
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        assert x.t == pytest.approx(y.t, abs=1e-9)
        assert np.array_equal(x.left, y.left) and np.array_equal(x.right, y.right)


def _odometry(pairs: list[StereoPair], camera: StereoCameraSettings) -> list:
    front = StereoFrontEnd(StereoFrontEndSettings(camera=camera))
    return [front.process(p.t, p.left, p.right)[1] for p in pairs]


@pytest.mark.slow
def test_folder_round_trip_with_and_without_the_index(
    tmp_path: Path, recorded_sequence: list[StereoPair], tilted_camera: StereoCameraSettings
) -> None:
    assert write_folder(tmp_path / "seq", recorded_sequence) == len(recorded_sequence)
    _same(list(read_folder(tmp_path / "seq")), recorded_sequence)
    # Without stereo.csv the file names (nanoseconds) give the times.
    (tmp_path / "seq" / "stereo.csv").unlink()
    _same(list(read_folder(tmp_path / "seq")), recorded_sequence)
    samples = _odometry(list(read_folder(tmp_path / "seq")), tilted_camera)
    assert samples[0] is None
    assert all(s.valid for s in samples[1:])
    # The sequence moves 0.1 m to starboard per pair.
    for s in samples[1:]:
        assert s.delta.position[1] == pytest.approx(0.1, abs=0.01)


@pytest.mark.slow
def test_folder_reads_colour_images_as_grey(tmp_path: Path, recorded_sequence: list[StereoPair]) -> None:
    pair = recorded_sequence[0]
    (tmp_path / "left").mkdir()
    (tmp_path / "right").mkdir()
    cv2.imwrite(str(tmp_path / "left" / "1500000000.png"), cv2.cvtColor(pair.left, cv2.COLOR_GRAY2BGR))
    cv2.imwrite(str(tmp_path / "right" / "1500000000.png"), cv2.cvtColor(pair.right, cv2.COLOR_GRAY2BGR))
    (read,) = read_folder(tmp_path)
    assert read.t == 1.5
    assert read.left.shape == pair.left.shape and np.array_equal(read.left, pair.left)
    with pytest.raises(FileNotFoundError):
        list(read_folder(tmp_path / "left"))
    shutil.rmtree(tmp_path / "right")


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["raw", "png"])
def test_mcap_with_foxglove_images_feeds_the_front_end(
    tmp_path: Path, kind: str, recorded_sequence: list[StereoPair], tilted_camera: StereoCameraSettings
) -> None:
    path = tmp_path / "stereo.mcap"
    with StereoImageWriter(path, kind=kind) as writer:  # type: ignore[arg-type]
        for pair in recorded_sequence:
            writer.write(pair)
    pairs = list(read_mcap(path))
    _same(pairs, recorded_sequence)
    samples = _odometry(pairs, tilted_camera)
    assert all(s.valid for s in samples[1:])
    assert list(read_mcap(path, left_topic="/elsewhere")) == []
