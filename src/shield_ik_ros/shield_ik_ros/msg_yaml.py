"""Strict conversion between ROS messages and plain dicts (YAML), by rosidl introspection.

:func:`fill_message` is what ``ros2 topic pub <topic> <type> "$(cat FILE)"`` does with a YAML
file, but strict: an unknown (e.g. misspelled) field raises :class:`MessageFieldError` naming the
path, instead of being reported only at publish time. It accepts ``now`` for a
``builtin_interfaces/Time`` field, like ``ros2 topic pub``. :func:`message_to_dict` is the
inverse, used to record output examples.
"""

import array
import importlib

import numpy as np

__all__ = ['MessageFieldError', 'message_class', 'fill_message', 'message_to_dict']


class MessageFieldError(ValueError):
    """A dict that does not match the message type; names the field path."""


def message_class(type_name):
    """Class of ``pkg/msg/Type`` or ``pkg/Type``."""
    parts = type_name.split('/')
    if len(parts) == 2:
        parts = [parts[0], 'msg', parts[1]]
    if len(parts) != 3:
        raise ValueError(f'message type {type_name!r}: expected pkg/msg/Type')
    return getattr(importlib.import_module(f'{parts[0]}.{parts[1]}'), parts[2])


def _is_message(value):
    return hasattr(type(value), 'get_fields_and_field_types')


def _element_class(type_text):
    """'sequence<pkg/Type>' or 'pkg/Type[3]' -> class of pkg/Type, or None for primitives."""
    inner = type_text
    if inner.startswith('sequence<'):
        inner = inner[len('sequence<'):-1].split(',')[0]
    inner = inner.split('[')[0]
    return message_class(inner) if '/' in inner else None


def fill_message(msg, data, path='', now=None):
    """Set the fields of ``msg`` from the mapping ``data``, recursively; returns ``msg``.

    Raises
    ------
    MessageFieldError
        For a key that is not a field of the message (the path names it), or a value of the
        wrong kind (mapping for a non-message, list for a scalar, ...).
    """
    if not isinstance(data, dict):
        raise MessageFieldError(f'{path or type(msg).__name__}: expected a mapping of fields, '
                                f'got {data!r}')
    fields = type(msg).get_fields_and_field_types()
    for key, value in data.items():
        where = f'{path}.{key}' if path else key
        if key not in fields:
            raise MessageFieldError(f'{where}: {type(msg).__module__.split(".")[0]}/'
                                    f'{type(msg).__name__} has no field {key!r} (fields: '
                                    f'{", ".join(fields)})')
        current = getattr(msg, key)
        type_text = fields[key]
        if _is_message(current):
            if value == 'now' and type_text == 'builtin_interfaces/Time':
                if now is None:
                    raise MessageFieldError(f'{where}: "now" needs a clock time')
                value = {'sec': now[0], 'nanosec': now[1]}
            fill_message(current, value, where, now)
            continue
        element = _element_class(type_text)
        if element is not None:
            if not isinstance(value, list):
                raise MessageFieldError(f'{where}: expected a list of {element.__name__}')
            setattr(msg, key, [fill_message(element(), item, f'{where}[{i}]', now)
                               for i, item in enumerate(value)])
            continue
        if type_text in ('byte', 'octet') and isinstance(value, int) \
                and not isinstance(value, bool) and 0 <= value <= 255:
            value = bytes([value])           # YAML writes a byte (e.g. a diagnostic level) as int
        try:
            setattr(msg, key, value)
        except (AssertionError, TypeError, ValueError) as exc:
            raise MessageFieldError(f'{where}: {value!r} does not fit {type_text} '
                                    f'({exc})') from None
    return msg


def message_to_dict(msg):
    """Plain dict (lists, floats, ints, strings) of a message, in field order."""
    out = {}
    for key in type(msg).get_fields_and_field_types():
        value = getattr(msg, key)
        if _is_message(value):
            out[key] = message_to_dict(value)
        elif isinstance(value, (list, tuple)):
            out[key] = [message_to_dict(v) if _is_message(v) else v for v in value]
        elif isinstance(value, (array.array, np.ndarray)):
            out[key] = [float(v) for v in value]
        elif isinstance(value, bytes) and len(value) == 1:
            out[key] = value[0]
        else:
            out[key] = value
    return out
