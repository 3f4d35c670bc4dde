"""The child processes of ``evofleet up`` (memo store and workers), from the launcher's side.

Children are spawned first (:meth:`Children.spawn`) and each is told its command line later
(:meth:`Children.start`): a fresh interpreter spends a good part of the start-up importing
zenoh and the project, and it does so while the launcher sets the run up. Each child is a new
interpreter running :mod:`evofleet._child` (no fork: nothing of the launcher is copied into
it), told its command line on its stdin; multiprocessing's spawn would do the same and also
start a resource tracker and import the launcher's main module in every child, which on two
cores delayed the first jobs by a few tens of milliseconds.
"""

from __future__ import annotations

import contextlib
import json
import subprocess
import sys
import time

__all__ = ["Children", "child_names"]

WARM = {"memo": ("memo_store",), "worker": ("workers",)}
"""What each role's child imports while it waits for its command line."""


def child_names(workers: int, online: bool) -> list[str]:
    """The children of a fleet: ``memo`` with ``online``, then ``worker-0`` ..."""
    return (["memo"] if online else []) + [f"worker-{index}" for index in range(workers)]


class Children:
    """Spawned children by name, each told its command line once, ended by its own handle."""

    def __init__(self) -> None:
        self.processes: dict[str, subprocess.Popen[bytes]] = {}
        self.worker_ids: dict[str, str] = {}
        """Child name -> the worker id it serves under."""
        self._told: set[str] = set()

    def spawn(self, name: str, warm: tuple[str, ...] | None = None) -> None:
        """Start child ``name``, importing ``warm`` (by default what its role needs), to be
        told its command line later."""
        modules = WARM[name.split("-")[0]] if warm is None else warm
        self.processes[name] = subprocess.Popen(
            [sys.executable, "-m", "evofleet._child", *modules], stdin=subprocess.PIPE)

    def start(self, name: str, argv: list[str]) -> None:
        """Tell the spawned child ``name`` to run ``argv``.

        A child that died while importing (its traceback is on stderr) is left for the
        watch on failed workers to report.
        """
        self._told.add(name)
        orders = self.processes[name].stdin
        assert orders is not None  # spawned with a pipe
        try:
            orders.write(json.dumps(argv).encode() + b"\n")
            orders.close()
        except (BrokenPipeError, ConnectionResetError):
            print(f"evofleet up: {name} exited before it could start", file=sys.stderr)

    def dismiss_idle(self) -> None:
        """Let every child that was never told a command line exit."""
        for name in self.processes:
            if name not in self._told:
                self._dismiss(name)

    def workers(self) -> list[subprocess.Popen[bytes]]:
        return [p for name, p in self.processes.items() if name.startswith("worker")]

    def wait_for_workers(self, deadline: float) -> None:
        """Wait for the workers to exit, until ``deadline`` (``time.monotonic()``, s)."""
        for process in self.workers():
            _wait(process, deadline - time.monotonic())

    def workers_failed(self) -> bool:
        """No worker is left and at least one of them crashed."""
        codes = [p.poll() for p in self.workers()]
        return None not in codes and any(codes)

    def stop(self, timeout: float = 5.0) -> None:
        """Give each child ``timeout`` to finish on its own, then SIGTERM, then SIGKILL."""
        self.dismiss_idle()
        deadline = time.monotonic() + timeout
        for process in self.processes.values():
            _wait(process, deadline - time.monotonic())
        for process in self.processes.values():
            for end in (process.terminate, process.kill):
                if process.poll() is None:
                    end()
                    _wait(process, timeout)

    def _dismiss(self, name: str) -> None:
        orders = self.processes[name].stdin
        if orders is not None and not orders.closed:
            with contextlib.suppress(BrokenPipeError):
                orders.close()  # end of its stdin: a child told nothing exits quietly


def _wait(process: subprocess.Popen[bytes], timeout: float) -> None:
    """Wait up to ``timeout`` s for ``process`` to exit (at once if it has)."""
    with contextlib.suppress(subprocess.TimeoutExpired):
        process.wait(max(0.0, timeout))
