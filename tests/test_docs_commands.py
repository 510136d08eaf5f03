"""Docs that cannot drift: every `futureduet ...` and `make ...` command line in README.md and
docs/*.md must parse with its command's own parser, and the cheap ones must run.

Command lines come from fenced code blocks (with `\\` continuations, trailing `# comments`,
`accelerate launch ... -m futureduet` and `python -m futureduet` prefixes) and from inline code
spans in the prose. Placeholders are filled before parsing: an upper-case word (D, RUN, DIR, N)
becomes a value of the kind its option takes, `A|B` takes A, `[--opt V]` is kept without its
brackets, and `...` stands for a value after an option and for nothing elsewhere.

"Parses" means the command's argparse parser or tyro accepted the words (the test stops it right
there, so nothing runs); `--help` counts as parsed. A command that is not a registered group, a
misspelt option or a bad value fails here with the file and line of the example.
"""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
CHEAP = (("configs", "list"), ("configs", "show"), ("study", "list"), ("sim", "list"))

# Placeholder -> value, where the option or position needs a particular kind of value.
VALUES = {"NAME": "tiny", "PRESET": "tiny", "STUDY": "wrist", "SUITE": "mw-quick", "H": "64", "W": "64",
          "N": "2", "K": "2", "E": "0", "M": "zscore", "V": "1", "KEY": "secret"}
OPTION_VALUES = {"--suite": "mw-quick", "--config": "tiny", "--preset": "tiny", "--setting": "clean",
                 "--policy": "expert"}
NUMERIC_OPTS = re.compile(r"--(episodes|steps|workers|seeds?|port|clients|requests|queries|episode|size|rows|"
                          r"frames|batch-size|teacher-steps|train-steps|eval-episodes|budget-hours|parallel|"
                          r"replan-steps|readout-queries|image-size|threads|draws)$")
PLACEHOLDER = re.compile(r"^[A-Z][A-Z0-9_]*$")


def _fill(tokens: list[str]) -> list[str]:
    out: list[str] = []
    for tok in tokens:
        if tok == "...":
            if out and out[-1].startswith("--"):
                out.append("x")
            continue
        tok = tok.split("|")[0]  # clean|randomized, DIR|ws://host:port: the first alternative
        prev = out[-1] if out else ""
        if PLACEHOLDER.match(tok) and prev in OPTION_VALUES:
            out.append(OPTION_VALUES[prev])
            continue
        parts = []
        for piece in tok.split("/"):  # RUN/deployed, D/meta/norm_stats.json
            if PLACEHOLDER.match(piece):
                piece = VALUES.get(piece) or ("2" if NUMERIC_OPTS.search(prev) else f"/tmp/docs-{piece.lower()}")
            parts.append(piece)
        out.append("/".join(parts))
    return out


def _words(line: str) -> list[str] | None:
    """The argv after `futureduet` (or ['make', target]) of one documented command line, else None."""
    if "<" in line:  # `futureduet <group> ...`: the grammar, not an example
        return None
    line = re.sub(r"\s#\s.*$", "", line).strip().rstrip("&").strip()
    line = line.replace("[", " ").replace("]", " ")
    line = re.sub(r'"\$[A-Z_]+"', "secret", line)
    try:
        tokens = shlex.split(line)
    except ValueError:
        return None
    if not tokens:
        return None
    if tokens[0] == "make" and len(tokens) > 1:
        return ["make", tokens[1]]
    for i, t in enumerate(tokens):
        if t == "futureduet" and (i == 0 or tokens[i - 1] == "-m"):
            if i > 0 and tokens[0] not in ("accelerate", "python", "python3", "torchrun"):
                return None
            return _fill(tokens[i + 1:])
    return None


def _prose(name, para: list[tuple[int, str]], found: list) -> None:
    """The inline command spans of one prose paragraph (a span may wrap a line); empties `para`."""
    text = "\n".join(t for _, t in para)
    for m in re.finditer(r"`((?:futureduet|make) [^`]+)`", text):
        words = _words(m.group(1).replace("\n", " "))
        if words is not None:
            found.append((f"{name}:{para[0][0] + text.count(chr(10), 0, m.start())}", words, True))
    para.clear()


