"""A sweep's results on disk: one folder per cell, keyed by the cell's full configuration.

```
OUT/cells/<key>/cell.json      the cell's configuration (Cell.to_json)
                started.json   the worker that runs it (pid, host), written when it starts (same machine only)
                model.zip ...  a training cell's policy (with config.json: python -m train.evaluate --controller ppo:DIR)
                result.json    written last: the figures; its presence is what "done" means
OUT/summary.csv, summary.json, summary.md
```

Every file is written atomically (:mod:`estimation.files`), ``result.json`` after the others, so a killed
sweep leaves finished cells whole and unfinished ones without a result (they run again).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from estimation.files import atomic_path, write_json
from train.sweeps.cells import Cell, CellOutput

RESULT = "result.json"


class Store:
    """The cells' folders under ``root/cells``.

    :param root: the sweep's output folder (``--out``).
    """

    def __init__(self, root: str | Path, library: str | Path | None = None) -> None:
        self.root = Path(root).resolve()
        self.cells = self.root / "cells"
        self.library = Library(library) if library is not None else None

    def trained(self, cell: Cell) -> dict[str, bytes] | None:
        """A ``train`` cell's policy from the policy library, if the library has its training run."""
        if cell.kind != "train" or self.library is None or cell.training is None:
            return None
        return self.library.files(cell.training)

    def folder(self, cell: Cell) -> Path:
        """The cell's folder."""
        return self.cells / cell.key

    def done(self, cell: Cell) -> bool:
        """Whether the cell has a stored result."""
        return (self.folder(cell) / RESULT).is_file()

    def result(self, cell: Cell) -> dict[str, Any]:
        """The cell's stored ``result.json``."""
        return json.loads((self.folder(cell) / RESULT).read_text())

    def files(self, cell: Cell) -> dict[str, bytes]:
        """The files a finished cell keeps besides its result (a training cell's policy)."""
        from train.sweeps.cells import MODEL_FILES

        folder = self.folder(cell)
        return {n: (folder / n).read_bytes() for n in MODEL_FILES if (folder / n).is_file()}

    def save(self, cell: Cell, out: CellOutput, attempts: int | None = None) -> dict[str, Any]:
        """Store a finished cell: its configuration, its files, then ``result.json``; returns the result.

        :param cell: the cell.
        :param out: what it handed back.
        :param attempts: how many times it was started (a retried cell's worker died), if known.
        """
        folder = self.folder(cell)
        folder.mkdir(parents=True, exist_ok=True)
        write_json(folder / "cell.json", cell.to_json())
        for name, data in out.files.items():
            with atomic_path(folder / name) as tmp:
                tmp.write_bytes(data)
        result = {"key": cell.key, "label": cell.label, "figures": out.figures, "training": out.training,
                  "wall_s": out.wall_s, "host": out.host, "attempts": attempts}
        write_json(folder / RESULT, result)
        return result

    def starts(self, cell: Cell) -> int:
        """How many workers started the cell in this store (``started.json`` keeps the count)."""
        path = self.folder(cell) / "started.json"
        try:
            return int(json.loads(path.read_text()).get("starts", 0))
        except (OSError, ValueError, AttributeError):
            return 0


def mark_started(root: str | Path, key: str) -> None:
    """In a worker: write ``cells/<key>/started.json`` (its pid and host, the starts so far) if the store is
    reachable from here (the same machine, or a shared folder); on another machine, nothing.

    :param root: the store's folder as the driver sees it.
    :param key: the cell's key.
    """
    import os
    import socket

    folder = Path(root) / "cells" / key
    if not Path(root).is_dir():
        return
    path = folder / "started.json"
    try:
        starts = int(json.loads(path.read_text()).get("starts", 0))
    except (OSError, ValueError, AttributeError):
        starts = 0
    write_json(path, {"pid": os.getpid(), "host": socket.gethostname(), "starts": starts + 1})


class Library:
    """A folder of trained policies, one folder each (``results/models/<name>/``: ``model.zip``,
    ``vecnormalize.pkl``, ``config.json``, ``summary.json``), found by their training run's key
    (:func:`train.sweeps.cells.training_key` of the ``config.json``'s configuration), whatever their names.

    :param root: the folder (it need not exist).
    """

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        self._index: dict[str, Path] | None = None

    def index(self) -> dict[str, Path]:
        """Training key -> policy folder, for every folder whose ``config.json`` reads back with this code's
        training version."""
        if self._index is None:
            from train.config import TRAINING_VERSION, saved_config
            from train.sweeps.cells import training_key

            self._index = {}
            for cfg in sorted(self.root.glob("*/config.json")) if self.root.is_dir() else []:
                try:
                    data = json.loads(cfg.read_text())
                    if data.get("training_version") != TRAINING_VERSION or not (cfg.parent / "model.zip").is_file():
                        continue
                    self._index.setdefault(training_key(saved_config(data)), cfg.parent)
                except (OSError, ValueError, KeyError, TypeError):
                    continue
        return self._index

    def files(self, training: Any) -> dict[str, bytes] | None:
        """The policy files of that training run, or ``None``."""
        from train.sweeps.cells import MODEL_FILES, training_key

        folder = self.index().get(training_key(training))
        if folder is None:
            return None
        return {n: (folder / n).read_bytes() for n in MODEL_FILES if (folder / n).is_file()}

    def export(self, cell: Cell, store: Store) -> Path:
        """Copy a finished ``train`` cell's policy from ``store`` into the library, as
        :func:`train.sweeps.cells.policy_name` names it; returns its folder."""
        from train.sweeps.cells import policy_name

        folder = self.root / policy_name(cell)
        folder.mkdir(parents=True, exist_ok=True)
        for name, data in store.files(cell).items():
            with atomic_path(folder / name) as tmp:
                tmp.write_bytes(data)
        self._index = None
        return folder
