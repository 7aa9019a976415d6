"""docs/node.md carries the current parameter table, and the declarations are self-consistent."""

from pathlib import Path

from shield_ik_core import MACHINE_PARAMETERS

from shield_ik_ros.parameters import (markdown_table, NODE_PARAMETERS,
                                      RUNTIME_MACHINE_PARAMETERS)


def validate_node_parameter(name, value):
    return NODE_PARAMETERS[name].reason(name, value)

DOC = Path(__file__).resolve().parents[3] / 'docs' / 'node.md'


def test_docs_hold_the_generated_parameter_table():
    assert markdown_table() in DOC.read_text(encoding='utf-8'), \
        'regenerate: python -m shield_ik_ros.parameters'


def test_every_default_is_accepted_by_its_own_validation():
    for name, spec in NODE_PARAMETERS.items():
        assert validate_node_parameter(name, spec.default) is None, name


def test_out_of_range_and_unknown_choices_are_refused_naming_the_value():
    assert '2001' in validate_node_parameter('rate_hz', 2001.0)
    assert "'body'" in validate_node_parameter('twist_frame', 'body')
    assert validate_node_parameter('rate_hz', True) is not None


def test_runtime_machine_parameters_are_machine_parameters():
    assert set(RUNTIME_MACHINE_PARAMETERS) <= set(MACHINE_PARAMETERS)
