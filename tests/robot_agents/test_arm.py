"""The simulated arm: kinematics, pymunk collisions, line of sight, and SimArm's contract."""

from __future__ import annotations

import gc
import itertools
import math

import numpy as np
import pymunk
import pytest

from robot_agents import (
    LINK_RADIUS,
    POSITIONS_PER_JOINT,
    STEP_DEGREES,
    ArmGeometry,
    MotorCommand,
    RobotStateError,
    SimArm,
    World,
    config_index,
    index_config,
    load_world,
    parse_world,
)

BASE = (160.0, 228.0)
LINKS = (70.0, 55.0, 40.0)


def world(*obstacles: str, image: str = "320 240", base: str = "160 228",
          target: str = "50 50", start: str = "30 30 30") -> World:
    lines = ["format 1", f"image {image}", f"base {base}", "links 70 55 40",
             f"target {target} 5", f"start {start}"]
    lines += [f"obstacle {rect}" for rect in obstacles]
    return parse_world("\n".join(lines) + "\n", name="test")


def link_angles(marks: tuple[tuple[float, float], ...]) -> list[float]:
    """Absolute angle of each link, degrees, counterclockwise on the image (y up)."""
    return [math.degrees(math.atan2(-(b[1] - a[1]), b[0] - a[0]))
            for a, b in itertools.pairwise(marks)]


# --- kinematics ---------------------------------------------------------------------------

@pytest.mark.parametrize(("config", "expected"), [
    ((30, 30, 30), [(160, 158), (160, 103), (160, 63)]),            # straight up
    ((0, 30, 30), [(90, 228), (35, 228), (-5, 228)]),               # straight left
    ((30, 0, 30), [(160, 158), (105, 158), (65, 158)]),             # elbow folded left
    ((30, 30, 0), [(160, 158), (160, 103), (120, 103)]),            # wrist folded left
    ((30, 40, 30), [(160, 158)] + [(160 + r * math.cos(math.radians(60)),
                                    158 - r * math.sin(math.radians(60))) for r in (55, 95)]),
    ((45, 30, 30), [(160 + r * math.cos(math.radians(45)), 228 - r * math.sin(math.radians(45)))
                    for r in (70, 125, 165)]),
])
def test_known_configurations_give_known_marks(config: tuple[int, int, int],
                                               expected: list[tuple[float, float]]) -> None:
    marks = ArmGeometry(world()).points(config)
    assert marks[0] == BASE
    for got, want in zip(marks[1:], expected, strict=True):
        assert got == pytest.approx(want, abs=1e-9)


def test_link_lengths_are_preserved_everywhere() -> None:
    geometry = ArmGeometry(world())
    rng = np.random.default_rng(7)
    for index in rng.integers(0, POSITIONS_PER_JOINT ** 3, size=300):
        marks = geometry.points(index_config(int(index)))
        lengths = [math.dist(a, b) for a, b in itertools.pairwise(marks)]
        assert lengths == pytest.approx(LINKS, abs=1e-9)


@pytest.mark.parametrize("joint", [0, 1, 2])
def test_one_step_turns_its_link_and_those_after_it_three_degrees_clockwise(joint: int) -> None:
    geometry = ArmGeometry(world())
    rng = np.random.default_rng(joint)
    for _ in range(50):
        config = [int(v) for v in rng.integers(0, POSITIONS_PER_JOINT - 1, size=3)]
        stepped = list(config)
        stepped[joint] += 1
        before = link_angles(geometry.points(config))
        after = link_angles(geometry.points(stepped))
        for link in range(3):
            turn = (after[link] - before[link] + 180.0) % 360.0 - 180.0
            assert turn == pytest.approx(-STEP_DEGREES if link >= joint else 0.0, abs=1e-9)


def test_flat_index_round_trips() -> None:
    for index in (0, 1, 59, 60, 3599, 3600, 215999):
        assert config_index(index_config(index)) == index
    assert index_config(config_index((12, 34, 56))) == (12, 34, 56)


