"""
Node parameters that do what they say (see docs/nodes.md).

Every parameter a node declares through `NodeParameters.declare` is one of two kinds:

- live: declared with an `apply` callable. A runtime set (`ros2 param set`, the
  /<node>/set_parameters service) is validated (type and range by rclpy; NaN/inf, sizes,
  choices and the parameter's own `check` here) and, when every value of the request is
  valid, applied at once; a bad value is refused with the reason and nothing changes.
- read-only: declared without `apply` (ParameterDescriptor.read_only): a runtime set is
  refused by rclpy with the reason 'Trying to set a read-only parameter'. These are
  fixed at start-up because changing them would need a restart (model, rates of timers
  and simulators, queue depths, output paths).

At start-up the same validation runs on the value given (`--ros-args -p`, a params file,
launch): a bad one raises spin.StartupError, which spin_node turns into one FATAL line
and exit status 1.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any, Callable, Sequence
import weakref

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node
from rclpy.parameter import Parameter
import yaml

from .spin import StartupError

#: additional_constraints text of every read-only parameter (shown by `ros2 param describe`).
READ_ONLY_NOTE = 'read-only: fixed at start-up (restart the node to change it)'
#: Parameters rclpy declares on every node itself (not ours; named in docs/nodes.md).
RCLPY_PARAMETERS = ('use_sim_time', 'start_type_description_service')

Check = Callable[[Any], 'str | None']


@dataclass
class _Spec:
    """How one parameter is validated and applied."""

    default: Any
    apply: Callable[[Any], None] | None
    lo: float | None
    hi: float | None
    choices: tuple | None
    size: int | None
    check: Check | None

    def problem(self, name: str, value) -> str:
        """Why `value` is not acceptable for parameter `name` ('' when it is)."""
        values = (
            list(value) if isinstance(value, (list, tuple)) or hasattr(value, 'tolist') else None
        )
        if values is not None:
            if self.size is not None and len(values) != self.size:
                return f'{name} needs {self.size} values, got {len(values)}'
            for v in values:
                if p := self._scalar_problem(name, v):
                    return p
        elif p := self._scalar_problem(name, value):
            return p
        if self.choices is not None and value not in self.choices:
            return f'{name} must be one of {list(self.choices)}, got {value!r}'
        if self.check is not None and (p := self.check(value)):
            return f'{name}: {p}'
        return ''

    def _scalar_problem(self, name: str, v) -> str:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            return ''
        if isinstance(v, float) and not math.isfinite(v):
            return f'{name} must be finite, got {v}'
        if (self.lo is not None and v < self.lo) or (self.hi is not None and v > self.hi):
            return f'{name} must be within [{self.lo:g}, {self.hi:g}], got {v!r}'
        return ''


_REGISTRIES: 'weakref.WeakKeyDictionary[Node, NodeParameters]' = weakref.WeakKeyDictionary()


class NodeParameters:
    """A node's parameters, each live or read-only (module docstring); one per node."""

    def __init__(self, node: Node):
        self._node = node
        self._specs: dict[str, _Spec] = {}
        node.add_on_set_parameters_callback(self._on_set)
        _REGISTRIES[node] = self

    @property
    def names(self) -> tuple[str, ...]:
        """Return the parameters declared here, in declaration order."""
        return tuple(self._specs)

    def default(self, name: str):
        """Return the declared default of `name` (the value in the code, before any override)."""
        return self._specs[name].default

    def is_live(self, name: str) -> bool:
        """Return True when `name` is applied at run time (else read-only)."""
        return self._specs[name].apply is not None

    def declare(
        self,
        name: str,
        default,
        description: str,
        *,
        apply: Callable[[Any], None] | None = None,
        lo: float | None = None,
        hi: float | None = None,
        choices: Sequence | None = None,
        size: int | None = None,
        check: Check | None = None,
    ):
        """
        Declare `name` with `default` and return its start-up value.

        Declare `name` with `default` (a value, or a Parameter.Type for an unset array) and return
        its start-up value (the override if one was given, else the default).

        apply: makes the parameter live: called with each new value a runtime set brings
            (after validation); without it the parameter is read-only.
        lo, hi: inclusive range of a number, or of every element of a number array (for a
            scalar also the descriptor's range, so `ros2 param describe` shows it).
        choices: allowed values of a string; size: length of an array;
        check: value -> problem sentence or None, for anything else.
        Raises StartupError when the start-up value is not acceptable.
        """
        spec = _Spec(
            default, apply, lo, hi, tuple(choices) if choices is not None else None, size, check
        )
        descriptor = ParameterDescriptor(description=description, read_only=apply is None)
        scalar = default if not isinstance(default, Parameter.Type) else None
        if lo is not None and hi is not None and not isinstance(scalar, bool):
            if isinstance(scalar, float):
                descriptor.floating_point_range = [
                    FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)
                ]
            elif isinstance(scalar, int):
                descriptor.integer_range = [
                    IntegerRange(from_value=int(lo), to_value=int(hi), step=1)
                ]
        in_descriptor = bool(descriptor.floating_point_range or descriptor.integer_range)
        descriptor.additional_constraints = _constraints(spec, with_range=not in_descriptor)
        try:
            self._node.declare_parameter(name, default, descriptor)
        except InvalidParameterTypeException as e:
            hint = ' (a double needs a decimal point: 100.0)' if "'DOUBLE'" in str(e) else ''
            raise StartupError(f'parameter {name}: {_rclpy_reason(e, name)}{hint}') from None
        except InvalidParameterValueException as e:
            raise StartupError(f'parameter {name}: {_rclpy_reason(e, name)}') from None
        value = self._node.get_parameter_or(name, Parameter(name, Parameter.Type.NOT_SET)).value
        if value is None:  # an array declared by type and not given
            value = []
        if problem := spec.problem(name, value):
            raise StartupError(f'parameter {problem}')
        self._specs[name] = spec
        return value

    def _on_set(self, params: list[Parameter]) -> SetParametersResult:
        ours = [(p, self._specs[p.name]) for p in params if p.name in self._specs]
        for p, spec in ours:  # validate every value first: a request applies whole or not at all
            if spec.apply is None:
                return SetParametersResult(
                    successful=False,
                    reason=f'Trying to set a read-only parameter: {p.name}. ' f'{READ_ONLY_NOTE}',
                )
            if problem := spec.problem(p.name, p.value):
                return SetParametersResult(successful=False, reason=problem)
        for p, spec in ours:
            try:
                spec.apply(p.value)
            except (ValueError, TypeError) as e:
                return SetParametersResult(successful=False, reason=f'{p.name}: {e}')
            self._node.get_logger().info(f'parameter {p.name} set to {p.value!r}')
        return SetParametersResult(successful=True)


