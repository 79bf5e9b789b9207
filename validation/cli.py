"""Argument types and checks shared by the command lines in ``validation/``.

Each is an ``argparse`` type (or a check run right after parsing), so a bad value is refused
with one line and exit status 2 before any work starts:
``error: argument --sizes: 0 is not a positive integer``.
"""

from __future__ import annotations

import argparse
import os
import re
import tempfile
from pathlib import Path


def positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"{value} is not a positive integer")
    return value


def nonnegative_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"{value} is negative")
    return value


def grid_side(text: str) -> int:
    """A side of a cloth grid: at least 2 particles (one row has no faces and no shear springs)."""
    value = positive_int(text)
    if value < 2:
        raise argparse.ArgumentTypeError(f"{value} is too small: a grid side needs at least 2 particles")
    return value


def positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"{text} is not a positive finite number")
    return value


def radius_over_L(text: str) -> float:
    """R/L in (0, 0.5]: the paper's R <= L/2."""
    value = positive_float(text)
    if value > 0.5:
        raise argparse.ArgumentTypeError(f"{value} is above 0.5 (the paper's R <= L/2)")
    return value


def int_list(minimum: int = 1):
    """Comma-separated integers, each at least ``minimum`` (``--sizes 4000,24000``)."""
    def parse(text: str) -> list[int]:
        items = [t.strip() for t in text.split(",") if t.strip()]
        if not items:
            raise argparse.ArgumentTypeError("an empty list")
        out = []
        for t in items:
            try:
                value = int(t)
            except ValueError:
                raise argparse.ArgumentTypeError(f"{t!r} is not an integer") from None
            if value < minimum:
                raise argparse.ArgumentTypeError(f"{value} is below {minimum}")
            out.append(value)
        return out
    return parse


def choice_list(choices, allow_empty: bool = False):
    """Comma-separated names, each one of ``choices`` (``--methods balanced,spatial-hash``)."""
    choices = tuple(choices)

    def parse(text: str) -> list[str]:
        items = [t.strip() for t in text.split(",") if t.strip()]
        if not items and not allow_empty:
            raise argparse.ArgumentTypeError(f"an empty list (choose from {', '.join(choices)})")
        bad = [t for t in items if t not in choices]
        if bad:
            raise argparse.ArgumentTypeError(f"unknown {', '.join(map(repr, bad))} (choose from {', '.join(choices)})")
        return items
    return parse


def check_output_folder(parser: argparse.ArgumentParser, path: Path, option: str = "--out") -> Path:
    """Refuse (exit 2, one line) an output folder that names an existing file, lies under a file, or cannot be
    written; otherwise create it.  Called right after parsing, before any work."""
    path = Path(path)
    for part in [path, *path.parents]:
        if part.exists() and not part.is_dir():
            parser.error(f"argument {option}: {part} is a file, not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError as exc:
        parser.error(f"argument {option}: cannot write to {path} ({exc.strerror or type(exc).__name__})")
    if not os.access(path, os.W_OK):
        parser.error(f"argument {option}: cannot write to {path} (permission denied)")
    return path


def as_text(parse):
    """Check a comma-separated value with ``parse`` but hand the text on unchanged (for code that splits it)."""
    def check(text: str) -> str:
        parse(text)
        return text
    check.__name__ = getattr(parse, "__name__", "value")
    return check


def existing_file(text: str) -> Path:
    path = Path(text)
    if not path.is_file():
        raise argparse.ArgumentTypeError(f"{text} is not a file")
    return path


def int_between(lo: int, hi: int):
    """An integer in [lo, hi], refused in one short line (argparse's choices=range(...) prints every choice)."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"{value} is not between {lo} and {hi}")
        return value
    parse.__name__ = "integer"
    return parse


def device_slug(device: str) -> str:
    """A device's name as it appears in output file names ("NVIDIA H100 80GB HBM3" -> "NVIDIA_H100_80GB_HBM3"):
    every script that writes a per-device file and every reader that looks for one uses this."""
    return re.sub(r"[^A-Za-z0-9]+", "_", device).strip("_")
