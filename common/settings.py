"""Settings files: one YAML loader, deep-merged overlays, one-line validation errors.

Every configuration in the project is a pydantic model with one section per
component. A file gives any subset of keys; it is deep-merged over the model's
defaults, then command-line overrides over that, and validated once.
"""

from __future__ import annotations

import re
import typing
from collections.abc import Iterator
from pathlib import Path
from typing import Any, TypeVar

import yaml
from pydantic import BaseModel, ValidationError
from pydantic.fields import FieldInfo

M = TypeVar("M", bound=BaseModel)


class ConfigError(ValueError):
    """A settings file that cannot be read or does not validate (a one-line message)."""


def read_yaml_mapping(path: str | Path, what: str = "a mapping of sections") -> dict:
    """The YAML file at ``path`` as a dict (an empty file is ``{}``); anything else is a ConfigError."""
    try:
        data = yaml.safe_load(Path(path).read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise ConfigError(f"{path}: {_one_line(exc)}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected {what} at the top level")
    return data


def deep_merge(base: dict, overlay: dict) -> dict:
    """``base`` with ``overlay``'s keys put over it, nested mappings merged key by key."""
    out = dict(base)
    for key, value in overlay.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = deep_merge(out[key], value)
        else:
            out[key] = value
    return out


def nested(key: str, value: Any) -> dict:
    """``("faults.latency", 0.5)`` -> ``{"faults": {"latency": 0.5}}``."""
    for part in reversed(key.strip().split(".")):
        value = {part: value}
    return value


def parse_overrides(items: list[str]) -> dict:
    """``KEY.PATH=VALUE`` command-line overrides (VALUE read as YAML) -> a nested mapping."""
    merged: dict = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--set {item!r}: expected KEY=VALUE, e.g. faults.drop_probability=0.3")
        merged = deep_merge(merged, nested(key, yaml.safe_load(value)))
    return merged


def validate(model: type[M], data: Any, where: str = "") -> M:
    """``model`` validated from ``data``; the first error as one line ``where: key.path: message``."""
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        first = exc.errors()[0]
        parts = [where] if where else []
        if first["loc"]:
            parts.append(".".join(str(p) for p in first["loc"]))
        more = f" (and {exc.error_count() - 1} more)" if exc.error_count() > 1 else ""
        message = first["msg"].removeprefix("Value error, ")  # a validator's own words, without pydantic's tag
        raise ConfigError(": ".join([*parts, message]) + more) from None


def load_config(model: type[M], path: str | Path | None = None, overrides: dict[str, Any] | None = None) -> M:
    """Defaults of ``model``, overlaid with the YAML file at ``path`` and then ``overrides``."""
    data = model().model_dump()
    if path is not None:
        data = deep_merge(data, read_yaml_mapping(path))
    data = deep_merge(data, overrides or {})
    return validate(model, data, str(path) if path is not None else "")


def dump_config(config: BaseModel) -> str:
    """``config`` as YAML that ``load_config`` reads back, every field under a ``# what [unit]; bounds`` comment."""
    return "".join(_dump_fields(config, 0))


_UNIT_IN_PARENTHESES = re.compile(r"\(((?:m|s|rad|Hz|deg|px|m/s|rad/s|%)(?:; [^)]*)?)\)")


def _comment(field: FieldInfo, value: Any) -> str:
    """The field's description with its unit as ``[unit]``, then its bounds or choices."""
    text = _UNIT_IN_PARENTHESES.sub(r"[\1]", field.description or "")
    if not text and isinstance(value, BaseModel):
        doc = (type(value).__doc__ or "").strip().split("\n")[0].rstrip(".")
        text = doc or f"section {type(value).__name__} of {type(value).__module__}"
    bounds = [f"{symbol} {getattr(m, name)}" for m in field.metadata
              for name, symbol in (("gt", ">"), ("ge", ">="), ("lt", "<"), ("le", "<="), ("min_length", "length >="))
              if getattr(m, name, None) is not None]
    choices = typing.get_args(field.annotation) if typing.get_origin(field.annotation) is typing.Literal else ()
    if choices:
        bounds.append("one of " + ", ".join(str(c) for c in choices))
    return "; ".join(part for part in (text, ", ".join(bounds)) if part)


def _dump_fields(model: BaseModel, depth: int) -> Iterator[str]:
    indent = "  " * depth
    for name, field in type(model).model_fields.items():
        value = getattr(model, name)
        comment = _comment(field, value)
        if comment:
            yield f"{indent}# {comment}\n"
        if isinstance(value, BaseModel):
            yield f"{indent}{name}:\n"
            yield from _dump_fields(value, depth + 1)
        else:
            plain = model.model_dump(mode="json", include={name})[name]
            text = yaml.safe_dump(plain, default_flow_style=True, width=10**6).strip()
            text = text.removesuffix("\n...")  # a scalar's document end marker
            yield f"{indent}{name}: {text}\n"


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())
