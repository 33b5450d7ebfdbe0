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
    "non_negative_int",
    "option",
    "parse_seeds",
    "positive_int",
    "validate_config",
]

C = TypeVar("C")


def option(
    default: Any,
    help: str,
    *,
    minimum: float | None = None,
    maximum: float | None = None,
    above: float | None = None,
    **kwargs: Any,
) -> Any:
    """A dataclass field with a default and a one-line help for the CLI and docs.

    `minimum`/`maximum` bound a number inclusively and `above` exclusively (e.g. a standard
    deviation: `above=0`); the CLI checks them when it parses a flag (and `--help` shows them),
    `validate_config` when a config is built another way.
    """
    bounds = {"minimum": minimum, "maximum": maximum, "above": above}
    metadata = {"help": help, **{k: v for k, v in bounds.items() if v is not None}, **kwargs}
    return dataclasses.field(default=default, metadata=metadata)


def _range_text(metadata: Any) -> str:
    parts = []
    if "above" in metadata:
        parts.append(f"> {metadata['above']:g}")
    if "minimum" in metadata:
        parts.append(f">= {metadata['minimum']:g}")
    if "maximum" in metadata:
        parts.append(f"<= {metadata['maximum']:g}")
    return " and ".join(parts)


def _range_error(name: str, value: Any, metadata: Any) -> str | None:
    """Why `value` is outside field `name`'s range (None when it is inside)."""
    if value is None or isinstance(value, bool) or not isinstance(value, int | float):
        return None
    inside = (
        ("above" not in metadata or value > metadata["above"])
        and ("minimum" not in metadata or value >= metadata["minimum"])
        and ("maximum" not in metadata or value <= metadata["maximum"])
    )
    return None if inside else f"{name} must be {_range_text(metadata)}, got {value:g}".lstrip()


def validate_config(config: Any) -> Any:
    """`config` itself, or a KarelValueError naming the first field outside its range."""
    for f in dataclasses.fields(config):
        problem = _range_error(f.name, getattr(config, f.name), f.metadata)
        if problem is not None:
            raise KarelValueError(problem)
    return config


def _checked(kind: Any, flag: str, metadata: Any) -> Any:
    """An argparse `type` that converts with `kind` and enforces the field's range."""
    if not _range_text(metadata):
        return kind

    def convert(text: str) -> Any:
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a {kind.__name__}, got {text!r}") from None
        problem = _range_error("", value, metadata)  # argparse names the flag itself
        if problem is not None:
            raise argparse.ArgumentTypeError(problem)
        return value

    convert.__name__ = kind.__name__  # argparse names the type in its messages
    return convert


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
        limits = _range_text(f.metadata)
        help_text = (
            f"{f.metadata.get('help', '')} (default: {default}{'; ' + limits if limits else ''})"
        ).replace("%", "%%")  # argparse formats help with %: a literal one must be doubled
        if kind is bool:
            parser.add_argument(
                flag, dest=f.name, action=argparse.BooleanOptionalAction, default=None,
                help=help_text,
            )  # fmt: skip
        else:
            choices = f.metadata.get("choices")
            parser.add_argument(
                flag, dest=f.name, type=_checked(kind, flag, f.metadata), default=None,
                choices=choices, help=help_text,
            )  # fmt: skip


def config_from_args(config_type: type[C], args: argparse.Namespace, **overrides: Any) -> C:
    """Build `config_type` from the flags given on the command line (others keep defaults)."""
    values = {}
    for f in dataclasses.fields(config_type):  # type: ignore[arg-type]
        value = getattr(args, f.name, None)
        if value is not None:
            values[f.name] = value
    values.update(overrides)
    return validate_config(config_type(**values))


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


def _whole_number(text: str, least: int) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < least:
        raise argparse.ArgumentTypeError(f"must be >= {least}, got {value}")
    return value


def non_negative_int(text: str) -> int:
    """An argparse `type` for counts that may be zero (e.g. threads, 0 meaning the default)."""
    return _whole_number(text, 0)


def positive_int(text: str) -> int:
    """An argparse `type` for counts and lengths: a whole number >= 1."""
    return _whole_number(text, 1)
