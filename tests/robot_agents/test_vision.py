"""Vision: calibration from chessboard views, mark centroids after undistortion, scene, hits."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import cv2
import numpy as np
import pytest

from robot_agents import (
    ArmGeometry,
    ArmVision,
    CalibrationError,
    CameraCalibration,
    EmulatedRig,
    NoiseModel,
    RigDriver,
    VirtualClock,
    VisionError,
    VisionReading,
    calibrate_camera,
    index_config,
    parse_world,
)

WORLD = parse_world("""
format 1
image 320 240
base 160 228
links 70 55 40
target 231.4 80.2 5
start 30 30 30
obstacle 95 150 125 185
obstacle 250 150 290 200
""", name="test")

LENS_ONLY = dataclasses.replace(NoiseModel.ideal(), k1=NoiseModel().k1, k2=NoiseModel().k2)


class Bench:
    """A rig, its driver, a calibration made from its chessboard views, a surveyed vision."""

    def __init__(self, noise: NoiseModel, seed: int = 0) -> None:
        self.rig = EmulatedRig(WORLD, noise, seed, VirtualClock())
        self.driver = RigDriver(self.rig)
        frames = [self.rig.calibration_frame(i) for i in range(self.rig.calibration_views)]
        self.calibration = calibrate_camera(frames)
        self.vision = ArmVision(WORLD, self.calibration)
        self.go(WORLD.start)
        self.vision.survey(self.rig.frame(), WORLD.start)

    def go(self, config: tuple[int, int, int]) -> None:
        self.rig.clock.sleep(self.driver.move(config, 0.1))

    def read(self, config: tuple[int, int, int]) -> VisionReading:
        self.go(config)
        return self.vision.read(self.rig.frame(), config)


@pytest.fixture(scope="module")
def lens() -> Bench:
    return Bench(LENS_ONLY)


@pytest.fixture(scope="module")
def noisy() -> Bench:
    return Bench(NoiseModel(), seed=5)


def free_configs(count: int, seed: int = 0) -> list[tuple[int, int, int]]:
    """Hit-free configurations with every mark at least 10 px inside the image."""
    ideal = ArmGeometry(WORLD)
    rng = np.random.default_rng(seed)
    chosen: list[tuple[int, int, int]] = []
    while len(chosen) < count:
        config = (int(rng.integers(5, 55)), int(rng.integers(5, 55)), int(rng.integers(5, 55)))
        obs = ideal.observe(config)
        inside = all(10 <= x <= 310 and 10 <= y <= 230 for x, y in obs.points)
        if not obs.hit and inside:
            chosen.append(config)
    return chosen


def test_calibration_recovers_the_lens(lens: Bench) -> None:
    camera = lens.rig.camera
    calibration = lens.calibration
    assert calibration.views == lens.rig.calibration_views
    assert calibration.rms_px < 0.2
    assert calibration.matrix[0, 0] == pytest.approx(camera.focal_px, rel=0.01)
    assert calibration.distortion[0] == pytest.approx(camera.k1, abs=0.02)


def test_centroids_within_a_pixel_of_truth_after_undistortion(lens: Bench) -> None:
    raw_errors, errors = [], []
    for config in free_configs(20):
        reading = lens.read(config)
        truth = np.array(lens.rig.truth().points)
        errors.append(np.hypot(*(np.array(reading.points) - truth).T))
        raw_errors.append(np.hypot(*(np.array(reading.raw_points) - truth).T))
    assert np.max(errors) < 1.0
    assert np.max(raw_errors) > 3.0  # without undistortion the lens moves marks by pixels


def test_centroids_within_a_pixel_on_ideal_frames() -> None:
    bench = Bench(NoiseModel.ideal(), seed=1)
    for config in free_configs(8, seed=1):
        reading = bench.read(config)
        error = np.hypot(*(np.array(reading.points) - np.array(bench.rig.truth().points)).T)
        assert error.max() < 1.0


def test_centroids_stay_close_under_full_noise(noisy: Bench) -> None:
    errors = []
    for config in free_configs(20, seed=2):
        reading = noisy.read(config)
        truth = np.array(noisy.rig.truth().points)
        errors.append(np.hypot(*(np.array(reading.points) - truth).T))
    assert np.mean(errors) < 0.8
    assert np.max(errors) < 2.0


def test_survey_finds_target_and_obstacles(lens: Bench) -> None:
    scene = lens.vision.scene
    assert scene is not None
    assert np.hypot(*(np.array(scene.target) - WORLD.target)) < 0.3
    assert np.hypot(*(np.array(scene.base) - WORLD.base)) < 0.3
    assert len(scene.obstacles) == len(WORLD.obstacles)
    for found, true in zip(scene.obstacles, WORLD.obstacles, strict=True):
        assert np.allclose(dataclasses.astuple(found), dataclasses.astuple(true), atol=0.3)


def test_hits_agree_with_the_truth(noisy: Bench) -> None:
    ideal = ArmGeometry(WORLD)
    rng = np.random.default_rng(7)
    readings = hits = agreed = 0
    for index in rng.choice(60 ** 3, 400, replace=False):
        config = index_config(int(index))
        if not all(5 <= x <= 315 and 5 <= y <= 235 for x, y in ideal.observe(config).points):
            continue
        reading = noisy.read(config)
        truth = noisy.rig.truth()
        readings += 1
        hits += truth.hit
        agreed += reading.hit == truth.hit
        if readings == 60:
            break
    assert hits >= 5
    assert agreed >= 0.95 * readings


def test_link_over_an_obstacle_is_a_collision(lens: Bench) -> None:
    reading = lens.read((17, 30, 30))  # the elbow lies inside the left obstacle
    assert reading.collided and reading.hit and not reading.out_of_image


def test_marks_off_the_image_are_a_hit(lens: Bench) -> None:
    reading = lens.read((0, 30, 30))  # pointing left: the end effector leaves the image
    assert reading.out_of_image and reading.hit
    assert reading.points[-1][0] < 0
    assert reading.points[-1][0] == pytest.approx(lens.rig.truth().points[-1][0], abs=1.0)


def test_reaching_the_target_covers_it_and_reads_the_distance(lens: Bench) -> None:
    ideal = ArmGeometry(WORLD)
    effectors = ideal.all_effectors()
    near = np.argsort(np.hypot(*(effectors - WORLD.target).T))
    config = next(index_config(int(i)) for i in near if not ideal.observe(index_config(int(i))).hit)
    reading = lens.read(config)
    truth = lens.rig.truth()
    assert not reading.target_seen  # the end effector's mark sits on it
    assert reading.distance == pytest.approx(truth.distance, abs=0.5)
    assert reading.success == (truth.distance <= 2.0)
    assert reading.on_target


def test_reading_flags_follow_the_distance() -> None:
    base = VisionReading(config=(0, 0, 0), raw_points=(), points=((0.0, 0.0),) * 4,
                         target=(0.0, 0.0), target_seen=True, distance=2.5, collided=False,
                         out_of_image=False, see=True)
    assert base.on_target and not base.success and not base.hit
    assert dataclasses.replace(base, distance=2.0).success
    assert not dataclasses.replace(base, distance=3.0).on_target
    assert dataclasses.replace(base, out_of_image=True).observation().hit


@pytest.mark.parametrize("kind", ["black", "background", "chessboard", "shoulder hidden"])
def test_frames_without_the_arm_raise_vision_error(lens: Bench, kind: str) -> None:
    lens.go((32, 28, 31))
    frame = lens.rig.frame()
    if kind == "black":
        frame = np.zeros_like(frame)
    elif kind == "background":
        frame = np.full_like(frame, int(np.median(frame)))
    elif kind == "chessboard":
        frame = lens.rig.calibration_frame(0)
    else:
        x, y = lens.rig.camera.distort(np.array([WORLD.base]))[0]
        cv2.circle(frame, (round(x), round(y)), 9, (150, 150, 150), -1)
    with pytest.raises(VisionError):
        lens.vision.read(frame, (32, 28, 31))


def test_wrong_frame_size_and_missing_survey(lens: Bench) -> None:
    with pytest.raises(VisionError, match="recalibrate"):
        lens.vision.read(np.zeros((120, 160, 3), np.uint8), (30, 30, 30))
    with pytest.raises(VisionError, match="survey"):
        ArmVision(WORLD, lens.calibration).read(lens.rig.frame(), (30, 30, 30))


def test_calibration_saves_loads_and_names_its_class(lens: Bench, tmp_path: Path) -> None:
    path = tmp_path / "camera.json"
    lens.calibration.save(path)
    again = CameraCalibration.load(path)
    assert again == lens.calibration
    assert again.calibration_class == "cam320x240-f305-k-0.25+0.05"
    assert CameraCalibration.identity(320, 240).calibration_class.endswith("k+0.00+0.00")
    points = np.array([[10.0, 20.0], [300.0, 200.0]])
    assert np.allclose(again.undistort_points(again.distort_points(points)), points, atol=1e-6)
    path.write_text('{"width": 320}')
    with pytest.raises(CalibrationError, match="recalibrate"):
        CameraCalibration.load(path)


def test_calibration_needs_views_of_the_board(lens: Bench) -> None:
    with pytest.raises(CalibrationError, match="distinct views"):
        calibrate_camera([lens.rig.frame()] * 3 + [lens.rig.calibration_frame(0)] * 8)
