"""Worker process: ``python -m estimation.sim.worker SCENARIO_JSON CACHE_DIR`` runs one simulation.

Started by :func:`estimation.sim.run.simulate_many`, one process per simulation (libsumo
runs one simulation per process). Writes the trips CSV and metadata JSON into the cache.
"""

from __future__ import annotations

import json
import sys


def main(argv: list[str]) -> int:
    """Run the scenario given as JSON; print the CSV path. Errors: one line on stderr, exit 1."""
    from estimation.checks import InputError
    from estimation.sim.run import Scenario, simulate_to_csv

    if len(argv) != 2:
        print("usage: python -m estimation.sim.worker SCENARIO_JSON CACHE_DIR", file=sys.stderr)
        return 2
    try:
        scenario = Scenario.from_dict(json.loads(argv[0]))
        print(simulate_to_csv(scenario, argv[1]))
    except (InputError, RuntimeError, ValueError, TypeError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
