"""MCAP files in the ROS 2 bag format (``ros2 bag`` and Foxglove open them), without rclpy.

Writing (:class:`BagWriter`) takes each message as the CDR bytes a raw rclpy subscription hands
over, so what is stored is exactly what was on the wire; the ``ros2`` profile of MCAP: chunked
(zstd), schema encoding ``ros2msg``, message encoding ``cdr``, each channel with its
``offered_qos_profiles``. A schema is the message's ``.msg`` definition followed by those of
every type it uses, each after a line of ``=`` and ``MSG: pkg/Type``, as rosbag2 writes it
(:func:`message_definition`, from the ``share/<pkg>/msg/*.msg`` files the message packages
install). Reading (:func:`read_bag`) decodes with ``mcap-ros2-support``.

Both packages are imported when first needed (``mcap`` to write, ``mcap-ros2-support`` to
decode); without them the error says what to install (requirements/runtime.txt).
"""

import importlib
import importlib.util
import os
from pathlib import Path
import re
import sys

import yaml

__all__ = ['BagWriter', 'message_definition', 'qos_profile_yaml', 'read_bag', 'summary',
           'MissingPackageError']

#: ROS 2 .msg primitive types (no definition of their own).
PRIMITIVES = frozenset((
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16', 'int32',
    'uint32', 'int64', 'uint64', 'string', 'wstring'))
SEPARATOR = '=' * 80


class MissingPackageError(ImportError):
    """A Python package the bag tools need is not installed."""


def _require(module, package):
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise MissingPackageError(
            f'{module} is missing: the MCAP bag tools need the PyPI package {package!r} '
            f'(pip install {package}; listed in requirements/runtime.txt)') from exc


def _split_type(name):
    """'geometry_msgs/msg/Pose' or 'geometry_msgs/Pose' -> ('geometry_msgs', 'Pose')."""
    parts = name.split('/')
    if len(parts) == 3 and parts[1] == 'msg':
        return parts[0], parts[2]
    if len(parts) == 2:
        return parts[0], parts[1]
    raise ValueError(f'message type {name!r}: expected pkg/msg/Type or pkg/Type')


def _share_candidates(package):
    """Directories that may hold ``<package>/msg``: the ament index, this Python's prefix and
    the prefix above the package's Python module (an apt install: /opt/ros/<distro>)."""
    for prefix in filter(None, os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep)):
        yield Path(prefix) / 'share'
    yield Path(sys.prefix) / 'share'
    try:
        spec = importlib.util.find_spec(package)
    except (ImportError, ValueError):
        spec = None
    if spec is not None and spec.origin:
        for parent in Path(spec.origin).resolve().parents:
            yield parent / 'share'


def msg_file(type_name):
    """The installed ``.msg`` file of a message type (``pkg/msg/Type``), a Path.

    Raises
    ------
    FileNotFoundError
        Naming the type and the places searched.
    """
    package, name = _split_type(type_name)
    searched = []
    for share in _share_candidates(package):
        path = share / package / 'msg' / f'{name}.msg'
        if path.is_file():
            return path
        searched.append(str(share))
    raise FileNotFoundError(f'{package}/msg/{name}.msg not found (searched '
                            f'{", ".join(dict.fromkeys(searched))}): is {package} installed?')


def _field_types(text, package):
    """The message types (pkg/Type) the fields of a .msg text use, in order."""
    out = []
    for line in text.splitlines():
        line = line.split('#', 1)[0].strip()
        if not line:
            continue
        base = re.sub(r'\[[^\]]*\]$', '', line.split()[0])     # float64[9], Point[], int8[<=3]
        base = base.split('<=', 1)[0]                          # string<=10
        if base in PRIMITIVES:
            continue
        pkg, name = _split_type(base) if '/' in base else (package, base)
        out.append(f'{pkg}/{name}')
    return out


def message_definition(type_name):
    """The ``ros2msg`` schema text of a message type, as rosbag2 stores it.

    The type's .msg text, then each type it uses (depth first, each once) after a line of 80
    ``=`` and ``MSG: pkg/Type``.

    Parameters
    ----------
    type_name : str
        ``pkg/msg/Type``, e.g. ``geometry_msgs/msg/TransformStamped``.

    Returns
    -------
    str
    """
    package, name = _split_type(type_name)
    top = msg_file(type_name).read_text(encoding='utf-8')
    parts = [top.rstrip('\n')]
    seen = {f'{package}/{name}'}
    pending = list(reversed(_field_types(top, package)))
    while pending:
        dependency = pending.pop()
        if dependency in seen:
            continue
        seen.add(dependency)
        text = msg_file(dependency).read_text(encoding='utf-8')
        parts.append(f'{SEPARATOR}\nMSG: {dependency}\n{text.rstrip(chr(10))}')
        pending.extend(reversed(_field_types(text, dependency.split('/')[0])))
    return '\n'.join(parts) + '\n'


