"""Typed configuration: frozen dataclasses whose fields carry a help line, turned into CLI flags.

A config field is declared with `option(default, "help text")`; `add_config_arguments` adds one
`--flag` per field to an argparse parser (underscores become dashes) and `config_from_args`
builds the config back from the parsed namespace, so every setting has one definition, one
default and one help line.
"""

from __future__ import annotations

import argparse
import dataclasses
import types
import typing
from typing import Any, TypeVar

from karel_lang.errors import KarelValueError

__all__ = [
    "add_config_arguments",
    "config_from_args",
    "config_help",
    "option",
    "parse_seeds",
    "positive_int",
]

C = TypeVar("C")


def option(default: Any, help: str, **kwargs: Any) -> Any:
    """A dataclass field with a default and a one-line help for the CLI and docs."""
    return dataclasses.field(default=default, metadata={"help": help, **kwargs})


def config_help(config_type: type, name: str) -> str:
    for f in dataclasses.fields(config_type):
        if f.name == name:
            return str(f.metadata.get("help", ""))
    raise KeyError(name)


def _scalar_type(annotation: Any) -> Any:
    """The argparse `type` for a field annotation such as `int`, `float | None`, `str`."""
    if isinstance(annotation, str):
        annotation = {"int": int, "float": float, "str": str, "bool": bool}.get(
            annotation.replace(" | None", ""), str
        )
    origin = typing.get_origin(annotation)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(annotation) if a is not type(None)]
        return _scalar_type(args[0])
    return annotation


def add_config_arguments(
    parser: argparse.ArgumentParser | argparse._ArgumentGroup,
    config_type: type,
    *,
    skip: tuple[str, ...] = (),
    seen: set[str] | None = None,
) -> None:
    """Add a `--field-name` flag per field of `config_type` (default None = the field default).

    `seen` collects flag names already added (several configs may share a field such as
    `sigma`); a flag is added once.
    """
    hints = typing.get_type_hints(config_type)
    for f in dataclasses.fields(config_type):
        if f.name in skip:
            continue
        flag = "--" + f.name.replace("_", "-")
        if seen is not None:
            if flag in seen:
                continue
            seen.add(flag)
        kind = _scalar_type(hints[f.name])
        default = f.default if f.default is not dataclasses.MISSING else None
        help_text = f"{f.metadata.get('help', '')} (default: {default})"
        if kind is bool:
            parser.add_argument(
                flag, dest=f.name, action=argparse.BooleanOptionalAction, default=None,
                help=help_text,
            )  # fmt: skip
        else:
            choices = f.metadata.get("choices")
            parser.add_argument(
                flag, dest=f.name, type=kind, default=None, choices=choices, help=help_text
            )


def config_from_args(config_type: type[C], args: argparse.Namespace, **overrides: Any) -> C:
    """Build `config_type` from the flags given on the command line (others keep defaults)."""
    values = {}
    for f in dataclasses.fields(config_type):  # type: ignore[arg-type]
        value = getattr(args, f.name, None)
        if value is not None:
            values[f.name] = value
    values.update(overrides)
    return config_type(**values)


def parse_seeds(text: str) -> list[int]:
    """`--seeds` values: `3`, `1-32`, `0,4,7-9` -> the seeds in order, without duplicates."""
    seeds: list[int] = []
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        try:
            if "-" in part:
                low, high = (int(v) for v in part.split("-", 1))
                if high < low:
                    raise ValueError
                seeds.extend(range(low, high + 1))
            else:
                seeds.append(int(part))
        except ValueError:
            raise KarelValueError(
                f"--seeds: {part!r} is not a seed or a range like 1-32 (e.g. --seeds 0,4,7-9)"
            ) from None
    if not seeds or min(seeds) < 0:
        raise KarelValueError("--seeds needs at least one non-negative seed")
    return list(dict.fromkeys(seeds))


def positive_int(text: str) -> int:
    """An argparse `type` for counts and lengths: a whole number >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a number >= 1, got {value}")
    return value
