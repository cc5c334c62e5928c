"""Speed of the batch Monte Carlo estimator against filterpy run one sample at a time.

100 probe samples x 9 LMPs (0.1 .. 0.9) on a 2-hour, ~1,800-vehicle signalized approach.
Goals: the batch estimator under 1 s on one core, at least 50x faster than the same
updates run through ``filterpy.kalman.KalmanFilter`` one sample at a time in Python, and
the scoring of its estimate every second no slower than the filter itself.

What is timed:

(a) ONE ``run_batch`` call on all 900 probe rows at once (each row's filter rho is its
    LMP); probes are drawn beforehand. Best and median of ``--repeats`` runs.
(g) ONE ``score_grid`` call on that result: the estimate scored every second of the run
    (what ``estimate`` and the study report as ``grid_*``), timed the same way.
(b) the very same updates (the intervals, A, Dp, TT and rho that run (a) produced, read
    from its BatchResult) through filterpy's ``KalmanFilter(dim_x=1, dim_z=1)``: per sample
    x = N+(0), P = P+(0), R, Q = 0, F = 1; per instant ``predict(u=A - Dp)`` with
    B = 1 / max(rho, rho_min), then, where Dp > 0, ``update(TT, H=2 rho dt / (A + Dp))``.

filterpy's posteriors must equal the batch posteriors (max abs difference < 1e-6): this
is also a cross-check of the vectorized equations against an independent implementation.
The script exits 1 when the cross-check fails; the speed goals are reported, not enforced.

The whole process is restricted to one core: BLAS/OpenMP thread counts are set to 1
before numpy is imported (and threadpoolctl is used if installed), and on Linux the
process is pinned to a single CPU.

Run from the repository root::

    python benchmarks/estimator.py            # the benchmark
    python benchmarks/estimator.py --quick    # smoke run (10 samples per LMP)
    python benchmarks/estimator.py --profile  # also cProfile the batch call and the grid scoring
"""

from __future__ import annotations

import os

# one core: must happen before numpy (imported by estimation) is loaded
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS",
             "VECLIB_MAXIMUM_THREADS", "BLIS_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import cProfile  # noqa: E402
import functools  # noqa: E402
import io  # noqa: E402
import json  # noqa: E402
import pstats  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
from filterpy.kalman import KalmanFilter  # noqa: E402  (imported here: its import time is not timed)

from estimation.batch import BatchResult, draw_probes, run_batch, score_grid  # noqa: E402
from estimation.config import FilterConfig  # noqa: E402
from estimation.trips import Trips  # noqa: E402

LMPS = tuple(round(0.1 * i, 1) for i in range(1, 10))
BATCH_GOAL_S = 1.0
RATIO_GOAL = 50.0
TOLERANCE = 1e-6


# -- the synthetic approach -------------------------------------------------------------------
def synthetic_approach(
    seed: int = 2021,
    duration_s: float = 7200.0,
    flow_vph: float = 900.0,
    length_m: float = 400.0,
    free_flow_s: float = 36.0,
    free_flow_spread_s: float = 2.0,
    cycle_s: float = 120.0,
    green_s: float = 57.0,
    headway_s: float = 2.0,
) -> Trips:
    """A signalized approach from a fixed seed: Poisson arrivals, free flow, a vertical queue.

    Vehicles enter (pass the upstream observer ``length_m`` upstream of the stop bar) as a
    Poisson process of rate ``flow_vph`` during ``duration_s``, and reach the stop bar after
    a free-flow travel time of ``free_flow_s`` (+- a small normal spread, at least 80% of it).
    The signal is green during [c * cycle, c * cycle + green) (effective green). Vehicles
    cross the stop bar first come first served, at least ``headway_s`` after the previous
    one and only during green; every vehicle that entered leaves (the simulation runs until
    the queue clears), so exit >= entry + free-flow time > entry.
    """
    rng = np.random.default_rng(seed)
    rate = flow_vph / 3600.0
    gaps = rng.exponential(1.0 / rate, size=int(duration_s * rate * 1.5) + 100)
    entry = np.cumsum(gaps)
    entry = entry[entry < duration_s]
    travel = np.maximum(free_flow_s + free_flow_spread_s * rng.standard_normal(entry.size), 0.8 * free_flow_s)
    at_bar = entry + travel
    order = np.argsort(at_bar, kind="stable")
    exit_ = np.empty_like(entry)
    last = -np.inf
    for i in order:  # queue discharge: a short Python loop over ~1,800 vehicles, not timed
        t = max(at_bar[i], last + headway_s)
        cycle_start = np.floor(t / cycle_s) * cycle_s
        if t >= cycle_start + green_s:  # red: wait for the next green
            t = cycle_start + cycle_s
        exit_[i] = t
        last = t
    assert np.all(exit_ >= entry)
    ids = np.array([f"v{i:05d}" for i in range(entry.size)])
    return Trips(vehicle_id=ids, entry=entry, exit=exit_, source=f"<synthetic seed={seed}>")


