"""Declared ROS 2 parameters from one frozen config dataclass, read back into that dataclass.

A node's tunables are the fields of a frozen dataclass whose ``__post_init__`` validates them
with messages that name the field. Each field carries its ROS documentation in
``dataclasses.field(metadata=...)`` as plain data, so a core dataclass can carry it without
importing rclpy:

=================  ==========================================================================
metadata key       meaning
=================  ==========================================================================
``description``    required: what the parameter does, with its unit
``range``          ``(low, high)`` inclusive; a ``FloatingPointRange``/``IntegerRange`` for
                   scalars (rclpy rejects values outside it), checked element-wise for tuples
``step``           optional step of the range (0 = any value)
``choices``        allowed values of a ``str`` field (or of every element of a tuple of str)
=================  ==========================================================================

Field types: ``bool``, ``int``, ``float``, ``str``, ``tuple[<one of those>, ...]`` and nested
config dataclasses, whose fields become ``<field>.<subfield>`` parameters. Every parameter is
declared read-only: a node reads its parameters once in ``__init__``, so ``ros2 param set``
on a running node fails loudly instead of changing nothing.

``declare_config`` raises ``ParameterError`` (a ``ConfigError``) after logging it, naming the
parameter, the value given and what was expected; nodes let it propagate so that the process
refuses to start (``ptpnet_ros.spin.run_node`` turns it into one fatal log line and exit 1).
"""

from __future__ import annotations

import dataclasses
import math
import typing
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import MappingProxyType
from typing import Any

import yaml
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import (
    InvalidParameterTypeException,
    InvalidParameterValueException,
    ParameterUninitializedException,
)
from rclpy.node import Node
from rclpy.parameter import Parameter

from ptpnet_core.errors import ConfigError

METADATA_KEYS = frozenset({"description", "range", "step", "choices"})

_SCALARS = MappingProxyType({
    bool: (Parameter.Type.BOOL, Parameter.Type.BOOL_ARRAY, "bool"),
    int: (Parameter.Type.INTEGER, Parameter.Type.INTEGER_ARRAY, "integer"),
    float: (Parameter.Type.DOUBLE, Parameter.Type.DOUBLE_ARRAY, "double"),
    str: (Parameter.Type.STRING, Parameter.Type.STRING_ARRAY, "string"),
})


class ParameterError(ConfigError):
    """A declared parameter has the wrong type or is out of range, or the values together do not
    make a valid config; or a config dataclass cannot be declared (missing description,
    unsupported field type)."""


@dataclasses.dataclass(frozen=True)
class ParamSpec:
    """One ROS parameter derived from one dataclass field.

    :param name: full parameter name (``prefix`` + field name, nested fields joined by '.').
    :param scalar: element type: bool, int, float or str.
    :param is_array: True for a ``tuple[scalar, ...]`` field.
    :param default: the field's default (a tuple for arrays).
    :param description: the metadata description.
    :param range: inclusive (low, high) or None.
    :param step: step of the range, 0 for none.
    :param choices: allowed string values or None.
    """

    name: str
    scalar: type
    is_array: bool
    default: Any
    description: str
    range: tuple[float, float] | None = None
    step: float = 0
    choices: tuple[str, ...] | None = None

    @property
    def ros_type(self) -> Parameter.Type:
        scalar_type, array_type, _ = _SCALARS[self.scalar]
        return array_type if self.is_array else scalar_type

    @property
    def type_name(self) -> str:
        name = _SCALARS[self.scalar][2]
        return f"{name} array" if self.is_array else name

    @property
    def a_type_name(self) -> str:
        """``type_name`` with its article: "an integer", "a double array"."""
        return f"{'an' if self.type_name[0] in 'aeiou' else 'a'} {self.type_name}"

    def constraints(self) -> str:
        """Human-readable constraints for the descriptor's ``additional_constraints``."""
        parts = []
        if self.range is not None:
            low, high = self.range
            where = "every element " if self.is_array else ""
            parts.append(f"{where}in [{low}, {high}]" + (f" step {self.step}" if self.step
                                                         else ""))
        if self.choices is not None:
            where = "every element " if self.is_array else ""
            parts.append(f"{where}one of {list(self.choices)}")
        return "; ".join(parts)

    def descriptor(self) -> ParameterDescriptor:
        """The read-only ``ParameterDescriptor`` with description, constraints and range."""
        d = ParameterDescriptor(description=self.description, read_only=True,
                                additional_constraints=self.constraints())
        if self.range is not None and not self.is_array:
            low, high = self.range
            if self.scalar is float:
                d.floating_point_range = [FloatingPointRange(
                    from_value=float(low), to_value=float(high), step=float(self.step))]
            elif self.scalar is int:
                d.integer_range = [IntegerRange(from_value=int(low), to_value=int(high),
                                                step=int(self.step))]
        return d

    def check(self, value: Any) -> Any:
        """``value`` as the field's Python type, checked against range and choices (rclpy checks
        scalar ranges itself; this covers arrays and choices, and every value read back).

        :raises ParameterError: naming the parameter, the value and what was expected.
        """
        items = tuple(value) if self.is_array else (value,)
        clean = []
        for item in items:
            if self.scalar is float and isinstance(item, int) and not isinstance(item, bool):
                item = float(item)
            if not isinstance(item, self.scalar) or (self.scalar is int
                                                     and isinstance(item, bool)):
                raise ParameterError(f"parameter '{self.name}' must be {self.a_type_name}, got "
                                     f"{value!r}")
            if self.range is not None:
                low, high = self.range
                if not (low <= item <= high) or (isinstance(item, float)
                                                 and not math.isfinite(item)):
                    raise ParameterError(f"parameter '{self.name}' = {value!r} is out of range; "
                                         f"expected {self.constraints()}")
            if self.choices is not None and item not in self.choices:
                raise ParameterError(f"parameter '{self.name}' = {value!r} is not allowed; "
                                     f"expected {self.constraints()}")
            clean.append(item)
        return tuple(clean) if self.is_array else clean[0]


