"""Search PPO's hyperparameters with Ray Tune and ASHA on one scenario; write the best as a sweep's ``[ppo]``
table (docs/sweeps.md).

```
python -m train.tune SPEC.toml [--out DIR] [--address ADDR] [--workers N] [--json]
```

(also the ``probecount-tune`` entry point). SPEC holds a ``[tune]`` table (the search), ``[scenario]`` and
``[ppo]`` (the base run); trials are validated on tuning seeds (20000 and up), never on the held-out
evaluation seeds. Writes ``OUT/best.toml`` (the fragment), ``OUT/best.json`` and Tune's folder ``OUT/tune``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from estimation.cli import Parser, positive_int, run_command
from estimation.files import json_safe, write_json, write_text


def build_parser() -> argparse.ArgumentParser:
    p = Parser(prog="python -m train.tune", description=__doc__.split("\n\n")[0])
    p.add_argument("spec", help="the search's TOML spec ([tune], [scenario], [ppo])")
    p.add_argument("--out", default=None, help="output folder (default runs/tune/<spec name>)")
    p.add_argument("--address", help="a Ray cluster: auto, HOST:PORT or ray://HOST:10001 (default: Ray embedded here)")
    p.add_argument("--workers", type=positive_int("--workers"), help="embedded Ray's CPUs (default: all)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    return p


def _main(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    from train.sweeps.runner import Engine
    from train.sweeps.tuning import fragment, load, run

    spec = load(args.spec)
    Engine(address=args.address, workers=args.workers)  # the options' checks
    out = Path(args.out) if args.out else Path("runs") / "tune" / Path(args.spec).stem
    command = "python -m train.tune" + "".join(f" {a}" for a in (sys.argv[1:] if argv is None else argv))
    with contextlib.redirect_stdout(sys.stderr):  # Tune's and Ray's messages: stdout holds the result only
        found = run(spec, out, args.address, args.workers)
    write_text(out / "best.toml", fragment(spec, found, command))
    write_json(out / "best.json", found)
    if args.json:
        print(json.dumps(json_safe(found)))
    else:
        print(f"best of {len(found['trials'])} trials written to {out / 'best.toml'}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m train.tune``; returns the exit status."""
    return run_command(_main, argv)


if __name__ == "__main__":
    sys.exit(main())
