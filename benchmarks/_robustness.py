"""Robustness of programs evolved off-line and on-line (seed 000, Tables 5 and 6), shared by
``table5.py`` and ``table6.py``.

For each environment and arm seed, one emulated arm (:class:`robot_agents.EmulatedRig`: servo
offsets, jitter and backlash, link lengths off nominal, lens distortion, noisy marks, at
``--noise`` times the :class:`robot_agents.NoiseModel` magnitudes) is driven through the
physical arm's code path (servo driver, group moves, hit -> move back) on a virtual clock:

1. *Kinematic calibration* (seed 001, section 3.1): the arm is moved to a few configurations
   near its start and the camera measures its marks; the shoulder position and the three link
   lengths are fitted to them (mean of the measured base and of the distances between marks).
2. *Off-line*: steady-state tree GP (Table 3) on the ideal simulator (:class:`SimArm` geometry)
   over the world with those fitted values, until solved, stagnant or out of budget.
3. *On-line*: the same GP, every evaluation on the emulated arm through the memo
   (:class:`workers.MemoSource`, a real memo store served over zenoh on loopback).
4. *Tests*: each best program runs ``tests`` times on the same arm, each run with its own noise
   seed (the fixed errors stay: the same arm on another day), every move physical. A run
   succeeds when the vision puts the end effector within 2 px of the target. Every requested
   effect of a test run (the start and each move) is also looked up in the memo the on-line
   evolution built, without using or adding to it: its misses are Table 6's configurations
   not found in the memory.

The GP runs in-process (``coordinator.SteadyState`` with ``workers.evaluate``) and the arm
in-process; with ``vision="model"`` (the default, for speed) the camera is not rendered: each
observation is the rig's true mark positions with the centroid noise, imaged through the rig's
lens and undistorted with the camera calibration made from the rig's chessboard views, which is
what the OpenCV vision measures to within its own sub-pixel error; ``vision="full"`` renders
every frame and runs the OpenCV vision (about 20 times slower). One process per environment
and seed, ``jobs`` at a time; results are cached by their settings so that ``table6.py`` after
``table5.py`` (or the other way round) costs nothing.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import math
import multiprocessing as mp
import os
import statistics
import tempfile
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from coordinator import GPConfig, SteadyState
from memo_store import MemoClient, MemoService, MemoStorage, NoPathError
from robot_agents import (
    ArmGeometry,
    ArmObservation,
    CameraCalibration,
    Config,
    EmulatedRig,
    NoiseModel,
    PhysicalArm,
    PhysicalSettings,
    RigCamera,
    RigDriver,
    RobotError,
    VirtualClock,
    World,
    calibrate_camera,
    load_world,
)
from schemas import Program, free_endpoint, open_session
from workers import EvaluationMemo, GeometrySource, MemoSource, RobotClock, evaluate
from workers import memo_space_for as _memo_space_for

__all__ = [
    "RESULTS_MD",
    "Settings",
    "add_options",
    "compare_vision",
    "run_all",
    "settings_from",
    "write_section",
]

RESULTS_MD = Path(__file__).resolve().parent.parent / "docs" / "results.md"
"""The results page the tables are written into."""
CACHE_VERSION = 2
"""Bumped whenever the experiment changes what it computes."""


@dataclass(frozen=True)
class Settings:
    """One robustness experiment."""

    envs: tuple[str, ...] = ("A", "B", "C", "D", "E")
    """Environments (shipped names or .world paths)."""
    noise: tuple[float, ...] = (1.0,)
    """Noise levels, multiples of the NoiseModel magnitudes (0 = the ideal arm)."""
    seeds: int = 1
    """Emulated arms (each with its own fixed errors) per environment and noise level."""
    first_seed: int = 0
    """Seed of the first arm; also seeds its evolutions."""
    tests: int = 10
    """Test runs of each best program, each with its own noise seed."""
    population: int = 200
    """GP population, programs (Table 3)."""
    offline_evaluations: int = 10_000
    """Evaluation budget of the off-line evolution, evaluations."""
    online_evaluations: int = 10_000
    """Evaluation budget of the on-line evolution, evaluations (most runs end sooner, solved
    or after 10 generation-equivalents without progress, as Table 3 says)."""
    calibration_configs: int = 6
    """Configurations measured for the kinematic calibration."""
    vision: str = "model"
    """``model`` (marks measured through lens and calibration) or ``full`` (OpenCV on frames)."""


def add_options(parser: Any) -> None:
    """Command-line options of both table scripts."""
    d = Settings()
    parser.add_argument("--envs", default=",".join(d.envs), help="environments (default A-E)")
    parser.add_argument("--noise", default="1",
                        help="noise level(s), comma separated, e.g. 0,0.5,1,2 (default 1)")
    parser.add_argument("--seeds", type=int, default=d.seeds,
                        help=f"emulated arms per environment and level (default {d.seeds})")
    parser.add_argument("--first-seed", type=int, default=d.first_seed)
    parser.add_argument("--tests", type=int, default=d.tests,
                        help=f"test runs per best program (default {d.tests})")
    parser.add_argument("--population", type=int, default=d.population)
    parser.add_argument("--offline-evaluations", type=int, default=d.offline_evaluations)
    parser.add_argument("--online-evaluations", type=int, default=d.online_evaluations)
    parser.add_argument("--vision", choices=("model", "full"), default=d.vision,
                        help="measure marks through the lens model (default) or render frames "
                        "and run the OpenCV vision (slow)")
    parser.add_argument("--jobs", type=int, default=2,
                        help="environments evaluated in parallel processes (default 2)")
    parser.add_argument("--fresh", action="store_true", help="ignore cached results")
    parser.add_argument("--no-write", action="store_true",
                        help="do not write the table into docs/results.md")


def settings_from(args: Any) -> Settings:
    return Settings(envs=tuple(e for e in args.envs.split(",") if e),
                    noise=tuple(float(v) for v in args.noise.split(",") if v),
                    seeds=args.seeds, first_seed=args.first_seed, tests=args.tests,
                    population=args.population, offline_evaluations=args.offline_evaluations,
                    online_evaluations=args.online_evaluations, vision=args.vision)


# -- the arm ----------------------------------------------------------------------------------


class MeasuredArm(PhysicalArm):
    """The physical arm on an emulated rig whose camera is measured, not rendered.

    Each observation takes the rig's true mark positions, adds the centroid noise, images them
    through the rig's lens and undistorts them with the camera calibration: the vision's
    measurement without the frame. Hits, line of sight and distance follow from the measured
    marks and the world's obstacles and target, as the vision computes them from its survey."""

    def __init__(self, rig: EmulatedRig, calibration: CameraCalibration,
                 settings: PhysicalSettings, seed: int) -> None:
        super().__init__(rig.world, RigDriver(rig), RigCamera(rig), calibration,
                         robot_id=f"emulated-{seed}", settings=settings, clock=rig.clock)
        self.rig = rig
        self._ideal = ArmGeometry(rig.world)
        self._rng = np.random.default_rng(seed)

    def reseed(self, seed: int) -> None:
        self.rig.reseed(seed)
        self._rng = np.random.default_rng([seed, 7])

    def reset(self) -> ArmObservation:
        self._require_open()
        start = self.world.start
        self._config = None
        self._move(start, self.settings.reset_ms)
        obs = self._observe(start)
        self._config = start
        return obs

    def _observe(self, config: Config) -> ArmObservation:
        true = np.array(self.rig.geometry.points(self.rig.joint_positions()))  # type: ignore
        true += self._rng.normal(0.0, self.rig.noise.centroid_noise_px, true.shape)
        measured = self.calibration.undistort_points(self.rig.camera.distort(true))
        points = tuple((float(x), float(y)) for x, y in measured)
        tx, ty = self.world.target
        return ArmObservation(config=config, points=points, hit=self._ideal.hits(points),
                              see=self._ideal.sees(points[-1]),
                              distance=math.hypot(points[-1][0] - tx, points[-1][1] - ty))


