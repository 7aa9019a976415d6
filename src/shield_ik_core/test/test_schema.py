"""ParameterSpec: the one source of a parameter's accepted values and its refusal text."""

import math

import pytest

from shield_ik_core.schema import frame_id_expectation, ParameterError, ParameterSpec


def test_a_range_is_closed_and_strict_and_named_in_the_reason():
    spec = ParameterSpec(1.0, 'rate, Hz', 1.0, 2000.0)
    assert spec.reason('rate_hz', 1.0) is None and spec.reason('rate_hz', 2000.0) is None
    assert spec.reason('rate_hz', math.nextafter(2000.0, 3000.0)) == \
        'rate_hz = 2000.0000000000002: expected a number in [1, 2000]'
    assert spec.descriptor_range == (1.0, 2000.0)


def test_an_off_value_is_accepted_beside_the_range_and_takes_the_descriptor_range_away():
    spec = ParameterSpec(0.1, 'limit', 1e-4, 10.0, off=0.0)
    assert spec.reason('limit', 0.0) is None and spec.reason('limit', 1e-5) is not None
    assert spec.descriptor_range is None
    assert spec.accepted() == '0 (off) or [0.0001, 10]'


@pytest.mark.parametrize('default, value, expected', [
    (1.0, 'fast', 'a finite number'), (1.0, math.nan, 'a finite number'),
    (1.0, True, 'a finite number'), (3, 2.5, 'an integer'), (False, 1, 'true or false'),
    ('ring', 5, 'a string'), (3, 0, None), (1.0, 2, None)])
def test_types_without_a_range_are_checked(default, value, expected):
    spec = ParameterSpec(default, 'x')
    reason = spec.reason('x', spec.coerce(value))
    assert (reason is None) if expected is None else (reason == f'x = {value!r}: expected '
                                                      f'{expected}')


def test_integers_for_doubles_are_coerced_and_checked_raises_naming_the_parameter():
    spec = ParameterSpec(1.0, 'x', 0.0, 5.0)
    assert type(spec.checked('x', 3)) is float
    with pytest.raises(ParameterError) as info:
        spec.checked('x', 7)
    assert info.value.parameter == 'x' and str(info.value) == \
        'x = 7.0: expected a number in [0, 5]'


def test_a_check_function_speaks_for_strings():
    spec = ParameterSpec('ring', 'frame', check=frame_id_expectation)
    assert spec.reason('f', 'ring/a_1') is None
    assert spec.reason('f', ' ').startswith("f = ' ': expected a frame name")
    assert spec.reason('f', 7).startswith('f = 7: expected a frame name')
