"""Machine configuration from the ROS 2 parameters YAML shared with the node.

The file has the node's layout,
``shield_ik_node: ros__parameters: {geometry, limits, groups, ring}``
(``/**`` is accepted as the node key too). Parameters are handled as the node sees them: flat,
with dotted names such as ``geometry.ring_radius_m``; :func:`machine_from_parameters` is the one
place where they become a :class:`~shield_ik_core.machine.Machine`.
"""

import importlib.resources
import math

from .machine import check_ring_diameter, ConfigError, Machine, TailClearance
from .rings import Ring
from .schema import ParameterSpec
from .statics import HoldSettings

__all__ = ['NODE_NAME', 'MACHINE_PARAMETERS', 'default_config_path', 'default_machine',
           'load_parameters', 'load_machine', 'machine_from_parameters', 'flatten',
           'hold_settings_from_parameters', 'tail_clearance_from_parameters',
           'ring_from_parameters', 'RING_PARAMETER_NAMES']

NODE_NAME = 'shield_ik_node'

#: Machine parameters: name -> ParameterSpec, the one source of their defaults, accepted values
#: and descriptions (the node declares them from it, narrowed where it is stricter). The limits
#: accept 0 ("off"): the library may run without them; the node refuses that for speed, accel
#: and condition number (shield_ik_ros.parameters).
MACHINE_PARAMETERS = {
    'geometry.layout': ParameterSpec(
        'uniform', "'uniform' (Eq. 4, clock angles) or 'explicit' point lists",
        choices=('uniform', 'explicit')),
    'geometry.cylinder_count': ParameterSpec(
        27, 'number of thrust cylinders (uniform layout)', 3, 1000),
    'geometry.ring_radius_m': ParameterSpec(
        2.990, 'R0 of the circle of shoes on the segment ring, m', 0.01, 100.0),
    'geometry.shield_radius_m': ParameterSpec(
        2.990, 'radius of the circle of front hinges on the backplane, m', 0.01, 100.0),
    'geometry.first_cylinder_angle_deg': ParameterSpec(
        0.0, "clock angle of cylinder 1 from 12 o'clock toward the left (+y), deg",
        -360.0, 360.0),
    'geometry.numbering': ParameterSpec(
        'counterclockwise', "'counterclockwise' or 'clockwise' as seen looking in the advance "
        'direction', choices=('counterclockwise', 'clockwise')),
    'geometry.closed_length_m': ParameterSpec(
        2.600, 'hinge-to-hinge length at zero stroke, m', 0.01, 100.0),
    'geometry.ring_points_m': ParameterSpec(
        None, 'explicit layout: flat [x1, y1, z1, ...] ring points A_i, m', array='double_array'),
    'geometry.shield_points_m': ParameterSpec(
        None, 'explicit layout: flat [x1, y1, z1, ...] shield points B_i, m',
        array='double_array'),
    'geometry.closed_lengths_m': ParameterSpec(
        None, 'explicit layout: one closed length per cylinder, m', array='double_array'),
    # The shield as a straight cylinder (Table 1), for the tail gap (docs/rings.md).
    # Diameters up to 300 m leave room for the largest ring_radius_m (100 m) inside them.
    'geometry.shield_diameter_m': ParameterSpec(
        6.560, 'outer diameter D of the shield, m (Table 1)', 0.2, 300.0),
    'geometry.shell_thickness_m': ParameterSpec(
        0.060, 'thickness of the shield skin, m; the inner radius is D/2 minus it (Table 1)',
        0.0, 10.0),
    'geometry.tail_length_m': ParameterSpec(
        6.2, 'distance from the shield origin B back to the tail end along the shield axis, m '
        '(Table 1: body 8.0 minus front 1.8)', 0.0, 100.0),
    'geometry.front_length_m': ParameterSpec(
        1.8, 'L_BC, distance from the cutterhead centre to the shield origin B, m (Table 1); '
        'not used by the kinematics', 0.0, 100.0),
    # Ranges that leave room for the cross-check stroke_min < stroke_max at either end.
    'limits.stroke_min_m': ParameterSpec(0.0, 'smallest stroke, m', -50.0, 99.0),
    'limits.stroke_max_m': ParameterSpec(2.150, 'largest stroke, m', -49.0, 100.0),
    'limits.max_speed_m_s': ParameterSpec(
        0.10, 'largest |stroke velocity|, m/s (0 disables)', 1e-4, 10.0, off=0.0),
    'limits.max_accel_m_s2': ParameterSpec(
        0.02, 'largest |stroke acceleration|, m/s^2 (0 disables)', 1e-4, 100.0, off=0.0),
    # 89 deg: a joint cone beyond it is no limit at all (the core's test needs < 90 deg).
    'limits.max_sway_angle_deg': ParameterSpec(
        5.0, 'largest sway angle of either spherical joint, deg (0 disables)', 0.0, 89.0),
    'limits.max_condition_number': ParameterSpec(
        1000.0, 'largest condition number of the steering Jacobian (0 disables)', 1.0, 1e12,
        off=0.0),
    # Off by default: the reference runs' assumed attitudes break 0.02 m (docs/rings.md).
    'limits.min_tail_gap_m': ParameterSpec(
        0.0, 'smallest tail gap Delta r between the shield skin and the ring, m (0 disables)',
        1e-4, 1.0, off=0.0),
    'groups.names': ParameterSpec(
        ['A', 'B', 'C', 'D'], 'pressure zone names; with no member lists, the sectors centred '
        'on top, left, bottom, right'),
    # The segment rings (docs/rings.md): the next ring's width and taper, the rings' diameter.
    'ring.width_m': ParameterSpec(
        1.5, 'mean width w of the next segment ring along its axis, m', 0.05, 10.0),
    'ring.taper_m': ParameterSpec(
        0.04, 'taper t of the next ring: widest minus narrowest width at its outer diameter, '
        'm (0: parallel)', 0.0, 1.0),
    'ring.widest_angle_deg': ParameterSpec(
        0.0, "clock angle of the next ring's widest side, from 12 o'clock toward the left "
        '(+y), deg', -360.0, 360.0),
    'ring.outer_diameter_m': ParameterSpec(
        6.3, 'outer diameter D_r of the segment rings, m; larger than the circle of shoes, '
        'smaller than the inner skin diameter', 0.1, 299.0),
    # --- Thrust forces and the ring build (statics.py, docs/statics.md). Read by
    # hold_settings_from_parameters (the hold check) and by the node's ring build.
    'thrust.max_cylinder_force_n': ParameterSpec(
        1.330e6, 'largest axial force of one thrust cylinder (bore area x maximum working '
        'pressure), N', 1e3, 1e9),
    'ring_build.hold_force_n': ParameterSpec(
        6.76e6, 'axial force the engaged cylinders must hold during a ring build (face '
        'support), N', 0.0, 1e10),
    'ring_build.min_engaged': ParameterSpec(
        12, 'fewest cylinders that must stay engaged during a ring build', 0, 1000),
    'ring_build.retract_speed_m_s': ParameterSpec(
        0.05, 'stroke speed of released cylinders retracting from the ring, m/s', 1e-4, 10.0),
    'ring_build.approach_speed_m_s': ParameterSpec(
        0.01, 'stroke speed of released cylinders extending onto the new segment, m/s',
        1e-4, 10.0),
    'ring_build.clearance_m': ParameterSpec(
        0.05, 'gap between a released shoe and the new segment\'s front face before it '
        'approaches, m', 1e-3, 2.0),
}