class FullVisionArm(PhysicalArm):
    """The physical arm on an emulated rig, every observation from a rendered frame."""

    def __init__(self, rig: EmulatedRig, calibration: CameraCalibration,
                 settings: PhysicalSettings, seed: int) -> None:
        super().__init__(rig.world, RigDriver(rig), RigCamera(rig), calibration,
                         robot_id=f"emulated-{seed}", settings=settings, clock=rig.clock)
        self.rig = rig

    def reseed(self, seed: int) -> None:
        self.rig.reseed(seed)


def build_arm(world: World, noise: float, seed: int, vision: str) -> PhysicalArm:
    """The emulated arm of ``seed`` in ``world`` at noise level ``noise``, camera calibrated."""
    rig = EmulatedRig(world, NoiseModel().scaled(noise), seed, VirtualClock())
    pattern = RigCamera(rig, calibration_pattern=True)
    calibration = calibrate_camera([pattern.read() for _ in range(rig.calibration_views)])
    settings = PhysicalSettings(move_ms=1000.0, reset_ms=2000.0)
    kind = MeasuredArm if vision == "model" else FullVisionArm
    return kind(rig, calibration, settings, seed)


def compare_vision(env: str, noise: float, seed: int, configs: int = 40) -> dict[str, Any]:
    """How far the measured marks (``vision="model"``) lie from what the OpenCV vision reads
    in rendered frames of the same arm at the same moments: both over ``configs`` random
    configurations the ideal model says are free."""
    world = load_world(env)
    arm = build_arm(world, noise, seed, "full")
    model = MeasuredArm(arm.rig, arm.calibration, arm.settings, seed)  # type: ignore[attr-defined]
    rng = np.random.default_rng(seed)
    ideal = ArmGeometry(world)
    arm.reset()
    errors, hits_agree, tried = [], 0, 0
    while tried < configs:
        config = tuple(int(v) for v in rng.integers(0, 60, 3))
        if ideal.observe(config).hit:
            continue
        tried += 1
        try:
            seen = arm.move_to(config)  # type: ignore[arg-type]
        except RobotError:
            arm.reset()
            continue
        measured = model._observe(config)  # type: ignore[arg-type]
        if seen.hit:  # the arm moved back: compare where it stands now
            seen, measured = arm.sense(), model._observe(arm.config)
        errors.append(float(np.hypot(*(np.array(seen.points) - np.array(measured.points)).T).max()))
        hits_agree += seen.hit == measured.hit
    return {"check": "vision", "env": env, "noise": noise, "configs": len(errors),
            "max_mark_difference_px": round(max(errors), 3),
            "mean_max_mark_difference_px": round(statistics.fmean(errors), 3),
            "hit_agreement": hits_agree / len(errors)}


