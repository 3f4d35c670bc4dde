"""The synthetic n-joint arm: the 3-DOF arm's kinematics and collisions extended to n joints."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robot_agents import (
    POSITIONS_PER_JOINT,
    SENSING_TERMINALS,
    ArmGeometry,
    SyntheticArm,
    World,
    joint_names,
    load_world,
    motor_terminals,
    parse_world,
    synthetic_primitives,
)
from schemas import REACHING, Program, ProgramSyntaxError


def world(*obstacles: str, start: str = "30 30 30") -> World:
    lines = ["format 1", "image 320 240", "base 160 228", "links 70 55 40",
             "target 250 100 5", f"start {start}", *(f"obstacle {r}" for r in obstacles)]
    return parse_world("\n".join(lines) + "\n", name="test")


def test_three_joints_with_the_real_links_observe_as_the_real_arm() -> None:
    env = load_world("C")  # a wall with a window: both colliding and free configurations
    real, synthetic = ArmGeometry(env), SyntheticArm(env, 3, links=env.links)
    rng = np.random.default_rng(5)
    configs = [tuple(int(v) for v in c) for c in rng.integers(0, 60, size=(400, 3))]
    hits = 0
    for config in configs:
        ours, theirs = synthetic.observe(config), real.observe(config)
        assert np.array(ours.points) == pytest.approx(np.array(theirs.points))
        assert (ours.hit, ours.see) == (theirs.hit, theirs.see)
        assert ours.distance == pytest.approx(theirs.distance)
        hits += ours.hit
    assert 0 < hits < len(configs)


@pytest.mark.parametrize("dof", [2, 3, 5, 7])
def test_equal_links_keep_the_total_reach(dof: int) -> None:
    arm = SyntheticArm(world(), dof)
    assert sum(arm.links) == pytest.approx(165.0)
    assert len(set(arm.links)) == 1
    tip = arm.points((45, *[30] * (dof - 1)))[-1]  # straight, 45 degrees up to the right
    assert tip == pytest.approx((160 + 165 * math.cos(math.pi / 4),
                                 228 - 165 * math.sin(math.pi / 4)))


def test_a_joint_step_turns_everything_beyond_it_clockwise_about_it() -> None:
    arm = SyntheticArm(world(), 6)
    before = arm.points((30, 30, 30, 30, 30, 30))
    after = arm.points((30, 30, 30, 31, 30, 30))
    assert np.array(after[:4]) == pytest.approx(np.array(before[:4]))
    px, py = before[3]
    turn = math.radians(-3.0)  # clockwise as a viewer sees the image (y down)
    for (x, y), moved in zip(before[4:], after[4:], strict=True):
        dx, dy = x - px, -(y - py)
        expected = (px + dx * math.cos(turn) - dy * math.sin(turn),
                    py - (dx * math.sin(turn) + dy * math.cos(turn)))
        assert moved == pytest.approx(expected)


def test_an_obstacle_across_a_middle_link_is_a_hit() -> None:
    arm = SyntheticArm(world("150 150 170 160"), 6)  # across the second link when straight up
    assert arm.observe((30,) * 6).hit
    assert not arm.observe((10, *[30] * 5)).hit


def test_the_start_keeps_shoulder_elbow_and_wrist_and_straightens_the_rest() -> None:
    env = world(start="50 40 44")
    assert SyntheticArm(env, 3).start == (50, 40, 44)
    assert SyntheticArm(env, 5).start == (50, 40, 30, 30, 44)
    assert SyntheticArm(env, 2).start == (50, 44)


def test_three_joints_use_the_seeds_primitives() -> None:
    assert synthetic_primitives(3) is REACHING
    assert joint_names(3) == ("S", "E", "W")


def test_more_joints_add_a_motor_pair_per_joint_and_keep_the_rest() -> None:
    pset = synthetic_primitives(5)
    motors = [name for name, _, _ in motor_terminals(5)]
    assert motors == ["Sp", "Sm", "E1p", "E1m", "E2p", "E2m", "E3p", "E3m", "Wp", "Wm"]
    assert pset.terminals == (*motors, *SENSING_TERMINALS)
    assert dict(pset.functions) == dict(REACHING.functions)
    assert {(j, d) for _, j, d in motor_terminals(5)} == {(j, d) for j in range(5)
                                                          for d in (1, -1)}
    text = "(IF-AND Closer See E3p (IF-NOT HitPT E1p Wm))"
    assert Program.from_text(text, pset).to_text() == text
    with pytest.raises(ProgramSyntaxError):
        Program.from_text(text, synthetic_primitives(4))


@pytest.mark.parametrize("dof", [1, 17])
def test_unsupported_joint_counts_are_refused(dof: int) -> None:
    with pytest.raises(ValueError, match="joints"):
        SyntheticArm(world(), dof)


def test_bad_links_and_configurations_are_refused() -> None:
    with pytest.raises(ValueError, match="4 positive link lengths"):
        SyntheticArm(world(), 4, links=(50.0, 50.0, 50.0))
    arm = SyntheticArm(world(), 4)
    with pytest.raises(ValueError, match="4 positions"):
        arm.observe((30, 30, 30))
    with pytest.raises(ValueError, match="4 positions"):
        arm.observe((30, 30, 30, POSITIONS_PER_JOINT))
    assert arm.capacity == POSITIONS_PER_JOINT ** 4
