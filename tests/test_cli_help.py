"""`clothflat --help` and each subcommand's: every argument says what it is, and options show their defaults."""

import argparse

from clothflat.cli import build_parser


def _parsers(parser: argparse.ArgumentParser, name: str = "clothflat"):
    yield name, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub_name, sub in action.choices.items():
                yield from _parsers(sub, f"{name} {sub_name}")


def test_every_argument_of_every_subcommand_has_a_help_text():
    parsers = dict(_parsers(build_parser()))
    assert {"clothflat eval", "clothflat states build", "clothflat dataset augment", "clothflat demo"} <= set(parsers)
    silent = [f"{name} {action.dest}" for name, parser in parsers.items() for action in parser._actions
              if not action.help and not isinstance(action, argparse._SubParsersAction)
              and action.dest not in ("help", "version")]
    assert silent == []


def test_option_help_shows_defaults_but_not_unset_ones():
    text = " ".join(dict(_parsers(build_parser()))["clothflat eval"].format_help().split())  # unwrapped
    assert "actions per episode (default: 20)" in text
    assert "planner (default: 0)" in text  # a zero default is shown (0 is not "unset")
    assert "(default: None)" not in text and "(default: False)" not in text