# -- 1. kinematic calibration -----------------------------------------------------------------


def calibration_configs(world: World, count: int) -> list[Config]:
    """The start and configurations a few steps from it on each joint, free in the model."""
    ideal = ArmGeometry(world)
    s = world.start
    near = [(s[0] + d0, s[1] + d1, s[2] + d2) for d0, d1, d2 in
            ((4, 0, 0), (-4, 0, 0), (0, 5, 0), (0, -5, 0), (0, 0, 6), (0, 0, -6), (3, 4, 5),
             (-3, -4, -5), (6, -3, 4), (-6, 3, -4))]
    chosen = [s] + [c for c in near if all(0 <= v < 60 for v in c) and not ideal.observe(c).hit]
    return chosen[:count]


def fit_kinematics(arm: PhysicalArm, world: World, count: int) -> tuple[World, dict[str, Any]]:
    """Fit the shoulder position and link lengths to the marks measured at a few
    configurations; returns the fitted world and how far it is from the rig's truth."""
    arm.reset()
    marks = []
    for config in calibration_configs(world, count):
        obs = arm.move_to(config)
        if not obs.hit:
            marks.append(np.array(obs.points))
    arm.reset()  # back at the start, where every evolution begins
    points = np.stack(marks)  # (configs, 4, 2)
    base = points[:, 0].mean(axis=0)
    links = np.linalg.norm(np.diff(points, axis=1), axis=2).mean(axis=0)
    fitted = dataclasses.replace(world, base=(float(base[0]), float(base[1])),
                                 links=(float(links[0]), float(links[1]), float(links[2])))
    truth = arm.rig.truth_world  # type: ignore[attr-defined]
    report = {"configs": len(marks),
              "base_error_px": float(np.hypot(*(base - np.array(truth.base)))),
              "link_error_px": [round(float(a - b), 3) for a, b in zip(links, truth.links,
                                                                          strict=True)],
              "nominal_link_error_px": [round(float(a - b), 3) for a, b in
                                        zip(world.links, truth.links, strict=True)]}
    return fitted, report


# -- 2. and 3. evolution ----------------------------------------------------------------------


def evolve(config: GPConfig, seed: int, run: Callable[[Program], float | None]
           ) -> dict[str, Any]:
    """Steady-state GP until it stops; ``run`` evaluates a program (None: no result)."""
    strategy = SteadyState(config, seed)
    started, failed = time.perf_counter(), 0
    while strategy.stop_reason() is None:
        program = strategy.ask()
        assert program is not None  # in-process every ask is told before the next
        fitness = run(program)
        if fitness is None:
            failed += 1
            continue
        strategy.tell(program, fitness)
    best = strategy.best
    assert best is not None
    return {"stop_reason": strategy.stop_reason(), "evaluations": strategy.evaluations,
            "best_fitness": best[1], "program": best[0].to_text(), "failed": failed,
            "wall_s": round(time.perf_counter() - started, 3)}


