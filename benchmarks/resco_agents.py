"""RESCO's own baselines run from a RESCO checkout, for a like-for-like comparison (docs/resco.md).

```
python benchmarks/resco_agents.py --resco DIR --python PY [--map cologne1 ingolstadt1 grid4x4 cologne8 ...]
       [--agent fixed greedy max-pressure] [--episodes K] [--seed S] [--sumo-binary PATH] [--json]
```

``DIR`` is a checkout of Pi-Star-Lab/RESCO (its ``resco_benchmark/`` package and maps), ``PY`` the
Python of a separate venv with what RESCO needs (gym, torch, traci, sumolib; not this project's
venv). Nothing of RESCO is in this file: a worker process under ``PY`` imports RESCO's modules from
``DIR`` and runs them as RESCO's ``main.py`` does (its ``MultiSignal`` environment, its ``MAXWAVE``
"greedy" and ``MAXPRESSURE`` agents with the settings of its ``agent_config.py``: wave state within
50 m, mplight state within 200 m), one episode per reset. RESCO's fixed time is no agent of its
code: it is the map's own static program, run here by SUMO with RESCO's options. The delay of an
episode is RESCO's (``utils/readXML.py``): the mean of ``timeLoss + departDelay`` over the tripinfo
entries (unfinished vehicles included) and the vehicles never inserted (each delayed from its
departure time to the window's end).

Maps: any of RESCO's ``map_config.py`` with a folder in the checkout, every signal of the map (or the
map's ``lights``), its ``end_time`` and ``warmup``. Every episode runs the map's own ``.sumocfg`` and its
route file: on grid4x4 and arterial4x4 that is ``MAP_1.rou.xml`` for every episode, the route file the
project's ``resco:MAP`` scenario runs, where RESCO's ``main.py`` gives episode ``i`` ``MAP_i.rou.xml``
(both maps' route files come zipped in RESCO's repository: unzip them in the map's folder first).

SUMO: RESCO finds its binary with sumolib (``SUMO_BINARY``); this script sets it to ``--sumo-binary``
or to the ``sumo`` of ``PY``'s venv. RESCO seeds SUMO with ``--random``, so its episodes are not
reproducible; the fixed-time runs here get ``--seed S+i``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import xml.etree.ElementTree as ET

AGENTS = {"greedy": "MAXWAVE", "max-pressure": "MAXPRESSURE"}
MAX_DISTANCE = {"MAXWAVE": 50, "MAXPRESSURE": 200}  # RESCO's agent_config.py


def resco_delay(tripinfo: str, route_file: str, end_time: float) -> float:
    """RESCO's delay of one episode (its ``readXML.py`` formula, computed here).

    :param tripinfo: the episode's tripinfo file.
    :param route_file: the map's route file (for the vehicles never inserted).
    :param end_time: the window's end (s).
    """
    total, n, last_depart, last_id = 0.0, 0, 0.0, ""
    for el in ET.parse(tripinfo).getroot():
        if el.tag != "tripinfo":
            continue
        n += 1
        total += float(el.get("timeLoss")) + float(el.get("departDelay"))
        if float(el.get("depart")) > last_depart:
            last_depart, last_id = float(el.get("depart")), el.get("id")
    routes = [el for el in ET.parse(route_file).getroot() if el.tag in ("vehicle", "trip")]
    scheduled = {el.get("id"): float(el.get("depart")) for el in routes}
    last = scheduled.get(last_id)
    if last is None:
        raise ValueError(f"{tripinfo}: its last inserted vehicle {last_id!r} is not in {route_file}")
    never = [float(el.get("depart")) for el in routes if float(el.get("depart")) > last]
    total += sum(end_time - d for d in never)
    return total / (n + len(never))


def map_sumocfg(pkg: str, name: str, cfg: dict) -> str:
    """The ``.sumocfg`` every episode of a map runs (RESCO's own file in the map's folder).

    RESCO's ``map_config.py`` names it as the map's ``net`` on most maps. On grid4x4 and arterial4x4 it
    names the ``.net.xml`` and a ``route`` prefix instead, and RESCO's ``MultiSignal`` then runs episode
    ``i`` on ``MAP_i.rou.xml`` from the map's zip; here every episode runs the map's ``.sumocfg``, whose
    route file is ``MAP_1.rou.xml``, the one the project's ``resco:MAP`` scenario runs (envs/resco.py).

    :param pkg: the checkout's ``resco_benchmark`` folder.
    :param name: the map's name.
    :param cfg: the map's entry of RESCO's ``map_configs``.
    """
    if cfg["net"].endswith(".sumocfg"):
        return os.path.join(pkg, cfg["net"])
    return os.path.join(pkg, "environments", name, f"{name}.sumocfg")


def sumocfg_route(sumocfg: str) -> str:
    """The route file a ``.sumocfg`` names (its first), as an absolute path.

    :param sumocfg: the configuration file.
    """
    value = ET.parse(sumocfg).getroot().find("input/route-files").get("value")
    return os.path.join(os.path.dirname(os.path.abspath(sumocfg)), value.split(",")[0].strip())


def _worker(args: argparse.Namespace) -> None:
    """Under RESCO's venv: run the episodes and print their delays as JSON."""
    pkg = os.path.join(args.resco, "resco_benchmark")  # on PYTHONPATH, with the checkout (main's environment)
    from resco_benchmark.config.map_config import map_configs

    cfg = map_configs[args.map]
    net = map_sumocfg(pkg, args.map, cfg)
    route_file = sumocfg_route(net)
    if not os.path.exists(route_file):
        raise SystemExit(f"{args.map}: the route file {route_file} is missing (RESCO ships grid4x4's and arterial4x4's "
                         f"zipped: unzip the map's .zip in its folder)")
    log_dir = tempfile.mkdtemp(prefix="resco-run-") + os.sep
    delays = []
    if args.agent == "fixed":
        for i in range(args.episodes):
            path = os.path.join(log_dir, f"tripinfo_{i + 1}.xml")
            subprocess.run([os.environ["SUMO_BINARY"], "-c", net, "--seed", str(args.seed + i), "--time-to-teleport",
                            "-1", "--tripinfo-output", path, "--tripinfo-output.write-unfinished", "--no-step-log",
                            "True", "--no-warnings", "True"], check=True, stdout=subprocess.DEVNULL)
            delays.append(resco_delay(path, route_file, cfg["end_time"]))
    else:
        import resco_benchmark.rewards as rewards
        import resco_benchmark.states as states
        from resco_benchmark.agents.maxpressure import MAXPRESSURE
        from resco_benchmark.agents.maxwave import MAXWAVE
        from resco_benchmark.multi_signal import MultiSignal

        name = AGENTS[args.agent]
        alg = {"MAXWAVE": MAXWAVE, "MAXPRESSURE": MAXPRESSURE}[name]
        state = states.wave if name == "MAXWAVE" else states.mplight
        env = MultiSignal(f"{name}-tr0", args.map, net, state, rewards.wait, route=None,
                          step_length=cfg["step_length"], yellow_length=cfg["yellow_length"],
                          step_ratio=cfg["step_ratio"], end_time=cfg["end_time"], max_distance=MAX_DISTANCE[name],
                          lights=cfg["lights"], gui=False, log_dir=log_dir, libsumo=False, warmup=cfg["warmup"])
        obs_act = {k: [env.obs_shape[k], len(env.phases[k]) if k in env.phases else None] for k in env.obs_shape}
        agent = alg({"save_freq": 10**9, "log_dir": log_dir}, obs_act, args.map, 0)
        for _ in range(args.episodes):
            obs = env.reset()
            done = False
            while not done:
                obs, rew, done, info = env.step(agent.act(obs))
                agent.observe(obs, rew, done, info)
        env.close()  # SUMO writes the last episode's unfinished vehicles now
        folder = os.path.join(log_dir, env.connection_name)
        for i in range(args.episodes):
            delays.append(resco_delay(os.path.join(folder, f"tripinfo_{i + 1}.xml"), route_file, cfg["end_time"]))
    shutil.rmtree(log_dir, ignore_errors=True)  # the episodes' tripinfo files and RESCO's logs, read
    print("RESULT " + json.dumps({"map": args.map, "agent": args.agent, "delays": delays}))


