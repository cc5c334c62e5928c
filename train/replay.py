"""Record the suite's probe feeds once, replay them into estimators many times: how a model is tuned.

```
python -m train.replay record --role tune --episodes 2 --dir FEEDS [--quick]   # SUMO: every scenario x LMP once
python -m train.replay score --dir FEEDS --model paper platoon [--only NAME ...] [--set MODULE.NAME=VALUE]
```

``record`` runs each scenario of :mod:`train.suite` (its own controller and seeds) at each LMP and keeps, per
episode, every call the environment makes to each unit's estimator (probe events, positions, the signal, the
clock) and the true count of every unit after every second, in one pickle per scenario and LMP. ``score``
feeds the calls into fresh estimators of each model and scores them as :func:`train.accuracy.measure` does
(every second after the warm-up, the approach level; RRMSE, bias, the share of seconds in the 95 % band).
Replayed, a model sees exactly what it would see in the simulation: the suite's controllers ignore the
estimates. Only the tuning scenarios are to be recorded for tuning: a report scenario is recorded only on a seed
below the held-out ones (``--seed``), never on its own.
"""

from __future__ import annotations

import ast
import importlib
import pickle
import sys
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from estimation.checks import InputError
from estimation.cli import Parser, lmp_arg, number_arg, positive_int, run_command, subparsers
from estimation.models import MODELS
from train.accuracy import QUICK_SECONDS, Errors, TeeFactory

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
           warmup_s: float, seed: int | None = None, quick: bool = False) -> None:
    """Record every scenario of ``role`` (or ``names``) x LMP, ``episodes`` episodes from the scenario's own first
    seed, or from ``seed`` (a tuning seed, below the held-out ones: a report scenario is recorded only so).

    :param quick: :data:`train.accuracy.QUICK_SECONDS`-second episodes (a smoke run, a test).
    :raises InputError: a held-out seed, a report scenario without ``seed``, a name that is no scenario of ``role``.
    """
    from train.rollouts import make_signals, run_episode
    from train.suite import REPORT_SEED, scenarios

    if seed is not None and seed + episodes - 1 >= REPORT_SEED and seed < 2 * REPORT_SEED:
        raise InputError(f"--seed {seed}: the held-out seeds ({REPORT_SEED} to {2 * REPORT_SEED - 1}) are not for "
                         f"tuning")
    if role == "report" and seed is None:
        raise InputError(f"--role report: its scenarios' own seeds are the held-out ones; give --seed below "
                         f"{REPORT_SEED} to record their maps")
    chosen = scenarios(role)
    unknown = [n for n in names or () if n not in {sc.name for sc in chosen}]
    if unknown:
        raise InputError(f"--only: {unknown[0]!r} is not a {role} scenario of the suite: "
                         f"{', '.join(sorted(sc.name for sc in chosen))}")
    directory.mkdir(parents=True, exist_ok=True)
    for sc in chosen:
        if names and sc.name not in names:
            continue
        for lmp in lmps:
            quick_overrides: dict[str, Any] = {}
            if quick:
                quick_overrides["episode_seconds"] = QUICK_SECONDS
                if sc.resco is not None:
                    quick_overrides["scenario_overrides"] = ("episode_seconds",)
            base = sc.env_config(None, lmp=lmp, observation="estimated", **quick_overrides)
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

    paths = sorted(directory.glob("*.pkl"))
    if not paths:
        raise InputError(f"--dir {directory}: no recorded feeds there (python -m train.replay record --dir DIR)")
    rows = []
    for path in paths:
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


def build_parser() -> Parser:
    p = Parser(prog="python -m train.replay", description=__doc__.split("\n\n")[0])
    sub = subparsers(p, dest="cmd", required=True)
    r = sub.add_parser("record", help="run the suite's scenarios once and keep their probe feeds")
    r.add_argument("--role", choices=("tune", "report"), default="tune", help="the suite's role (default tune)")
    r.add_argument("--episodes", type=positive_int("--episodes"), default=2, help="episodes per scenario (default 2)")
    r.add_argument("--dir", required=True, help="where the feeds go (one pickle per scenario and LMP)")
    r.add_argument("--lmp", type=lmp_arg(), nargs="+", default=list(LMPS), help="LMPs (default 0.1 0.3 0.6 0.9)")
    r.add_argument("--only", nargs="+", metavar="NAME", help="only these scenarios")
    r.add_argument("--warmup", type=number_arg("--warmup", 0.0), default=300.0,
                   help="seconds not scored at the start of each episode (default 300)")
    r.add_argument("--seed", type=number_arg("--seed", 0, integer=True),
                   help="the first seed (default: the scenario's own); never a held-out one")
    r.add_argument("--quick", action="store_true", help=f"{QUICK_SECONDS:g} s episodes (a smoke run)")
    s = sub.add_parser("score", help="feed the recorded feeds into models and score them (no SUMO)")
    s.add_argument("--dir", required=True, help="the recorded feeds")
    s.add_argument("--model", choices=MODELS, nargs="+", default=["paper", "platoon"],
                   help="the models (default paper platoon)")
    s.add_argument("--only", nargs="+", metavar="NAME", help="only these scenarios")
    s.add_argument("--lmp", type=lmp_arg(), nargs="+", help="only these LMPs")
    s.add_argument("--set", nargs="+", default=[], metavar="MODULE.NAME=VALUE",
                   help="set a module constant before scoring (e.g. estimation.trajectory.streaming.VAR_SCALE=1.0)")
    return p


def set_constant(item: str) -> None:
    """``--set MODULE.NAME=VALUE``: the module's existing constant ``NAME`` takes ``VALUE`` (a Python literal)."""
    name, sep, text = item.partition("=")
    module, dot, attr = name.rpartition(".")
    if not sep or not dot:
        raise InputError(f"--set {item!r}: must be MODULE.NAME=VALUE")
    try:
        target = importlib.import_module(module)
    except ImportError:
        raise InputError(f"--set {item!r}: no module {module!r}") from None
    if not hasattr(target, attr):
        raise InputError(f"--set {item!r}: {module} has no {attr!r}")
    try:
        value = ast.literal_eval(text)
    except (ValueError, SyntaxError):
        raise InputError(f"--set {item!r}: {text!r} is not a Python literal (a number, a tuple, True or False)") from None
    setattr(target, attr, value)


def _main(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    if args.cmd == "record":
        record(args.role, args.episodes, Path(args.dir), args.lmp, args.only, args.warmup, args.seed, args.quick)
        return 0
    for item in args.set:
        set_constant(item)
    rows = score(Path(args.dir), args.model, args.only, args.lmp)
    for m in args.model:
        cal = [r["calibration_pct"] for r in rows if r["model"] == m]
        if cal:
            inside = sum(90.0 <= c <= 97.0 for c in cal)
            print(f"{m}: band 90-97 % on {inside} of {len(cal)} (min {min(cal):.1f}, median "
                  f"{float(np.median(cal)):.1f}, max {max(cal):.1f})")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m train.replay``; returns the exit status."""
    return run_command(_main, argv)


if __name__ == "__main__":
    sys.exit(main())
