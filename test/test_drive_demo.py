"""The simulated drive, short: ``scripts/demo.sh drive 2``, end to end, as a user runs it.

shield_steering steers from fake_tunnel's noisy guidance (ground drift, a 2 s outage in ring
2's push); shield_ik_node streams the setpoints to fake_hydraulics; fake_erector builds each
ring, its key aimed at where the shield goes (taper_rule aim); record_bag writes the run;
``demo_drive report`` summarises it (docs/demo.md, "The drive"). What only processes show is
checked here: two changes of reference while steering, the steering's targets following them
(``ring_<N>`` frames), the outage riding through, and the stream rules on every consecutive pair
of setpoints in the bag. The planner and the world are unit-tested (test_steering_logic.py,
test_tunnel_world.py).
"""

import json
import os
import subprocess

from shield_ik_core import machine_from_parameters
from shield_ik_ros.bag import read_bag

from node_harness import ROOT, stream_faults

#: demo_10x.yaml's limits, which the drive's node runs on.
LIMITS = {'limits.max_speed_m_s': 1.0, 'limits.max_accel_m_s2': 2.0}
#: Two pushes (1.5 m at 0.2 m/s: about 8 s each) and two builds of four segments (about 15 s
#: each), the start-up and the report, with room for a loaded machine.
TIMEOUT_S = 400


def test_two_rings_of_the_drive(ros, tmp_path):
    env = {**os.environ, 'SHIELD_IK_SKIP_BUILD': '1', 'SHIELD_IK_DEMO_OUT': str(tmp_path)}
    proc = subprocess.run(['bash', str(ROOT / 'scripts' / 'demo.sh'), 'drive', '2'], env=env,
                          capture_output=True, text=True, timeout=TIMEOUT_S)

    def logs():
        return '\n'.join(f'--- {p.name}\n' + p.read_text(errors='replace')[-1500:]
                         for p in sorted(tmp_path.glob('demo_drive_*.log')))
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:] + logs()
    figures = json.loads((tmp_path / 'demo_drive.json').read_text())
    assert figures['rings built'] == 2, figures
    assert figures['fixes refused'] == 0, figures
    assert figures['smallest tail gap (mm)'] > 0.0, figures
    # Steering toward the DTA: the cutterhead's mean offset in the second half is below where
    # it started (40 mm right and 30 mm low of the ring; the shield's start pose on the curve).
    start_h, start_v = figures['start front h / v (mm)']
    mean_h, mean_v = figures['mean |h| / |v| after convergence (mm), front']
    assert mean_h < abs(start_h) and mean_v < abs(start_v), figures
    tunnel = (tmp_path / 'demo_drive_tunnel.log').read_text()
    steering = (tmp_path / 'demo_drive_steering.log').read_text()
    assert 'guidance outage: silent for 2 s' in tunnel and 'guidance back' in tunnel, tunnel
    assert 'holding: guidance' in steering, steering[-2000:]
    # The steering followed both changes of reference; the setpoint stream kept its rules.
    targets, setpoints, changes = set(), [], []
    for topic, _, _, msg in read_bag(tmp_path / 'demo_drive.mcap'):
        if topic == '/target_pose':
            targets.add(msg.header.frame_id)
        elif topic == '/cylinder_setpoints':
            setpoints.append(msg)
        elif topic == '/ring_transforms':
            changes.append((msg.header.frame_id, msg.child_frame_id))
    assert changes == [('ring_1', 'ring_2'), ('ring_2', 'ring_3')], changes
    assert targets == {'ring_1', 'ring_2', 'ring_3'}, targets
    faults = stream_faults(setpoints, machine_from_parameters(LIMITS))
    assert not faults, faults[:5]