#: The flat parameters a :class:`~shield_ik_core.rings.Ring` is read from, in field order.
RING_PARAMETER_NAMES = ('ring.width_m', 'ring.taper_m', 'ring.widest_angle_deg',
                        'ring.outer_diameter_m')
#: Parameter sections the machine and ring configuration read (checked for unknown names).
SECTIONS = ('geometry', 'limits', 'ring', 'thrust', 'ring_build')

#: The ring build's own parameters (the node runs the build; the file is shared with the CLI).
RING_BUILD_PARAMETERS = {
    'ring.number': ParameterSpec(
        1, "the current ring's number at start (frames ring_<N>); counts up at each change of "
        'reference', 0, 1_000_000),
    'ring.segment_count': ParameterSpec(
        6, 'segments per ring, for the default erection order (equal spans, the invert first, '
        'then alternating left and right, the key at the top last)', 1, 36),
    'ring.segment_cylinders': ParameterSpec(
        None, 'erection order: one entry per segment, each the 1-based numbers of the '
        'cylinders behind it, e.g. ["13,14,15,16", "9,10,11,12"]; unset: from '
        'ring.segment_count', array='string_array'),
}
MACHINE_PARAMETERS.update(RING_BUILD_PARAMETERS)


def default_config_path():
    """Path of the embedded default file: the paper's machine (Table 1).

    Returns
    -------
    str
        ``.../shield_ik_core/config/paper_machine.yaml`` (a ROS 2 parameters file).
    """
    return str(importlib.resources.files('shield_ik_core') / 'config' / 'paper_machine.yaml')