def _rclpy_reason(e: Exception, name: str) -> str:
    """
    Return the sentence of an rclpy parameter exception.

    Return the sentence of an rclpy parameter exception (without its 'Invalid parameter value'
    preamble and trailing parameter name).
    """
    text = str(e.args[0]) if e.args else str(e)
    text = text.split('Reason: ', 1)[-1]
    return text[: -len(name) - 2] if text.endswith(f': {name}') else text


def _constraints(spec: _Spec, with_range: bool) -> str:
    parts = []
    if spec.size is not None:
        parts.append(f'{spec.size} values')
    if with_range and spec.lo is not None and spec.hi is not None:
        parts.append(
            f'each in [{spec.lo:g}, {spec.hi:g}]' if spec.size else f'[{spec.lo:g}, {spec.hi:g}]'
        )
    elif with_range and spec.lo is not None:
        parts.append(f'>= {spec.lo:g}')
    elif with_range and spec.hi is not None:
        parts.append(f'<= {spec.hi:g}')
    if spec.choices is not None:
        parts.append('one of ' + ', '.join(str(c) for c in spec.choices))
    if spec.apply is None:
        parts.append(READ_ONLY_NOTE)
    return '; '.join(parts)


def registry_of(node: Node) -> NodeParameters | None:
    """Return the NodeParameters of `node`, if it made one."""
    return _REGISTRIES.get(node)


def at_startup(reason: str, what: str, fn: Callable, *args, **kwargs):
    """
    Call fn(*args, **kwargs), turning a failure into a StartupError.

    fn(*args, **kwargs), a failure (OSError, a YAML syntax error, or a ValueError, KeyError,
    TypeError or AttributeError of a file that is not what `fn` reads) turned into a StartupError
    with `reason` ("<what>: <error>"), e.g. loading the model_file.
    """
    try:
        return fn(*args, **kwargs)
    except (OSError, yaml.YAMLError, ValueError, KeyError, TypeError, AttributeError) as e:
        err = StartupError(f"{what}: {' '.join(str(e).split())}")  # one line
        err.reason = e.reason if isinstance(getattr(e, 'reason', None), str) else reason
        raise err from None


@dataclass(frozen=True)
class ParameterRow:
    """One row of a node's parameter table."""

    node: str
    name: str
    type_name: str
    default: Any
    range: str  # noqa: A003 (the column of docs/nodes.md)
    live: bool
    description: str


def parameter_rows(node: Node) -> list[ParameterRow]:
    """
    Every parameter `node` declared (but rclpy's own), from its descriptors.

    Defaults from the NodeParameters declarations (else the current value).
    """
    reg = registry_of(node)
    rows = []
    for name in sorted(node.get_parameters_by_prefix('')):
        if name in RCLPY_PARAMETERS:
            continue
        d = node.describe_parameter(name)
        if d.floating_point_range:
            r = d.floating_point_range[0]
            rng = f'[{r.from_value:g}, {r.to_value:g}]'
        elif d.integer_range:
            r = d.integer_range[0]
            rng = f'[{r.from_value}, {r.to_value}]'
        else:
            rng = ''
        extra = d.additional_constraints.replace(READ_ONLY_NOTE, '').strip('; ')
        rng = '; '.join(x for x in (rng, extra) if x)
        default = (
            reg.default(name)
            if reg is not None and name in reg.names
            else node.get_parameter(name).value
        )
        rows.append(
            ParameterRow(
                node.get_name(),
                name,
                Parameter.Type(d.type).name.lower(),
                default,
                rng,
                not d.read_only,
                d.description,
            )
        )
    return rows


def _cell(text: str) -> str:
    return str(text).replace('|', '\\|').replace('\n', ' ')


def _default_text(value) -> str:
    if isinstance(value, Parameter.Type):
        return '[]'
    if hasattr(value, 'tolist'):
        value = value.tolist()
    if isinstance(value, float):
        return f'{value:g}'
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(_default_text(v) for v in value) + ']'
    if isinstance(value, str):
        return f"'{value}'"
    return str(value).lower() if isinstance(value, bool) else str(value)


def markdown_table(rows: Sequence[ParameterRow]) -> str:
    """Return the parameters table of docs/nodes.md."""
    lines = [
        '| node | parameter | type | default | range | set at run time | description |',
        '|---|---|---|---|---|---|---|',
    ]
    for r in rows:
        lines.append(
            f'| {r.node} | `{r.name}` | {r.type_name} | `{_cell(_default_text(r.default))}` | '
            f'{_cell(r.range)} | {"live" if r.live else "read-only"} | {_cell(r.description)} |'
        )
    return '\n'.join(lines)
