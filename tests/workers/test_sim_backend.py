"""The simulated backend: outcomes of programs evaluated before are reused, and only where the
ideal arm makes them exact (same world, same budget)."""

from __future__ import annotations

import numpy as np

from coordinator import grow
from robot_agents import ArmGeometry, find_world, parse_world
from schemas import REACHING, Job, JobBatch, Program
from workers import GeometrySource, SimBackend, evaluate

TEXT = find_world("C").read_text()
WORLD = parse_world(TEXT, name="C")


def batch(programs: list[Program], budget: int, text: str = TEXT) -> JobBatch:
    return JobBatch(run="r", task="reaching", env="C", world=text, budget=budget, lease_s=30.0,
                    jobs=tuple(Job(f"r.{i}", p.tokens) for i, p in enumerate(programs)))


def _programs(count: int) -> list[Program]:
    rng = np.random.default_rng(4)
    return [grow(REACHING, 4, rng, root_function=True) for _ in range(count)]


def test_a_program_evaluated_again_gets_the_same_result_without_running() -> None:
    programs = _programs(30)
    jobs = batch(programs + programs, WORLD.steps)
    backend = SimBackend()
    results = [backend.evaluate(jobs, job) for job in jobs.jobs]
    assert backend.reused == 30
    for first, again in zip(results[:30], results[30:], strict=True):
        assert (again.fitness, again.distance, again.moves, again.solved) == (
            first.fitness, first.distance, first.moves, first.solved)
    fresh = GeometrySource(ArmGeometry(WORLD))
    for program, result in zip(programs, results[:30], strict=True):
        truth = evaluate(program, fresh, WORLD.start, WORLD.steps)
        assert (result.fitness, result.moves) == (truth.fitness, truth.moves)


def test_outcomes_are_not_shared_across_budgets_or_worlds() -> None:
    programs = _programs(10)
    backend = SimBackend()
    text = TEXT
    for job in batch(programs, WORLD.steps, text).jobs:
        backend.evaluate(batch(programs, WORLD.steps, text), job)
    short = batch(programs, 5, text)
    results = [backend.evaluate(short, job) for job in short.jobs]
    assert backend.reused == 0 and all(r.moves <= 5 for r in results)
    other = batch(programs, WORLD.steps, text + "\n")
    for job in other.jobs:
        backend.evaluate(other, job)
    assert backend.reused == 0


def test_the_memory_is_bounded_and_can_be_turned_off() -> None:
    programs = _programs(12)
    text = TEXT
    small = SimBackend(memory=4)
    jobs = batch(programs + programs, WORLD.steps, text)
    for job in jobs.jobs:
        small.evaluate(jobs, job)
    assert small.reused == 0  # each program was pushed out before it came again
    off = SimBackend(memory=0)
    for job in jobs.jobs:
        off.evaluate(jobs, job)
    assert off.reused == 0
