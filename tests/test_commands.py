"""Every command that builds the environment refuses bad scenario options in one line, exit 2, before SUMO or a
worker process starts."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

ENV_COMMANDS = {
    "train.evaluate": ["--controller", "max-pressure", "--episodes", "1"],
    "train.ppo": ["--timesteps", "10", "--eval-episodes", "0"],
    "train.dqn": ["--timesteps", "10", "--eval-episodes", "0"],
    "train.accuracy": ["--episodes", "1"],
    "train.trace": ["--controller", "max-pressure"],
}


def run(module: str, *args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", module, *args], capture_output=True, text=True, cwd=cwd,
                          env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"}, timeout=300)


@pytest.mark.slow
@pytest.mark.parametrize("module", sorted(ENV_COMMANDS))
def test_an_unknown_signal_is_one_line_and_exit_2_on_every_command_that_builds_the_env(module, tmp_path):
    proc = run(module, *ENV_COMMANDS[module], "--tls-id", "nowhere", cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr[-2000:]
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "nowhere" in lines[0] and "Traceback" not in proc.stderr, proc.stderr[-2000:]
    assert not any(tmp_path.iterdir())  # nothing written (no run folder)
