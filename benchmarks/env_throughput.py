"""Throughput of ProbeCountIntersection-v0 against a bare libsumo loop and against sumo-rl.

Simulated seconds per wall second, median of several runs, on two networks:

* ``default``: this project's default scenario (4 approaches x 2 lanes, 400 m);
* ``sumo-rl``: sumo-rl's own ``single-intersection`` network and routes (needs sumo-rl,
  installed in a separate interpreter given with ``--sumo-rl-python``; without it the
  network cannot be found and this part is skipped with a note).

Figures per network:

* ``bare (own program)``: a libsumo loop that only calls ``simulationStep`` on the same
  network and routes, the network's own signal program running;
* ``bare (replayed signal)``: the same loop replaying the signal states the environment
  set in its run (same seed), so its traffic is exactly the environment's: the ratio to it
  is the environment's own overhead;
* ``bare (replayed, env's SUMO)``: that replay with the env's SUMO options, its induction loops and a tripinfo
  device on every vehicle (the episode's trip statistics): ``env`` over it is the env's Python alone, it over
  ``bare (replayed signal)`` what SUMO spends on the env's behalf;
* ``env``: this environment in estimated mode with random actions (libsumo), with its defaults or
  ``--env-args``;
* ``sumo-rl``: sumo-rl's ``SumoEnvironment`` (single agent, libsumo via
  ``LIBSUMO_AS_TRACI=1``, its default observation/reward/info) with random actions.

Random actions put more vehicles in the network than the own program does, and SUMO's
step cost grows with vehicles, so ``env / bare (own program)`` mixes the environment's
cost with the traffic's; ``env / bare (replayed signal)`` does not.

Each measurement runs in its own subprocess (libsumo allows one simulation per process),
the kinds interleaved round by round so that machine load hits them alike. On a shared VM the
ratio of one invocation can move by 0.2 between invocations; ``--instructions S1,S2`` counts
instructions instead (valgrind's callgrind: the same count for the same run whatever the machine
does), per simulated second between seconds S1 and S2 of one episode of each kind (the difference
of two runs, so that imports and SUMO's load cancel out). Instructions leave out what memory costs
(a Python step between SUMO's steps evicts SUMO's data from the caches), so the two measures
bracket the truth. Run:

    .venv/bin/python benchmarks/env_throughput.py --runs 5 --sumo-rl-python /tmp/bench-venv/bin/python
    .venv/bin/python benchmarks/env_throughput.py --instructions 600,1800 --sumo-rl-python .venv-bench/bin/python
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


# -- workers (run in subprocesses) ------------------------------------------------------

def worker_bare(net: str, routes: str, seed: int, seconds: float, replay: str | None,
                sumo_options: str | None = None) -> dict:
    import libsumo
    import sumolib

    args = [sumolib.checkBinary("sumo"), "-n", net, "-r", routes, "--seed", str(seed), "--no-step-log", "true",
            "--no-warnings", "true", "--time-to-teleport", "-1", "--duration-log.disable", "true"]
    args += json.loads(sumo_options or "[]")
    changes: dict[float, list] = {}
    if replay:
        data = json.loads(Path(replay).read_text())
        for t, tls, state in data["changes"]:
            changes.setdefault(round(t, 3), []).append((tls, state))
    libsumo.start(args)
    set_state = libsumo.trafficlight.setRedYellowGreenState
    step = libsumo.simulationStep
    n = int(seconds)
    c0, t0 = time.process_time(), time.perf_counter()
    if changes:
        for k in range(n):
            for tls, state in changes.get(float(k), ()):
                set_state(tls, state)
            step()
    else:
        for _ in range(n):
            step()
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    vehicles = libsumo.simulation.getParameter("", "stats.vehicles.inserted")
    libsumo.close()
    return {"sim_seconds": n, "wall_s": wall, "cpu_s": cpu, "inserted": int(vehicles)}


def worker_env(kind: str, net: str | None, routes: str | None, tls: str | None, seed: int, seconds: float,
               record: str | None, cache_dir: str | None, env_args: str | None = None,
               stop: float | None = None) -> dict:
    import numpy as np

    from envs.intersection import ProbeCountIntersectionEnv

    kwargs: dict = {"observation": "estimated", "episode_seconds": seconds, "cache_dir": cache_dir,
                    **json.loads(env_args or "{}")}
    if kind == "sumo-rl":
        # sumo-rl's timing: 5 s decisions, 2 s yellow and no all-red, greens of 5..50 s
        kwargs.update(net_file=net, route_file=routes, tls_id=tls, yellow_time=2.0, all_red_time=0.0,
                      min_green=5.0, max_green=50.0)
    env = ProbeCountIntersectionEnv(**kwargs)
    changes: list = []
    signal = env.signal
    signal.on_change = lambda state: changes.append((env.sim_time, signal.tls_id, state))
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    n = env.action_space.n
    c0, t0 = time.process_time(), time.perf_counter()
    steps = 0
    end = env.config.begin_time + (stop if stop is not None else seconds)
    while True:
        *_, truncated, info = env.step(int(rng.integers(0, n)))
        steps += 1
        if truncated or info["sim_time"] >= end - 1e-9:
            break
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    out = {"sim_seconds": info["sim_time"] - env.config.begin_time, "wall_s": wall, "cpu_s": cpu, "steps": steps,
           "net": env.net_file, "routes": ",".join(env.route_files), "sumo_seed": env.sumo_seed,
           "loop_file": env.loop_file,
           "inserted": int(env.sumo_api.simulation.getParameter("", "stats.vehicles.inserted"))}
    env.close()
    if record:
        Path(record).write_text(json.dumps({"changes": changes}))
    return out


SUMO_RL_WORKER = r"""
import json, os, sys, time
os.environ["LIBSUMO_AS_TRACI"] = "1"
import sumo
os.environ.setdefault("SUMO_HOME", sumo.SUMO_HOME)
import numpy as np
from sumo_rl import SumoEnvironment
net, routes, seconds, seed = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
env = SumoEnvironment(net_file=net, route_file=routes, single_agent=True, use_gui=False,
                      num_seconds=seconds, sumo_seed=seed, sumo_warnings=False)
