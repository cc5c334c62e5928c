"""The README stays short and its examples run: at most 150 lines, sentences of at most 25 words on average and
none over 40, the sample trips file it names ships in the repo, and its `estimate` commands on it exit 0.

A sentence is prose only: fenced code, tables, headings and HTML comments are left out, a code span or a link
counts as one word, and a sentence ends at ``.``, ``!`` or ``?`` followed by a capital, a code span or a bracket.
"""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
SAMPLE = "examples/trips-74m.csv"
MAX_LINES, MAX_MEAN_WORDS, MAX_WORDS = 150, 25, 40


def prose(text: str) -> str:
    """The README without its fenced code, tables, headings, comments and pictures."""
    kept, fenced = [], False
    for line in text.splitlines():
        stripped = line.lstrip()
        if stripped.startswith("```"):
            fenced = not fenced
            continue
        if fenced or stripped.startswith(("|", "#", "<!--", "![")):
            continue
        kept.append(line)
    return "\n".join(kept)


def sentences(text: str) -> list[str]:
    """Each sentence of the prose, whitespace collapsed; every list item starts a new one."""
    body = re.sub(r"`[^`]*`", "CODE", prose(text))
    body = re.sub(r"\[([^\]]*)\]\([^)]*\)", "LINK", body)
    found = []
    for block in re.split(r"\n\s*\n|\n(?=\s*(?:[-*]|\d+\.) )", body):
        block = re.sub(r"^(?:[-*]|\d+\.) ", "", " ".join(block.split()))
        found += [s for s in re.split(r"(?<=[.!?])\s+(?=[A-Z*(\[]|CODE|LINK)", block) if s.strip()]
    return found


def fenced(text: str, language: str) -> list[str]:
    """The contents of the README's code blocks in one language."""
    return re.findall(rf"```{language}\n(.*?)```", text, flags=re.S)


def estimate_commands(text: str) -> list[str]:
    return [line.strip() for block in fenced(text, "sh") for line in block.splitlines()
            if line.strip().startswith(f"python -m estimation estimate {SAMPLE}")]


def test_sentence_counter_splits_sentences_and_list_items():
    text = "One two three. Four `five six` seven!\n\n- Item one.\n- Item two. [A link](x.md) ends it.\n"
    assert [len(s.split()) for s in sentences(text)] == [3, 3, 2, 2, 3]


def test_readme_is_short_and_its_sentences_are_too():
    text = README.read_text()
    assert len(text.splitlines()) <= MAX_LINES
    words = {s: len(s.split()) for s in sentences(text)}
    assert sum(words.values()) / len(words) <= MAX_MEAN_WORDS
    assert [s for s, n in words.items() if n > MAX_WORDS] == []


def test_readme_sample_file_ships_and_its_estimate_commands_run(tmp_path):
    text = README.read_text()
    assert (ROOT / SAMPLE).is_file() and SAMPLE in text
    header = (ROOT / SAMPLE).read_text().splitlines()[0]
    assert header == "vehicle_id,entry_time,exit_time,middle_time" and f"`{header}`" in text
    commands = estimate_commands(text)
    assert len(commands) == 2
    for command in commands:
        args = shlex.split(command)[1:]
        args[args.index(SAMPLE)] = str(ROOT / SAMPLE)  # the command as written, run from a scratch folder
        proc = subprocess.run([sys.executable, *args], capture_output=True, text=True, cwd=tmp_path, timeout=120)
        assert proc.returncode == 0, proc.stderr[-2000:]
        assert "RRMSE" in proc.stdout
    assert (tmp_path / "est.csv").is_file()  # the second command's --out


def test_readme_sample_command_is_the_one_that_made_the_sample():
    text = README.read_text()
    made = re.search(r"`(python -m estimation\.sim simulate [^`]*)`", text)
    assert made and f"--out {SAMPLE}" in made.group(1)


@pytest.mark.slow
def test_readme_environment_loop_runs(tmp_path):
    (snippet,) = fenced(README.read_text(), "python")
    assert 'gym.make("ProbeCountIntersection-v0"' in snippet
    proc = subprocess.run([sys.executable, "-c", snippet], capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