def _marks_link_by_link(world: World, config: tuple[int, int, int]
                        ) -> tuple[tuple[float, float], ...]:
    (x, y), angle = world.base, math.radians(180.0 - STEP_DEGREES * config[0])
    marks = [(x, y)]
    for joint, length in enumerate(world.links):
        if joint:
            angle += math.radians(-STEP_DEGREES * (config[joint] - 30))
        x += length * math.cos(angle)
        y -= length * math.sin(angle)
        marks.append((x, y))
    return tuple(marks)


def test_marks_are_bit_for_bit_those_of_a_link_by_link_walk() -> None:
    # The marks up to the wrist are kept per shoulder and elbow; a mark one ulp off would
    # change a distance, and so a fitness or a Closer, between two paths that must agree.
    geometry = ArmGeometry(load_world("E"))
    rng = np.random.default_rng(3)
    for config in map(tuple, rng.integers(0, 60, size=(3000, 3)).tolist()):
        assert geometry.points(config) == _marks_link_by_link(geometry.world, config)
        assert geometry.points(config) == _marks_link_by_link(geometry.world, config)


def test_all_effectors_agree_with_single_configurations() -> None:
    geometry = ArmGeometry(world())
    effectors = geometry.all_effectors()
    for index in (0, 12345, 100000, 215999):
        assert tuple(effectors[index]) == pytest.approx(geometry.points(index_config(index))[-1])


# --- collisions and sight -----------------------------------------------------------------

def test_configuration_overlapping_an_obstacle_hits() -> None:
    geometry = ArmGeometry(world("150 120 170 140"))
    assert geometry.observe((30, 30, 30)).hit
    assert not geometry.observe((10, 30, 30)).hit


def test_links_keep_their_radius_from_obstacles() -> None:
    # The straight-up arm runs along x = 160.
    near = 160 + LINK_RADIUS - 0.5
    far = 160 + LINK_RADIUS + 0.5
    assert ArmGeometry(world(f"{near} 100 200 120")).observe((30, 30, 30)).hit
    assert not ArmGeometry(world(f"{far} 100 200 120")).observe((30, 30, 30)).hit


def test_leaving_the_image_counts_as_a_hit() -> None:
    free_world = world()
    assert ArmGeometry(free_world).observe((0, 30, 30)).hit          # effector at x = -5
    assert not ArmGeometry(free_world).observe((6, 30, 30)).hit       # effector at x = 3.1
    short = world(image="320 150", base="160 140")
    assert ArmGeometry(short).observe((30, 30, 30)).hit              # effector at y = -25
    assert not ArmGeometry(short).observe((30, 0, 0)).hit


def test_see_is_blocked_by_an_obstacle_between_effector_and_target() -> None:
    blocked = ArmGeometry(world("150 35 170 50", target="160 20"))
    obs = blocked.observe((30, 30, 30))
    assert not obs.hit
    assert not obs.see
    assert ArmGeometry(world(target="160 20")).observe((30, 30, 30)).see
    assert ArmGeometry(world("150 35 170 50", target="250 60")).observe((30, 30, 30)).see


def test_distance_is_effector_to_target() -> None:
    obs = ArmGeometry(world(target="200 93")).observe((30, 30, 30))
    assert obs.distance == pytest.approx(50.0)


def test_collision_queries_survive_garbage_collection() -> None:
    geometry = ArmGeometry(world("200 150 215 240"))
    gc.collect()
    # New bodies take over freed memory; a probe that lost its body would read their transform.
    decoys = [pymunk.Body(body_type=pymunk.Body.KINEMATIC) for _ in range(200)]
    for offset, body in enumerate(decoys):
        body.position = (1000.0 + offset, 1000.0 + offset)
    assert geometry.segment_hits((150.0, 200.0), (250.0, 200.0))


# --- move tables ---------------------------------------------------------------------------

MOTORS = [(joint, delta) for joint in range(3) for delta in (1, -1)]


