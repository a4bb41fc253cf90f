"""Every command the README and docs/ show is one the code accepts, and every link resolves.

What counts as a command: each line of a fenced code block of README.md or docs/*.md, after an
optional ``$ `` prompt, split at ``;``, ``&&``, ``||`` and ``|``, with leading ``VAR=value``
assignments, ``nice -n N``, ``time``, ``do`` and ``then`` dropped, whose first word is
``swarm`` (or ``.venv/bin/swarm``), ``make``, a Python running ``tools/...`` or ``-m pytest``,
``pytest``, a ``tools/`` script, or ``pip install``. A line ending in ``\\`` continues on the
next; ``# ...`` is a comment; redirections (``> file``, ``2>&1``) are dropped. In a block
with ``$ `` prompts only the prompt lines are commands (the rest is what they print), and
``swarm NAME: ...`` is always output; a line starting with ``|`` or ``+`` is a drawing, and
what follows a pipe ``|`` is not checked (it reads the output: ``tee``, ``head``).

Placeholders are substituted before parsing, so a documented command stays readable:
``<name>`` becomes ``PLACEHOLDERS[name]`` (else ``placeholder``), ``$VAR`` / ``${VAR}``
``VARIABLES[VAR]`` (else ``placeholder``). Optional parts in brackets (``[--json]``) are not
allowed in code blocks: write a real command there and the synopsis in prose.

Checked: the ``swarm`` subcommand and every flag parse with the real parser; ``make`` targets
exist in the Makefile; ``tools/`` scripts exist and their flags parse with the script's own
argparse parser (run up to the parse, no further); ``pytest`` paths exist; ``pip install``
extras exist in pyproject.toml. Run, where cheap: every ``--help``, each ``swarm eval``
without ``--robustness`` or JSBSim at 2 episodes, ``swarm fly --write-plan``, and each
``$ swarm ...`` whose next line in the block is an error it prints (the line must match).
"""

from __future__ import annotations

import contextlib
import importlib
import io
import json
import re
import shlex
import subprocess
import sys
import tomllib
from dataclasses import dataclass
from pathlib import Path

import pytest

from leader_brain import cli

ROOT = Path(__file__).resolve().parent.parent
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]

PLACEHOLDERS = {"run": "runs/example", "policy": "runs/example/policy", "seed": "0"}
"""``<name>`` in a documented command -> what the parser sees"""
VARIABLES = {"p": "air"}
"""``$VAR`` in a documented command -> what the parser sees"""

FORBIDDEN = [
    (re.compile(r"DESIGN\.md"), "the design reference outside the repository"),
    (re.compile(r"\.\./shared"), "a folder outside the repository"),
    (re.compile(r"\b[Ii]ssues?\s+#?\d+"), "an issue number, which means nothing to a user"),
]

SEPARATORS = {";", "&&", "||", "|", "&"}
PREFIXES = {"do", "then", "time", "exec"}
REDIRECTION = re.compile(r"\s\d*(?:>>|>&|&>|>|<)\s*\S+")
FENCE = re.compile(r"^(\s*)(```|~~~)")
CHEAP_EVAL_EPISODES = "2"


@dataclass(frozen=True)
class Command:
    """One documented command: where it is, its words, and what it printed (if shown)."""

    source: str
    words: tuple[str, ...]
    prompt: bool
    output: tuple[str, ...]

    def __str__(self) -> str:
        return f"{self.source}: {shlex.join(self.words)}"


def code_blocks(path: Path) -> list[tuple[int, list[str]]]:
    """The fenced code blocks of a markdown file: (first line number, lines)."""
    blocks: list[tuple[int, list[str]]] = []
    current: list[str] | None = None
    start = 0
    fence = ""
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        match = FENCE.match(line)
        if current is None and match:
            current, start, fence = [], number + 1, match.group(2)
        elif current is not None and line.strip().startswith(fence):
            blocks.append((start, current))
            current = None
        elif current is not None:
            current.append(line)
    assert current is None, f"{path.name}: a code block opened at line {start - 1} never closes"
    return blocks


