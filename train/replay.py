"""Record the suite's probe feeds once, replay them into estimators many times: how a model is tuned.

```
python -m train.replay record --role tune --episodes 2 --dir FEEDS       # SUMO: every scenario x LMP once
python -m train.replay score --dir FEEDS --model paper platoon [--only NAME ...]   # no SUMO: seconds
```

``record`` runs each scenario of :mod:`train.suite` (its own controller and seeds) at each LMP and keeps, per
episode, every call the environment makes to each unit's estimator (probe events, positions, the signal, the
clock) and the true count of every unit after every second, in one pickle per scenario and LMP. ``score``
feeds the calls into fresh estimators of each model and scores them as :func:`train.accuracy.measure` does
(every second after the warm-up, the approach level; RRMSE, bias, the share of seconds in the 95 % band).
Replayed, a model sees exactly what it would see in the simulation: the suite's controllers ignore the
estimates. Only the tuning scenarios are to be recorded for tuning (the report role is held out).
"""

from __future__ import annotations

import argparse
import pickle
import sys
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from train.accuracy import Errors, TeeFactory

LMPS = (0.1, 0.3, 0.6, 0.9)


class Recorder:
    """An estimator part that keeps every call it is fed (a :class:`train.accuracy.Tee` part)."""

    def __init__(self, start_time: float, unit_index: int) -> None:
        self.start_time = start_time
        self.unit = unit_index
        self.calls: list[tuple[Any, ...]] = []

    def probe_entered(self, t: float) -> None:
        self.calls.append(("probe_entered", t))

    def probe_exited(self, t: float, entry_time: float, middle_time: float | None = None) -> None:
        self.calls.append(("probe_exited", t, entry_time, middle_time))

    def probe_left(self, t: float) -> None:
        self.calls.append(("probe_left", t))

    def loop_passed(self, t: float, vehicles: int, probes: int) -> None:
        self.calls.append(("loop_passed", t, vehicles, probes))

    def probe_positions(self, t: float, reports: list[tuple[int, float, float, int]]) -> None:
        self.calls.append(("probe_positions", t, [tuple(r) for r in reports]))

    def probe_position(self, t: float, probe: int, distance_m: float, speed_mps: float, lane: int = 0) -> None:
        self.calls.append(("probe_positions", t, [(probe, distance_m, speed_mps, lane)]))

    def signal_changed(self, t: float, green: bool) -> None:
        self.calls.append(("signal_changed", t, green))

    def advance(self, now: float) -> None:
        self.calls.append(("advance", now))

    def estimate(self, now: float | None = None) -> float:
        return 0.0

    def variance(self, now: float | None = None) -> float:
        return 0.0


class RecordingFactory(TeeFactory):
    """The paper's filter (what the env reads) and a :class:`Recorder` per unit."""

    def __init__(self, config: Any, filters: Sequence[Any]) -> None:
        super().__init__(config, filters)
        self.units: list[Any] = []

    def __call__(self, start_time: float, unit: Any) -> Any:
        tee = super().__call__(start_time, unit)
        self.units.append(self.stretch_of(unit))
        tee.parts.append(Recorder(start_time, len(self.units) - 1))
        tee._positions.append(tee.parts[-1])
        tee._signal.append(tee.parts[-1])
        return tee


def record(role: str, episodes: int, directory: Path, lmps: Sequence[float], names: Sequence[str] | None,
           warmup_s: float, seed: int | None = None) -> None:
    """Record every scenario of ``role`` (or ``names``) x LMP, ``episodes`` episodes from the scenario's own first
    seed, or from ``seed`` (a tuning seed, below 10000, to look at a report scenario's map without its held-out
    seeds)."""
    from train.rollouts import make_signals, run_episode
    from train.suite import scenarios

    from train.suite import REPORT_SEED

    if seed is not None and REPORT_SEED <= seed + episodes - 1 and seed < 2 * REPORT_SEED:
        raise SystemExit(f"--seed {seed}: the held-out seeds ({REPORT_SEED} to {2 * REPORT_SEED - 1}) are not for tuning")
    directory.mkdir(parents=True, exist_ok=True)
    for sc in scenarios(role):
        if names and sc.name not in names:
            continue
        for lmp in lmps:
            base = sc.env_config(None, lmp=lmp, observation="estimated")
            at = base.at_lmp(lmp)
            filters = [replace(at.filter_config, model=m) for m in ("paper", "platoon")]
            factory = RecordingFactory(at, filters)
            controller = sc.make_controller()
            env = make_signals(controller, replace(at, estimator=factory))
            lane = at.granularity == "lane"
            first = sc.seed if seed is None else seed
            out: dict[str, Any] = {"scenario": sc.name, "role": sc.role, "lmp": lmp, "filters": factory.filters,
                                   "warmup_s": warmup_s, "episodes": []}
            try:
                for i in range(episodes):
                    factory.units = []
                    truth: list[tuple[float, list[float]]] = []
                    state: dict[str, Any] = {}

                    def hook(u: Any, t: float) -> None:
                        junction = u.junction
                        if "sums" not in state:
                            n = len(junction.feed.estimators)
                            state["sums"] = np.array([junction.counts.approach_sums(np.eye(n)[k])
                                                      for k in range(n)]).T if lane else np.eye(n)
                            state["recorders"] = [e.parts[-1] for e in junction.feed.estimators]
                        counts = junction.counts.lane_counts if lane else junction.counts.counts
                        truth.append((t, [float(c) for c in counts]))

                    env.unwrapped.every_step = hook
                    run_episode(env, dict.fromkeys(env.possible_agents, controller), first + i)
                    recs = state["recorders"]
                    out["episodes"].append({
                        "seed": first + i, "begin": float(at.begin_time),
                        "units": [{"start": r.start_time, "stretch": factory.units[r.unit], "calls": r.calls}
                                  for r in recs],
                        "sums": state["sums"], "truth": truth})
            finally:
                env.close()
            path = directory / f"{sc.role}-{sc.name}-{lmp:g}-{first}.pkl"
            with open(path, "wb") as f:
                pickle.dump(out, f)
            print(f"recorded {path}", flush=True)


