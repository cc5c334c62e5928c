"""Checkpoints of a training run, and Ctrl-C handling during training."""

from __future__ import annotations

import json
import signal
from pathlib import Path
from typing import Any

from estimation.files import atomic_path, write_text


class Checkpoints:
    """Checkpoints of a run in ``DIR/checkpoints``: ``ckpt_<steps>.zip`` (+ ``vecnormalize_<steps>.pkl``),
    the last as ``latest.zip`` and ``latest.json``; an off-policy model's (DQN's) replay buffer too, for the
    last checkpoint only (``replay_buffer_<steps>.pkl``, the one before deleted once ``latest.json`` names the
    new one). Files are written atomically, so a run killed while saving leaves the previous checkpoint intact.

    :param folder: the run folder.
    """

    def __init__(self, folder: Path) -> None:
        self.folder = Path(folder) / "checkpoints"

    def save(self, model: Any, venv: Any) -> Path:
        """Save the model (and the reward normaliser's statistics) at its current step count.

        :param model: the PPO or DQN model.
        :param venv: the training VecEnv (a VecNormalize is saved with the model).
        """
        from stable_baselines3.common.vec_env import VecNormalize

        steps = int(model.num_timesteps)
        path = self.folder / f"ckpt_{steps}.zip"
        with atomic_path(path) as tmp:
            model.save(str(tmp))
        norm = None
        if isinstance(venv, VecNormalize):
            norm = self.folder / f"vecnormalize_{steps}.pkl"
            with atomic_path(norm) as tmp:
                venv.save(str(tmp))
        with atomic_path(self.folder / "latest.zip") as tmp:
            model.save(str(tmp))
        buffer = None
        if getattr(model, "replay_buffer", None) is not None:
            buffer = self.folder / f"replay_buffer_{steps}.pkl"
            with atomic_path(buffer) as tmp:
                model.save_replay_buffer(tmp)
        before = self.latest()
        info = {"steps": steps, "model": path.name, "vecnormalize": norm.name if norm else None,
                "replay_buffer": buffer.name if buffer else None}
        write_text(self.folder / "latest.json", json.dumps(info))
        old = before.get("replay_buffer") if before else None
        if old and Path(old).name != (buffer.name if buffer else None):
            Path(old).unlink(missing_ok=True)
        return path

    def latest(self) -> dict[str, Any] | None:
        """``{"steps", "model", "vecnormalize", "replay_buffer"}`` of the last checkpoint (paths absolute; the
        last two ``None`` when there are none), or ``None``."""
        meta = self.folder / "latest.json"
        if not meta.is_file():
            return None
        info = json.loads(meta.read_text())
        info["model"] = str(self.folder / info["model"])
        for name in ("vecnormalize", "replay_buffer"):
            info[name] = str(self.folder / info[name]) if info.get(name) else None
        return info


class StopRequest:
    """Ctrl-C during training: the first SIGINT asks training to stop at the next step (so
    that no pipe to a worker is left half-read), a second one stops at once."""

    def __init__(self) -> None:
        self.requested = False
        self._previous: Any = None

    def _handle(self, signum: int, frame: Any) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True

    def __enter__(self) -> StopRequest:
        import threading

        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._handle)
        return self

    def __exit__(self, *exc: Any) -> None:
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)
            self._previous = None


def checkpoint_callback(checkpoints: Checkpoints, every: int, venv: Any, stop: StopRequest) -> Any:
    """An SB3 callback that saves a checkpoint each time ``every`` more steps have been taken and ends
    training on a stop request."""
    from stable_baselines3.common.callbacks import BaseCallback

    class PeriodicCheckpoint(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.next_at = 0

        def _on_training_start(self) -> None:
            self.next_at = (self.model.num_timesteps // every + 1) * every

        def _on_step(self) -> bool:
            if self.model.num_timesteps >= self.next_at:
                checkpoints.save(self.model, venv)
                self.next_at = (self.model.num_timesteps // every + 1) * every
            return not stop.requested

    return PeriodicCheckpoint()
