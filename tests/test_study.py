"""The paper's study on SUMO: every table runs, has the paper's shape, and the improved model wins."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from estimation.checks import InputError
from estimation.reproduce import DISCUSSION_MARKER, STUDY_TABLES, main, write_report
from estimation.sim import vc_scenario
from estimation.study import TABLES, Context, per_lmp, run
from estimation.tables import paper_tables

ROOT = Path(__file__).resolve().parents[1]
# the module's tests share ctx's simulations (two SUMO workers, the module's slowest part): on one xdist worker,
# they are simulated once (conftest)
pytestmark = pytest.mark.xdist_group("study")
PAPER_KEY = {"table2": "II", "table3": "III", "table4": "IV", "table5": "V", "table6": "VI", "table7": "VII",
             "table8": "VIII", "table9": "IX", "table10": "X"}


@pytest.fixture(scope="module")
def ctx(tmp_path_factory) -> Context:
    context = Context(samples=3, seed=0, cache_dir=str(tmp_path_factory.mktemp("simcache")), workers=2)
    context.prepare(STUDY_TABLES + ["figures"])
    return context


@pytest.mark.slow
@pytest.mark.parametrize("name", STUDY_TABLES)
def test_each_table_runs_with_the_paper_columns_and_rows(ctx, name):
    result = TABLES[name](ctx)
    rows = result["rows"]
    assert rows and all(len(r) == len(result["columns"]) for r in rows)
    if name == "ablation":
        assert {r[1] for r in rows} >= {"paper", "improved (default)"}
        return
    paper = paper_tables()[PAPER_KEY[name]]
    ours = [c for c in result["columns"] if not c.startswith(("improved_", "grid_"))]
    assert ours == paper["columns"]
    # every accuracy column is also scored on the 1 s grid (table IV has none: it gives intervals)
    accuracy = [c for c in ours[1:] if c not in ("v/c", "avg_interval_s", "max_interval_s")]
    assert [c for c in result["columns"] if c.startswith("grid_")] == [f"grid_{c}" for c in accuracy]
    ours = [c for c in result["columns"] if not c.startswith("improved_")]
    assert [c[len("improved_"):] for c in result["columns"] if c.startswith("improved_")] == [
        c for c in ours if f"improved_{c}" in result["columns"]]
    assert len(rows) == len(paper["rows"])
    key = 2 if ours[:2] == ["lmp", "v/c"] else 1
    assert sorted(str(r[:key]) for r in rows) == sorted(str(r[:key]) for r in paper["rows"])
    values = np.array([r[key:] for r in rows], dtype=float)
    if name == "table8":  # at v/c 0.1 a sample's instants can all find the approach empty: no RRMSE
        values = values[[r[1] != 0.1 for r in rows]]
    assert np.all(np.isfinite(values)) and np.all(values >= 0)


@pytest.mark.slow
def test_improved_beats_paper_on_a_fixed_small_scenario(ctx):
    sc = vc_scenario(400.0, 1.1, 0)
    lmps = (0.1, 0.5, 0.9)
    small = Context(samples=20, seed=0, cache_dir=ctx.cache_dir)
    probes, rho = small.probes(small.trips(sc), lmps, 1)
    paper = per_lmp(run(small, sc, probes, rho, sample_size=8), lmps, 20)
    improved = per_lmp(run(small, sc, probes, rho, "improved", sample_size=8), lmps, 20)
    for lmp, p, i in zip(lmps, paper, improved):
        assert i < p, f"LMP {lmp}: improved {i:.1f} % vs paper {p:.1f} %"
    assert improved[0] < 0.75 * paper[0]


@pytest.mark.slow
def test_fixed_intervals_without_probes_still_give_numbers(ctx):
    result = TABLES["table3"](ctx)  # the paper's NaN cells
    assert [r[0] for r in result["rows"]][-1] == "variable"
    assert all(math.isfinite(v) for r in result["rows"] for v in r[1:])


@pytest.mark.slow
def test_interval_lengths_shrink_as_lmp_grows(ctx):
    rows = TABLES["table4"](ctx)["rows"]
    means = [r[1] for r in rows]
    assert means == sorted(means, reverse=True)
    assert all(r[2] >= r[1] for r in rows)


@pytest.mark.slow
def test_cli_json_and_report_keep_the_discussion(ctx, tmp_path, capsys):
    assert main(["table9", "--samples", "2", "--json", "--cache-dir", ctx.cache_dir]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["table"] == "IX" and data["columns"] == [
        "lmp", "rrmse_pct", "rmse_veh", "grid_rrmse_pct", "grid_rmse_veh", "improved_rrmse_pct", "improved_rmse_veh",
        "improved_grid_rrmse_pct", "improved_grid_rmse_veh"]
    report = tmp_path / "reproduction.md"
    report.write_text(f"old tables\n{DISCUSSION_MARKER}\nour discussion\n")
    write_report([TABLES["table4"](ctx)], [], tmp_path, "cmd", {})
    text = report.read_text()
    assert "old tables" not in text and "## Table IV" in text and text.endswith("our discussion\n")


@pytest.mark.slow
def test_figures_are_written(ctx, tmp_path):
    from estimation.study import figures

    names = figures(ctx, tmp_path)
    assert len(names) == 4
    for name in names:
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("args,message", [(["table9", "--samples", "0"], "--samples: must be an integer >= 1"),
                                          (["table99"], "invalid choice")])
def test_bad_arguments_are_one_line_and_exit_2(args, message):
    proc = subprocess.run([sys.executable, "-m", "estimation.reproduce", *args], capture_output=True, text=True,
                          cwd=ROOT)
    assert proc.returncode == 2 and proc.stdout == ""
    assert len(proc.stderr.strip().splitlines()) == 1 and message in proc.stderr


def test_unmetered_arrivals_and_one_type_reach_the_scenarios_and_their_keys():
    metered, unmetered, one = Context(), Context(arrivals="unmetered"), Context(drivers="one")
    for table in ("table8", "table9", "table10"):
        assert all(sc.upstream_signal for sc in metered.scenarios(table))
        assert not any(sc.upstream_signal for sc in unmetered.scenarios(table))
        assert {sc.key() for sc in metered.scenarios(table)}.isdisjoint(sc.key() for sc in unmetered.scenarios(table))
    # the stand-in and the lengths keep the upstream signal their offset was chosen with
    assert all(sc.upstream_signal for t in ("table5", "table7") for sc in unmetered.scenarios(t))
    assert [sc.upstream_signal for sc in unmetered.scenarios("ablation")] == [False, True]
    assert all(sc.drivers is not None for sc in metered.scenarios("table7"))
    assert all(sc.drivers is None for t in ("table5", "table9") for sc in one.scenarios(t))
    assert "unmetered" in unmetered.describe() and "one vehicle type" in one.describe()
    with pytest.raises(InputError, match="arrivals"):
        Context(arrivals="free")


def test_bad_arrivals_option_is_one_line_and_exit_2():
    proc = subprocess.run([sys.executable, "-m", "estimation.reproduce", "table9", "--arrivals", "free"],
                          capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 2 and proc.stdout == "" and "invalid choice" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
