"""The emulated arm: noise model, ground truth, servo errors, lens, rendering, EmulatedArm."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from robot_agents import (
    STEP_DEGREES,
    ArmGeometry,
    CameraModel,
    EmulatedArm,
    EmulatedRig,
    NoiseModel,
    PhysicalSettings,
    RigDriver,
    ServoBank,
    VirtualClock,
    find_board,
    parse_world,
)
from robot_agents._emulated import _position_of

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


def rig_at(noise: NoiseModel, seed: int = 0) -> tuple[EmulatedRig, RigDriver]:
    rig = EmulatedRig(WORLD, noise, seed, VirtualClock())
    return rig, RigDriver(rig)


def go(rig: EmulatedRig, driver: RigDriver, config: tuple[int, int, int]) -> None:
    rig.clock.sleep(driver.move(config, 0.1))


def only(**magnitudes: float) -> NoiseModel:
    return dataclasses.replace(NoiseModel.ideal(), **magnitudes)


def test_noise_level_scales_every_source() -> None:
    base = NoiseModel()
    assert all(v == 0 for v in dataclasses.astuple(base.scaled(0.0)))
    assert base.scaled(0.0) == NoiseModel.ideal()
    doubled = base.scaled(2.0)
    for field in dataclasses.fields(NoiseModel):
        assert getattr(doubled, field.name) == pytest.approx(2 * getattr(base, field.name))
    with pytest.raises(ValueError, match=">= 0"):
        base.scaled(-1.0)


def test_ideal_rig_truth_is_the_ideal_model() -> None:
    rig, driver = rig_at(NoiseModel.ideal())
    ideal = ArmGeometry(WORLD)
    for config in [(30, 30, 30), (17, 30, 30), (45, 20, 50), (0, 30, 30)]:
        go(rig, driver, config)
        truth = rig.truth()
        assert truth.config == config
        assert np.allclose(truth.points, ideal.observe(config).points, atol=1e-9)
        assert truth.hit == ideal.observe(config).hit


def test_seed_fixes_the_arm_and_its_motions() -> None:
    noise = NoiseModel()
    runs = []
    for seed in (4, 4, 5):
        rig, driver = rig_at(noise, seed)
        for config in [(30, 30, 30), (32, 28, 31), (30, 30, 30)]:
            go(rig, driver, config)
        runs.append((rig.truth_world.links, rig.truth().points))
    assert runs[0] == runs[1]
    assert runs[0][0] != runs[2][0]
    assert runs[0][0] != WORLD.links


def test_backlash_depends_on_the_direction_of_approach() -> None:
    backlash = 2.0
    rig, driver = rig_at(only(backlash_deg=backlash))
    go(rig, driver, (25, 25, 25))
    go(rig, driver, (30, 30, 30))
    from_below = rig.joint_positions()
    go(rig, driver, (35, 35, 35))
    go(rig, driver, (30, 30, 30))
    from_above = rig.joint_positions()
    for low, high in zip(from_below, from_above, strict=True):
        assert low < 30 < high
        assert (high - low) * STEP_DEGREES == pytest.approx(backlash)


def test_offsets_are_fixed_and_jitter_is_redrawn_per_move() -> None:
    rig, driver = rig_at(only(servo_offset_deg=2.0))
    go(rig, driver, (30, 30, 30))
    first = rig.joint_positions()
    go(rig, driver, (40, 40, 40))
    go(rig, driver, (30, 30, 30))
    assert rig.joint_positions() == pytest.approx(first)
    assert any(abs(p - 30) > 0.05 for p in first)

    rig, driver = rig_at(only(servo_jitter_deg=1.0))
    go(rig, driver, (30, 30, 30))
    first = rig.joint_positions()
    go(rig, driver, (40, 40, 40))
    go(rig, driver, (30, 30, 30))
    assert rig.joint_positions() != pytest.approx(first)


def test_servo_bank_ramps_linearly_and_stops_where_it_is() -> None:
    clock = VirtualClock()
    bank = ServoBank(4, clock)
    bank.set_target(1, 1000.0)  # from off: at once
    assert bank.pulse(1) == 1000.0 and not bank.moving()
    bank.set_target(1, 2000.0, 1.0)
    clock.sleep(0.25)
    assert bank.pulse(1) == pytest.approx(1250.0)
    assert bank.moving([1]) and not bank.moving([0, 2])
    bank.stop(1)
    clock.sleep(1.0)
    assert bank.pulse(1) == pytest.approx(1250.0)
    assert not bank.moving()


def test_pulses_off_leave_the_joint_where_it_is() -> None:
    rig, driver = rig_at(NoiseModel.ideal())
    go(rig, driver, (20, 30, 30))
    rig.bank.set_target(0, 0.0)
    assert rig.joint_positions()[0] == pytest.approx(20.0)
    assert _position_of(20.0) == pytest.approx(1500 - 10 * 100 / 3)


def test_lens_undistort_inverts_distort() -> None:
    camera = CameraModel(320, 240, 304.0, -0.25, 0.06)
    grid = np.stack(np.meshgrid(np.linspace(0, 319, 17), np.linspace(0, 239, 13)), -1)
    ideal = grid.reshape(-1, 2)
    seen = camera.distort(ideal)
    back, valid = camera.undistort(seen)
    assert valid.all()
    assert np.abs(back - ideal).max() < 1e-6
    # barrel distortion pulls the corners towards the centre
    assert np.hypot(*(seen[0] - camera.center)) < np.hypot(*(ideal[0] - camera.center))


def test_frames_show_dark_marks_where_the_lens_puts_the_true_pivots() -> None:
    rig, driver = rig_at(NoiseModel())
    go(rig, driver, (36, 33, 27))
    frame = rig.frame()
    assert frame.shape == (240, 320, 3) and frame.dtype == np.uint8
    grey = frame[:, :, 0].astype(float)
    background = np.median(grey)
    for x, y in rig.camera.distort(np.array(rig.truth().points)):
        assert grey[round(y), round(x)] < 0.3 * background


def test_uneven_light_grows_with_the_noise_level() -> None:
    spreads = []
    for level in (0.0, 1.0):
        rig, driver = rig_at(NoiseModel().scaled(level))
        go(rig, driver, (30, 30, 30))
        grey = rig.frame()[:, :, 0].astype(float)
        patch = grey[10:50, 10:80], grey[10:50, 240:310], grey[190:230, 10:60]
        spreads.append(np.ptp([np.median(p) for p in patch]))
    assert spreads[0] < 2.0 < spreads[1]


def test_chessboard_corners_render_where_the_lens_puts_them() -> None:
    rig, _ = rig_at(only(k1=-0.25, k2=0.06))
    for pose in (0, 5, 11):
        found = find_board(rig.calibration_frame(pose))
        assert found is not None
        expected = rig.camera.distort(rig.board_corners(pose))
        # the detector may start from either end of the symmetric board
        error = min(np.abs(found - expected).max(), np.abs(found[::-1] - expected).max())
        assert error < 0.3


def test_emulated_arm_observes_like_the_ideal_model_at_noise_zero() -> None:
    arm = EmulatedArm(WORLD, NoiseModel.ideal(), seed=1)
    ideal = ArmGeometry(WORLD)
    start = arm.reset()
    assert np.allclose(start.points, ideal.observe(WORLD.start).points, atol=0.5)
    obs = arm.move_to((32, 28, 31))
    assert obs.config == (32, 28, 31) and not obs.hit
    assert np.allclose(obs.points, ideal.observe((32, 28, 31)).points, atol=0.5)
    assert obs.distance == pytest.approx(ideal.observe((32, 28, 31)).distance, abs=0.5)
    assert arm.describe().physical


def test_emulated_arm_costs_robot_time_not_wall_time() -> None:
    arm = EmulatedArm(WORLD, NoiseModel(), seed=2, settings=PhysicalSettings(move_ms=1000.0))
    arm.reset()
    spent = arm.robot_seconds
    moves = arm.moves
    for config in [(31, 30, 30), (31, 31, 30), (31, 31, 31)]:
        arm.move_to(config)
    per_move = (arm.robot_seconds - spent) / (arm.moves - moves)
    assert 1.0 <= per_move < 1.2


def test_emulated_arm_moves_back_after_a_hit() -> None:
    arm = EmulatedArm(WORLD, NoiseModel(), seed=3)
    arm.reset()
    obs = arm.move_to((17, 30, 30))  # the elbow lands inside the left obstacle
    assert obs.hit
    assert arm.config == WORLD.start
    assert arm.rig.commanded() == WORLD.start
