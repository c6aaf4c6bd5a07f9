"""``sensing: stereo``: the map and the EKF get what OpenCV makes of rendered pairs, not the ray cast."""

from __future__ import annotations

import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest
from mcap.reader import make_reader

from merrow.config import ScenarioConfig, load_scenario
from merrow.frames import Pose
from merrow.launch_configs import __file__ as _configs_init
from merrow.sim.mcap_images import LEFT_TOPIC, RIGHT_TOPIC
from merrow.sim.simulator import Simulator
from merrow.types import DepthFrame, VisualOdometrySample
from merrow.wiring import estimator_settings

SCENARIOS = Path(_configs_init).parent / "scenarios"


def _stereo(name: str = "harbour_wall.yaml") -> ScenarioConfig:
    base = load_scenario(SCENARIOS / name)
    return replace(base, sensors=replace(base.sensors, sensing="stereo"))


def test_the_depth_frames_are_sgbm_depth_within_the_heads_range() -> None:
    scenario = _stereo()
    sim = Simulator(scenario, seed=3)
    sim.setup()
    # 3 m off the quay wall (face x = 0, looking south at it), the seabed in view below
    pose = Pose([3.0, 1.0, 6.0], [0.0, 0.0, math.pi])
    frame, sample = sim.stereo_camera.capture(0.0, pose)
    assert frame is not None and sample is None  # no odometry from the first pair
    truth = sim.depth_camera.true_depth(pose)
    assert frame.depth.shape == truth.shape
    assert frame.max_range == pytest.approx(scenario.sensors.depth_range)
    assert 5.0 < frame.max_range < scenario.sensors.depth_camera.max_range  # the head's range for the map
    depth = frame.depth
    finite = np.isfinite(depth)
    assert finite.mean() > 0.5
    assert np.all(depth[finite] <= frame.max_range)
    both = finite & np.isfinite(truth)
    error = depth[both] - truth[both]
    assert np.median(np.abs(error)) < 0.05  # m, at 3-6 m
    assert np.mean(np.abs(error) > 1e-3) > 0.9  # matched from images, not the ray cast
    # what the ray cast sees within range but SGBM does not match stays unknown, never free
    assert not np.any(np.isposinf(depth) & (truth < frame.max_range))


def test_open_water_has_no_return_and_no_surface_is_taken_for_it() -> None:
    sim = Simulator(_stereo(), seed=3)
    sim.setup()
    # turned 46 degrees off the wall near the surface: open water fills much of the view
    pose = Pose([5.0, 2.0, 3.0], [0.0, 0.0, math.pi + 0.8])
    frame, _ = sim.stereo_camera.capture(0.0, pose)
    assert frame is not None
    truth = sim.depth_camera.true_depth(pose)
    no_return = np.isposinf(frame.depth)
    assert no_return.mean() > 0.15  # measured 0.26
    # a surface within the frame's range is never taken for open water
    assert not np.any(no_return & (truth < frame.max_range))


def test_the_ekf_fuses_the_opencv_odometry_with_its_own_covariance() -> None:
    scenario = _stereo()
    assert scenario.vehicle.estimator.visual_odometry.noise_std is not None
    assert estimator_settings(scenario).visual_odometry.noise_std is None
    ideal = load_scenario(SCENARIOS / "harbour_wall.yaml")
    assert estimator_settings(ideal) is ideal.vehicle.estimator

    sim = Simulator(scenario, seed=1)
    sim.setup()
    sim.set_thrust(np.zeros(sim.model.n_thrusters))
    samples: list[VisualOdometrySample] = []
    frames = 0
    for _ in range(int(round(1.5 / sim.dt))):
        for message in sim.step().messages:
            samples += [message] if isinstance(message, VisualOdometrySample) else []
            frames += isinstance(message, DepthFrame)
    rate = scenario.sensors.stereo.rate
    assert frames == pytest.approx(1.5 * rate, abs=1)
    assert len(samples) == frames - 1
    # the front end's covariance from its inliers: it differs from sample to sample
    sigmas = np.array([np.sqrt(np.diag(s.covariance)) for s in samples if s.valid])
    assert len(sigmas) >= 3
    assert np.ptp(sigmas[:, 0]) > 0.0


def _protobuf_fields(data: bytes) -> dict[int, bytes | int]:
    """The top-level fields of a protobuf message by number (varints and length-delimited only)."""

    def varint(i: int) -> tuple[int, int]:
        value, shift = 0, 0
        while True:
            byte = data[i]
            value |= (byte & 0x7F) << shift
            i, shift = i + 1, shift + 7
            if byte < 0x80:
                return value, i

    fields: dict[int, bytes | int] = {}
    i = 0
    while i < len(data):
        key, i = varint(i)
        number, wire = key >> 3, key & 7
        if wire == 0:
            fields[number], i = varint(i)
        elif wire == 2:
            length, i = varint(i)
            fields[number], i = data[i : i + length], i + length
        else:
            raise ValueError(f"unexpected wire type {wire} of field {number}")
    return fields


@pytest.mark.slow
def test_a_stereo_mission_logs_its_images_for_foxglove(tmp_path: Path) -> None:
    out = tmp_path / "run"
    command = [sys.executable, "-m", "merrow", "mission", "--time-limit", "3", "--out", str(out)]
    command += ["--set", "scenario.sensors.sensing=stereo", "--log-epoch", "0"]
    done = subprocess.run(command, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    images: dict[str, list[bytes]] = {LEFT_TOPIC: [], RIGHT_TOPIC: []}
    with (out / "log.mcap").open("rb") as stream:
        for schema, channel, message in make_reader(stream).iter_messages(topics=list(images)):
            assert schema.name == "foxglove.CompressedImage"
            images[channel.topic].append(message.data)
    # one pair a second (the recorder's image_rate) over 3 s
    assert len(images[LEFT_TOPIC]) == len(images[RIGHT_TOPIC]) == 3
    fields = _protobuf_fields(images[LEFT_TOPIC][0])  # foxglove.CompressedImage: 2 data, 3 format, 4 frame_id
    assert fields[3] == b"jpeg" and fields[4] == b"camera_left"
    picture = cv2.imdecode(np.frombuffer(fields[2], np.uint8), cv2.IMREAD_GRAYSCALE)
    assert picture.shape == (240, 320)
    assert picture.std() > 1.0  # the start sees mostly open water (backscatter and noise), still not blank


def test_a_bad_sensing_mode_is_refused_with_its_key(tmp_path: Path) -> None:
    command = [sys.executable, "-m", "merrow", "mission", "--time-limit", "1", "--out", str(tmp_path / "run")]
    done = subprocess.run(
        command + ["--set", "scenario.sensors.sensing=sonar"], capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 2
    assert "sensors.sensing" in done.stderr and "stereo" in done.stderr
