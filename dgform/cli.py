"""The ``dgform`` command line: every subcommand of the app, headless.

Subcommands are dataclasses defined next to the code they drive (``dgform/<area>/commands.py``);
this module only assembles them into one tyro CLI and handles output and errors:
``--json`` prints one JSON object on stdout; bad input prints one line on stderr and exits with 2.
"""

from __future__ import annotations

import dataclasses
import importlib
import sys
from typing import Annotated, Any, Union

import tyro

from dgform.command import CommandResult
from dgform.errors import Cancelled, InputError

# (subcommand name, module, class). Groups nest one level: ("demos", [...]).
GROUP_HELP = {
    "demos": "Demonstrations: inspect, import, list, curate, record teleoperated ones, and synthesise sample captures.",
    "bench": "Benchmarks: each reports a ratio or speed measured in the same run.",
}
COMMANDS: list[tuple[str, Any]] = [
    ("serve", ("dgform.serve_command", "Serve")),
    ("sim", ("dgform.sim.commands", "Sim")),
    ("graph", ("dgform.graph.commands", "Graph")),
    ("train", ("dgform.learn.commands", "Train")),
    ("eval", ("dgform.learn.commands", "Eval")),
    ("infer", ("dgform.learn.commands", "Infer")),
    ("experiment", ("dgform.learn.commands", "Experiment")),
    ("demos", [
        ("inspect", ("dgform.capture.commands", "DemosInspect")),
        ("import", ("dgform.capture.commands", "DemosImport")),
        ("list", ("dgform.capture.commands", "DemosList")),
        ("curate", ("dgform.capture.commands", "DemosCurate")),
        ("synth", ("dgform.capture.commands", "DemosSynth")),
        ("record", ("dgform.capture.commands", "DemosRecord")),
    ]),
    ("plan", ("dgform.planning.commands", "Plan")),
    ("robot", ("dgform.robot.commands", "Robot")),
    ("deploy", ("dgform.deploy_command", "Deploy")),
    ("bench", [
        ("sim", ("dgform.sim.commands", "BenchSim")),
        ("graph", ("dgform.graph.commands", "BenchGraph")),
        ("demos", ("dgform.capture.commands", "BenchDemos")),
        ("lqt", ("dgform.planning.commands", "BenchLqt")),
        ("robot", ("dgform.robot.commands", "BenchRobot")),
    ]),
]


def _load(spec: tuple[str, str]) -> type:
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
        else:
            options.append(Annotated[_load(spec), tyro.conf.subcommand(name)])
    return Union[tuple(options)]  # type: ignore[valid-type]


def main(argv: list[str] | None = None) -> int:
    try:  # configs validate themselves while tyro builds them
        parsed = tyro.cli(_union(COMMANDS), args=argv, config=(tyro.conf.OmitArgPrefixes,))
    except InputError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    command = parsed if hasattr(parsed, "run") else parsed.command
    try:
        result: CommandResult = command.run()
    except InputError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except Cancelled as e:
        print(f"cancelled: {e}", file=sys.stderr)
        return 130
    if command.json:
        print(result.to_json())
    else:
        print(result.summary)
    return 0


if __name__ == "__main__":
    sys.exit(main())