def replay_episode(ep: dict[str, Any], make: Any, warmup_s: float) -> Errors:
    """One recorded episode fed into ``make(start, stretch)`` estimators; the approach-level errors."""
    ests = [make(u["start"], u["stretch"]) for u in ep["units"]]
    streams = [iter(u["calls"]) for u in ep["units"]]
    pending: list[tuple[Any, ...] | None] = [None] * len(ests)
    errors = Errors()
    start = ep["begin"] + warmup_s
    sums = ep["sums"]
    for t, truth in ep["truth"]:
        for k, est in enumerate(ests):
            while True:
                call = pending[k] if pending[k] is not None else next(streams[k], None)
                pending[k] = None
                if call is None:
                    break
                if call[1] > t + 1e-9:
                    pending[k] = call
                    break
                name = call[0]
                if name == "probe_positions":
                    many = getattr(est, "probe_positions", None)
                    if getattr(est, "uses_probe_position", True) and callable(getattr(est, "probe_position", None)):
                        if many is not None:
                            many(call[1], call[2])
                        else:
                            for r in call[2]:
                                est.probe_position(call[1], *r)
                elif name == "signal_changed":
                    if getattr(est, "uses_signal_changed", True) and callable(getattr(est, "signal_changed", None)):
                        est.signal_changed(*call[1:])
                else:
                    getattr(est, name)(*call[1:])
        if t <= start:
            continue
        e = np.array([max(x.estimate(), 0.0) for x in ests])
        v = np.array([float(x.variance()) for x in ests])
        tr = np.asarray(truth)
        errors.add(sums @ e, sums @ tr, sums @ v)
    return errors


def score(directory: Path, models: Sequence[str], names: Sequence[str] | None, lmps: Sequence[float] | None) -> list:
    from estimation.streaming import make_estimator

    rows = []
    for path in sorted(directory.glob("*.pkl")):
        with open(path, "rb") as f:
            rec = pickle.load(f)
        if names and rec["scenario"] not in names:
            continue
        if lmps and rec["lmp"] not in lmps:
            continue
        base = rec["filters"][0]
        line = [f"{rec['scenario']:20s} {rec['lmp']:.1f}"]
        for m in models:
            total = Errors()
            for ep in rec["episodes"]:
                total.merge(replay_episode(ep, lambda s, st: make_estimator(replace(base, model=m), s, st),
                                           rec["warmup_s"]))
            fig = total.figures()
            rows.append({"scenario": rec["scenario"], "lmp": rec["lmp"], "model": m, **fig})
            line.append(f"{m} {fig['rrmse_pct']:5.1f} ({fig['calibration_pct']:4.1f}) b{fig['bias_veh']:+.2f}")
        print(" | ".join(line), flush=True)
    return rows


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m train.replay")
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("record")
    r.add_argument("--role", default="tune")
    r.add_argument("--episodes", type=int, default=2)
    r.add_argument("--dir", required=True)
    r.add_argument("--lmp", type=float, nargs="+", default=list(LMPS))
    r.add_argument("--only", nargs="+")
    r.add_argument("--warmup", type=float, default=300.0)
    r.add_argument("--seed", type=int, help="the first seed (default: the scenario's own)")
    s = sub.add_parser("score")
    s.add_argument("--dir", required=True)
    s.add_argument("--model", nargs="+", default=["paper", "platoon"])
    s.add_argument("--only", nargs="+")
    s.add_argument("--lmp", type=float, nargs="+")
    s.add_argument("--set", nargs="+", default=[], metavar="MODULE.NAME=VALUE",
                   help="set a module constant before scoring (e.g. estimation.trajectory.streaming.VAR_SCALE=1.0)")
    args = p.parse_args(argv)
    if args.cmd == "record":
        record(args.role, args.episodes, Path(args.dir), args.lmp, args.only, args.warmup, args.seed)
    else:
        import importlib

        for item in args.set:
            name, value = item.split("=", 1)
            module, attr = name.rsplit(".", 1)
            setattr(importlib.import_module(module), attr, eval(value, {}))  # a number, a tuple, True/False
        rows = score(Path(args.dir), args.model, args.only, args.lmp)
        for m in args.model:
            cal = [r["calibration_pct"] for r in rows if r["model"] == m]
            inside = sum(90.0 <= c <= 97.0 for c in cal)
            print(f"{m}: band 90-97 % on {inside} of {len(cal)} (min {min(cal):.1f}, median "
                  f"{float(np.median(cal)):.1f}, max {max(cal):.1f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