env.reset(seed=seed)
env.action_space.seed(seed)
c0, t0 = time.process_time(), time.perf_counter()
done = False
while not done:
    obs, r, term, trunc, info = env.step(env.action_space.sample())
    done = term or trunc
wall, cpu = time.perf_counter() - t0, time.process_time() - c0
print(json.dumps({"sim_seconds": seconds, "wall_s": wall, "cpu_s": cpu}))
env.close()
"""

SUMO_RL_NET = r"""
import os, sumo
os.environ.setdefault("SUMO_HOME", sumo.SUMO_HOME)
import sumo_rl
d = os.path.join(os.path.dirname(sumo_rl.__file__), "nets", "single-intersection")
print(os.path.join(d, "single-intersection.net.xml"))
print(os.path.join(d, "single-intersection.rou.xml"))
"""


# -- driver ------------------------------------------------------------------------------

VALGRIND = ["valgrind", "--tool=callgrind", "--callgrind-out-file=/dev/null"]


def run_worker(argv: list[str], python: str = sys.executable, count: bool = False) -> dict:
    """Run one worker; with ``count``, under callgrind, its instructions in ``instructions``."""
    proc = subprocess.run((VALGRIND if count else []) + [python] + argv, capture_output=True, text=True,
                          cwd=str(ROOT))
    if proc.returncode != 0:
        raise RuntimeError(f"worker {' '.join(argv[:3])} failed:\n{proc.stderr[-3000:]}")
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    if count:
        found = [line for line in proc.stderr.splitlines() if "Collected :" in line]
        if not found:
            raise RuntimeError(f"callgrind printed no instruction count:\n{proc.stderr[-2000:]}")
        out["instructions"] = int(found[-1].split("Collected :")[1].strip())
    return out


def count_instructions(network: str, spans: tuple[int, int], seed: int, sumo_rl_python: str | None, tmp: Path,
                       net: str | None = None, routes: str | None = None, tls: str | None = None,
                       env_args: str | None = None) -> dict[str, float]:
    """Instructions per simulated second of each kind (callgrind: the same count for the same run whatever else
    the machine does), between the first ``spans[0]`` and ``spans[1]`` simulated seconds of one episode: the
    difference of two runs, so that the start (imports, SUMO's load) cancels out."""
    me = str(Path(__file__).resolve())
    cache = str(tmp / "cache")
    counts: dict[str, list[int]] = {}
    for stop in spans:
        record = str(tmp / f"count-{network}-{stop}.json")
        env_argv = [me, "--worker", "env", "--kind", network, "--seed", str(seed), "--seconds", "3600",
                    "--stop", str(stop), "--record", record, "--cache-dir", cache] + \
            (["--env-args", env_args] if env_args else [])
        if network == "sumo-rl":
            env_argv += ["--net", net, "--routes", routes, "--tls", tls]
        res = run_worker(env_argv, count=True)
        counts.setdefault("env", []).append(res["instructions"])
        bare = [me, "--worker", "bare", "--net", res["net"], "--routes", res["routes"], "--seed",
                str(res["sumo_seed"]), "--seconds", str(stop), "--replay", record]
        counts.setdefault("bare (replayed signal)", []).append(run_worker(bare, count=True)["instructions"])
        extra = json.dumps(["--additional-files", res["loop_file"], "--device.tripinfo.probability", "1"])
        counts.setdefault("bare (replayed, env's SUMO)", []).append(
            run_worker(bare + ["--sumo-options", extra], count=True)["instructions"])
        if sumo_rl_python and network == "sumo-rl":
            sr = subprocess.run(VALGRIND + [sumo_rl_python, "-c", SUMO_RL_WORKER, net, routes, str(stop), str(seed)],
                                capture_output=True, text=True)
            found = [line for line in sr.stderr.splitlines() if "Collected :" in line]
            if sr.returncode != 0 or not found:
                raise RuntimeError(f"sumo-rl worker failed:\n{sr.stderr[-3000:]}")
            counts.setdefault("sumo-rl", []).append(int(found[-1].split("Collected :")[1].strip()))
        print(f"  {stop} s: " + ", ".join(f"{k} {v[-1]:,}" for k, v in counts.items()), flush=True)
    per_s = {k: (v[1] - v[0]) / (spans[1] - spans[0]) for k, v in counts.items()}
    print(f"\n{network}: instructions per simulated second, seconds {spans[0]} to {spans[1]}")
    for k, v in per_s.items():
        print(f"  {k:28s} {v:14,.0f}")
    ratios = {"env / bare (replayed signal)": per_s["bare (replayed signal)"] / per_s["env"],
              "env / bare (replayed, env's SUMO)": per_s["bare (replayed, env's SUMO)"] / per_s["env"],
              "bare (replayed, env's SUMO) / bare (replayed signal)":
                  per_s["bare (replayed signal)"] / per_s["bare (replayed, env's SUMO)"]}
    if "sumo-rl" in per_s:
        ratios["env / sumo-rl"] = per_s["sumo-rl"] / per_s["env"]
    for k, v in ratios.items():
        print(f"  {k:52s} {v:6.2f}x")
    return {"instructions_per_s": per_s, "ratios": ratios}


def measure(network: str, runs: int, seconds: int, seed: int, sumo_rl_python: str | None, tmp: Path,
            net: str | None = None, routes: str | None = None, tls: str | None = None,
            env_args: str | None = None) -> dict[str, dict[str, list[float]]]:
    """Rates (simulated s per wall s, and per CPU s) of each kind, run by run."""
    me = str(Path(__file__).resolve())
    kinds = ["bare (own program)", "bare (replayed signal)", "bare (replayed, env's SUMO)", "env"]
    if sumo_rl_python and network == "sumo-rl":
        kinds.append("sumo-rl")
    rates: dict[str, dict[str, list[float]]] = {k: {"wall": [], "cpu": []} for k in kinds}

    def add(kind: str, res: dict) -> None:
        rates[kind]["wall"].append(res["sim_seconds"] / res["wall_s"])
        rates[kind]["cpu"].append(res["sim_seconds"] / res["cpu_s"])

    cache = str(tmp / "cache")
    for r in range(runs):
        s = seed + r
        record = str(tmp / f"replay-{network}-{r}.json")
        env_argv = [me, "--worker", "env", "--kind", network, "--seed", str(s), "--seconds", str(seconds),
                    "--record", record, "--cache-dir", cache] + (["--env-args", env_args] if env_args else [])
        if network == "sumo-rl":
            env_argv += ["--net", net, "--routes", routes, "--tls", tls]
        res = run_worker(env_argv)
        add("env", res)
        bare = [me, "--worker", "bare", "--net", res["net"], "--routes", res["routes"], "--seed", str(res["sumo_seed"]),
                "--seconds", str(seconds)]
        b1 = run_worker(bare + ["--replay", record])
        if b1["inserted"] != res["inserted"]:
            print(f"  warning: the replay inserted {b1['inserted']} vehicles, the env {res['inserted']}: traffic differs")
        add("bare (replayed signal)", b1)
        # the same replay with the env's loops and tripinfo devices: what SUMO itself spends on the env's behalf
        extra = json.dumps(["--additional-files", res["loop_file"], "--device.tripinfo.probability", "1"])
        add("bare (replayed, env's SUMO)", run_worker(bare + ["--replay", record, "--sumo-options", extra]))
        add("bare (own program)", run_worker(bare))
        if "sumo-rl" in rates:
            sr = subprocess.run([sumo_rl_python, "-c", SUMO_RL_WORKER, net, routes, str(seconds), str(s)],
                                capture_output=True, text=True)
            if sr.returncode != 0:
                raise RuntimeError(f"sumo-rl worker failed:\n{sr.stderr[-3000:]}")
            add("sumo-rl", json.loads(sr.stdout.strip().splitlines()[-1]))
        print(f"  run {r + 1}/{runs} (sim s per wall s): " + ", ".join(f"{k} {v['wall'][-1]:,.0f}" for k, v in rates.items()),
              flush=True)
    return rates


def report(network: str, rates: dict[str, dict[str, list[float]]]) -> dict:
    out: dict = {}
    for clock in ("wall", "cpu"):
        med = {k: statistics.median(v[clock]) for k, v in rates.items()}
        n = len(rates["env"][clock])
        print(f"\n{network}: simulated seconds per {clock} second (median of {n} runs)")
        for k, v in med.items():
            print(f"  {k:24s} {v:10,.0f}")
        ratios = {
            "env / bare (replayed signal)": med["env"] / med["bare (replayed signal)"],
            "env / bare (replayed, env's SUMO)": med["env"] / med["bare (replayed, env's SUMO)"],
            "bare (replayed, env's SUMO) / bare (replayed signal)":
                med["bare (replayed, env's SUMO)"] / med["bare (replayed signal)"],
            "env / bare (own program)": med["env"] / med["bare (own program)"],
        }
        if "sumo-rl" in med:
            ratios["env / sumo-rl"] = med["env"] / med["sumo-rl"]
            ratios["sumo-rl / bare (own program)"] = med["sumo-rl"] / med["bare (own program)"]
        for k, v in ratios.items():
            print(f"  {k:32s} {v:6.2f}x")
        out[clock] = {"rates": med, "ratios": ratios}
    return out


def instruction_spans(text: str, parser: argparse.ArgumentParser) -> tuple[int, int]:
    """``--instructions S1,S2``: the two simulated seconds between which instructions are counted; a bad value
    is the parser's one-line error (exit 2)."""
    try:
        spans = tuple(int(x) for x in text.split(","))
    except ValueError:
        spans = ()
    if len(spans) != 2 or not 0 < spans[0] < spans[1] <= 3600:
        parser.error(f"--instructions: expected two seconds 0 < S1 < S2 <= 3600, got {text!r}")
    return spans


def extract_commit(commit: str, tmp: Path) -> Path | None:
    """The tree of ``commit`` of this repository extracted into a folder of ``tmp`` (``git archive``), or ``None``
    when git does not know it."""
    import io
    import tarfile

    proc = subprocess.run(["git", "archive", "--format=tar", commit], cwd=str(ROOT), capture_output=True)
    if proc.returncode != 0:
        return None
    out = tmp / "code"
    with tarfile.open(fileobj=io.BytesIO(proc.stdout)) as tar:
        tar.extractall(out, filter="data")
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--runs", type=int, default=5, help="runs per figure (median reported)")
    p.add_argument("--seconds", type=int, default=3600, help="simulated seconds per run")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--network", choices=["default", "sumo-rl", "both"], default="both")
    p.add_argument("--sumo-rl-python", default=None, help="interpreter with sumo-rl installed (a separate venv)")
    p.add_argument("--json", action="store_true", help="print the medians and ratios as JSON at the end")
    p.add_argument("--out", help="also write them, with the command line and the machine's load, to this JSON file")
    p.add_argument("--instructions", metavar="S1,S2",
                   help="count instructions with callgrind (valgrind) instead of timing: per simulated second "
                        "between seconds S1 and S2 of one episode per kind (e.g. 600,1800; about 10 min a network)")
    p.add_argument("--code", metavar="COMMIT",
                   help="measure the environment of another commit of this repository (e.g. a release's): its "
                        "tree is extracted to a temporary folder whose packages the workers import first")
    p.add_argument("--env-args", help='environment arguments as JSON, e.g. \'{"granularity": "approach"}\' or '
                                      '\'{"estimator": {"model": "trajectory"}}\' (default: its defaults)')
    # worker mode
    p.add_argument("--worker", choices=["bare", "env"], help=argparse.SUPPRESS)
    p.add_argument("--kind", default="default", help=argparse.SUPPRESS)
    p.add_argument("--net", help=argparse.SUPPRESS)
    p.add_argument("--routes", help=argparse.SUPPRESS)
    p.add_argument("--tls", help=argparse.SUPPRESS)
    p.add_argument("--record", help=argparse.SUPPRESS)
    p.add_argument("--replay", help=argparse.SUPPRESS)
    p.add_argument("--sumo-options", help=argparse.SUPPRESS)
    p.add_argument("--stop", type=float, help=argparse.SUPPRESS)
    p.add_argument("--cache-dir", help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    if a.worker == "bare":
        print(json.dumps(worker_bare(a.net, a.routes, a.seed, a.seconds, a.replay, a.sumo_options)))
        return 0
    if a.worker == "env":
        print(json.dumps(worker_env(a.kind, a.net, a.routes, a.tls, a.seed, a.seconds, a.record, a.cache_dir,
                                    a.env_args, a.stop)))
        return 0
    if a.runs < 1 or a.seconds < 10:
        p.error("--runs must be >= 1 and --seconds >= 10")
    spans = None if a.instructions is None else instruction_spans(a.instructions, p)

    def run(network: str, label: str, **where: str) -> dict:
        if spans is not None:
            print(f"{label}: instructions (callgrind), seconds {spans[0]} to {spans[1]} of one episode, seed {a.seed}")
            return count_instructions(network, spans, a.seed, a.sumo_rl_python, tmp, env_args=a.env_args, **where)
        print(f"{label}, {a.seconds} s per run")
        return report(label, measure(network, a.runs, a.seconds, a.seed, a.sumo_rl_python, tmp, env_args=a.env_args,
                                     **where))

    results = {}
    with tempfile.TemporaryDirectory(prefix="env-throughput-") as tmpdir:
        tmp = Path(tmpdir)
        if a.code is not None:  # the workers inherit PYTHONPATH: they import that commit's envs
            code = extract_commit(a.code, tmp)
            if code is None:
                p.error(f"--code: {a.code!r} is not a commit of {ROOT}")
            os.environ["PYTHONPATH"] = os.pathsep.join(filter(None, [str(code), os.environ.get("PYTHONPATH")]))
            print(f"the environment of commit {a.code} ({code})")
        if a.network in ("default", "both"):
            results["default"] = run("default", "default scenario")
        if a.network in ("sumo-rl", "both"):
            if not a.sumo_rl_python:
                print("\nsumo-rl network: skipped (give --sumo-rl-python PATH, an interpreter with sumo-rl, "
                      "eclipse-sumo and libsumo installed in its own venv)")
            else:
                out = subprocess.run([a.sumo_rl_python, "-c", SUMO_RL_NET], capture_output=True, text=True, check=True)
                net, routes = out.stdout.split()
                print()
                results["sumo-rl"] = run("sumo-rl", "sumo-rl single-intersection", net=net, routes=routes, tls="t")
    if a.json:
        print(json.dumps(results, indent=1))
    if a.out:
        from estimation.files import write_json

        write_json(a.out, {"command": "python benchmarks/env_throughput.py " + " ".join(argv or sys.argv[1:]),
                           "load_average": list(os.getloadavg()), "results": results})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