def collect() -> list[tuple[str, list[str], bool]]:
    """(file:line, words, inline) for every command line; inline spans in prose may name a command
    alone (checked with --help) or show some of its options (required ones may be left out)."""
    found = []
    for doc in DOCS:
        lines = doc.read_text().splitlines()
        name = doc.relative_to(ROOT)
        fenced, i, para = False, 0, []  # para: (line number, text) of the prose paragraph so far

        while i < len(lines):
            line = lines[i]
            if line.strip().startswith("```"):
                _prose(name, para, found)
                fenced = not fenced
            elif fenced:
                start = i + 1
                while line.rstrip().endswith("\\") and i + 1 < len(lines):
                    i += 1
                    line = line.rstrip()[:-1] + " " + lines[i].strip()
                words = _words(line)
                if words is not None:
                    found.append((f"{name}:{start}", words, False))
            elif line.strip():
                para.append((i + 1, line))
            else:
                _prose(name, para, found)
            i += 1
        _prose(name, para, found)
    return found


COMMANDS = collect()


class _Parsed(Exception):
    """Raised by the patched parsers once the words parsed: the command goes no further."""


def _make_targets() -> set[str]:
    return set(re.findall(r"^([a-zA-Z][\w-]*):", (ROOT / "Makefile").read_text(), re.MULTILINE))


def test_the_docs_have_commands():
    groups = {w[0] for _, w, _ in COMMANDS}
    assert len(COMMANDS) > 40 and {"train", "study", "sim", "eval", "cache", "make"} <= groups


def check(words: list[str], inline: bool, monkeypatch, capsys) -> str | None:
    """None if the documented words parse (cheap commands: run and exit 0), else why not."""
    if inline and not any(w.startswith("-") for w in words) and words[0] != "make" \
            and tuple(words[:2]) not in CHEAP:
        words = [*words, "--help"]  # `futureduet cache` in prose: the command must exist
    if words[0] == "make":
        return None if words[1] in _make_targets() else f"Makefile has no target '{words[1]}'"
    import argparse

    import tyro

    from futureduet.cli import main

    if tuple(words[:2]) in CHEAP or "--dry-run" in words:  # cheap: run it for real
        code = main(words)
        return None if code == 0 else f"`futureduet {' '.join(words)}` exited {code}: {capsys.readouterr().err[-800:]}"
    real_parse, real_cli = argparse.ArgumentParser.parse_args, tyro.cli
    try:  # tyro re-checks its source-tokenisation cache at random under pytest; a config module
        # edited since an earlier test (another engineer's work tree) would fail that check here.
        from tyro import _unsafe_cache

        _unsafe_cache.clear_cache()
    except ImportError:
        pass

    def parse_args(self, args=None, namespace=None):
        ns = real_parse(self, args, namespace)
        raise _Parsed(ns)

    def cli(*a, **kw):
        real_cli(*a, **kw)
        raise _Parsed()

    with monkeypatch.context() as m:
        m.setattr(argparse.ArgumentParser, "parse_args", parse_args)
        m.setattr(tyro, "cli", cli)
        try:
            code = main(words)
        except _Parsed:
            return None
        except SystemExit as e:  # argparse/tyro reject bad words with exit 2; --help exits 0
            code = e.code
    err = capsys.readouterr().err
    missing = "the following arguments are required" in err or "Required options" in err  # argparse, tyro
    if code == 0 or inline and missing:
        return None  # prose may show one option of a command, not a full command line
    return f"`futureduet {' '.join(words)}` does not parse (exit {code}): {err[-800:]}"


@pytest.mark.parametrize(("words", "inline"), [(w, i) for _, w, i in COMMANDS],
                         ids=[f"{loc} {' '.join(w[:3])}" for loc, w, _ in COMMANDS])
def test_documented_command_parses(words, inline, monkeypatch, capsys):
    problem = check(words, inline, monkeypatch, capsys)
    assert problem is None, problem


@pytest.mark.parametrize("line", [
    "futureduet train --config tiny --wrist.pathway unified --out RUN",  # train wants --model.wrist.pathway
    "futureduet cache --config tiny --data D --out C --set wrist.pathway=unified",  # --set was removed
    "futureduet study run wrst --out DIR --dry-run",
    "futureduet eval sim --policy expert --suite mw-quick --epsiodes 2 --out DIR",
    "futureduet sim demos --suite mw-quick --episodes many --out DIR",
    "futureduet trian --config tiny",
    "make tset",
])
def test_a_command_that_does_not_parse_is_caught(line, monkeypatch, capsys):
    assert check(_words(line), False, monkeypatch, capsys) is not None
