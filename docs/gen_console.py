"""Regenerate, or check, the console blocks of README.md and docs/*.md: the output they show is
what the commands print, so a change that moves a figure updates the docs in the same commit.

    python docs/gen_console.py                  # rerun the cheap blocks, rewrite the stale ones
    python docs/gen_console.py --slow           # every run block (the tutorial's training: minutes)
    python docs/gen_console.py --check [FILE]   # exit 1 with a diff if a cheap block is stale

A console block (```console, `$ ` before each command, its output below it) carries a marker, an
HTML comment on the line before the fence:

    <!-- console: run -->             cheap: run here and by tests/test_docs_console.py
    <!-- console: run slow -->        run with --slow only (training, benchmarks)
    <!-- console: from COMMAND -->    produced elsewhere (a GPU, a cluster): COMMAND says how

Options after `run`: `rtol=R` and `atol=A`, how far a number may move where the platform or the
timing matter (the figure as printed is compared, to its digits); `json`, for a command whose
JSON document the block abbreviates: the keys it shows are checked, and rewritten, in place.
Timings ("in 0.3 s", "1.9 min", `"time_s": 0.16`) are never compared, and a line `...` ends
what is shown of an output. A file's run blocks share one fresh folder, in order, with a link to
the repository's examples/; `<!-- console-folder: /tmp/smnet-tutorial -->` anywhere in the file
names that folder as the page shows it. Commands run with one thread, unbuffered, 100 columns;
a page edited while they run keeps its edits (each block is found again before it is written).
"""

from __future__ import annotations

import argparse
import difflib
import json
import os
import re
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PAGES = ["README.md", *sorted(str(p.relative_to(ROOT)) for p in (ROOT / "docs").glob("*.md"))]

MARKER = re.compile(r"^<!--\s*console:\s*(run|from)\b(.*?)-->\s*$")
FOLDER = re.compile(r"^<!--\s*console-folder:\s*(\S+)\s*-->\s*$", re.M)
FENCE = re.compile(r"^```(\S*)\s*$")
# a number as printed, not the digits of a word (c000, R2, trial_00055)
NUM = re.compile(r"(?<![\w.])[-+]?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?(?![\w.])")
TIME = re.compile(r"\d+(?:\.\d+)?(?:\+\d+(?:\.\d+)?)?(?= (?:s|min)\b)")  # 0.3 s, (31.7+3.0 s)
TIME_KEY = re.compile(r'("(?:\w+_s|seconds)":\s*)-?[\d.]+(?:[eE][-+]?\d+)?')
PAIR = re.compile(r'"(\w+)":\s*(-?\d[\d.]*(?:[eE][-+]?\d+)?|true|false|null|"[^"]*")')
ELIDED = "..."


@dataclass
class Block:
    path: str
    marker: str  # the comment line
    kind: str  # run | from
    start: int  # index of the first body line
    end: int  # index of the closing fence
    body: list[str]
    slow: bool = False
    json: bool = False
    rtol: float = 0.0
    atol: float = 0.0

    @property
    def where(self) -> str:
        return f"{self.path}:{self.start}"


@dataclass
class Page:
    path: str
    lines: list[str]
    blocks: list[Block] = field(default_factory=list)
    folder: str | None = None


class MarkerError(ValueError):
    pass


def shows_output(info: str, body: list[str]) -> bool:
    """A block that shows what a command printed: a console block, or `$ ` lines with output."""
    if info == "console":
        return True
    prompts = [i for i, ln in enumerate(body) if ln.startswith("$ ")]
    return any(i + 1 < len(body) and not body[i + 1].startswith("$ ") for i in prompts)


def parse(path: str, text: str | None = None) -> tuple[Page, list[str]]:
    """The page's marked blocks, and where an output-showing block lacks a marker."""
    text = (ROOT / path).read_text(encoding="utf-8") if text is None else text
    lines = text.split("\n")
    page, unmarked = Page(path, lines), []
    m = FOLDER.search(text)
    page.folder = m.group(1) if m else None
    i = 0
    while i < len(lines):
        f = FENCE.match(lines[i])
        if not f:
            i += 1
            continue
        j = i + 1
        while j < len(lines) and not lines[j].startswith("```"):
            j += 1
        body, prev = lines[i + 1 : j], lines[i - 1] if i else ""
        mk = MARKER.match(prev)
        if mk:
            page.blocks.append(_block(path, prev, mk, i + 1, j, body))
        elif shows_output(f.group(1), body):
            unmarked.append(f"{path}:{i + 1}")
        i = j + 1
    return page, unmarked


def _block(path, line, m, start, end, body) -> Block:
    b = Block(path, line, m.group(1), start, end, body)
    if b.kind == "from":
        if not m.group(2).strip():
            raise MarkerError(f"{path}:{start}: `console: from` needs the command that makes it")
        return b
    for word in m.group(2).split():
        key, _, value = word.partition("=")
        if key == "slow":
            b.slow = True
        elif key == "json":
            b.json = True
        elif key in ("rtol", "atol") and value:
            setattr(b, key, float(value))
        else:
            raise MarkerError(f"{path}:{start}: unknown marker option {word!r}")
    if not any(ln.startswith("$ ") for ln in body):
        raise MarkerError(f"{path}:{start}: a run block needs `$ ` commands")
    return b