def flatten(tree, prefix=''):
    """Nested YAML mapping -> dict of dotted names, as ROS 2 sees parameters.

    Parameters
    ----------
    tree : dict
        ``{'geometry': {'cylinder_count': 27}, ...}``.
    prefix : str
        Prepended to every name (used by the recursion).

    Returns
    -------
    dict
        ``{'geometry.cylinder_count': 27, ...}``.
    """
    flat = {}
    for key, value in tree.items():
        name = f'{prefix}{key}'
        if isinstance(value, dict):
            flat.update(flatten(value, name + '.'))
        else:
            flat[name] = value
    return flat


def load_parameters(path, node_name=NODE_NAME):
    """Read a ROS 2 parameters YAML and return the node's parameters, flat (dotted names).

    Sections ``/**``, ``/<node_name>`` and ``<node_name>`` are merged in that order, a later
    one overriding a parameter of an earlier one, as ROS 2 does.

    Parameters
    ----------
    path : str or os.PathLike
        The parameters file.
    node_name : str
        The node whose section is read (default ``shield_ik_node``).

    Returns
    -------
    dict
        Dotted parameter names -> values as in the file (SI units, angles in deg where the name
        ends in ``_deg``).

    Raises
    ------
    ConfigError
        Unreadable file, invalid YAML, or no ``<node_name>: ros__parameters:`` section.
    """
    import yaml  # only needed for files

    try:
        with open(path, encoding='utf-8') as f:
            doc = yaml.safe_load(f)
    except OSError as exc:
        raise ConfigError('config file', str(path), f'a readable file ({exc.strerror})') from None
    except yaml.YAMLError as exc:
        where = getattr(exc, 'problem_mark', None)
        line = f' at line {where.line + 1}' if where else ''
        raise ConfigError('config file', str(path), f'valid YAML{line}') from None
    if not isinstance(doc, dict):
        raise ConfigError('config file', str(path),
                          f'a mapping with "{node_name}: ros__parameters:"')
    # ROS 2 applies every matching section, the wildcard first: /** then /node then node.
    found = False
    merged = {}
    for key in ('/**', '/' + node_name, node_name):
        section = doc.get(key)
        if section is None:
            continue
        if not isinstance(section, dict) or not isinstance(section.get('ros__parameters'), dict):
            raise ConfigError('config file', str(path),
                              f'"{key}: ros__parameters:" to be a mapping of parameters')
        merged.update(flatten(section['ros__parameters']))
        found = True
    if not found:
        raise ConfigError('config file', str(path),
                          f'a "{node_name}: ros__parameters:" section')
    return merged


def _get(params, name):
    value = params.get(name)
    spec = MACHINE_PARAMETERS[name]
    if value is None:
        return spec.default
    value = spec.coerce(value)
    expected = spec.expectation(value)
    if expected:
        raise ConfigError(name, value, expected)
    return value


def _is_unset(value):
    return value is None or (isinstance(value, (list, tuple)) and len(value) == 0)


def _points(params, name, n_expected=None):
    flat = params.get(name)
    if _is_unset(flat):
        raise ConfigError(name, flat, 'a flat list [x1, y1, z1, ...] for the explicit layout')
    if isinstance(flat, (str, bytes)) or not hasattr(flat, '__len__'):
        raise ConfigError(name, flat, 'a flat list [x1, y1, z1, ...] of numbers, m')
    if len(flat) % 3 != 0:
        raise ConfigError(name, flat, f'a multiple of 3 values, got {len(flat)}')
    for x in flat:
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
            raise ConfigError(name, flat, f'finite numbers, but found {x!r}')
    pts = [list(flat[i:i + 3]) for i in range(0, len(flat), 3)]
    if n_expected is not None and len(pts) != n_expected:
        raise ConfigError(name, flat, f'{n_expected} points like geometry.ring_points_m, '
                          f'got {len(pts)}')
    return pts


#: Parameters that only the explicit layout reads.
_EXPLICIT_ONLY = ('geometry.ring_points_m', 'geometry.shield_points_m',
                  'geometry.closed_lengths_m')


