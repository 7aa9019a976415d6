"""``shield-ik alignment`` and ``shield-ik deviation``: JSON as the library's, one-line errors."""

import json

import numpy as np
import pytest

from core_reference import run_cli as run
from shield_ik_core import matrix_from_euler_zyx, quaternion_from_matrix
from shield_ik_core.alignment import demo_alignment_path, load_alignment, shield_deviation

DEMO_PATH = demo_alignment_path()
DEMO = load_alignment(DEMO_PATH)


def _text(values):
    return [repr(float(v)) for v in values]


@pytest.mark.parametrize('chainage', [1000.0, 1283.25, 1450.0, 1850.0, 2070.0])
def test_alignment_prints_the_axis_at_a_chainage(chainage):
    code, out, err = run(['alignment', DEMO_PATH, '--chainage', repr(chainage)])
    assert code == 0, err
    result = json.loads(out)
    assert set(result) == {'chainage', 'position', 'tangent', 'heading_deg', 'grade',
                           'curvature', 'vertical_curvature'}
    np.testing.assert_array_equal(result['position'], DEMO.position(chainage))
    np.testing.assert_array_equal(result['tangent'], DEMO.tangent(chainage))
    assert result['heading_deg'] == DEMO.heading_deg(chainage)
    assert result['grade'] == DEMO.grade(chainage)
    assert result['curvature'] == DEMO.curvature(chainage)
    assert result['vertical_curvature'] == DEMO.vertical_curvature(chainage)


def test_deviation_prints_front_rear_and_trends():
    rotation = DEMO.frame(1450.0) @ matrix_from_euler_zyx(0.001, 0.002, -0.003)
    position = DEMO.point_at(1450.0, 0.12, -0.04)
    q = quaternion_from_matrix(rotation)
    code, out, err = run(['deviation', DEMO_PATH, '--pose', *_text(position), *_text(q)])
    assert code == 0, err
    result = json.loads(out)
    expected = shield_deviation(DEMO, position, q)
    for key in ('front', 'rear'):
        assert result[key] == expected.to_dict()[key]
    assert result['trend_horizontal_mm_per_m'] == expected.trend_horizontal_mm_per_m
    assert result['trend_vertical_mm_per_m'] == expected.trend_vertical_mm_per_m
    assert result['chainage'] == expected.front.chainage


def test_deviation_takes_the_reference_lengths():
    position = DEMO.position(1500.0)
    q = quaternion_from_matrix(DEMO.frame(1500.0))
    code, out, _ = run(['deviation', DEMO_PATH, '--pose', *_text(position), *_text(q),
                        '--front-length', '2.0', '--tail-length', '6.0'])
    assert code == 0
    result = json.loads(out)
    assert result['front']['chainage'] == pytest.approx(1502.0, abs=1e-3)
    assert result['rear']['chainage'] == pytest.approx(1494.0, abs=1e-3)


def test_a_table_file_works_the_same_way(tmp_path):
    path = tmp_path / 'axis.csv'
    path.write_text('chainage,x,y,z\n0,100,200,10\n50,100,250,10.5\n', encoding='utf-8')
    code, out, err = run(['alignment', str(path), '--chainage', '25'])
    assert code == 0, err
    assert json.loads(out)['position'] == pytest.approx([100.0, 225.0, 10.25], abs=1e-12)
    code, out, err = run(['deviation', str(path), '--pose', '100.2', '225', '10.25', '0', '0',
                          '0.7071067811865476', '0.7071067811865476'])
    assert code == 0, err
    assert json.loads(out)['front']['horizontal_m'] == pytest.approx(0.2, abs=1e-12)


@pytest.mark.parametrize('argv, message', [
    (['alignment', DEMO_PATH, '--chainage', '3000'],
     "chainage 3000.000000 m is outside the alignment 'DEMO-DRIVE' (1000.000 .. 2070.000 m)"),
    (['alignment', DEMO_PATH, '--chainage', 'nan'], "'nan' is not finite"),
    (['alignment', DEMO_PATH], 'the following arguments are required: --chainage'),
    (['alignment', DEMO_PATH, '--chainage', '1500', '--name', 'X'],
     "no Alignment named 'X' (the file has 'DEMO-DRIVE')"),
    (['alignment', '/nonexistent.xml', '--chainage', '1'], 'cannot read /nonexistent.xml'),
    (['deviation', DEMO_PATH, '--pose', '0', '0', '0', '0', '0', '0', '1'],
     'lies before the start of the alignment'),
    (['deviation', DEMO_PATH, '--pose', '512712', '5401395.4', '508.6', '0', '0', '0', '1'],
     'from the axis at chainage'),
    (['deviation', DEMO_PATH, '--pose', '512712', '5401393.4', '508.6', '0', '0', '0', '2'],
     'quaternion norm 2 is not 1'),
])
def test_errors_are_one_line_with_exit_2(argv, message):
    code, out, err = run(argv)
    assert code == 2
    assert out == ''
    assert err.count('\n') == 1 and err.startswith('shield-ik: error: ')
    assert message in err


def test_a_malformed_file_is_reported_with_its_line(tmp_path):
    path = tmp_path / 'bad.xml'
    path.write_text('<LandXML>\n<Alignments>\n<Alignment name="A" staStart="0">\n<CoordGeom>\n'
                    '<Line><Start>0 0</Start><End>0 10<End></Line>\n', encoding='utf-8')
    code, _, err = run(['alignment', str(path), '--chainage', '1'])
    assert code == 2
    assert f'{path}:5: malformed XML: mismatched tag' in err
