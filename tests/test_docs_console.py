"""The console blocks of README.md and docs/*.md show what the commands print: every block that
shows output names how it is made (a `<!-- console: ... -->` marker), and the cheap ones are
rerun here (`docs/gen_console.py --check`: the shipped models, one thread, fixed seeds).

A failure here means a change moved a figure the docs print: run `python docs/gen_console.py`
(and `--slow` when the tutorial's training changed) and commit the pages with the change."""

from __future__ import annotations

import importlib.util
import sys

import pytest

from helpers.paths import REPO


def _load():
    """docs/gen_console.py, registered as a module (its dataclasses look themselves up)."""
    spec = importlib.util.spec_from_file_location("gen_console", REPO / "docs" / "gen_console.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("gen_console", mod)
    spec.loader.exec_module(mod)
    return mod


gen = _load()


def _page(text: str):
    page, unmarked = gen.parse("README.md", text)
    assert unmarked == []
    return page


def test_every_block_showing_output_has_a_marker():
    missing, runs = [], 0
    for path in gen.PAGES:
        page, unmarked = gen.parse(path)  # a malformed marker raises here
        missing += unmarked
        runs += sum(b.kind == "run" and not b.slow for b in page.blocks)
    assert missing == [], f"console blocks without a marker (docs/gen_console.py): {missing}"
    assert runs >= 5  # the README's session and the tutorial's quick steps are checked below


def test_an_unmarked_console_block_is_found():
    _, unmarked = gen.parse("x.md", "text\n```console\n$ smnet devices\nthermal\n```\n")
    assert unmarked == ["x.md:2"]
    _, unmarked = gen.parse("x.md", "```bash\nsmnet simulate thermal -o raw.h5\n```\n")
    assert unmarked == []  # a command to type, no output shown


def test_timings_are_masked_and_figures_compared_to_their_digits():
    b = gen.Block("x.md", "", "run", 0, 0, [], rtol=1e-3)
    assert gen.same_line("wrote a.h5 in 0.1 s (31.7+3.0 s)", "wrote a.h5 in 2.5 s (9+1 s)", 0, 0)
    assert gen.same_line("(1.9 min trained)", "(2.7 min trained)", 0, 0)
    assert not gen.same_line("600 samples", "601 samples", 0, 0)
    assert not gen.same_line("R2 0.3303", "R2 0.3304", 0, 0)
    assert gen.same_line("R2 0.3303", "R2 0.3304", 1e-3, 0)
    assert not gen.same_line("c000 0.5", "c001 0.5", 1, 1)  # a name is text, not a number
    shown = ["a,b", "1,2", "..."]
    assert gen._plain(shown, ["a,b", "1,2", "3,4"], b) == shown
    assert gen._plain(shown, ["a,c", "1,2", "3,4"], b) == ["a,c", "1,2", "..."]


def test_an_abbreviated_json_document_is_checked_and_rewritten_key_by_key():
    b = gen.Block("x.md", "", "run", 0, 0, [], json=True)
    shown = ["log line", "{", '  "n": 3, "r": {"chamfer": 0.001468, "time_s": 0.16}', "}"]
    printed = ["log line", '{"n": 3, "model": "m", "r": {"chamfer": 0.00143178, "time_s": 9.9}}']
    new, missing = gen._excerpt(shown, printed, b)
    assert missing == []
    assert new == ["log line", "{", '  "n": 3, "r": {"chamfer": 0.001432, "time_s": 0.16}', "}"]
    assert gen._excerpt(new, printed, b)[0] == new  # current: unchanged
    _, missing = gen._excerpt(['{"gone": 1}'], printed, b)
    assert missing and "gone" in missing[0]


def test_a_page_is_rerun_in_order_in_one_folder():
    page = _page(
        "<!-- console: run -->\n```console\n$ echo 42 > n.txt; echo made in 0.2 s\nold\n```\n"
        "<!-- console: run slow -->\n```console\n$ echo never\n```\n"
        "<!-- console: run -->\n```console\n$ cat n.txt; ls -d examples\n41\nexamples\n```\n"
    )
    text, problems = gen.refresh(page, slow=False, log=lambda m: None)
    assert problems == []
    assert text.split("\n")[3] == "made in 0.2 s"
    assert "$ echo never\n```" in text  # a slow block is left as it is
    assert "$ cat n.txt; ls -d examples\n42\nexamples\n" in text


def test_cheap_console_blocks_are_current(capsys):
    """README's session and the tutorial's quick steps, rerun (about 15 s of CPU)."""
    code = gen.main(["--check"])  # every page; only README and the tutorial run commands
    out = capsys.readouterr().out
    if code:
        pytest.fail(f"stale console blocks: run python docs/gen_console.py\n{out}")
