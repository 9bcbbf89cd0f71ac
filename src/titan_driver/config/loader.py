"""Load, overlay and validate configuration files; turn every problem into one clear ConfigError."""

from __future__ import annotations

import os
import re
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, get_args

import yaml
from pydantic import BaseModel, ValidationError

from titan_driver.config.models import TitanConfig
from titan_driver.errors import ConfigError


def _find_config_dir() -> Path:
    env = os.environ.get("TITAN_CONFIG_DIR")
    if env:
        return Path(env)
    here = Path(__file__).resolve()
    for candidate in (here.parents[3] / "config", here.parents[1] / "shipped_config"):
        if (candidate / "arm.yaml").is_file():
            return candidate
    return here.parents[3] / "config"


DEFAULT_CONFIG_DIR = _find_config_dir()
SECTION_FILES = ("bus", "arm", "jr3", "control", "telemetry", "sim", "experiment", "record")


def default_config_files() -> list[Path]:
    """The shipped defaults, one file per section."""
    return [
        DEFAULT_CONFIG_DIR / f"{name}.yaml" for name in SECTION_FILES if (DEFAULT_CONFIG_DIR / f"{name}.yaml").is_file()
    ]


def dbc_path() -> Path:
    return DEFAULT_CONFIG_DIR / "titan.dbc"


def _read_yaml(path: Path) -> dict[str, Any]:
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror or exc}") from exc
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" line {mark.line + 1}" if mark is not None else ""
        raise ConfigError(f"{path}:{where}: not valid YAML: {getattr(exc, 'problem', exc)}") from exc
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping of sections at the top level, got {type(data).__name__}")
    return data


def _merge(
    base: dict[str, Any],
    overlay: Mapping[str, Any],
    origin: dict[tuple[str, ...], Path],
    path: Path,
    prefix: tuple[str, ...] = (),
) -> None:
    """Deep-merge mappings; lists and scalars replace. Remember which file set each key."""
    for key, value in overlay.items():
        loc = (*prefix, str(key))
        origin[loc] = path
        if isinstance(value, Mapping) and isinstance(base.get(key), dict):
            _merge(base[key], value, origin, path, loc)
        else:
            base[key] = _copy(value)
            if isinstance(value, Mapping):
                _note_all(value, origin, path, loc)


def _note_all(
    value: Mapping[str, Any], origin: dict[tuple[str, ...], Path], path: Path, prefix: tuple[str, ...]
) -> None:
    for key, sub in value.items():
        origin[(*prefix, str(key))] = path
        if isinstance(sub, Mapping):
            _note_all(sub, origin, path, (*prefix, str(key)))


def _copy(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {k: _copy(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_copy(v) for v in value]
    return value


def _origin_of(loc: tuple[str, ...], origin: dict[tuple[str, ...], Path], files: list[Path]) -> str:
    for n in range(len(loc), 0, -1):
        if loc[:n] in origin:
            return str(origin[loc[:n]])
    return ", ".join(str(f) for f in files) or "<defaults>"


def _model_at(loc: tuple[str, ...]) -> type[BaseModel] | None:
    """The section model that holds the key at ``loc`` (for saying which keys it knows)."""
    model: Any = TitanConfig
    for part in loc[:-1]:
        if part.isdigit():
            continue  # an item of a list of models: same model as the list's items
        field = model.model_fields.get(part) if isinstance(model, type) else None
        if field is None:
            return None
        model = _inner_model(field.annotation)
        if model is None:
            return None
    return model if isinstance(model, type) and issubclass(model, BaseModel) else None


def _inner_model(annotation: Any) -> type[BaseModel] | None:
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for arg in get_args(annotation):  # list[JointConfig], ImpedanceConfig | None
        found = _inner_model(arg)
        if found is not None:
            return found
    return None


def _describe(error: Mapping[str, Any], loc: tuple[str, ...]) -> str:
    kind = error.get("type", "")
    msg = str(error.get("msg", ""))
    model = _model_at(loc) if loc else None
    if kind == "extra_forbidden":
        known = f"; expected one of {', '.join(model.model_fields)}" if model is not None else ""
        return f"unknown key{known}"
    if kind == "missing":
        field = model.model_fields.get(loc[-1]) if model is not None else None
        about = f": {field.description.strip()}" if field is not None and field.description else ""
        return f"missing value (required){about}"
    msg = msg.removeprefix("Value error, ")
    if "input" in error and not isinstance(error["input"], dict | list) and repr(error["input"]) not in msg:
        return f"{msg} (got {error['input']!r})"
    return msg


_RELATED_KEY = re.compile(r"\(([a-z_]+(?:\.[a-z_0-9]+)+): ")


def _refine(loc: tuple[str, ...], msg: str) -> tuple[tuple[str, ...], str]:
    """A model-level check names its key as ``"<key>: ..."``; move that key into the location."""
    key, sep, rest = msg.partition(": ")
    if sep:
        target = (*loc, *key.split("."))
        model = _model_at(target)
        if model is not None and target[-1] in model.model_fields:
            return target, rest
    return loc, msg


def load_config(files: Iterable[str | Path] = (), *, defaults: bool = True) -> TitanConfig:
    """The validated configuration: the shipped defaults (unless ``defaults=False``) overlaid by ``files``.

    Raises ConfigError listing each problem as ``<file>: <dotted.key>: <what is expected>``.
    """
    paths = [Path(f) for f in files]
    sources = (default_config_files() if defaults else []) + paths
    merged: dict[str, Any] = {}
    origin: dict[tuple[str, ...], Path] = {}
    for path in sources:
        _merge(merged, _read_yaml(path), origin, path)
    try:
        return TitanConfig.model_validate(merged)
    except ValidationError as exc:
        lines = []
        for err in exc.errors():
            loc = tuple(str(p) for p in err["loc"])
            loc, text = _refine(loc, _describe(err, loc))
            dotted = ".".join(loc) or "<top level>"
            files = [_origin_of(loc, origin, sources)]
            for other in _RELATED_KEY.findall(text):  # a cross-key check: the other key's file too
                where = _origin_of(tuple(other.split(".")), origin, sources)
                if where not in files:
                    files.append(where)
            lines.append(f"{', '.join(files)}: {dotted}: {text}")
        raise ConfigError("invalid configuration:\n  " + "\n  ".join(lines)) from None


def resolved_dict(config: TitanConfig) -> dict[str, Any]:
    """The resolved configuration as plain data (SI), for printing and for the zenoh config queryable."""
    return config.model_dump(mode="json")
