"""Docs that cannot drift: every measured number of README.md, examples/README.md and docs/design.md is rendered
from a results file (``docs/results/*.json``, written by a script in ``benchmarks/``), and the prose around the
rendered blocks quotes none.

(a) Every block ``<!-- results: NAME -->`` … ``<!-- /results -->`` equals, byte for byte, what
    ``benchmarks/publish.py`` renders from the results files (``python benchmarks/publish.py --render`` rewrites
    them after a new run).
(b) Outside the blocks, fenced code and inline code spans, no *measured-looking* number:

    * a decimal number with three or more significant digits (``0.3726``, ``2.09``, ``1.15``);
    * a number in scientific notation whose mantissa is not 1 (``7.6e-5``, ``3·10⁵``; ``1e-9`` is a tolerance);
    * a ratio written with × against the number: ``14×``, ``1.15×``, ``×0.67`` (a spaced ``3 × 20`` is a
      product of settings);
    * a percentage with a decimal point or a range (``0.2 %``, ``2–38 %``); whole percentages are left to
      settings (``±20 %`` masses);
    * a duration with a decimal point or a range (``0.8 s``, ``5–7 minutes``, ``1.4 µs``).

    Section numbers (``§2.7``, headings) are not numbers. :data:`ALLOWED` lists the few phrases that match and
    are not measured (settings, the paper's printed values, analytic constants), each with its reason;
    :data:`PINNED` the computed facts that a test pins (the test checks that the pinning test still holds the
    value). Integers without × or % are not checked: they are mostly settings, counts and equation numbers.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

import publish  # noqa: E402

DOCS = publish.DOCS

#: Phrases that look measured and are not: removed from the prose before it is scanned.
ALLOWED = {
    "5.2152 / 10.0253": "the paper's Table 1, CTC (printed, not measured)",
    "3.5464 / 6.8693": "the paper's Table 1, proposed controller (printed)",
    "1.2× length": "the paper's actual arm (setting)",
    "2× mass": "the paper's actual arm (setting)",
    "2×-mass": "the paper's actual arm (setting)",
    "ρ² = 0.16 + 2 = 2.16": "(31) evaluated for γ = 0.4, E_b = [1, 1] (arithmetic)",
    "×1.1": "the cover's factor for the states between the samples (setting)",
    "10× the default CTC": "the tuning cap (setting)",
    "damping 0.5 % per rad/s": "the assumed viscous damping of the unmodelled joints (setting)",
    "9.81 m/s²": "Pinocchio's default gravity (setting)",
    "≈ 2.09 1/s": "CTC's slow root of s² + 50s + 100 (analytic; 2.087 is pinned)",
    "T = 5–30 s": "the horizons the reproduction tries (settings)",
}

#: Computed facts (no run: linear algebra on the printed data) that a test pins, with that test's file.
PINNED = {
    "211.76": "tests/test_design.py",
    "16.22": "tests/test_design.py",
    "47.91": "tests/test_design.py",
    "0.18767": "tests/test_design.py",
    "0.46852": "tests/test_design.py",
    "2.087": "tests/test_controller.py",
}

_DEC = r"\d+(?:\.\d+)?"
RULES = {
    "decimal of 3+ significant digits": re.compile(r"(?<![\w.])\d*\.\d+(?![\w.])"),
    "scientific notation": re.compile(r"(?<![\w.])(?!1(?![\d.]))\d+(?:\.\d+)?(?:e[-+]?\d+\b|\s?·\s?10[⁻⁰¹²³⁴⁵⁶⁷⁸⁹]+)"),
    "ratio with ×": re.compile(rf"(?<![\w.]){_DEC}×|×{_DEC}(?![\w.])"),
    "percentage with a decimal or a range": re.compile(rf"(?<![\w.])(?:\d+\.\d+|{_DEC}\s?[–-]\s?{_DEC})\s?%"),
    "duration with a decimal or a range": re.compile(
        rf"(?<![\w.])(?:\d+\.\d+|{_DEC}\s?[–-]\s?{_DEC})\s?(?:s|ms|µs|min|minutes|hours?)(?![\w/²])"),
}


def significant(token: str) -> int:
    return len(token.replace(".", "").lstrip("0"))


def prose(text: str) -> str:
    """The hand-written part of a document: no blocks, code, comments, link targets or section numbers."""
    text = publish.MARK.sub("", text)
    text = re.sub(r"^```.*?^```", "", text, flags=re.S | re.M)
    text = re.sub(r"<!--.*?-->", "", text, flags=re.S)
    text = re.sub(r"`[^`\n]*`", "", text)
    text = re.sub(r"\]\([^)]*\)", "]", text)
    text = re.sub(r"^#+\s+[\d.]+", "", text, flags=re.M)
    text = re.sub(r"§\d+(?:\.\d+)*", "§", text)
    for phrase in ALLOWED:
        text = text.replace(phrase, " ")
    for value in PINNED:
        text = re.sub(rf"(?<![\w.]){re.escape(value)}(?![\w.])", " ", text)
    return text


def measured_numbers(text: str) -> list[tuple[int, str, str]]:
    """(line, rule, excerpt) of every measured-looking number in the prose of ``text``."""
    hits = []
    for lineno, line in enumerate(prose(text).splitlines(), 1):
        for rule, rx in RULES.items():
            for m in rx.finditer(line):
                if rule.startswith("decimal") and significant(m.group()) < 3:
                    continue
                hits.append((lineno, rule, line[max(0, m.start() - 30):m.end() + 10].strip()))
    return hits


@pytest.mark.parametrize("doc", DOCS)
def test_every_block_is_rendered_from_the_results(doc):
    text = (ROOT / doc).read_text(encoding="utf-8")
    found = publish.blocks(text)
    if doc != "examples/README.md" or found:
        assert found, f"{doc} has no results block"
    for name, body, _ in found:
        assert name in publish.BLOCKS, f"{doc}: unknown block {name!r}"
        assert body == publish.render(name), (
            f"{doc}: block {name!r} differs from docs/results; run `python benchmarks/publish.py --render`")


@pytest.mark.parametrize("doc", DOCS)
def test_no_measured_number_outside_the_blocks(doc):
    hits = measured_numbers((ROOT / doc).read_text(encoding="utf-8"))
    assert not hits, f"{doc}: measured-looking numbers in hand-written prose (move them into a results block):\n" + \
        "\n".join(f"  [{rule}] …{ex}…" for _, rule, ex in hits)


def test_markers_are_balanced():
    for doc in DOCS:
        text = (ROOT / doc).read_text(encoding="utf-8")
        assert text.count("<!-- results: ") == len(publish.blocks(text)) == text.count("<!-- /results -->"), doc


@pytest.mark.parametrize("value", sorted(PINNED))
def test_pinned_values_are_pinned(value):
    assert value in (ROOT / PINNED[value]).read_text(encoding="utf-8"), f"{value} is no longer in {PINNED[value]}"


def test_results_files_carry_their_provenance():
    for path in sorted(publish._results.RESULTS.glob("*.json")):
        prov = publish._results.load(path.stem)["provenance"]
        for key in ("command", "commit", "date", "python", "pinocchio", "cores"):
            assert prov.get(key) not in (None, "", "unknown"), (path.name, key)


def test_the_check_can_fail():
    """An altered digit in a block, or a stray measured number in prose, is caught."""
    doc = (ROOT / "README.md").read_text(encoding="utf-8")
    name, body, (a, b) = publish.blocks(doc)[0]
    i = next(k for k, ch in enumerate(body) if ch.isdigit())
    altered = body[:i] + str((int(body[i]) + 1) % 10) + body[i + 1:]
    assert altered != publish.render(name)
    assert measured_numbers("Some prose: it reached 0.3726 rad.\n")
    assert measured_numbers("It cuts the error 14× here, at ×0.67 and 3·10⁵ N·m/s, or 7.6e-5 rad.\n")
    assert measured_numbers("Within 0.2 % of it, in 0.8 s.\n")
    assert not measured_numbers("A 1 ms period, T = 10 s, masses ±20 %, 3 × 20 trials, to 1e-9, (17) and §2.7.\n")


def test_provenance_names_changed_files_whole(tmp_path, monkeypatch):
    """A real repository with a changed tracked file: its path comes whole (the old status parse, stripped, lost
    the first path's first letter), and a changed results file is an output, not a change to the code."""
    import subprocess

    def git(*args):
        subprocess.run(["git", "-C", str(tmp_path), *args], check=True, capture_output=True)

    git("init", "-q")
    (tmp_path / "docs" / "results").mkdir(parents=True)
    (tmp_path / "bench.py").write_text("a\n")
    (tmp_path / "docs" / "results" / "x.json").write_text("{}\n")
    git("add", ".")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "x")
    (tmp_path / "bench.py").write_text("b\n")
    (tmp_path / "docs" / "results" / "x.json").write_text("{ }\n")
    monkeypatch.setattr(publish._results, "ROOT", tmp_path)
    prov = publish._results.provenance("python bench.py")
    assert prov["changed_files"] == ["bench.py"] and prov["uncommitted_changes"] is True
    (tmp_path / "bench.py").write_text("a\n")
    assert publish._results.provenance("python bench.py")["uncommitted_changes"] is False