def evolve_offline(fitted: World, settings: Settings, seed: int) -> dict[str, Any]:
    source = GeometrySource(ArmGeometry(fitted))
    config = GPConfig(population=settings.population,
                      max_evaluations=settings.offline_evaluations)
    return evolve(config, seed, lambda program: evaluate(program, source, fitted.start,
                                                         fitted.steps).fitness)


def evolve_online(arm: PhysicalArm, source: MemoSource, settings: Settings, seed: int
                  ) -> dict[str, Any]:
    world = arm.world
    failures: dict[str, int] = {}

    def run(program: Program) -> float | None:
        try:
            fitness = evaluate(program, source, world.start, world.steps).fitness
        except (RobotError, NoPathError) as exc:
            # a frame the vision could not read, or no known-free way to where the program
            # virtually is: this program gets no result, the arm starts again from its start
            source.abort_evaluation()
            arm.reset()
            failures[type(exc).__name__] = failures.get(type(exc).__name__, 0) + 1
            return None
        source.end_evaluation()
        return fitness

    config = GPConfig(population=settings.population,
                      max_evaluations=settings.online_evaluations)
    record = evolve(config, seed, run)
    totals = source.totals
    record.update(entries=source.client.entries, lookups=totals.lookups, hits=totals.hits,
                  physical_moves=totals.physical_moves, sync_moves=totals.sync_moves,
                  robot_time_h=round(totals.robot_time_s / 3600.0, 3), failures=failures)
    return record


# -- 4. tests ---------------------------------------------------------------------------------


class MemoProbe:
    """A motion source that moves the arm at every request and looks each requested effect up
    in a memo it neither uses nor changes."""

    def __init__(self, arm: PhysicalArm, client: MemoClient) -> None:
        self.arm = arm
        self.client = client
        self.lookups = self.misses = 0

    def _look(self, config: Config) -> None:
        self.lookups += 1
        if self.client.peek(config) is None:
            self.misses += 1

    def begin(self, start: Config) -> ArmObservation:
        self._look(start)
        return self.arm.reset()

    def move(self, current: Config, target: Config) -> ArmObservation:
        self._look(target)
        return self.arm.move_to(target)

    def memo(self) -> EvaluationMemo:
        return EvaluationMemo(lookups=self.lookups, hits=self.lookups - self.misses,
                              misses=self.misses, physical_moves=self.lookups)


def test_runs(arm: PhysicalArm, program_text: str, client: MemoClient, tests: int, seed: int
              ) -> list[dict[str, Any]]:
    """``tests`` physical runs of the program, run ``i`` with noise seed ``(seed, i)``."""
    program = Program.from_text(program_text)
    runs = []
    for index in range(tests):
        arm.reseed(seed * 1000 + index + 1)  # type: ignore[attr-defined]
        probe = MemoProbe(arm, client)
        record: dict[str, Any]
        try:
            outcome = evaluate(program, probe, arm.world.start, arm.world.steps)
            record = {"success": outcome.solved, "distance": round(outcome.distance, 3)}
        except RobotError as exc:  # vision failed on every retry: the run fails
            record = {"success": False, "distance": None, "error": str(exc)[:120]}
        memo = probe.memo()
        runs.append({**record, "lookups": memo.lookups, "misses": memo.misses})
    return runs


# -- one case, all cases ----------------------------------------------------------------------


def run_case(env: str, noise: float, seed: int, settings: Settings) -> dict[str, Any]:
    """Calibrate, evolve off-line and on-line, test both programs; one JSON-ready record."""
    started = time.perf_counter()
    # the store warns of every observation that disagrees with its entry: noise, counted below
    logging.getLogger("memo_store").setLevel(logging.ERROR)
    world = load_world(env)
    arm = build_arm(world, noise, seed, settings.vision)
    fitted, fit = fit_kinematics(arm, world, settings.calibration_configs)
    offline = evolve_offline(fitted, settings, seed)
    endpoint = free_endpoint()
    with tempfile.TemporaryDirectory() as tmp, open_session("router", listen=[endpoint]), \
            open_session("client", connect=[endpoint]) as store_session, \
            open_session("client", connect=[endpoint]) as session:
        storage = MemoStorage(Path(tmp) / "memo.db")
        with MemoService(store_session, storage):
            client = MemoClient(session, _memo_space_for(arm), fsync=False)
            source = MemoSource(arm, client, RobotClock(move_s=1.0))
            online = evolve_online(arm, source, settings, seed)
            source.flush()
            online["disagreements"] = len(storage.disagreements_of(client.spec.name))
            tested = time.perf_counter()
            tests = {"online": test_runs(arm, online["program"], client, settings.tests, seed),
                     "offline": test_runs(arm, offline["program"], client, settings.tests,
                                          seed)}
            test_s = time.perf_counter() - tested
            client.close()
        storage.close()
    return {"env": world.name, "noise": noise, "seed": seed, "vision": settings.vision,
            "kinematics": fit, "offline": offline, "online": online, "tests": tests,
            "test_wall_s": round(test_s, 3), "wall_s": round(time.perf_counter() - started, 3)}