def logical_lines(lines: list[str]) -> list[tuple[int, str, list[str]]]:
    """Join ``\\`` continuations; each line with the raw lines that follow it in the block."""
    out: list[tuple[int, str, list[str]]] = []
    pending = ""
    first = 0
    for offset, line in enumerate(lines):
        if not pending:
            first = offset
        if line.rstrip().endswith("\\"):
            pending += line.rstrip()[:-1] + " "
            continue
        out.append((first, pending + line, lines[offset + 1:]))
        pending = ""
    if pending:
        out.append((first, pending, []))
    return out


def substitute(word: str) -> str:
    """A documented placeholder as the parser sees it (see the module docstring)."""
    word = re.sub(r"\$\{?(\w+)\}?", lambda m: VARIABLES.get(m.group(1), "placeholder"), word)
    return word


def split_commands(line: str) -> list[list[str]] | None:
    """The shell words of each command on a line, or None if it is not shell (prose, output)."""
    line = re.sub(r"<([\w-]+)>", lambda m: PLACEHOLDERS.get(m.group(1), "placeholder"), line)
    line = REDIRECTION.sub(" ", " " + line)
    lexer = shlex.shlex(line, posix=True, punctuation_chars=";&|")
    lexer.whitespace_split = True
    lexer.commenters = "#"
    try:
        tokens = list(lexer)
    except ValueError:  # an unbalanced quote: output or prose, not a command
        return None
    commands: list[list[str]] = [[]]
    piped = False  # what follows a `|` reads its input (tee, head): none of ours
    for token in tokens:
        if token in SEPARATORS:
            piped = token == "|"
            commands.append([])
        elif not piped:
            commands[-1].append(substitute(token))
    return [strip_prefix(words) for words in commands if words]


def strip_prefix(words: list[str]) -> list[str]:
    """Drop what runs the command rather than being it: assignments, nice, time, do, then."""
    while words:
        if words[0] in PREFIXES or re.fullmatch(r"[A-Za-z_]\w*=\S*", words[0]):
            words = words[1:]
        elif words[0] == "nice":
            words = words[3:] if words[1:2] == ["-n"] else words[1:]
        else:
            break
    return words


def kind_of(words: list[str]) -> str | None:
    """Which check a command gets, or None when it is not one of ours."""
    head = words[0]
    if head == "swarm" or head.endswith("/bin/swarm"):
        # `swarm fly: ...` is what swarm prints, not a command
        return None if len(words) > 1 and words[1].endswith(":") else "swarm"
    if head == "make":
        return "make"
    if head in {"pip", "pip3"} or head.endswith("/bin/pip"):
        return "pip" if words[1:2] == ["install"] else None
    if head == "pytest" or head.endswith("/bin/pytest"):
        return "pytest"
    if head.startswith("tools/") or (head == "bash" and words[1:2] and
                                     words[1].startswith("tools/")):
        return "tool"
    if re.fullmatch(r"(.*/)?python(3(\.\d+)?)?", head) and len(words) > 1:
        if words[1].startswith("tools/"):
            return "tool"
        if words[1:3] == ["-m", "pytest"]:
            return "pytest"
    return None


def documented_commands() -> list[tuple[str, Command]]:
    """Every command of README.md and docs/*.md with its check kind."""
    found: list[tuple[str, Command]] = []
    for path in DOCS:
        for start, lines in code_blocks(path):
            # A block with `$ ` prompts is a transcript: only its prompt lines are commands.
            transcript = any(line.strip().startswith("$ ") for line in lines)
            for offset, line, after in logical_lines(lines):
                stripped = line.strip()
                prompt = stripped.startswith("$ ")
                if prompt:
                    stripped = stripped[2:]
                elif transcript or stripped[:1] in {"|", "+"}:
                    continue  # what a transcript prints, or a drawing
                for words in split_commands(stripped) or []:
                    kind = kind_of(words) if words else None
                    if kind is not None:
                        source = f"{path.relative_to(ROOT)}:{start + offset}"
                        found.append((kind, Command(source, tuple(words), prompt,
                                                    tuple(a.strip() for a in after[:1]))))
    return found


