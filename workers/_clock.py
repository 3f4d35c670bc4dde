"""Robot time: what on-line evolution costs, accounted per robot move.

A physical move (observing a configuration the memo did not know) and a sync move (getting the
robot to where the program virtually is) each cost a fixed robot time, 1 s by default as in the
seed's arm; virtual moves cost none. The clock only accounts for that time, or, with
``real_time``, also waits for it, as a stand-in robot pacing itself like the real one.
"""

from __future__ import annotations

import time

__all__ = ["RobotClock"]


class RobotClock:
    """Accumulates robot time; optionally sleeps through it."""

    def __init__(self, move_s: float = 1.0, sync_move_s: float | None = None,
                 real_time: bool = False) -> None:
        if move_s < 0 or (sync_move_s is not None and sync_move_s < 0):
            raise ValueError("move times must be >= 0 s")
        self.move_s = float(move_s)
        """Robot time of one physical move, s."""
        self.sync_move_s = float(move_s if sync_move_s is None else sync_move_s)
        """Robot time of one sync move, s."""
        self.real_time = real_time
        """Also wait for the robot time to pass."""
        self.robot_time_s = 0.0
        """Robot time accounted so far, s."""
        self.waited_s = 0.0
        """Wall time spent waiting for robot time, s (0 unless ``real_time``)."""

    def physical_move(self) -> float:
        """Account one physical move; returns its robot time, s."""
        return self.charge(self.move_s)

    def sync_move(self) -> float:
        """Account one sync move; returns its robot time, s."""
        return self.charge(self.sync_move_s)

    def charge(self, seconds: float) -> float:
        """Account ``seconds`` of robot time (and wait for them in real time)."""
        self.robot_time_s += seconds
        if self.real_time and seconds > 0:
            started = time.monotonic()
            time.sleep(seconds)
            self.waited_s += time.monotonic() - started
        return seconds