# -- (b) filterpy, one sample at a time -------------------------------------------------------
def run_filterpy(result: BatchResult, config: FilterConfig, rho_row: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The batch run's updates through filterpy, sample by sample. Returns prior, posterior, variance (S, K)."""
    n_samples, k_max = result.posterior.shape
    # per-sample inputs as Python lists (read from the batch run; conversion is not the work measured)
    counts = result.valid.sum(axis=1).tolist()
    arrivals = result.probe_arrivals.tolist()
    departures = result.probe_departures.tolist()
    dts = result.interval.tolist()
    tts = result.travel_time.tolist()
    rho_h = result.rho_h.tolist()
    prior = np.zeros((n_samples, k_max))
    posterior = np.zeros((n_samples, k_max))
    variance = np.zeros((n_samples, k_max))
    n0, p0, r, rho_min = float(config.n0), float(config.p0), float(config.r), float(config.rho_min)

    for s in range(n_samples):
        kf = KalmanFilter(dim_x=1, dim_z=1)
        kf.x = np.array([[n0]])
        kf.P = np.array([[p0]])
        kf.R = np.array([[r]])
        kf.Q = np.array([[0.0]])
        kf.F = np.array([[1.0]])
        kf.B = np.array([[1.0 / max(float(rho_row[s]), rho_min)]])
        a_s, d_s, dt_s, tt_s, rh_s = arrivals[s], departures[s], dts[s], tts[s], rho_h[s]
        pr_s, po_s, va_s = prior[s], posterior[s], variance[s]
        for k in range(counts[s]):
            a, d = a_s[k], d_s[k]
            kf.predict(u=a - d)
            pr_s[k] = kf.x[0, 0]
            if d > 0:
                h = 2.0 * rh_s[k] * dt_s[k] / (a + d)
                # with H given, filterpy expects z as a (dim_z, 1) column
                kf.update(np.array([[tt_s[k]]]), H=np.array([[h]]))
            po_s[k] = kf.x[0, 0]
            va_s[k] = kf.P[0, 0]
    return prior, posterior, variance


# -- helpers ------------------------------------------------------------------------------------
def pin_one_core() -> str:
    """Restrict this process to one CPU and single-threaded BLAS; describe what was done."""
    notes = ["BLAS/OpenMP threads=1 (env)"]
    if hasattr(os, "sched_setaffinity"):
        try:
            cpu = min(os.sched_getaffinity(0))
            os.sched_setaffinity(0, {cpu})
            notes.append(f"pinned to CPU {cpu}")
        except OSError as exc:  # pragma: no cover - platform dependent
            notes.append(f"could not pin ({exc})")
    try:
        from threadpoolctl import threadpool_limits  # type: ignore

        threadpool_limits(1)
        notes.append("threadpoolctl limit 1")
    except ImportError:
        pass
    return ", ".join(notes)


def timed(fn, repeats: int) -> tuple[list[float], list[float], object]:
    """Wall and CPU seconds of ``repeats`` calls of ``fn``; returns them and the last result."""
    walls, cpus, out = [], [], None
    for _ in range(repeats):
        w0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        walls.append(time.perf_counter() - w0)
        cpus.append(time.process_time() - c0)
    return walls, cpus, out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="smoke run: 10 samples per LMP, fewer repeats")
    parser.add_argument("--samples", type=int, default=None, help="probe samples per LMP (default 100, --quick 10)")
    parser.add_argument("--repeats", type=int, default=None, help="timed repeats of the batch call (default 7, --quick 3)")
    parser.add_argument("--filterpy-repeats", type=int, default=1, help="timed repeats of the filterpy loop (default 1)")
    parser.add_argument("--seed", type=int, default=2021, help="seed of the approach and of the probe draws")
    parser.add_argument("--profile", action="store_true", help="cProfile one batch call and print the top entries")
    parser.add_argument("--json", action="store_true",
                        help="print one JSON object of the figures on stdout (the report goes to stderr)")
    args = parser.parse_args(argv)
    say = functools.partial(print, file=sys.stderr) if args.json else print
    load_before = os.getloadavg()[0]
    samples = args.samples if args.samples is not None else (10 if args.quick else 100)
    repeats = args.repeats if args.repeats is not None else (3 if args.quick else 7)
    if samples < 1 or repeats < 1 or args.filterpy_repeats < 1:
        parser.error("--samples and the repeats must be >= 1")

    core_note = pin_one_core()
    trips = synthetic_approach(seed=args.seed)
    rng = np.random.default_rng(args.seed + 1)
    probes = np.vstack([draw_probes(len(trips), lmp, samples, rng) for lmp in LMPS])
    rho_row = np.repeat(np.array(LMPS), samples)
    config = FilterConfig(rho=0.5, sample_size=5)  # each row's filter rho is its LMP (rho_row)

    tt = trips.travel_time
    span_h = (trips.exit.max() - trips.entry.min()) / 3600.0
    say(f"approach: {len(trips)} vehicles, entries over {trips.entry.max() / 3600:.2f} h "
          f"({len(trips) / (trips.entry.max() / 3600):.0f} veh/h), travel time mean {tt.mean():.1f} s "
          f"(min {tt.min():.1f}, max {tt.max():.1f}), last exit after {span_h:.2f} h, "
          f"max on approach {trips.truth(np.sort(trips.entry)).max():.0f} veh")
    say(f"batch: {probes.shape[0]} probe rows ({samples} samples x {len(LMPS)} LMPs {LMPS[0]}..{LMPS[-1]}), "
          f"n={config.sample_size}, variable intervals; {core_note}")

    def batch():
        return run_batch(trips, probes, config, rho=rho_row)

    batch()  # warm-up (imports, page faults)
    walls, cpus, result = timed(batch, repeats)
    t_batch = min(walls)
    instants = int(result.valid.sum())
    say(f"(a) run_batch, one call on all rows: best {t_batch * 1e3:.1f} ms, median {statistics.median(walls) * 1e3:.1f} ms "
          f"of {repeats} (CPU best {min(cpus) * 1e3:.1f} ms); {result.posterior.shape[1]} loop steps, "
          f"{instants} estimation instants, {int(result.updated.sum())} updates")
    score_grid(result)  # warm-up
    g_walls, g_cpus, grid = timed(lambda: score_grid(result), repeats)
    t_grid = min(g_walls)
    say(f"(g) score_grid on that result: best {t_grid * 1e3:.1f} ms, median {statistics.median(g_walls) * 1e3:.1f} ms "
          f"of {repeats} (CPU best {min(g_cpus) * 1e3:.1f} ms); {len(grid.time) * probes.shape[0]} estimates "
          f"({len(grid.time)} grid seconds x {probes.shape[0]} rows)")

    fp_walls, fp_cpus, (fp_prior, fp_post, fp_var) = timed(lambda: run_filterpy(result, config, rho_row), args.filterpy_repeats)
    t_fp = min(fp_walls)
    say(f"(b) filterpy KalmanFilter, one sample at a time: {t_fp:.2f} s"
          + (f" (best of {args.filterpy_repeats})" if args.filterpy_repeats > 1 else "")
          + f" (CPU {min(fp_cpus):.2f} s), {t_fp / instants * 1e6:.1f} us per instant")

    valid = result.valid
    diff_post = float(np.max(np.abs(fp_post - result.posterior)[valid])) if instants else 0.0
    diff_prior = float(np.max(np.abs(fp_prior - result.prior)[valid])) if instants else 0.0
    diff_var = float(np.max(np.abs(fp_var - result.variance)[valid])) if instants else 0.0
    check_ok = bool(instants > 0 and diff_post < TOLERANCE and np.all(np.isfinite(result.posterior[valid])))
    say(f"cross-check filterpy vs batch over {instants} instants: max |posterior diff| = {diff_post:.3e} "
          f"(prior {diff_prior:.3e}, variance {diff_var:.3e}) -> {'PASS' if check_ok else 'FAIL'} (tolerance {TOLERANCE:g})")

    ratio = t_fp / t_batch
    batch_ok = t_batch < BATCH_GOAL_S
    ratio_ok = ratio >= RATIO_GOAL
    grid_ok = t_grid <= t_batch
    scale = "" if samples == 100 else f" [scaled run: {samples} samples per LMP, the goals refer to 100]"
    say(f"ratio filterpy / batch: {ratio:.1f}x; grid scoring / batch: {t_grid / t_batch:.2f}")
    say(f"goal batch < {BATCH_GOAL_S:g} s on one core: {'MET' if batch_ok else 'NOT MET'} ({t_batch:.3f} s){scale}")
    say(f"goal ratio >= {RATIO_GOAL:g}x: {'MET' if ratio_ok else 'NOT MET'} ({ratio:.1f}x){scale}")
    say(f"goal grid scoring <= batch: {'MET' if grid_ok else 'NOT MET'} ({t_grid * 1e3:.1f} ms against "
          f"{t_batch * 1e3:.1f} ms){scale}")

    if args.profile or not batch_ok:
        for name, call in (("run_batch", batch), ("score_grid", lambda: score_grid(result))):
            prof = cProfile.Profile()
            prof.enable()
            call()
            prof.disable()
            buf = io.StringIO()
            pstats.Stats(prof, stream=buf).sort_stats("tottime").print_stats(15)
            say(f"cProfile of one {name} call (sorted by own time):")
            say(buf.getvalue())

    if args.json:
        print(json.dumps({
            "command": "python benchmarks/estimator.py" + "".join(f" {a}" for a in (argv if argv is not None else sys.argv[1:])),
            "samples": samples, "repeats": repeats, "load_before": load_before, "load_after": os.getloadavg()[0],
            "batch_best_ms": t_batch * 1e3, "batch_median_ms": statistics.median(walls) * 1e3,
            "grid_best_ms": t_grid * 1e3, "grid_median_ms": statistics.median(g_walls) * 1e3,
            "estimates": len(grid.time) * probes.shape[0], "instants": instants, "filterpy_s": t_fp,
            "ratio_filterpy_batch": ratio, "ratio_grid_batch": t_grid / t_batch, "max_posterior_diff": diff_post,
            "cross_check": check_ok, "goals": {"batch_under_1s": batch_ok, "ratio_50x": ratio_ok, "grid_le_batch": grid_ok},
        }))
    return 0 if check_ok else 1


if __name__ == "__main__":
    sys.exit(main())