COMMANDS = documented_commands()


def of_kind(kind: str) -> list[Command]:
    """The documented commands that get one kind of check."""
    return [c for k, c in COMMANDS if k == kind]


def swarm_argv(command: Command) -> list[str]:
    """The argv of a documented ``swarm`` command, without the program name."""
    return list(command.words[1:])


def parse(argv: list[str]) -> tuple[int, str]:
    """Parse with the real parser: (0 if it parses or printed help, else the exit code; stderr)."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            cli.build_parser().parse_args(argv)
        except SystemExit as exc:
            return int(exc.code or 0), err.getvalue()
    return 0, err.getvalue()


def test_the_docs_show_commands() -> None:
    # The check below is only worth something if the parser finds the README's commands.
    kinds = {k for k, _ in COMMANDS}
    assert {"swarm", "make", "tool", "pip"} <= kinds, kinds
    readme = [c for c in of_kind("make") if c.source.startswith("README.md")]
    assert [c.words for c in readme[:2]] == [("make", "demo"), ("make", "test")]


@pytest.mark.parametrize("command", of_kind("swarm"), ids=str)
def test_swarm_command_parses(command: Command) -> None:
    code, err = parse(swarm_argv(command))
    assert code == 0, f"{command}\n{err}"


@pytest.mark.parametrize("command", of_kind("make"), ids=str)
def test_make_target_exists(command: Command) -> None:
    makefile = (ROOT / "Makefile").read_text()
    targets = set(re.findall(r"^([\w.-]+)\s*:", makefile, flags=re.MULTILINE))
    wanted = [w for w in command.words[1:] if not w.startswith("-") and "=" not in w]
    assert wanted, f"{command}: no target"
    missing = [t for t in wanted if t not in targets]
    assert not missing, f"{command}: no such make target {missing}"


@pytest.mark.parametrize("command", of_kind("pytest"), ids=str)
def test_pytest_paths_exist(command: Command) -> None:
    paths = [w.split("::")[0] for w in command.words if w.startswith("tests/")]
    assert paths, f"{command}: no test path"
    for path in paths:
        assert (ROOT / path).exists(), f"{command}: {path} does not exist"


@pytest.mark.parametrize("command", of_kind("pip"), ids=str)
def test_pip_extras_exist(command: Command) -> None:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    extras = set(project["optional-dependencies"])
    for word in command.words[2:]:
        match = re.fullmatch(r"(?:\.|swarm-sitl)\[([\w,-]+)\]", word)
        if match:
            unknown = set(match.group(1).split(",")) - extras
            assert not unknown, f"{command}: no such extra {sorted(unknown)} in pyproject.toml"
        elif not word.startswith("-"):
            assert word in {".", "swarm-sitl"}, f"{command}: installs {word!r}, not this project"


# Runs each tools/ script up to its argparse parse and stops there, in one interpreter.
_PARSE_ONLY = r"""
import argparse, json, runpy, sys
class Parsed(Exception):
    pass
def stop_after(name):
    original = getattr(argparse.ArgumentParser, name)
    def wrapper(self, *args, **kwargs):
        outer = not getattr(argparse, "_docs_parsing", False)
        argparse._docs_parsing = True
        try:
            result = original(self, *args, **kwargs)
        finally:
            if outer:
                argparse._docs_parsing = False
        if outer:
            raise Parsed
        return result
    setattr(argparse.ArgumentParser, name, wrapper)
for name in ("parse_args", "parse_intermixed_args", "parse_known_intermixed_args"):
    stop_after(name)
results = []
for script, args in json.loads(sys.argv[1]):
    sys.argv = [script, *args]
    try:
        runpy.run_path(script, run_name="__main__")
        results.append([script, "ran to the end without parsing arguments"])
    except Parsed:
        results.append([script, None])
    except SystemExit as exc:
        results.append([script, None if not exc.code else f"exit {exc.code}"])
