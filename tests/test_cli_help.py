"""Every --help text states its defaults and explains its positional arguments."""

from __future__ import annotations

import argparse

from polycepta.cli import build_parser


def _commands():
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices.items()


def test_every_positional_argument_has_help():
    missing = [
        f"{name} {action.metavar or action.dest}"
        for name, parser in _commands()
        for action in parser._actions
        if not action.option_strings and not action.help
    ]
    assert not missing, missing


def test_every_option_with_a_default_states_it():
    missing = []
    for name, parser in _commands():
        for action in parser._actions:
            default = action.default
            if not action.option_strings or default in (None, False, argparse.SUPPRESS):
                continue
            text = (
                " ".join(map(str, default)) if isinstance(default, list | tuple) else str(default)
            )
            help_text = action.help or ""
            if "default" not in help_text.lower() and text not in help_text:
                missing.append(f"{name} {action.option_strings[0]} (default {default!r})")
    assert not missing, missing


def test_track_help_speaks_a_tracker_users_words():
    """Issue 28: no option needs the paper to be understood, one spelling per option."""
    parser = dict(_commands())["track"]
    text = " ".join([parser.description, *(a.help or "" for a in parser._actions)])
    options = {o for a in parser._actions for o in a.option_strings}
    assert "--reid-mode" not in options  # folded into --cue reid-last | reid-ema
    assert "SEQ_OR_DATASET is" in parser.description and "SOURCE" not in parser.description
    assert "`polycepta train-reid`" in text and "`polycepta train`" in text  # who makes the files
    assert "high_thresh" in text and "max_age" in text and "alpha" in text  # --tracker-config
    assert "mean update gate U" not in text and "scores measured level" not in text
    assert "1 / (1 + exp(-score / scale))" in text  # --score-map's logistic, written out
