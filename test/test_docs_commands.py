"""Every command the README and docs/ show still works with today's code.

Each documented command (fenced ``bash`` blocks and inline code starting with ``python``, ``.venv/bin/python``,
``sudo`` or ``python3 dev.py``) is parsed by the real argument parser of the module or script it names, then
checked as far as it can be without flying: a run's flags and files resolve to a valid configuration (a
``--config FILE`` the docs show as a YAML block is written from that block), a study plan expands to its runs,
an obstacle layout is written. Each command family names the test that runs it end to end; the commands that
need root or a long time say so here (``NEEDS``).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import re
import runpy
import shlex
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOC_FILES = [ROOT / "README.md", ROOT / "config" / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
COMMAND_START = re.compile(r"^(sudo )?(python3? |\.venv/bin/python )")
PLACEHOLDERS = {"NAME": "evade", "L": "packed", "RUN_DIR": "runs/example", "FILE": "layout.yaml"}

# Which test runs each command family end to end (the file must exist and name the module).
RUN_BY = {
    "fishuav_swarm.run": "test_run_cli.py",
    "fishuav_swarm.plot": "test_plot.py",
    "fishuav_swarm.sweep": "test_sweep.py",
    "fishuav_swarm.obstacle_layout": "test_obstacles.py",
    "fishuav_swarm.algorithms_docs": "test_docs_messages.py",
    "fishuav_swarm.config_docs": "test_scenarios_beyond.py",
    "fishuav_msgs_py.docs": "test_docs_messages.py",
    "fishuav_msgs_py.topic": "test_topic_inspector.py",
    "fishuav_dynamics.step_response": "test_step_response.py",
    "dev.py": "test_lint.py",
}
# Commands no CI test runs in full, and why.
NEEDS = {
    "bench/vehicle.py": "time (a benchmark: minutes); bench/ is not run by CI",
    "bench/reference.py": "time (a benchmark: minutes)",
    "bench/graph.py": "time (a benchmark: minutes per layout)",
    "bench/graph_floor.py": "time (a benchmark; test_bench_floor.py runs its core on a small graph)",
    "scripts/multihost_netns.py": "root (network namespaces; test_multihost.py runs its parts when root)",
}


@dataclass(frozen=True)
class DocCommand:
    doc: str
    line: int
    text: str

    def __str__(self) -> str:
        return f"{self.doc}:{self.line}: {self.text}"


def _strip_comment(line: str) -> str:
    return re.split(r"\s+#\s", line, maxsplit=1)[0].strip()


def documented_commands() -> list[DocCommand]:
    """Every command line of the docs, continuation lines joined, comments and ``...`` tails removed."""
    found: list[DocCommand] = []
    for path in DOC_FILES:
        text = path.read_text()
        doc = str(path.relative_to(ROOT))
        for block in re.finditer(r"```(bash|sh|console)?\n(.*?)```", text, re.S):
            if block.group(1) is None and not any(COMMAND_START.match(x) for x in block.group(2).splitlines()):
                continue
            first_line = text[: block.start(2)].count("\n") + 1
            lines = block.group(2).splitlines()
            i = 0
            while i < len(lines):
                start, line = i, lines[i]
                while line.rstrip().endswith("\\") and i + 1 < len(lines):
                    i += 1
                    line = line.rstrip()[:-1] + " " + lines[i].strip()
                i += 1
                command = _strip_comment(line.strip()).split("...")[0].strip()
                if COMMAND_START.match(command):
                    found.append(DocCommand(doc, first_line + start, command))
        prose = re.sub(r"```.*?```", lambda m: "\n" * m.group(0).count("\n"), text, flags=re.S)
        for match in re.finditer(r"`((?:sudo )?(?:python3? |\.venv/bin/python )[^`]+)`", prose):
            command = match.group(1).replace("ARGS…", "").strip()
            found.append(DocCommand(doc, prose[: match.start()].count("\n") + 1, command))
    return found


def yaml_blocks(doc: str) -> list[tuple[int, str]]:
    """(line, text) of every ``yaml`` block of a doc: the files its commands' ``--config`` name."""
    text = (ROOT / doc).read_text()
    return [(text[: m.start(1)].count("\n") + 1, m.group(1)) for m in re.finditer(r"```yaml\n(.*?)```", text, re.S)]


@dataclass
class Target:
    kind: str  # "module", "script" or "dev"
    name: str
    argv: list[str]


def target_of(command: DocCommand) -> Target:
    tokens = shlex.split(command.text)
    if tokens[0] == "sudo":
        tokens = tokens[1:]
    tokens = [PLACEHOLDERS.get(t, t) for t in tokens[1:]]
    if tokens[:1] == ["dev.py"]:
        if tokens[1:2] == ["run"]:
            return Target("module", "fishuav_swarm.run", tokens[2:])
        return Target("dev", "dev.py", tokens[1:])
    if tokens[:1] == ["-m"]:
        return Target("module", tokens[1], tokens[2:])
    return Target("script", tokens[0], tokens[1:])