def _default_of(cls: type, f: dataclasses.Field) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    raise ParameterError(f"{cls.__name__}.{f.name} has no default; every parameter needs one")


def _element_type(cls: type, name: str, hint: Any) -> tuple[type, bool]:
    if hint in _SCALARS:
        return hint, False
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin is tuple and len(args) == 2 and args[1] is Ellipsis and args[0] in _SCALARS:
        return args[0], True
    raise ParameterError(f"{cls.__name__}.{name} has type {hint!r}; a parameter field must be "
                         "bool, int, float, str, tuple[<one of those>, ...] or a config "
                         "dataclass")


def parameter_specs(config_cls: type, prefix: str = "",
                    defaults: Any = None) -> list[ParamSpec]:
    """The parameters of a config dataclass, nested dataclass fields flattened.

    :param defaults: an instance whose values are the defaults (for a nested config whose
        field default differs from its class's defaults); None: the field defaults.
    :raises ParameterError: for a field without a default or description, an unsupported type
        or unknown metadata keys.
    """
    if not dataclasses.is_dataclass(config_cls):
        raise ParameterError(f"{config_cls!r} is not a dataclass")
    hints = typing.get_type_hints(config_cls)
    specs = []
    for f in dataclasses.fields(config_cls):
        hint = hints[f.name]
        default = getattr(defaults, f.name) if defaults is not None \
            else _default_of(config_cls, f)
        if dataclasses.is_dataclass(hint):
            specs += parameter_specs(hint, f"{prefix}{f.name}.", default)
            continue
        meta = dict(f.metadata)
        unknown = sorted(set(meta) - METADATA_KEYS)
        if unknown:
            raise ParameterError(f"{config_cls.__name__}.{f.name} has unknown metadata "
                                 f"{unknown}; expected some of {sorted(METADATA_KEYS)}")
        if not meta.get("description"):
            raise ParameterError(f"{config_cls.__name__}.{f.name} has no description; every "
                                 "parameter is declared with one")
        scalar, is_array = _element_type(config_cls, f.name, hint)
        rng = meta.get("range")
        choices = meta.get("choices")
        spec = ParamSpec(name=f"{prefix}{f.name}", scalar=scalar, is_array=is_array,
                         default=None, description=str(meta["description"]),
                         range=None if rng is None else (rng[0], rng[1]),
                         step=meta.get("step", 0),
                         choices=None if choices is None else tuple(choices))
        specs.append(dataclasses.replace(spec, default=spec.check(default)))
    return specs


def _to_ros(spec: ParamSpec, value: Any) -> Any:
    return list(value) if spec.is_array else value


def _build(config_cls: type, values: Mapping[str, Any], prefix: str = "") -> Any:
    hints = typing.get_type_hints(config_cls)
    kwargs = {}
    for f in dataclasses.fields(config_cls):
        if dataclasses.is_dataclass(hints[f.name]):
            kwargs[f.name] = _build(hints[f.name], values, f"{prefix}{f.name}.")
        else:
            kwargs[f.name] = values[f"{prefix}{f.name}"]
    return config_cls(**kwargs)


