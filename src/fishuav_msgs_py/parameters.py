"""ROS parameter declarations generated from the parameter dataclasses' metadata (one range, one place).

Every node declares the blocks it needs (``vehicle.*``, ``swarm.*``, ``attacker.*``, ``mission.*``)
explicitly, each with a descriptor (type, range, unit in the description), read-only; values come from
``config/*.yaml`` (``--params-file`` or :func:`overrides_from_yaml`). :func:`declare_blocks` then builds
the validated dataclasses from the declared values, so a bad value fails the same way as in the CLI.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node
from rclpy.parameter import Parameter

from fishuav_dynamics.core.paramspec import ConfigError, deep_merge, describe, from_mapping, read_ros_params_yaml


@dataclasses.dataclass(frozen=True)
class ParameterSpec:
    """One declared parameter: name, default value and its ROS descriptor."""

    name: str
    default: Any
    descriptor: ParameterDescriptor


def double_range(low: float | None, high: float | None) -> list[FloatingPointRange]:
    return [FloatingPointRange(from_value=-math.inf if low is None else float(low),
                               to_value=math.inf if high is None else float(high), step=0.0)]


def dataclass_parameter_specs(cls: type, prefix: str) -> list[ParameterSpec]:
    """``<prefix>.<field>`` specs from a parameter dataclass's metadata (type, range, unit, doc)."""
    specs = []
    for field, meta in describe(cls).items():
        default, low, high = meta["default"], meta.get("low"), meta.get("high")
        bounds = (f"{'(' if meta.get('low_open') else '['}{'-inf' if low is None else low}, "
                  f"{'inf' if high is None else high}]")
        unit = meta.get("unit", "")
        text = f"{meta.get('doc', '')} [{unit}]" if unit else meta.get("doc", "")
        if isinstance(default, str):
            choices = meta.get("choices") or ()
            descriptor = ParameterDescriptor(type=ParameterType.PARAMETER_STRING, description=text, read_only=True,
                                             additional_constraints=f"one of: {', '.join(choices)}" if choices else "")
        elif isinstance(default, tuple):
            default = [float(v) for v in default]
            descriptor = ParameterDescriptor(type=ParameterType.PARAMETER_DOUBLE_ARRAY, description=text,
                                             read_only=True,
                                             additional_constraints=f"{meta.get('length')} values, each in {bounds}")
        elif isinstance(default, bool):
            descriptor = ParameterDescriptor(type=ParameterType.PARAMETER_BOOL, description=text, read_only=True)
        elif isinstance(default, int):
            descriptor = ParameterDescriptor(
                type=ParameterType.PARAMETER_INTEGER, description=text, read_only=True,
                integer_range=[IntegerRange(from_value=int(low) if low is not None else -2**63,
                                            to_value=int(high) if high is not None else 2**63 - 1, step=0)])
        else:
            default = float(default)
            descriptor = ParameterDescriptor(type=ParameterType.PARAMETER_DOUBLE, description=text, read_only=True,
                                             floating_point_range=double_range(low, high),
                                             additional_constraints=f"in {bounds}")
        specs.append(ParameterSpec(f"{prefix}.{field}", default, descriptor))
    return specs


def declare_specs(node: Node, specs: list[ParameterSpec]) -> dict[str, Any]:
    """Declare every spec on ``node``; returns name -> value. A bad override raises ConfigError."""
    values = {}
    for spec in specs:
        try:
            node.declare_parameter(spec.name, spec.default, spec.descriptor)
        except (InvalidParameterTypeException, InvalidParameterValueException) as exc:
            raise ConfigError(spec.name, str(exc)) from exc
        values[spec.name] = node.get_parameter(spec.name).value
    return values


def declare_blocks(node: Node, blocks: dict[str, type]) -> dict[str, Any]:
    """Declare ``<prefix>.*`` for each {prefix: dataclass} and build the validated dataclasses."""
    out = {}
    for prefix, cls in blocks.items():
        values = declare_specs(node, dataclass_parameter_specs(cls, prefix))
        out[prefix] = from_mapping(cls, {name[len(prefix) + 1:]: value for name, value in values.items()}, prefix)
    return out


def _flatten(tree: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    flat = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            flat.update(_flatten(value, f"{name}."))
        else:
            flat[name] = value
    return flat


def coerce(value: Any, kind: int) -> Any:
    """YAML value -> the declared parameter type (ints where doubles are declared become floats)."""
    if kind == ParameterType.PARAMETER_DOUBLE and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if kind == ParameterType.PARAMETER_DOUBLE_ARRAY and isinstance(value, (list, tuple)):
        return [float(v) if isinstance(v, int) and not isinstance(v, bool) else v for v in value]
    return value


def overrides_from_tree(tree: dict[str, Any], specs: list[ParameterSpec]) -> list[Parameter]:
    """A nested {block: {key: value}} tree -> overrides for the parameters in ``specs`` only."""
    kinds = {s.name: s.descriptor.type for s in specs}
    return [Parameter(name, value=coerce(value, kinds[name])) for name, value in _flatten(tree).items()
            if name in kinds]


def overrides_from_yaml(specs: list[ParameterSpec], *paths: str | Path) -> list[Parameter]:
    """Read ROS parameter files (later files win) into overrides for the parameters in ``specs``."""
    merged: dict[str, Any] = {}
    for path in paths:
        deep_merge(merged, read_ros_params_yaml(path))
    return overrides_from_tree(merged, specs)
