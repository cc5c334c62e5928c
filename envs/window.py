"""The window of ``render_mode="human"``: the env's frames (:mod:`envs.render`) shown with pygame, as highway-env's
viewer shows its own. Importing this module imports nothing of pygame, opens nothing and reads no environment
variable; the display is opened at the first frame.
"""

from __future__ import annotations

import os
import sys
from typing import Any

import numpy as np

NO_DISPLAY = "run it on a desktop, under Xvfb (xvfb-run -a python ...), or with SDL_VIDEODRIVER=dummy to draw unseen"


class Window:
    """The window of ``render_mode="human"``: each frame shown as it comes, paced to ``fps`` frames a second.

    pygame's display opens at the first frame (``SDL_VIDEODRIVER=dummy`` runs it without a screen, as in the
    tests); closing the window stops the showing, not the episode.

    :param title: the window's caption.
    :param fps: frames per second of wall time (``0``: as fast as they come; ``None``: the env's ``render_fps``).
    :param metadata: the env's metadata (its ``render_fps``, 4).
    """

    def __init__(self, title: str, fps: float | None = None, metadata: dict[str, Any] | None = None) -> None:
        self.title = title
        self.fps = float(fps if fps is not None else (metadata or {}).get("render_fps", 4))
        self.screen: Any = None
        self.closed = False
        self._clock: Any = None
        self._pygame: Any = None

    @staticmethod
    def check() -> None:
        """Whether a window can open here, from the environment alone (nothing is opened).

        :raises RuntimeError: on Linux, no display (neither ``DISPLAY`` nor ``WAYLAND_DISPLAY``) and no SDL video
            driver asked for (``SDL_VIDEODRIVER``).
        """
        if sys.platform.startswith("linux") and not os.environ.get("SDL_VIDEODRIVER") and not (
                os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
            raise RuntimeError(f"render_mode='human' needs a display, and neither DISPLAY nor WAYLAND_DISPLAY is set; "
                               f"{NO_DISPLAY}")

    def show(self, frame: np.ndarray) -> None:
        """Show ``frame`` (HxWx3 uint8) and handle the window's events.

        :param frame: the picture.
        :raises RuntimeError: no display (the message says how to run without one).
        """
        if self.closed:
            return
        if self.screen is None:
            os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
            self.check()
            requested = os.environ.get("SDL_VIDEODRIVER")
            import pygame

            self._pygame = pygame
            try:
                pygame.display.init()
                if pygame.display.get_driver() == "offscreen" and requested not in ("offscreen", "dummy"):
                    raise pygame.error("SDL found no display and fell back to its offscreen driver")
                self.screen = pygame.display.set_mode((frame.shape[1], frame.shape[0]))
            except pygame.error as exc:
                pygame.display.quit()
                raise RuntimeError(f"render_mode='human' needs a display ({exc}); {NO_DISPLAY}") from None
            pygame.display.set_caption(self.title)
            self._clock = pygame.time.Clock()
        pygame = self._pygame
        for event in pygame.event.get():
            if event.type == pygame.QUIT:
                self.close()
                return
        if self.screen.get_size() != (frame.shape[1], frame.shape[0]):
            self.screen = pygame.display.set_mode((frame.shape[1], frame.shape[0]))
        pygame.surfarray.blit_array(self.screen, np.transpose(frame, (1, 0, 2)))
        pygame.display.flip()
        if self.fps > 0:
            self._clock.tick(self.fps)

    def screenshot(self, path: str) -> None:
        """Save what the window shows now as a PNG.

        :param path: the file.
        :raises RuntimeError: no frame shown yet.
        """
        if self.screen is None:
            raise RuntimeError("the window has shown no frame yet")
        self._pygame.image.save(self.screen, path)

    def close(self) -> None:
        """Close the window (idempotent)."""
        if self.screen is not None and self._pygame is not None:
            self._pygame.display.quit()
        self.screen = None
        self.closed = True