print(json.dumps(results))
"""


def tool_script(command: Command) -> tuple[str, list[str]]:
    """(script path, its arguments) of a documented tools/ command."""
    words = list(command.words)
    while not words[0].startswith("tools/"):
        words = words[1:]
    return words[0], words[1:]


def _argparse_tool(path: Path) -> bool:
    return path.suffix == ".py" and "argparse" in path.read_text()


def test_tools_exist_and_their_flags_parse() -> None:
    commands = of_kind("tool")
    for command in commands:
        script, _ = tool_script(command)
        assert (ROOT / script).is_file(), f"{command}: {script} does not exist"
    parsed = [(c, *tool_script(c)) for c in commands if _argparse_tool(ROOT / tool_script(c)[0])]
    if not parsed:
        return
    result = subprocess.run(
        [sys.executable, "-c", _PARSE_ONLY, json.dumps([[s, a] for _, s, a in parsed])],
        cwd=ROOT, capture_output=True, text=True, timeout=300,
        env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    assert result.returncode == 0, result.stderr
    failures = [f"{c}: {problem}\n{result.stderr}"
                for (c, _, _), (_, problem) in zip(parsed, json.loads(result.stdout), strict=True)
                if problem]
    assert not failures, "\n".join(failures)


TMP = "{tmp}"
"""stands for the test's temporary folder in a cheap run's argv"""


def _cheap_eval(argv: list[str]) -> list[str] | None:
    """A documented ``swarm eval`` as a 2-episode run writing into TMP, or None if dear."""
    if argv[0] != "eval" or "--robustness" in argv or "jsbsim" in argv:
        return None
    if "--policy" in argv:
        policy = argv[argv.index("--policy") + 1]
        if policy != "default" and not (ROOT / policy).exists():
            return None  # a run the reader trains first (runs/...)
    argv = list(argv)
    for flag in ("--plot", "--plot-states"):
        if flag in argv:
            i = argv.index(flag)
            argv[i + 1] = f"{TMP}/{Path(argv[i + 1]).name}"
    if "--episodes" in argv:
        argv[argv.index("--episodes") + 1] = CHEAP_EVAL_EPISODES
    else:
        argv += ["--episodes", CHEAP_EVAL_EPISODES]
    return argv


def _cheap_write_plan(argv: list[str]) -> list[str] | None:
    """A documented ``swarm fly --write-plan`` writing into TMP, or None."""
    if argv[0] != "fly" or "--write-plan" not in argv:
        return None
    argv = list(argv)
    i = argv.index("--write-plan")
    argv[i + 1] = f"{TMP}/{Path(argv[i + 1]).name}"
    return argv


def cheap_runs() -> list[tuple[Command, tuple[str, ...], str | None]]:
    """(first command, the argv to run, the error line it must print or None), deduplicated:
    many documented evaluations are one 2-episode run."""
    runs: dict[tuple[str, ...], tuple[Command, tuple[str, ...], str | None]] = {}
    for command in of_kind("swarm"):
        argv = swarm_argv(command)
        if "--help" in argv or "-h" in argv:
            continue  # test_swarm_command_parses printed the help already
        shown = command.output[0] if command.output else ""
        if command.prompt and re.match(rf"swarm {argv[0]}: error: ", shown):
            runs.setdefault(tuple(argv), (command, tuple(argv), shown))
            continue
        cheap = _cheap_eval(argv) or _cheap_write_plan(argv)
        if cheap is not None:
            runs.setdefault(tuple(cheap), (command, tuple(cheap), None))
    return list(runs.values())


@pytest.mark.parametrize(("command", "argv", "error"), cheap_runs(),
                         ids=lambda v: str(v)[:90] if isinstance(v, Command) else "")
def test_cheap_commands_run(command: Command, argv: tuple[str, ...], error: str | None,
                            tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("MPLBACKEND", "Agg")
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = cli.main([w.replace(TMP, str(tmp_path)) for w in argv])
    if error is None:
        assert code == 0, f"{command}\n{err.getvalue()}"
    else:
        assert code == 2, f"{command}: exit {code}\n{err.getvalue()}"
        assert error in err.getvalue().splitlines(), f"{command}: printed\n{err.getvalue()}"


def test_help_of_every_documented_subcommand() -> None:
    # `swarm X --help` for each subcommand the docs use: the parser knows it and prints help.
    subcommands = sorted({swarm_argv(c)[0] for c in of_kind("swarm")})
    assert subcommands
    for name in subcommands:
        code, err = parse([name, "--help"])
        assert code == 0, f"swarm {name} --help: exit {code}\n{err}"


LINK = re.compile(r"(?<!!)\[[^\]]*\]\(([^)\s]+)\)")


def github_anchors(path: Path) -> set[str]:
    """The heading anchors GitHub makes for a markdown file."""
    anchors: set[str] = set()
    in_code = False
    for line in path.read_text().splitlines():
        if FENCE.match(line):
            in_code = not in_code
        if in_code or not line.startswith("#"):
            continue
        text = line.lstrip("#").strip().lower()
        slug = re.sub(r"[^\w\- ]", "", text).replace(" ", "-")
        candidate, n = slug, 0
        while candidate in anchors:
            n += 1
            candidate = f"{slug}-{n}"
        anchors.add(candidate)
    return anchors


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: p.name)
def test_relative_links_resolve(doc: Path) -> None:
    bad = []
    for target in LINK.findall(doc.read_text()):
        if re.match(r"[a-z]+:", target):
            continue  # http:, https:, mailto:
        file_part, _, anchor = target.partition("#")
        linked = (doc.parent / file_part).resolve() if file_part else doc
        if not linked.exists():
            bad.append(f"{target}: no such file")
        elif not linked.is_relative_to(ROOT):
            bad.append(f"{target}: outside the repository")
        elif anchor and linked.suffix == ".md" and anchor not in github_anchors(linked):
            bad.append(f"{target}: no heading #{anchor} in {linked.name}")
    assert not bad, f"{doc.name}: " + "; ".join(bad)


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: p.name)
def test_no_reference_outside_the_repository(doc: Path) -> None:
    bad = [f"line {n}: {pattern.pattern!r} ({why})"
           for n, line in enumerate(doc.read_text().splitlines(), start=1)
           for pattern, why in FORBIDDEN if pattern.search(line)]
    assert not bad, f"{doc.name}: " + "; ".join(bad)


def test_no_optional_brackets_in_commands() -> None:
    # `[--json]` would parse as a stray positional or be refused; the synopsis goes in prose.
    bad = [str(c) for _, c in COMMANDS if any(w.startswith("[") for w in c.words)]
    assert not bad, "\n".join(bad)


PACKAGES = ("follower_firmware", "swarm_sitl", "leader_brain")
CODE_SPAN = re.compile(r"`([^`\s]+)`")


def _resolves(dotted: str) -> bool:
    """Whether ``a.b.c`` names a module, or an attribute of the longest module prefix."""
    parts = dotted.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            obj: object = importlib.import_module(".".join(parts[:cut]))
        except ModuleNotFoundError:
            continue
        for name in parts[cut:]:
            if not hasattr(obj, name):
                return False
            obj = getattr(obj, name)
        return True
    return False


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: p.name)
def test_named_files_and_modules_exist(doc: Path) -> None:
    # A renamed module or moved file must not leave the docs pointing at nothing.
    bad = []
    for span in CODE_SPAN.findall(doc.read_text()):
        span = span.rstrip(".,:;")
        if any(c in span for c in "*<>=(") or span.startswith("-"):
            continue
        head = re.split(r"[./]", span)[0]
        if "/" in span and head in (*PACKAGES, "tests", "tools", "configs", "docs"):
            if not (ROOT / span).exists():
                bad.append(f"{span}: no such path")
        elif "/" not in span and head in PACKAGES and "." in span:
            if not _resolves(span):
                bad.append(f"{span}: no such module or attribute")
    assert not bad, f"{doc.name}: " + "; ".join(sorted(set(bad)))
