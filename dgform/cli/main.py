"""The ``dgform`` command line: every subcommand of the app, headless.

Subcommands are dataclasses, one module per command group beside this one (``dgform/cli/<group>.py``,
the benchmarks in ``dgform/cli/bench/``), plus those other packages register under the ``dgform.commands`` entry-point group (the app's
``serve``: the library never imports the app); this module only assembles them into one tyro CLI and
handles output and errors:
``--json`` prints one JSON object on stdout; bad input prints one line on stderr and exits with 2
(so does a file the OS refuses to read or write); SIGTERM stops a command as Ctrl-C does (exit 130),
so atomic writes in flight clean up their temp files.
"""

from __future__ import annotations

import contextlib
import dataclasses
import importlib
import math
import os
import signal
import sys
import threading
from importlib.metadata import EntryPoint, entry_points
from pathlib import Path
from typing import Annotated, Any, Union

import tyro

from dgform.core import atomic
from dgform.cli.command import CommandResult
from dgform.core.errors import Cancelled, InputError

# Taichi prints a version banner when first imported; on a CLI whose stderr carries one-line errors it
# would be a second line, so it is off unless the user turns it on.
os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "0")

# (subcommand name, module, class). Groups nest one level: ("demos", [...]).
GROUP_HELP = {
    "demos": "Demonstrations: inspect, import, list, curate, record teleoperated ones, and synthesise sample captures.",
    "bench": "Benchmarks: each reports a ratio or speed measured in the same run.",
}
COMMANDS: list[tuple[str, Any]] = [
    ("sim", ("dgform.cli.sim", "Sim")),
    ("graph", ("dgform.cli.graph", "Graph")),
    ("train", ("dgform.cli.learn", "Train")),
    ("eval", ("dgform.cli.learn", "Eval")),
    ("infer", ("dgform.cli.learn", "Infer")),
    ("experiment", ("dgform.cli.learn", "Experiment")),
    ("demos", [
        ("inspect", ("dgform.cli.demos", "DemosInspect")),
        ("import", ("dgform.cli.demos", "DemosImport")),
        ("list", ("dgform.cli.demos", "DemosList")),
        ("curate", ("dgform.cli.demos", "DemosCurate")),
        ("synth", ("dgform.cli.demos", "DemosSynth")),
        ("record", ("dgform.cli.demos", "DemosRecord")),
    ]),
    ("solve", ("dgform.cli.solve", "Solve")),
    ("plan", ("dgform.cli.plan", "Plan")),
    ("robot", ("dgform.cli.robot", "Robot")),
    ("deploy", ("dgform.cli.deploy", "Deploy")),
    ("bench", [
        ("sim", ("dgform.cli.bench.sim", "BenchSim")),
        ("render", ("dgform.cli.bench.render", "BenchRender")),
        ("graph", ("dgform.cli.bench.graph", "BenchGraph")),
        ("demos", ("dgform.cli.bench.demos", "BenchDemos")),
        ("lqt", ("dgform.cli.bench.lqt", "BenchLqt")),
        ("robot", ("dgform.cli.bench.robot", "BenchRobot")),
        ("task", ("dgform.cli.bench.task", "BenchTask")),
        ("observation", ("dgform.cli.bench.observation", "BenchObservation")),
        ("learn", ("dgform.cli.bench.learn", "BenchLearn")),
        ("imitation", ("dgform.cli.bench.imitation", "BenchImitation")),
        ("plan", ("dgform.cli.bench.plan", "BenchPlan")),
    ]),
]


PLUGIN_GROUP = "dgform.commands"
"""Entry-point group of subcommands defined outside the library: pyproject.toml registers the app's
``serve`` there, and ``pip install -e .`` (``make``) writes it into the installed metadata."""


def plugin_commands() -> list[tuple[str, EntryPoint]]:
    """The installed ``dgform.commands`` entry points, by name; names of built-in subcommands stay
    built-in, and a name listed twice (an editable install can show two copies of its metadata) counts once."""
    builtin = {name for name, _ in COMMANDS}
    found: dict[str, EntryPoint] = {}
    for ep in entry_points(group=PLUGIN_GROUP):
        if ep.name not in builtin:
            found.setdefault(ep.name, ep)
    return sorted(found.items())


