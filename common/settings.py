"""Settings files: one YAML loader, deep-merged overlays, one-line validation errors.

Every configuration in the project is a pydantic model with one section per
component. A file gives any subset of keys; it is deep-merged over the model's
defaults, then command-line overrides over that, and validated once.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, TypeVar

import yaml
from pydantic import BaseModel, ValidationError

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
        raise ConfigError(": ".join([*parts, first["msg"]]) + more) from None


def load_config(model: type[M], path: str | Path | None = None, overrides: dict[str, Any] | None = None) -> M:
    """Defaults of ``model``, overlaid with the YAML file at ``path`` and then ``overrides``."""
    data = model().model_dump()
    if path is not None:
        data = deep_merge(data, read_yaml_mapping(path))
    data = deep_merge(data, overrides or {})
    return validate(model, data, str(path) if path is not None else "")


def dump_config(config: BaseModel) -> str:
    return yaml.safe_dump(config.model_dump(mode="json"), sort_keys=False, default_flow_style=None)


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())
