"""The docs check (train/docs_check.py, docs/numbers.toml) and the results registry (train/results.py,
results/index.toml): the committed docs agree with the committed results, and the check fails when a documented
number, a result or a generated table changes. No SUMO: it reads files only."""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import pytest

from estimation.checks import InputError
from train import docs_check, report, results

ROOT = Path(__file__).resolve().parents[1]


def copy_checkout(tmp_path: Path) -> Path:
    """The docs and results (without the policies) in a temporary checkout, to be broken there."""
    shutil.copytree(ROOT / "docs", tmp_path / "docs")
    shutil.copytree(ROOT / "results", tmp_path / "results", ignore=shutil.ignore_patterns("models", "cache"))
    shutil.copy(ROOT / "README.md", tmp_path / "README.md")
    return tmp_path


def check(root: Path) -> list[str]:
    registry = results.load(root)
    found, _, _ = docs_check.check(root, report.RENDERERS, registered={f for r in registry for f in r.files})
    return results.problems(registry, root) + found


def test_every_documented_number_matches_its_committed_result():
    assert check(ROOT) == []


def test_the_check_reads_every_kind_of_entry():
    entries, blocks = docs_check.load(ROOT)
    assert {b.render for b in blocks} >= {"file", "comparison", "reproduction"}
    assert {e.doc for e in entries} >= {"docs/comparison.md", "docs/resco.md", "docs/benchmarks.md", "docs/network.md",
                                        "docs/estimation-in-env.md", "docs/reproduction.md"}
    assert any(n.base is not None and not n.ratio for e in entries for n in e.numbers)  # a change in %
    assert any(n.ratio for e in entries for n in e.numbers) and any(n.scale != 1 for e in entries for n in e.numbers)


def replace_once(path: Path, old: str, new: str) -> None:
    text = path.read_text()
    assert text.count(old) >= 1, old
    path.write_text(text.replace(old, new, 1))


def test_a_changed_number_in_a_doc_fails_the_check(tmp_path):
    root = copy_checkout(tmp_path)
    replace_once(root / "docs/comparison.md", "second) gives 36.7 s", "second) gives 36.8 s")
    found = check(root)
    assert len(found) == 1 and "docs/comparison.md" in found[0] and "not in the doc" in found[0]


def test_a_result_with_its_interval_that_nothing_ties_fails_the_check(tmp_path):
    root = copy_checkout(tmp_path)
    doc = root / "docs/training.md"
    doc.write_text(doc.read_text() + "\nA new run gives 12.3 s [11.0, 13.6].\n\n| a | b |\n|---|---|\n| x | **7.5** | [7.1, 7.9] |\n")
    found = check(root)
    assert found[:2] == [f"docs/training.md: {x!r} is a result no snippet of docs/numbers.toml ties to its committed file"
                         for x in ("12.3 s [11.0, 13.6]", "7.5** | [7.1, 7.9]")]
    assert len(found) == 3 and "the table row '| x | **7.5** | [7.1, 7.9] |'" in found[2]  # the row check too


def test_an_interval_in_a_code_fence_or_inside_a_snippet_is_not_a_result_of_its_own():
    snippet = "max pressure gives 41.7 s [40.5, 42.9],\nits best"
    doc = "```sh\necho 3.0 [1.0, 2.0]\n```\nHere max pressure gives 41.7 s\n[40.5, 42.9], its best. Then 5 [4, 6]."
    assert docs_check.unbacked(doc, [snippet]) == ["5 [4, 6]"]
    assert docs_check.unbacked(doc, []) == ["41.7 s [40.5, 42.9]", "5 [4, 6]"]


def test_a_table_row_of_figures_that_nothing_ties_fails_the_check(tmp_path):
    root = copy_checkout(tmp_path)
    doc = root / "docs/training.md"
    doc.write_text(doc.read_text() + "\n| run | delay (s) |\n|---|---|\n| seed 0 | 44.2 |\n| `--lmp 0.3` | none |\n")
    found = check(root)
    assert len(found) == 1 and "docs/training.md: the table row '| seed 0 | 44.2 |'" in found[0]
    manifest = root / "docs/numbers.toml"
    manifest.write_text(manifest.read_text() + '\n[[exempt]]\ndoc = "docs/training.md"\ntext = "| seed 0 |"\nwhy = "a test"\n')
    assert check(root) == []