def _declare_one(node: Node, spec: ParamSpec) -> Any:
    default = _to_ros(spec, spec.default)
    try:
        if spec.is_array and len(default) == 0:
            # An empty list has no element type rclpy could infer; declare the type instead.
            node.declare_parameter(spec.name, spec.ros_type, spec.descriptor())
        else:
            node.declare_parameter(spec.name, default, spec.descriptor())
    except InvalidParameterTypeException:
        given = _override_value(node, spec.name)
        hint = " (write a decimal point, e.g. 30.0, for a double)" if (
            spec.scalar is float and isinstance(given, int)) else ""
        raise ParameterError(f"parameter '{spec.name}' must be {spec.a_type_name}, got "
                             f"{given!r}{hint}") from None
    except InvalidParameterValueException:
        raise ParameterError(f"parameter '{spec.name}' = {_override_value(node, spec.name)!r} "
                             f"is out of range; expected {spec.constraints()}") from None
    try:
        value = node.get_parameter(spec.name).value
    except ParameterUninitializedException:
        value = ()
    return spec.check(value)


def _override_value(node: Node, name: str) -> Any:
    # rclpy keeps the --ros-args / parameter_overrides values in this mapping and offers no
    # public accessor; it is only read here to quote the rejected value in the error.
    override = getattr(node, "_parameter_overrides", {}).get(name)
    return None if override is None else override.value


def declare_config(node: Node, config_cls: type, prefix: str = "") -> Any:
    """Declare every field of ``config_cls`` as a read-only parameter of ``node`` (default =
    the field default, overridden by ``--ros-args -p`` / params files / ``parameter_overrides``)
    and build the config from the values.

    :param prefix: prepended to every parameter name (e.g. ``"sync."``).
    :returns: a ``config_cls`` instance.
    :raises ParameterError: logged on ``node`` first; names the parameter and the expected
        type/range, or carries the dataclass's own validation message.
    """
    try:
        specs = parameter_specs(config_cls, prefix)
        values = {spec.name: _declare_one(node, spec) for spec in specs}
        return _build(config_cls, values, prefix)
    except ParameterError as exc:
        node.get_logger().error(f"refusing to start: {exc}")
        raise
    except ConfigError as exc:
        node.get_logger().error(f"refusing to start: invalid parameters: {exc}")
        raise ParameterError(f"invalid parameters: {exc}") from None


def config_defaults(config_cls: type, prefix: str = "") -> dict[str, Any]:
    """Parameter name → default value (tuples as lists), as a ``ros__parameters`` block flat."""
    return {s.name: _to_ros(s, s.default) for s in parameter_specs(config_cls, prefix)}


def as_overrides(values: Mapping[str, Any]) -> list[Parameter]:
    """``rclpy.parameter.Parameter`` list for ``Node(parameter_overrides=...)`` (tests, the cell
    runner). Tuples become lists."""
    return [Parameter(name, value=list(v) if isinstance(v, tuple) else v)
            for name, v in values.items()]


def _flatten(block: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    flat = {}
    for key, value in block.items():
        if isinstance(value, Mapping):
            flat.update(_flatten(value, f"{prefix}{key}."))
        else:
            flat[f"{prefix}{key}"] = value
    return flat


def load_params_file(path: str | Path, node_name: str) -> dict[str, Any]:
    """The flat ``ros__parameters`` of ``node_name`` in a ROS 2 parameter file (entries for
    ``/**`` first, then the node's own, which win; nested keys joined by '.').

    :raises ConfigError: if the file is missing, not YAML, or has no block for the node.
    """
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise ConfigError(f"cannot read parameter file {path}: {exc}") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"parameter file {path} is not valid YAML: {exc}") from None
    if not isinstance(data, Mapping):
        raise ConfigError(f"parameter file {path} must map node names to ros__parameters")
    merged, found = {}, False
    for key in ("/**", node_name.lstrip("/"), f"/{node_name.lstrip('/')}"):
        block = data.get(key)
        if block is None:
            continue
        if not isinstance(block, Mapping) or not isinstance(block.get("ros__parameters"),
                                                            Mapping):
            raise ConfigError(f"parameter file {path}: '{key}' needs a ros__parameters mapping")
        merged.update(_flatten(block["ros__parameters"]))
        found = found or key != "/**"
    if not found:
        raise ConfigError(f"parameter file {path} has no block for node '{node_name}'; it has "
                          f"{sorted(data)}")
    return merged


def describe(specs: Sequence[ParamSpec]) -> list[dict[str, Any]]:
    """Rows ``name, type, default, constraints, description`` (for ``--help``-style tables)."""
    return [{"name": s.name, "type": s.type_name, "default": _to_ros(s, s.default),
             "constraints": s.constraints(), "description": s.description} for s in specs]
