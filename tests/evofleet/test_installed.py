"""evofleet installed the ordinary way: a wheel in a fresh venv, run outside the checkout.

The wheel is built from a copy of the sources (no build directory of earlier builds in it) and
installed without its dependencies into a new venv; the dependencies are those of the test's
own environment, made visible by a ``.pth`` line naming its site-packages directory (the
editable install there is not: its own ``.pth`` files are not read that way), so every
evofleet module comes from the wheel.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SOURCES = shutil.ignore_patterns(".venv", ".git", "build", "*.egg-info", "runs", "__pycache__",
                                 ".*_cache", "journals", "*.sqlite*")


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A venv holding evofleet from its wheel; returns its bin directory."""
    tmp = tmp_path_factory.mktemp("wheel")
    shutil.copytree(ROOT, tmp / "src", ignore=SOURCES)
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--quiet", "-w",
                    str(tmp / "dist"), str(tmp / "src")], check=True, timeout=600)
    (wheel,) = (tmp / "dist").glob("evofleet-*.whl")
    venv = tmp / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    python = venv / "bin" / "python"
    subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install",
                    "--no-deps", "--quiet", str(wheel)], check=True, timeout=300)
    site = subprocess.run([str(python), "-c", "import sysconfig; "
                           "print(sysconfig.get_paths()['purelib'])"], check=True,
                          capture_output=True, text=True).stdout.strip()
    (Path(site) / "test_dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    return venv / "bin"


@pytest.fixture
def elsewhere(tmp_path: Path) -> Path:
    """A working directory outside the checkout."""
    assert not tmp_path.resolve().is_relative_to(ROOT)
    return tmp_path


def run(bin_dir: Path, cwd: Path, *argv: str, timeout: float = 300) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "EVOFLEET_ENDPOINT")}
    env["EVOFLEET_CACHE_DIR"] = str(cwd / "cache")
    return subprocess.run([str(bin_dir / argv[0]), *argv[1:]], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=timeout)


def test_every_module_and_world_comes_from_the_wheel(installed: Path, elsewhere: Path) -> None:
    done = run(installed, elsewhere, "python", "-c",
               "import evofleet, robot_agents, json; from robot_agents import find_world; "
               "print(json.dumps([evofleet.__file__, str(find_world('C'))]))")
    assert done.returncode == 0, done.stderr
    for path in json.loads(done.stdout):
        assert Path(path).is_relative_to(installed.parent), path


def test_up_runs_environment_c_outside_the_checkout(installed: Path, elsewhere: Path) -> None:
    done = run(installed, elsewhere, "evofleet", "up", "--env", "C", "--workers", "1",
               "--seed", "3", "--max-evaluations", "400", "--listen", "auto", "--json",
               "--quiet", "--no-plot")
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout.strip().splitlines()[-1])
    assert summary["env"] == "C" and summary["evaluations"] >= 1
    assert (elsewhere / summary["run_dir"] / "summary.json").exists()


def test_up_refuses_an_unknown_environment_before_starting_anything(
        installed: Path, elsewhere: Path) -> None:
    done = run(installed, elsewhere, "evofleet", "up", "--env", "Z", "--listen", "auto",
               timeout=60)
    assert done.returncode == 2
    assert "Z: no such environment (shipped: A, B, C, D, E" in done.stderr
    assert "evaluations" not in done.stdout + done.stderr  # no worker was started
    assert not (elsewhere / "runs").exists()


def test_emulate_serves_world_a_outside_the_checkout(installed: Path, elsewhere: Path) -> None:
    process = subprocess.Popen([str(installed / "evofleet"), "emulate", "ssc32", "--world", "A"],
                               cwd=elsewhere, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True)
    try:
        assert process.stdout is not None
        printed = [process.stdout.readline().strip() for _ in range(4)]
    finally:
        os.kill(process.pid, signal.SIGTERM)
        process.wait(20)
    assert printed[0].startswith("serial /dev/pts/"), printed
    assert printed[1].startswith("camera http://127.0.0.1:") and printed[3] == "ready"
    assert process.returncode == 0