def all_commands() -> list[tuple[str, Any]]:
    return [*plugin_commands(), *COMMANDS]


def _load(spec: tuple[str, str] | EntryPoint) -> type | None:
    """A subcommand's class; a plugin that fails to load is left out with a warning (the rest of the
    CLI still works: a stale install, say, whose package is gone)."""
    if isinstance(spec, EntryPoint):
        try:
            return spec.load()
        except Exception as e:  # any failure of another package
            print(f"warning: dgform command {spec.name!r} ({spec.value}) is left out: {one_line(str(e))}",
                  file=sys.stderr)
            return None
    module, name = spec
    return getattr(importlib.import_module(module), name)


def _union(entries: list[tuple[str, Any]]) -> Any:
    """Build a tyro subcommand union; a nested list becomes a group holding its own union."""
    options = []
    for name, spec in entries:
        if isinstance(spec, list):
            group = dataclasses.make_dataclass(f"{name.title()}Group", [("command", _union(spec))])
            group.__doc__ = GROUP_HELP.get(name, "")
            options.append(Annotated[group, tyro.conf.subcommand(name)])
        elif (cls := _load(spec)) is not None:
            options.append(Annotated[cls, tyro.conf.subcommand(name)])
    return Union[tuple(options)]  # type: ignore[valid-type]


def check_numbers(command: Any) -> None:
    """Refuse NaN and infinite float arguments: no command has a use for them, and ``nan <= 0`` is
    False, so they would slip past every range check downstream."""
    for f in dataclasses.fields(command):
        values = getattr(command, f.name)
        for v in values if isinstance(values, (tuple, list)) else (values,):
            if isinstance(v, float) and not math.isfinite(v):
                raise InputError(f"--{f.name.replace('_', '-')}", "", f"{v} is not a finite number")


OUTPUTS = ("out", "record")
"""Argument names of the files and folders commands write."""


def check_outputs(command: Any) -> None:
    for name in OUTPUTS:
        path = getattr(command, name, None)
        if isinstance(path, Path):
            atomic.check_writable(path)


def one_line(text: str) -> str:
    return " ".join(text.split())


def _interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt(signal.Signals(signum).name)


def run_command(command: Any) -> int:
    """Run a parsed subcommand: print its result, or one line for bad input; the exit code."""
    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _interrupt) if main_thread else None
    try:
        check_numbers(command)
        check_outputs(command)
        with contextlib.redirect_stdout(sys.stderr):  # stdout holds the result alone (Taichi's banner,
            result: CommandResult = command.run()     # printed when a kernel module is first imported)
    except InputError as e:
        print(f"error: {one_line(str(e))}", file=sys.stderr)
        return 2
    except OSError as e:  # a file the OS refuses (permissions, a folder where a file was expected, full disk)
        place = f"{e.filename}: " if e.filename else ""
        print(f"error: {place}{one_line(e.strerror or str(e))}", file=sys.stderr)
        return 2
    except (Cancelled, KeyboardInterrupt) as e:
        print(f"cancelled: {one_line(str(e)) or 'interrupted'}", file=sys.stderr)
        return 130
    finally:
        if previous is not None:  # None: not ours to restore (a handler installed outside Python)
            signal.signal(signal.SIGTERM, previous)
    if command.json:
        print(result.to_json())
    else:
        print(result.summary)
    return 0


def main(argv: list[str] | None = None, command: type | None = None) -> int:
    """``dgform ARGV``; with ``command``, that one command's options only (``python server.py``)."""
    try:  # configs validate themselves while tyro builds them
        parsed = tyro.cli(command or _union(all_commands()), args=argv, config=(tyro.conf.OmitArgPrefixes,))
    except InputError as e:
        print(f"error: {one_line(str(e))}", file=sys.stderr)
        return 2
    return run_command(parsed if hasattr(parsed, "run") else parsed.command)


if __name__ == "__main__":
    sys.exit(main())
