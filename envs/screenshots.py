"""The screenshots of docs/env.md: the ``render_mode="human"`` window and sumo-gui, on a virtual X display (Xvfb).

```
python -m envs.screenshots [--out docs/figures] [--seed 10000] [--steps 90] [--lmp 0.3]
```

One episode per picture, the same traffic in each: the default intersection under SUMO's actuated program (the
env's ``signal_control="sumo", sumo_program="actuated"``), reset with ``--seed``, ``--steps`` decisions in. It
writes ``OUT/env_frame.png`` (the ``rgb_array`` frame), ``OUT/env_window.png`` (the human window, a real X11
window on the virtual display, saved from its screen surface) and ``OUT/env_sumo_gui.png`` (sumo-gui's view of
the junction, its probes coloured as in the frames, by TraCI's ``gui.screenshot``). It starts its own Xvfb
(Debian's ``xvfb`` package) and stops it at the end, whatever ``DISPLAY`` says. Needs the ``render`` extra.
"""

from __future__ import annotations

import contextlib
import os
import select
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from estimation.checks import InputError
from estimation.cli import Parser, lmp_arg, number_arg, positive_int, run_command

SCREEN = (1280, 1024)
GUI_VIEW = "View #0"
GUI_ZOOM = 420.0  # sumo-gui's zoom (%) that shows about the frames' 200 m around the junction
ACTUATED = {"signal_control": "sumo", "sumo_program": "actuated"}


@contextlib.contextmanager
def virtual_display(size: tuple[int, int] = SCREEN, timeout_s: float = 20.0) -> Iterator[str]:
    """A virtual X display (Xvfb on the first free display number) for the ``with`` block: ``DISPLAY`` points at it
    inside the block and is restored after, when Xvfb is stopped.

    :param size: the screen's width and height (pixels).
    :param timeout_s: how long Xvfb may take to start.
    :raises InputError: Xvfb is not installed, or did not start.
    """
    binary = shutil.which("Xvfb")
    if binary is None:
        raise InputError("Xvfb not found: install it (Debian: apt-get install -y xvfb)")
    r, w = os.pipe()
    proc = subprocess.Popen([binary, "-displayfd", str(w), "-screen", "0", f"{size[0]}x{size[1]}x24", "-nolisten",
                             "tcp"], pass_fds=(w,), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    os.close(w)
    number = b""
    deadline = time.monotonic() + timeout_s
    try:
        while not number.endswith(b"\n"):
            ready, _, _ = select.select([r], [], [], max(0.0, deadline - time.monotonic()))
            chunk = os.read(r, 16) if ready else b""
            if not chunk:
                raise InputError(f"Xvfb did not start within {timeout_s:g} s")
            number += chunk
    except BaseException:
        proc.kill()
        proc.wait()
        raise
    finally:
        os.close(r)
    display = f":{number.decode().strip()}"
    old = os.environ.get("DISPLAY")
    os.environ["DISPLAY"] = display
    try:
        yield display
    finally:
        if old is None:
            os.environ.pop("DISPLAY", None)
        else:
            os.environ["DISPLAY"] = old
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _episode(seed: int, steps: int, **kwargs: Any) -> Any:
    """The default intersection under SUMO's actuated program, ``steps`` decisions after its reset."""
    from envs.intersection import ProbeCountIntersectionEnv

    env = ProbeCountIntersectionEnv(**{**ACTUATED, **kwargs})
    try:
        env.reset(seed=seed)
        for _ in range(steps):
            env.step(0)
    except BaseException:
        env.close()
        raise
    return env


def frame(out: Path, seed: int, steps: int, lmp: float) -> Path:
    """``OUT/env_frame.png``: the ``rgb_array`` frame."""
    import pygame

    env = _episode(seed, steps, render_mode="rgb_array", lmp=lmp)
    try:
        picture = env.render()
    finally:
        env.close()
    path = out / "env_frame.png"
    pygame.image.save(pygame.surfarray.make_surface(picture.swapaxes(0, 1)), str(path))
    return path


def window(out: Path, seed: int, steps: int, lmp: float) -> Path:
    """``OUT/env_window.png``: the ``render_mode="human"`` window's screen (on the display of ``DISPLAY``)."""
    env = _episode(seed, steps, render_mode="human", render_fps=0, lmp=lmp)
    path = out / "env_window.png"
    try:
        env.window.screenshot(str(path))
    finally:
        env.close()
    return path


def sumo_gui(out: Path, seed: int, steps: int, lmp: float) -> Path:
    """``OUT/env_sumo_gui.png``: sumo-gui's view of the junction (on the display of ``DISPLAY``)."""
    env = _episode(seed, steps, sumo_gui=True, lmp=lmp)
    path = out / "env_sumo_gui.png"
    try:
        api = env.sumo_api
        x, y = _center(env)
        api.gui.setSchema(GUI_VIEW, "real world")
        api.gui.setOffset(GUI_VIEW, x, y)
        api.gui.setZoom(GUI_VIEW, GUI_ZOOM)
        api.gui.screenshot(GUI_VIEW, str(path))
        env.step(0)  # sumo-gui takes a screenshot at the end of the next simulation step
    finally:
        env.close()
    return path


def _center(env: Any) -> tuple[float, float]:
    """The signal's junction position (SUMO coordinates)."""
    return env.sumo_api.junction.getPosition(env.junction.tls_id)


def build_parser() -> Parser:
    p = Parser(prog="python -m envs.screenshots", description=__doc__.split("\n\n")[0])
    p.add_argument("--out", default=str(Path("docs") / "figures"), help="folder of the pictures (default docs/figures)")
    p.add_argument("--seed", type=number_arg("--seed", 0, 2**32 - 1, integer=True), default=10000,
                   help="the episode's reset seed (default 10000)")
    p.add_argument("--steps", type=positive_int("--steps"), default=90, help="decisions before the pictures (default 90)")
    p.add_argument("--lmp", type=lmp_arg("--lmp"), default=0.3, help="the probes' share (default 0.3)")
    return p


def _main(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise InputError(f"--out: {out} exists and is not a folder")
    if shutil.which("Xvfb") is None:
        raise InputError("Xvfb not found: install it (Debian: apt-get install -y xvfb)")
    out.mkdir(parents=True, exist_ok=True)
    written = [frame(out, args.seed, args.steps, args.lmp)]
    with virtual_display():
        written += [window(out, args.seed, args.steps, args.lmp), sumo_gui(out, args.seed, args.steps, args.lmp)]
    for path in written:
        print(path)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m envs.screenshots``; returns the exit status."""
    return run_command(_main, argv if argv is not None else sys.argv[1:])


if __name__ == "__main__":
    sys.exit(main())
