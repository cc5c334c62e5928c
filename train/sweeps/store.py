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

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root).resolve()
        self.cells = self.root / "cells"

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