def segments(body: list[str]) -> list[tuple[str, list[str]]]:
    """(command, the output lines shown below it)."""
    out: list[tuple[str, list[str]]] = []
    for ln in body:
        if ln.startswith("$ "):
            out.append((ln[2:], []))
        elif out:
            out[-1][1].append(ln)
    return out


# ---------------------------------------------------------------------------------------------
# comparing what a page shows with what the command printed
def _masked(line: str) -> str:
    return TIME_KEY.sub(r"\1<t>", TIME.sub("<t>", line))


def _close(a: str, b: str, rtol: float, atol: float) -> bool:
    if a == b:
        return True
    x, y = float(a), float(b)
    return abs(x - y) <= atol + rtol * max(abs(x), abs(y))


def same_line(shown: str, printed: str, rtol: float, atol: float) -> bool:
    a, b = _masked(shown.rstrip()), _masked(printed.rstrip())
    if a == b:
        return True
    pa, pb = NUM.split(a), NUM.split(b)
    na, nb = NUM.findall(a), NUM.findall(b)
    return pa == pb and all(_close(x, y, rtol, atol) for x, y in zip(na, nb, strict=True))


def _plain(shown: list[str], printed: list[str], b: Block) -> list[str]:
    """What the page should show: itself where it is current (timings and tolerances aside),
    else the printed lines, cut where the page cuts them (`...`)."""
    cut = shown.index(ELIDED) if ELIDED in shown else None
    want = printed if cut is None else printed[:cut] + ([ELIDED] if len(printed) > cut else [])
    head = shown if cut is None else shown[: cut + 1]
    if len(head) == len(want) and all(
        s == w or same_line(s, w, b.rtol, b.atol) for s, w in zip(head, want, strict=True)
    ):
        return shown
    return want


def _doc_start(lines: list[str]) -> int | None:
    return next((i for i, ln in enumerate(lines) if ln.startswith(("{", "["))), None)


def _leaves(obj, out: list[tuple[str, object]], key: str = "") -> list[tuple[str, object]]:
    """(key, scalar) of a JSON document, in document order."""
    if isinstance(obj, dict):
        for k, v in obj.items():
            _leaves(v, out, k)
    elif isinstance(obj, list):
        for v in obj:
            _leaves(v, out, key)
    else:
        out.append((key, obj))
    return out


def _as_shown(value: object, shown: str) -> str:
    """`value` printed the way the page prints its figure (its decimals, or e-notation)."""
    if isinstance(value, bool) or value is None:
        return json.dumps(value)
    if isinstance(value, str):
        return json.dumps(value)
    mant, e, _ = shown.partition("e") if "e" in shown else shown.partition("E")
    decimals = len(mant.partition(".")[2])
    if e:
        return f"{value:.{decimals}e}"
    if "." not in shown and float(value).is_integer():
        return str(int(value))
    return f"{value:.{decimals}f}"


def _excerpt(shown: list[str], printed: list[str], b: Block) -> tuple[list[str], list[str]]:
    """A block that abbreviates a JSON document: the lines before it are compared as they are,
    each `"key": value` it shows is checked against the document's next value under that key
    and rewritten to its digits. Returns (the page's new lines, what did not match)."""
    ds, ps = _doc_start(shown), _doc_start(printed)
    if ds is None or ps is None:
        return _plain(shown, printed, b), []
    try:
        doc, _ = json.JSONDecoder().raw_decode("\n".join(printed[ps:]))
    except json.JSONDecodeError as exc:
        return shown, [f"{b.where}: the output is not JSON ({exc})"]
    leaves, at, missing = _leaves(doc, []), 0, []
    text = "\n".join(shown[ds:])

    def replace(m: re.Match) -> str:
        nonlocal at
        key, old = m.group(1), m.group(2)
        hit = next((k for k in range(at, len(leaves)) if leaves[k][0] == key), None)
        if hit is None:
            missing.append(f"{b.where}: {key!r} is not in the output (after the keys before it)")
            return m.group(0)
        at, value = hit + 1, leaves[hit][1]
        if key == "seconds" or key.endswith("_s"):
            return m.group(0)  # a timing
        new = _as_shown(value, old)
        if old[0] in "-0123456789" and new[0] in "-0123456789":
            if _close(old, new, b.rtol, b.atol):
                return m.group(0)
        return m.group(0)[: m.start(2) - m.start(0)] + new

    text = PAIR.sub(replace, text)
    return _plain(shown[:ds], printed[:ps], b) + text.split("\n"), missing