#: rmw enum values, as rosbag2 reads them from a .mcap file (its metadata version 2: integers).
_HISTORY = {'keep_last': 1, 'keep_all': 2}
_RELIABILITY = {'reliable': 1, 'best_effort': 2}
_DURABILITY = {'transient_local': 1, 'volatile': 2}


def qos_profile_yaml(reliability='reliable', durability='volatile', history='keep_last',
                     depth=10):
    """The ``offered_qos_profiles`` text of a channel: one profile, rosbag2's YAML list.

    Deadline, lifespan and lease duration unspecified (0), liveliness automatic: what rosbag2
    records for a default publisher. ``ros2 bag play`` offers this profile again.
    """
    zero = {'sec': 0, 'nsec': 0}
    profile = {'history': _HISTORY[history], 'depth': int(depth),
               'reliability': _RELIABILITY[reliability], 'durability': _DURABILITY[durability],
               'deadline': dict(zero), 'lifespan': dict(zero), 'liveliness': 1,
               'liveliness_lease_duration': dict(zero),
               'avoid_ros_namespace_conventions': False}
    return yaml.safe_dump([profile], sort_keys=False)


class BagWriter:
    """Writes serialized ROS 2 messages to an MCAP file as ``ros2 bag record`` does.

    Parameters
    ----------
    path : str or Path
        The .mcap file (its directory is created).
    ros_distro : str
        Written in the ``rosbag2`` metadata record (``ros2 bag info`` shows it).
    """

    def __init__(self, path, ros_distro=None):
        writer = _require('mcap.writer', 'mcap')
        self.path = Path(path)
        if self.path.parent != Path(''):
            self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, 'wb')
        self._writer = writer.Writer(self._file, compression=writer.CompressionType.ZSTD)
        self._writer.start(profile='ros2', library='shield_ik_ros record_bag')
        self._writer.add_metadata('rosbag2', {
            'ROS_DISTRO': ros_distro or os.environ.get('ROS_DISTRO', 'jazzy')})
        self._schemas = {}
        self._channels = {}
        self.counts = {}
        self._closed = False

    def add_topic(self, topic, type_name, offered_qos=None):
        """Register ``topic`` of ``type_name`` (``pkg/msg/Type``); its channel id."""
        if topic in self._channels:
            return self._channels[topic]
        schema = self._schemas.get(type_name)
        if schema is None:
            schema = self._writer.register_schema(
                type_name, 'ros2msg', message_definition(type_name).encode('utf-8'))
            self._schemas[type_name] = schema
        channel = self._writer.register_channel(
            topic, 'cdr', schema,
            {'offered_qos_profiles': offered_qos or qos_profile_yaml()})
        self._channels[topic] = channel
        self.counts[topic] = 0
        return channel

    def write(self, topic, data, log_time_ns, publish_time_ns=None):
        """One message on a registered topic: ``data`` its CDR bytes (a raw subscription's)."""
        self._writer.add_message(self._channels[topic], int(log_time_ns), bytes(data),
                                 int(publish_time_ns if publish_time_ns is not None
                                     else log_time_ns), self.counts[topic])
        self.counts[topic] += 1

    def close(self):
        """Write the summary (index, statistics) and close the file; idempotent."""
        if not self._closed:
            self._closed = True
            self._writer.finish()
            self._file.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def read_bag(path, topics=None):
    """The messages of an MCAP bag, decoded: yields ``(topic, type_name, log_time_ns, msg)``.

    ``msg`` is mcap-ros2-support's decoded object (fields as attributes, like the rclpy
    message). ``topics``: only these (names as recorded); None = all.
    """
    reader_module = _require('mcap.reader', 'mcap')
    decoder = _require('mcap_ros2.decoder', 'mcap-ros2-support')
    with open(path, 'rb') as f:
        reader = reader_module.make_reader(f, decoder_factories=[decoder.DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages(
                topics=list(topics) if topics is not None else None):
            yield channel.topic, schema.name, message.log_time, decoded


def summary(path):
    """``{topic: (type_name, message count)}`` from an MCAP bag's summary (no decoding)."""
    reader_module = _require('mcap.reader', 'mcap')
    with open(path, 'rb') as f:
        info = reader_module.make_reader(f).get_summary()
    if info is None:
        raise ValueError(f'{path}: no MCAP summary (the recording did not end cleanly)')
    counts = info.statistics.channel_message_counts if info.statistics else {}
    return {c.topic: (info.schemas[c.schema_id].name, counts.get(cid, 0))
            for cid, c in info.channels.items()}