def _case(job: tuple[int, tuple[str, float, int, Settings]]) -> tuple[int, dict[str, Any]]:
    index, case = job
    return index, run_case(*case)


CACHE_DIR = Path(tempfile.gettempdir()) / "evofleet-robustness"
"""Where finished cases are kept, one JSON file each, named by everything that shapes them."""


def case_path(env: str, noise: float, seed: int, settings: Settings) -> Path:
    shaping = {k: v for k, v in dataclasses.asdict(settings).items()
               if k not in ("envs", "noise", "seeds", "first_seed")}
    text = json.dumps({"v": CACHE_VERSION, "env": env, "noise": noise, "seed": seed,
                       **shaping}, sort_keys=True)
    return CACHE_DIR / f"{hashlib.sha256(text.encode()).hexdigest()[:16]}.json"


def run_all(settings: Settings, jobs: int = 2, fresh: bool = False,
            progress: Callable[[dict[str, Any], bool], None] | None = None
            ) -> list[dict[str, Any]]:
    """Every case of ``settings``: a case already computed with the same settings is read
    from the cache unless ``fresh``; ``progress(record, cached)`` sees each as it comes."""
    cases = [(env, noise, seed, settings) for noise in settings.noise for env in settings.envs
             for seed in range(settings.first_seed, settings.first_seed + settings.seeds)]
    done: dict[int, dict[str, Any]] = {}
    missing = []
    for index, case in enumerate(cases):
        path = case_path(*case)
        if path.exists() and not fresh:
            done[index] = json.loads(path.read_text())
            if progress:
                progress(done[index], True)
        else:
            missing.append(index)

    def finished(index: int, record: dict[str, Any]) -> None:
        path = case_path(*cases[index])
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(record) + "\n")
        done[index] = record
        if progress:
            progress(record, False)

    work = [(index, cases[index]) for index in missing]
    if jobs > 1 and len(work) > 1:
        with mp.get_context("spawn").Pool(min(jobs, len(work))) as pool:
            for index, record in pool.imap_unordered(_case, work):
                finished(index, record)
    else:
        for job in work:
            finished(*_case(job))
    return [done[i] for i in range(len(cases))]


# -- summaries and the results page ------------------------------------------------------------


def by_env(records: Iterable[dict[str, Any]], noise: float) -> dict[str, list[dict[str, Any]]]:
    grouped: dict[str, list[dict[str, Any]]] = {}
    for record in records:
        if record["noise"] == noise:
            grouped.setdefault(record["env"], []).append(record)
    return grouped


def robustness(records: Sequence[dict[str, Any]], kind: str, solved_only: bool = False
               ) -> float:
    """Percentage of successful test runs of the ``kind`` programs (with ``solved_only``, of
    those whose evolution reached fitness 1000; NaN when there are none)."""
    runs = [run for r in records for run in r["tests"][kind]
            if not solved_only or r[kind]["stop_reason"] == "solved"]
    return 100.0 * sum(run["success"] for run in runs) / len(runs) if runs else math.nan


def mean_or_none(values: Sequence[float]) -> float | None:
    return statistics.fmean(values) if values else None


def write_section(heading: str, body: str, path: Path = RESULTS_MD) -> None:
    """Put ``## heading`` and ``body`` into the results page, replacing that section only."""
    text = path.read_text() if path.exists() else "# Results\n"
    marker = f"## {heading}"
    section = f"{marker}\n\n{body.strip()}\n"
    start = text.find(marker + "\n")
    if start < 0:
        text = text.rstrip("\n") + "\n\n" + section
    else:
        following = text.find("\n## ", start + len(marker))
        rest = "" if following < 0 else text[following + 1:]
        text = text[:start] + section + ("\n" + rest if rest else "")
    temporary = path.with_suffix(f".{os.getpid()}.tmp")
    temporary.write_text(text)
    temporary.replace(path)
