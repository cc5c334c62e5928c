"""The paper's study (Tables II to X) rebuilt on SUMO, with the improved model beside it.

Every table is a function ``tableN(ctx) -> dict`` returning ``{"table", "caption",
"columns", "rows", "paper_rows"}``: ``columns`` are the column names of
../shared/paper/tables.json for our values, then ``grid_`` columns for the same accuracy
figures scored every second (the estimate between instants, which the paper did not score),
then ``improved_`` columns for the improved model; ``paper_rows`` are the paper's rows with its own columns. Both models see
the same simulated trips and the same probe samples (one random draw per table and LMP).

Tables II to VI were empirical in the paper (Blacksburg, 74 m, about 650 veh/h for 75
minutes, 813 vehicles); here they run on a simulated stand-in of that approach.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from estimation.batch import BatchResult, draw_probes, run_batch, score_grid
from estimation.checks import InputError
from estimation.config import DEFAULT_FEATURES, FilterConfig
from estimation.files import atomic_path
from estimation.sim import PAPER_LENGTHS_M, Scenario, empirical_standin, simulate_many, vc_scenario
from estimation.sim.approach import ONE_TYPE_VTYPE
from estimation.tables import paper_tables
from estimation.trips import Trips

LMPS = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9)
VCS = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.1)
EMPIRICAL_N = 5  # the paper's sample size on the 74 m data
SIMULATED_N = 8  # and on its simulated data
STANDIN_FLOW = 650.0  # veh/h, Table VII's flow (the paper's original v/c of the field data)
FIXED_INTERVALS = (15, 20, 30, 40, 50, 60, 120, 240)
FUSION = ("entrance", "middle", "exit")


ARRIVALS = ("metered", "unmetered")
DRIVERS = ("mixed", "one")


@dataclass
class Context:
    """What every table needs: samples, seed, the traffic, and the simulated scenarios (cached).

    :param arrivals: ``metered`` (the upstream signal meters the arrivals, the default) or
        ``unmetered`` (no upstream signal: the Poisson arrivals reach the 400 m approach at the
        demand rate, so its queue can grow to the approach's length at v/c > 1). It applies to
        the v/c scenarios (Tables VIII to X, the ablation's 400 m case and Fig. 6); Tables II to
        VII keep the upstream signal, whose offset was chosen to match the stand-in's counts.
    :param drivers: ``mixed`` (the heterogeneous driver mix, default) or ``one`` (one vehicle type,
        SUMO's near-constant discharge headways, the traffic before the mix).
    Both are fields of every :class:`Scenario`, so they are in the simulation cache's key.
    """

    samples: int = 100
    seed: int = 0
    cache_dir: str | None = None
    workers: int = 2
    arrivals: str = "metered"
    drivers: str = "mixed"
    _trips: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.arrivals not in ARRIVALS:
            raise InputError(f"arrivals must be one of {', '.join(ARRIVALS)}, got {self.arrivals!r}")
        if self.drivers not in DRIVERS:
            raise InputError(f"drivers must be one of {', '.join(DRIVERS)}, got {self.drivers!r}")

    def traffic(self, vc: bool = False) -> dict:
        """The Scenario fields of this context's traffic (``vc``: for a v/c scenario of 400 m)."""
        kwargs: dict = {}
        if self.drivers == "one":
            kwargs.update(drivers=None, vtype=ONE_TYPE_VTYPE)
        if vc and self.arrivals == "unmetered":
            kwargs["upstream_signal"] = False
        return kwargs

    def describe(self) -> str:
        """The traffic in words, for the report."""
        drivers = "heterogeneous drivers" if self.drivers == "mixed" else "one vehicle type"
        return f"{drivers}, {self.arrivals} arrivals on the v/c scenarios, seed {self.seed}"

    def vc(self, vc: float) -> Scenario:
        return vc_scenario(400.0, vc, self.seed, **self.traffic(vc=True))

    def scenarios(self, table: str) -> list[Scenario]:
        s = self.seed
        standin = empirical_standin(s, **self.traffic())
        if table in ("table2", "table3", "table4", "table5", "table6"):
            return [standin]
        if table == "figures":
            return [standin, self.vc(1.1)]
        if table == "table7":
            return [Scenario(length_m=L, flow_veh_h=STANDIN_FLOW, seed=s, **self.traffic()) for L in PAPER_LENGTHS_M]
        if table == "table8":
            return [self.vc(vc) for vc in VCS]
        if table == "table9":
            return [self.vc(1.1)]
        if table == "ablation":
            return [self.vc(1.1), standin]
        if table == "table10":
            return [self.vc(vc) for vc in (0.2, 0.5, 1.1)]
        return []

    def prepare(self, tables: list[str]) -> None:
        """Simulate every scenario the tables need that is not cached yet, in parallel."""
        wanted = [sc for t in tables for sc in self.scenarios(t) if sc not in self._trips]
        unique = list(dict.fromkeys(wanted))
        for sc, trips in zip(unique, simulate_many(unique, workers=self.workers, cache_dir=self.cache_dir)):
            self._trips[sc] = trips

    def trips(self, scenario: Scenario) -> Trips:
        if scenario not in self._trips:
            self.prepare_one(scenario)
        return self._trips[scenario]

    def prepare_one(self, scenario: Scenario) -> None:
        self._trips[scenario] = simulate_many([scenario], workers=1, cache_dir=self.cache_dir)[0]

    def probes(self, trips: Trips, lmps: tuple[float, ...], salt: int) -> tuple[np.ndarray, np.ndarray]:
        """``samples`` probe draws per LMP, stacked; the same for every model and option."""
        rng = np.random.default_rng([self.seed, salt])
        probes = np.vstack([draw_probes(len(trips), p, self.samples, rng) for p in lmps])
        return probes, np.repeat(np.asarray(lmps, dtype=float), self.samples)


def run(ctx: Context, scenario: Scenario, probes: np.ndarray, rho: np.ndarray, model: str = "paper",
        **options) -> BatchResult:
    """Both models on one scenario; scored after the warm-up; the signal plan (cycle, green and yellow
    times, the green onset) is known to ``improved``, as to the controller."""
    timing = scenario.timing
    options = {"green_s": timing.green_s + timing.yellow_s, "green_start_s": timing.green_start_s, **options}
    cfg = FilterConfig(rho=0.5, model=model, cycle_s=timing.cycle_s, **options)
    result = run_batch(ctx.trips(scenario), probes, cfg, rho=rho, score_from=0.0)
    result.grid = score_grid(result, end=scenario.duration_s)
    return result


def per_lmp(result: BatchResult, lmps: tuple[float, ...], samples: int, metric: str = "rrmse") -> list[float]:
    """Mean over each LMP's samples of a per-sample metric (rows are stacked by LMP).

    ``rrmse``/``rmse`` score the estimation instants (the paper's metric), ``grid_rrmse``/``grid_rmse`` every
    second of the measurement window (what a controller reads), ``mean_interval``/``max_interval`` the intervals.
    """
    if metric.startswith("grid_"):
        values = getattr(result.grid, metric[len("grid_"):])()
        ok = np.ones(values.shape, dtype=bool)  # the grid estimate exists for every sample
    else:
        values = getattr(result, metric)() if metric in ("rrmse", "rmse") else None
        ok = result.estimates > 0
    out = []
    for i in range(len(lmps)):
        sl = slice(i * samples, (i + 1) * samples)
        if metric == "mean_interval":
            out.append(float(result.interval[sl][result.scored[sl]].mean()))
        elif metric == "max_interval":
            per_sample = np.where(result.scored[sl], result.interval[sl], 0.0).max(axis=1)
            out.append(float(per_sample[ok[sl]].mean()))
        else:  # samples whose truth is 0 at every instant have no RRMSE (Eq. 17 divides by it)
            v = values[sl][ok[sl]]
            v = v[np.isfinite(v)]
            out.append(float(np.mean(v)) if v.size else float("nan"))
    return out


def _paper(name: str) -> dict:
    return paper_tables()[name]


def _r(x: float, nd: int = 1) -> float:
    return round(float(x), nd)


def _lmp_columns(lmps: tuple[float, ...]) -> list[str]:
    return [f"lmp{round(p * 100)}" for p in lmps]


def _grid(columns: list[str]) -> list[str]:
    """The grid counterparts of accuracy columns: ``rrmse_pct`` -> ``grid_rrmse_pct``."""
    return [f"grid_{c}" for c in columns]


def _by_lmp(result: BatchResult, lmps: tuple[float, ...], samples: int) -> list[float]:
    """RRMSE at the instants, then on the grid, per LMP (rounded)."""
    return [_r(v) for v in per_lmp(result, lmps, samples) + per_lmp(result, lmps, samples, "grid_rrmse")]


def table2(ctx: Context) -> dict:
    """RRMSE by sample size n = 1..10 at LMP 10, 50, 80 % (74 m stand-in)."""
    lmps = (0.1, 0.5, 0.8)
    sc = ctx.scenarios("table2")[0]
    probes, rho = ctx.probes(ctx.trips(sc), lmps, 2)
    rows = []
    for n in range(1, 11):
        paper = _by_lmp(run(ctx, sc, probes, rho, sample_size=n), lmps, ctx.samples)
        imp = _by_lmp(run(ctx, sc, probes, rho, "improved", sample_size=n), lmps, ctx.samples)
        rows.append([n, *paper, *imp])
    values = _lmp_columns(lmps) + _grid(_lmp_columns(lmps))
    return _result("II", "RRMSE % by sample size n (simulated 74 m stand-in)", ["sample_size", *values], rows, "II",
                   improved=values)


def table3(ctx: Context) -> dict:
    """RRMSE of fixed intervals vs the variable one at LMP 20, 50, 80 % (74 m stand-in).

    Where no probe crossed in a fixed interval the filter predicts only (no NaN).
    """
    lmps = (0.2, 0.5, 0.8)
    sc = ctx.scenarios("table3")[0]
    probes, rho = ctx.probes(ctx.trips(sc), lmps, 3)
    rows = []
    for interval in (*FIXED_INTERVALS, "variable"):
        iv = float(interval) if interval != "variable" else "variable"
        paper = _by_lmp(run(ctx, sc, probes, rho, sample_size=EMPIRICAL_N, interval=iv), lmps, ctx.samples)
        imp = _by_lmp(run(ctx, sc, probes, rho, "improved", sample_size=EMPIRICAL_N, interval=iv), lmps, ctx.samples)
        rows.append([interval, *paper, *imp])
    values = _lmp_columns(lmps) + _grid(_lmp_columns(lmps))
    return _result("III", "RRMSE % for fixed intervals (s) vs the variable interval (simulated 74 m stand-in); "
                   "the paper's null = NaN", ["interval_s", *values], rows, "III", improved=values)


def table4(ctx: Context) -> dict:
    """Mean and maximum estimation interval at n = 5 (74 m stand-in); model-independent."""
    sc = ctx.scenarios("table4")[0]
    probes, rho = ctx.probes(ctx.trips(sc), LMPS, 4)
    res = run(ctx, sc, probes, rho, sample_size=EMPIRICAL_N)
    mean = per_lmp(res, LMPS, ctx.samples, "mean_interval")
    mx = per_lmp(res, LMPS, ctx.samples, "max_interval")
    rows = [[round(p * 100), _r(a, 0), _r(b, 0)] for p, a, b in zip(LMPS, mean, mx)]
    return _result("IV", "Mean and maximum estimation interval (s), n = 5 (simulated 74 m stand-in; the maximum is "
                   "the mean over samples of each sample's longest interval)",
                   ["lmp", "avg_interval_s", "max_interval_s"], rows, "IV")


def _rrmse_rmse_rows(ctx: Context, sc: Scenario, n: int, salt: int, lmps=LMPS, prefix=()) -> list[list]:
    probes, rho = ctx.probes(ctx.trips(sc), lmps, salt)
    cols = []
    for result in (run(ctx, sc, probes, rho, sample_size=n), run(ctx, sc, probes, rho, "improved", sample_size=n)):
        cols += [[_r(v) for v in per_lmp(result, lmps, ctx.samples, metric)] if metric.endswith("rrmse")
                 else [_r(v, 2) for v in per_lmp(result, lmps, ctx.samples, metric)]
                 for metric in ("rrmse", "rmse", "grid_rrmse", "grid_rmse")]
    return [[round(p * 100), *prefix, *[c[i] for c in cols]] for i, p in enumerate(lmps)]


RRMSE_RMSE = ["rrmse_pct", "rmse_veh", "grid_rrmse_pct", "grid_rmse_veh"]


def table5(ctx: Context) -> dict:
    """RRMSE and RMSE by LMP, n = 5 (74 m stand-in)."""
    rows = _rrmse_rmse_rows(ctx, ctx.scenarios("table5")[0], EMPIRICAL_N, 5)
    return _result("V", "RRMSE % and RMSE veh by LMP, n = 5 (simulated 74 m stand-in, 650 veh/h, 75 min)",
                   ["lmp", *RRMSE_RMSE], rows, "V", improved=RRMSE_RMSE)


def _fusion_rows(ctx: Context, sc: Scenario, n: int, salt: int, prefix=()) -> list[list]:
    probes, rho = ctx.probes(ctx.trips(sc), LMPS, salt)
    results = [run(ctx, sc, probes, rho, sample_size=n)]
    results += [run(ctx, sc, probes, rho, sample_size=n, rho_source=source) for source in FUSION]
    results.append(run(ctx, sc, probes, rho, "improved", sample_size=n))
    cols = [per_lmp(r, LMPS, ctx.samples) for r in results[:-1]] + [per_lmp(r, LMPS, ctx.samples, "grid_rrmse")
                                                                   for r in results[:-1]]
    cols += [per_lmp(results[-1], LMPS, ctx.samples), per_lmp(results[-1], LMPS, ctx.samples, "grid_rrmse")]
    return [[round(p * 100), *prefix, *[_r(c[i]) for c in cols]] for i, p in enumerate(LMPS)]


FUSION_COLUMNS = ["probe_fixed_rho", "fusion_entrance", "fusion_middle", "fusion_exit"]


def table6(ctx: Context) -> dict:
    """Fixed rho vs a loop detector's rho (Eq. 16) at the entrance, middle or exit (74 m stand-in)."""
    rows = _fusion_rows(ctx, ctx.scenarios("table6")[0], EMPIRICAL_N, 6)
    return _result("VI", "RRMSE % fixed rho vs fusion with one loop detector (simulated 74 m stand-in)",
                   ["lmp", *FUSION_COLUMNS, *_grid(FUSION_COLUMNS)], rows, "VI",
                   improved=["probe_fixed_rho", "grid_probe_fixed_rho"])


def table7(ctx: Context) -> dict:
    """RRMSE by approach length at LMP 20, 50, 80 % (650 veh/h, n = 8)."""
    lmps = (0.2, 0.5, 0.8)
    rows = []
    for sc in ctx.scenarios("table7"):
        probes, rho = ctx.probes(ctx.trips(sc), lmps, 7)
        paper = _by_lmp(run(ctx, sc, probes, rho, sample_size=SIMULATED_N), lmps, ctx.samples)
        imp = _by_lmp(run(ctx, sc, probes, rho, "improved", sample_size=SIMULATED_N), lmps, ctx.samples)
        rows.append([round(sc.length_m), *paper, *imp])
    values = _lmp_columns(lmps) + _grid(_lmp_columns(lmps))
    return _result("VII", "RRMSE % by approach length (m), 650 veh/h, n = 8", ["length_m", *values], rows, "VII",
                   improved=values)


def table8(ctx: Context) -> dict:
    """RRMSE and RMSE by v/c and LMP on 400 m (n = 8)."""
    rows = []
    for sc, vc in zip(ctx.scenarios("table8"), VCS):
        rows += _rrmse_rmse_rows(ctx, sc, SIMULATED_N, 8, prefix=(vc,))
    rows.sort(key=lambda r: (r[0], r[1]))
    return _result("VIII", "RRMSE % and RMSE veh by v/c (400 m, n = 8)", ["lmp", "v/c", *RRMSE_RMSE], rows,
                   "VIII", improved=RRMSE_RMSE)


def table9(ctx: Context) -> dict:
    """RRMSE and RMSE by LMP on 400 m at v/c 1.1 (n = 8, fixed rho)."""
    rows = _rrmse_rmse_rows(ctx, ctx.scenarios("table9")[0], SIMULATED_N, 9)
    return _result("IX", "RRMSE % and RMSE veh by LMP (400 m, v/c 1.1, n = 8, fixed rho)",
                   ["lmp", *RRMSE_RMSE], rows, "IX", improved=RRMSE_RMSE)


def table10(ctx: Context) -> dict:
    """Fixed rho vs fusion on 400 m at v/c 0.2, 0.5 and 1.1 (n = 8)."""
    rows = []
    for sc, vc in zip(ctx.scenarios("table10"), (0.2, 0.5, 1.1)):
        rows += _fusion_rows(ctx, sc, SIMULATED_N, 10, prefix=(vc,))
    rows.sort(key=lambda r: (r[0], r[1]))
    return _result("X", "RRMSE % fixed rho vs fusion with one loop detector by v/c (400 m, n = 8)",
                   ["lmp", "v/c", *FUSION_COLUMNS, *_grid(FUSION_COLUMNS)], rows, "X",
                   improved=["probe_fixed_rho", "grid_probe_fixed_rho"])


ABLATION_LMPS = (0.1, 0.3, 0.5, 0.9)


def ablation_variants() -> list[tuple[str, str, dict]]:
    """(label, model, options) of every variant the ablation compares."""
    default = DEFAULT_FEATURES
    variants = [("paper", "paper", {}), ("improved (default)", "improved", {})]
    for f in default:
        variants.append((f"improved without {f}", "improved", {"features": tuple(x for x in default if x != f)}))
    variants += [
        ("improved + unbounded_rho", "improved", {"features": default + ("unbounded_rho",)}),
        ("improved + travel_time (paper's H, R)", "improved", {"features": default + ("travel_time",)}),
        ("improved + travel_time, cycle_flow, tt_noise", "improved",
         {"features": default + ("travel_time", "cycle_flow", "tt_noise")}),
        ("paper + cycle_flow", "improved", {"features": ("travel_time", "cycle_flow")}),
        ("paper + binomial_q", "improved", {"features": ("travel_time", "binomial_q")}),
        ("paper + binomial_q, cycle_flow, tt_noise", "improved", {"features": ("travel_time", "binomial_q", "cycle_flow", "tt_noise")}),
        ("fifo measurement with Q = 0", "improved", {"features": ("fifo", "clip")}),
    ]
    fixed_h = tuple(x for x in default if x != "learn_headway")
    for h in (1.8, 2.2):
        variants.append((f"improved, headway prior {h:g} s (learned)", "improved", {"sat_headway_s": h}))
    for h in (1.9, 2.1):
        variants.append((f"improved, fixed headway {h:g} s", "improved", {"sat_headway_s": h, "features": fixed_h}))
    return variants


def ablation(ctx: Context) -> dict:
    """What each part of the improved model does, on 400 m v/c 1.1 (n = 8) and the 74 m stand-in (n = 5)."""
    rows = []
    cases = list(zip(ctx.scenarios("ablation"), ("400 m, v/c 1.1", "74 m stand-in"), (SIMULATED_N, EMPIRICAL_N)))
    for sc, label, n in cases:
        probes, rho = ctx.probes(ctx.trips(sc), ABLATION_LMPS, 11)
        for name, model, options in ablation_variants():
            result = run(ctx, sc, probes, rho, model, sample_size=n, **options)
            rows.append([label, name, *_by_lmp(result, ABLATION_LMPS, ctx.samples)])
    return {"table": "ablation", "caption": "Improved model ablation: RRMSE % by LMP, at the instants and on the 1 s grid",
            "columns": ["scenario", "variant", *_lmp_columns(ABLATION_LMPS), *_grid(_lmp_columns(ABLATION_LMPS))],
            "rows": rows, "paper_rows": None}


def _result(table: str, caption: str, columns: list[str], rows: list[list], paper_key: str,
            improved: list[str] | tuple = ()) -> dict:
    return {"table": table, "caption": caption, "columns": columns + [f"improved_{c}" for c in improved],
            "rows": rows, "paper_rows": _paper(paper_key)["rows"], "paper_columns": _paper(paper_key)["columns"]}


TABLES = {"table2": table2, "table3": table3, "table4": table4, "table5": table5, "table6": table6,
          "table7": table7, "table8": table8, "table9": table9, "table10": table10, "ablation": ablation}


# -- figures ------------------------------------------------------------------------------

def figures(ctx: Context, out: Path) -> list[str]:
    """The paper's Figs. 1, 4, 5 and 6 on our data; returns the file names written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    written = []
    standin, vc11 = ctx.scenarios("figures")
    trips = ctx.trips(standin)

    # Fig. 1: the state equation alone, with and without rho_min, at 10 % LMP
    probes, rho = ctx.probes(trips, (0.1,), 101)
    res = run(ctx, standin, probes[:1], rho[:1], sample_size=EMPIRICAL_N)
    k = int(res.valid[0].sum())
    change = np.cumsum(res.probe_arrivals[0, :k] - res.probe_departures[0, :k])
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.plot(res.truth[0, :k], "g-", label="actual")
    ax.plot(5 + change / 0.1, "r--", label="Eq. 9: rho = 0.1")
    ax.plot(5 + change / 0.5, "b-.", label="Eq. 15: max(rho, rho_min = 0.5)")
    ax.set_xlabel("estimation step")
    ax.set_ylabel("vehicles on the approach")
    ax.set_title("State equation alone (no update), 10 % LMP, 74 m stand-in")
    ax.legend()
    written.append(_save(fig, out / "fig1_state_equation.png"))

    # Fig. 4: mean interval vs sample size
    lmps = (0.1, 0.3, 0.5, 0.7, 0.9)
    probes, rho = ctx.probes(trips, lmps, 104)
    fig, ax = plt.subplots(figsize=(6, 3.5))
    sizes = range(1, 11)
    means = np.array([per_lmp(run(ctx, standin, probes, rho, sample_size=n), lmps, ctx.samples, "mean_interval")
                      for n in sizes])
    for i, p in enumerate(lmps):
        ax.plot(list(sizes), means[:, i], marker="o", label=f"LMP {round(p * 100)} %")
    ax.set_xlabel("sample size n")
    ax.set_ylabel("mean estimation interval (s)")
    ax.set_title("Interval length vs sample size, 74 m stand-in")
    ax.legend()
    written.append(_save(fig, out / "fig4_interval_vs_sample_size.png"))

    # Figs. 5 and 6: estimates vs actual at several LMPs
    for name, sc, n in (("fig5_estimates_standin.png", standin, EMPIRICAL_N),
                        ("fig6_estimates_400m_vc1.1.png", vc11, SIMULATED_N)):
        tr = ctx.trips(sc)
        lmps = (0.1, 0.5, 0.9)
        probes, rho = ctx.probes(tr, lmps, 105)
        fig, axes = plt.subplots(len(lmps), 1, figsize=(8, 7), sharex=True)
        for ax, i, p in zip(axes, range(len(lmps)), lmps):
            row = i * ctx.samples
            for model, style in (("paper", "r-"), ("improved", "b-")):
                r = run(ctx, sc, probes[row:row + 1], rho[row:row + 1], model, sample_size=n)
                m = r.scored[0]
                ax.plot(r.time[0, m] / 60, r.posterior[0, m], style, lw=1, label=f"{model} estimate")
            ax.plot(r.time[0, m] / 60, r.truth[0, m], "g-", lw=1.5, label="actual")
            ax.set_ylabel(f"LMP {round(p * 100)} %")
        axes[0].legend(loc="upper right", fontsize=8)
        axes[-1].set_xlabel("time (min)")
        fig.suptitle(f"Actual and estimated vehicle counts, {sc.length_m:g} m, {sc.flow_veh_h:g} veh/h")
        written.append(_save(fig, out / name))
    return written


def _save(fig, path: Path) -> str:
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return path.name
