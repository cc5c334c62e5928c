"""The paper's published tables (../shared/paper/tables.json), located without reading the environment."""

from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path

_CANDIDATES = (
    Path(__file__).resolve().parent / "data" / "tables.json",
    Path(__file__).resolve().parents[2] / "shared" / "paper" / "tables.json",
)


@lru_cache(maxsize=1)
def paper_tables() -> dict:
    """The paper's tables as numbers (a copy ships in estimation/data/)."""
    for path in _CANDIDATES:
        if path.is_file():
            return json.loads(path.read_text())
    raise FileNotFoundError("tables.json not found in estimation/data/ or ../shared/paper/")
