"""DQN (stable-baselines3) on ProbeCountIntersection-v0: ``python -m train.ppo`` with ``--algorithm dqn``.

```
python -m train.dqn [--observation estimated|true|probe] [--timesteps N] [--seed K] [--n-envs E] [--out DIR]
       [DQN options: --buffer-size --learning-starts --exploration-fraction --exploration-final-eps
       --target-update-interval --train-freq --gradient-steps --batch-size --learning-rate --gamma --net-arch]
       [scenario options]
python -m train.dqn --resume DIR [--timesteps N]
```

(also the ``probecount-dqn`` entry point). Everything else, the run folder included, is
:mod:`train.ppo`'s; ``python -m train.evaluate --controller dqn:DIR`` evaluates the run.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

from train.ppo import main_with


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m train.dqn``; returns the exit status."""
    return main_with(argv, "python -m train.dqn", "dqn")


if __name__ == "__main__":
    sys.exit(main())
