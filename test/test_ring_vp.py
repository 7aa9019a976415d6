"""The MuJoCo model of the next ring and the shield skin agrees with the core's contact strokes
and tail gaps (validation/ring_validation.py), and a wrong geometry does not."""

import pathlib
import sys

import numpy as np
import pytest

pytest.importorskip('mujoco', reason='the ring check needs mujoco (requirements/dev.txt); '
                    'not importable here')

# The repository root, for the validation package (appended: it must not shadow anything).
sys.path.append(str(pathlib.Path(__file__).resolve().parents[1]))

from shield_ik_core import (default_machine, machine_from_parameters,  # noqa: E402
                            matrix_from_euler_zyx, Ring)
from validation.ring_validation import check_pose, POSES, RINGS, run  # noqa: E402

#: Both sides compute the same distances in double precision: 1e-6 m is the brief's bound;
#: the measured differences are about 1e-15 m.
AGREEMENT_M = 1e-6


@pytest.fixture(scope='module')
def checks():
    return run()


def test_contact_strokes_on_tapered_rings_agree_with_mujoco(checks):
    assert len(checks) == len(RINGS) * len(POSES)
    for ring, pose, check in checks:
        assert check.contact_error_m < AGREEMENT_M, (ring, pose)
        # At the core's contact stroke each shoe is on the new face (MuJoCo's plane distance).
        assert check.face_error_m < AGREEMENT_M, (ring, pose)


def test_tail_gaps_agree_with_mujoco_at_both_stations(checks):
    machine = default_machine()
    for ring, pose, check in checks:
        assert check.gap_error_m < AGREEMENT_M, (ring, pose)
        assert check.tail_x == pytest.approx(machine.retracted_position()[0] + pose[0] - 6.2,
                                             abs=1e-3)
    # The pitched pose is decided at the tail end: the comparison covers the tail station,
    # not only the face.
    pitched = [c for _, pose, c in checks if pose[4] == -0.008][0]
    assert pitched.tail_gaps_sim.min() < pitched.face_gaps_sim.min() - 0.01


def test_a_ring_with_the_taper_on_the_wrong_side_disagrees():
    machine = default_machine()
    position = machine.retracted_position() + [1.7, 0.0, 0.0]
    rotation = matrix_from_euler_zyx(0.0, 0.0, 0.0)
    # The core's ring widest at 270 deg (right), MuJoCo's at 90 deg (left): the shoes at the
    # sides land 4 cm apart (t = 0.04 m from widest to narrowest).
    check = check_pose(machine, Ring(1.5, 0.04, 270.0, 6.3), position, rotation,
                       sim_ring=Ring(1.5, 0.04, 90.0, 6.3))
    assert 0.035 < check.contact_error_m < 0.04


def test_a_ring_one_centimetre_smaller_in_mujoco_disagrees_on_the_gaps():
    position = default_machine().retracted_position() + [1.6, 0.0, 0.03]
    rotation = matrix_from_euler_zyx(0.0, -0.008, 0.0)
    small = machine_from_parameters({'ring.outer_diameter_m': 6.29})
    check = check_pose(default_machine(), RINGS[0], position, rotation, sim_machine=small)
    # 5 mm more gap all round (to second order in the 8 mrad tilt).
    np.testing.assert_allclose(check.gaps_sim - check.gaps_core, 0.005, atol=1e-6)
    assert check.gap_error_m > 1e3 * AGREEMENT_M