class _Parser(argparse.ArgumentParser):
    """Bad input is one line on stderr and exit 2 (argparse's code, without its usage block)."""

    def error(self, message: str):
        print(f"{self.prog}: error: {message}", file=sys.stderr)
        sys.exit(2)


def main(argv: list[str] | None = None) -> int:
    p = _Parser(prog="python benchmarks/resco_agents.py", description=__doc__.split("\n\n")[0])
    p.add_argument("--resco", required=True, help="a checkout of Pi-Star-Lab/RESCO")
    p.add_argument("--python", required=True, help="the Python of a venv with RESCO's requirements")
    p.add_argument("--map", nargs="+", default=["cologne1", "ingolstadt1"])
    p.add_argument("--agent", nargs="+", default=["fixed", "greedy", "max-pressure"],
                   choices=["fixed", *AGENTS])
    p.add_argument("--episodes", type=int, default=3)
    p.add_argument("--seed", type=int, default=10000, help="fixed time: SUMO's --seed of episode i is S+i")
    p.add_argument("--sumo-binary", help="the sumo binary RESCO runs (default: the venv's)")
    p.add_argument("--json", action="store_true")
    p.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.worker:
        args.map, args.agent = args.map[0], args.agent[0]
        _worker(args)
        return 0
    if args.episodes < 1:
        p.error("--episodes must be >= 1")
    if not os.path.isfile(os.path.join(args.resco, "resco_benchmark", "config", "map_config.py")):
        p.error(f"--resco {args.resco}: not a RESCO checkout (no resco_benchmark/config/map_config.py)")
    if not os.path.isfile(args.python):
        p.error(f"--python {args.python}: no such file")
    for m in args.map:
        if not os.path.isdir(os.path.join(args.resco, "resco_benchmark", "environments", m)):
            p.error(f"--map {m}: no such map in {args.resco}/resco_benchmark/environments")
    binary = args.sumo_binary or os.path.join(os.path.dirname(args.python), "sumo")
    home = subprocess.run([args.python, "-c", "import importlib.util as u; print(u.find_spec('sumo').submodule_search_locations[0])"],
                          capture_output=True, text=True).stdout.strip()
    env = {**os.environ, "SUMO_BINARY": os.path.abspath(binary), "SUMO_HOME": home}  # RESCO's imports ask for SUMO_HOME
    resco = os.path.abspath(args.resco)  # RESCO imports itself both as resco_benchmark.* and by module name
    env["PYTHONPATH"] = os.pathsep.join([resco, os.path.join(resco, "resco_benchmark")])
    results = []
    for m in args.map:
        for a in args.agent:
            out = subprocess.run([args.python, os.path.abspath(__file__), "--worker", "--resco", resco, "--python",
                                  args.python, "--map", m, "--agent", a, "--episodes", str(args.episodes), "--seed",
                                  str(args.seed)], env=env, capture_output=True, text=True)
            line = [ln for ln in out.stdout.splitlines() if ln.startswith("RESULT ")]
            if out.returncode != 0 or not line:
                print(f"{m} {a}: failed\n{out.stderr[-2000:]}", file=sys.stderr)
                return 1
            r = json.loads(line[-1][7:])
            r["mean"] = sum(r["delays"]) / len(r["delays"])
            results.append(r)
            if not args.json:
                print(f"{m:12s} {a:13s} RESCO delay {r['mean']:7.2f} s  episodes {', '.join(f'{d:.2f}' for d in r['delays'])}",
                      flush=True)
    if args.json:
        print(json.dumps({"sumo_binary": env["SUMO_BINARY"], "results": results}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
