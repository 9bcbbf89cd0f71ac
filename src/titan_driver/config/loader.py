"""Load, overlay and validate configuration files; turn every problem into one clear ConfigError."""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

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
SECTION_FILES = ("bus", "arm", "jr3", "control", "telemetry", "sim", "experiment")


def default_config_files() -> list[Path]:
    """The shipped defaults, one file per section."""
    return [
        DEFAULT_CONFIG_DIR / f"{name}.yaml"
        for name in SECTION_FILES
        if (DEFAULT_CONFIG_DIR / f"{name}.yaml").is_file()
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
        raise ConfigError(
            f"{path}: expected a mapping of sections at the top level, got {type(data).__name__}"
        )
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


def _describe(error: Mapping[str, Any]) -> str:
    kind = error.get("type", "")
    msg = str(error.get("msg", ""))
    if kind == "extra_forbidden":
        return "unknown key"
    if kind == "missing":
        return "missing value"
    msg = msg.removeprefix("Value error, ")
    if "input" in error and kind not in ("missing",) and not isinstance(error["input"], dict | list):
        return f"{msg} (got {error['input']!r})"
    return msg


def load_config(files: Iterable[str | Path] = (), *, defaults: bool = True) -> TitanConfig:
    """Return the validated configuration: the shipped defaults (unless ``defaults=False``) overlaid by ``files``.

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
            dotted = ".".join(loc) or "<top level>"
            lines.append(f"{_origin_of(loc, origin, sources)}: {dotted}: {_describe(err)}")
        raise ConfigError("invalid configuration:\n  " + "\n  ".join(lines)) from None


def resolved_dict(config: TitanConfig) -> dict[str, Any]:
    """The resolved configuration as plain data (SI), for printing and for the zenoh config queryable."""
    return config.model_dump(mode="json")