class Parsed(Exception):  # noqa: N818 (a signal, not an error)
    def __init__(self, namespace: argparse.Namespace) -> None:
        self.namespace = namespace


def parse_only(target: Target) -> argparse.Namespace | None:
    """Run the command's ``__main__`` until its parser returns; the parsed namespace (None for ``--help``).

    Raises AssertionError with the parser's message when the arguments do not parse.
    """
    original = argparse.ArgumentParser.parse_args

    def parse_and_stop(self, args=None, namespace=None):
        raise Parsed(original(self, args, namespace))

    err = io.StringIO()
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(argparse.ArgumentParser, "parse_args", parse_and_stop)
        patch.setattr(sys, "argv", [target.name, *target.argv])
        try:
            with (contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()),
                  warnings.catch_warnings()):
                warnings.simplefilter("ignore", RuntimeWarning)  # runpy: module already imported
                if target.kind == "module":
                    runpy.run_module(target.name, run_name="__main__", alter_sys=True)
                else:
                    script = ROOT / target.name
                    patch.syspath_prepend(str(script.parent))  # as `python script.py` does
                    runpy.run_path(str(script), run_name="__main__")
        except Parsed as parsed:
            return parsed.namespace
        except SystemExit as exc:
            assert exc.code == 0, f"does not parse: {err.getvalue().strip()}"
            return None
    raise AssertionError("the command never reached its argument parser")


COMMANDS = documented_commands()


def test_the_docs_show_commands():
    assert len(COMMANDS) >= 40
    assert {c.doc for c in COMMANDS} >= {"README.md", "docs/running.md", "docs/extensions.md", "docs/studies.md"}


def test_every_command_family_is_run_by_a_test_or_says_why_not():
    for command in COMMANDS:
        target = target_of(command)
        if target.kind == "script":
            assert target.name in NEEDS, f"{command}: no test runs it and NEEDS does not say why"
            continue
        test_file = ROOT / "test" / RUN_BY[target.name]
        assert test_file.exists(), f"{command}: {test_file} is gone"
        if target.kind == "module":
            module = target.name.rsplit(".", 1)[-1]
            assert module in test_file.read_text(), f"{command}: {test_file.name} does not run {target.name}"


def _existing(token: str) -> str:
    """Repository paths (studies/…, docs/figures/…) as absolute paths; other tokens as they are."""
    return str(ROOT / token) if "/" in token and (ROOT / token).exists() else token


@pytest.mark.parametrize("doc", sorted({c.doc for c in COMMANDS}))
def test_every_documented_command_parses_and_its_inputs_resolve(doc, tmp_path, monkeypatch):
    from fishuav_swarm import obstacle_layout, run, sweep

    monkeypatch.chdir(tmp_path)  # a command's own outputs (--out my_stand.yaml) land here, not in the checkout
    blocks = yaml_blocks(doc)
    for command in (c for c in COMMANDS if c.doc == doc):
        target = target_of(command)
        if target.kind == "dev":
            assert target.argv[:1] in (["run"], ["test"], ["setup"]), command
            continue
        target.argv = [_existing(t) for t in target.argv]
        try:
            args = parse_only(target)
        except AssertionError as exc:
            raise AssertionError(f"{command}: {exc}") from None
        if args is None:
            continue
        if target.name == "fishuav_swarm.run":
            config_file = getattr(args, "config", None)
            if config_file is not None and not Path(config_file).exists():
                # a user file the docs show: the YAML block nearest the command
                assert blocks, f"{command}: {config_file} is neither in the checkout nor shown in {doc}"
                _, body = min(blocks, key=lambda b: abs(b[0] - command.line))
                Path(config_file).write_text(body)
            run.resolve(args)
        elif target.name == "fishuav_swarm.sweep" and getattr(args, "plan", None) is not None:
            assert len(sweep.expand(sweep.plan_from_args(args))) > 0, command
        elif target.name == "fishuav_swarm.obstacle_layout":
            assert obstacle_layout.main(target.argv) == 0, command


LINK = re.compile(r"\]\(([^)\s]+)\)")


@pytest.mark.parametrize("doc", [str(p.relative_to(ROOT)) for p in DOC_FILES])
def test_every_link_is_relative_and_resolves(doc):
    path = ROOT / doc
    for target in LINK.findall(re.sub(r"```.*?```", "", path.read_text(), flags=re.S)):
        if target.startswith(("http://", "https://", "mailto:")):
            assert "fishuav" not in target, f"{doc}: link into this project by URL: {target}"
            continue
        file_part = target.split("#", 1)[0]
        if file_part:
            assert not file_part.startswith("/"), f"{doc}: absolute link {target}"
            assert (path.parent / file_part).exists(), f"{doc}: broken link {target}"


def test_the_readme_links_every_docs_page():
    readme = (ROOT / "README.md").read_text()
    linked = {Path(t.split("#")[0]).name for t in LINK.findall(readme)}
    pages = {p.name for p in (ROOT / "docs").glob("*.md")} | {"README.md"}  # config/README.md
    assert pages <= linked, f"not linked from README.md: {sorted(pages - linked)}"