def _check_names(params, group_names):
    """Refuse unknown or misplaced machine parameters (a typo must not leave a default in force).

    Only names under ``geometry.``, ``limits.``, ``ring.``, ``thrust.``, ``ring_build.`` and
    ``groups.`` are checked: the node's own parameters (``rate_hz``, ...) share the file.
    """
    for section in SECTIONS + ('groups',):
        if section in params:
            raise ConfigError(section, params[section], f'a mapping of {section}.* parameters')
    for name in params:
        section = name.split('.', 1)[0]
        if section in SECTIONS and name not in MACHINE_PARAMETERS:
            known = ', '.join(k.split('.', 1)[1] for k in MACHINE_PARAMETERS
                              if k.startswith(section + '.'))
            raise ConfigError(name, params[name], f'a known {section} parameter, one of {known}')
        if section == 'groups' and name != 'groups.names' \
                and name[len('groups.'):] not in group_names:
            raise ConfigError(name, params[name],
                              f'a group listed in groups.names = {list(group_names)}')


def machine_from_parameters(params):
    """Build a :class:`Machine` from flat ROS-style parameters.

    Unknown names under ``geometry.``, ``limits.``, ``ring.``, ``thrust.`` and ``ring_build.``,
    groups not in ``groups.names`` and explicit-layout point lists given with the uniform layout
    are refused. The machine carries the tail clearance (:func:`tail_clearance_from_parameters`);
    the next ring's width and taper are read by :func:`ring_from_parameters` (and checked here),
    the ``thrust.*`` and ``ring_build.*`` values by :func:`hold_settings_from_parameters`
    (checked here too).

    Parameters
    ----------
    params : dict
        Dotted names -> values (:data:`MACHINE_PARAMETERS` gives the names, defaults and units);
        missing ones take their defaults.

    Returns
    -------
    Machine
        Ring points in {A}, shield points in {B} (m), closed lengths, limits and groups.

    Raises
    ------
    ConfigError
        Naming the parameter, its value and what was expected.
    """
    names = _get(params, 'groups.names')
    if not isinstance(names, (list, tuple)) or not all(isinstance(g, str) and g for g in names):
        raise ConfigError('groups.names', names, 'a list of non-empty group names')
    if len(set(names)) != len(names):
        raise ConfigError('groups.names', names, 'distinct group names')
    _check_names(params, names)
    # The machine does not carry them, but a file with a bad one is refused here all the same.
    for name in MACHINE_PARAMETERS:
        if name.startswith(('thrust.', 'ring_build.', 'ring.')):
            _get(params, name)
    limits = {
        'max_speed': _get(params, 'limits.max_speed_m_s'),
        'max_accel': _get(params, 'limits.max_accel_m_s2'),
        'max_sway_angle_deg': _get(params, 'limits.max_sway_angle_deg'),
        'max_condition_number': _get(params, 'limits.max_condition_number'),
        'tail_clearance': tail_clearance_from_parameters(params),
    }
    groups = {}
    for g in names:
        members = params.get(f'groups.{g}')
        groups[g] = [] if members is None else members
    common = dict(stroke_min=_get(params, 'limits.stroke_min_m'),
                  stroke_max=_get(params, 'limits.stroke_max_m'), groups=groups, **limits)
    machine = _machine(params, common)
    ring_from_parameters(params, machine)       # the next ring is checked with the machine
    return machine


def _machine(params, common):
    layout = _get(params, 'geometry.layout')
    closed = _get(params, 'geometry.closed_length_m')
    if layout == 'uniform':
        for name in _EXPLICIT_ONLY:
            if not _is_unset(params.get(name)):
                raise ConfigError(name, params[name], "no value with geometry.layout 'uniform' "
                                  "(it is read only with layout 'explicit')")
        return Machine.uniform(
            _get(params, 'geometry.cylinder_count'), _get(params, 'geometry.ring_radius_m'),
            closed, shield_radius=_get(params, 'geometry.shield_radius_m'),
            first_cylinder_angle_deg=_get(params, 'geometry.first_cylinder_angle_deg'),
            numbering=_get(params, 'geometry.numbering'), **common)
    if layout == 'explicit':
        ring = _points(params, 'geometry.ring_points_m')
        shield = _points(params, 'geometry.shield_points_m', len(ring))
        lengths = params.get('geometry.closed_lengths_m')
        if not _is_unset(lengths):
            if not isinstance(lengths, (list, tuple)) or len(lengths) != len(ring):
                raise ConfigError('geometry.closed_lengths_m', lengths,
                                  f'a list of {len(ring)} values (lengths in m), one per cylinder')
            closed = lengths
        return Machine(ring, shield, closed, **common)
    raise ConfigError('geometry.layout', layout, "'uniform' or 'explicit'")