@pytest.mark.parametrize(("joint", "delta"), MOTORS)
def test_learn_move_fills_in_what_the_step_meets(joint: int, delta: int) -> None:
    geometry = ArmGeometry(world("150 120 170 140"))
    table = geometry.move_table(joint, delta)
    assert len(table) == POSITIONS_PER_JOINT ** 3
    limit = POSITIONS_PER_JOINT - 1 if delta > 0 else 0
    rng = np.random.default_rng(joint * 2 + (delta > 0))
    met = {"limit": 0, "hit": 0, "free": 0}
    for config in rng.integers(0, POSITIONS_PER_JOINT, size=(600, 3)):
        start = (int(config[0]), int(config[1]), int(config[2]))
        index = config_index(start)
        if table[index] is not None:  # drawn twice
            continue
        entry = geometry.learn_move(joint, delta, index)
        assert table[index] is entry
        if start[joint] == limit:
            assert entry is False
            met["limit"] += 1
            continue
        neighbour = list(start)
        neighbour[joint] += delta
        observed = geometry.observe(neighbour)
        if observed.hit:
            assert entry is True
            met["hit"] += 1
        else:
            assert entry is observed  # the cached observation itself
            met["free"] += 1
    assert all(met.values()), met


def test_a_move_table_knows_nothing_before_it_is_filled_in() -> None:
    geometry = ArmGeometry(world())
    table = geometry.move_table(2, -1)
    assert all(entry is None for entry in table)
    geometry.learn_move(2, -1, config_index((30, 30, 0)))
    assert table[config_index((30, 30, 0))] is False
    assert sum(entry is not None for entry in table) == 1


def test_move_tables_are_shared_per_geometry_and_motor() -> None:
    geometry = ArmGeometry(world())
    assert geometry.move_table(1, 1) is geometry.move_table(1, 1)
    assert geometry.move_table(1, 1) is not geometry.move_table(1, -1)
    assert geometry.move_table(1, 1) is not ArmGeometry(world()).move_table(1, 1)


# --- SimArm -------------------------------------------------------------------------------

def test_calls_before_reset_say_what_to_call_first() -> None:
    arm = SimArm(world())
    with pytest.raises(RobotStateError, match=r"reset\(\)"):
        arm.apply(MotorCommand(0, 1))
    with pytest.raises(RobotStateError, match=r"reset\(\)"):
        arm.sense()
    with pytest.raises(RobotStateError, match=r"reset\(\)"):
        _ = arm.config


def test_reset_and_moves() -> None:
    arm = SimArm(world(start="30 30 30"))
    assert arm.reset().config == (30, 30, 30)
    assert arm.apply(MotorCommand(0, 1)).config == (31, 30, 30)
    assert arm.apply(MotorCommand(2, -1)).config == (31, 30, 29)
    assert arm.config == (31, 30, 29)
    assert arm.sense().config == (31, 30, 29)
    assert arm.reset().config == (30, 30, 30)


def test_a_hit_leaves_the_arm_in_place() -> None:
    # A wall 1.5 px clear of the straight-up arm: one clockwise shoulder step runs into it.
    arm = SimArm(world(f"{160 + LINK_RADIUS + 1.5} 60 200 200"))
    arm.reset()
    obs = arm.apply(MotorCommand(0, 1))
    assert obs.hit
    assert obs.config == (31, 30, 30)
    assert arm.config == (30, 30, 30)
    assert arm.apply(MotorCommand(0, -1)).config == (29, 30, 30)
    assert arm.move_to((31, 30, 30)).hit
    assert arm.config == (29, 30, 30)


def test_joint_limits_hold_the_arm_without_a_hit() -> None:
    arm = SimArm(world(image="400 240", base="200 228", start="0 30 59"))
    arm.reset()
    for command, config in ((MotorCommand(0, -1), (0, 30, 59)), (MotorCommand(2, 1), (0, 30, 59))):
        obs = arm.apply(command)
        assert obs.config == config
        assert not obs.hit
    assert arm.apply(MotorCommand(0, 1)).config == (1, 30, 59)


@pytest.mark.parametrize("command", [MotorCommand(3, 1), MotorCommand(0, 2), MotorCommand(1, 0)])
def test_bad_motor_commands_are_refused(command: MotorCommand) -> None:
    arm = SimArm(world())
    arm.reset()
    with pytest.raises(ValueError, match="bad motor command"):
        arm.apply(command)


def test_describe() -> None:
    info = SimArm(world(), robot_id="sim-7").describe()
    assert (info.robot_id, info.model, info.physical, info.dof, info.positions, info.world) == (
        "sim-7", "arm3", False, 3, POSITIONS_PER_JOINT, "test")
