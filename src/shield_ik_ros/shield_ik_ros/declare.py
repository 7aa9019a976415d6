"""Declaring a node's parameters from its schema, with public rclpy API only.

The node is created with ``automatically_declare_parameters_from_overrides=True``: rclpy then
declares every ``--params-file`` / ``-p`` value as given (no descriptor). :func:`declare_schema`
reads those values, refuses a name the schema does not know (a misspelled parameter must not
leave a default in force), and declares each schema parameter again with its descriptor and the
override's value, an integer given for a double made a float. A bad value raises
:class:`~shield_ik_core.schema.ParameterError` naming it.
"""

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import ParameterUninitializedException
from rclpy.parameter import Parameter
from shield_ik_core.schema import ParameterError

__all__ = ['current_values', 'declare_schema', 'descriptor']

#: Parameters rclpy declares itself, and prefixes it reads.
_RCLPY_OWN = {'use_sim_time', 'start_type_description_service'}
_RCLPY_PREFIXES = ('qos_overrides.',)
_ARRAY_TYPES = {'double_array': Parameter.Type.DOUBLE_ARRAY,
                'integer_array': Parameter.Type.INTEGER_ARRAY,
                'string_array': Parameter.Type.STRING_ARRAY}


def descriptor(spec):
    """The ParameterDescriptor of a :class:`~shield_ik_core.schema.ParameterSpec`."""
    d = ParameterDescriptor(description=spec.description, additional_constraints=spec.accepted(),
                            read_only=spec.read_only)
    bounds = spec.descriptor_range
    if bounds is not None and spec.is_integer:
        d.integer_range = [IntegerRange(from_value=int(bounds[0]), to_value=int(bounds[1]),
                                        step=1)]
    elif bounds is not None:
        d.floating_point_range = [FloatingPointRange(from_value=float(bounds[0]),
                                                     to_value=float(bounds[1]), step=0.0)]
    return d


def _overrides(node):
    names = node.list_parameters([], 0).names
    return {n: node.get_parameter(n).value for n in names
            if n not in _RCLPY_OWN and not n.startswith(_RCLPY_PREFIXES)}


def declare_schema(node, specs, extra=None, doc='docs/node.md'):
    """Declare ``specs`` (name -> ParameterSpec) on ``node``; returns ``{name: value}``.

    Parameters
    ----------
    node : rclpy.node.Node
        Created with ``automatically_declare_parameters_from_overrides=True``.
    specs : dict
        The schema.
    extra : callable, optional
        ``extra(values) -> dict`` of more specs that depend on declared values (the node's
        ``groups.<name>`` lists, named by ``groups.names``), declared after ``specs``.
    doc : str
        Where the parameter list is documented (named in the unknown-parameter error).

    Returns
    -------
    dict
        Every declared value; None for an unset array.

    Raises
    ------
    ParameterError
        An unknown parameter, or a value of the wrong type or out of range, named.
    """
    overrides = _overrides(node)
    errors = []
    values = _declare(node, specs, overrides, errors)
    specs = dict(specs)
    if extra is not None:
        more = extra(values)
        values.update(_declare(node, more, overrides, errors))
        specs.update(more)
    for name in overrides:
        if name not in specs:
            errors.append(ParameterError(name, f'{name}: unknown parameter for '
                                         f'{node.get_name()} (misspelled? see {doc} for the '
                                         'parameter list)'))
    if errors:
        raise errors[0]        # every other parameter is declared (autostart can be read)
    return values


def current_values(node, names):
    """``{name: value}`` of declared parameters now (None for an unset array; lists as lists)."""
    values = {}
    for name in names:
        try:
            value = node.get_parameter(name).value
        except ParameterUninitializedException:
            value = None
        values[name] = list(value) if isinstance(value, (list, tuple)) else value
    return values


def _declare(node, specs, overrides, errors):
    values = {}
    for name, spec in specs.items():
        if name in overrides:
            node.undeclare_parameter(name)       # declared by rclpy without a descriptor
            try:
                value = spec.checked(name, overrides[name])
            except ParameterError as exc:
                errors.append(exc)               # declared with its default, named later
                value = spec.default
            if value is None:
                node.declare_parameter(name, _ARRAY_TYPES[spec.array], descriptor(spec))
            else:
                node.declare_parameter(name, value, descriptor(spec), ignore_override=True)
        elif node.has_parameter(name):           # ours already (declared before)
            pass
        elif spec.default is None:
            node.declare_parameter(name, _ARRAY_TYPES[spec.array], descriptor(spec))
        else:
            node.declare_parameter(name, spec.default, descriptor(spec))
    values.update(current_values(node, specs))
    return values