# ---------------------------------------------------------------------------------------------
# running a page's blocks
def environment() -> dict[str, str]:
    env = dict(os.environ)
    for k in ("SMNET_DEBUG", "FORCE_COLOR", "CLICOLOR_FORCE"):
        env.pop(k, None)
    threads = {k: "1" for k in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")}
    return {
        **env,
        **threads,
        "PATH": os.path.dirname(sys.executable) + os.pathsep + env.get("PATH", ""),
        "PYTHONUNBUFFERED": "1",  # stderr and stdout in the order they were written
        "PYTHONHASHSEED": "0",
        "COLUMNS": "100",
        "TERM": "dumb",
        "NO_COLOR": "1",
    }


def run(command: str, folder: Path, shown_as: str | None) -> tuple[int, list[str]]:
    r = subprocess.run(
        ["bash", "-c", command],
        cwd=folder,
        env=environment(),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        timeout=1800,
    )
    out = r.stdout
    for real in {str(folder), os.path.realpath(folder)}:
        out = out.replace(real + os.sep, (shown_as or ".") + os.sep)
        out = out.replace(real, shown_as or ".")
    lines = [ln.rstrip() for ln in out.split("\n")]
    while lines and not lines[-1]:
        lines.pop()
    return r.returncode, lines


def rerun(
    page: Page, slow: bool, log=print, keep: Path | None = None
) -> tuple[dict[int, list[str]], list[str]]:
    """The new body of each run block (slow ones with `slow`), by its rank among the page's
    marked blocks; and what went wrong. `keep`: run in this (new) folder and leave it."""
    bodies: dict[int, list[str]] = {}
    problems: list[str] = []
    chosen = [(k, b) for k, b in enumerate(page.blocks) if b.kind == "run" and (slow or not b.slow)]
    if not chosen:
        return bodies, problems
    with tempfile.TemporaryDirectory(prefix="smnet-console-") as tmp:
        folder = Path(tmp) if keep is None else keep
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "examples").symlink_to(ROOT / "examples")
        for k, b in chosen:
            body: list[str] = []
            for command, shown in segments(b.body):
                log(f"{b.where}: $ {command}")
                code, printed = run(command, folder, page.folder)
                if code != 0:
                    why = "\n".join(printed)
                    problems.append(f"{b.where}: `{command}` failed ({code}):\n{why}")
                    body += [f"$ {command}", *shown]
                    continue
                if b.json:
                    new, missing = _excerpt(shown, printed, b)
                    problems += missing
                else:
                    new = _plain(shown, printed, b)
                body += [f"$ {command}", *new]
            bodies[k] = body
    return bodies, problems


def apply(page: Page, bodies: dict[int, list[str]]) -> tuple[str, list[str]]:
    """The page with the new bodies in place of its blocks' (the page may have been edited
    while the commands ran: each block is found again by its rank and its commands)."""
    lines, problems = list(page.lines), []
    for k in sorted(bodies, reverse=True):  # bottom up: line numbers above hold
        b = page.blocks[k] if k < len(page.blocks) else None
        want = [c for c, _ in segments(bodies[k])]
        if b is None or [c for c, _ in segments(b.body)] != want:
            problems.append(f"{page.path}: block {k + 1} changed while it ran; run again")
            continue
        lines[b.start : b.end] = bodies[k]
    return "\n".join(lines), problems


def refresh(page: Page, slow: bool, log=print) -> tuple[str, list[str]]:
    """The page with its run blocks rerun; and what went wrong."""
    bodies, problems = rerun(page, slow, log)
    text, more = apply(page, bodies)
    return text, problems + more


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("pages", nargs="*", help="pages to do (default: README.md and docs/*.md)")
    ap.add_argument("--check", action="store_true", help="change nothing; exit 1 if stale")
    ap.add_argument("--slow", action="store_true", help="also the slow blocks (minutes)")
    ap.add_argument("--keep", type=Path, help="run one page in this new folder and keep it")
    args = ap.parse_args(argv)
    if args.keep is not None and (len(args.pages) != 1 or args.keep.exists()):
        ap.error("--keep takes a folder that does not exist yet, and one page")
    stale, failed = False, False
    for path in args.pages or PAGES:
        path = str(Path(path).resolve().relative_to(ROOT))
        page, unmarked = parse(path)
        for where in unmarked:
            print(f"{where}: a block showing output has no `<!-- console: ... -->` marker")
            failed = True
        log = lambda m: print(m, file=sys.stderr)  # noqa: E731
        bodies, problems = rerun(page, args.slow, log, args.keep)
        if not args.check:
            page, _ = parse(path)  # as it is now: edits made while the commands ran are kept
        old = "\n".join(page.lines)
        new, more = apply(page, bodies)
        for p in problems + more:
            print(p)
            failed = True
        if new == old:
            continue
        stale = True
        if args.check:
            diff = difflib.unified_diff(
                old.split("\n"), new.split("\n"), f"{path} (page)", f"{path} (printed)", lineterm=""
            )
            print("\n".join(diff))
        else:
            tmp = ROOT / (path + ".tmp")
            tmp.write_text(new, encoding="utf-8")
            tmp.replace(ROOT / path)  # atomic: a reader never sees half a page
            print(f"rewrote {path}", file=sys.stderr)
    if failed:
        return 2
    if stale and args.check:
        print("stale console blocks: run python docs/gen_console.py", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