def test_a_header_a_separator_or_a_setting_in_code_is_not_a_row_of_figures():
    doc = "| LMP 0.3 | 0.9 |\n|---|---|\n| `0.5` | a |\n| x | 1.5 |\n```\n| 2.5 | y |\n```\n"
    assert docs_check.untied_rows(doc, []) == ["| x | 1.5 |"]
    assert docs_check.untied_rows(doc, ["| x | 1.5 |"]) == []
    assert docs_check.untied_rows(doc, ["1.5"]) == []  # a snippet inside the row ties it


def test_an_exemption_needs_its_reason(tmp_path):
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs/numbers.toml").write_text('[[exempt]]\ndoc = "docs/a.md"\ntext = "| x |"\n')
    with pytest.raises(InputError, match="exempt 1: needs doc, text and why"):
        docs_check.exemptions(tmp_path)


def test_the_controllers_table_is_rendered_from_its_study(tmp_path):
    root = copy_checkout(tmp_path)
    path = root / "results/controllers/heldout.json"
    data = json.loads(path.read_text())
    row = next(r for r in data["studies"][0]["rows"] if r["controller"] == "stop-bar-greedy" and r["observation"] == "true")
    row["mean_delay_s"] += 0.1
    path.write_text(json.dumps(data))
    found = check(root)
    assert found and all("docs/comparison.md" in line for line in found)
    assert any("results/controllers/heldout.json rendered by 'controllers'" in line for line in found)


def test_a_changed_number_in_the_generated_part_of_a_doc_fails_the_check(tmp_path):
    root = copy_checkout(tmp_path)
    replace_once(root / "docs/comparison.md", "| 36.7 [35.5, 37.9] |", "| 36.7 [35.4, 37.9] |")
    found = check(root)
    assert len(found) == 1 and "does not hold results/comparison.md" in found[0] and "36.7 [35.5, 37.9]" in found[0]


def test_a_changed_result_fails_the_check_on_its_numbers_and_its_table(tmp_path):
    root = copy_checkout(tmp_path)
    path = root / "results/comparison.json"
    data = json.loads(path.read_text())
    actuated = next(g for g in data["groups"] if g["controller"] == "actuated")
    actuated["figures"]["mean_delay_s"]["mean"] = 36.81
    path.write_text(json.dumps(data))
    found = check(root)
    assert any("writes 36.7" in f and "gives 36.8" in f for f in found)
    assert any("+22.1" in f and "gives +21.8" in f for f in found)  # PPO's change over actuated, in %
    assert any(f.startswith("results/comparison.md: does not hold results/comparison.json") for f in found)


def test_a_file_no_command_makes_fails_the_check(tmp_path):
    root = copy_checkout(tmp_path)
    (root / "results/stray.json").write_text("{}")
    assert check(root) == ["results/stray.json: committed but in no entry of results/index.toml"]


def test_the_readme_of_results_is_the_registrys(tmp_path):
    root = copy_checkout(tmp_path)
    replace_once(root / "results/README.md", "## comparison", "## Comparison")
    assert [f.split(":")[0] for f in check(root)] == ["results/README.md"]


def test_a_key_that_leads_nowhere_says_where():
    data = {"groups": [{"controller": "a", "x": 1}, {"controller": "a", "x": 2}, {"controller": "b", "x": 3}]}
    assert docs_check.lookup(data, ("groups", {"controller": "b"}, "x")) == 3
    assert docs_check.lookup(data, ("groups", -1, "x")) == 3
    with pytest.raises(KeyError, match="2 elements match"):
        docs_check.lookup(data, ("groups", {"controller": "a"}, "x"))
    with pytest.raises(KeyError, match=r"groups.0.y: not there"):
        docs_check.lookup(data, ("groups", 0, "y"))


