"""The command-line reference, generated from the parser: ``docs/reference/cli.md`` is this
module's output, so the reference cannot drift from the options (a test compares them).

    .venv/bin/python -m pipeline.cli.docs > docs/reference/cli.md
"""

from __future__ import annotations

import argparse
import sys

from pipeline.cli import build_parser

HEADER = """# Command-line reference

Generated from the parser by `python -m pipeline.cli.docs` (do not edit: a test checks it is current).
Every command exits 0 on success, 2 on bad input (`crackle: error: <file>:<line>: <field>: <what to do>`, nothing
half-written), and `diff` and `reference check` exit 1 when a frame differs; see [errors](errors.md).
"""


def _subcommands(parser: argparse.ArgumentParser) -> list[tuple[str, argparse.ArgumentParser, str]]:
    """``(name, parser, help)`` of each subcommand, in the order ``--help`` lists them."""
    found = []
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            helps = {choice.dest: choice.help for choice in action._choices_actions}
            for name, sub in action.choices.items():
                found.append((name, sub, helps.get(name) or ""))
    return found


def _option_rows(parser: argparse.ArgumentParser) -> list[str]:
    rows = []
    for action in parser._actions:
        if isinstance(action, (argparse._HelpAction, argparse._SubParsersAction)):
            continue
        names = ", ".join(f"`{name}`" for name in action.option_strings) or f"`{action.metavar or action.dest}`"
        if action.option_strings and action.nargs != 0 and action.metavar:
            names += f" `{action.metavar}`"
        elif action.option_strings and action.choices and action.nargs != 0:
            names += " `{" + ",".join(map(str, action.choices)) + "}`"
        names = names.replace("|", "\\|")  # a metavar like OUT.ply|.obj would end the table cell
        help_text = (action.help or "").replace("|", "\\|").replace("\n", " ")
        if action.required and action.option_strings:
            help_text = "required. " + help_text
        rows.append(f"| {names} | {help_text} |")
    return rows


def cli_reference() -> str:
    """The whole reference as Markdown: one section per command and action, one row per option."""
    lines = [HEADER]
    for name, parser, summary in _subcommands(build_parser()):
        actions = _subcommands(parser)
        for title, command, text in [(name, parser, summary)] + [(f"{name} {a}", p, h) for a, p, h in actions]:
            rows = _option_rows(command)
            if command is parser and actions and not rows:
                continue
            lines += [f"## `crackle {title}`", "", text or (command.description or ""), ""]
            if command.description and command.description != text:
                lines += [command.description, ""]
            # A fixed width: the terminal's would make the file differ from one machine to the next.
            usage = argparse.HelpFormatter(command.prog, width=100)
            usage.add_usage(command.usage, command._actions, command._mutually_exclusive_groups)
            lines += ["```", usage.format_help().strip(), "```", ""]
            if rows:
                lines += ["| option | meaning |", "| --- | --- |", *rows, ""]
    return "\n".join(lines).rstrip() + "\n"


if __name__ == "__main__":
    sys.stdout.write(cli_reference())
