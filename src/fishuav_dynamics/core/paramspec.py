"""Declarative parameter fields: type, range, unit and description in one place.

Frozen parameter dataclasses use :func:`param` for every field. The same metadata validates YAML
config (:func:`from_mapping`) and becomes ROS ``ParameterDescriptor``s in the nodes, so a range is
written once.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any, ClassVar

import yaml

YAML_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)  # libyaml's safe loader when PyYAML has it (5-7x faster)


class ConfigError(ValueError):
    """Invalid configuration; ``field`` names the offending key (dotted)."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(f"config field '{field}': {message}")
        self.field = field
        self.message = message

    def __reduce__(self) -> tuple[type, tuple[str, str]]:
        """Picklable (a run in a worker process reports its bad configuration to the parent)."""
        return (type(self), (self.field, self.message))


def param(default: Any, *, unit: str = "", doc: str = "", low: float | None = None,
          high: float | None = None, low_open: bool = False, choices: tuple[str, ...] | None = None,
          length: int | None = None) -> Any:
    """A dataclass field with validation metadata (bounds inclusive unless ``low_open``)."""
    meta = {"unit": unit, "doc": doc, "low": low, "high": high, "low_open": low_open,
            "choices": choices, "length": length}
    if isinstance(default, (list, tuple)):
        value = tuple(default)
        return dataclasses.field(default_factory=lambda: value, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def _check_number(name: str, value: Any, meta: Mapping[str, Any], want_int: bool) -> float | int:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(name, f"expected a number, got {type(value).__name__} {value!r}")
    if want_int and not (isinstance(value, int) or float(value).is_integer()):
        raise ConfigError(name, f"expected an integer, got {value!r}")
    if not math.isfinite(float(value)):
        raise ConfigError(name, f"must be finite, got {value!r}")
    low, high = meta.get("low"), meta.get("high")
    allowed = f"[{low if low is not None else '-inf'}, {high if high is not None else 'inf'}]"
    if meta.get("low_open"):
        allowed = "(" + allowed[1:]
    if low is not None and (value < low or (meta.get("low_open") and value == low)):
        raise ConfigError(name, f"{value!r} is out of range {allowed}")
    if high is not None and value > high:
        raise ConfigError(name, f"{value!r} is out of range {allowed}")
    return int(value) if want_int else float(value)


def validate_value(name: str, field: dataclasses.Field, value: Any) -> Any:
    """Check one value against a field's declared type and metadata; return it normalised."""
    meta = field.metadata
    kind = field.type if isinstance(field.type, str) else getattr(field.type, "__name__", str(field.type))
    if kind == "bool":
        if not isinstance(value, bool):
            raise ConfigError(name, f"expected true/false, got {value!r}")
        return value
    if kind == "str":
        if not isinstance(value, str):
            raise ConfigError(name, f"expected a string, got {value!r}")
        if meta.get("choices") and value not in meta["choices"]:
            raise ConfigError(name, f"{value!r} is not one of {', '.join(meta['choices'])}")
        return value
    if kind.startswith("tuple"):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(name, f"expected a list, got {value!r}")
        if meta.get("length") is not None and len(value) != meta["length"]:
            raise ConfigError(name, f"expected {meta['length']} values, got {len(value)}")
        return tuple(_check_number(f"{name}[{i}]", v, meta, False) for i, v in enumerate(value))
    return _check_number(name, value, meta, kind == "int")


def from_mapping(cls: type, values: Mapping[str, Any], prefix: str) -> Any:
    """Build the dataclass ``cls`` from ``values`` (defaults for missing keys); unknown keys fail."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - set(fields))
    if unknown:
        raise ConfigError(f"{prefix}.{unknown[0]}", f"unknown key (known: {', '.join(sorted(fields))})")
    kwargs = {key: validate_value(f"{prefix}.{key}", fields[key], val) for key, val in values.items()}
    return cls(**kwargs)


class ConfigBlock:
    """Mixin of the parameter dataclasses: build one from its block (``BLOCK``) of the YAML configuration."""

    BLOCK: ClassVar[str] = ""

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any], prefix: str | None = None) -> Any:
        """Validate ``values`` (missing keys take defaults, unknown keys fail) into an instance."""
        return from_mapping(cls, values, prefix or cls.BLOCK)

    @classmethod
    def from_yaml(cls, *paths: str | Path) -> Any:
        """Load this block from one or more ROS parameter files (later files override)."""
        merged: dict[str, Any] = {}
        fields = {f.name for f in dataclasses.fields(cls)}
        for path in paths:
            node: Any = read_ros_params_yaml(path)
            for part in cls.BLOCK.split("."):  # a dotted block is nested: world.wind = world: wind: ...
                node = node.get(part) if isinstance(node, Mapping) else None
            # a mapping under a key that is no field is a nested block of its own (mission.target_motion)
            merged.update({k: v for k, v in (node or {}).items() if k in fields or not isinstance(v, Mapping)})
        return cls.from_mapping(merged)


def describe(cls: type) -> dict[str, dict[str, Any]]:
    """Field name -> {default, unit, doc, low, high, choices} for descriptors and docs."""
    out = {}
    for f in dataclasses.fields(cls):
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        out[f.name] = {"default": default, **f.metadata}
    return out


def read_ros_params_yaml(path: str | Path) -> dict[str, Any]:
    """Read a ROS 2 parameter file (``/**: ros__parameters:`` form) into a nested dict."""
    path = Path(path)
    try:
        doc = yaml.load(path.read_text(), Loader=YAML_LOADER)  # noqa: S506 (a safe loader)
    except OSError as exc:
        raise ConfigError("file", f"cannot read {path}: {exc.strerror}") from exc
    except yaml.YAMLError as exc:
        raise ConfigError("file", f"{path} is not valid YAML: {exc}") from exc
    if doc is None:
        return {}
    if not isinstance(doc, dict):
        raise ConfigError("file", f"{path}: expected a mapping at the top level")
    params: dict[str, Any] = {}
    for node_name, body in doc.items():
        if not isinstance(body, dict) or set(body) != {"ros__parameters"}:
            raise ConfigError(str(node_name), f"{path}: expected '{node_name}: ros__parameters: ...'")
        inner = body["ros__parameters"] or {}
        if not isinstance(inner, dict):
            raise ConfigError(f"{node_name}.ros__parameters", "expected a mapping")
        deep_merge(params, inner)
    return params


def deep_merge(base: dict[str, Any], override: Mapping[str, Any]) -> dict[str, Any]:
    """Merge ``override`` into ``base`` in place (nested mappings merged, leaves replaced)."""
    for key, value in override.items():
        if isinstance(value, Mapping) and isinstance(base.get(key), dict):
            deep_merge(base[key], value)
        else:
            base[key] = dict(value) if isinstance(value, Mapping) else value
    return base