def tail_clearance_from_parameters(params):
    """The :class:`~shield_ik_core.machine.TailClearance` of flat parameters.

    Reads ``geometry.shield_diameter_m``, ``geometry.shell_thickness_m``,
    ``geometry.tail_length_m``, ``geometry.front_length_m``, ``ring.outer_diameter_m`` and
    ``limits.min_tail_gap_m`` (defaults for missing ones).

    Parameters
    ----------
    params : dict
        Dotted names -> values.

    Returns
    -------
    TailClearance

    Raises
    ------
    ConfigError
        Naming the parameter (e.g. a ring that does not fit inside the shield skin).
    """
    return TailClearance(
        _get(params, 'geometry.shield_diameter_m'), _get(params, 'geometry.shell_thickness_m'),
        _get(params, 'geometry.tail_length_m'), _get(params, 'ring.outer_diameter_m'),
        min_gap_m=_get(params, 'limits.min_tail_gap_m'),
        front_length_m=_get(params, 'geometry.front_length_m'))


def ring_from_parameters(params, machine=None):
    """The next ring from flat parameters (``ring.width_m`` ...; defaults for missing ones).

    Parameters
    ----------
    params : dict
        Dotted names -> values, as for :func:`~shield_ik_core.machine_from_parameters`.
    machine : Machine, optional
        When given, the ring's outer diameter must be larger than its circle of shoes (twice
        the largest distance of a ring point from the ring axis).

    Returns
    -------
    Ring

    Raises
    ------
    ConfigError
        Naming the parameter: out of its range (:data:`~shield_ik_core.MACHINE_PARAMETERS`),
        not physical (see :class:`Ring`), or a diameter within the circle of shoes.
    """
    values = []
    for name in RING_PARAMETER_NAMES:
        spec = MACHINE_PARAMETERS[name]
        value = params.get(name)
        value = spec.default if value is None else spec.coerce(value)
        expected = spec.expectation(value)
        if expected:
            raise ConfigError(name, value, expected)
        values.append(value)
    ring = Ring(*values)
    if machine is not None:
        check_ring_diameter(ring.outer_diameter_m, machine.ring_points)
    return ring


def load_machine(path=None):
    """Machine from a parameters file; the embedded default (the paper's machine) if None.

    Parameters
    ----------
    path : str or os.PathLike, optional
        ROS 2 parameters YAML; None for :func:`default_config_path`.

    Returns
    -------
    Machine

    Raises
    ------
    ConfigError
        As :func:`load_parameters` and :func:`machine_from_parameters`.
    """
    return machine_from_parameters(load_parameters(path or default_config_path()))


def default_machine():
    """The paper's machine (Table 1) with the stated assumptions of the default file.

    Returns
    -------
    Machine
        27 cylinders on a 2.990 m circle; a new object at every call (read from the file).
    """
    return load_machine(None)


def hold_settings_from_parameters(params, machine=None):
    """The hold check's settings from flat ROS-style parameters, validated.

    Parameters
    ----------
    params : dict
        Dotted names -> values; ``thrust.max_cylinder_force_n``, ``ring_build.hold_force_n``
        and ``ring_build.min_engaged`` are read, missing ones take their defaults
        (:data:`MACHINE_PARAMETERS`).
    machine : Machine, optional
        When given, ``ring_build.min_engaged`` must not exceed its cylinder count, and
        ``ring_build.hold_force_n`` not what all of its cylinders can push together.

    Returns
    -------
    HoldSettings
        ``hold_force_n`` (N), ``max_force_n`` (N) and ``min_engaged``: the keywords of
        :func:`~shield_ik_core.statics.hold_check`.

    Raises
    ------
    ConfigError
        Naming the parameter, its value and what was expected.
    """
    f_max = _get(params, 'thrust.max_cylinder_force_n')
    hold = _get(params, 'ring_build.hold_force_n')
    least = _get(params, 'ring_build.min_engaged')
    if machine is not None:
        n = machine.cylinder_count
        if least > n:
            raise ConfigError('ring_build.min_engaged', least,
                              f'at most the {n} cylinders of the machine')
        if hold > n * f_max:
            raise ConfigError('ring_build.hold_force_n', hold,
                              f'at most {n} x thrust.max_cylinder_force_n = {n * f_max:g} N, '
                              'what all cylinders can push together')
    return HoldSettings(hold_force_n=hold, max_force_n=f_max, min_engaged=least)