def test_a_number_is_found_whole_and_formatted_as_the_doc_writes_it():
    assert docs_check.contains_number("gives 42.75 s", "42.75") and docs_check.contains_number("(+7.8 %)", "+7.8")
    assert not docs_check.contains_number("gives 42.75 s", "2.75") and not docs_check.contains_number("42.75", "42.7")
    n = docs_check.Number("+22.1", ("a",), "+.1f", base=("b",))
    assert docs_check.formatted({"a": 44.81, "b": 36.7}, n) == "+22.1"
    assert docs_check.formatted({"a": 3.93, "b": 5.26}, docs_check.Number("0.747", ("a",), ".3f", ("b",), ratio=True)) == "0.747"
    with pytest.raises(KeyError, match="not a number"):
        docs_check.formatted({"a": None, "b": 1.0}, docs_check.Number("1", ("a",), ".1f"))


def test_a_number_missing_from_its_own_snippet_is_a_manifest_problem(tmp_path):
    (tmp_path / "docs").mkdir()
    (tmp_path / "r.json").write_text('{"v": 1.25}')
    (tmp_path / "docs/d.md").write_text("It gives 1.2 s\nand more.\n")
    (tmp_path / "docs/numbers.toml").write_text(
        '[[number]]\ndoc = "docs/d.md"\ntext = "It gives 1.2 s and"\njson = "r.json"\n'
        'values = [["1.2", "v", ".1f"], ["1.3", "v", ".1f"]]\n')
    found, notes, checked = docs_check.check(tmp_path)
    assert checked == 2 and notes == []
    assert found == ["docs/numbers.toml: 1.3 is not in the text 'It gives 1.2 s and'",
                     "docs/d.md: writes 1.3 in 'It gives 1.2 s and'; r.json gives 1.2"]


def test_a_malformed_manifest_is_one_error(tmp_path):
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs/numbers.toml").write_text('[[number]]\ndoc = "x"\n')
    with pytest.raises(InputError, match="needs doc, text, json and values"):
        docs_check.load(tmp_path)


def test_the_registry_names_each_result_once_with_its_command():
    registry = results.load(ROOT)
    assert len({r.name for r in registry}) == len(registry)
    assert all(c.split()[0] == "python" for r in registry for c in r.commands)
    assert [r.name for r in results.select(registry, ["all"])] == [r.name for r in registry if r.kind == "study"]
    with pytest.raises(InputError, match="unknown result 'nope'"):
        results.select(registry, ["nope"])


def test_a_command_s_output_is_stored_and_a_failed_one_stores_nothing(tmp_path):
    code = "import json; [print(json.dumps({'table': t})) for t in 'ab']"
    ok = results.Result("x", (f'python -c "{code}"', "python -c \"print('{}')\""), ("out/x.json",), stdout="out/x.json")
    results.run(ok, tmp_path, log=lambda line: None)
    assert json.loads((tmp_path / "out/x.json").read_text()) == [{"table": "a"}, {"table": "b"}, {}]
    bad = results.Result("y", ('python -c "raise SystemExit(3)"',), ("out/y.json",), stdout="out/y.json")
    with pytest.raises(InputError, match="exited with status 3"):
        results.run(bad, tmp_path, log=lambda line: None)
    assert not (tmp_path / "out/y.json").exists()
    assert results.argv("python -m x") == [sys.executable, "-m", "x"]


def test_the_command_line(capsys):
    assert report.main(["nope"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "unknown result 'nope'" in err
    assert report.main([]) == 2
    capsys.readouterr()
    assert report.main(["--list"]) == 0
    assert "comparison" in capsys.readouterr().out
    assert report.main(["--check"]) == 0
    assert "docs check:" in capsys.readouterr().out


def test_the_counts_caption_renders_the_same_from_the_trace_and_from_its_json():
    trace = {"seed": 1, "lmps": {0.1: {"true_counts": [[4, 2]], "estimated": {"paper": [[1, 2]], "trajectory": [[4, 1]]}},
                                 0.3: {"true_counts": [[4, 2]], "estimated": {"paper": [[4, 2]], "trajectory": [[3, 2]]}}}}
    rmses = report.trace_rmses(trace)
    stored = json.loads(json.dumps({m: {f"{lmp:g}": v for lmp, v in r.items()} for m, r in rmses.items()}))
    text = report.rmse_text(rmses)
    assert text == report.rmse_text(stored)
    assert text == "RMSE over every approach and decision, paper / trajectory model: LMP 0.1: 2.12 / 0.71 veh, " \
                   "LMP 0.3: 0.00 / 0.71 veh."
