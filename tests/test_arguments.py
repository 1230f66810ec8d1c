"""asanet._arguments: the command line's argument types refuse bad words with what was expected."""

import argparse

import pytest

from asanet import _arguments


def test_parse_size():
    assert _arguments.parse_size("640x192") == (640, 192)
    assert _arguments.parse_size("320X96", multiple=32, minimum=64) == (320, 96)
    for text in ("640", "640x", "x192", "640by192", "-640x192", " 640x192", "6.5x2"):
        with pytest.raises(argparse.ArgumentTypeError, match="size must look like WIDTHxHEIGHT"):
            _arguments.parse_size(text)
    with pytest.raises(argparse.ArgumentTypeError, match="multiples of 32 and at least 64, got '320x90'"):
        _arguments.parse_size("320x90", multiple=32, minimum=64)
    with pytest.raises(argparse.ArgumentTypeError, match="multiples of 32 and at least 64, got '32x64'"):
        _arguments.parse_size("32x64", multiple=32, minimum=64)


def test_positive_number_and_int():
    assert _arguments.positive_number("2.5") == 2.5 and _arguments.positive_int("4") == 4
    for text in ("0", "-1", "nan", "inf", "ten"):
        with pytest.raises(argparse.ArgumentTypeError, match="expected a positive number"):
            _arguments.positive_number(text)
    for text in ("0", "1.5", "x"):
        with pytest.raises(argparse.ArgumentTypeError, match="expected a positive integer"):
            _arguments.positive_int(text)
