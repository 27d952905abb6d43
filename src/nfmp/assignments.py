"""Command-line values of the form ``name=number,...`` (a scene's task parameters), parsed in one place."""

from __future__ import annotations

from nfmp.errors import NfmpError


def number_assignments(text: str, option: str) -> dict[str, float]:
    """``"x=0.7,y=0.1"`` -> ``{"x": 0.7, "y": 0.1}``; an :class:`NfmpError` naming ``option`` (e.g. ``--scene``) and
    the part that is not ``name=number``."""
    values = {}
    for part in text.split(","):
        name, equals, value = part.partition("=")
        try:
            values[name.strip()] = float(value)
        except ValueError:
            equals = ""
        if not equals or not name.strip():
            raise NfmpError(f"{option} {text!r}: {part!r} is not name=number (e.g. {option} x=0.7,y=0.1)")
    return values
